"""Tests of effprof.profile: assignment, back-projection in metres, subspace denoising, inverse
tyre/axle filter."""

from __future__ import annotations

import numpy as np
import pytest

from effprof import _core, profile


def separate(X):
    """RobustICA of the Rust core when built, else the NumPy reference of the same spec."""
    if hasattr(_core, "robustica"):
        from effprof.ica import robustica
    else:
        from effprof.reference import robustica
    return robustica(X)


def independent_profiles(n_samples, seed=0):
    """Two sub-Gaussian (uniform) track profiles and a super-Gaussian noise, metres."""
    rng = np.random.default_rng(seed)
    left = 0.02 * rng.uniform(-1, 1, n_samples)
    right = 0.015 * rng.uniform(-1, 1, n_samples)
    noise = 0.005 * rng.laplace(0, 1, n_samples)
    return left, right, noise


NAMES = ["left", "right", "noise"]


def test_backprojection_gives_metres():
    # ICA crosstalk falls like 1/sqrt(T): 2e5 samples leave ~0.4 % (seed fixed)
    left, right, noise = independent_profiles(200000)
    A = np.array([[1.0, 0.05, 0.4], [0.03, 1.0, -0.3], [0.5, 0.5, 1.0]])
    X = A @ np.vstack([left, right, noise])
    r = separate(X)
    yl, yr, info = profile.profiles_from_sources(X, NAMES, r.mixing, r.sources)
    # each track: its own source seen by its own wheel channel, A[i, i] * s_i, in metres
    for y, s in ((yl, A[0, 0] * left), (yr, A[1, 1] * right)):
        rms = np.sqrt(np.mean(s**2))
        assert np.sqrt(np.mean((y - (s - s.mean())) ** 2)) < 0.01 * rms
    assert sorted(info["roles"]) == ["left", "noise", "right"]
    # back-projection does not depend on ICA's sign and scale
    H2, S2 = r.mixing * np.array([-2.0, 1.0, 0.5]), r.sources / np.array([-2.0, 1.0, 0.5])[:, None]
    yl2, _, _ = profile.profiles_from_sources(X, NAMES, H2, S2)
    assert np.allclose(yl2, yl)


def test_assignment_hand_energies():
    H = np.array([[0.1, 1.0, 0.0], [1.0, 0.1, 0.0], [0.5, 0.5, 2.0]])
    S = np.ones((3, 10)) * np.array([[1.0], [-1.0], [1.0]])
    S[:, ::2] *= -1
    a = profile.assign_sources(H, S, NAMES)
    assert a["roles"] == ["right", "left", "noise"]
    assert a["by_role"] == {"left": 1, "right": 0, "noise": 2}
    assert "carries" in a["reasons"][0]


def test_kinematic_residuals_hand_values():
    H = np.array([[1.0, 0.0, 1.0, 0.3], [0.0, 0.0, 0.0, 0.3], [0.5, 1.0, 0.0, 0.3]])
    res = profile.kinematic_residuals(H, NAMES)
    assert res[0] == pytest.approx(0.0)
    assert res[1] == pytest.approx(1.0)
    assert res[2] == pytest.approx(0.5)
    assert res[3] == pytest.approx(0.0)  # common heave is rigid-body motion
    with pytest.raises(ValueError, match="midpoint"):
        profile.kinematic_residuals(H[:2], ["left", "right"])


def test_subspace_removes_noise_identified_by_kinematics():
    rng = np.random.default_rng(7)
    t = 20000
    # correlated tracks (shared part): ICA cannot split them, the subspace keeps both
    shared = rng.uniform(-1, 1, t)
    left = 0.01 * (shared + rng.uniform(-1, 1, t))
    right = 0.01 * (shared + rng.uniform(-1, 1, t))
    noise = 0.004 * rng.laplace(0, 1, t)
    terrain = np.vstack([left, right, 0.5 * (left + right)])
    X = terrain + np.outer([0.4, -0.3, 1.0], noise)  # violates H_mid = (H_l + H_r)/2
    r = separate(X)
    yl, yr, info = profile.profiles_from_subspace(X, NAMES, r.mixing, r.sources)
    assert info["roles"].count("noise") == 1
    k_noise = info["roles"].index("noise")
    assert "kinematic" in info["reasons"][k_noise]
    assert np.corrcoef(r.sources[k_noise], noise)[0, 1] ** 2 > 0.99
    for y, s in ((yl, left), (yr, right)):
        rms = np.sqrt(np.mean(s**2))
        assert np.sqrt(np.mean((y - (s - s.mean())) ** 2)) < 0.02 * rms
    # plain integration keeps the injected noise
    il, _, _ = profile.profiles_from_integration(X, NAMES)
    assert np.sqrt(np.mean((il - left + left.mean()) ** 2)) > 0.1 * np.sqrt(np.mean(left**2))


def test_subspace_without_midpoint_uses_energy():
    left, right, _ = independent_profiles(5000, seed=3)
    X = np.vstack([left + 0.1 * right, right])
    r = separate(X)
    yl, yr, info = profile.profiles_from_subspace(X, ["left", "right"], r.mixing, r.sources)
    assert info["roles"] == ["terrain", "terrain"]
    assert "energy" in info["reasons"][0]
    assert np.allclose(yl, X[0] - X[0].mean(), atol=1e-10)


def test_integration_method_and_bad_input():
    X = np.vstack([np.arange(10.0), -np.arange(10.0)])
    yl, yr, _ = profile.profiles_from_integration(X, ["left", "right"])
    assert np.allclose(yl, np.arange(10.0) - 4.5)
    with pytest.raises(ValueError, match="'right'"):
        profile.profiles_from_integration(X, ["left", "noise"])
    with pytest.raises(ValueError, match="do not fit"):
        profile.profiles_from_sources(X, ["left", "right"], np.ones((3, 2)), np.ones((2, 10)))


def test_vehicle_modes_numbers():
    vehicle = {
        "body_mass_kg": 4800.0,
        "front_mass_fraction": 0.4,
        "front_tyre_stiffness_n_per_m": 300000.0,
        "front_tyre_damping_ns_per_m": 2000.0,
        "track_width_m": 1.8,
    }
    bounce, roll = profile.vehicle_modes(vehicle)
    # bounce: 1920 kg on two 300 kN/m tyres; roll: 300 kg·m² on tyres 0.9 m off the pivot
    assert bounce.fn_hz == pytest.approx(np.sqrt(600000 / 1920) / (2 * np.pi))
    assert roll.fn_hz == pytest.approx(np.sqrt(2 * 300000 * 0.81 / 300) / (2 * np.pi))
    assert bounce.zeta == pytest.approx(2000 / (2 * np.sqrt(300000 * 960)))
    with pytest.raises(ValueError, match="track_width_m"):
        profile.vehicle_modes({k: v for k, v in vehicle.items() if k != "track_width_m"})
    with pytest.raises(ValueError, match="positive"):
        profile.vehicle_modes({**vehicle, "body_mass_kg": -1.0})


def _wheel_response(u_left, u_right, dx, speed, modes):
    n = u_left.size
    f = np.fft.rfftfreq(n, dx) * speed
    by = {m.name: m for m in modes}
    s = np.fft.irfft(
        np.fft.rfft((u_left + u_right) / 2) * profile.transmissibility(f, by["bounce"]), n
    )
    d = np.fft.irfft(
        np.fft.rfft((u_left - u_right) / 2) * profile.transmissibility(f, by["roll"]), n
    )
    return s + d, s - d


def test_inverse_filter_recovers_profile():
    rng = np.random.default_rng(2)
    dx, speed, n = 0.02, 1.5, 20000
    k = np.fft.rfftfreq(n, dx)
    band = (k > 0.05) & (k < 2.0)

    def band_noise():
        spec = np.where(
            band, np.exp(1j * rng.uniform(0, 2 * np.pi, k.size)) / np.maximum(k, 1e-3), 0
        )
        return np.fft.irfft(spec, n)

    ul, ur = band_noise(), band_noise()
    ul, ur = 0.01 * ul / ul.std(), 0.01 * ur / ur.std()
    modes = [profile.Mode("bounce", 2.8, 0.06, "test"), profile.Mode("roll", 6.4, 0.1, "test")]
    zl, zr = _wheel_response(ul, ur, dx, speed, modes)
    assert np.sqrt(np.mean((zl - ul) ** 2)) > 0.3 * 0.01  # the dynamics matter at this speed
    yl, yr = profile.inverse_filter(zl, zr, dx, speed, modes, max_gain=10.0)
    core = slice(2000, -2000)
    for y, u in ((yl, ul), (yr, ur)):
        assert np.sqrt(np.mean((y[core] - u[core]) ** 2)) < 0.03 * 0.01
    with pytest.raises(ValueError, match="speed"):
        profile.inverse_filter(zl, zr, dx, 0.0, modes)


def test_identify_modes_from_accelerations():
    rng = np.random.default_rng(4)
    fs, n = 200.0, 200 * 600
    f = np.fft.rfftfreq(n, 1 / fs)
    modes = [profile.Mode("bounce", 2.6, 0.07, "true"), profile.Mode("roll", 6.2, 0.08, "true")]

    def profile_in_time():  # displacement PSD ~ f^-2 in time at constant speed
        spec = np.exp(1j * rng.uniform(0, 2 * np.pi, f.size)) / np.maximum(f, 0.05)
        spec[0] = 0
        return np.fft.irfft(spec, n)

    ul, ur = profile_in_time(), profile_in_time()
    by = {m.name: m for m in modes}
    s = np.fft.rfft((ul + ur) / 2) * profile.transmissibility(f, by["bounce"])
    d = np.fft.rfft((ul - ur) / 2) * profile.transmissibility(f, by["roll"])
    acc = lambda spec: np.fft.irfft(spec * -((2 * np.pi * f) ** 2), n)  # noqa: E731
    al, ar = acc(s + d), acc(s - d)
    found, warnings = profile.identify_modes(al, ar, fs)
    got = {m.name: m for m in found}
    assert got["bounce"].fn_hz == pytest.approx(2.6, rel=0.05)
    assert got["roll"].fn_hz == pytest.approx(6.2, rel=0.05)
    assert 0.02 <= got["bounce"].zeta <= 0.2
    assert warnings == []


def _rigid_axle_channels(n, noise_sd, seed=0):
    """Two coherent tracks seen by a rigid axle: wheels and midpoint = mean, plus sensor noise."""
    rng = np.random.default_rng(seed)
    common = rng.standard_normal(n)
    left = 0.01 * (0.8 * common + 0.6 * rng.standard_normal(n))
    right = 0.01 * (0.8 * common + 0.6 * rng.standard_normal(n))
    noise = np.asarray(noise_sd)[:, None] * rng.standard_normal((3, n))
    X = np.vstack([left, right, 0.5 * (left + right)]) + noise
    return X, left, right


def test_kinematic_projection_hand_weights_and_noise_reduction():
    X, left, right = _rigid_axle_channels(50000, [0.002, 0.002, 0.002])
    yl, yr, info = profile.kinematic_projection(X, NAMES)
    # equal noise: t_left = (5 L - R + 2 M) / 6, the orthogonal projection onto the plane
    assert np.allclose(info["weights"]["left"], [5 / 6, -1 / 6, 2 / 6])
    assert info["noise_variance_vs_integration"] == pytest.approx([5 / 6, 5 / 6])
    err_int = np.std(X[0] - left)
    err_kin = np.std(yl - (left - left.mean()))
    assert err_kin == pytest.approx(np.sqrt(5 / 6) * err_int, rel=0.03)
    # a terrain-only record passes unchanged (the projection keeps the rigid-axle plane)
    T = np.vstack([left, right, 0.5 * (left + right)])
    yl0, yr0, _ = profile.kinematic_projection(T, NAMES)
    assert np.allclose(yl0, left - left.mean()) and np.allclose(yr0, right - right.mean())


def test_kinematic_projection_weights_a_noisy_midpoint_down():
    X, left, _ = _rigid_axle_channels(50000, [0.002, 0.002, 0.008])
    equal, _, _ = profile.kinematic_projection(X, NAMES)
    weighted, _, info = profile.kinematic_projection(X, NAMES, np.array([1.0, 1.0, 16.0]))
    truth = left - left.mean()
    # equal weights let the noisy midpoint in: worse than the wheel alone; GLS is not
    assert np.std(equal - truth) > np.std(X[0] - left)
    assert np.std(weighted - truth) < np.std(X[0] - left)
    assert info["noise_levels_source"] == "estimated"


def test_sensor_noise_levels_recover_ratios():
    rng = np.random.default_rng(3)
    fs, n = 500.0, 100000
    t = np.arange(n) / fs
    motion = np.sin(2 * np.pi * 1.3 * t)  # slow rigid-axle motion, below min_hz
    sd = np.array([0.02, 0.02, 0.05])
    a = np.vstack([motion, 0.7 * motion, 0.85 * motion]) + sd[:, None] * rng.standard_normal((3, n))
    a[2] += 0.3 * np.sin(2 * np.pi * 70 * t)  # an engine line, ignored by the median
    levels, note = profile.sensor_noise_levels(a, NAMES, fs, min_hz=10.0)
    expected = sd**2 / (fs / 2)  # one-sided white-noise PSD
    assert levels == pytest.approx(expected, rel=0.15)
    assert "median" in note


def test_kinematic_bad_input():
    X, _, _ = _rigid_axle_channels(100, [0.001] * 3)
    with pytest.raises(ValueError, match="midpoint"):
        profile.kinematic_projection(X[:2], ["left", "right"])
    with pytest.raises(ValueError, match="positive"):
        profile.kinematic_projection(X, NAMES, np.array([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="channels x samples"):
        profile.kinematic_projection(X[:, :, None], NAMES)
    levels, note = profile.sensor_noise_levels(X, NAMES, 100.0, min_hz=10.0)
    assert levels is None and "short" in note


def _double_integrated_noise(n_pts, dx, v, accel_psd, rng):
    """White acceleration noise of one-sided PSD accel_psd sampled over distance, integrated
    twice in the frequency domain (no DC), i.e. the noise model of wiener_shrink."""
    n = np.fft.rfftfreq(n_pts, dx)
    psd = np.zeros_like(n)
    psd[1:] = accel_psd * v / (2 * np.pi * n[1:] * v) ** 4
    amp = np.sqrt(psd * n_pts / (2 * dx))
    spec = amp * (rng.standard_normal(n.size) + 1j * rng.standard_normal(n.size)) / np.sqrt(2)
    return np.fft.irfft(spec, n_pts)


def test_wiener_shrink_attenuates_only_where_noise_dominates():
    from effprof import preprocess

    rng = np.random.default_rng(5)
    dx, v, band, n_pts = 0.02, 0.7, (0.05, 2.0), 20000
    n = np.fft.rfftfreq(n_pts, dx)
    spec = np.zeros(n.size, complex)
    spec[1:] = n[1:] ** -1.0 * np.exp(2j * np.pi * rng.uniform(size=n.size - 1))
    # amplitudes for a PSD of 2.56e-6 n^-2 m³ (ISO 8608 class C)
    terrain = preprocess.bandpass(np.fft.irfft(spec, n_pts) * 1.13, 1 / dx, band)
    noise = preprocess.bandpass(_double_integrated_noise(n_pts, dx, v, 1e-5, rng), 1 / dx, band)
    y = terrain + noise
    out, info = profile.wiener_shrink(y, dx, v, 1e-5, band)
    assert np.sqrt(np.mean((out - terrain) ** 2)) < 0.8 * np.sqrt(np.mean((y - terrain) ** 2))
    gains = [b["mean_gain"] for b in info["gain_by_octave"]]
    assert gains[0] < 0.7 and gains[-1] > 0.98  # noise only matters at the long waves
    # no noise: nothing changes (but the mean)
    same, info0 = profile.wiener_shrink(terrain, dx, v, 0.0, band)
    assert np.allclose(same, terrain - terrain.mean())
    assert all(b["mean_gain"] == 1.0 for b in info0["gain_by_octave"])
    with pytest.raises(ValueError, match="accel_noise_psd"):
        profile.wiener_shrink(y, dx, v, -1.0, band)
    with pytest.raises(ValueError, match="speed"):
        profile.wiener_shrink(y, dx, 0.0, 1e-5, band)
