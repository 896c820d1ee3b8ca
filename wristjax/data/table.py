"""CSV tables with a ``#`` metadata block: reading with file line numbers, numeric columns.

Shared by the recording loader (:mod:`wristjax.data.recordings`), the raw IMU loader
(:mod:`wristjax.data.imu`) and the FES event tables (:mod:`wristjax.data.events`).  Errors name
the file and the line or column.
"""

from __future__ import annotations

import csv
import io as _io
from pathlib import Path

import numpy as np

__all__ = ["read_table", "numeric_column"]


def read_table(p: Path, *, pair_separator: str | None = None):
    """Comment block (``key: value`` pairs), column header and rows of a CSV file, with file line numbers.

    Args:
        p: file path.
        pair_separator: if given, a comment line may hold several ``key: value`` pairs separated by
            it (e.g. ``";"``); else one pair per line.  Comments after the header are ignored.

    Returns:
        (meta, header, rows, lines): metadata dict, column names, rows as lists of stripped cell
        strings (one per column) and the file line number of each row.

    Raises:
        ValueError: naming the file and line: missing file, repeated column names, a row whose
            length differs from the header's, no header, no data rows.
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
                body = s.lstrip("#").strip()
                for part in (body.split(pair_separator) if pair_separator else [body]):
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
        raise ValueError(f"{p}: no column header line (expected e.g. 'time_s,angular_rate,...')")
    if not rows:
        raise ValueError(f"{p}: no data rows after the header")
    return meta, header, rows, lines


def numeric_column(p, header, rows, lines, col):
    """Column ``col`` of :func:`read_table`'s rows as floats (empty, nan, na, null -> NaN).

    Raises:
        ValueError: naming the file, line and column of a cell that is not a number.
    """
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
