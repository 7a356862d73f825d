"""The output-folder contract (effprof._atomic) for every writer: estimate, demo, batch, files.

An existing output is replaced only when it is empty or an earlier effprof output (marker file,
nothing unlisted in it); never when it is, holds or lies inside an input; a symlink is followed;
stale staging folders of killed runs are removed, live ones of concurrent runs are not.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import threading
from pathlib import Path

import pytest
from test_cli import write_synthetic_run

from effprof import demo
from effprof._atomic import MARKER, OutputRefused, atomic_directory, atomic_file
from effprof.cli import main

FAST = ["--method", "integrate", "--no-figures", "-q"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("contract") / "data"
    directory.mkdir()
    write_synthetic_run(directory, seed=3, speed_kmh=3.6, duration_s=40.0)
    write_synthetic_run(directory, seed=4, speed_kmh=5.4, duration_s=30.0)
    return directory


def digest(directory: Path) -> dict[str, str]:
    return {
        str(p.relative_to(directory)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(directory.rglob("*"))
        if p.is_file()
    }


def estimate(capsys, run: Path, out: Path | str, *extra: str) -> tuple[int, str]:
    code = main(["estimate", str(run), "-o", str(out), *FAST, *extra])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if ".tmp-" in p.name or ".old-" in p.name)


# ------------------------------------------------------------------------------- estimate


def test_estimate_refuses_a_foreign_folder_and_keeps_its_files(capsys, runs, tmp_path):
    out = tmp_path / "d"
    out.mkdir()
    (out / "thesis.txt").write_text("four years of work")
    code, err = estimate(capsys, runs / "synthetic-3.6.toml", out)
    assert code == 1
    assert str(out) in err and "not an effprof output" in err and "choose another" in err
    assert (out / "thesis.txt").read_text() == "four years of work"
    assert [p.name for p in out.iterdir()] == ["thesis.txt"]
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("where", ["input folder", "parent of input folder", "input file"])
def test_estimate_never_writes_over_its_inputs(capsys, runs, where):
    before = digest(runs.parent)
    out = {
        "input folder": runs,
        "parent of input folder": runs.parent,
        "input file": runs / "synthetic-3.6.csv",
    }[where]
    code, err = estimate(capsys, runs / "synthetic-3.6.toml", out)
    assert code == 1 and "input" in err
    assert digest(runs.parent) == before


def test_estimate_refuses_a_folder_that_lies_inside_an_input(capsys, runs, tmp_path):
    # a data "file" given as a folder path is refused by the reader; the contract's other
    # direction is checked on the writer itself
    with pytest.raises(OutputRefused, match="inside the input"):
        with atomic_directory(tmp_path / "a" / "b", inputs=[tmp_path / "a"]):
            pass


def test_estimate_replaces_empty_and_its_own_output_only(capsys, runs, tmp_path):
    out = tmp_path / "out"
    out.mkdir()  # empty: fine
    assert estimate(capsys, runs / "synthetic-3.6.toml", out)[0] == 0
    marker = json.loads((out / MARKER).read_text())
    assert marker["effprof_output"] == 1 and marker["kind"] == "estimate"
    assert "report.json" in marker["entries"] and "version" in marker
    assert estimate(capsys, runs / "synthetic-5.4.toml", out)[0] == 0  # its own: replaced
    assert json.loads((out / "report.json").read_text())["run"]["name"] == "synthetic-5.4"
    (out / "notes.txt").write_text("mine")  # a user's file put into an old output
    code, err = estimate(capsys, runs / "synthetic-3.6.toml", out)
    assert code == 1 and "notes.txt" in err
    assert (out / "notes.txt").read_text() == "mine"
    assert leftovers(tmp_path) == []


def test_estimate_refuses_a_regular_file(capsys, runs, tmp_path):
    target = tmp_path / "result"
    target.write_text("not a folder")
    code, err = estimate(capsys, runs / "synthetic-3.6.toml", target)
    assert code == 1 and "not a folder" in err
    assert target.read_text() == "not a folder"


def test_estimate_on_a_symlink_acts_on_its_target(capsys, runs, tmp_path):
    real = tmp_path / "real-out"
    link = tmp_path / "link-out"
    link.symlink_to(real, target_is_directory=True)
    for _ in range(2):  # create, then replace through the link
        assert estimate(capsys, runs / "synthetic-3.6.toml", link)[0] == 0
        assert link.is_symlink() and os.readlink(link) == str(real)
        assert (real / "report.json").is_file()
        assert leftovers(tmp_path) == []
    # a symlink to a foreign folder: the folder is protected like any other
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "thesis.txt").write_text("x")
    link2 = tmp_path / "link2"
    link2.symlink_to(foreign)
    assert estimate(capsys, runs / "synthetic-3.6.toml", link2)[0] == 1
    assert (foreign / "thesis.txt").read_text() == "x" and link2.is_symlink()
    assert leftovers(tmp_path) == []


def _staging(parent: Path, name: str, *, locked: bool | None) -> tuple[Path, int | None]:
    """A staging folder as effprof leaves it: with a lock file (held or not), or without."""
    folder = parent / f".{name}.tmp-{'live' if locked else 'stale' if locked is False else 'user'}"
    folder.mkdir()
    (folder / "profiles.csv").write_text("half written")
    fd = None
    if locked is not None:
        fd = os.open(folder / ".effprof-lock", os.O_CREAT | os.O_WRONLY, 0o600)
        if locked:
            fcntl.flock(fd, fcntl.LOCK_EX)
        else:
            os.close(fd)
            fd = None
    return folder, fd


def test_stale_staging_removed_live_and_foreign_kept(capsys, runs, tmp_path):
    stale, _ = _staging(tmp_path, "out", locked=False)
    live, fd = _staging(tmp_path, "out", locked=True)
    foreign, _ = _staging(tmp_path, "out", locked=None)
    try:
        assert estimate(capsys, runs / "synthetic-3.6.toml", tmp_path / "out")[0] == 0
        assert not stale.exists()
        assert (live / "profiles.csv").read_text() == "half written"
        assert (foreign / "profiles.csv").read_text() == "half written"
    finally:
        os.close(fd)


def test_concurrent_writers_do_not_remove_each_other(tmp_path):
    target = tmp_path / "out"
    entered, release = threading.Event(), threading.Event()
    errors: list[BaseException] = []

    def slow_writer() -> None:
        try:
            with atomic_directory(target) as staging:
                (staging / "who").write_text("slow")
                entered.set()
                release.wait(30)
        except BaseException as exc:  # noqa: BLE001 - reported by the main thread
            errors.append(exc)

    thread = threading.Thread(target=slow_writer)
    thread.start()
    assert entered.wait(30)
    with atomic_directory(target) as staging:  # runs the stale-staging cleanup meanwhile
        (staging / "who").write_text("fast")
    assert (target / "who").read_text() == "fast"
    release.set()
    thread.join(30)
    assert not errors
    assert (target / "who").read_text() == "slow"  # the live staging survived and landed
    assert leftovers(tmp_path) == []


def test_a_file_saved_into_the_old_output_meanwhile_is_kept(tmp_path):
    target = tmp_path / "out"
    with atomic_directory(target) as staging:
        (staging / "a").write_text("1")
    with pytest.raises(OutputRefused, match="late.txt"):
        with atomic_directory(target) as staging:
            (staging / "a").write_text("2")
            (target / "late.txt").write_text("saved while effprof was running")
    assert (target / "late.txt").exists() and (target / "a").read_text() == "1"
    assert leftovers(tmp_path) == []


# ----------------------------------------------------------------------------------- demo


def test_demo_refuses_a_foreign_folder(tmp_path, capsys):
    out = tmp_path / "effprof-demo"
    out.mkdir()
    (out / "thesis.txt").write_text("x")
    code = main(["demo", "--quick", "--no-figures", "-q", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1 and "not an effprof output" in err and "Traceback" not in err
    assert [p.name for p in out.iterdir()] == ["thesis.txt"]


def test_demo_replaces_its_own_output(tmp_path):
    out = tmp_path / "demo"
    one = (demo.DemoRun("hard_field_road", 3.58, 1),)
    for _ in range(2):
        demo.run_demo(out, length_m=30.0, figures=False, progress=False, runs=one)
        assert json.loads((out / MARKER).read_text())["kind"] == "demo"
    assert leftovers(tmp_path) == []
    (out / "thesis.txt").write_text("x")
    with pytest.raises(OutputRefused):
        demo.run_demo(out, length_m=30.0, figures=False, progress=False, runs=one)
    assert (out / "thesis.txt").exists()


# ---------------------------------------------------------------------------------- batch


def batch(capsys, out: Path, *runs: Path, options: tuple[str, ...] = ()) -> tuple[int, str]:
    code = main(["batch", *map(str, runs), "-o", str(out), *FAST, *options])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def test_batch_refuses_foreign_and_input_folders(capsys, runs, tmp_path):
    before = digest(runs.parent)
    out = tmp_path / "results"
    out.mkdir()
    (out / "thesis.txt").write_text("x")
    code, err = batch(capsys, out, runs / "synthetic-3.6.toml")
    # a refused folder is a usage error for batch (exit 1 would promise a complete table)
    assert code == 2 and str(out) in err and (out / "thesis.txt").read_text() == "x"
    assert sorted(p.name for p in out.iterdir()) == ["thesis.txt"]
    for folder in (runs, runs.parent):
        assert batch(capsys, folder, runs / "synthetic-3.6.toml")[0] == 2
    assert digest(runs.parent) == before


def test_batch_reruns_into_its_own_folder_and_keeps_foreign_run_folders(capsys, runs, tmp_path):
    out = tmp_path / "results"
    assert batch(capsys, out, runs / "synthetic-3.6.toml", runs / "synthetic-5.4.toml")[0] == 0
    assert json.loads((out / MARKER).read_text())["kind"] == "batch"
    (out / "runs" / "synthetic-5.4" / "notes.txt").write_text("mine")
    # changed parameters: both runs are redone; the one whose folder holds a user's file is
    # refused (recorded as an error), the other replaced
    code, err = batch(
        capsys,
        out,
        runs / "synthetic-3.6.toml",
        runs / "synthetic-5.4.toml",
        options=("--dx", "0.025"),
    )
    assert code == 1 and "notes.txt" in err
    assert (out / "runs" / "synthetic-5.4" / "notes.txt").read_text() == "mine"
    assert (out / "runs" / "synthetic-3.6" / "report.json").is_file()
    assert leftovers(out) == [] and leftovers(out / "runs") == []


# ---------------------------------------------------------------------- single output files


def test_validate_csv_and_figure_never_replace_foreign_files(capsys, runs, tmp_path):
    pytest.importorskip("matplotlib")
    FAST = ["--method", "integrate", "-q"]  # noqa: N806 - validate draws no per-run figures
    run = str(runs / "synthetic-3.6.toml")
    thesis = tmp_path / "thesis.txt"
    thesis.write_text("x")
    code = main(["validate", run, "--csv", str(thesis), *FAST])
    assert code == 1 and "not written by effprof" in capsys.readouterr().err
    assert thesis.read_text() == "x"
    before = digest(runs)
    assert main(["validate", run, "--csv", str(runs / "synthetic-3.6.csv"), *FAST]) == 1
    assert digest(runs) == before
    table = tmp_path / "table1.csv"
    figure = tmp_path / "fig"
    for _ in range(2):  # its own files are replaced
        assert main(["validate", run, "--csv", str(table), "--figure", str(figure), *FAST]) == 0
    assert table.read_text().startswith("run,speed_kmh")
    (tmp_path / "photo.png").write_bytes(b"\x89PNG\r\n\x1a\n holiday")
    code = main(["validate", run, "--figure", str(tmp_path / "photo"), *FAST])
    assert code == 1 and (tmp_path / "photo.png").read_bytes().endswith(b"holiday")
    assert leftovers(tmp_path) == [] and "Traceback" not in capsys.readouterr().err


def test_atomic_file_refuses_a_folder_and_an_input(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(OutputRefused, match="not a regular file"):
        with atomic_file(tmp_path / "d"):
            pass
    data = tmp_path / "run.csv"
    data.write_text("a,b\n")
    with pytest.raises(OutputRefused, match="input"):
        with atomic_file(data, inputs=[data]):
            pass
    assert data.read_text() == "a,b\n"


# -------------------------------------------------------------------------------- exports


@pytest.fixture(scope="module")
def estimate_from_files(runs):
    from effprof import pipeline
    from effprof.io import read_run

    run = read_run(runs / "synthetic-3.6.toml", progress=False)
    return pipeline.estimate(run, pipeline.EstimateConfig(method="integrate"))


@pytest.mark.parametrize("suffix", [".csv", ".npz", ".mat", ".crg", ".json", ".parquet"])
def test_save_replaces_only_files_effprof_wrote(estimate_from_files, tmp_path, suffix):
    if suffix == ".parquet":
        pytest.importorskip("pyarrow")
    options = {"track_width_m": 1.8} if suffix == ".crg" else {}
    target = tmp_path / f"profiles{suffix}"
    for _ in range(2):  # written, then its own file replaced
        estimate_from_files.save(target, **options)
        assert target.stat().st_size > 0
    foreign = tmp_path / f"thesis{suffix}"
    foreign.write_bytes(b"four years of work")
    with pytest.raises(OutputRefused, match="not written by effprof"):
        estimate_from_files.save(foreign, **options)
    assert foreign.read_bytes() == b"four years of work"
    assert leftovers(tmp_path) == [] and not [p for p in tmp_path.iterdir() if p.name[0] == "."]


def test_save_never_overwrites_the_input(estimate_from_files, runs):
    data = runs / "synthetic-3.6.csv"
    before = data.read_bytes()
    with pytest.raises(OutputRefused, match="input"):
        estimate_from_files.save(data)
    assert data.read_bytes() == before


def test_export_writers_refuse_foreign_files(estimate_from_files, tmp_path):
    from effprof import export

    for name, write in [
        ("a.crg", lambda p: export.write_crg(estimate_from_files, p, track_width_m=1.8)),
        ("a.mat", lambda p: export.write_mat(estimate_from_files, p)),
        ("a_psd.csv", lambda p: export.write_psd_csv(estimate_from_files, p)),
    ]:
        path = tmp_path / name
        path.write_text("mine")
        with pytest.raises(OutputRefused):
            write(path)
        assert path.read_text() == "mine"
    written = export.write_psd_csv(estimate_from_files, tmp_path / "psd.csv")
    assert export.write_psd_csv(estimate_from_files, tmp_path / "psd.csv") == written


def test_simulate_write_run_replaces_only_its_own_files(tmp_path):
    from effprof.simulate import simulate_run, write_run

    sim = simulate_run(length_m=20.0, seed=1, name="run")
    toml = write_run(sim, tmp_path)
    assert write_run(sim, tmp_path) == toml  # an earlier write_run: replaced
    (tmp_path / "notes.toml").write_text("mine")
    (tmp_path / "logger.npz").write_bytes(b"user data")
    for name, kept in (("notes", "notes.toml"), ("logger", "logger.npz")):
        with pytest.raises(OutputRefused, match="not written by effprof"):
            write_run(sim, tmp_path, name=name)
        assert sorted(p.name for p in tmp_path.iterdir() if p.stem == name) == [kept]
    assert (tmp_path / "notes.toml").read_text() == "mine"
    assert (tmp_path / "logger.npz").read_bytes() == b"user data"
