"""Estimates out to other tools: DataFrame, xarray, OpenCRG, MATLAB, PSD table, Parquet."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from test_pipeline import make_run

from effprof import export, pipeline
from effprof.cli import main


@pytest.fixture(scope="module")
def estimate():
    run = make_run(length_m=60.0)
    run.vehicle = {**run.vehicle, "track_width_m": 1.6}
    return pipeline.estimate(run, pipeline.EstimateConfig(method="integrate"))


# ---------------------------------------------------------------- a reader of OpenCRG rules


def read_crg(path):
    """Independent reader of the OpenCRG file rules effprof follows: header records of at
    most 72 characters in $-sections closed by '$', a '$$$$...' line ending the header, then
    the payload; KDBI = big-endian float64 cross sections, channels in D: order."""
    raw = path.read_bytes()
    end = re.search(rb"^\$\$\$\$+\n", raw, flags=re.M)
    assert end is not None, "no $$$$ line ending the header"
    header = raw[: end.start()].decode("ascii").splitlines()
    payload = raw[end.end() :]
    assert all(len(line) <= 72 for line in header)
    sections: dict[str, list[str]] = {}
    current = None
    for line in header:
        if line == "$":
            current = None
        elif line.startswith("$"):
            assert current is None, f"section {line} opened before {current} was closed"
            current = line[1:].upper()
            sections[current] = []
        elif line.startswith("*"):
            continue
        else:
            assert current is not None, f"line outside a section: {line!r}"
            sections[current].append(line.split("!")[0].strip())
    assert current is None, "the last section is not closed by '$'"
    road = dict(
        (key.strip(), float(value)) for key, value in (e.split("=") for e in sections["ROAD_CRG"])
    )
    kd = sections["KD_DEFINITION"]
    assert kd[0] == "#:KDBI"
    v = [float(d.split("=")[1].split(",")[0]) for d in kd if d.startswith("D:long section at v")]
    assert v == sorted(v), "long sections must ascend in v"
    assert len(payload) % 80 == 0, "payload fills whole 80-byte records"
    values = np.frombuffer(payload, dtype=">f8").reshape(-1, len(v))
    return sections, road, np.asarray(v), values


def test_opencrg_reads_back(tmp_path, estimate):
    path = export.write_crg(estimate, tmp_path / "road.crg")
    sections, road, v, z = read_crg(path)
    assert "CT" in sections and v.tolist() == [-0.8, 0.8]  # +- track/2, right first
    n = z.shape[0]
    assert estimate.distance_m.size - 5 < n <= estimate.distance_m.size and n % 5 == 0
    assert road["REFERENCE_LINE_INCREMENT"] == pytest.approx(estimate.config.dx_m)
    assert road["REFERENCE_LINE_START_U"] == 0.0
    assert road["REFERENCE_LINE_END_U"] == pytest.approx(estimate.distance_m[n - 1])
    np.testing.assert_array_equal(z[:, 0], estimate.right_m[:n])  # v < 0: right track
    np.testing.assert_array_equal(z[:, 1], estimate.left_m[:n])


def test_opencrg_needs_a_track_width(tmp_path, estimate):
    bare = pipeline.Estimate(**{**estimate.__dict__, "run": None})
    with pytest.raises(ValueError, match=r"\[vehicle\] section"):
        export.write_crg(bare, tmp_path / "x.crg")
    with pytest.raises(ValueError, match="give it in metres"):
        export.write_crg(estimate, tmp_path / "x.crg", track_width_m=1600)
    assert not (tmp_path / "x.crg").exists()


def test_mat_reads_back_with_scipy(tmp_path, estimate):
    from scipy.io import loadmat

    path = estimate.save(tmp_path / "run.mat")
    data = loadmat(path, squeeze_me=True)
    np.testing.assert_array_equal(data["distance_m"], estimate.distance_m)
    np.testing.assert_array_equal(data["left_m"], estimate.left_m)
    np.testing.assert_array_equal(data["reference_right_m"], estimate.reference["right"])
    assert data["method"] == "integrate"
    rough = data["roughness"]["left"].item()
    assert float(rough["C_m3"]) == pytest.approx(estimate.roughness["left"].C_m3)


def test_psd_table_has_the_fit_inside_its_band(tmp_path, estimate):
    table = export.psd_table(estimate)
    left = estimate.roughness["left"]
    np.testing.assert_array_equal(table["G_left_m3"], left.psd_m3)
    inside = table["in_fit_band"].astype(bool)
    n = table["n_cpm"]
    np.testing.assert_allclose(table["fit_left_m3"][inside], left.C_m3 * n[inside] ** -left.W)
    assert np.isnan(table["fit_left_m3"][~inside]).all()
    paths = export.write_psd_csv(estimate, tmp_path / "psd.csv")
    header = paths[0].read_text().splitlines()[0].split(",")
    assert header[:3] == ["n_cpm", "G_left_m3", "fit_left_m3"]
    back = np.genfromtxt(paths[0], delimiter=",", names=True)
    np.testing.assert_allclose(back["G_right_m3"], estimate.roughness["right"].psd_m3, rtol=1e-8)
    fit = paths[1].read_text().splitlines()
    assert fit[0].startswith("profile,C_m3,W,r2") and fit[1].startswith("left,")


def test_parquet_reads_back_with_pyarrow(tmp_path, estimate):
    pq = pytest.importorskip("pyarrow.parquet")
    table = pq.read_table(estimate.save(tmp_path / "p.parquet"))
    np.testing.assert_array_equal(table["right_m"].to_numpy(), estimate.right_m)
    meta = json.loads(table.schema.metadata[b"effprof"])
    assert meta["method"] == "integrate" and meta["dx_m"] == estimate.config.dx_m


def test_dataframe_and_xarray(estimate):
    pytest.importorskip("pandas")
    xr = pytest.importorskip("xarray")
    frame = estimate.to_dataframe()
    assert frame.index.name == "distance_m" and list(frame.columns)[:2] == ["left_m", "right_m"]
    np.testing.assert_array_equal(frame["left_m"].to_numpy(), estimate.left_m)
    ds = estimate.to_xarray()
    assert isinstance(ds, xr.Dataset) and ds["left_m"].attrs["units"] == "m"
    assert ds["psd_left_m3"].dims == ("n_cpm",)
    assert ds["psd_left_m3"].attrs["iso_class"] == estimate.roughness["left"].iso_class


def test_save_picks_the_format_and_refuses_unknown(tmp_path, estimate):
    for suffix in (".csv", ".npz", ".json", ".crg"):
        assert estimate.save(tmp_path / f"x{suffix}").stat().st_size > 0
    with pytest.raises(ValueError, match="extension"):
        estimate.save(tmp_path / "x.xlsx")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.crg", "x.csv", "x.json", "x.npz"]


def test_small_reprs_and_summaries(estimate):
    text = repr(estimate)
    assert len(text) < 300 and "method integrate" in text and "RMS" in text
    summary = estimate.summary()
    assert "ISO" in summary and "RMSE mm" in summary and len(summary.splitlines()) < 30
    assert "<table>" in estimate._repr_html_()
    rough = estimate.roughness["left"]
    assert len(repr(rough)) < 200 and "ISO 8608 class" in repr(rough)
    assert "C =" in rough.summary() and "<table>" in rough._repr_html_()


def test_cli_export_writes_inside_out(tmp_path, capsys):
    from effprof.simulate import simulate_run, write_run

    toml = write_run(simulate_run(length_m=40.0, seed=1), tmp_path / "run")
    out = tmp_path / "OUT"
    code = main(["estimate", str(toml), "-o", str(out), "--no-figures", "--export", "crg,psd,mat"])
    assert code == 0, capsys.readouterr().err
    names = {p.name for p in out.iterdir()}
    assert {"profile.crg", "psd.csv", "psd_fit.csv", "profiles.mat"} <= names
    assert json.loads((out / "report.json").read_text())["exports"] == [
        "profile.crg",
        "psd.csv",
        "psd_fit.csv",
        "profiles.mat",
    ]
    read_crg(out / "profile.crg")
    code = main(["estimate", str(toml), "-o", str(tmp_path / "O2"), "--export", "crg,xls"])
    assert code == 2 and "unknown export(s) 'xls'" in capsys.readouterr().err
