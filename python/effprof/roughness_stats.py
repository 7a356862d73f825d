"""Roughness statistics of an estimate: noise-corrected per track, along the track, and the
effective-vs-original comparison.

The estimated tracks are band-passed (the pipeline's analysis band), may carry the
accelerometers' double-integrated noise, and — for the ``kinematic`` method — are shrunk
towards zero where that noise rivals them. The statistics are computed on the unshrunk
estimate with the band-pass's response divided out and the noise PSD
(:class:`effprof.noise_model.TrackNoise`) subtracted (:func:`effprof.psd.roughness`).

``roughness_segments`` repeats the fit over consecutive stretches (50 m by default), so that
long recordings show where the ground changes. ``effective_vs_original`` compares the
estimated effective profile with the profiler's measurement of the original profile: both
spectra, the transfer ``|H(n)| = sqrt(G_eff / G_orig)`` between them (the soil/tyre's
effective-profile filter, as the estimate sees it) and the change of RMS, C and W.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np

from effprof import noise_model, psd
from effprof.dynamics import Mode
from effprof.methods.kinematic import sensor_noise_levels

__all__ = [
    "track_roughness",
    "spectrum_roughness",
    "track_modes",
    "noise_models",
    "segments",
    "effective_vs_original",
]

#: Welch segments per roughness segment (a 50 m stretch then resolves 0.05 cycles/m)
SEGMENT_MIN_WELCH = 4
#: with an inverse filter applied, the fit stays below this fraction of the lowest inverted
#: resonance: near and above it the single-mode inverse leaves the body's other modes in
DYNAMICS_FIT_FRACTION = 0.8


#: a resonance that was not undone may raise the PSD by this factor inside the fit band ...
RESIDUAL_DYNAMICS_POWER = 1.1
#: ... which an undamped mode reaches at this frequency ratio: 1 / (1 - r²)² = 1.1
RESIDUAL_FIT_FRACTION = math.sqrt(1.0 - 1.0 / math.sqrt(RESIDUAL_DYNAMICS_POWER))


def _noise_psd(cfg: Any, noise: noise_model.TrackNoise | None) -> Any:
    if noise is None:
        return None

    def noise_psd(n: np.ndarray) -> np.ndarray:
        return cast(
            "np.ndarray",
            noise.psd(n) * psd.passband_power(n, cfg.dx_m, cfg.band_cpm, cfg.filter_order),
        )

    return noise_psd


def _fit_cap(noise: noise_model.TrackNoise | None) -> tuple[float | None, str]:
    """Upper end of the fit band set by the vehicle's resonances (None: no cap).

    Below an undone resonance the fit stays under ``DYNAMICS_FIT_FRACTION`` of it; a
    resonance known but not undone (the inverse filter was not applied) still shapes the
    track, so the fit stays where its transmissibility changes the PSD by at most
    ``RESIDUAL_DYNAMICS_POWER`` (|T|² of a lightly damped mode: r ≤ ``RESIDUAL_FIT_FRACTION``).
    """
    if noise is None:
        return None, ""
    caps = []
    if noise.modes:
        lowest = min(noise.modes, key=lambda m: m.fn_hz)
        caps.append(
            (
                DYNAMICS_FIT_FRACTION * lowest.fn_hz / noise.speed_mps,
                f"below {DYNAMICS_FIT_FRACTION:g} x the {lowest.name} resonance "
                f"({lowest.fn_hz:.3g} Hz) that the inverse filter undid with a single-mode model",
            )
        )
    if noise.residual_modes:
        lowest = min(noise.residual_modes, key=lambda m: m.fn_hz)
        caps.append(
            (
                RESIDUAL_FIT_FRACTION * lowest.fn_hz / noise.speed_mps,
                f"below {RESIDUAL_FIT_FRACTION:.2g} x the {lowest.name} resonance "
                f"({lowest.fn_hz:.3g} Hz) that was not undone: there it changes the PSD by "
                f"less than {100 * (RESIDUAL_DYNAMICS_POWER - 1):.0f} %",
            )
        )
    if not caps:
        return None, ""
    return min(caps, key=lambda c: c[0])


def _fit_options(cfg: Any, noise: noise_model.TrackNoise | None) -> dict[str, Any]:
    """The options of the noise-corrected fit shared by the batch and the stream."""
    cap, reason = _fit_cap(noise)
    return {
        "rms_band_cpm": cfg.band_cpm,
        "bins_per_decade": cfg.psd_bins_per_decade,
        "filter_order": cfg.filter_order,
        "passband_cpm": cfg.band_cpm,
        "noise_psd": _noise_psd(cfg, noise),
        "noise_rel_se": noise.rel_se if noise is not None else 0.0,
        "noise_note": noise.source if noise is not None else "",
        "max_fit_cpm": cap,
        "max_fit_reason": reason,
    }


def track_roughness(
    y: np.ndarray,
    cfg: Any,
    noise: noise_model.TrackNoise | None = None,
    *,
    min_segments: int | None = None,
) -> psd.Roughness:
    """Roughness of a band-passed profile on the grid: the band-pass's response divided out,
    the fit kept inside it, and the noise PSD subtracted when a noise model is given."""
    return psd.roughness(
        y,
        cfg.dx_m,
        cfg.psd_band_cpm,
        min_segments=cfg.psd_min_segments if min_segments is None else min_segments,
        **_fit_options(cfg, noise),
    )


def spectrum_roughness(
    n_cpm: np.ndarray,
    psd_m3: np.ndarray,
    n_segments: int,
    segment_length_m: float,
    rms_m: float,
    cfg: Any,
    noise: noise_model.TrackNoise | None = None,
) -> psd.Roughness:
    """:func:`track_roughness` from a running Welch spectrum of the band-passed profile (a
    stream's): the same corrections, fit band and intervals; ``rms_m`` is the RMS of the
    band-passed profile itself."""
    return psd.roughness_from_spectrum(
        n_cpm,
        psd_m3,
        cfg.dx_m,
        n_segments=n_segments,
        segment_length_m=segment_length_m,
        band_cpm=cfg.psd_band_cpm,
        rms_m=rms_m,
        rms_band_filtered=False,
        **_fit_options(cfg, noise),
    )


#: lowest bounce resonance of a tractor on its tyres (field tractors: 1.8-4 Hz, the range
#: benches/accuracy.py draws its held-out vehicles from): with no bounce mode known and none
#: undone, the fit stays clear of this one
LOWEST_BOUNCE_HZ = 1.8


def track_modes(inverse_info: dict[str, Any]) -> tuple[list[Any], list[Any]]:
    """(modes the inverse filter undid, resonances known or possible but not undone)."""
    known = [Mode(**m) for m in inverse_info.get("modes", [])]
    if inverse_info.get("applied"):
        return known, []
    residual = list(known)
    # vehicle-parameter modes the spectral check dropped may still be there
    for entry in (inverse_info.get("spectral_check") or {}).values():
        given = entry.get("given") if isinstance(entry, dict) else None
        if given and given.get("source") == "vehicle" and entry["decision"].startswith("dropped"):
            residual.append(Mode(**given))
    if inverse_info.get("kind", "none") != "none" and not any(m.name == "bounce" for m in residual):
        # the bounce the in-phase/anti-phase ratio shows (effprof.mode_check.symmetry_bounce),
        # else the lowest a tractor has
        bounce_check = (inverse_info.get("spectral_check") or {}).get("bounce")
        search = bounce_check.get("symmetry_search", {}) if isinstance(bounce_check, dict) else {}
        if "bounce" in search:
            residual.append(Mode(**search["bounce"]))
        else:
            residual.append(Mode("bounce", LOWEST_BOUNCE_HZ, 0.05, "lowest plausible"))
    return [], residual


def noise_models(
    method: str,
    info: dict[str, Any],
    accel: np.ndarray,
    names: list[str],
    fs: float,
    speed: np.ndarray,
    cfg: Any,
    inverse_info: dict[str, Any],
) -> tuple[dict[str, noise_model.TrackNoise] | None, str]:
    """Noise model of each estimated track, or None with the reason."""
    v_mean = float(np.mean(speed))
    modes, residual = track_modes(inverse_info)
    if method == "kinematic" and "weights" in info and "accel_noise_psd" in info:
        levels: np.ndarray | None = np.asarray(info["accel_noise_psd"], dtype=float)
        out = {}
        for track in ("left", "right"):
            w = np.asarray(info["weights"][track], dtype=float)
            out[track] = noise_model.TrackNoise(
                float(np.sum(w**2 * levels)),
                v_mean,
                "kinematic projection: sensor noise from the kinematic residual, GLS weights",
                modes,
                cfg.inverse_max_gain,
                residual_modes=residual,
            )
        return out, "measured"
    if "noise" not in names:
        return None, "no axle-midpoint channel: the sensors' noise cannot be measured"
    min_hz = max(10.0, 4.0 * float(np.max(speed)) * cfg.band_cpm[1])
    levels, note = sensor_noise_levels(accel, names, fs, min_hz=min_hz)
    if levels is None:
        return None, note
    return {
        track: noise_model.TrackNoise(
            float(levels[names.index(track)]),
            v_mean,
            f"{method}: the {track} wheel sensor's own noise (from the kinematic residual)",
            modes,
            cfg.inverse_max_gain,
            residual_modes=residual,
        )
        for track in ("left", "right")
    }, "measured"


def _segment_entry(
    start: float, end: float, r: psd.Roughness | None, error: str = ""
) -> dict[str, Any]:
    entry: dict[str, Any] = {"start_m": start, "end_m": end}
    if r is None:
        entry["error"] = error
        return entry
    entry.update(
        {
            "rms_m": r.rms_m,
            "C_m3": r.C_m3,
            "C_m3_ci": list(r.C_m3_ci),
            "W": r.W,
            "W_ci": list(r.W_ci),
            "Gd_n0_m3": r.Gd_n0_m3,
            "Gd_n0_m3_ci": list(r.Gd_n0_m3_ci),
            "iso_class": r.iso_class,
            "iso_class_probability": r.iso_class_probability,
            "fit_band_cpm": list(r.fit_band_cpm),
            "warnings": list(r.warnings),
        }
    )
    return entry


def segments(
    tracks: dict[str, np.ndarray],
    cfg: Any,
    noises: dict[str, noise_model.TrackNoise] | None,
    distance_m: np.ndarray,
) -> dict[str, Any]:
    """Roughness statistics per stretch of ``cfg.roughness_segment_m`` metres, per track.

    Stretches start at the first grid point; a last stretch shorter than half the length is
    merged into the one before. Each is fitted like the whole record (noise-corrected, inside
    the band-pass) with at least 4 Welch segments; a stretch too short for the band gets an
    ``error`` entry instead of numbers.
    """
    length = float(cfg.roughness_segment_m)
    dx = cfg.dx_m
    n_total = int(np.asarray(tracks["left"]).size)
    per = max(int(round(length / dx)), 1)
    bounds = list(range(0, n_total, per))
    if len(bounds) > 1 and n_total - bounds[-1] < per / 2:
        bounds.pop()
    edges = [*bounds, n_total]
    out: dict[str, Any] = {
        "segment_m": length,
        "welch_segments": SEGMENT_MIN_WELCH,
        "note": "noise-corrected fit per stretch; the lowest frequencies a stretch resolves "
        "limit its fit band",
    }
    spans = list(zip(edges[:-1], edges[1:], strict=True))
    for track, y in tracks.items():
        # as track_roughness per stretch, with the stretches' spectra computed together
        fits = psd.roughness_of_stretches(
            [y[a:b] for a, b in spans],
            cfg.dx_m,
            cfg.psd_band_cpm,
            min_segments=SEGMENT_MIN_WELCH,
            **_fit_options(cfg, noises[track] if noises else None),
        )
        rows = []
        for (a, b), r in zip(spans, fits, strict=True):
            start, end = float(distance_m[a]), float(distance_m[b - 1])
            if isinstance(r, ValueError):
                rows.append(_segment_entry(start, end, None, str(r)))
            else:
                rows.append(_segment_entry(start, end, r))
        out[track] = rows
    return out


def effective_vs_original(rough: dict[str, psd.Roughness]) -> dict[str, Any]:
    """Estimated effective profile vs the profiler's original one, per track with a reference.

    Spectra: the log-binned, band-pass-corrected PSDs of both (the effective one also
    noise-corrected) over the estimate's fit band; transfer ``sqrt(G_eff / G_orig)`` per bin;
    and the change of RMS, C and W (ratios eff/orig for RMS and C, difference for W).
    """
    out: dict[str, Any] = {
        "note": "effective = the estimate (noise-corrected), original = the profiler's "
        "measurement ([reference]); transfer = sqrt(G_effective / G_original), the "
        "effective-profile filter of the soil and tyre as the estimate sees it",
    }
    for track in ("left", "right"):
        eff, orig = rough.get(track), rough.get(f"reference_{track}")
        if eff is None or orig is None:
            continue
        band = eff.fit_band_cpm
        g_eff = eff.psd_corrected_m3 if eff.psd_corrected_m3 is not None else eff.psd_m3
        g_orig = orig.psd_corrected_m3 if orig.psd_corrected_m3 is not None else orig.psd_m3
        entry: dict[str, Any] = {
            "original": {"rms_m": orig.rms_m, "C_m3": orig.C_m3, "W": orig.W},
            "effective": {"rms_m": eff.rms_m, "C_m3": eff.C_m3, "W": eff.W},
            "change": {
                "rms_ratio": eff.rms_m / orig.rms_m if orig.rms_m > 0 else math.nan,
                "C_ratio": eff.C_m3 / orig.C_m3,
                "W_change": eff.W - orig.W,
            },
            "band_cpm": list(band),
        }
        if g_eff.shape == g_orig.shape and np.allclose(eff.n_cpm, orig.n_cpm):
            try:
                n_b, ge = psd.log_band_average(eff.n_cpm, np.maximum(g_eff, 0), band)
                _, go = psd.log_band_average(orig.n_cpm, np.maximum(g_orig, 0), band)
            except ValueError:
                pass
            else:
                if ge.size == go.size:
                    with np.errstate(divide="ignore", invalid="ignore"):
                        transfer = np.sqrt(np.where(go > 0, ge / go, np.nan))
                    entry["spectra"] = {
                        "n_cpm": n_b.tolist(),
                        "effective_psd_m3": ge.tolist(),
                        "original_psd_m3": go.tolist(),
                        "transfer": transfer.tolist(),
                    }
        out[track] = entry
    return out
