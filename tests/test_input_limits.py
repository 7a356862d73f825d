"""Run files and options that used to hang, blow up memory or end in a traceback (issue 12
sections 3-5): each gives a clean error naming the file, key and fix, quickly and without
stray warnings."""

from __future__ import annotations

import io
import os
import threading
import time
import unicodedata
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from test_cli import write_synthetic_run

from effprof import pipeline
from effprof.cli import main
from effprof.io import RunError, read_run

COLUMNS = {"t": None, "acc_left": None, "acc_right": None, "acc_axle": None}


@pytest.fixture(scope="module")
def run_toml(tmp_path_factory) -> Path:
    return write_synthetic_run(tmp_path_factory.mktemp("limits"), seed=5, duration_s=20.0)


def cli(capsys, *argv: str) -> tuple[int, str]:
    code = main([*argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def description(tmp_path: Path, text: str, data: str = "run.csv", name: str = "run.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'[run]\nfile = "{data}"\n{text}', encoding="utf-8")
    return path


def small_csv(path: Path, header: str = "t,acc_left,acc_right", n: int = 400) -> Path:
    rng = np.random.default_rng(0)
    rows = [header] + [
        f"{i / 100:.2f},{a:.6f},{b:.6f}" for i, (a, b) in enumerate(rng.normal(size=(n, 2)))
    ]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return path


CHANNELS = '[channels]\nleft = "acc_left"\nright = "acc_right"\n'


# ------------------------------------------------------------------- run descriptions (TOML)


def _returns_within(function, seconds: float = 20.0):
    outcome: dict = {}

    def target() -> None:
        try:
            outcome["value"] = function()
        except BaseException as exc:  # noqa: BLE001 - inspected below
            outcome["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), "blocked"
    return outcome


def test_fifo_as_run_description_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "run.toml"
    os.mkfifo(fifo)
    outcome = _returns_within(lambda: read_run(fifo))
    assert isinstance(outcome.get("error"), RunError)
    assert "not a regular file" in str(outcome["error"])


def test_fifo_as_data_file_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "run.csv"
    os.mkfifo(fifo)
    toml = description(tmp_path, "sample_rate_hz = 100\nspeed_kmh = 3\n" + CHANNELS)
    outcome = _returns_within(lambda: read_run(toml))
    assert isinstance(outcome.get("error"), RunError)
    assert "not a regular file" in str(outcome["error"])


def test_device_as_run_description_is_refused(tmp_path):
    link = tmp_path / "zero.toml"
    link.symlink_to("/dev/zero")
    with pytest.raises(RunError, match="not a regular file"):
        read_run(link)


def test_huge_sparse_run_description_is_refused_unread(tmp_path):
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:
        fh.truncate(10 << 30)  # 10 GiB of holes
    with pytest.raises(RunError, match="small text file"):
        read_run(big)


def test_deeply_nested_toml_is_a_clean_error(tmp_path, capsys):
    path = tmp_path / "deep.toml"
    path.write_text("x = " + "[" * 2000 + "]" * 2000 + "\n")
    with pytest.raises(RunError, match="nested"):
        read_run(path)
    code, err = cli(capsys, "check", str(path))
    assert code == 1 and "deep.toml" in err


def test_non_utf8_toml_names_the_file(tmp_path, capsys):
    path = tmp_path / "latin1.toml"
    path.write_bytes('[run]\nname = "Feld Süd"\n'.encode("latin-1"))
    code, err = cli(capsys, "check", str(path))
    assert code == 1 and "latin1.toml" in err and "UTF-8" in err


def test_toml_with_bom_is_accepted(tmp_path):
    small_csv(tmp_path / "run.csv")
    path = description(tmp_path, "sample_rate_hz = 100\nspeed_kmh = 3\n" + CHANNELS)
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    assert read_run(path).fs_hz == 100


@pytest.mark.parametrize(
    "text,key",
    [
        ("sample_rate_hz = 1" + "0" * 400 + "\nspeed_kmh = 3\n" + CHANNELS, "sample_rate_hz"),
        ("sample_rate_hz = 100\nspeed_kmh = 3\n" + CHANNELS + "[vehicle]\nmass_kg = 9"
         + "9" * 400 + "\n", "mass_kg"),
        ("sample_rate_hz = 100\nspeed_kmh = 3\n" + CHANNELS + "[simulation]\nseeds = [1, 2"
         + "0" * 400 + "]\n", "seeds"),
        ("sample_rate_hz = 1" + "0" * 5000 + "\n", "digits"),
    ],
    ids=["run", "vehicle", "simulation", "5000-digits"],
)  # fmt: skip
def test_integers_too_large_for_a_float_are_clean_errors(tmp_path, capsys, text, key):
    small_csv(tmp_path / "run.csv")
    path = description(tmp_path, text)
    with pytest.raises(RunError, match=key):
        read_run(path)
    code, err = cli(capsys, "check", str(path))
    assert code == 1 and "run.toml" in err


# ------------------------------------------------------------------------------------ CSV


@pytest.mark.parametrize("where", ["header", "data"])
def test_huge_csv_field_is_a_clean_error(tmp_path, capsys, where):
    csv_path = small_csv(tmp_path / "run.csv")
    lines = csv_path.read_text().splitlines()
    row = 0 if where == "header" else 5
    lines[row] = lines[row] + "," + "x" * 200_000
    csv_path.write_text("\n".join(lines) + "\n")
    path = description(tmp_path, "sample_rate_hz = 100\nspeed_kmh = 3\n" + CHANNELS)
    with pytest.raises(RunError, match=rf"run.csv: line {row + 1} holds a cell of more than"):
        read_run(path)
    assert cli(capsys, "check", str(path))[0] == 1


def test_wide_header_duplicate_check_is_linear(tmp_path):
    names = [f"c{j}" for j in range(200_000)] + ["c7"]
    (tmp_path / "wide.csv").write_text(",".join(names) + "\n" + ",".join("1" * len(names)) + "\n")
    started = time.perf_counter()
    with pytest.raises(RunError, match="duplicate column names in the header: 'c7'"):
        read_run(tmp_path / "wide.csv", left="c1", right="c2", sample_rate_hz=10, speed_kmh=3)
    assert time.perf_counter() - started < 30  # quadratic: hours


def test_nfc_and_nfd_column_names_are_the_same(tmp_path):
    nfc = unicodedata.normalize("NFC", "accé_left")
    nfd = unicodedata.normalize("NFD", "accé_left")
    assert nfc != nfd
    small_csv(tmp_path / "run.csv", header=f"t,{nfc},acc_right")
    path = description(
        tmp_path, f'sample_rate_hz = 100\nspeed_kmh = 3\n[channels]\nleft = "{nfd}"\n'
        'right = "acc_right"\n'
    )  # fmt: skip
    run = read_run(path)
    assert run.accel["left"].size == 400


@pytest.mark.parametrize("reader", ["pyarrow", "numpy"])
def test_rows_with_a_missing_cell_are_never_shifted(tmp_path, monkeypatch, reader):
    if reader == "numpy":
        monkeypatch.setitem(__import__("sys").modules, "pyarrow", None)  # numpy's loadtxt path
    else:
        pytest.importorskip("pyarrow")
    csv_path = small_csv(tmp_path / "run.csv", header="t,acc_left,unused,acc_right")
    lines = csv_path.read_text().splitlines()
    lines = [lines[0]] + [f"{line.split(',')[0]},{line.split(',')[1]},0,{line.split(',')[2]}"
                          for line in lines[1:]]  # fmt: skip
    t, left, unused, right = lines[7].split(",")
    lines[7] = f"{t},{left},9.5,{unused},{right}"  # a cell too many: acc_right would read 0
    csv_path.write_text("\n".join(lines) + "\n")
    toml = description(tmp_path, "sample_rate_hz = 100\nspeed_kmh = 3\n" + CHANNELS)
    with pytest.raises(RunError, match="data row 7 .* has 5 cells but the header has 4"):
        read_run(toml)


def test_logger_csv_duplicate_and_overlong_rows_are_errors(tmp_path):
    csv_path = small_csv(tmp_path / "run.csv", header="t;acc_left;acc_right;acc_left")
    lines = csv_path.read_text().splitlines()
    lines = [lines[0]] + [line.replace(",", ";") + ";0" for line in lines[1:]]
    csv_path.write_text("\n".join(lines) + "\n")
    text = 'sample_rate_hz = 100\nspeed_kmh = 3\n[run.csv]\ndelimiter = ";"\n' + CHANNELS
    with pytest.raises(RunError, match="duplicate column names.*'acc_left'"):
        read_run(description(tmp_path, text))
    lines[0] = "t;acc_left;acc_right;other"
    lines[5] = lines[5] + ";7"
    csv_path.write_text("\n".join(lines) + "\n")
    with pytest.raises(RunError, match="line 6 has 5 cells but the header"):
        read_run(description(tmp_path, text))


def test_unused_text_column_does_not_fail_the_read(tmp_path):
    csv_path = small_csv(tmp_path / "run.csv", header="t,acc_left,acc_right")
    lines = csv_path.read_text().splitlines()
    lines = [lines[0] + ",comment"] + [line + ",ok" for line in lines[1:]]
    csv_path.write_text("\n".join(lines) + "\n")
    run = read_run(description(tmp_path, "sample_rate_hz = 100\nspeed_kmh = 3\n" + CHANNELS))
    assert run.n_samples == 400


# ------------------------------------------------------------------------------------ NPZ


def _npz(path: Path, arrays: dict[str, np.ndarray], extra: dict[str, bytes] | None = None) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, array in arrays.items():
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, array)
            archive.writestr(f"{name}.npy", buffer.getvalue())
        for name, raw in (extra or {}).items():
            archive.writestr(f"{name}.npy", raw)
    return path


def _npy_claiming(shape: tuple[int, ...]) -> bytes:
    """A .npy header declaring ``shape`` float64, followed by only a few bytes of data."""
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": "<f8", "fortran_order": False, "shape": shape}
    )
    return buffer.getvalue() + b"\0" * 64


def _good_arrays(n: int = 400) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(1)
    return {"acc_left": rng.normal(size=n), "acc_right": rng.normal(size=n)}


def test_npz_unused_members_are_never_loaded(tmp_path):
    # an unused member claiming 800 GB would be allocated (and fail) if it were loaded
    path = _npz(tmp_path / "run.npz", _good_arrays(), {"junk": _npy_claiming((10**11,))})
    run = read_run(path, left="acc_left", right="acc_right", sample_rate_hz=100, speed_kmh=3)
    assert run.n_samples == 400


def test_npz_used_member_with_absurd_declared_size_is_refused(tmp_path):
    path = _npz(tmp_path / "run.npz", _good_arrays(), {"junk": _npy_claiming((10**11,))})
    with pytest.raises(RunError, match="member 'junk' declares"):
        read_run(path, left="junk", right="acc_right", sample_rate_hz=100, speed_kmh=3)


def test_npz_missing_column_lists_the_declared_names(tmp_path):
    path = _npz(tmp_path / "run.npz", _good_arrays())
    with pytest.raises(RunError, match="Available columns: 'acc_left', 'acc_right'"):
        read_run(path, left="nope", right="acc_right", sample_rate_hz=100, speed_kmh=3)


@pytest.mark.parametrize("damage", ["truncated", "corrupted"])
def test_broken_npz_is_a_clean_error(tmp_path, capsys, damage):
    path = tmp_path / "run.npz"
    np.savez_compressed(path, **_good_arrays(4000))
    raw = bytearray(path.read_bytes())
    if damage == "truncated":
        raw = raw[: len(raw) // 2]
    else:
        for k in range(200, 1200, 7):
            raw[k] ^= 0x5A
    path.write_bytes(bytes(raw))
    with pytest.raises(RunError, match="run.npz"):
        read_run(path, left="acc_left", right="acc_right", sample_rate_hz=100, speed_kmh=3)
    code, _ = cli(capsys, "check", str(path), "--left", "acc_left", "--right", "acc_right",
                  "--fs", "100", "--speed-kmh", "3")  # fmt: skip
    assert code == 1


# ---------------------------------------------------------------------- HDF5, MAT, TDMS


def test_hdf5_unused_unwritten_dataset_is_not_read(tmp_path):
    h5py = pytest.importorskip("h5py")
    path = tmp_path / "run.h5"
    with h5py.File(path, "w") as f:
        for name, values in _good_arrays().items():
            f[name] = values
        f.create_dataset("huge", shape=(2 * 10**9,), dtype="f8", chunks=(1 << 16,))
    assert path.stat().st_size < 1 << 20
    run = read_run(path, left="acc_left", right="acc_right", sample_rate_hz=100, speed_kmh=3)
    assert run.n_samples == 400
    with pytest.raises(RunError, match="'huge' declares shape"):
        read_run(path, left="huge", right="acc_right", sample_rate_hz=100, speed_kmh=3)


def test_mat_v5_loads_only_the_named_variables(tmp_path, monkeypatch):
    import scipy.io

    path = tmp_path / "run.mat"
    scipy.io.savemat(path, {**_good_arrays(), "unused": np.zeros(1000)})
    calls = []
    original = scipy.io.loadmat

    def spy(*args, **kwargs):
        calls.append(kwargs.get("variable_names"))
        return original(*args, **kwargs)

    monkeypatch.setattr(scipy.io, "loadmat", spy)
    run = read_run(path, left="acc_left", right="acc_right", sample_rate_hz=100, speed_kmh=3)
    assert run.n_samples == 400
    assert calls and all(c is not None and "unused" not in c for c in calls)


def test_tdms_negative_waveform_increment_is_rejected_by_read_run(tmp_path):
    nptdms = pytest.importorskip("nptdms")
    path = tmp_path / "run.tdms"
    with nptdms.TdmsWriter(path) as writer:
        writer.write_segment(
            [
                nptdms.ChannelObject("g", name, values, properties={"wf_increment": -0.001})
                for name, values in _good_arrays().items()
            ]
        )
    with pytest.raises(RunError, match="wf_increment.*positive.*--fs"):
        read_run(path, left="acc_left", right="acc_right", speed_kmh=3)
    assert read_run(path, left="acc_left", right="acc_right", speed_kmh=3,
                    sample_rate_hz=1000).fs_hz == 1000  # fmt: skip


def test_memory_error_while_reading_is_a_clean_error(tmp_path, monkeypatch, capsys):
    from effprof.io import readers

    small_csv(tmp_path / "run.csv")
    path = description(tmp_path, "sample_rate_hz = 100\nspeed_kmh = 3\n" + CHANNELS)

    def exhausted(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(readers, "read_csv", exhausted)
    with pytest.raises(RunError, match="not enough memory to read"):
        read_run(path)
    monkeypatch.undo()
    monkeypatch.setattr(pipeline, "estimate", exhausted)
    code, err = cli(capsys, "psd", str(path))
    assert code == 1 and "out of memory" in err


# ------------------------------------------------------------------------- options, sizes


@pytest.mark.parametrize(
    "field,value",
    [
        ("dx_m", 1e-9),
        ("max_iter", 2**63),
        ("max_iter", 10**23),
        ("psd_bins_per_decade", 10**8),
        ("psd_min_segments", 10**9),
        ("filter_order", 10**4),
        ("detrend_order", 10**4),
        ("pad_periods", 1e12),
        ("max_lag_m", 1e12),
    ],
)
def test_size_like_options_are_bounded(field, value):
    with pytest.raises(ValueError, match=f"{field} must lie between"):
        pipeline.EstimateConfig(**{field: value})


@pytest.mark.parametrize(
    "option",
    [
        ["--max-iter", "99999999999999999999999"],
        ["--psd-bins-per-decade", "100000000"],
        ["--dx", "1e-9"],
        ["--method", "kinematic", "--kurtsign", "5,5,5"],
        ["--method", "integrate", "--kurtsign", "1,1,1,1"],
    ],
)
def test_bad_options_are_usage_errors_even_when_the_method_ignores_them(
    capsys, run_toml, tmp_path, option
):
    code, err = cli(capsys, "estimate", str(run_toml), "-o", str(tmp_path / "o"), *option)
    assert code == 2 and "invalid estimation option" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("option", [["--fs", "0.001"], ["--speed-kmh", "1e6"]], ids=["fs", "speed"])
def test_derived_grid_size_is_checked_before_allocating(capsys, run_toml, tmp_path, option):
    started = time.perf_counter()
    code, err = cli(capsys, "estimate", str(run_toml), "-o", str(tmp_path / "o"), "-q", *option)
    assert code == 1 and "distance grid would have" in err and "speed" in err
    assert time.perf_counter() - started < 30
    assert not (tmp_path / "o").exists()


def test_absurd_accelerations_are_refused_without_runtime_warnings(tmp_path, capsys):
    csv_path = small_csv(tmp_path / "run.csv")
    lines = csv_path.read_text().splitlines()
    lines = [lines[0]] + [
        ",".join([c[0], repr(float(c[1]) * 1e300), c[2]]) for c in (r.split(",") for r in lines[1:])
    ]
    csv_path.write_text("\n".join(lines) + "\n")
    path = description(tmp_path, "sample_rate_hz = 100\nspeed_kmh = 3\n" + CHANNELS)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, err = cli(capsys, "check", str(path))
    assert code == 1 and "acc_left" in err and "unit" in err
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert "RuntimeWarning" not in err
