"""CSV tables of raw sensor data: reading with line numbers, units from column names, checks.

Shared by :mod:`wristjax.data.imu` (IMU traces) and :mod:`wristjax.data.events` (FES event tables).
Errors name the file and the line or column.
"""

from __future__ import annotations

import csv
import io as _io
import re
from pathlib import Path

import numpy as np

from .recordings import UNITS

__all__ = ["G0", "read_table", "numeric_column", "split_unit", "unit_factor", "check_finite"]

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


# --------------------------------------------------------------------------------------
# CSV reading
# --------------------------------------------------------------------------------------
def read_table(p: Path):
    """Comment block (``key: value`` pairs), header and numeric rows, with file line numbers.

    Non-numeric cells raise naming the line and column, except in ``text_columns``
    (returned as strings).  Empty cells / nan / na become NaN.
    """
    if not p.exists():
        raise ValueError(f"{p}: file not found")
    meta, header, rows, lines = {}, None, [], []
    with open(p, newline="") as fh:
        for lineno, line in enumerate(fh, start=1):
            s = line.strip()
            if not s:
                continue
            if s.startswith("#"):
                for part in s.lstrip("#").split(";"):
                    if ":" in part and header is None:
                        k, v = part.split(":", 1)
                        meta[k.strip()] = v.strip()
                continue
            cells = [c.strip() for c in next(csv.reader(_io.StringIO(s)))]
            if header is None:
                if len(set(cells)) != len(cells):
                    dup = sorted({c for c in cells if cells.count(c) > 1})
                    raise ValueError(f"{p}: line {lineno}: repeated column name(s) {dup} in the header")
                header = cells
                continue
            if len(cells) != len(header):
                raise ValueError(f"{p}: line {lineno}: malformed row: {len(cells)} values but the header has "
                                 f"{len(header)} columns")
            rows.append(cells)
            lines.append(lineno)
    if header is None:
        raise ValueError(f"{p}: no column header line (expected e.g. 'time_s,gyro_x_deg_s,...')")
    if not rows:
        raise ValueError(f"{p}: no data rows after the header")
    return meta, header, rows, lines


def numeric_column(p, header, rows, lines, col):
    j = header.index(col)
    out = np.empty(len(rows))
    for i, r in enumerate(rows):
        x = r[j]
        if x == "" or x.lower() in ("nan", "na", "null"):
            out[i] = np.nan
            continue
        try:
            out[i] = float(x)
        except ValueError:
            raise ValueError(f"{p}: line {lines[i]}: column '{col}' holds {x!r}, not a number") from None
    return out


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
