"""Reading measurement runs: data tables (CSV, MAT, NPZ, TDMS, HDF5) and run descriptions (TOML).

A *run* is one recording: the vertical accelerations at the two front-wheel centres, optionally the
axle-midpoint reference, the speed, and optionally profiles measured by a profiler. A TOML file
maps the columns of a data file to these roles (paths relative to the TOML file); every TOML
field can also be given as a keyword override, so a bare data file works as well::

    run = read_run("field-road.toml")
    run = read_run("run.csv", left="acc_l", right="acc_r", sample_rate_hz=1000, speed_kmh=3.58)

Everything returned is in SI units (m/s², m, s, m/s). Every problem with the data or the
description raises :class:`RunError` (a ``ValueError``) whose message names the file, the column
and, where it applies, the row, and says how to fix it.

The package: :mod:`~effprof.io.units` (unit factors and spellings), :mod:`~effprof.io.schema`
(the TOML sections and keys, overrides), :mod:`~effprof.io.cli_names` (command-line spellings
of the fields), :mod:`~effprof.io.readers` (one module per table format),
:mod:`~effprof.io.assembly` (a run from a description and its table) and
:mod:`~effprof.io.run` (the :class:`Run` it returns).
"""

from __future__ import annotations

from effprof.io.assembly import read_run
from effprof.io.errors import MissingExtraError, RunError, RunWarning
from effprof.io.readers import read_table
from effprof.io.run import Run
from effprof.io.schema import OVERRIDE_KEYS
from effprof.io.units import ACCEL_UNITS, PROFILE_UNITS, STANDARD_GRAVITY

__all__ = [
    "ACCEL_UNITS",
    "PROFILE_UNITS",
    "OVERRIDE_KEYS",
    "STANDARD_GRAVITY",
    "Run",
    "RunError",
    "RunWarning",
    "MissingExtraError",
    "read_run",
    "read_table",
]
