"""Units of raw sensor tables: unit tables, units from column names, finite-value checks.

Shared by :mod:`wristjax.data.imu` (IMU traces) and :mod:`wristjax.data.events` (FES event tables).
Errors name the file and the line or column.
"""

from __future__ import annotations

import re

import numpy as np

from .recordings import UNITS

__all__ = ["G0", "split_unit", "unit_factor", "check_finite"]

G0 = 9.80665  # standard gravity [m/s²]

# unit tables: quantity kind -> {unit: factor to SI}; rate, time, amplitude, width, frequency
# come from the recording format, acceleration is new here.
_IMU_UNITS = {
    "time": {"s": 1.0, "ms": 1e-3},
    "rate": dict(UNITS["rate"]),
    "accel": {"m/s^2": 1.0, "g": G0},
    "excitation": dict(UNITS["excitation"]),
    "amplitude": dict(UNITS["amplitude"]),
    "pulse_width": dict(UNITS["pulse_width"]),
    "frequency": dict(UNITS["frequency"]),
}
# spellings of units in column names / arguments -> canonical unit
_ALIASES = {
    "s": "s", "sec": "s", "ms": "ms",
    "deg/s": "deg/s", "deg_s": "deg/s", "dps": "deg/s", "°/s": "deg/s",
    "rad/s": "rad/s", "rad_s": "rad/s", "rps": "rad/s",
    "g": "g", "m/s^2": "m/s^2", "m/s2": "m/s^2", "m_s2": "m/s^2", "mps2": "m/s^2", "m/s²": "m/s^2",
    "m_s_2": "m/s^2",
    "1": "1", "-": "1", "a": "A", "ma": "mA", "us": "us", "µs": "us", "hz": "Hz",
}
_SUFFIXES = ("deg_s", "rad_s", "dps", "rps", "m_s_2", "m_s2", "mps2", "ms", "s", "g", "hz", "ma", "us", "a")


def split_unit(name: str):
    """Column name -> (base name, canonical unit or None, unit as written or None)."""
    m = re.match(r"^(.*?)\s*[\[(]\s*([^\])]+?)\s*[\])]$", name)
    if m:
        raw = m.group(2)
        return m.group(1).strip().lower(), _ALIASES.get(raw.lower(), _ALIASES.get(raw)), raw
    low = name.lower()
    for suf in _SUFFIXES:
        if low.endswith("_" + suf) and len(low) > len(suf) + 1:
            return low[: -len(suf) - 1], _ALIASES[suf], suf
    return low, None, None


def unit_factor(src, col, kind, unit, raw=None):
    allowed = ", ".join(_IMU_UNITS[kind])
    if unit is None:
        if raw is not None:
            raise ValueError(f"{src}: unknown unit {raw!r} in column '{col}' (allowed: {allowed})")
        raise ValueError(f"{src}: no unit for column '{col}': give units={{'{col}': ...}} ({allowed}) or put the "
                         f"unit in its name (e.g. '{col}_deg_s')")
    canon = _ALIASES.get(str(unit).lower(), _ALIASES.get(str(unit), str(unit)))
    if canon not in _IMU_UNITS[kind]:
        raise ValueError(f"{src}: unknown unit {unit!r} for column '{col}' (allowed: {allowed})")
    return _IMU_UNITS[kind][canon], canon


def check_finite(src, col, a, lines):
    bad = ~np.isfinite(a)
    if bad.any():
        i0 = int(np.argmax(bad))
        i1 = i0
        while i1 + 1 < a.shape[0] and bad[i1 + 1]:
            i1 += 1
        span = "" if i1 == i0 else f" to line {lines[i1]}"
        raise ValueError(f"{src}: line {lines[i0]}{span}: NaN/missing value in column '{col}' "
                         f"({int(bad.sum())} missing in all); fill or cut the gap first")
