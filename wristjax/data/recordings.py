"""Tremor recordings: the file format, the loader and the in-memory constructor, both validated.

A *recording* is what a gyroscope on the hand gives (the paper's Fig. 3 setting):
time, angular rate about the flexion-extension axis, optionally the wrist angle,
and optionally the stimulation applied on the two FES channels.

File format (CSV, version ``wristjax-recording-1``)
----------------------------------------------------
A block of ``#`` comment lines holding ``key: value`` metadata, then one column
header line, then one row per sample::

    # format: wristjax-recording-1
    # sampling_rate_hz: 100
    # subject: S01
    # session: fig3-cocontraction
    # sensor_axis: flexion
    # units: time_s=s, angular_rate=deg/s, angle=deg, amplitude_extensor=mA
    time_s,angular_rate,angle,amplitude_extensor,pulse_width_extensor,frequency_extensor
    0.00,0.53,0.01,0,250,40
    ...

Metadata keys: ``format`` (required, ``wristjax-recording-1``), ``sampling_rate_hz``
(required; must match the time column), ``subject``, ``session`` (labels),
``sensor_axis`` (``flexion``: positive rate = flexion, the model's convention;
``extension``: positive = extension, the loader flips the sign), ``units``
(``column=unit`` pairs; required for every column except ``time_s``).  Other keys
are kept in :attr:`Recording.metadata`.

Columns (see :data:`COLUMNS`): ``time_s`` [s] and ``angular_rate`` (rad/s or deg/s)
are required; ``angle`` (rad or deg) is optional; stimulation, per channel
``flexor`` / ``extensor``, either as direct FES excitation ``excitation_<ch>`` in
[0, 1] (the on/off form: 0 = off, 1 = full recruitment) or as a pulse train
``amplitude_<ch>`` (A or mA), ``pulse_width_<ch>`` (s, ms or us) and
``frequency_<ch>`` (Hz), optionally with an on/off gate ``on_<ch>`` (0 or 1,
default 1); the three pulse columns of a channel go together.
Stimulation values hold from their sample to the next one (zero-order hold).

The NPZ form holds the same columns as arrays (same names) plus ``metadata``, a
JSON string with the same keys (``units`` as a dict).

Everything is converted to SI on load (rad/s, rad, A, s, Hz) with the model's sign
convention (θ > 0 = flexion).  The loader raises ``ValueError`` naming the file and
the row (file line) or field for: a missing required column or metadata key,
unknown units, non-numeric cells, time that is duplicated or not increasing, NaN
gaps, a time column that is not uniformly sampled, and a ``sampling_rate_hz`` that
does not match the time column.

Filters live in :mod:`wristjax.signal`; protocols and synthetic recordings in
:mod:`wristjax.data.protocols`.
"""

from __future__ import annotations

import csv
import dataclasses
import io as _io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..io import atomic_path

__all__ = ["FORMAT", "CHANNELS", "COLUMNS", "STIM_COLUMNS", "Recording", "load_recording", "save_recording"]

FORMAT = "wristjax-recording-1"
CHANNELS = ("flexor", "extensor")  # channel 0 = e_af, channel 1 = e_ae (wristjax.params)

# unit name -> factor to SI, per quantity kind
_UNITS = {
    "time": {"s": 1.0},
    "rate": {"rad/s": 1.0, "deg/s": math.pi / 180.0},
    "angle": {"rad": 1.0, "deg": math.pi / 180.0},
    "excitation": {"1": 1.0, "-": 1.0},
    "amplitude": {"A": 1.0, "mA": 1e-3},
    "pulse_width": {"s": 1.0, "ms": 1e-3, "us": 1e-6},
    "frequency": {"Hz": 1.0},
    "gate": {"1": 1.0, "-": 1.0},
}
#: column name -> quantity kind (the unit table used for it)
COLUMNS: dict[str, str] = {"time_s": "time", "angular_rate": "rate", "angle": "angle"}
for _ch in CHANNELS:
    COLUMNS[f"excitation_{_ch}"] = "excitation"
    COLUMNS[f"amplitude_{_ch}"] = "amplitude"
    COLUMNS[f"pulse_width_{_ch}"] = "pulse_width"
    COLUMNS[f"frequency_{_ch}"] = "frequency"
    COLUMNS[f"on_{_ch}"] = "gate"
STIM_COLUMNS = tuple(c for c in COLUMNS if c not in ("time_s", "angular_rate", "angle"))
_SI_UNIT = {"time": "s", "rate": "rad/s", "angle": "rad", "excitation": "1", "amplitude": "A",
            "pulse_width": "s", "frequency": "Hz", "gate": "1"}


@dataclass(frozen=True)
class Recording:
    """One recording in SI units and the model's sign convention (θ > 0 = flexion).

    Attributes:
        t: sample times [s], shape (N,), uniformly spaced, strictly increasing.
        angular_rate: hand angular rate about the flexion-extension axis [rad/s], (N,).
        angle: wrist angle [rad], (N,), or ``None`` when not recorded.
        stim: stimulation columns present (see :data:`COLUMNS`), each (N,) in SI
            (excitation [1], amplitude [A], pulse width [s], frequency [Hz]).
        sampling_rate: [Hz].
        metadata: the header's key/value pairs (``subject``, ``session``,
            ``sensor_axis``, ``units`` as recorded, and any extra keys).
        source: file the recording was read from ("" when built in memory).
    """

    t: np.ndarray
    angular_rate: np.ndarray
    angle: np.ndarray | None = None
    stim: dict = field(default_factory=dict)
    sampling_rate: float = 100.0
    metadata: dict = field(default_factory=dict)
    source: str = ""

    @property
    def n(self) -> int:
        """Number of samples N."""
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """t[-1] - t[0] [s]."""
        return float(self.t[-1] - self.t[0])

    @property
    def label(self) -> str:
        """``subject/session`` (or the file name) for reports."""
        s = "/".join(str(self.metadata.get(k)) for k in ("subject", "session") if self.metadata.get(k))
        return s or (Path(self.source).name if self.source else "recording")

    @property
    def has_pulses(self) -> bool:
        return any(k.startswith("amplitude_") for k in self.stim)

    def __post_init__(self):
        """Validate what was given exactly as the loader does (ValueError naming the field or sample)."""
        cols = {"time_s": self.t, "angular_rate": self.angular_rate}
        if self.angle is not None:
            cols["angle"] = self.angle
        if not isinstance(self.stim, dict):
            raise ValueError(f"Recording: stim must be a dict of columns, got {type(self.stim).__name__}")
        cols.update(self.stim)
        units = {c: _SI_UNIT[COLUMNS[c]] for c in cols if c in COLUMNS and c != "time_s"}
        meta = {"format": FORMAT, "sampling_rate_hz": self.sampling_rate, "units": units}
        t, rate, angle, stim, fs, _ = _checked(self.source or "Recording", cols, meta)
        for name, v in (("t", t), ("angular_rate", rate), ("angle", angle), ("stim", stim), ("sampling_rate", fs)):
            object.__setattr__(self, name, v)

    def replace(self, **changes) -> Recording:
        """Copy with fields changed (e.g. a filtered ``angular_rate``); validated again."""
        return dataclasses.replace(self, **changes)


# --------------------------------------------------------------------------------------
# Validation (shared by the CSV / NPZ loaders and by in-memory construction)
# --------------------------------------------------------------------------------------
def _where(src, row_lines, i):
    if row_lines is None:
        return f"{src}: sample {i}"
    return f"{src}: line {row_lines[i]} (data row {i + 1})"


def _validate(src: str, columns: dict, meta: dict, row_lines=None) -> Recording:
    """Check columns + metadata and convert to a :class:`Recording` (SI units)."""
    t, rate, angle, data, fs, meta = _checked(src, columns, meta, row_lines)
    return Recording(t=t, angular_rate=rate, angle=angle, stim=data, sampling_rate=fs, metadata=meta, source=src)


def _checked(src: str, columns: dict, meta: dict, row_lines=None):
    """The checks of :func:`_validate`; returns (t, rate, angle, stim, sampling rate, metadata) in SI.

    Over 80 lines on purpose: one flat list of checks in the order a file is read, each with its own
    message naming the file, row or column; split, the order (and so which error a user sees first)
    would be spread over several functions.
    """
    fmt = meta.get("format")
    if fmt is None:
        raise ValueError(f"{src}: missing metadata field 'format' (expected '{FORMAT}')")
    if str(fmt) != FORMAT:
        raise ValueError(f"{src}: metadata field 'format' is {fmt!r}; this loader reads '{FORMAT}'")
    for req in ("time_s", "angular_rate"):
        if req not in columns:
            raise ValueError(f"{src}: missing column '{req}' (columns present: {sorted(columns)})")
    unknown = sorted(set(columns) - set(COLUMNS))
    if unknown:
        raise ValueError(f"{src}: unknown column(s) {unknown}; known columns: {list(COLUMNS)}")
    for ch in CHANNELS:
        pulse = [c for c in (f"amplitude_{ch}", f"pulse_width_{ch}", f"frequency_{ch}") if c in columns]
        if pulse and len(pulse) != 3:
            missing = sorted({f"amplitude_{ch}", f"pulse_width_{ch}", f"frequency_{ch}"} - set(pulse))
            raise ValueError(f"{src}: pulse-train columns of channel '{ch}' come in threes; missing {missing}")
        if f"on_{ch}" in columns and not pulse:
            raise ValueError(f"{src}: column 'on_{ch}' (pulse gate) needs the pulse-train columns of channel '{ch}'")
        if pulse and f"excitation_{ch}" in columns:
            raise ValueError(f"{src}: channel '{ch}' has both excitation_{ch} and pulse-train columns; give one")
    units = meta.get("units", {})
    if isinstance(units, str):
        units = _parse_units(src, units)
    if not isinstance(units, dict):
        raise ValueError(f"{src}: metadata field 'units' must be 'column=unit, ...' pairs")
    for c in units:
        if c not in columns:
            raise ValueError(f"{src}: metadata field 'units' names column '{c}', which is not in the file")
    factors = {}
    for c in columns:
        kind = COLUMNS[c]
        u = units.get(c, "s" if c == "time_s" else None)
        if u is None:
            raise ValueError(f"{src}: metadata field 'units' gives no unit for column '{c}' "
                             f"(allowed: {', '.join(_UNITS[kind])})")
        if u not in _UNITS[kind]:
            raise ValueError(f"{src}: unknown unit {u!r} for column '{c}' (allowed: {', '.join(_UNITS[kind])})")
        factors[c] = _UNITS[kind][u]
    n = len(columns["time_s"])
    if n < 2:
        raise ValueError(f"{src}: a recording needs at least 2 samples, got {n}")
    data = {}
    for c, v in columns.items():
        a = np.asarray(v, dtype=float).reshape(-1)
        if a.shape[0] != n:
            raise ValueError(f"{src}: column '{c}' has {a.shape[0]} values, time_s has {n}")
        bad = ~np.isfinite(a)
        if bad.any():
            i0 = int(np.argmax(bad))
            i1 = i0
            while i1 + 1 < n and bad[i1 + 1]:
                i1 += 1
            span = "" if i1 == i0 else f" to {_where(src, row_lines, i1).split(': ', 1)[1]}"
            raise ValueError(f"{_where(src, row_lines, i0)}{span}: NaN/missing value in column '{c}' "
                             f"({int(bad.sum())} missing in all); fill or cut the gap before fitting")
        data[c] = a * factors[c]
    t = data.pop("time_s")
    d = np.diff(t)
    if np.any(d == 0):
        i = int(np.argmax(d == 0)) + 1
        raise ValueError(f"{_where(src, row_lines, i)}: duplicated time {float(t[i]):g} s in column 'time_s'")
    if np.any(d < 0):
        i = int(np.argmax(d < 0)) + 1
        raise ValueError(f"{_where(src, row_lines, i)}: time goes backwards in column 'time_s' "
                         f"({float(t[i]):g} s after {float(t[i - 1]):g} s); time must be strictly increasing")
    fs_meta = meta.get("sampling_rate_hz")
    if fs_meta is None:
        raise ValueError(f"{src}: missing metadata field 'sampling_rate_hz'")
    try:
        fs = float(fs_meta)
    except (TypeError, ValueError):
        raise ValueError(f"{src}: metadata field 'sampling_rate_hz' must be a number, got {fs_meta!r}") from None
    if not (math.isfinite(fs) and fs > 0):
        raise ValueError(f"{src}: metadata field 'sampling_rate_hz' must be > 0, got {fs_meta!r}")
    ts = 1.0 / fs
    jitter = np.abs(d - ts)
    tol = 1e-3 * ts + 1e-9
    if np.any(jitter > tol):
        i = int(np.argmax(jitter > tol)) + 1
        med = float(np.median(d))
        if abs(med - ts) > tol:
            raise ValueError(f"{src}: metadata field 'sampling_rate_hz' = {fs:g} Hz does not match the time "
                             f"column (median spacing {med:.6g} s = {1.0 / med:.6g} Hz)")
        raise ValueError(f"{_where(src, row_lines, i)}: time column is not uniformly sampled at "
                         f"{fs:g} Hz (step {d[i - 1]:.6g} s, expected {ts:.6g} s); resample first")
    axis = str(meta.get("sensor_axis", "flexion")).strip().lower()
    if axis not in ("flexion", "extension"):
        raise ValueError(f"{src}: metadata field 'sensor_axis' must be 'flexion' (positive = flexion) or "
                         f"'extension' (positive = extension), got {meta.get('sensor_axis')!r}")
    sign = 1.0 if axis == "flexion" else -1.0
    rate = sign * data.pop("angular_rate")
    angle = data.pop("angle", None)
    if angle is not None:
        angle = sign * angle
    for c, v in data.items():
        kind = COLUMNS[c]
        if kind == "excitation" and (np.any(v < 0) or np.any(v > 1)):
            i = int(np.argmax((v < 0) | (v > 1)))
            raise ValueError(f"{_where(src, row_lines, i)}: column '{c}' must lie in [0, 1], got {float(v[i]):g}")
        if kind == "gate" and np.any((v != 0) & (v != 1)):
            i = int(np.argmax((v != 0) & (v != 1)))
            raise ValueError(f"{_where(src, row_lines, i)}: column '{c}' is an on/off gate (0 or 1), "
                             f"got {float(v[i]):g}")
        if kind != "excitation" and np.any(v < 0):
            i = int(np.argmax(v < 0))
            raise ValueError(f"{_where(src, row_lines, i)}: column '{c}' must be >= 0, got {float(v[i]):g}")
    meta = dict(meta)
    meta["units"] = {c: units.get(c, "s") for c in columns}
    return t, rate, angle, data, fs, meta


def _parse_units(src, s: str) -> dict:
    out = {}
    for part in s.split(","):
        part = part.strip()
        if not part:
            continue
        if "=" not in part:
            raise ValueError(f"{src}: metadata field 'units': expected 'column=unit', got {part!r}")
        k, v = (x.strip() for x in part.split("=", 1))
        out[k] = v
    return out


# --------------------------------------------------------------------------------------
# Load / save
# --------------------------------------------------------------------------------------
def load_recording(path) -> Recording:
    """Read and validate a recording (``.csv`` or ``.npz``; see the module docstring).

    Args:
        path: file path.

    Returns:
        :class:`Recording` in SI units (rad/s, rad, A, s, Hz), θ > 0 = flexion.

    Raises:
        ValueError: naming the file and the line/row or metadata field at fault.
    """
    p = Path(path)
    if not p.exists():
        raise ValueError(f"{p}: recording file not found")
    if p.suffix.lower() == ".npz":
        return _load_npz(p)
    if p.suffix.lower() != ".csv":
        raise ValueError(f"{p}: unknown recording file type {p.suffix!r} (expected .csv or .npz)")
    meta: dict[str, Any] = {}
    header = None
    rows, lines = [], []
    with open(p, newline="") as fh:
        for lineno, line in enumerate(fh, start=1):
            s = line.strip()
            if not s:
                continue
            if s.startswith("#"):
                body = s.lstrip("#").strip()
                if header is None and ":" in body:
                    k, v = body.split(":", 1)
                    meta[k.strip()] = v.strip()
                continue
            cells = next(csv.reader(_io.StringIO(s)))
            cells = [c.strip() for c in cells]
            if header is None:
                header = cells
                if len(set(header)) != len(header):
                    dup = sorted({c for c in header if header.count(c) > 1})
                    raise ValueError(f"{p}: line {lineno}: repeated column name(s) {dup} in the header")
                continue
            if len(cells) != len(header):
                raise ValueError(f"{p}: line {lineno}: {len(cells)} values but the header has {len(header)} columns")
            vals = []
            for c, x in zip(header, cells, strict=True):
                if x == "" or x.lower() in ("nan", "na", "null"):
                    vals.append(np.nan)
                    continue
                try:
                    vals.append(float(x))
                except ValueError:
                    raise ValueError(f"{p}: line {lineno}: column '{c}' holds {x!r}, not a number") from None
            rows.append(vals)
            lines.append(lineno)
    if header is None:
        raise ValueError(f"{p}: no column header line (expected e.g. 'time_s,angular_rate')")
    arr = np.array(rows, dtype=float).reshape(len(rows), len(header))
    columns = {c: arr[:, j] for j, c in enumerate(header)}
    return _validate(str(p), columns, meta, row_lines=lines)


def _load_npz(p: Path) -> Recording:
    with np.load(p, allow_pickle=False) as z:
        files = dict(z)
    if "metadata" not in files:
        raise ValueError(f"{p}: missing array 'metadata' (a JSON string with format, sampling_rate_hz, units, ...)")
    try:
        meta = json.loads(str(files.pop("metadata")))
    except json.JSONDecodeError as e:
        raise ValueError(f"{p}: array 'metadata' is not valid JSON: {e}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{p}: array 'metadata' must hold a JSON object")
    return _validate(str(p), files, meta)


def _si_columns(rec: Recording) -> tuple[dict, dict]:
    cols = {"time_s": rec.t, "angular_rate": rec.angular_rate}
    if rec.angle is not None:
        cols["angle"] = rec.angle
    cols.update(rec.stim)
    units = {c: _SI_UNIT[COLUMNS[c]] for c in cols if c != "time_s"}
    return cols, units


def save_recording(rec: Recording, path, *, units: dict | None = None) -> Path:
    """Write a recording as ``.csv`` or ``.npz`` (by suffix), atomically.

    Args:
        rec: the recording (SI, θ > 0 = flexion; written with ``sensor_axis: flexion``).
        path: destination; ``.csv`` or ``.npz``.
        units: optional ``column -> unit`` to write some columns in other units
            (e.g. ``{"angular_rate": "deg/s"}``); default SI.

    Returns:
        The path written.
    """
    p = Path(path)
    cols, su = _si_columns(rec)
    units = dict(su, **(units or {}))
    out = {}
    for c, v in cols.items():
        if c == "time_s":
            out[c] = np.asarray(v, float)
            continue
        u = units[c]
        if u not in _UNITS[COLUMNS[c]]:
            raise ValueError(f"units: unknown unit {u!r} for column '{c}'")
        out[c] = np.asarray(v, float) / _UNITS[COLUMNS[c]][u]
    meta = {k: v for k, v in rec.metadata.items() if k not in ("format", "sampling_rate_hz", "units", "sensor_axis")}
    head = {"format": FORMAT, "sampling_rate_hz": f"{rec.sampling_rate:g}", **meta, "sensor_axis": "flexion"}
    if p.suffix.lower() == ".npz":
        with atomic_path(p) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, metadata=json.dumps({**head, "units": {c: units[c] for c in out if c != "time_s"}}), **out)
        return p
    if p.suffix.lower() != ".csv":
        raise ValueError(f"path: recording files end in .csv or .npz, got {p.name!r}")
    with atomic_path(p) as tmp, open(tmp, "w", newline="") as fh:
        for k, v in head.items():
            fh.write(f"# {k}: {v}\n")
        fh.write("# units: " + ", ".join(f"{c}={units[c]}" for c in out if c != "time_s") + "\n")
        w = csv.writer(fh)
        w.writerow(list(out))
        for row in zip(*out.values(), strict=True):
            w.writerow([f"{x:.9g}" for x in row])
    return p
