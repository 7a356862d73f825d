"""Hypothesis strategies and data generators for the RobustICA tests (all in one place).

Test data are well-conditioned random mixtures of continuous non-Gaussian sources, so that the
separation problem is well posed and comparisons between implementations are meaningful:
  * sources are drawn from continuous distributions (no ties between candidate steps, no
    duplicated samples) with clearly non-zero kurtosis;
  * mixing matrices have singular values in [1, 3] (condition number ≤ 3).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from hypothesis import strategies as st

SUB_GAUSSIAN = ("uniform", "sine", "arcsine")
SUPER_GAUSSIAN = ("laplace", "student5", "exponential")
LAYOUTS = ("C", "F", "transposed", "negative", "strided")


def source_signal(rng: np.random.Generator, kind: str, n_samples: int) -> np.ndarray:
    """One real source of unit variance from a named distribution."""
    if kind == "uniform":  # kurtosis -1.2
        s = rng.uniform(-1.0, 1.0, n_samples)
    elif kind == "sine":  # kurtosis -1.5; random frequency and phase
        s = np.sin(2 * np.pi * rng.uniform(0.01, 0.2) * np.arange(n_samples) + rng.uniform(0, 6))
    elif kind == "arcsine":  # kurtosis -1.5, i.i.d.
        s = np.cos(rng.uniform(0.0, 2 * np.pi, n_samples))
    elif kind == "laplace":  # kurtosis +3
        s = rng.laplace(size=n_samples)
    elif kind == "student5":  # kurtosis +6
        s = rng.standard_t(5, size=n_samples)
    elif kind == "exponential":  # kurtosis +6, skewed
        s = rng.exponential(size=n_samples)
    else:
        raise ValueError(kind)
    s = s - s.mean()
    return s / s.std()


def sources(rng: np.random.Generator, kinds, n_samples: int, complex_: bool) -> np.ndarray:
    """Independent sources, one per kind; complex ones have independent real/imag parts."""
    rows = []
    for kind in kinds:
        s = source_signal(rng, kind, n_samples)
        if complex_:
            s = (s + 1j * source_signal(rng, kind, n_samples)) / np.sqrt(2)
        rows.append(s)
    return np.vstack(rows)


def well_conditioned_matrix(rng: np.random.Generator, n: int, complex_: bool) -> np.ndarray:
    """Random n × n matrix with singular values in [1, 3]."""

    def unitary() -> np.ndarray:
        a = rng.standard_normal((n, n))
        if complex_:
            a = a + 1j * rng.standard_normal((n, n))
        q, r = np.linalg.qr(a)
        return q * (np.diag(r) / np.abs(np.diag(r)))

    return unitary() @ np.diag(rng.uniform(1.0, 3.0, n)) @ unitary()


def amari_index(gain: np.ndarray) -> float:
    """Amari performance index of the global matrix ``W A`` (0 for perfect separation)."""
    p = np.abs(gain)
    n = p.shape[0]
    rows = np.sum(p / p.max(axis=1, keepdims=True), axis=1) - 1
    cols = np.sum(p / p.max(axis=0, keepdims=True), axis=0) - 1
    return float((rows.sum() + cols.sum()) / (2 * n * (n - 1)))


def with_layout(x: np.ndarray, layout: str) -> np.ndarray:
    """The same values as ``x`` (n × T) in another memory layout (a view where possible)."""
    if layout == "C":
        return np.ascontiguousarray(x)
    if layout == "F":
        return np.asfortranarray(x)
    if layout == "transposed":  # a (T, n) C-order array, transposed: F-order view
        return np.ascontiguousarray(x.T).T
    if layout == "negative":  # both strides negative
        return np.ascontiguousarray(x[::-1, ::-1])[::-1, ::-1]
    if layout == "strided":  # non-unit sample stride inside a larger buffer
        buffer = np.zeros((x.shape[0] + 1, 2 * x.shape[1]), dtype=x.dtype)
        buffer[1:, ::2] = x
        return buffer[1:, ::2]
    raise ValueError(layout)


@dataclass
class Mixture:
    """A mixing problem: observations ``x = a @ s`` (``n × T``) and its parts."""

    x: np.ndarray
    s: np.ndarray
    a: np.ndarray
    kinds: tuple[str, ...]
    seed: int
    options: dict = field(default_factory=dict)

    def __repr__(self) -> str:  # short, for hypothesis' falsifying-example report
        return (
            f"Mixture(shape={self.x.shape}, dtype={self.x.dtype}, kinds={self.kinds}, "
            f"seed={self.seed}, strides={self.x.strides}, options={self.options})"
        )


def make_mixture(seed: int, n: int, n_samples: int, complex_: bool = False, kinds=None) -> Mixture:
    rng = np.random.default_rng(seed)
    if kinds is None:
        kinds = tuple(rng.choice(SUB_GAUSSIAN + SUPER_GAUSSIAN, size=n))
    s = sources(rng, kinds, n_samples, complex_)
    a = well_conditioned_matrix(rng, n, complex_)
    return Mixture(x=a @ s, s=s, a=a, kinds=tuple(str(k) for k in kinds), seed=seed)


@st.composite
def sample_counts(draw, n: int, large: int = 20000) -> int:
    """Mostly small sample counts (fast), sometimes up to ``large``."""
    bucket = draw(st.integers(0, 9))
    if bucket == 0:  # barely more samples than channels
        return draw(st.integers(n + 2, n + 10))
    if bucket <= 6:
        return draw(st.integers(max(n + 2, 8 * n), 400))
    if bucket <= 8:
        return draw(st.integers(400, min(4000, large)))
    return draw(st.integers(min(4000, large), large))


@st.composite
def mixtures(draw, n=None, complex_=None, large: int = 20000) -> Mixture:
    """Random well-conditioned mixtures, any dtype (32/64-bit) and memory layout.

    ``n`` and ``complex_`` are strategies (default: 1 to 12 channels, real or complex).
    """
    n_channels = draw(st.integers(1, 12) if n is None else n)
    is_complex = draw(st.booleans() if complex_ is None else complex_)
    n_samples = draw(sample_counts(n_channels, large))
    seed = draw(st.integers(0, 2**32 - 1))
    mixture = make_mixture(seed, n_channels, n_samples, is_complex)
    single = draw(st.booleans())
    if single:
        mixture.x = mixture.x.astype(np.complex64 if is_complex else np.float32)
    mixture.x = with_layout(mixture.x, draw(st.sampled_from(LAYOUTS)))
    return mixture


@st.composite
def robustica_options(draw, n: int, complex_: bool) -> dict:
    """Every option combination of robustica() valid for ``n`` channels."""
    prewhiten = draw(st.booleans())
    deflation = draw(st.sampled_from(("orthogonalization", "regression")))
    dimred = deflation == "regression" and draw(st.booleans())
    n_sources = draw(st.one_of(st.none(), st.integers(1, n)))
    k = n if n_sources is None else n_sources
    kurtsign = draw(
        st.one_of(st.none(), st.lists(st.sampled_from((-1, 0, 1)), min_size=k, max_size=k))
    )
    options = {
        "n_sources": n_sources,
        "prewhiten": prewhiten,
        "deflation": deflation,
        "dimred": dimred,
        "kurtsign": kurtsign,
    }
    if draw(st.booleans()):
        dim = k if prewhiten else n
        rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
        w_init = rng.standard_normal((dim, k))
        if complex_:
            w_init = w_init + 1j * rng.standard_normal((dim, k))
        options["w_init"] = w_init
    return options
