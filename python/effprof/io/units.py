"""Units of the run channels: the SI factor of every known unit and the spellings seen in files."""

from __future__ import annotations

from effprof.io.errors import RunError

STANDARD_GRAVITY = 9.80665  # m/s² per g (ISO 80000-3)

# canonical unit -> factor to SI
ACCEL_UNITS: dict[str, float] = {"m/s2": 1.0, "g": STANDARD_GRAVITY}
#: accelerometer output in millivolts: the factor comes from the channel's sensitivity (mV/g)
RAW_ACCEL_UNITS: dict[str, float] = {**ACCEL_UNITS, "mV": float("nan")}
PROFILE_UNITS: dict[str, float] = {"m": 1.0, "mm": 1e-3}
DISTANCE_UNITS: dict[str, float] = {"m": 1.0, "mm": 1e-3, "km": 1e3}
TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3}
SPEED_UNITS: dict[str, float] = {"m/s": 1.0, "km/h": 1.0 / 3.6}

# spellings seen in real files -> canonical unit
UNIT_ALIASES = {
    "m/s2": "m/s2",
    "m/s^2": "m/s2",
    "m/s²": "m/s2",
    "m s-2": "m/s2",
    "m*s-2": "m/s2",
    "m/s/s": "m/s2",
    "ms-2": "m/s2",
    "ms^-2": "m/s2",
    "g": "g",
    "mv": "mV",
    "m": "m",
    "km": "km",
    "mm": "mm",
    "s": "s",
    "sec": "s",
    "ms": "ms",
    "m/s": "m/s",
    "km/h": "km/h",
    "kmh": "km/h",
    "kph": "km/h",
}


def clean_unit(text: str) -> str:
    text = text.strip()
    if len(text) >= 2 and text[0] in "[(" and text[-1] in "])":
        text = text[1:-1].strip()
    return text


def canonical_unit(text: str) -> str | None:
    """Canonical spelling of a unit, or None when it is not one effprof knows."""
    key = text.strip().lower()
    return UNIT_ALIASES.get(key, UNIT_ALIASES.get(key.replace(" ", "")))


def resolve_unit(
    declared: str | None,
    file_unit: str | None,
    allowed: dict[str, float],
    default: str,
    what: str,
    declared_where: str,
    warns: list[str],
) -> str:
    """Pick the unit of a column: declared in the description, else stated by the file."""
    names = ", ".join(repr(u) for u in allowed)
    if declared is not None:
        unit = canonical_unit(declared)
        if unit not in allowed:
            raise RunError(f"{declared_where}: unknown unit {declared!r} for {what}; use {names}.")
        if file_unit:
            in_file = canonical_unit(file_unit)
            if in_file in allowed and in_file != unit:
                raise RunError(
                    f"{declared_where} says {what} is in {unit!r} but the file's units row says "
                    f"{file_unit!r}; fix one of them."
                )
            if in_file is None:
                warns.append(
                    f"the file gives unit {file_unit!r} for {what}; using {unit!r} as declared"
                )
        return unit
    if file_unit:
        in_file = canonical_unit(file_unit)
        if in_file not in allowed:
            raise RunError(
                f"the file gives unit {file_unit!r} for {what}, which effprof does not know; "
                f"convert it to one of {names} or declare the unit ({declared_where})."
            )
        return in_file
    return default
