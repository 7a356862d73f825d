"""How each run-description field is spelled on the command line (for messages: what to type)."""

from __future__ import annotations

CLI_OPTION = {
    "file": "--file",
    "sample_rate_hz": "--fs",
    "time_column": "--time-column",
    "speed_kmh": "--speed-kmh",
    "speed_column": "--speed-column",
    "speed_units": "--speed-units",
    "distance_column": "--distance-column",
    "name": "--name",
    "left": "--left",
    "right": "--right",
    "noise": "--noise",
    "units": "--units",
    "reference_left": "--reference-left",
    "reference_right": "--reference-right",
    "reference_units": "--reference-units",
    "truth_left": "--truth-left",
    "truth_right": "--truth-right",
    "truth_units": "--truth-units",
}
