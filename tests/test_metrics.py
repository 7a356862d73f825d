"""Tests of effprof.metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from effprof import metrics


def test_rmse_hand_computed():
    y = np.array([1.0, 2.0, 3.0, 4.0])
    s = np.array([1.0, 1.0, 1.0, 1.0])
    # errors 0,1,2,3 -> sqrt(14/4)
    assert metrics.rmse(y, s) == pytest.approx(np.sqrt(3.5))


def test_ef_exactly_as_written_signed():
    s = np.array([1.0, 2.0, -4.0, 0.5])
    y = np.array([1.1, 1.8, -4.4, 0.5])
    # (0.1/1 + -0.2/2 + -0.4/-4 + 0/0.5)/4 *100 = (0.1 - 0.1 + 0.1 + 0)/4*100 = 2.5
    value, excluded = metrics.ef_percent(y, s, threshold=0.0)
    assert value == pytest.approx(2.5)
    assert excluded == 0


def test_ef_near_zero_guard():
    s = np.array([1.0, 1e-9, -2.0, 0.0])
    y = np.array([2.0, 5.0, -1.0, 3.0])
    value, excluded = metrics.ef_percent(y, s, threshold=0.01)
    # kept: (1/1 + 1/-2)/2*100 = 25
    assert value == pytest.approx(25.0)
    assert excluded == 2
    # default threshold: 0.1 * RMS(s) = 0.1*sqrt(5/4)
    value2, excluded2 = metrics.ef_percent(y, s)
    assert (value2, excluded2) == (pytest.approx(25.0), 2)
    with pytest.raises(ValueError, match="below the threshold"):
        metrics.ef_percent(y, s, threshold=10.0)


def test_nrmse_correlation_energy_ratio():
    s = np.array([1.0, -1.0, 1.0, -1.0])
    y = 0.5 * s
    assert metrics.nrmse(y, s) == pytest.approx(0.5)
    assert metrics.energy_ratio(y, s) == pytest.approx(0.25)  # energies, not an error
    assert metrics.correlation(y, s) == pytest.approx(1.0)
    assert metrics.correlation(-y, s) == pytest.approx(-1.0)
    y2 = np.array([1.0, 1.0, -1.0, -1.0])
    assert metrics.correlation(y2, s) == pytest.approx(0.0)
    assert metrics.energy_ratio(y2, s) == pytest.approx(1.0)  # same energy, uncorrelated
    assert metrics.nrmse(y2, s) == pytest.approx(np.sqrt(8 / 4))


def test_align_recovers_lag():
    rng = np.random.default_rng(0)
    dx = 0.02
    base = np.convolve(rng.normal(size=3000), np.ones(20) / 20, mode="same")
    shift = 17
    s = base[100:2100]
    y = base[100 + shift : 2100 + shift]  # y[i] = base[i+17]: y is early -> y[i-17] = s[i]
    y_al, s_al, lag = metrics.align(y, s, dx, max_lag_m=1.0)
    assert lag == pytest.approx(-shift * dx)
    assert np.allclose(y_al, s_al)
    y_late = base[100 - shift : 2100 - shift]
    _, _, lag2 = metrics.align(y_late, s, dx, max_lag_m=1.0)
    assert lag2 == pytest.approx(shift * dx)
    # bounded search: a lag beyond max_lag_m is not found
    _, _, lag3 = metrics.align(y_late, s, dx, max_lag_m=0.1)
    assert abs(lag3) <= 0.1 + 1e-12


def test_compare_dict_and_units():
    x = np.arange(2000) * 0.02
    s = 0.01 * np.sin(2 * np.pi * 0.3 * x) + 0.02
    y = s + 0.001
    out = metrics.compare(y, s, 0.02, max_lag_m=0.5)
    assert out["lag_m"] == 0.0
    assert out["rmse_m"] == pytest.approx(0.001)
    assert out["rmse_mm"] == pytest.approx(1.0)
    assert out["ef_excluded"] == 0
    expected_ef = np.mean(0.001 / s) * 100
    assert out["ef_percent"] == pytest.approx(expected_ef)
    assert set(out) >= {
        "rmse_m",
        "ef_percent",
        "ef_excluded",
        "nrmse",
        "correlation",
        "energy_ratio",
        "lag_m",
    }


@pytest.mark.parametrize(
    "y,s,match",
    [
        (np.ones(5), np.ones(6), "same grid"),
        (np.ones((2, 5)), np.ones((2, 5)), "1-D"),
        (np.array([1.0, np.inf]), np.ones(2), "NaN"),
        (np.array(["a", "b"]), np.ones(2), "numeric"),
    ],
)
def test_bad_input(y, s, match):
    with pytest.raises((ValueError, TypeError), match=match):
        metrics.rmse(y, s)


def test_zero_reference_errors():
    with pytest.raises(ValueError, match="zero"):
        metrics.nrmse(np.ones(4), np.zeros(4))
    with pytest.raises(ValueError, match="constant"):
        metrics.correlation(np.ones(4), np.arange(4.0))


finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@given(
    arrays(np.float64, 64, elements=finite),
    arrays(np.float64, 64, elements=finite),
    st.floats(1e-3, 1e3),
)
def test_scale_free_measures_property(y, s, scale):
    if np.sqrt(np.mean(s**2)) < 1e-3:
        return
    assert metrics.rmse(scale * y, scale * s) == pytest.approx(scale * metrics.rmse(y, s))
    assert metrics.nrmse(scale * y, scale * s) == pytest.approx(metrics.nrmse(y, s))
    assert metrics.energy_ratio(scale * y, scale * s) == pytest.approx(metrics.energy_ratio(y, s))
    assert metrics.rmse(y, s) == pytest.approx(metrics.rmse(s, y))
    assert metrics.ef_percent(s, s, 0.0)[0] == 0.0 or np.any(s == 0)
