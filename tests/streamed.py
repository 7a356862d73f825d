"""The reference the stream CLI tests compare against: a run read whole, then streamed."""

from __future__ import annotations

import numpy as np

from effprof.streaming import StreamEstimator


def stream_whole(run, step: int = 65536) -> np.ndarray:
    """Columns distance_m, left_m, right_m of ``run`` (read whole) pushed through a
    StreamEstimator in chunks of ``step`` samples: what `effprof stream` did before it read
    runs block by block."""
    est = StreamEstimator(sample_rate_hz=run.fs_hz, vehicle=run.vehicle)
    a, v = run.accel, run.speed_mps
    blocks = [
        est.push(a["left"][i : i + step], a["right"][i : i + step], a["noise"][i : i + step],
                 speed=v[i : i + step])
        for i in range(0, v.size, step)
    ] + [est.flush()]  # fmt: skip
    return np.column_stack(
        [
            np.concatenate([getattr(b, f) for b in blocks])
            for f in ("distance_m", "left_m", "right_m")
        ]
    )
