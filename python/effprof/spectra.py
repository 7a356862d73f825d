"""Welch cross-spectra of long records, batched over segments.

``scipy.signal.csd`` / ``welch`` detrend and transform one segment at a time; on an hour of
samples (several thousand segments) that per-segment overhead costs seconds. :func:`csd`
computes the same estimate (Hann window, 50 % overlap, each segment's mean removed, one-sided
density, mean over segments) a block of segments at a time, equal to scipy's up to rounding
(~1e-15 relative). Records of up to :data:`SCIPY_UP_TO_SEGMENTS` segments (about 8 minutes at
the noise estimate's one-second segments) still go through scipy, so their results stay exactly
what they were.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

__all__ = ["csd"]

#: records with at most this many segments are left to scipy.signal.csd
SCIPY_UP_TO_SEGMENTS = 1000
#: segments transformed at once (bounds the scratch memory to a few MB per block)
_BLOCK_BYTES = 1 << 24


def csd(x: np.ndarray, y: np.ndarray, fs: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """``(f, Pxy)``: the cross power spectral density of 1-D ``x`` and ``y`` as
    ``scipy.signal.csd(x, y, fs=fs, nperseg=nperseg)`` gives it (``x is y``: the PSD)."""
    from scipy import signal

    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.ndim != 1 or x.shape != y.shape:
        raise ValueError(f"x and y must be 1-D of one length, got {x.shape} and {y.shape}")
    nperseg = int(nperseg)
    if not 2 <= nperseg <= x.size:
        raise ValueError(f"nperseg must lie in 2..{x.size}, got {nperseg}")
    step = nperseg - nperseg // 2
    n_segments = (x.size - nperseg) // step + 1
    same = x is y
    if n_segments <= SCIPY_UP_TO_SEGMENTS:
        if same:
            f, pxx = signal.welch(x, fs=fs, nperseg=nperseg)
            return f, pxx.astype(np.complex128)
        f, pxy = signal.csd(x, y, fs=fs, nperseg=nperseg)
        return f, pxy
    window = signal.get_window("hann", nperseg)
    segments_x = sliding_window_view(x, nperseg)[::step]
    segments_y = segments_x if same else sliding_window_view(y, nperseg)[::step]
    total = np.zeros(nperseg // 2 + 1, dtype=np.complex128)
    block = max(1, _BLOCK_BYTES // (8 * nperseg))
    for start in range(0, n_segments, block):
        fx = _transform(segments_x[start : start + block], window)
        if same:
            total += np.einsum("ij,ij->j", fx.conj(), fx)
        else:
            total += np.einsum(
                "ij,ij->j", fx.conj(), _transform(segments_y[start : start + block], window)
            )
    pxy = total / n_segments / (fs * float(np.sum(window**2)))
    if nperseg % 2:
        pxy[1:] *= 2
    else:
        pxy[1:-1] *= 2
    return np.fft.rfftfreq(nperseg, 1.0 / fs), pxy


def _transform(segments: np.ndarray, window: np.ndarray) -> np.ndarray:
    centred = segments - segments.mean(axis=1, keepdims=True)
    centred *= window
    return np.fft.rfft(centred, axis=1)
