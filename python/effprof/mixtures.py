"""Synthetic mixtures for checking blind source separation, and the Amari index that scores one.

Independent, zero-mean, unit-variance, non-Gaussian sources (uniform: sub-Gaussian; Laplace:
super-Gaussian; a sine with a random-walk phase: sub-Gaussian and narrow-band, like a rotating
part's vibration), in turn, mixed by well-conditioned random matrices, optionally changing
abruptly half-way (the case an online separator must track). The tests of
:class:`effprof.StreamSeparator` and ``benches/online_ica.py`` draw their data from here, so that
the benchmark's figures and the tests' thresholds are about the same signals. (It lives in the
package rather than in ``tests/`` because the tests run against the installed package, where
neither ``tests/`` nor ``benches/`` is importable.)
"""

from __future__ import annotations

import numpy as np

__all__ = ["abrupt_change", "amari_index", "independent_sources", "mixture", "random_mixing"]

#: largest condition number of a mixing from :func:`random_mixing` (as a sensor array gives)
MAX_CONDITION = 10.0


def independent_sources(n: int, n_samples: int, seed: int) -> np.ndarray:
    """``n x n_samples`` independent sources: uniform, Laplace, phase-modulated sine, in turn.

    Each row has zero mean and unit variance over the record. The sines of rows 2, 5, 8, ...
    have distinct frequencies (``0.003 + 0.0007 k`` cycles per sample) and independent
    random-walk phases, so that they are independent of one another too.
    """
    if n < 1 or n_samples < 2:
        raise ValueError(f"need n >= 1 sources and n_samples >= 2, got {n} and {n_samples}")
    rng = np.random.default_rng(seed)
    t = np.arange(n_samples)
    rows = []
    for k in range(n):
        if k % 3 == 0:
            rows.append(rng.uniform(-1, 1, n_samples))
        elif k % 3 == 1:
            rows.append(rng.laplace(size=n_samples))
        else:
            phase = rng.normal(0, 0.02, n_samples).cumsum()
            rows.append(np.sin(2 * np.pi * (0.003 + 0.0007 * k) * t + phase))
    s = np.asarray(rows)
    s -= s.mean(axis=1, keepdims=True)
    s /= s.std(axis=1, keepdims=True)
    return s


def random_mixing(n: int, rng: np.random.Generator | int) -> np.ndarray:
    """A random ``n x n`` Gaussian mixing with condition number below :data:`MAX_CONDITION`."""
    rng = np.random.default_rng(rng)
    while True:
        a = rng.normal(size=(n, n))
        if np.linalg.cond(a) < MAX_CONDITION:
            return a


def mixture(
    n: int = 3, n_samples: int = 60_000, seed: int = 0, *, offset: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x, s, a)``: sources ``s``, mixing ``a`` and channels ``x = a s (+ 1, 2, ..., n)``.

    ``offset`` adds a different constant to each channel (as sensors' biases), which a
    separator must remove.
    """
    s = independent_sources(n, n_samples, seed)
    a = random_mixing(n, seed + 1)
    x = a @ s
    if offset:
        x += np.arange(1, n + 1)[:, None]
    return x, s, a


def abrupt_change(
    n: int, half: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(x, s, a1, a2)``: ``2 half`` samples mixed by ``a1`` up to ``half``, by ``a2`` after."""
    rng = np.random.default_rng(seed)
    s = independent_sources(n, 2 * half, seed)
    a1, a2 = random_mixing(n, rng), random_mixing(n, rng)
    x = np.concatenate([a1 @ s[:, :half], a2 @ s[:, half:]], axis=1)
    return x, s, a1, a2


def amari_index(g: np.ndarray) -> float:
    """Amari index of the global matrix ``g = W A`` (0 for a scaled permutation; at most 1).

    ``(sum_i (sum_j |g_ij| / max_j |g_ij| - 1) + the same over columns) / (2 n (n - 1))``
    (Amari, Cichocki & Yang 1996, normalised).
    """
    p = np.abs(np.asarray(g, dtype=float))
    n = p.shape[0]
    if p.ndim != 2 or p.shape[1] != n or n < 2:
        raise ValueError(f"the Amari index needs a square matrix of size >= 2, got {p.shape}")
    rows = (p.sum(axis=1) / p.max(axis=1) - 1).sum()
    cols = (p.sum(axis=0) / p.max(axis=0) - 1).sum()
    return float((rows + cols) / (2 * n * (n - 1)))
