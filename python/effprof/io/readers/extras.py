"""Optional dependencies of some formats, imported on use with an error that names the extra."""

from __future__ import annotations

from typing import Any

from effprof.io.errors import MissingExtraError


def import_extra(module: str, extra: str, what: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(
            f"reading {what} needs the optional package {module!r}: pip install 'effprof[{extra}]'"
        ) from exc
