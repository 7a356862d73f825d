"""The 4-DOF tractor model: statics, modes, solver accuracy, axle kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from effprof.simulate.tractor import GRAVITY_MPS2, TractorModel, TractorParameters

FS = 1000.0


def _smooth_inputs(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Random smooth tyre inputs (4, n) and their exact rates."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    r = np.zeros((4, n))
    r_dot = np.zeros((4, n))
    for i in range(4):
        for f in rng.uniform(0.5, 8.0, size=4):
            a = rng.uniform(2e-4, 1e-3)
            ph = rng.uniform(0, 2 * np.pi)
            r[i] += a * np.sin(2 * np.pi * f * t + ph)
            r_dot[i] += a * 2 * np.pi * f * np.cos(2 * np.pi * f * t + ph)
    return r, r_dot


def test_static_deflection_is_weight_share_over_stiffness():
    p = TractorParameters()
    loads = p.static_wheel_loads_n
    assert loads.sum() == pytest.approx(p.total_mass_kg * GRAVITY_MPS2)
    # front axle carries the axle and 40 % of the body
    assert loads[:2].sum() == pytest.approx((0.4 * 4800 + 500) * GRAVITY_MPS2)
    np.testing.assert_allclose(p.static_tyre_deflections_m, loads / p.tyre_stiffness)
    assert 0.02 < p.static_tyre_deflections_m[0] < 0.06  # a few cm, like real tractor tyres
    # the body's CG balances the body weight on the two axles
    assert p.cg_behind_front_axle_m == pytest.approx(1.5)


def test_modal_frequencies_in_expected_ranges():
    model = TractorModel()
    eig = np.linalg.eigvals(model.A)
    assert np.all(eig.real < 0)  # stable, damped
    modes = model.modes()
    assert len(modes) == 4
    by_dof = {m["dominant_dof"]: m for m in modes}
    assert set(by_dof) == {"bounce", "pitch", "body roll", "axle roll"}
    for dof in ("bounce", "pitch", "body roll"):
        assert 2.5 <= by_dof[dof]["frequency_hz"] <= 3.5, by_dof[dof]
    assert 5.5 <= by_dof["axle roll"]["frequency_hz"] <= 7.0
    for m in modes:
        assert 0.01 < m["damping_ratio"] < 0.5
    np.testing.assert_allclose(
        sorted(m["frequency_hz"] for m in modes), model.undamped_frequencies_hz(), rtol=0.02
    )


def test_axle_roll_frequency_follows_its_inertia():
    soft = TractorModel(TractorParameters(front_axle_roll_inertia_kgm2=1200.0))
    axle = [m for m in soft.modes() if m["dominant_dof"] == "axle roll"][0]
    # ω² = 2 k (t/2)² / I  (the pivot adds no roll stiffness)
    expected = np.sqrt(2 * 3e5 * 0.9**2 / 1200.0) / (2 * np.pi)
    assert axle["frequency_hz"] == pytest.approx(expected, rel=0.02)


def test_flat_road_stays_at_rest_with_static_tyre_forces():
    model = TractorModel()
    zeros = np.zeros((4, 500))
    resp = model.simulate_linear(zeros, zeros, FS)
    np.testing.assert_allclose(resp.sensor_acceleration, 0.0, atol=1e-12)
    np.testing.assert_allclose(
        resp.tyre_force_n, model.params.static_wheel_loads_n[:, None] * np.ones((1, 500))
    )
    # a uniform rise of all four inputs lifts the whole tractor by the same amount, at rest
    lifted = model.simulate_linear(np.full((4, 300), 0.05), np.zeros((4, 300)), FS)
    np.testing.assert_allclose(lifted.q[0], 0.05, atol=1e-12)
    np.testing.assert_allclose(lifted.q[1:], 0.0, atol=1e-12)


def test_exact_discretisation_matches_numerical_integration():
    model = TractorModel()
    r, r_dot = _smooth_inputs(3000)
    fast = model.simulate_linear(r, r_dot, FS)
    slow = model.simulate_contact_loss(r, r_dot, FS, rtol=1e-9)
    assert not fast.contact_lost and not slow.contact_lost
    err = np.max(np.abs(fast.sensor_acceleration - slow.sensor_acceleration))
    assert err < 1e-3 * np.max(np.abs(slow.sensor_acceleration))


def test_midpoint_reads_mean_of_wheel_centres():
    model = TractorModel()
    r, r_dot = _smooth_inputs(2000, seed=3)
    acc = model.simulate_linear(r, r_dot, FS).sensor_acceleration
    np.testing.assert_allclose(acc[2], 0.5 * (acc[0] + acc[1]), atol=1e-12 * np.abs(acc).max())
    # and the wheels differ (the axle rolls), so the channels are not trivially equal
    assert np.std(acc[0] - acc[1]) > 0.1 * np.std(acc[0])


def test_lift_off_is_detected_and_clipped():
    model = TractorModel()
    n = 2000
    r = np.zeros((4, n))
    r[0, 200:] = -0.15  # left front wheel drops into a 15 cm hole, much more than its deflection
    r_dot = np.gradient(r, 1 / FS, axis=1)
    linear = model.simulate_linear(r, r_dot, FS)
    assert linear.contact_lost
    nonlinear = model.simulate_contact_loss(r, r_dot, FS)
    assert nonlinear.contact_lost
    assert np.all(nonlinear.tyre_force_n >= 0)
    assert np.any(nonlinear.tyre_force_n[0] == 0)  # the wheel hangs in the air for a while
    # before the hole both agree; the hybrid solver equals one nonlinear integration throughout
    np.testing.assert_allclose(nonlinear.q[:, :199], linear.q[:, :199], atol=1e-12)
    full = model.simulate_contact_loss(r, r_dot, FS, hybrid=False)
    scale = np.abs(full.sensor_acceleration).max()
    assert np.max(np.abs(nonlinear.sensor_acceleration - full.sensor_acceleration)) < 1e-3 * scale


@pytest.mark.parametrize(
    "changes, err",
    [
        (dict(body_mass_kg=-1.0), ValueError),
        (dict(front_mass_fraction=1.0), ValueError),
        (dict(wheelbase_m=float("inf")), ValueError),
        (dict(track_width_m="wide"), TypeError),
    ],
)
def test_bad_parameters_raise(changes, err):
    with pytest.raises(err):
        TractorParameters(**changes)


def test_from_dict_and_bad_inputs():
    p = TractorParameters.from_dict({"body_mass_kg": 5000, "wheelbase_m": 2.6})
    assert p.body_mass_kg == 5000.0 and p.to_dict()["wheelbase_m"] == 2.6
    with pytest.raises(ValueError, match="wheel_base"):
        TractorParameters.from_dict({"wheel_base": 2.6})
    model = TractorModel(p)
    with pytest.raises(ValueError, match=r"\(4, T\)"):
        model.simulate_linear(np.zeros((3, 10)), np.zeros((3, 10)), FS)
    bad = np.zeros((4, 10))
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        model.simulate_linear(bad, np.zeros((4, 10)), FS)
