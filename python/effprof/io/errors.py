"""Errors and warnings raised while reading runs."""

from __future__ import annotations


class RunError(ValueError):
    """A problem with a run's data file or description (the message says what and how to fix)."""


class MissingExtraError(RunError):
    """An optional dependency needed for a file format is not installed."""


class RunWarning(UserWarning):
    """Something in a run looks suspicious but can still be processed."""
