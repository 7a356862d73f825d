"""End-to-end tests of effprof.pipeline on small synthetic runs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from effprof import _core, pipeline
from effprof.io import Run
from effprof.profile import Mode, transmissibility


@pytest.fixture(autouse=True)
def _ica_backend(monkeypatch):
    """The pipeline calls effprof.ica.robustica (the Rust core). Until the core's extension is
    built in this tree, stand in the NumPy reference of the same specification."""
    if not hasattr(_core, "robustica"):
        import effprof.ica
        import effprof.reference

        monkeypatch.setattr(effprof.ica, "robustica", effprof.reference.robustica)


def _power_law(n_pts, dx, rng, C=4e-6, W=2.0, n_min=0.02):
    n = np.fft.rfftfreq(n_pts, dx)
    G = np.zeros_like(n)
    G[1:] = C * n[1:] ** -W
    G[n < n_min] = 0
    spec = np.sqrt(G * n[1] / 2) * n_pts * np.exp(1j * rng.uniform(0, 2 * np.pi, n.size))
    return np.fft.irfft(spec, n_pts)


def make_run(
    length_m=160.0,
    speed_kmh=3.6,
    fs=100.0,
    seed=0,
    noise_acc=0.01,
    dynamics=True,
    with_noise_channel=True,
    bias=0.05,
):
    """Synthetic run: partially coherent sub-Gaussian tracks, bounce/roll dynamics, rigid
    axle midpoint, sensor noise, accelerometer bias and a 40 Hz engine line."""
    rng = np.random.default_rng(seed)
    v = speed_kmh / 3.6
    T = int(length_m / v * fs)
    dxs = v / fs
    common, a, b = (_power_law(T, dxs, rng) for _ in range(3))
    left = np.sqrt(0.6) * common + np.sqrt(0.4) * a
    right = np.sqrt(0.6) * common + np.sqrt(0.4) * b
    sig = left.std()
    left, right = np.tanh(1.5 * left / sig) * sig, np.tanh(1.5 * right / sig) * sig
    t = np.arange(T) / fs
    f = np.fft.rfftfreq(T, 1 / fs)

    def respond(u, mode):
        return np.fft.irfft(np.fft.rfft(u) * transmissibility(f, mode), T) if dynamics else u

    s = respond((left + right) / 2, Mode("bounce", 2.8, 0.06, "sim"))
    d = respond((left - right) / 2, Mode("roll", 6.4, 0.1, "sim"))

    def accel(z):
        return np.fft.irfft(np.fft.rfft(z) * -((2 * np.pi * f) ** 2), T)

    al, ar = accel(s + d), accel(s - d)
    engine = 0.2 * np.sin(2 * np.pi * 40 * t)
    channels = {
        "left": al + bias + 0.3 * engine + noise_acc * rng.normal(size=T),
        "right": ar - bias + 0.3 * engine + noise_acc * rng.normal(size=T),
    }
    if with_noise_channel:
        channels["noise"] = (al + ar) / 2 + engine + noise_acc * rng.normal(size=T)
    return Run(
        name=f"synthetic-{speed_kmh}",
        fs_hz=fs,
        time_s=t,
        accel=channels,
        speed_mps=np.full(T, v),
        reference={"left": left, "right": right},
        truth={"left": left, "right": right},
        vehicle={
            "body_mass_kg": 4800.0,
            "front_mass_fraction": 0.4,
            "front_tyre_stiffness_n_per_m": 300000.0,
            "front_tyre_damping_ns_per_m": 2000.0,
            "track_width_m": 1.8,
        },
        meta={"file": "synthetic", "format": "memory"},
    )


@pytest.fixture(scope="module")
def run():
    return make_run()


def test_default_method_is_one_constant():
    assert pipeline.EstimateConfig().method == pipeline.DEFAULT_METHOD


@pytest.mark.parametrize("method", ["integrate", "sources", "subspace"])
def test_estimate_end_to_end(run, method):
    stages = []
    est = pipeline.estimate(run, pipeline.EstimateConfig(method=method), progress=stages.append)
    assert stages == list(pipeline.STAGES)
    assert est.method == method
    assert est.distance_m[0] == 0.0
    assert np.allclose(np.diff(est.distance_m), 0.02)
    assert est.distance_m[-1] == pytest.approx(160.0, abs=0.1)
    assert est.left_m.shape == est.distance_m.shape == est.right_m.shape
    assert est.displacements.shape == (3, est.distance_m.size)
    assert est.channel_names == ["left", "right", "noise"]
    ref_rms = np.sqrt(np.mean(est.reference["left"] ** 2))
    v = est.validation
    assert set(v) == {"left", "right", "truth"}
    assert set(v["truth"]) == {"left", "right"}
    for track in ("left", "right"):
        assert v[track]["rmse_m"] < 0.8 * ref_rms  # metres, same scale as the profile
        assert v[track]["correlation"] > 0.5
        assert abs(v[track]["lag_m"]) <= est.config.max_lag_m
    if method == "integrate":
        assert est.separation is None
        assert v["left"]["correlation"] > 0.9
    else:
        sep = est.separation
        assert len(sep["roles"]) == len(sep["reasons"]) == sep["sources"].shape[0]
        assert np.asarray(sep["mixing"]).shape == (3, sep["sources"].shape[0])
        if method == "sources":
            assert sorted(sep["roles"]) == ["left", "noise", "right"]
        else:
            assert set(sep["roles"]) <= {"terrain", "noise"} and "terrain" in sep["roles"]
            assert all("kinematic residual" in why for why in sep["reasons"])
            assert len(sep["kinematic_residuals"]) == 3
    rep = est.report
    for key in (
        "effprof_version",
        "run",
        "method",
        "parameters",
        "preprocessing",
        "separation",
        "checks",
        "roughness",
        "validation",
        "figures",
        "warnings",
    ):
        assert key in rep
    assert rep["parameters"] == est.config.to_dict()
    assert rep["preprocessing"]["band_cpm"] == [0.05, 2.0]
    assert rep["preprocessing"]["band_hz_at_mean_speed"] == [
        pytest.approx(0.05),
        pytest.approx(2.0),
    ]
    for track in ("left", "right"):
        r = rep["roughness"][track]
        assert {"rms_m", "C_m3", "W", "r2", "iso_class", "Gd_n0_m3", "band_cpm"} <= set(r)
        assert r["iso_class"] in "ABCDEFGH"
    assert "reference_left" in est.roughness and "truth_right" in est.roughness
    from effprof.report import to_jsonable

    json.dumps(to_jsonable(rep), allow_nan=False)


def test_inverse_filter_vehicle_improves_at_high_speed():
    run_fast = make_run(speed_kmh=5.4, length_m=200.0, seed=1)
    plain = pipeline.estimate(
        run_fast, pipeline.EstimateConfig(method="integrate", inverse_filter="none")
    )
    inv = pipeline.estimate(
        run_fast, pipeline.EstimateConfig(method="integrate", inverse_filter="vehicle")
    )
    data = pipeline.estimate(
        run_fast, pipeline.EstimateConfig(method="integrate", inverse_filter="data")
    )
    e0 = plain.validation["left"]["rmse_m"]
    assert inv.validation["left"]["rmse_m"] < 0.8 * e0
    assert data.validation["left"]["rmse_m"] < 0.8 * e0
    modes = {m["name"]: m for m in data.report["preprocessing"]["inverse_filter"]["modes"]}
    assert modes["bounce"]["fn_hz"] == pytest.approx(2.8, rel=0.1)


def test_two_channel_run_and_validate_without_reference():
    r2 = make_run(with_noise_channel=False, seed=2)
    est = pipeline.estimate(r2, pipeline.EstimateConfig(method="subspace"))
    assert est.channel_names == ["left", "right"]
    assert est.separation["roles"] == ["terrain", "terrain"]
    r2.reference = None
    r2.truth = None
    est2 = pipeline.estimate(r2, pipeline.EstimateConfig(method="integrate"))
    assert est2.validation is None and est2.report["validation"] is None
    with pytest.raises(ValueError, match="nothing to validate"):
        pipeline.validate(est2)


def test_tqdm_like_progress(run):
    class Bar:
        def __init__(self):
            self.n, self.desc = 0, []

        def update(self, k):
            self.n += k

        def set_description(self, d):
            self.desc.append(d)

    bar = Bar()
    pipeline.estimate(run, pipeline.EstimateConfig(method="integrate"), progress=bar)
    assert bar.n == len(pipeline.STAGES) and bar.desc[0] == "integrate"


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"method": "magic"}, "method"),
        ({"inverse_filter": "yes"}, "inverse_filter"),
        ({"band_cpm": (2.0, 0.05)}, "band_cpm"),
        ({"dx_m": 0.5}, "Nyquist"),
        ({"dx_m": -0.02}, "dx_m"),
        ({"n_sources": 1}, "n_sources"),
        ({"detrend_order": 1.5}, "detrend_order"),
        ({"deflation": "none"}, "deflation"),
    ],
)
def test_bad_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        pipeline.EstimateConfig(**kwargs)


def test_config_round_trip():
    cfg = pipeline.EstimateConfig(method="sources", band_cpm=(0.1, 1.0))
    assert pipeline.EstimateConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown"):
        pipeline.EstimateConfig.from_dict({"metod": "sources"})


def test_bad_runs(run):
    import copy

    broken = copy.copy(run)
    broken.accel = {"left": run.accel["left"]}
    with pytest.raises(ValueError, match="'right'"):
        pipeline.estimate(broken)
    dup = copy.copy(run)
    dup.accel = {"left": run.accel["left"], "right": run.accel["left"].copy()}
    with pytest.raises(ValueError, match="duplicate"):
        pipeline.estimate(dup, pipeline.EstimateConfig(method="subspace"))
    with pytest.raises(TypeError, match="Run"):
        pipeline.estimate({"left": 1})
    with pytest.raises(ValueError, match="exceeds"):
        pipeline.estimate(run, pipeline.EstimateConfig(n_sources=4))


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    """60 m of the simulated hard field road at 5.41 km/h, through files like a user's run."""
    from effprof import io, simulate

    sim = simulate.simulate_run("hard_field_road", speed_kmh=5.41, length_m=60.0, seed=0, fs_hz=500)
    return io.read_run(simulate.write_run(sim, tmp_path_factory.mktemp("sim")))


def _mean_rmse(est):
    return np.mean([est.validation["truth"][t]["rmse_m"] for t in ("left", "right")])


def test_default_beats_integrate_on_simulated_hard_road(sim_run):
    # seed fixed; over seeds 0-5 the default's RMSE was 0.56-0.81 of plain integration's
    default = pipeline.estimate(sim_run)
    plain = pipeline.estimate(
        sim_run, pipeline.EstimateConfig(method="integrate", inverse_filter="none")
    )
    assert _mean_rmse(default) < 0.9 * _mean_rmse(plain)
    assert default.method == pipeline.DEFAULT_METHOD
    inv = default.report["preprocessing"]["inverse_filter"]
    assert inv["kind"] == pipeline.DEFAULT_INVERSE_FILTER
    if pipeline.DEFAULT_INVERSE_FILTER == "auto":
        assert inv["applied"] and "bounce frequency" in inv["reason"]


def test_kinematic_method_report(sim_run, run):
    cfg = pipeline.EstimateConfig(method="kinematic", inverse_filter="none")
    est = pipeline.estimate(sim_run, cfg)
    assert est.separation is None  # no ICA in this method
    proj = est.report["projection"]
    assert proj["noise_levels_source"] == "estimated"
    assert len(proj["weights"]["left"]) == 3
    # the simulator's three sensors have equal noise: relative levels near 1, GLS variance < 1
    assert np.allclose(proj["noise_levels"], 1.0, atol=0.35)
    assert all(0.75 < r < 1.0 for r in proj["noise_variance_vs_integration"])
    assert proj["noise_shrinkage"] == "wiener" and set(proj["wiener"]) == {"left", "right"}
    unshrunk = pipeline.estimate(
        sim_run,
        pipeline.EstimateConfig(method="kinematic", inverse_filter="none", noise_shrinkage="none"),
    )
    assert "wiener" not in unshrunk.report["projection"]
    assert not np.allclose(unshrunk.left_m, est.left_m)
    plain = pipeline.estimate(
        sim_run, pipeline.EstimateConfig(method="integrate", inverse_filter="none")
    )
    assert _mean_rmse(est) < _mean_rmse(plain)
    # no tyre filtering in the synthetic run: terrain motion swamps the noise above 10 Hz, the
    # levels are not resolved and the method falls back to plain integration, saying so
    est2 = pipeline.estimate(run, cfg)
    plain2 = pipeline.estimate(
        run, pipeline.EstimateConfig(method="integrate", inverse_filter="none")
    )
    assert est2.report["projection"]["fallback"] == "integrate"
    assert np.array_equal(est2.left_m, plain2.left_m)
    assert any("fell back to plain integration" in w for w in est2.report["warnings"])
    # two channels only (the default method must still work): plain integration, said so
    two = make_run(with_noise_channel=False, seed=2)
    est3 = pipeline.estimate(two, cfg)
    assert est3.report["projection"]["fallback"] == "integrate"
    assert any("no axle-midpoint" in w for w in est3.report["warnings"])


def test_auto_inverse_filter_skips_slow_runs(run):
    slow = make_run(speed_kmh=1.0, length_m=100.0, seed=4)
    est = pipeline.estimate(
        slow, pipeline.EstimateConfig(method="integrate", inverse_filter="auto")
    )
    inv = est.report["preprocessing"]["inverse_filter"]
    # band top 0.56 Hz is 0.2 of the 2.8 Hz bounce: negligible dynamics, not applied
    assert not inv["applied"] and "not applied" in inv["reason"]
    plain = pipeline.estimate(
        slow, pipeline.EstimateConfig(method="integrate", inverse_filter="none")
    )
    assert np.array_equal(est.left_m, plain.left_m)


def test_check_without_ica(run, monkeypatch):
    import effprof.ica

    def no_ica(*args, **kwargs):
        raise AssertionError("check() must not run ICA")

    monkeypatch.setattr(effprof.ica, "robustica", no_ica)
    rep = pipeline.check(run)
    est = pipeline.estimate(run, pipeline.EstimateConfig(method="integrate"))
    assert rep.names == ["left", "right", "noise"]
    assert np.allclose(rep.covariance, est.checks.covariance)
    assert np.allclose(rep.kurtosis, est.checks.kurtosis)
    with pytest.raises(TypeError, match="EstimateConfig"):
        pipeline.check(run, {"method": "integrate"})
    with pytest.raises(TypeError, match="Run"):
        pipeline.check({"left": 1})


def test_kinematic_falls_back_when_midpoint_is_not_kinematic(sim_run):
    import copy

    cfg = pipeline.EstimateConfig(method="kinematic", inverse_filter="none")
    est = pipeline.estimate(sim_run, cfg)
    assert est.report["projection"]["kinematic_consistency"] < 2.0
    # a "midpoint" sensor on a lever: 0.7 x the wheels' mean, not their mean
    bent = copy.copy(sim_run)
    bent.accel = dict(sim_run.accel)
    bent.accel["noise"] = sim_run.accel["noise"] - 0.3 * 0.5 * (
        sim_run.accel["left"] + sim_run.accel["right"]
    )
    est2 = pipeline.estimate(bent, cfg)
    plain = pipeline.estimate(
        bent, pipeline.EstimateConfig(method="integrate", inverse_filter="none")
    )
    proj = est2.report["projection"]
    assert proj["fallback"] == "integrate" and proj["kinematic_consistency"] > 4.0
    assert np.array_equal(est2.left_m, plain.left_m)
    assert any("rigid-axle kinematics" in w for w in est2.report["warnings"])
