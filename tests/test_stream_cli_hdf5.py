"""`effprof stream RUN.toml` on an HDF5 run read block by block (h5py dataset slices,
effprof.stream_input.Hdf5Blocks): the same samples and profile as the run read whole, columns
from 1-D, 2-D (channels first) and compound datasets, and clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from streamed import stream_whole

from effprof import io, simulate
from effprof.io.errors import RunError
from effprof.stream_input import RunStream, streams_incrementally

h5py = pytest.importorskip("h5py")

FS = 500.0


@pytest.fixture(scope="module")
def hdf5_run(tmp_path_factory):
    """A simulated run (varying speed) as an HDF5 logger file: time (1-D), the accelerations
    as one 2-D dataset (channels x samples) and the speed as a field of a compound dataset."""
    d = tmp_path_factory.mktemp("h5run")
    sim = simulate.simulate_run(
        "grass_field", speed_kmh=4.0, length_m=90.0, seed=8, fs_hz=FS, speed_variation=0.15
    )
    run = io.read_run(simulate.write_run(sim, d))
    n = run.speed_mps.size
    a = run.accel
    gnss = np.zeros(n, dtype=[("v", "<f8"), ("sats", "<i4")])
    gnss["v"] = run.speed_mps
    gnss["sats"] = 9
    with h5py.File(d / "log.h5", "w") as f:
        f.create_dataset("time", data=np.arange(n) / FS)
        grp = f.create_group("daq")
        grp.create_dataset(
            "accel", data=np.vstack([a["left"], a["right"], a["noise"]]), chunks=(3, 4096)
        )
        f.create_dataset("gnss", data=gnss)
    (d / "run.toml").write_text(
        '[run]\nfile = "log.h5"\ntime_column = "time"\nspeed_column = "gnss.v"\n'
        '[channels]\nleft = "daq/accel_1"\nright = "daq/accel_2"\nnoise = "daq/accel_3"\n'
    )
    return d


def test_hdf5_run_streams_block_by_block_like_the_whole_read(hdf5_run, tmp_path, monkeypatch):
    from effprof.cli import main

    toml = str(hdf5_run / "run.toml")
    assert streams_incrementally(toml, {})
    whole = io.read_run(toml)
    stream = RunStream(toml, {}, block_bytes=1 << 16)
    # the first block's least-squares rate (the batch fits the whole column): equal to rounding
    assert stream.fs_hz == pytest.approx(whole.fs_hz, rel=1e-9)
    blocks = list(stream.blocks())
    assert len(blocks) > 5
    for role in ("left", "right", "noise"):
        np.testing.assert_array_equal(np.concatenate([b[role] for b in blocks]), whole.accel[role])
    np.testing.assert_array_equal(np.concatenate([b["speed"] for b in blocks]), whole.speed_mps)
    # nothing reads the file whole
    monkeypatch.setattr(io, "read_run", None)
    out = tmp_path / "out"
    assert main(["stream", toml, "-o", str(out), "-q"]) == 0
    monkeypatch.undo()
    got = np.loadtxt(out / "profiles.csv", delimiter=",", skiprows=1)
    ref = stream_whole(whole)
    assert got.shape == ref.shape
    np.testing.assert_allclose(got[:, 0], ref[:, 0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(got[:, 1:], ref[:, 1:], rtol=0, atol=1e-4 * np.abs(ref[:, 1:]).max())
    report = json.loads((out / "report.json").read_text())
    assert report["run"]["format"] == "hdf5" and "block by block" in report["run"]["read"]
    assert report["stream"]["n_samples"] == whole.speed_mps.size


def test_hdf5_stream_errors(hdf5_run, tmp_path):
    with h5py.File(hdf5_run / "log.h5", "r") as src, h5py.File(tmp_path / "log.h5", "w") as f:
        f.create_dataset("time", data=src["time"][:-5])  # shorter than the accelerations
        f.create_dataset("daq/accel", data=src["daq/accel"][()])
        f.create_dataset("gnss", data=src["gnss"][()])
    toml = tmp_path / "run.toml"
    toml.write_text((hdf5_run / "run.toml").read_text())
    with pytest.raises(RunError, match="differ in length"):
        RunStream(str(toml), {})
    # a missing column: the batch's message, naming what the file offers
    toml.write_text((hdf5_run / "run.toml").read_text().replace("daq/accel_3", "daq/accel_9"))
    with h5py.File(tmp_path / "log.h5", "w") as f, h5py.File(hdf5_run / "log.h5", "r") as src:
        for name in ("time", "daq/accel", "gnss"):
            f.create_dataset(name, data=src[name][()])
    with pytest.raises(RunError, match="accel_3"):
        RunStream(str(toml), {})
    (tmp_path / "bad.h5").write_bytes(b"not an HDF5 file")
    toml.write_text((hdf5_run / "run.toml").read_text().replace("log.h5", "bad.h5"))
    with pytest.raises(RunError, match="as HDF5"):
        RunStream(str(toml), {})
