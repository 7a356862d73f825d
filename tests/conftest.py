"""Shared pytest configuration: hypothesis profiles and a report of the effprof build in use."""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

from effprof import reference

# "ci": reproducible (derandomised) and without per-example deadlines, which are unreliable on
# shared CI machines; "dev": random exploration, fewer examples for a fast edit-test loop.
settings.register_profile(
    "ci",
    deadline=None,
    derandomize=True,
    max_examples=40,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "dev",
    deadline=None,
    max_examples=20,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))

# The reference's many small matrix-vector products get slower, not faster, with several BLAS
# threads on a loaded machine (complex gemv: 0.01 s -> 0.7 s per fit measured): use one.
try:
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
    pass
else:
    threadpool_limits(1, user_api="blas")


def pytest_report_header(config):  # noqa: ARG001 - pytest hook signature
    import effprof
    import effprof._core as core

    functions = sorted(name for name in dir(core) if not name.startswith("_"))
    return [
        f"effprof {effprof.__version__} from {os.path.dirname(effprof.__file__)}",
        f"effprof._core from {core.__file__} (exports: {', '.join(functions) or 'none'})",
    ]


class RecordingCore:
    """Stands in for ``effprof._core``: records the arrays it is given, computes with the
    reference (so the wrapper's handling of the results is exercised too)."""

    def __init__(self):
        self.calls = []

    def whiten(self, x, n_components=None, rcond=1e-10):
        self.calls.append(("whiten", x))
        w = reference.whiten(x, n_components, rcond=rcond)
        return w.mean, w.matrix, w.dewhitening, w.eigenvalues

    def robustica(self, x, **options):
        self.calls.append(("robustica", x, options))
        r = reference.robustica(x, **options)
        whitening = r.whitening
        if whitening is not None:
            whitening = (whitening.mean, whitening.matrix, whitening.dewhitening,
                         whitening.eigenvalues)  # fmt: skip
        return {
            "sources": r.sources,
            "mixing": r.mixing,
            "n_iter": r.n_iter,
            "extracting": r.extracting,
            "converged": r.converged,
            "mean": r.mean,
            "whitening": whitening,
        }


@pytest.fixture
def recording_core(monkeypatch):
    """Replace the Rust core seen by ``effprof.ica`` by a :class:`RecordingCore`."""
    from effprof import ica

    core = RecordingCore()
    monkeypatch.setattr(ica, "_core", core)
    return core
