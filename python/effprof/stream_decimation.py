"""Block-wise decimation of a stream: the batch's anti-alias FIR (:mod:`effprof.decimation`)
applied chunk by chunk, with its history carried between chunks.

Output sample ``k`` lies at input sample ``k q`` and is the same weighted sum of the input as
:func:`effprof.decimation.decimate` computes for a whole record (the same linear-phase taps,
centred on ``k q``), so away from the stream's two ends the streamed and the batch decimation
agree to rounding. The filter needs ``delay = (taps - 1) / 2`` input samples after ``k q``
before output ``k`` is known: that is the latency it adds. At the ends the input is extended
by its first / last sample (the batch extends by a line through both ends of the record, which
no stream knows); that changes only the first and last ``delay`` input samples' worth of output.

Only the output centres are computed (polyphase: every ``q``-th window), through a strided view
of one work buffer, so a chunk costs ``taps / q`` multiply-adds per input sample and channel and
allocates nothing in the steady state. Extra rows (speed) are carried along unfiltered and
picked at the centres, as the batch takes ``speed[::q]``.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from numpy.lib.stride_tricks import as_strided

from effprof import decimation

__all__ = ["BlockDecimator"]

#: input samples handled per pass through the work buffer (longer chunks go in pieces)
PIECE_SAMPLES = 65536


class BlockDecimator:
    """Decimate ``n_filtered`` channels (FIR) and pick ``n_picked`` more (e.g. speed) by ``q``.

    ``push(block)`` takes a ``(n_filtered + n_picked, m)`` block of the next input samples and
    yields views ``(n_filtered + n_picked, k)`` of the output samples that became known;
    ``flush()`` returns the rest (or None).
    """

    def __init__(self, n_filtered: int, n_picked: int, q: int) -> None:
        if q < 2:
            raise ValueError(f"decimation factor must be at least 2, got {q}")
        self.q = int(q)
        self.taps = np.array(decimation._antialias_fir(self.q))
        self.delay = (self.taps.size - 1) // 2
        self.n_filtered = int(n_filtered)
        self.n_rows = int(n_filtered) + int(n_picked)
        self._hist = self.taps.size - 1
        # the last `_hist` input samples, then the piece being processed
        self._work = np.empty((self.n_rows, self._hist + PIECE_SAMPLES))
        self._out = np.empty((self.n_rows, PIECE_SAMPLES // self.q + 2))
        self._n_in = 0  # input samples taken
        self._next_centre = 0  # input index of the next output sample
        self._flushed = False

    @property
    def n_in(self) -> int:
        return self._n_in

    @property
    def n_out(self) -> int:
        """Output samples produced so far."""
        return self._next_centre // self.q

    def push(self, block: np.ndarray) -> Iterator[np.ndarray]:
        """The output samples that became known, piece by piece: each a view of one buffer,
        valid until the next one is produced (consume it before asking for the next)."""
        if self._flushed:
            raise ValueError("the decimator was flushed")
        for lo in range(0, block.shape[1], PIECE_SAMPLES):
            piece = block[:, lo : lo + PIECE_SAMPLES]
            if self._n_in == 0:
                self._work[:, : self._hist] = piece[:, :1]  # the first sample extended back
            got = self._piece(piece)
            if got is not None:
                yield got

    def flush(self) -> np.ndarray | None:
        """End of the input: the last sample extended forward, the remaining outputs."""
        self._flushed = True
        if self._n_in == 0:
            return None
        last = self._n_in - 1
        pad = np.repeat(self._work[:, self._hist - 1 : self._hist], self.delay, axis=1)
        return self._piece(pad, upto=last)

    def _piece(self, piece: np.ndarray, upto: int | None = None) -> np.ndarray | None:
        m = piece.shape[1]
        h = self._hist
        work = self._work
        work[:, h : h + m] = piece
        start = self._n_in - h  # input index of work[:, 0]
        newest = self._n_in + m - 1
        self._n_in += m
        last_centre = newest - self.delay if upto is None else upto
        result = None
        if last_centre >= self._next_centre:
            k = (last_centre - self._next_centre) // self.q + 1
            s0 = self._next_centre - self.delay - start
            rows = work[: self.n_filtered, s0:]
            item = work.itemsize
            windows = as_strided(
                rows,
                shape=(self.n_filtered, k, self.taps.size),
                strides=(rows.strides[0], self.q * item, item),
                writeable=False,
            )
            out = self._out[:, :k]
            np.matmul(windows, self.taps, out=out[: self.n_filtered])
            centres = s0 + self.delay
            out[self.n_filtered :] = work[
                self.n_filtered :, centres : centres + k * self.q : self.q
            ]
            self._next_centre += k * self.q
            result = out
        # keep the last `h` samples as the next piece's history, row by row: NumPy moves a 1-D
        # slice onto an overlapping one without a temporary (a 2-D assignment copies first)
        for row in work:
            row[:h] = row[m : m + h]
        if upto is not None:
            self._n_in -= m  # the padding is not input
        return result
