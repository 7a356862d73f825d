"""Diagnostics fit the method; the validation numbers say what they mean."""

from __future__ import annotations

import pytest
from test_pipeline import make_run

from effprof import pipeline


@pytest.fixture(scope="module")
def run():
    return make_run(length_m=60.0)


def test_ica_assumption_warnings_only_under_ica_methods(run):
    plain = pipeline.estimate(run, pipeline.EstimateConfig(method="integrate"))
    ica_only = [w for w in plain.checks.warnings if "kurtosis" in w]
    assert ica_only, "the short run should raise a kurtosis warning in the checks"
    assert not any("kurtosis" in w for w in plain.report["warnings"])
    assert plain.report["checks"]["warnings"]  # still in the checks section
    ica = pipeline.estimate(run, pipeline.EstimateConfig(method="subspace"))
    assert any("kurtosis" in w for w in ica.report["warnings"])


def test_validation_definitions_and_energy_ratio(run):
    est = pipeline.estimate(run, pipeline.EstimateConfig(method="integrate"))
    left = est.validation["left"]
    assert left["energy_ratio"] != pytest.approx(left["nrmse"])
    assert left["energy_ratio"] == pytest.approx(
        (left["rms_estimate_m"] / left["rms_measured_m"]) ** 2, rel=1e-6
    )
    definitions = est.report["validation_definitions"]
    assert "> 0 the estimate lies above" in definitions["ef_percent"]
    assert "near-zero" in definitions["ef_excluded"]
