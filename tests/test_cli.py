"""Tests of the effprof command line: usage, exit codes, JSON output and end-to-end runs.

The runs are synthesised here (no simulator): two independent band-limited random profiles
under a vehicle at constant speed; the wheel accelerations are their second time derivatives,
the axle midpoint reads their mean plus engine-like noise, and the profiler reference is the
profiles themselves.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from effprof import __version__
from effprof.cli import build_parser, main

FS = 200.0
SPEED_MPS = 1.0  # 3.6 km/h


def band_limited(n: int, fs: float, band_hz: tuple[float, float], rms: float, rng) -> np.ndarray:
    """Random signal with a flat-ish spectrum inside band_hz (periodic, exact derivatives)."""
    f = np.fft.rfftfreq(n, 1 / fs)
    spectrum = np.zeros(f.size, complex)
    inside = (f >= band_hz[0]) & (f <= band_hz[1])
    # a -1 slope in amplitude mimics a terrain-like spectrum; random phase
    spectrum[inside] = (f[inside] ** -1.0) * np.exp(2j * np.pi * rng.random(inside.sum()))
    x = np.fft.irfft(spectrum, n)
    return x * rms / np.std(x)


def second_derivative(x: np.ndarray, fs: float) -> np.ndarray:
    f = np.fft.rfftfreq(x.size, 1 / fs)
    return np.fft.irfft(-((2 * np.pi * f) ** 2) * np.fft.rfft(x), x.size)


def write_synthetic_run(
    directory: Path,
    seed: int = 0,
    speed_kmh: float = 3.6,
    duration_s: float = 150.0,
    units_row: bool = True,
) -> Path:
    """CSV + TOML of a synthetic run; returns the TOML path."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * FS)
    v = speed_kmh / 3.6
    band_hz = (0.03 * v, 3.0 * v)  # 0.03-3 cycles/m at speed v
    left = band_limited(n, FS, band_hz, 0.02, rng)
    right = band_limited(n, FS, band_hz, 0.02, rng)
    acc_left = second_derivative(left, FS)
    acc_right = second_derivative(right, FS)
    t = np.arange(n) / FS
    engine = 0.05 * np.sin(2 * np.pi * 70.0 * t + 0.3)
    acc_axle = 0.5 * (acc_left + acc_right) + engine + rng.normal(0, 0.01, n)
    acc_left = acc_left + rng.normal(0, 0.005, n)
    acc_right = acc_right + rng.normal(0, 0.005, n)
    columns = {
        "t": t,
        "acc_left": acc_left,
        "acc_right": acc_right,
        "acc_axle": acc_axle,
        "prof_left": left * 1e3,
        "prof_right": right * 1e3,
    }
    name = f"synthetic-{speed_kmh:g}"
    csv_path = directory / f"{name}.csv"
    lines = [",".join(columns)]
    if units_row:
        lines.append("s,m/s2,m/s2,m/s2,mm,mm")
    data = np.column_stack(list(columns.values()))
    lines += [",".join(f"{value:.9g}" for value in row) for row in data]
    csv_path.write_text("\n".join(lines) + "\n")
    toml = directory / f"{name}.toml"
    toml.write_text(f"""
[run]
file = "{csv_path.name}"
time_column = "t"
speed_kmh = {speed_kmh}
name = "{name}"
[channels]
left = "acc_left"
right = "acc_right"
noise = "acc_axle"
units = "m/s2"
[reference]
left = "prof_left"
right = "prof_right"
units = "mm"
""")
    return toml


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("runs")
    write_synthetic_run(directory, seed=1, speed_kmh=3.6)
    write_synthetic_run(directory, seed=2, speed_kmh=5.4, duration_s=100.0)
    return directory


@pytest.fixture(scope="module")
def toml_run(run_dir: Path) -> Path:
    return run_dir / "synthetic-3.6.toml"


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# ------------------------------------------------------------------------------ usage


def test_help_lists_commands_and_examples(capsys):
    code, out, _ = run_cli(capsys, "--help")
    assert code == 0
    for command in ("estimate", "check", "validate", "psd", "batch", "demo"):
        assert command in out
    assert "exit codes" in out


@pytest.mark.parametrize("command", ["estimate", "check", "validate", "psd", "batch", "demo"])
def test_every_command_has_help_with_examples(capsys, command):
    code, out, _ = run_cli(capsys, command, "--help")
    assert code == 0
    assert "examples:" in out and f"effprof {command}" in out


def test_version(capsys):
    code, out, _ = run_cli(capsys, "--version")
    assert code == 0 and out.startswith(f"effprof {__version__} ")
    import numpy
    import scipy

    from effprof import _core

    assert f"numpy {numpy.__version__}" in out and f"scipy {scipy.__version__}" in out
    assert _core.simd_path() in ("avx512", "avx2+fma", "portable")
    assert f"SIMD path: {_core.simd_path()}" in out


def test_run_options_cover_every_toml_field():
    from effprof.io import OVERRIDE_KEYS

    parser = build_parser()
    sub = next(a for a in parser._actions if hasattr(a, "choices") and a.choices)
    dests = {a.dest for a in sub.choices["estimate"]._actions}
    assert {f"run__{key}" for key in OVERRIDE_KEYS} <= dests


def test_estimation_options_follow_estimate_config():
    import dataclasses

    from effprof.pipeline import EstimateConfig

    parser = build_parser()
    sub = next(a for a in parser._actions if hasattr(a, "choices") and a.choices)
    actions = {a.dest: a for a in sub.choices["estimate"]._actions}
    for field in dataclasses.fields(EstimateConfig):
        assert f"cfg__{field.name}" in actions, field.name
    flags = {flag for a in actions.values() for flag in a.option_strings}
    assert {"--method", "--inverse-filter", "--band", "--dx", "--psd-band"} <= flags


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["frobnicate"],
        ["estimate"],  # RUN and -o missing
        ["estimate", "run.toml"],  # -o missing
        ["check", "run.toml", "--fs", "fast"],
        ["check", "run.toml", "--band", "0.1"],
        ["check", "run.toml", "--method", "magic"],
    ],
)
def test_bad_usage_exits_2(capsys, argv):
    code, out, err = run_cli(capsys, *argv)
    assert code == 2
    assert "usage:" in err or "usage:" in out


def test_invalid_estimation_value_is_usage_error(capsys, toml_run):
    code, _, err = run_cli(capsys, "check", str(toml_run), "--band", "2", "0.1")
    assert code == 2 and "band_cpm" in err


def test_missing_file_exits_1_without_traceback(capsys, tmp_path):
    code, out, err = run_cli(capsys, "check", str(tmp_path / "absent.toml"))
    assert code == 1
    assert "does not exist" in err and "Traceback" not in err and out == ""


def test_bad_column_exits_1_with_suggestion(capsys, toml_run):
    code, _, err = run_cli(capsys, "check", str(toml_run), "--left", "acc_lefft")
    assert code == 1
    assert "Did you mean 'acc_left'" in err and err.startswith("effprof: error:")


def test_bare_csv_without_fs_says_which_option(capsys, run_dir):
    code, _, err = run_cli(
        capsys,
        "check",
        str(run_dir / "synthetic-3.6.csv"),
        "--left",
        "acc_left",
        "--right",
        "acc_right",
        "--speed-kmh",
        "3.6",
    )
    assert code == 1
    assert "--fs" in err and "--time-column" in err


def test_bad_speed_exits_1(capsys, toml_run):
    code, _, err = run_cli(capsys, "check", str(toml_run), "--speed-kmh", "-2")
    assert code == 1 and "speed_kmh must be a positive" in err


def test_demo_passes_options_to_run_demo(capsys, monkeypatch, tmp_path):
    calls = {}

    def run_demo(out_dir, *, quick, length_m, figures, progress):
        calls.update(
            out_dir=out_dir, quick=quick, length=length_m, figures=figures, progress=progress
        )
        return {"summary": "TABLE", "out_dir": str(out_dir)}

    monkeypatch.setattr("effprof.demo.run_demo", run_demo)
    code, out, _ = run_cli(capsys, "demo", "--quick", "--out", str(tmp_path / "d"), "-q", "--json")
    assert code == 0
    assert calls == {
        "out_dir": tmp_path / "d",
        "quick": True,
        "length": None,
        "figures": True,
        "progress": False,
    }
    assert json.loads(out)["summary"] == "TABLE"
    code, out, _ = run_cli(capsys, "demo", "--length", "30", "--no-figures", "--out", "x")
    assert code == 0 and "TABLE" in out and calls["length"] == 30.0 and not calls["figures"]


def test_python_dash_m_entry_point():
    result = subprocess.run(
        [sys.executable, "-m", "effprof", "--version"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0 and result.stdout.startswith("effprof ")
    result = subprocess.run(
        [sys.executable, "-m", "effprof", "nonsense"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2


# ------------------------------------------------------------------------- end to end


def test_check_prints_table_and_json(capsys, toml_run):
    code, out, err = run_cli(capsys, "check", str(toml_run))
    assert code == 0, err
    assert "run synthetic-3.6" in out and "kurt" in out.lower() and "condition" in out
    code, out, _ = run_cli(capsys, "check", str(toml_run), "--json")
    assert code == 0
    data = json.loads(out)
    assert data["checks"]["names"] == ["left", "right", "noise"]
    # the synthetic tracks are independent: |corr(left, right)| small
    assert abs(data["checks"]["left_right_correlation"]) < 0.3


def test_check_on_bare_csv_with_options(capsys, run_dir):
    code, out, err = run_cli(
        capsys,
        "check",
        str(run_dir / "synthetic-3.6.csv"),
        "--left",
        "acc_left",
        "--right",
        "acc_right",
        "--noise",
        "acc_axle",
        "--fs",
        str(FS),
        "--speed-kmh",
        "3.6",
        "--quiet",
    )
    assert code == 0, err
    assert out == ""


def test_estimate_writes_outputs_and_summary(capsys, toml_run, tmp_path):
    out_dir = tmp_path / "out"
    code, out, err = run_cli(
        capsys, "estimate", str(toml_run), "-o", str(out_dir), "--formats", "png"
    )
    assert code == 0, err
    assert "roughness" in out and "validation" in out and "RMSE mm" in out
    header = (out_dir / "profiles.csv").read_text().splitlines()[0]
    assert header == "distance_m,left_m,right_m"
    report = json.loads((out_dir / "report.json").read_text())
    for track in ("left", "right"):
        for key in ("rms_m", "C_m3", "W", "iso_class"):
            assert key in report["roughness"][track]
        validation = report["validation"][track]
        assert {"rmse_m", "ef_percent", "nrmse", "correlation", "lag_m"} <= set(validation)
        assert -1.0 <= validation["correlation"] <= 1.0
        assert 0.0 < validation["rmse_m"] < 0.1  # metres, not mm
    figures = report["figures"]
    assert isinstance(figures, list) and any(f.endswith("psd.png") for f in figures)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp leftovers


def test_estimate_json_and_options(capsys, toml_run, tmp_path):
    code, out, err = run_cli(
        capsys,
        "estimate",
        str(toml_run),
        "-o",
        str(tmp_path / "o"),
        "--json",
        "--no-figures",
        "--method",
        "integrate",
        "--dx",
        "0.05",
        "--band",
        "0.05",
        "1.5",
    )
    assert code == 0, err
    data = json.loads(out)
    report = data["report"]
    assert report["method"] == "integrate"
    assert report["parameters"]["dx_m"] == 0.05
    assert report["parameters"]["band_cpm"] == [0.05, 1.5]
    assert report["figures"] == {"skipped": "figures not requested"}
    # --json and report.json share one encoder: the same report, the same text
    from effprof.serialize import dumps

    written = (tmp_path / "o" / "report.json").read_text(encoding="utf-8")
    assert json.loads(written) == report
    assert dumps(report) == written
    # double integration of these clean accelerations reproduces the profiles closely
    for track in ("left", "right"):
        assert report["validation"][track]["rmse_m"] < 2e-3
        assert report["validation"][track]["correlation"] > 0.99


def test_estimate_bad_data_leaves_no_output(capsys, tmp_path):
    toml = write_synthetic_run(tmp_path, seed=3, duration_s=20.0)
    csv_path = tmp_path / "synthetic-3.6.csv"
    lines = csv_path.read_text().splitlines()
    cells = lines[100].split(",")
    cells[1] = ""
    lines[100] = ",".join(cells)
    csv_path.write_text("\n".join(lines) + "\n")
    code, _, err = run_cli(capsys, "estimate", str(toml), "-o", str(tmp_path / "out"))
    assert code == 1
    assert "'acc_left'" in err and "data row 99" in err and "line 101" in err
    assert not (tmp_path / "out").exists()


def test_psd_table_compares_original_and_effective(capsys, toml_run):
    code, out, err = run_cli(capsys, "psd", str(toml_run))
    assert code == 0, err
    assert "measured (original)" in out and "effective (estimated)" in out
    assert "C 1e-8 m3" in out and "ISO w=2" in out
    code, out, _ = run_cli(capsys, "psd", str(toml_run), "--json", "--psd-band", "0.1", "1.5")
    data = json.loads(out)
    assert set(data["roughness"]) >= {"left", "right", "reference_left", "reference_right"}
    assert data["roughness"]["left"]["band_cpm"] == [0.1, 1.5]
    assert data["roughness"]["left"]["W"] > 0


def test_validate_table1_over_speeds(capsys, run_dir, tmp_path):
    runs = [str(run_dir / "synthetic-3.6.toml"), str(run_dir / "synthetic-5.4.toml")]
    code, out, err = run_cli(
        capsys, "validate", *runs, "--csv", str(tmp_path / "t1.csv"), "--method", "integrate"
    )
    assert code == 0, err
    assert "speed km/h" in out and "RMSE mm" in out and "E_f %" in out
    assert "3.60" in out and "5.40" in out
    rows = (tmp_path / "t1.csv").read_text().splitlines()
    assert rows[0].startswith("run,speed_kmh,track,against,rmse_mm,ef_percent")
    assert len(rows) == 1 + 4  # two runs x two tracks
    code, out, _ = run_cli(capsys, "validate", *runs, "--json", "--method", "integrate")
    data = json.loads(out)
    assert len(data["rows"]) == 4 and data["errors"] == {}
    for row in data["rows"]:
        assert row["rmse_mm"] > 0 and row["correlation"] > 0.9


def test_validate_without_reference_exits_1(capsys, run_dir):
    code, _, err = run_cli(
        capsys,
        "validate",
        str(run_dir / "synthetic-3.6.csv"),
        "--left",
        "acc_left",
        "--right",
        "acc_right",
        "--fs",
        "200",
        "--speed-kmh",
        "3.6",
    )
    assert code == 1 and "no reference" in err


def test_batch_writes_run_directories_and_summary(capsys, run_dir, tmp_path):
    out_dir = tmp_path / "results"
    code, out, err = run_cli(
        capsys,
        "batch",
        str(run_dir / "synthetic-3.6.toml"),
        str(run_dir / "synthetic-5.4.toml"),
        "-o",
        str(out_dir),
        "--no-figures",
    )
    assert code == 0, err
    assert (out_dir / "runs" / "synthetic-3.6" / "report.json").exists()
    assert (out_dir / "runs" / "synthetic-5.4" / "profiles.csv").exists()
    table = (out_dir / "campaign.csv").read_text().splitlines()
    assert len(table) == 3 and table[0].startswith("run,status,error,output,mean_speed_kmh")


def test_validate_figure_option(capsys, run_dir, tmp_path):
    pytest.importorskip("matplotlib")
    code, out, err = run_cli(
        capsys,
        "validate",
        str(run_dir / "synthetic-3.6.toml"),
        "--method",
        "integrate",
        "--figure",
        str(tmp_path / "table1"),
    )
    assert code == 0, err
    assert (tmp_path / "table1.png").stat().st_size > 5000
    assert (tmp_path / "table1.svg").exists()


# ------------------------------------------------------------------- batch helpers


def test_validation_pairs_flat_and_nested():
    from effprof.batch import validation_pairs

    metrics = {"rmse_m": 0.004}
    flat = {"left": metrics, "right": metrics, "truth": {"left": metrics, "right": metrics}}
    pairs = sorted((a, t) for a, t, _ in validation_pairs(flat))
    assert pairs == [
        ("reference", "left"),
        ("reference", "right"),
        ("truth", "left"),
        ("truth", "right"),
    ]
    assert list(validation_pairs({"truth_left": metrics})) == [("truth", "left", metrics)]
    assert list(validation_pairs(None)) == []


def test_table1_rows_and_format(tmp_path):
    from types import SimpleNamespace

    from effprof.batch import BatchResult, format_table1, table1_rows, write_rows_csv

    def result(name, kmh, rmse):
        run = SimpleNamespace(name=name, speed_mps=np.full(10, kmh / 3.6))
        metrics = {
            "rmse_m": rmse,
            "ef_percent": 6.1,
            "ef_excluded": 3,
            "nrmse": 0.2,
            "correlation": 0.95,
            "energy_ratio": 0.2,
            "lag_m": 0.04,
        }
        return BatchResult(
            path=Path(f"{name}.toml"),
            run=run,
            estimate=object(),
            validation={"left": metrics, "right": dict(metrics, rmse_m=2 * rmse)},
        )

    failed = BatchResult(path=Path("bad.toml"), error="broken")
    rows = table1_rows([result("fast", 5.41, 0.005), failed, result("slow", 2.56, 0.0037)])
    assert [(r["run"], r["track"]) for r in rows] == [
        ("slow", "left"),
        ("slow", "right"),
        ("fast", "left"),
        ("fast", "right"),
    ]
    assert rows[0]["rmse_mm"] == pytest.approx(3.7) and rows[1]["rmse_mm"] == pytest.approx(7.4)
    assert rows[0]["speed_kmh"] == pytest.approx(2.56)
    text = format_table1(rows)
    lines = text.splitlines()
    assert lines[0].split()[:5] == ["run", "speed", "km/h", "track", "RMSE"]
    assert "3.70" in lines[2] and "2.56" in lines[2] and "6.1" in lines[2]
    path = write_rows_csv(rows, tmp_path / "t.csv")
    content = path.read_text().splitlines()
    assert len(content) == 5 and content[1].startswith("slow,2.56")
    assert (path.stat().st_mode & 0o777) != 0o600  # not left with mkstemp's private mode


BAD_INPUTS = {
    # name: (csv text, extra options, expected message fragment)
    "unknown units": ("a,b\n1,2\n3,4\n", ["--units", "furlong/s2"], "unknown unit"),
    "non-monotonic time": (
        "t,a,b\n0,1,2\n0.1,1,2\n0.05,1,2\n",
        ["--time-column", "t"],
        "not strictly increasing",
    ),
    "non-uniform time": (
        "t,a,b\n0,1,2\n0.1,1,2\n0.3,1,2\n0.4,1,2\n",
        ["--time-column", "t"],
        "not uniformly sampled",
    ),
    "non-numeric cell": ("a,b\n1,2\n3,x\n", [], "non-numeric"),
    "ragged row": ("a,b\n1,2\n3\n", [], "cells"),
    "empty file": ("", [], "empty"),
    "missing column": ("a,c\n1,2\n3,4\n", [], "no column 'b'"),
    "no speed": ("a,b\n1,2\n3,4\n", ["--no-speed"], "no speed"),
    "zero speed": ("a,b\n1,2\n3,4\n", ["--speed-kmh", "0"], "positive"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_exits_1_with_message(capsys, tmp_path, case):
    text, extra, fragment = BAD_INPUTS[case]
    path = tmp_path / "run.csv"
    path.write_text(text)
    options = ["--left", "a", "--right", "b"]
    if "--time-column" not in extra:
        options += ["--fs", "100"]
    if "--no-speed" in extra:
        extra = []
    elif "--speed-kmh" not in extra:
        options += ["--speed-kmh", "3"]
    code, out, err = run_cli(capsys, "check", str(path), *options, *extra)
    assert code == 1, (out, err)
    assert fragment in err and "Traceback" not in err


def test_unknown_toml_key_exits_1(capsys, tmp_path):
    (tmp_path / "run.csv").write_text("a,b\n1,2\n3,4\n")
    toml = tmp_path / "run.toml"
    toml.write_text('[run]\nfile = "run.csv"\nsample_rate = 100\n')
    code, _, err = run_cli(capsys, "check", str(toml))
    assert code == 1 and "unknown key 'sample_rate'" in err and "sample_rate_hz" in err


def test_estimate_output_in_the_way_exits_1(capsys, toml_run, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    for out in (blocker, blocker / "sub"):
        code, _, err = run_cli(
            capsys,
            "estimate",
            str(toml_run),
            "-o",
            str(out),
            "--method",
            "integrate",
            "--no-figures",
        )
        assert code == 1 and "Traceback" not in err and str(blocker) in err
    assert blocker.read_text() == "not a directory"
