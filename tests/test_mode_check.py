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
