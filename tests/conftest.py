"""Shared pytest configuration: hypothesis profiles and a report of the effprof build in use."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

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


def pytest_report_header(config):  # noqa: ARG001 - pytest hook signature
    import effprof
    import effprof._core as core

    functions = sorted(name for name in dir(core) if not name.startswith("_"))
    return [
        f"effprof {effprof.__version__} from {os.path.dirname(effprof.__file__)}",
        f"effprof._core from {core.__file__} (exports: {', '.join(functions) or 'none'})",
    ]
