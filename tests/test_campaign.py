"""Measurement campaigns (``effprof batch MANIFEST.csv``): local processes and a Dask cluster
give identical tables, failing and crashing runs are recorded while the others carry on, killed
workers lose no result, reruns skip current results and redo changed or failed ones.

The campaign: 16 short simulated runs (20 m at 200 Hz, two terrains, two speeds) plus corrupt
ones (missing data file, truncated data, a channel the data lacks, invalid TOML) and one run
listed twice: 21 rows in a shuffled manifest order with metadata. The tests that kill workers or
interrupt a batch use a few of these runs: what they check does not depend on the count.
"""

from __future__ import annotations

import csv
import json
import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from effprof.campaign import run_campaign
from effprof.campaign.manifest import is_manifest
from effprof.campaign.task import RunJob, RunOutcome, process_run
from effprof.cli import main

N_GOOD = 16
CORRUPT = ("missing-data", "truncated", "no-channel", "bad-toml")
# every server a test cluster starts listens on loopback only (its dashboard too: with None,
# distributed still serves it, on port 8787 that concurrent test runs would share)
LOOPBACK_ANY_PORT = "127.0.0.1:0"
# the native thread pools a worker limits (tests that run a task in this process restore them)
THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "RAYON_NUM_THREADS",
)


def _simulate(directory: Path, index: int) -> Path:
    from effprof import simulate

    field = ("road", "grass")[index % 2]
    speed = (3.0, 5.0)[(index // 2) % 2]
    sim = simulate.simulate_run(
        "hard_field_road" if field == "road" else "grass_field",
        speed_kmh=speed,
        length_m=20.0,
        seed=index,
        fs_hz=200.0,
        name=f"r{index:02d}",
    )
    return simulate.write_run(sim, directory, fmt="npz")


def _write_corrupt(directory: Path, good: Path) -> None:
    data = good.with_suffix(".npz")

    def description(name: str, *changes: tuple[str, str]) -> None:
        text = good.read_text().replace(f'name = "{good.stem}"', f'name = "{name}"')
        for old, new in changes:
            text = text.replace(old, new)
        (directory / f"{name}.toml").write_text(text)

    description("missing-data", (data.name, "absent.npz"))
    (directory / "truncated.npz").write_bytes(data.read_bytes()[:300])
    description("truncated", (data.name, "truncated.npz"))
    description("no-channel", ('"acc_left"', '"acc_front_left"'))
    (directory / "bad-toml.toml").write_text("[run\nfile = ")


def _manifest(path: Path, entries: list[tuple[str, str, str, str]]) -> Path:
    with open(path, "w", newline="") as out:
        writer = csv.writer(out)
        writer.writerow(["run", "field", "speed_kmh", "repeat"])
        writer.writerows(entries)
    return path


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("campaign")
    runs = root / "runs"
    runs.mkdir()
    entries = []
    for i in range(N_GOOD):
        toml = _simulate(runs, i)
        entries.append(
            (f"runs/{toml.name}", ("road", "grass")[i % 2], ("3", "5")[(i // 2) % 2], str(i // 4))
        )
    _write_corrupt(runs, runs / "r00.toml")
    entries += [(f"runs/{name}.toml", "road", "3", "0") for name in CORRUPT]
    entries.append(("runs/r00.toml", "road", "3", "again"))  # the same run listed twice
    # manifest order is neither alphabetical nor the order runs finish in
    order = [(5 * k + 3) % len(entries) for k in range(len(entries))]
    assert sorted(order) == list(range(len(entries)))
    entries = [entries[k] for k in order]
    manifest = _manifest(root / "campaign.csv", entries)
    return {"root": root, "manifest": manifest, "entries": entries}


def _table(out: Path) -> list[dict[str, str]]:
    with open(out / "campaign.csv", newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def local(campaign) -> dict:
    """The campaign through the CLI with 2 local workers."""
    out = campaign["root"] / "out-local"
    code = main(
        [
            "batch",
            str(campaign["manifest"]),
            "-o",
            str(out),
            "--workers",
            "2",
            "--no-figures",
            "--group-by",
            "field,speed_kmh",
            "-q",
        ]
    )
    return {"out": out, "code": code, "table": _table(out)}


def test_local_campaign_table(campaign, local):
    table = local["table"]
    assert local["code"] == 1  # some runs failed; the table is complete all the same
    assert [r["run"] for r in table] == [e[0] for e in campaign["entries"]]
    assert [r["field"] for r in table] == [e[1] for e in campaign["entries"]]
    by_name = {Path(r["run"]).stem: r for r in table}
    for name in CORRUPT:
        assert by_name[name]["status"] == "error" and by_name[name]["error"], name
        assert by_name[name]["left_rms_m"] == ""
    assert "absent.npz" in by_name["missing-data"]["error"]
    assert "acc_front_left" in by_name["no-channel"]["error"]
    assert "TOML" in by_name["bad-toml"]["error"]
    good = [r for r in table if r["status"] == "ok"]
    assert len(good) == N_GOOD + 1 and all(r["error"] == "" for r in good)
    twice = [r for r in table if r["run"] == "runs/r00.toml"]
    assert sorted(r["output"] for r in twice) == ["runs/r00", "runs/r00-2"]
    assert sorted(r["repeat"] for r in twice) == ["0", "again"]
    for row in good:
        assert float(row["left_rms_m"]) > 0 and row["right_iso_class"] in "ABCDEFGH"
        assert 0 < float(row["left_rmse_m"]) < 0.05 and float(row["right_correlation"]) > 0.5
        run_dir = local["out"] / row["output"]
        assert {p.name for p in run_dir.iterdir()} >= {
            "profiles.csv",
            "profiles.npz",
            "report.json",
        }
    document = json.loads((local["out"] / "campaign.json").read_text())
    assert document["counts"] == {"ok": N_GOOD + 1, "error": len(CORRUPT)}
    assert document["complete"] and document["group_by"] == ["field", "speed_kmh"]
    summary = _table_file(local["out"] / "campaign-summary.csv")
    assert {(r["field"], r["speed_kmh"], r["track"]) for r in summary} == {
        (f, s, t) for f in ("road", "grass") for s in ("3", "5") for t in ("left", "right")
    }
    assert sum(int(r["runs"]) for r in summary if r["track"] == "left") == N_GOOD + 1


def _table_file(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_run_folder_is_what_estimate_writes(campaign, local, tmp_path):
    row = next(r for r in local["table"] if r["status"] == "ok")
    toml = campaign["manifest"].parent / row["run"]
    assert main(["estimate", str(toml), "-o", str(tmp_path / "one"), "--no-figures", "-q"]) == 0
    ours = local["out"] / row["output"]
    assert sorted(p.name for p in ours.iterdir()) == sorted(
        p.name for p in (tmp_path / "one").iterdir()
    )
    assert (ours / "profiles.csv").read_bytes() == (tmp_path / "one" / "profiles.csv").read_bytes()


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        processes=True,
        threads_per_worker=1,
        host="127.0.0.1",
        dashboard_address=LOOPBACK_ANY_PORT,
    ) as local_cluster:
        with distributed.Client(local_cluster, set_as_default=False) as client:
            yield local_cluster, client


def test_dask_table_identical_even_when_a_worker_is_killed(campaign, local, cluster, tmp_path):
    local_cluster, client = cluster
    out = tmp_path / "out-dask"
    killed = []

    def kill_a_worker(outcome: RunOutcome) -> None:
        if len(killed) == 0 and outcome.status == "ok":
            pid = next(iter(client.run(os.getpid).values()))
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    result = run_campaign(
        campaign["manifest"],
        out,
        scheduler=local_cluster.scheduler_address,
        figures=False,
        group_by=["field", "speed_kmh"],
        on_outcome=kill_a_worker,
    )
    assert killed, "no worker was killed"
    assert result.exit_code == 1 and result.processed == N_GOOD + 1 + len(CORRUPT)
    assert (out / "campaign.csv").read_bytes() == (local["out"] / "campaign.csv").read_bytes()
    summary = "campaign-summary.csv"
    assert (out / summary).read_bytes() == (local["out"] / summary).read_bytes()


def _subset(campaign, directory: Path, names: list[str]) -> Path:
    """A manifest of some runs; its run files are copied next to it (so they can change)."""
    directory.mkdir()
    (directory / "runs").mkdir()
    entries = []
    for entry in campaign["entries"]:
        stem = Path(entry[0]).stem
        if stem in names:
            for source in (campaign["root"] / "runs").glob(f"{stem}.*"):
                shutil.copy2(source, directory / "runs" / source.name)
            entries.append(entry)
    return _manifest(directory / "campaign.csv", entries)


def crash_on_r03(job: RunJob) -> RunOutcome:
    """A task whose worker process dies on one run (as a crash in native code would)."""
    if job.location.endswith("r03.toml"):
        os.kill(os.getpid(), signal.SIGKILL)
    return process_run(job)


def test_a_worker_killed_mid_batch_loses_no_result(campaign, local, tmp_path):
    names = [f"r{i:02d}" for i in range(5)]
    manifest = _subset(campaign, tmp_path / "c", names)
    killed = []

    def kill_a_worker(outcome: RunOutcome) -> None:
        workers = [p for p in multiprocessing.active_children() if p.is_alive()]
        if not killed and workers:
            os.kill(workers[0].pid, signal.SIGKILL)
            killed.append(workers[0].pid)

    result = run_campaign(
        manifest, tmp_path / "out", workers=2, figures=False, on_outcome=kill_a_worker
    )
    assert killed
    rows = _table(tmp_path / "out")
    assert len(rows) == len(names) + 1  # r00 is listed twice
    assert result.exit_code == 0 and result.counts == {"ok": len(rows)}
    reference = {(r["run"], r["repeat"]): r for r in local["table"]}
    for row in rows:
        assert row == reference[row["run"], row["repeat"]]


def test_a_run_that_kills_its_worker_is_recorded_and_the_others_carry_on(campaign, local, tmp_path):
    # separate from the external kill above: a kill landing on the crashing run's lone retry
    # would (correctly) record a second run as crashed, which makes the counts timing-dependent
    names = [f"r{i:02d}" for i in range(5)]
    manifest = _subset(campaign, tmp_path / "c", names)
    result = run_campaign(manifest, tmp_path / "out", workers=2, figures=False, task=crash_on_r03)
    rows = _table(tmp_path / "out")
    assert len(rows) == len(names) + 1  # r00 is listed twice
    assert result.exit_code == 1 and result.counts == {"ok": len(rows) - 1, "error": 1}
    reference = {(r["run"], r["repeat"]): r for r in local["table"]}
    for row in rows:
        if row["run"].endswith("r03.toml"):
            assert row["status"] == "error" and "worker process died" in row["error"]
        else:
            assert row == reference[row["run"], row["repeat"]]


def test_rerun_skips_finished_runs(campaign, local):
    """The module's campaign again: the finished runs are kept, the failed ones retried."""
    before = (local["out"] / "campaign.csv").read_bytes()
    stamps = {p: p.stat().st_mtime_ns for p in (local["out"] / "runs").rglob("*")}
    result = run_campaign(
        campaign["manifest"],
        local["out"],
        workers=1,  # only the failed runs are processed again
        figures=False,
        group_by=["field", "speed_kmh"],
    )
    assert result.skipped == N_GOOD + 1 and result.processed == len(CORRUPT)
    assert {p: p.stat().st_mtime_ns for p in (local["out"] / "runs").rglob("*")} == stamps
    assert (local["out"] / "campaign.csv").read_bytes() == before
    journal = json.loads((local["out"] / "campaign.json").read_text())
    assert journal["counts"] == {"ok": N_GOOD + 1, "error": len(CORRUPT)}


def test_changed_inputs_and_parameters_rerun(campaign, tmp_path, capsys):
    manifest = _subset(campaign, tmp_path / "c", ["r05", "r06", "truncated"])
    out = tmp_path / "out"
    first = run_campaign(manifest, out, workers=1, figures=False)
    assert first.processed == 3 and first.counts == {"ok": 2, "error": 1}

    # changed input bytes: that run; a repaired run: retried, now ok; r05 untouched
    data = manifest.parent / "runs" / "r06.npz"
    data.write_bytes(data.read_bytes() + b"\0")  # npz readers ignore trailing bytes
    shutil.copy2(manifest.parent / "runs" / "r05.npz", manifest.parent / "runs" / "truncated.npz")
    changed = run_campaign(manifest, out, workers=1, figures=False)
    assert changed.skipped == 1 and changed.processed == 2 and changed.exit_code == 0

    # changed parameters: everything, through the command line (exit 0: all ok)
    argv = ["batch", str(manifest), "-o", str(out), "--no-figures", "--dx", "0.025", "--workers"]
    assert main([*argv, "1", "-q"]) == 0
    document = json.loads((out / "campaign.json").read_text())
    assert document["parameters"]["dx_m"] == 0.025 and document["complete"]
    journal = [json.loads(line) for line in (out / "journal.jsonl").read_text().splitlines()]
    assert len(journal) == 3 and len({e["params"] for e in journal}) == 1
    assert {e["name"] for e in journal} == {"r05", "r06", "truncated"}
    capsys.readouterr()


def _processes_in_group(group: int) -> list[int]:
    """Live (not zombie) processes of a process group, from /proc."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rpartition(")")[2].split()
        except OSError:  # the process ended meanwhile
            continue
        if int(fields[2]) == group and fields[0] != "Z":
            found.append(int(stat.parent.name))
    return found


def _described(pids: list[int]) -> str:
    """Each process's command line, so that a failure says which processes it saw."""
    lines = []
    for pid in pids:
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            cmdline = "(ended)"
        lines.append(f"{pid}: {cmdline.strip()}")
    return "; ".join(lines) or "none"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_ctrl_c_stops_every_worker_and_the_batch_resumes(campaign, local, tmp_path):
    """A real SIGINT to ``effprof batch``'s process group (what Ctrl-C in a terminal sends)."""
    manifest = _subset(campaign, tmp_path / "c", [f"r{i:02d}" for i in range(6)])
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "effprof.cli", "batch", str(manifest), "-o", str(out)]
    batch = subprocess.Popen(
        [*argv, "--workers", "2", "--no-figures", "-q"],
        start_new_session=True,  # its own process group, as a terminal's foreground job
        # with Ctrl-C at its default disposition, as in a terminal: a test run started in the
        # background (`pytest &`) ignores SIGINT, and a child inherits that through exec
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        journal = out / "journal.jsonl"
        deadline = time.monotonic() + 120
        while not (journal.is_file() and journal.read_text().strip()):
            assert batch.poll() is None, batch.communicate()
            assert time.monotonic() < deadline, "no run finished within 120 s"
            time.sleep(0.02)
        group = _processes_in_group(batch.pid)
        assert len(group) >= 3, _described(group)  # effprof and its two workers
        os.killpg(batch.pid, signal.SIGINT)
        _, stderr = batch.communicate(timeout=60)
    finally:
        if batch.poll() is None:
            os.killpg(batch.pid, signal.SIGKILL)
            batch.wait()
    assert batch.returncode == 130, stderr
    assert "rerun the same command to resume" in stderr and "Traceback" not in stderr, stderr
    deadline = time.monotonic() + 10
    while _processes_in_group(batch.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = _processes_in_group(batch.pid)
    assert left == [], f"a process outlived the batch: {_described(left)}"

    # consistent: every finished run is in the table, the journal and a complete folder
    rows = _table(out)
    finished = [r for r in rows if r["status"] == "ok"]
    said = f"statuses {[r['status'] for r in rows]}; stderr: {stderr}"
    assert finished and len(finished) < len(rows), said
    assert {r["status"] for r in rows} == {"ok", "pending"}, said
    journal_entries = [json.loads(line) for line in journal.read_text().splitlines()]
    assert sorted(e["name"] for e in journal_entries if e["status"] == "ok") == sorted(
        Path(r["output"]).name for r in finished
    )
    reference = {(r["run"], r["repeat"]): r for r in local["table"]}
    for row in finished:
        assert row == reference[row["run"], row["repeat"]]
        assert {"profiles.csv", "report.json"} <= {p.name for p in (out / row["output"]).iterdir()}
    assert not [p.name for p in (out / "runs").iterdir() if p.name.startswith(".")]
    assert not json.loads((out / "campaign.json").read_text())["complete"]

    resumed = run_campaign(manifest, out, workers=1, figures=False)
    assert resumed.skipped == len(finished) and resumed.processed == len(rows) - len(finished)
    assert resumed.exit_code == 0
    assert [dict(r) for r in _table(out)] == [reference[r["run"], r["repeat"]] for r in rows]


def test_summary_figures(local, tmp_path):
    pytest.importorskip("matplotlib")
    from effprof.campaign import summary

    rows = [dict(r) for r in local["table"]]
    grouped = summary.grouped(rows, ["field", "speed_kmh"])
    paths = summary.write_figures(tmp_path, rows, grouped, ["field", "speed_kmh"], ("png",))
    assert paths == ["figures/roughness_by_group.png", "figures/rmse_by_speed.png"]
    for path in paths:
        assert (tmp_path / path).stat().st_size > 10_000


def test_runs_read_through_urls(campaign, local, monkeypatch):
    """A worker reads a run from a URL (fsspec): the same outcome as from the path."""
    pytest.importorskip("fsspec")
    from effprof.campaign import inputs

    for name in THREAD_VARIABLES:
        monkeypatch.setenv(name, os.environ.get(name, ""))
    path = campaign["root"] / "runs" / "r07.toml"
    url = path.as_uri()
    assert inputs.is_url(url) and not inputs.is_url(str(path))
    assert inputs.fingerprint(url) != inputs.fingerprint(str(path))  # the location counts too
    assert inputs.data_location(url) == (campaign["root"] / "runs" / "r07.npz").as_uri()
    outcome = process_run(RunJob(0, url, figures=False))
    assert outcome.status == "ok", outcome.error
    row = next(r for r in local["table"] if r["run"] == "runs/r07.toml")
    assert repr(outcome.values["left_rms_m"]) == row["left_rms_m"]
    report = json.loads(outcome.files["report.json"])
    assert report["run"]["file"] == (campaign["root"] / "runs" / "r07.npz").as_uri()


def test_each_runs_estimate_section_applies_under_the_fixed_options(
    campaign, tmp_path, monkeypatch
):
    for name in THREAD_VARIABLES:
        monkeypatch.setenv(name, os.environ.get(name, ""))
    source = campaign["root"] / "runs" / "r07.toml"
    data = source.with_suffix(".npz")
    toml = tmp_path / "r07.toml"
    toml.write_text(
        source.read_text().replace('"r07.npz"', json.dumps(str(data)))
        + '\n[estimate]\ndx_m = 0.025\nmethod = "integrate"\n'
    )
    own = process_run(RunJob(0, str(toml), figures=False))
    fixed = process_run(RunJob(0, str(toml), config={"dx_m": 0.03}, figures=False))
    for outcome, dx in ((own, 0.025), (fixed, 0.03)):
        assert outcome.status == "ok", outcome.error
        parameters = json.loads(outcome.files["report.json"])["parameters"]
        assert parameters["dx_m"] == dx and parameters["method"] == "integrate"


def test_a_manifest_on_an_fsspec_filesystem(campaign, local, tmp_path, monkeypatch):
    """Manifest, run descriptions and data behind ``memory://`` URLs (an fsspec filesystem that
    is not the local one), processed on an in-process Dask cluster (which shares that memory):
    the same rows as from local paths, and reports naming the URLs."""
    fsspec = pytest.importorskip("fsspec")
    distributed = pytest.importorskip("distributed")
    for name in THREAD_VARIABLES:
        monkeypatch.setenv(name, os.environ.get(name, ""))
    names = ["r05", "r06", "no-channel"]
    memory = fsspec.filesystem("memory")
    root = f"/effprof-campaign-{os.getpid()}"
    for source in (campaign["root"] / "runs").iterdir():
        memory.pipe(f"{root}/runs/{source.name}", source.read_bytes())
    entries = [e for e in campaign["entries"] if Path(e[0]).stem in names]
    text = "run,field,speed_kmh,repeat\n" + "".join(",".join(e) + "\n" for e in entries)
    memory.pipe(f"{root}/campaign.csv", text.encode())
    out = tmp_path / "out"
    try:
        with (
            distributed.LocalCluster(
                n_workers=1,
                processes=False,
                threads_per_worker=1,
                protocol="tcp://",
                host="127.0.0.1",
                dashboard_address=LOOPBACK_ANY_PORT,
            ) as in_process,
            distributed.Client(in_process, set_as_default=False) as client,
        ):
            result = run_campaign(
                f"memory://{root}/campaign.csv", out, scheduler=client, figures=False
            )
    finally:
        memory.rm(root, recursive=True)
    assert result.counts == {"ok": 2, "error": 1}
    reference = {(r["run"], r["repeat"]): r for r in local["table"]}
    for row in _table(out):
        if row["status"] == "error":  # its message names the downloaded copy, not the path
            assert "acc_front_left" in row["error"], row
            continue
        assert row == reference[row["run"], row["repeat"]]
        report = json.loads((out / row["output"] / "report.json").read_text())
        assert report["run"]["file"] == f"memory://{root}/runs/{Path(row['run']).stem}.npz"


# ------------------------------------------------------------------------- usage, exit 2


def test_usage_errors_exit_2_and_touch_nothing(campaign, tmp_path, capsys):
    manifest = str(campaign["manifest"])
    user = tmp_path / "mine"
    user.mkdir()
    (user / "notes.txt").write_text("keep me")
    no_run = tmp_path / "no-run.csv"
    no_run.write_text("file,field\nruns/r00.toml,road\n")
    cases = [
        (["batch", manifest, "-o", str(user)], "not an effprof batch folder"),
        (["batch", manifest, "-o", str(tmp_path / "o"), "--group-by", "tyre"], "tyre"),
        (["batch", manifest, "-o", str(tmp_path / "o"), "--workers", "0"], "at least 1"),
        (
            ["batch", manifest, "-o", str(tmp_path / "o"), "--workers", "2", "--scheduler", "x"],
            "--workers",
        ),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        assert message in capsys.readouterr().err, argv
    assert sorted(p.name for p in user.iterdir()) == ["notes.txt"]
    assert (user / "notes.txt").read_text() == "keep me"
    assert not (tmp_path / "o").exists()
    # a .csv without a 'run' column is a data file, not a manifest
    assert is_manifest(manifest) and not is_manifest(str(no_run))


def test_scheduler_without_dask_names_the_extra(campaign, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    argv = ["batch", str(campaign["manifest"]), "-o", str(tmp_path / "o"), "--scheduler", "x"]
    assert main(argv) == 2
    assert "pip install 'effprof[dask]'" in capsys.readouterr().err
