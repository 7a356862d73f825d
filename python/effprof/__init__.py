"""effprof: effective terrain profiles from vehicle vibration, by RobustICA.

The public names are loaded lazily so that ``import effprof`` (and the CLI) stays fast and a
module's optional dependencies are only needed when it is used.
"""

from __future__ import annotations

import importlib
from typing import Any

from effprof._core import __version__

# public name -> module that defines it
_EXPORTS = {
    "robustica": "effprof.ica",
    "RobustICA": "effprof.ica",
    "RobustICAResult": "effprof.ica",
    "whiten": "effprof.ica",
    "Whitening": "effprof.ica",
    "ConvergenceWarning": "effprof.ica",
    "NotFittedError": "effprof.ica",
    "clear_buffer_cache": "effprof.ica",
    "StreamSeparator": "effprof.stream_separator",
    "Run": "effprof.io",
    "read_run": "effprof.io",
    "EstimateConfig": "effprof.config",
    "Estimate": "effprof.pipeline",
    "estimate": "effprof.pipeline",
    "validate": "effprof.pipeline",
    "StreamEstimator": "effprof.streaming",
    "ProfileBlock": "effprof.streaming",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'effprof' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
