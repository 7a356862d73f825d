"""Spectral smoothness check of the inverse filter's modes (effprof.mode_check)."""

from __future__ import annotations

import numpy as np
import pytest

from effprof import io, mode_check, pipeline
from effprof import simulate as S
from effprof.dynamics import Mode, transmissibility

FS = 200.0


def _resonant(rng, n, mode: Mode) -> np.ndarray:
    """Acceleration of a wheel on a smooth (power-law) terrain spectrum through ``mode``."""
    f = np.fft.rfftfreq(n, 1 / FS)
    shape = np.zeros_like(f)
    shape[1:] = f[1:] ** 0.5  # terrain acceleration ~ f^(4-W), W = 3.5
    spectrum = shape * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
    spectrum *= transmissibility(f, mode)
    return np.fft.irfft(spectrum, n)


@pytest.mark.parametrize("true_hz", [2.0, 3.8])
def test_wrong_bounce_mode_is_replaced_and_right_one_kept(true_hz):
    rng = np.random.default_rng(0)
    truth = Mode("bounce", true_hz, 0.06, "test")
    a = _resonant(rng, int(FS * 600), truth)
    wrong = Mode("bounce", true_hz * 1.45, 0.06, "vehicle")
    modes, info = mode_check.refine_modes(a, a, FS, 2.0, [wrong], 10.0)
    found = {m.name: m for m in modes}
    assert found["bounce"].fn_hz == pytest.approx(true_hz, rel=0.1)
    assert info["bounce"]["decision"].startswith("replaced")
    modes, info = mode_check.refine_modes(a, a, FS, 2.0, [truth], 10.0)
    assert [m.fn_hz for m in modes if m.name == "bounce"] == [true_hz]


def test_smooth_spectrum_gets_no_mode():
    rng = np.random.default_rng(1)
    a = _resonant(rng, int(FS * 600), Mode("bounce", 50.0, 0.7, "far away"))
    modes, info = mode_check.refine_modes(a, a, FS, 2.0, [], 10.0)
    assert not [m for m in modes if m.name == "bounce"]


def test_auto_filter_recovers_from_wrong_vehicle_parameters(tmp_path):
    sim = S.simulate_run(
        "hard_field_road", speed_kmh=10.0, length_m=100.0, fs_hz=300.0, vehicle="light_stiff"
    )
    run = io.read_run(S.write_run(sim, tmp_path))
    run.vehicle = S.get_vehicle("midsize").to_dict()  # another tractor's parameters
    wrong = pipeline.estimate(run, pipeline.EstimateConfig(inverse_filter="vehicle"))
    auto = pipeline.estimate(run)
    rmse = {
        name: np.mean([e.validation["truth"][t]["rmse_m"] for t in ("left", "right")])
        for name, e in (("wrong", wrong), ("auto", auto))
    }
    assert rmse["auto"] < 0.6 * rmse["wrong"]
    check = auto.report["preprocessing"]["inverse_filter"]["spectral_check"]
    assert check["bounce"]["decision"] != "kept"


def test_spectrum_on_the_noise_floor_is_not_used_to_judge_modes():
    """Sensor noise only: no frequency stands clear of the floor, so nothing is judged from it;
    the vehicle's own mode stays, an unverifiable data peak is not inverted."""
    rng = np.random.default_rng(2)
    aL, aR = (0.02 * rng.standard_normal(int(FS * 300)) for _ in range(2))
    given = [Mode("bounce", 2.8, 0.06, "vehicle"), Mode("roll", 7.0, 0.1, "data")]
    modes, info = mode_check.refine_modes(aL, aR, FS, 0.6, given, 10.0)
    assert [m.name for m in modes] == ["bounce"] and modes[0].source == "vehicle"
    assert info["bounce"]["decision"].startswith("kept unchecked")
    assert info["roll"]["decision"].startswith("dropped") and info["roll"]["given"]["fn_hz"] == 7.0


def test_data_peak_outside_the_plausible_range_is_not_inverted():
    rng = np.random.default_rng(3)
    a = _resonant(rng, int(FS * 300), Mode("bounce", 2.5, 0.06, "test"))
    peak = Mode("bounce", 1.05, 0.1, "data")  # a terrain bump, not a tractor's bounce
    modes, info = mode_check.refine_modes(a, a, FS, 2.0, [peak], 10.0)
    assert peak not in modes and info["implausible_data_peaks"][0]["fn_hz"] == 1.05


def _two_wheels(rng, n, bounce: Mode, roll: Mode, *, slope=0.5, notch_hz=None, noise=0.0):
    """Left and right wheel accelerations: an in-phase part through ``bounce`` and an
    anti-phase part through ``roll``, both on the same terrain spectrum (``f**slope``) and, when
    ``notch_hz`` is given, through the same contact-patch average (a sinc with its first zero
    there), plus white sensor noise."""
    f = np.fft.rfftfreq(n, 1 / FS)
    shape = np.zeros_like(f)
    shape[1:] = f[1:] ** slope
    if notch_hz is not None:
        shape *= np.abs(np.sinc(f / notch_hz))

    def part(mode: Mode) -> np.ndarray:
        spectrum = shape * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
        return np.fft.irfft(spectrum * transmissibility(f, mode), n)

    a_in, a_anti = part(bounce), part(roll)
    scale = np.std(a_in)
    return (
        a_in + a_anti + noise * scale * rng.standard_normal(n),
        a_in - a_anti + noise * scale * rng.standard_normal(n),
    )


def _spectra(aL, aR):
    from scipy import signal

    nperseg = int(FS * 8)
    f, p_in = signal.welch(0.5 * (aL + aR), fs=FS, nperseg=nperseg)
    _, p_anti = signal.welch(0.5 * (aL - aR), fs=FS, nperseg=nperseg)
    return f, p_in, p_anti


def test_a_roll_peak_at_the_bounce_is_dropped_by_its_symmetry_despite_the_patch_notch():
    """A patch-averaging soil notches both parts alike just below the axle roll; the anti-phase
    spectrum then peaks where the body bounces. Judged by symmetry, that peak is in-phase
    motion (not inverted as a roll), the real roll just above the notch is anti-phase motion."""
    rng = np.random.default_rng(4)
    bounce, roll = Mode("bounce", 3.3, 0.08, "test"), Mode("roll", 7.4, 0.08, "test")
    aL, aR = _two_wheels(rng, int(FS * 400), bounce, roll, notch_hz=6.2, noise=0.02)
    f, p_in, p_anti = _spectra(aL, aR)
    assert mode_check.in_phase_share(f, p_in, p_anti, 3.3) > 0.8
    assert mode_check.in_phase_share(f, p_in, p_anti, 7.4) < 0.2
    wrong_roll = Mode("roll", 3.3, 0.1, "data")
    modes, info = mode_check.refine_modes(
        aL, aR, FS, 2.0, [Mode("bounce", 3.3, 0.08, "data"), wrong_roll], 10.0
    )
    assert wrong_roll not in modes
    assert all(not (m.name == "roll" and m.fn_hz < 5.0) for m in modes)
    assert "in-phase" in info["roll"]["decision"] or info["roll"]["decision"].startswith("replaced")
    # the same data peak on a symmetric vehicle's in-phase-only motion: no roll at all
    modes, _ = mode_check.refine_modes(aL + aR, aL + aR, FS, 2.0, [wrong_roll], 10.0)
    assert not [m for m in modes if m.name == "roll"]


@pytest.mark.parametrize("true_hz", [2.6, 3.6])
def test_bounce_found_in_the_in_phase_anti_phase_ratio_on_a_steep_notched_spectrum(true_hz):
    """W 3.5 terrain and a contact-patch notch: the f²-compensated peak search finds no bounce,
    the ratio of the two parts' spectra (terrain and notch divided out) does, and the
    roughness fit band is then bounded by it, not by the lowest plausible bounce."""
    from effprof import dynamics, roughness_stats

    rng = np.random.default_rng(5)
    bounce, roll = Mode("bounce", true_hz, 0.15, "test"), Mode("roll", 9.0, 0.1, "test")
    aL, aR = _two_wheels(rng, int(FS * 400), bounce, roll, slope=-0.2, notch_hz=5.0, noise=0.05)
    found, _ = dynamics.identify_modes(aL, aR, FS)
    # what the old search saw: no bounce near the true one
    assert not [m for m in found if m.name == "bounce" and abs(m.fn_hz / true_hz - 1) < 0.3]
    f, p_in, p_anti = _spectra(aL, aR)
    mode, search = mode_check.symmetry_bounce(f, p_in, p_anti, 0.5, 20.0)
    assert mode is not None and mode.fn_hz == pytest.approx(true_hz, rel=0.12), search
    info = {
        "kind": "auto",
        "applied": False,
        "modes": [],
        "spectral_check": {
            "bounce": {"decision": "none", "symmetry_search": {"bounce": mode.to_dict()}}
        },
    }
    _, residual = roughness_stats.track_modes(info)
    assert [m.fn_hz for m in residual if m.name == "bounce"] == [mode.fn_hz]


def test_symmetry_search_finds_no_bounce_without_one():
    rng = np.random.default_rng(6)
    flat = Mode("bounce", 60.0, 0.7, "far away")
    aL, aR = _two_wheels(rng, int(FS * 300), flat, Mode("roll", 70.0, 0.7, "far"), noise=0.02)
    f, p_in, p_anti = _spectra(aL, aR)
    mode, search = mode_check.symmetry_bounce(f, p_in, p_anti, 0.5, 20.0)
    assert mode is None, search


def test_ratio_confirms_the_bounce_but_not_a_wrong_one_beside_it():
    """The in-phase/anti-phase ratio confirms a bounce where the wheels really bounce, not a
    wrong one whose neighbourhood holds the real one's dip (another tractor's parameters)."""
    rng = np.random.default_rng(7)
    bounce, roll = Mode("bounce", 3.6, 0.08, "test"), Mode("roll", 9.0, 0.1, "test")
    aL, aR = _two_wheels(rng, int(FS * 400), bounce, roll, slope=0.3, notch_hz=7.0, noise=0.02)
    f, p_in, p_anti = _spectra(aL, aR)
    confirmed, info = mode_check.ratio_confirms_bounce(f, p_in, p_anti, 0.5, 20.0, bounce)
    assert confirmed, info
    wrong = Mode("bounce", 2.6, 0.1, "vehicle")
    confirmed, info = mode_check.ratio_confirms_bounce(f, p_in, p_anti, 0.5, 20.0, wrong)
    assert not confirmed and info["best_nearby_hz"] > 3.0, info
