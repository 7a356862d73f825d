"""Synthetic terrain profiles for two parallel wheel tracks.

Profiles are made by spectral synthesis on a uniform distance grid: every Fourier coefficient
has the amplitude of the requested one-sided PSD ``G(n) = C n^-W`` (so each track's periodogram
*is* the target spectrum, no periodogram scatter) and a random phase. The right track's phases
differ from the left's by a wrapped-normal random angle whose spread is set by the requested
left/right coherence, so the two tracks are strongly coherent at long wavelengths and
independent at short ones. An optional amplitude adjustment (iterated amplitude-adjusted
Fourier transform) then gives the heights a sub-Gaussian, bounded distribution like tilled or
grassed fields while the final spectral step restores the requested PSD exactly.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike
from scipy import fft as sp_fft
from scipy import integrate, optimize, signal, special

__all__ = [
    "Stretch",
    "apply_stretches",
    "ISO8608_CLASS_MEANS_M3",
    "ISO8608_N0_CPM",
    "TerrainSpec",
    "TerrainProfiles",
    "coherence_function",
    "synthesize_terrain",
    "roughness_summary",
    "tanh_excess_kurtosis",
]

#: ISO 8608 reference spatial frequency, cycles/m.
ISO8608_N0_CPM = 0.1
#: Geometric class means of Gd(n0) in m³ (w = 2).
ISO8608_CLASS_MEANS_M3 = {c: 16e-6 * 4.0**i for i, c in enumerate("ABCDEFGH")}

_COHERENCE_MODELS = ("isotropic", "exponential", "none", "full")
_STRETCH_KINDS = ("potholes", "tramline", "rough")


@dataclass(frozen=True)
class Stretch:
    """A non-stationary, non-Gaussian stretch laid onto the synthesised tracks.

    ``kind``:

    * ``"potholes"``: cos²-shaped holes of length ``length_m`` and depth up to ``depth_m``
      (uniform 0.5-1 × depth), about one every ``spacing_m`` metres (Poisson), each in one
      track or, one time in four, across both; a heavy-tailed, one-sided height distribution.
    * ``"tramline"``: both tracks lowered by ``depth_m`` (a rut left by earlier passes) with
      cosine ramps of ``length_m`` at both ends, and their random roughness scaled by ``gain``
      inside (compacted ruts are smoother: gain < 1).
    * ``"rough"``: the random roughness scaled by ``gain`` inside (cosine ramps of
      ``length_m``): a patch of rougher (gain > 1) or smoother ground.

    ``start_m`` and ``end_m`` are positions along the track (the front axle starts at 0).
    """

    kind: str
    start_m: float
    end_m: float
    depth_m: float = 0.03
    length_m: float = 0.5
    spacing_m: float = 8.0
    gain: float = 2.0

    def __post_init__(self) -> None:
        if self.kind not in _STRETCH_KINDS:
            raise ValueError(f"unknown stretch kind {self.kind!r}; use one of {_STRETCH_KINDS}")
        for name in ("start_m", "end_m", "depth_m", "length_m", "spacing_m", "gain"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"stretch {name} must be finite, got {getattr(self, name)}")
        if not self.end_m > self.start_m:
            raise ValueError(f"stretch end_m must exceed start_m, got {self.start_m}..{self.end_m}")
        if not (0.0 <= self.depth_m <= 0.5):
            raise ValueError(f"stretch depth_m must lie in [0, 0.5] m, got {self.depth_m}")
        if not (self.length_m > 0 and self.spacing_m > 0 and self.gain >= 0):
            raise ValueError("stretch length_m and spacing_m must be positive, gain >= 0")

    def to_dict(self) -> dict[str, Any]:
        """Plain-type description."""
        return {
            "kind": self.kind,
            "start_m": self.start_m,
            "end_m": self.end_m,
            "depth_m": self.depth_m,
            "length_m": self.length_m,
            "spacing_m": self.spacing_m,
            "gain": self.gain,
        }


def _ramp_window(x: np.ndarray, start: float, end: float, ramp: float) -> np.ndarray:
    """1 inside [start, end], 0 outside, raised-cosine ramps of ``ramp`` metres inside the ends."""
    ramp = min(ramp, 0.5 * (end - start))
    up = np.clip((x - start) / ramp, 0.0, 1.0)
    down = np.clip((end - x) / ramp, 0.0, 1.0)
    return np.sin(0.5 * np.pi * np.minimum(up, down)) ** 2


def apply_stretches(
    x_m: np.ndarray, tracks: np.ndarray, stretches: tuple[Stretch, ...], rng: np.random.Generator
) -> np.ndarray:
    """Tracks (2, N) on the grid ``x_m`` with every stretch laid on (a new array)."""
    out = np.array(tracks, dtype=float, copy=True)
    for st in stretches:
        window = _ramp_window(x_m, st.start_m, st.end_m, st.length_m)
        if st.kind in ("tramline", "rough"):
            out *= 1.0 + (st.gain - 1.0) * window
        if st.kind == "tramline":
            out -= st.depth_m * window
        elif st.kind == "potholes":
            span = st.end_m - st.start_m
            count = int(rng.poisson(span / st.spacing_m))
            centres = rng.uniform(st.start_m, st.end_m, count)
            depths = st.depth_m * rng.uniform(0.5, 1.0, count)
            sides = rng.choice(3, size=count, p=[0.375, 0.375, 0.25])  # left, right, both
            half = 0.5 * st.length_m
            for c, d, side in zip(centres, depths, sides, strict=True):
                sel = np.abs(x_m - c) < half
                shape = d * np.cos(np.pi * (x_m[sel] - c) / st.length_m) ** 2
                rows = (0, 1) if side == 2 else (int(side),)
                for row in rows:
                    out[row, sel] -= shape
    return out


def _pair(value: float | tuple[float, float] | list[float], what: str) -> tuple[float, float]:
    """Return a (left, right) pair from a scalar or a two-element sequence."""
    if isinstance(value, (tuple, list, np.ndarray)):
        if len(value) != 2:
            raise ValueError(f"{what} must be a number or a (left, right) pair, got {value!r}")
        left, right = (float(v) for v in value)
    else:
        left = right = float(value)
    return left, right


@dataclass(frozen=True)
class TerrainSpec:
    """What terrain to synthesise (SI units; PSD in m³ against cycles/m).

    ``C_m3``, ``W`` and ``n_low_cpm`` may be one value for both tracks or a (left, right) pair.
    Below ``n_low_cpm`` the spectrum rolls off as ``(n / n_low)^4`` so that the record's RMS stays
    finite; above it ``G(n) = C n^-W`` exactly. ``excess_kurtosis`` < 0 asks for a sub-Gaussian
    amplitude distribution (0 = Gaussian; reachable range about -1.5..0) of the whole profile and,
    if ``kurtosis_band_cpm`` is given, also of its component inside that band (the long waves
    otherwise dominate the broadband distribution). Coherence models (the
    magnitude-squared coherence between tracks, what ``scipy.signal.coherence`` estimates):
    ``"isotropic"`` (a statistically isotropic surface with the same slope, tracks
    ``track_width_m`` apart), ``"exponential"`` (``exp(-2 n / coherence_cutoff_cpm)``),
    ``"none"`` (independent tracks) or ``"full"`` (identical phases).
    """

    C_m3: float | tuple[float, float] = 1e-6
    W: float | tuple[float, float] = 2.0
    n_low_cpm: float | tuple[float, float] = 0.01
    excess_kurtosis: float = 0.0
    kurtosis_band_cpm: tuple[float, float] | None = None
    coherence: str = "isotropic"
    coherence_cutoff_cpm: float = 0.1
    track_width_m: float = 1.8
    name: str = "custom"
    stretches: tuple[Stretch, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.stretches, tuple) or not all(
            isinstance(st, Stretch) for st in self.stretches
        ):
            raise TypeError("stretches must be a tuple of Stretch")
        c_left, c_right = _pair(self.C_m3, "C_m3")
        w_left, w_right = _pair(self.W, "W")
        for label, value in (("C_m3", c_left), ("C_m3", c_right)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be a positive finite PSD level in m³, got {value}")
        for value in (w_left, w_right):
            if not (math.isfinite(value) and 0.5 <= value <= 4.0):
                raise ValueError(f"W (waviness) must lie in 0.5..4, got {value}")
        for value in _pair(self.n_low_cpm, "n_low_cpm"):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"n_low_cpm must be a positive frequency in cycles/m, got {value}")
        if not (math.isfinite(self.excess_kurtosis) and -1.6 <= self.excess_kurtosis <= 0.0):
            raise ValueError(
                "excess_kurtosis must lie in -1.6..0 (0 = Gaussian, negative = sub-Gaussian), "
                f"got {self.excess_kurtosis}"
            )
        if self.kurtosis_band_cpm is not None:
            lo, hi = (float(b) for b in self.kurtosis_band_cpm)
            if not (math.isfinite(hi) and 0 < lo < hi):
                raise ValueError(
                    f"kurtosis_band_cpm must be (low, high) cycles/m, 0 < low < high; got "
                    f"{self.kurtosis_band_cpm}"
                )
        if self.coherence not in _COHERENCE_MODELS:
            raise ValueError(
                f"unknown coherence model {self.coherence!r}; use one of {_COHERENCE_MODELS}"
            )
        if not (math.isfinite(self.coherence_cutoff_cpm) and self.coherence_cutoff_cpm > 0):
            raise ValueError("coherence_cutoff_cpm must be a positive frequency in cycles/m")
        if not (math.isfinite(self.track_width_m) and self.track_width_m > 0):
            raise ValueError(f"track_width_m must be positive, got {self.track_width_m}")

    @classmethod
    def from_iso8608(cls, iso_class: str, **kwargs: Any) -> TerrainSpec:
        """Spec at the geometric mean of an ISO 8608 class (A–H), w = 2.

        ``Gd(n) = Gd(n0) (n/n0)^-2`` gives ``C = Gd(n0) n0²`` at 1 cycle/m.
        """
        key = str(iso_class).strip().upper()
        if key not in ISO8608_CLASS_MEANS_M3:
            raise ValueError(f"ISO 8608 class must be one of A..H, got {iso_class!r}")
        gd_n0 = ISO8608_CLASS_MEANS_M3[key]
        kwargs.setdefault("name", f"iso8608-{key}")
        return cls(C_m3=gd_n0 * ISO8608_N0_CPM**2, W=2.0, **kwargs)

    @property
    def C_pair(self) -> tuple[float, float]:
        """(left, right) roughness coefficients in m³."""
        return _pair(self.C_m3, "C_m3")

    @property
    def W_pair(self) -> tuple[float, float]:
        """(left, right) waviness exponents."""
        return _pair(self.W, "W")

    def psd(self, n_cpm: ArrayLike, track: int = 0) -> np.ndarray:
        """Target one-sided PSD (m³) of track 0 (left) or 1 (right) at ``n_cpm`` (cycles/m)."""
        n = np.asarray(n_cpm, dtype=float)
        c = self.C_pair[track]
        w = self.W_pair[track]
        out = np.zeros_like(n)
        positive = n > 0
        np_ = n[positive]
        g = c * np_ ** (-w)
        n_low = _pair(self.n_low_cpm, "n_low_cpm")[track]
        below = np_ < n_low
        g[below] *= (np_[below] / n_low) ** 4
        out[positive] = g
        return out

    def coherence_msc(self, n_cpm: ArrayLike) -> np.ndarray:
        """Requested magnitude-squared coherence between the tracks at ``n_cpm``."""
        return coherence_function(
            n_cpm,
            model=self.coherence,
            track_width_m=self.track_width_m,
            waviness=float(np.mean(self.W_pair)),
            cutoff_cpm=self.coherence_cutoff_cpm,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain-type description (for run metadata)."""
        c_left, c_right = self.C_pair
        w_left, w_right = self.W_pair
        return {
            "name": self.name,
            "C_left_m3": c_left,
            "C_right_m3": c_right,
            "W_left": w_left,
            "W_right": w_right,
            "n_low_left_cpm": _pair(self.n_low_cpm, "n_low_cpm")[0],
            "n_low_right_cpm": _pair(self.n_low_cpm, "n_low_cpm")[1],
            "excess_kurtosis": self.excess_kurtosis,
            "kurtosis_band_cpm": (
                list(self.kurtosis_band_cpm) if self.kurtosis_band_cpm is not None else None
            ),
            "coherence": self.coherence,
            "coherence_cutoff_cpm": self.coherence_cutoff_cpm,
            "track_width_m": self.track_width_m,
            "stretches": {f"stretch{i}": st.to_dict() for i, st in enumerate(self.stretches)},
        }

    def with_changes(self, **changes: Any) -> TerrainSpec:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


def coherence_function(
    n_cpm: ArrayLike,
    model: str = "isotropic",
    *,
    track_width_m: float = 1.8,
    waviness: float = 2.0,
    cutoff_cpm: float = 0.1,
) -> np.ndarray:
    """Magnitude-squared coherence γ²(n) between two parallel tracks.

    ``"isotropic"``: for an isotropic surface whose track PSD goes as ``n^-W`` the normalised
    cross-spectrum of tracks a distance B apart is ``ρ = 2^(1-ν)/Γ(ν) x^ν K_ν(x)`` with
    ``x = 2π n B`` and ``ν = W/2`` (a Basset integral over the lateral wavenumber); γ² = ρ².
    ``"exponential"``: γ² = exp(-2 n / cutoff). ``"none"``: 0. ``"full"``: 1.
    """
    n = np.abs(np.asarray(n_cpm, dtype=float))
    if model == "none":
        return np.zeros_like(n)
    if model == "full":
        return np.ones_like(n)
    if model == "exponential":
        return cast("np.ndarray", np.exp(-2.0 * n / cutoff_cpm))
    if model == "isotropic":
        nu = waviness / 2.0
        x = 2.0 * np.pi * n * track_width_m
        rho = np.ones_like(n)
        pos = x > 1e-12
        xp = x[pos]
        with np.errstate(over="ignore", under="ignore", invalid="ignore"):
            value = 2.0 ** (1.0 - nu) / special.gamma(nu) * xp**nu * special.kv(nu, xp)
        rho[pos] = np.nan_to_num(value, nan=0.0, posinf=0.0)
        return cast("np.ndarray", np.clip(rho, 0.0, 1.0) ** 2)
    raise ValueError(f"unknown coherence model {model!r}; use one of {_COHERENCE_MODELS}")


@functools.lru_cache(maxsize=1)
def _gauss_hermite_nodes() -> tuple[np.ndarray, np.ndarray]:
    """Probabilists' Gauss–Hermite rule (120 nodes), weights normalised to 1."""
    nodes, weights = np.polynomial.hermite_e.hermegauss(120)
    return nodes, weights / weights.sum()


def tanh_excess_kurtosis(strength: float) -> float:
    """Excess kurtosis of ``tanh(s g)`` for standard normal ``g`` (Gauss–Hermite quadrature)."""
    nodes, weights = _gauss_hermite_nodes()
    y = np.tanh(strength * nodes) if strength > 0 else nodes
    m2 = np.sum(weights * y**2)
    m4 = np.sum(weights * y**4)
    return float(m4 / m2**2 - 3.0)


def _tanh_strength_for(excess_kurtosis: float) -> float:
    """Strength ``s`` so that ``tanh(s g)`` has the requested (negative) excess kurtosis."""
    if excess_kurtosis >= -1e-9:
        return 0.0
    return float(optimize.brentq(lambda s: tanh_excess_kurtosis(s) - excess_kurtosis, 1e-4, 30.0))


@dataclass
class TerrainProfiles:
    """Two synthesised tracks on a uniform grid ``x_m`` (m); heights in m, mean zero."""

    x_m: np.ndarray
    left_m: np.ndarray
    right_m: np.ndarray
    dx_m: float
    spec: Any  # TerrainSpec, or the MeasuredTerrain the tracks were resampled from
    seed: Any
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def tracks(self) -> np.ndarray:
        """(2, N) array: left, right."""
        return np.vstack([self.left_m, self.right_m])


def _wrapped_normal_phase(rng: np.random.Generator, msc: np.ndarray) -> np.ndarray:
    """Random phase differences with ``|E exp(iΔ)|² = msc`` (wrapped normal, uniform if ~0)."""
    msc = np.clip(msc, 0.0, 1.0)
    out = rng.uniform(-np.pi, np.pi, size=msc.shape)
    partly = msc > 1e-8
    # |E e^{iΔ}| = exp(-σ²/2) = sqrt(msc)  =>  σ² = -ln(msc)
    sigma = np.sqrt(-np.log(msc[partly]))
    out[partly] = sigma * rng.standard_normal(partly.sum())
    return out


def _adjust_amplitudes(
    track: np.ndarray,
    target_amplitude: np.ndarray,
    target_sorted: np.ndarray,
    iterations: int,
) -> np.ndarray:
    """IAAFT: alternate rank-remapping to the target marginal and restoring the spectrum."""
    n_points = track.size
    y = track
    for _ in range(iterations):
        remapped = np.empty_like(y)
        remapped[np.argsort(y)] = target_sorted  # rank-order remap: one sort
        y = remapped * np.std(y)
        spectrum = sp_fft.rfft(y)
        spectrum = target_amplitude * np.exp(1j * np.angle(spectrum))
        y = sp_fft.irfft(spectrum, n=n_points)
    return y


def synthesize_terrain(
    spec: TerrainSpec,
    length_m: float,
    *,
    dx_m: float = 0.01,
    x_start_m: float = 0.0,
    seed: Any = 0,
    iaaft_iterations: int = 30,
) -> TerrainProfiles:
    """Synthesise left and right track profiles over ``length_m`` metres from ``x_start_m``.

    The profiles are periodic with the record length (the synthesis is an inverse FFT), which
    also makes any later circular filtering (tyre enveloping) free of edge effects. The
    spec's :class:`Stretch` es (potholes, tramlines, rough patches) are laid on afterwards. The same
    spec, length, step and seed always give the same profiles.
    """
    if not isinstance(spec, TerrainSpec):
        raise TypeError(f"spec must be a TerrainSpec, got {type(spec).__name__}")
    length_m = float(length_m)
    dx_m = float(dx_m)
    if not (math.isfinite(dx_m) and 0 < dx_m <= 0.1):
        raise ValueError(f"dx_m must be a grid step in (0, 0.1] m, got {dx_m}")
    if not (math.isfinite(length_m) and length_m >= 100 * dx_m):
        raise ValueError(
            f"length_m must be at least 100 grid steps ({100 * dx_m} m), got {length_m}"
        )
    if not math.isfinite(float(x_start_m)):
        raise ValueError("x_start_m must be finite")
    if iaaft_iterations < 1:
        raise ValueError("iaaft_iterations must be at least 1")

    n_points = sp_fft.next_fast_len(int(math.ceil(length_m / dx_m)), real=True)
    if n_points % 2:
        n_points += 1
    rng = np.random.default_rng(seed)
    n_cpm = sp_fft.rfftfreq(n_points, d=dx_m)
    dn = 1.0 / (n_points * dx_m)

    # |X_k| so that the one-sided density 2 |X_k|² dx / N equals G(n_k); the Nyquist bin is
    # left out (negligible power), DC is zero (mean-free profile).
    amplitude = []
    for side in (0, 1):
        g = spec.psd(n_cpm, side)
        a = np.sqrt(g * n_points / (2.0 * dx_m))
        a[0] = 0.0
        a[-1] = 0.0
        amplitude.append(a)

    phase_left = rng.uniform(-np.pi, np.pi, size=n_cpm.size)
    phase_right = phase_left + _wrapped_normal_phase(rng, spec.coherence_msc(n_cpm))
    spectra = [amplitude[0] * np.exp(1j * phase_left), amplitude[1] * np.exp(1j * phase_right)]
    tracks = [sp_fft.irfft(s, n=n_points) for s in spectra]

    strength = _tanh_strength_for(spec.excess_kurtosis)
    if strength > 0:
        band = spec.kurtosis_band_cpm
        in_band = (n_cpm >= band[0]) & (n_cpm <= band[1]) if band is not None else np.zeros(0, bool)
        adjusted = []
        for track_index, track in enumerate(tracks):
            target = np.sort(np.tanh(strength * rng.standard_normal(n_points)))
            target = (target - target.mean()) / target.std()
            track = _adjust_amplitudes(track, amplitude[track_index], target, iaaft_iterations)
            if band is not None:
                # the analysis band's own component gets the same marginal, so that band-limited
                # profiles (what a pipeline separates) are sub-Gaussian too
                spectrum = sp_fft.rfft(track)
                part = sp_fft.irfft(np.where(in_band, spectrum, 0), n=n_points)
                rest = track - part
                part = _adjust_amplitudes(
                    part, np.where(in_band, amplitude[track_index], 0.0), target, iaaft_iterations
                )
                track = rest + part
            adjusted.append(track)
        tracks = adjusted

    x = float(x_start_m) + dx_m * np.arange(n_points)
    if spec.stretches:
        tracks = list(apply_stretches(x, np.vstack(tracks), spec.stretches, rng))
    return TerrainProfiles(
        x_m=x,
        left_m=tracks[0],
        right_m=tracks[1],
        dx_m=dx_m,
        spec=spec,
        seed=seed,
        meta={"n_points": n_points, "frequency_step_cpm": dn, "tanh_strength": strength},
    )


def roughness_summary(
    profile: ArrayLike,
    dx_m: float,
    band_cpm: tuple[float, float] = (0.05, 2.0),
    *,
    n_bins: int = 16,
    segment_m: float | None = None,
) -> dict[str, float]:
    """RMS, C, W and R² of one profile (Welch PSD, log-binned least-squares fit).

    Welch: Hann window, 50 % overlap, linear detrend per segment; the segment is at least
    ``4 / band_low`` metres (so the lower band edge is resolved) and at most a quarter of the
    record. Band averages of the PSD are taken *before* logarithms. ``rms_m`` is the broadband
    RMS after removing a linear trend; ``rms_band_m`` integrates the PSD over the band.
    """
    z = np.asarray(profile, dtype=float)
    if z.ndim != 1 or z.size < 64:
        raise ValueError("profile must be a 1-D array of at least 64 samples")
    if not np.all(np.isfinite(z)):
        raise ValueError("profile contains NaN or inf")
    lo, hi = (float(b) for b in band_cpm)
    if not (0 < lo < hi):
        raise ValueError(f"band_cpm must be (low, high) with 0 < low < high, got {band_cpm}")
    if segment_m is None:
        segment_m = max(4.0 / lo, 1.0)
    nperseg = int(min(round(segment_m / dx_m), z.size // 4))
    n, g = signal.welch(z, fs=1.0 / dx_m, window="hann", nperseg=nperseg, detrend="linear")
    in_band = (n >= lo) & (n <= hi)
    if in_band.sum() < 3:
        raise ValueError("record too short for the band: fewer than 3 PSD bins inside it")
    edges = np.geomspace(lo, hi, n_bins + 1)
    centres, means = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (n >= a) & (n < b) if b < hi else (n >= a) & (n <= b)
        if sel.any():
            centres.append(np.exp(np.mean(np.log(n[sel]))))
            means.append(np.mean(g[sel]))
    log_n = np.log10(centres)
    log_g = np.log10(means)
    slope, intercept = np.polyfit(log_n, log_g, 1)
    fitted = slope * log_n + intercept
    ss_res = float(np.sum((log_g - fitted) ** 2))
    ss_tot = float(np.sum((log_g - log_g.mean()) ** 2))
    detrended = signal.detrend(z, type="linear")
    return {
        "rms_m": float(np.sqrt(np.mean(detrended**2))),
        "rms_band_m": float(np.sqrt(integrate.trapezoid(g[in_band], n[in_band]))),
        "C_m3": float(10.0**intercept),
        "W": float(-slope),
        "r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0,
        "band_low_cpm": lo,
        "band_high_cpm": hi,
    }
