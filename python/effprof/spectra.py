"""Welch cross-spectra of long records, batched over segments.

``scipy.signal.csd`` / ``welch`` detrend and transform one segment at a time; on an hour of
samples (several thousand segments) that per-segment overhead costs seconds. :func:`csd`
computes the same estimate (Hann window, 50 % overlap, each segment's mean removed, one-sided
density, mean over segments) a block of segments at a time, equal to scipy's up to rounding
(~1e-15 relative). Records of up to :data:`SCIPY_UP_TO_SEGMENTS` segments (about 8 minutes at
the noise estimate's one-second segments) still go through scipy, so their results stay exactly
what they were. :func:`welch_rows` is the PSD of each row of a 2-D array at once (the
per-stretch roughness of a long record: hundreds of short records of one length).
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

__all__ = ["csd", "welch_rows"]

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


def welch_rows(rows: np.ndarray, fs: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """``(f, Pxx)``: ``scipy.signal.welch(row, fs=fs, nperseg=nperseg, detrend="linear")`` of
    each row of 2-D ``rows`` (Hann window, 50 % overlap, one-sided density), equal to it up
    to rounding; the linear detrend is the closed-form least-squares line of each segment."""
    from scipy import signal

    rows = np.asarray(rows, dtype=np.float64)
    nperseg = int(nperseg)
    if rows.ndim != 2 or not 2 <= nperseg <= rows.shape[1]:
        raise ValueError(f"need 2-D rows of at least nperseg = {nperseg} samples, got {rows.shape}")
    step = nperseg - nperseg // 2
    segments = sliding_window_view(rows, nperseg, axis=1)[:, ::step]
    t = np.arange(nperseg, dtype=np.float64)
    t -= t.mean()
    centred = segments - segments.mean(axis=2, keepdims=True)
    slope = centred @ t / float(t @ t)
    centred -= slope[..., None] * t
    window = signal.get_window("hann", nperseg)
    centred *= window
    spectrum = np.fft.rfft(centred, axis=2)
    power = (spectrum.real**2 + spectrum.imag**2).mean(axis=1)
    power /= fs * float(np.sum(window**2))
    if nperseg % 2:
        power[:, 1:] *= 2
    else:
        power[:, 1:-1] *= 2
    return np.fft.rfftfreq(nperseg, 1.0 / fs), power
