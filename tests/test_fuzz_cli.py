"""Bounded fuzz test of the command line (issue 12): random byte mutations of a small run's CSV
and TOML, and random option values, through ``effprof.cli.main`` in-process.

Whatever the input: the exit code is 0, 1 (an error in the data) or, for option values only, 2
(wrong usage); no traceback; an output folder exists only when the run succeeded, and then it
is complete; no input file is touched; a clean error is not preceded by RuntimeWarnings.
A fixed, derandomized budget of 300 examples keeps the cost bounded.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from effprof.cli import main


def budget(examples: int) -> settings:
    """A fixed, derandomized budget (the same examples on every run, CI or not)."""
    return settings(
        max_examples=examples,
        derandomize=True,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


FS = 100.0


def _write_run(directory: Path) -> Path:
    """A 12 s run (1200 samples at 100 Hz, 4 km/h): small enough for many examples."""
    rng = np.random.default_rng(0)
    n = int(12 * FS)
    t = np.arange(n) / FS
    left = np.cumsum(rng.normal(size=n)) * 1e-3
    right = np.cumsum(rng.normal(size=n)) * 1e-3
    acc_left = np.gradient(np.gradient(left, t), t)
    acc_right = np.gradient(np.gradient(right, t), t)
    acc_axle = 0.5 * (acc_left + acc_right) + rng.normal(0, 0.01, n)
    rows = ["t,acc_left,acc_right,acc_axle,prof_left,prof_right", "s,m/s2,m/s2,m/s2,mm,mm"]
    data = np.column_stack([t, acc_left, acc_right, acc_axle, left * 1e3, right * 1e3])
    rows += [",".join(f"{v:.6g}" for v in row) for row in data]
    (directory / "run.csv").write_text("\n".join(rows) + "\n")
    toml = directory / "run.toml"
    toml.write_text(
        '[run]\nfile = "run.csv"\ntime_column = "t"\nspeed_kmh = 4.0\nname = "fuzz"\n'
        '[channels]\nleft = "acc_left"\nright = "acc_right"\nnoise = "acc_axle"\n'
        'units = "m/s2"\n[reference]\nleft = "prof_left"\nright = "prof_right"\nunits = "mm"\n'
        "[vehicle]\ntrack_width_m = 1.8\n"
    )
    return toml


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("fuzz-pristine")
    _write_run(directory)
    return directory


def _digest(directory: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in directory.iterdir()}


# a mutation: (relative position 0..1, kind, byte); "digit" (a digit changed into another,
# which keeps the file parseable) is drawn most often, so many examples reach the estimation
mutation = st.tuples(
    st.floats(0, 1, allow_nan=False),
    st.sampled_from(
        ["digit", "digit", "digit", "digit", "replace", "insert", "delete", "duplicate-line"]
    ),
    st.integers(0, 255),
)
interesting_bytes = st.sampled_from(list(b'\x00\xff\n\r,;"[]=.-+eE9\t \xef\xbb\xbf#'))


def _mutate(data: bytes, mutations: list[tuple[float, str, int]]) -> bytes:
    buf = bytearray(data)
    for where, kind, byte in mutations:
        i = min(int(where * len(buf)), max(len(buf) - 1, 0))
        if kind == "digit":
            digits = [k for k in range(i, min(i + 64, len(buf))) if 48 <= buf[k] <= 57]
            if digits:
                buf[digits[0]] = 48 + (buf[digits[0]] - 48 + 1 + byte % 9) % 10
        elif kind == "replace" and buf:
            buf[i] = byte
        elif kind == "insert":
            buf.insert(i, byte)
        elif kind == "delete" and buf:
            del buf[i]
        elif kind == "duplicate-line":
            start = buf.rfind(b"\n", 0, i) + 1
            end = buf.find(b"\n", i)
            end = len(buf) if end < 0 else end + 1
            buf[start:start] = buf[start:end] * (1 + byte % 3)
    return bytes(buf)


COMMANDS = st.sampled_from(["check", "estimate", "psd"])


def _run(pristine: Path, command: str, files: dict[str, bytes], options: list[str]) -> None:
    with tempfile.TemporaryDirectory(prefix="effprof-fuzz-") as tmp:
        root = Path(tmp)
        data = root / "data"
        shutil.copytree(pristine, data)
        for name, content in files.items():
            (data / name).write_bytes(content)
        before = _digest(data)
        out = root / "out"
        argv = [command, str(data / "run.toml"), "-q", *options]
        if command == "estimate":
            argv += ["-o", str(out), "--no-figures"]
        stdout, stderr = io.StringIO(), io.StringIO()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
                code = main(argv)
        err = stderr.getvalue()
        assert "Traceback" not in err, err
        allowed = (0, 1, 2) if options else (0, 1)
        assert code in allowed, (code, err)
        if code == 2:
            assert "usage:" in err, err
        if code != 0:
            assert err.strip(), "an error exit without a message"
            runtime = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
            assert not runtime, (err, runtime)
        assert _digest(data) == before, "an input file was changed"
        leftovers = [p.name for p in root.iterdir() if p.name not in ("data", "out")]
        assert not leftovers, leftovers
        if command == "estimate":
            if code == 0:
                assert (out / "report.json").is_file() and (out / "profiles.csv").is_file()
                assert (out / ".effprof-output").is_file()
            else:
                assert not out.exists(), "an output folder from a failed run"


MUTATIONS = st.lists(
    st.one_of(mutation, st.tuples(st.floats(0, 1), st.just("replace"), interesting_bytes)),
    min_size=1,
    max_size=6,
)


@pytest.mark.parametrize("name", ["run.csv", "run.toml"])
@budget(120)
@given(command=COMMANDS, mutations=MUTATIONS)
def test_fuzz_file_bytes(pristine, name, command, mutations):
    data = (pristine / name).read_bytes()
    _run(pristine, command, {name: _mutate(data, mutations)}, [])


NUMBERS = st.one_of(
    st.floats(1e-3, 1e3).map(repr),
    st.integers(0, 100).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**30), 10**30).map(str),
    st.sampled_from(["0", "-1", "1e-12", "1e300", "nan", "inf", "", "x", "1,2", "99999999999"]),
)
OPTIONS = st.sampled_from(
    [
        "--fs", "--speed-kmh", "--dx", "--max-iter", "--tol", "--psd-bins-per-decade",
        "--psd-min-segments", "--detrend-order", "--filter-order", "--pad-periods",
        "--antialias-fraction", "--n-sources", "--kurtsign", "--inverse-max-gain",
        "--kinematic-threshold", "--gaussian-se", "--ef-threshold-rel", "--ef-threshold",
        "--max-lag",
    ]
)  # fmt: skip
CHOICES = st.sampled_from(
    [
        ["--method", "integrate"], ["--method", "sources"], ["--method", "subspace"],
        ["--inverse-filter", "none"], ["--inverse-filter", "vehicle"], ["--units", "g"],
        ["--left", "acc_axle"], ["--noise", "acc_left"], ["--time-column", "acc_left"],
        ["--reference-units", "m"], ["--deflation", "regression"],
    ]
)  # fmt: skip


@budget(60)
@given(
    command=COMMANDS,
    options=st.lists(
        st.one_of(st.tuples(OPTIONS, NUMBERS).map(list), CHOICES), min_size=1, max_size=3
    ),
    band=st.one_of(st.none(), st.tuples(NUMBERS, NUMBERS).map(list)),
)
def test_fuzz_option_values(pristine, command, options, band):
    argv = [part for option in options for part in option]
    if band is not None:
        argv += ["--band", *band]
    _run(pristine, command, {}, [f"{a}" for a in argv])
