"""FES event tables: stimulation changes logged beside a raw trace (see :mod:`wristjax.data.imu`).

``time_s, channel, excitation`` (direct FES excitation in [0, 1]) or
``time_s, channel, amplitude_mA, pulse_width_us, frequency_hz`` (a pulse train; any unit
suffix of the recording format); each row sets that channel (``flexor``/``extensor`` or
0/1) from its time on, until the channel's next row (zero-order hold; 0 before the
first row).  Errors name the file and line.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .imu_table import check_finite, split_unit, unit_factor
from .recordings import CHANNELS
from .table import numeric_column, read_table

__all__ = ["Events", "load_events", "events_to_stim"]


@dataclass(frozen=True)
class Events:
    """FES event table in SI units (each row: from ``time`` on, channel holds these values).

    Attributes:
        time: [s], shape (E,), sorted.
        channel: 0 = flexor, 1 = extensor, (E,) int.
        kind: ``"excitation"`` or ``"pulses"``.
        values: per column, (E,): ``excitation`` [1], or ``amplitude`` [A],
            ``pulse_width`` [s], ``frequency`` [Hz].
        source: file name ("" in memory).
    """

    time: np.ndarray
    channel: np.ndarray
    kind: str
    values: dict
    source: str = ""


_EVENT_KIND = {"excitation": "excitation", "amplitude": "amplitude", "pulse_width": "pulse_width",
               "frequency": "frequency"}


def check_event_range(ev: Events, t_range, src, lines):
    lo, hi = t_range
    bad = (ev.time < lo - 1e-9) | (ev.time > hi + 1e-9)
    if bad.any():
        i = int(np.argmax(bad))
        where = f"line {lines[i]}" if lines is not None else f"event {i}"
        raise ValueError(f"{src}: {where}: event time {ev.time[i]:g} s is outside the recording's time range "
                         f"[{lo:g}, {hi:g}] s")


def load_events(path, *, t_range=None, units: dict | None = None) -> Events:
    """Read an FES event table (see the module docstring).

    Args:
        path: CSV with ``time_s``, ``channel`` and either ``excitation`` or
            ``amplitude_<unit>``, ``pulse_width_<unit>``, ``frequency_hz``.
        t_range: (t_first, t_last) [s] of the recording; events outside raise.
        units: ``{column: unit}`` for columns without a unit in their name.

    Returns:
        :class:`Events` (SI), sorted by time.
    """
    p = Path(path)
    src = str(p)
    meta, header, rows, lines = read_table(p, pair_separator=";")
    units = dict(units or {})
    cols = {}
    for c in header:
        base, unit, raw = split_unit(c)
        if c in units:
            unit, raw = units[c], None
        if base in ("time", "t"):
            cols["time"] = (c, unit or "s", raw)
        elif base == "channel":
            cols["channel"] = (c, None, None)
        elif base in _EVENT_KIND:
            cols[base] = (c, unit or ("1" if base == "excitation" else None), raw)
        else:
            raise ValueError(f"{src}: unknown event column '{c}' (expected time_s, channel, excitation or "
                             f"amplitude_<unit>, pulse_width_<unit>, frequency_hz)")
    for req in ("time", "channel"):
        if req not in cols:
            raise ValueError(f"{src}: missing column '{req}' in the event table (columns: {header})")
    pulse = [k for k in ("amplitude", "pulse_width", "frequency") if k in cols]
    if "excitation" in cols and pulse:
        raise ValueError(f"{src}: give either 'excitation' or the pulse columns, not both")
    if pulse and len(pulse) != 3:
        raise ValueError(f"{src}: pulse columns come in threes (amplitude, pulse_width, frequency); have {pulse}")
    if not pulse and "excitation" not in cols:
        raise ValueError(f"{src}: the event table needs 'excitation' or amplitude/pulse_width/frequency columns")
    kind = "pulses" if pulse else "excitation"
    c, u, raw = cols["time"]
    f, _ = unit_factor(src, c, "time", u, raw)
    time = numeric_column(p, header, rows, lines, c) * f
    check_finite(src, c, time, lines)
    jc = header.index(cols["channel"][0])
    ch = np.empty(len(rows), int)
    for i, r in enumerate(rows):
        v = r[jc].strip().lower()
        if v in ("flexor", "0"):
            ch[i] = 0
        elif v in ("extensor", "1"):
            ch[i] = 1
        else:
            raise ValueError(f"{src}: line {lines[i]}: column '{cols['channel'][0]}' holds {r[jc]!r}; channels "
                             f"are 'flexor'/0 or 'extensor'/1")
    values = {}
    for k in ("excitation",) if kind == "excitation" else ("amplitude", "pulse_width", "frequency"):
        c, u, raw = cols[k]
        f, _ = unit_factor(src, c, k, u, raw)
        v = numeric_column(p, header, rows, lines, c)
        check_finite(src, c, v, lines)
        v = v * f
        bad = (v < 0) | ((v > 1) if k == "excitation" else False)
        if np.any(bad):
            i = int(np.argmax(bad))
            rng = "[0, 1]" if k == "excitation" else ">= 0"
            raise ValueError(f"{src}: line {lines[i]}: column '{c}' must be {rng}, got {v[i] / f:g}")
        values[k] = v
    order = np.argsort(time, kind="stable")
    ev = Events(time=time[order], channel=ch[order], kind=kind, values={k: v[order] for k, v in values.items()},
                source=src)
    if t_range is not None:
        check_event_range(Events(time, ch, kind, values, src), t_range, src, lines)
    return ev


def events_to_stim(events: Events, t) -> dict:
    """Zero-order-hold stimulation columns of the recording format from an event table.

    Args:
        events: :class:`Events`.
        t: sample times [s], (N,).

    Returns:
        dict ``{excitation_<ch>}`` or ``{amplitude_<ch>, pulse_width_<ch>, frequency_<ch>}``
        for the channels with events, each (N,) in SI (0 before the channel's first event).
    """
    t = np.asarray(t, float)
    out = {}
    for c, name in enumerate(CHANNELS):
        sel = events.channel == c
        if not sel.any():
            continue
        te = events.time[sel]
        idx = np.searchsorted(te, t + 1e-9, side="right") - 1
        for k, v in events.values.items():
            ve = v[sel]
            out[f"{k}_{name}"] = np.where(idx >= 0, ve[np.clip(idx, 0, None)], 0.0)
    return out
