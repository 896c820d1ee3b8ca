"""Tremor recordings: file format, loader with validation, filters, synthetic recordings.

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

Helpers: :func:`detrend`, :func:`bandpass` (zero-phase FFT band-pass; NumPy or JAX
arrays, differentiable), :func:`dominant_frequency`.

Synthetic recordings: :func:`fig3_protocol` (FES-induced extensor tremor, then ECR
+ FCR co-contraction), :func:`sinusoid_protocol` (sinusoidal tremor moment plus
co-contraction steps) and :func:`synthetic_recording` (simulate the model, add
gyroscope white noise and a random-walk bias drift, sample at the chosen rate).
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

__all__ = [
    "FORMAT",
    "COLUMNS",
    "Recording",
    "Protocol",
    "load_recording",
    "save_recording",
    "sensor_noise",
    "recording_inputs",
    "detrend",
    "bandpass",
    "dominant_frequency",
    "fig3_protocol",
    "sinusoid_protocol",
    "synthetic_recording",
]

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

    def replace(self, **changes) -> Recording:
        """Copy with fields changed (e.g. a filtered ``angular_rate``)."""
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
    return Recording(t=t, angular_rate=rate, angle=angle, stim=data, sampling_rate=fs, metadata=meta, source=src)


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
    from .io import atomic_path  # noqa: PLC0415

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


# --------------------------------------------------------------------------------------
# Filters (NumPy or JAX arrays; linear, hence differentiable)
# --------------------------------------------------------------------------------------
def _xp(x):
    import jax.numpy as jnp  # noqa: PLC0415

    return np if isinstance(x, np.ndarray) else jnp


def detrend(x, order: int = 1):
    """Remove a least-squares polynomial trend of degree ``order`` (0 = mean, 1 = line).

    Args:
        x: samples, shape (N,) (NumPy or JAX array; uniform sampling assumed).
        order: polynomial degree >= 0.

    Returns:
        x minus its fitted trend, same shape and array type.
    """
    if not isinstance(order, int) or order < 0:
        raise ValueError(f"order must be an int >= 0, got {order!r}")
    xp = _xp(x)
    n = x.shape[-1]
    s = np.linspace(-1.0, 1.0, n)
    V = np.stack([s**k for k in range(order + 1)], 1)
    # x - V (V⁺ x): the projection onto the trend space without forming the (N, N) projector
    return x - xp.asarray(V) @ (xp.asarray(np.linalg.pinv(V)) @ x)


def bandpass(x, sampling_rate: float, low: float | None = None, high: float | None = None, *,
             transition: float = 0.5):
    """Zero-phase band-pass by FFT with raised-cosine band edges (no scipy needed).

    The gain is 1 in [low, high] Hz, 0 below ``low - transition`` and above
    ``high + transition``, with cosine ramps between; ``low=None`` keeps DC (a
    low-pass), ``high=None`` keeps up to Nyquist (a high-pass).  The series is
    linearly detrended before the FFT and its trend re-added only if ``low`` is None,
    so drift does not leak through the periodic extension.  Linear in ``x``: apply
    the same filter to simulated and recorded series and the fit stays unbiased.

    Args:
        x: samples (N,), NumPy or JAX array.
        sampling_rate: [Hz].
        low, high: band edges [Hz].
        transition: ramp width [Hz] (> 0).

    Returns:
        Filtered samples (N,), same array type.
    """
    if not (sampling_rate > 0):
        raise ValueError(f"sampling_rate must be > 0 Hz, got {sampling_rate!r}")
    if low is not None and high is not None and not (0 <= low < high):
        raise ValueError(f"band edges must satisfy 0 <= low < high, got low={low}, high={high}")
    if transition <= 0:
        raise ValueError(f"transition must be > 0 Hz, got {transition}")
    xp = _xp(x)
    n = x.shape[-1]
    trend = x - detrend(x, 1)
    y = x - trend
    f = np.fft.rfftfreq(n, 1.0 / sampling_rate)
    g = np.ones_like(f)

    def ramp(u):  # 0 -> 1 over u in [0, 1]
        u = np.clip(u, 0.0, 1.0)
        return 0.5 - 0.5 * np.cos(np.pi * u)

    if low is not None:
        g = g * ramp((f - (low - transition)) / transition)
    if high is not None:
        g = g * ramp(((high + transition) - f) / transition)
    out = xp.fft.irfft(xp.fft.rfft(y) * xp.asarray(g), n=n)
    if low is None:
        out = out + trend
    return out


def dominant_frequency(x, sampling_rate: float, fmin: float = 1.0, fmax: float = 20.0, *,
                       segment: float | None = None) -> float:
    """Frequency [Hz] of the largest spectral peak of ``x`` in [fmin, fmax].

    Hann window, 8x zero padding and a parabolic peak interpolation; used as the
    default starting value of the tremor frequency in :func:`wristjax.fit.fit`.
    With ``segment`` [s], the power spectra of Hann segments of that length (50 %
    overlap, Welch) are averaged first: the consistent estimate for a random
    narrow-band signal, where the largest bin of one long periodogram falls anywhere
    in the band.  ``segment=None`` (one segment: the whole series) is the plain form.
    """
    x = np.asarray(x, float)
    x = x - x.mean()
    n = x.shape[0]
    L = n if segment is None else min(n, max(int(round(segment * sampling_rate)), 4))
    nf = 8 * int(2 ** math.ceil(math.log2(max(L, 2))))
    w = np.hanning(L)
    segs = [x[i: i + L] - x[i: i + L].mean() for i in range(0, n - L + 1, max(L // 2, 1))]
    spec = np.sqrt(np.mean([np.abs(np.fft.rfft(s * w, n=nf)) ** 2 for s in segs], axis=0))
    f = np.fft.rfftfreq(nf, 1.0 / sampling_rate)
    sel = np.where((f >= fmin) & (f <= fmax))[0]
    if sel.size < 3:
        raise ValueError(f"no frequencies in [{fmin}, {fmax}] Hz at this sampling rate and length")
    k = sel[np.argmax(spec[sel])]
    if 0 < k < len(spec) - 1:
        a, b, c = np.log(spec[k - 1] + 1e-300), np.log(spec[k] + 1e-300), np.log(spec[k + 1] + 1e-300)
        den = a - 2 * b + c
        off = 0.5 * (a - c) / den if den != 0 else 0.0
        return float(f[k] + off * (f[1] - f[0]))
    return float(f[k])


# --------------------------------------------------------------------------------------
# Protocols and model inputs
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Protocol:
    """An experiment: stimulation schedule on a uniform grid plus the tremor drive.

    Attributes:
        duration: [s]; the recording covers t in [0, duration].
        sampling_rate: [Hz] of the recording and of the stimulation schedule.
        stim: stimulation columns (see :data:`COLUMNS`), each an array of
            round(duration * sampling_rate) + 1 values in SI units, held between samples.
        tremor_amplitude: amplitude A [N·m] of the external tremor moment
            M_e = A sin(2π f t + φ) (0 = none; the paper's §III-A tremor model).
        tremor_frequency: f [Hz].
        tremor_phase: φ [rad].
        u_h: descending drive of every muscle, in [0, 1].
        name: label (written as the recording's ``session``).
    """

    duration: float
    sampling_rate: float
    stim: dict
    tremor_amplitude: float = 0.0
    tremor_frequency: float = 5.0
    tremor_phase: float = 0.0
    u_h: float = 0.0
    name: str = "protocol"

    @property
    def t(self) -> np.ndarray:
        n = int(round(self.duration * self.sampling_rate)) + 1
        return np.arange(n) / self.sampling_rate

    @property
    def drive(self) -> dict:
        """The drive parameters of :mod:`wristjax.fit` (sensor bias and drift are 0)."""
        return dict(tremor_amplitude=self.tremor_amplitude, tremor_frequency=self.tremor_frequency,
                    tremor_phase=self.tremor_phase, bias=0.0, drift=0.0)


def _grid(duration, sampling_rate):
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration must be > 0 s, got {duration!r}")
    if not (sampling_rate > 0 and math.isfinite(sampling_rate)):
        raise ValueError(f"sampling_rate must be > 0 Hz, got {sampling_rate!r}")
    n = int(round(duration * sampling_rate)) + 1
    return np.arange(n) / sampling_rate


def fig3_protocol(*, duration: float = 4.0, t_cocontraction: float = 2.0, burst_frequency: float = 5.0,
                  burst_duty: float = 0.5, burst_amplitude: float = 0.017,
                  cocontraction_amplitude=(0.020, 0.019), pulse_width: float = 250e-6,
                  pulse_frequency: float = 40.0, sampling_rate: float = 100.0) -> Protocol:
    """The paper's Fig. 3 experiment as a stimulation schedule.

    Tremor is induced by bursts of FES on the extensor channel at ``burst_frequency``
    (on for ``burst_duty`` of each period at ``burst_amplitude``); from
    ``t_cocontraction`` on, both channels also carry a constant co-contraction
    stimulation (``cocontraction_amplitude`` = (flexor, extensor) [A]); the extensor
    bursts continue on top (the tremor source keeps going, as in the experiment
    where EDC kept being stimulated).  All pulses: ``pulse_width`` [s] at
    ``pulse_frequency`` [Hz].  With the default recruitment (threshold 12 mA at
    250 µs) the defaults give e_as ≈ 0.13 during bursts and ≈ 0.38 / 0.28
    (flexor / extensor) for the co-contraction; with the default 3-muscle
    parameters the wrist then oscillates ≈ 0.36 rad peak to peak during the bursts
    alone and ≈ 0.14 rad with co-contraction.

    Returns:
        :class:`Protocol` with pulse-train columns for both channels.
    """
    t = _grid(duration, sampling_rate)
    if not (0 < burst_duty < 1):
        raise ValueError(f"burst_duty must lie in (0, 1), got {burst_duty}")
    if not (0 <= t_cocontraction <= duration):
        raise ValueError(f"t_cocontraction must lie in [0, duration], got {t_cocontraction}")
    cf, ce = (float(v) for v in np.broadcast_to(np.asarray(cocontraction_amplitude, float), (2,)))
    burst_on = np.mod(t * burst_frequency + 1e-9, 1.0) < burst_duty
    cc = t >= t_cocontraction - 1e-12
    amp_e = np.where(burst_on, burst_amplitude, np.where(cc, ce, 0.0))
    amp_f = np.where(cc, cf, 0.0)
    stim = {"amplitude_flexor": amp_f, "pulse_width_flexor": np.full_like(t, pulse_width),
            "frequency_flexor": np.full_like(t, pulse_frequency),
            "amplitude_extensor": amp_e, "pulse_width_extensor": np.full_like(t, pulse_width),
            "frequency_extensor": np.full_like(t, pulse_frequency)}
    return Protocol(duration=float(duration), sampling_rate=float(sampling_rate), stim=stim, name="fig3")


def sinusoid_protocol(*, duration: float = 2.0, tremor_amplitude: float = 0.1, tremor_frequency: float = 5.0,
                      tremor_phase: float = 0.0, steps=((0.0, 0.05, 0.05), (1.0, 0.3, 0.3)),
                      sampling_rate: float = 100.0, u_h: float = 0.0) -> Protocol:
    """Sinusoidal tremor moment plus co-contraction steps of the direct FES excitation.

    Args:
        duration: [s].
        tremor_amplitude: A [N·m] of M_e = A sin(2π f t + φ).
        tremor_frequency: f [Hz].
        tremor_phase: φ [rad].
        steps: ``(t_start [s], e_af, e_ae)`` triples: from ``t_start`` on, the flexor /
            extensor FES excitations (in [0, 1]) are held at these values.
        sampling_rate: [Hz].
        u_h: descending drive in [0, 1].

    Returns:
        :class:`Protocol` with ``excitation_flexor`` / ``excitation_extensor`` columns.
    """
    t = _grid(duration, sampling_rate)
    ef, ee = np.zeros_like(t), np.zeros_like(t)
    for ts, a, b in sorted(steps):
        if not (0 <= a <= 1 and 0 <= b <= 1):
            raise ValueError(f"steps: excitations must lie in [0, 1], got {(a, b)}")
        sel = t >= ts - 1e-12
        ef[sel], ee[sel] = a, b
    return Protocol(duration=float(duration), sampling_rate=float(sampling_rate),
                    stim={"excitation_flexor": ef, "excitation_extensor": ee}, tremor_amplitude=float(tremor_amplitude),
                    tremor_frequency=float(tremor_frequency), tremor_phase=float(tremor_phase), u_h=float(u_h),
                    name="sinusoid")


def _stim_signals(stim: dict, t0: float, ts: float, n: int, pulses: bool):
    """Stimulation columns -> (e_a Signal dim 2, PulseTrain Signals or None) on a hold grid."""
    import jax.numpy as jnp  # noqa: PLC0415

    from .inputs import PulseTrain, Signal  # noqa: PLC0415

    def sig(cols):
        v = np.stack([np.asarray(c, float) for c in cols], 1)
        z = jnp.zeros((0, 2))
        return Signal(jnp.zeros((2,)), z, z, z, jnp.asarray(v), jnp.asarray(float(t0)), jnp.asarray(float(ts)),
                      hold=True, extend=True)

    zero = np.zeros(n)
    e_a = sig([stim.get(f"excitation_{ch}", zero) for ch in CHANNELS])
    pt = None
    if pulses:
        pt = PulseTrain(amplitude=sig([stim.get(f"amplitude_{ch}", zero) for ch in CHANNELS]),
                        pulse_width=sig([stim.get(f"pulse_width_{ch}", zero) for ch in CHANNELS]),
                        frequency=sig([stim.get(f"frequency_{ch}", zero) for ch in CHANNELS]),
                        on=sig([stim.get(f"on_{ch}", np.ones(n)) for ch in CHANNELS]))
    return e_a, pt


def recording_inputs(n_muscles: int, stim: dict, t, *, tremor_amplitude=0.0, tremor_frequency=5.0,
                     tremor_phase=0.0, u_h=0.0, pulses: bool | None = None):
    """Model inputs (:class:`wristjax.inputs.Inputs`) for a stimulation schedule.

    Simulation time 0 is the first sample ``t[0]``.  Stimulation columns are held
    between samples; the external moment is the tremor sinusoid (its arguments may
    be JAX tracers, so the fit can differentiate with respect to them).

    Args:
        n_muscles: M.
        stim: stimulation columns (SI), each (N,).
        t: sample times [s], (N,), uniform.
        tremor_amplitude, tremor_frequency, tremor_phase: M_e = A sin(2π f t + φ) [N·m, Hz, rad].
        u_h: descending drive in [0, 1] (scalar).
        pulses: include pulse-train inputs (default: when ``stim`` has amplitude columns).
    """
    import jax.numpy as jnp  # noqa: PLC0415

    from .inputs import Inputs, Signal, constant  # noqa: PLC0415

    t = np.asarray(t, float)
    n = t.shape[0]
    ts = float(np.mean(np.diff(t)))
    if pulses is None:
        pulses = any(k.startswith("amplitude_") for k in stim)
    e_a, pt = _stim_signals(stim, 0.0, ts, n, pulses)
    if any(np.any((np.asarray(stim[k]) < 0) | (np.asarray(stim[k]) > 1)) for k in stim if k.startswith("excitation")):
        raise ValueError("stim: excitation columns must lie in [0, 1]")
    A = jnp.asarray(tremor_amplitude, dtype=jnp.result_type(float)).reshape(1, 1)
    f = jnp.asarray(tremor_frequency, dtype=A.dtype).reshape(1, 1)
    ph = jnp.asarray(tremor_phase, dtype=A.dtype).reshape(1, 1)
    M_e = Signal(jnp.zeros((1,), A.dtype), A, f, ph, jnp.zeros((0, 1), A.dtype), jnp.zeros((), A.dtype),
                 jnp.ones((), A.dtype))
    u = constant(jnp.full((n_muscles,), u_h, dtype=A.dtype), n_muscles)
    return Inputs(u_h=u, e_a=e_a, M_e=M_e, pulses=pt)


# --------------------------------------------------------------------------------------
# Synthetic recordings
# --------------------------------------------------------------------------------------
def sensor_noise(key, n: int, sampling_rate: float, *, noise_std: float = 0.02, bias: float = 0.01,
                 bias_walk: float = 0.002, angle_noise_std: float | None = None) -> dict:
    """The gyroscope (and angle sensor) errors that :func:`synthetic_recording` adds.

    Deterministic in ``key``: the same key gives exactly the errors of the recording
    made with it, so the realised sensor bias of a synthetic recording can be
    reconstructed (e.g. its time average, the value a constant ``bias`` fit estimates).

    Args:
        key: ``jax.random`` key.
        n: number of samples.
        sampling_rate: [Hz].
        noise_std: white rate noise [rad/s]; bias: initial bias [rad/s];
        bias_walk: bias random-walk intensity [rad/s/√s];
        angle_noise_std: white angle noise [rad] (None: no angle).

    Returns:
        dict with ``white`` (n,) [rad/s], ``bias`` (n,) [rad/s] (the walking bias at
        each sample) and ``angle`` (n,) [rad] or None.
    """
    import jax  # noqa: PLC0415

    k1, k2, k3 = jax.random.split(key, 3)
    ts = 1.0 / sampling_rate
    white = noise_std * np.asarray(jax.random.normal(k1, (n,)))
    steps = bias_walk * math.sqrt(ts) * np.asarray(jax.random.normal(k2, (n - 1,)))
    walk = bias + np.concatenate([[0.0], np.cumsum(steps)])
    angle = None if angle_noise_std is None else angle_noise_std * np.asarray(jax.random.normal(k3, (n,)))
    return dict(white=white, bias=walk, angle=angle)


def synthetic_recording(params, protocol: Protocol, key, *, noise_std: float = 0.02, bias: float = 0.01,
                        bias_walk: float = 0.002, angle_noise_std: float | None = None, variant: str = "full",
                        dt: float = 2e-4, subject: str = "synthetic", path=None, units: dict | None = None,
                        tremor_drive=None) -> Recording:
    """A realistic gyroscope recording generated by the model.

    The model is simulated under the protocol (starting at the release equilibrium
    of the t = 0 inputs), the hand's angular rate is sampled at
    ``protocol.sampling_rate`` and the sensor adds white noise (``noise_std``
    [rad/s] per sample; MEMS gyroscopes at 100 Hz: ≈ 0.01–0.05 rad/s) and a bias
    that starts at ``bias`` [rad/s] and drifts as a random walk with intensity
    ``bias_walk`` [rad/s/√s].

    Args:
        params: :class:`~wristjax.params.Params` (the "true" parameters).
        protocol: :class:`Protocol` (:func:`fig3_protocol`, :func:`sinusoid_protocol`).
        key: ``jax.random`` key (the noise is reproducible from it).
        noise_std: gyroscope white noise [rad/s].
        bias: initial sensor bias [rad/s].
        bias_walk: bias random-walk intensity [rad/s/√s] (0 = constant bias).
        angle_noise_std: if given, also record the wrist angle with this white noise [rad].
        variant: model variant ("full" or "simplified").
        dt: integration step [s]; 1/sampling_rate must be a multiple of it.
        subject: label written to the metadata.
        path: if given, also write the recording there (.csv or .npz).
        units: units to write (see :func:`save_recording`).
        tremor_drive: optional :class:`wristjax.drive.TremorDrive`: a stationary
            narrow-band random moment (drawn with ``wristjax.drive.drive_subkey(key)``,
            1 ms samples) added to the protocol's sinusoidal M_e; the sensor noise is
            the same as without it.

    Returns:
        :class:`Recording` (SI).  The noise-free rate is not stored: re-simulate
        with the true parameters for it.
    """
    from .simulate import simulate  # noqa: PLC0415

    if noise_std < 0 or bias_walk < 0 or (angle_noise_std is not None and angle_noise_std < 0):
        raise ValueError("noise_std, bias_walk and angle_noise_std must be >= 0")
    t = protocol.t
    ts = 1.0 / protocol.sampling_rate
    se = int(round(ts / dt))
    if se < 1 or abs(se * dt - ts) > 1e-9 * ts:
        raise ValueError(f"dt = {dt} s must divide the sampling interval 1/sampling_rate = {ts} s")
    inputs = recording_inputs(params.n_muscles, protocol.stim, t, tremor_amplitude=protocol.tremor_amplitude,
                              tremor_frequency=protocol.tremor_frequency, tremor_phase=protocol.tremor_phase,
                              u_h=protocol.u_h)
    if tremor_drive is not None:
        from .drive import drive_signal, drive_subkey  # noqa: PLC0415

        m_e = drive_signal(drive_subkey(key), tremor_drive, duration=float(t[-1]) + ts, base=inputs.M_e)
        inputs = dataclasses.replace(inputs, M_e=m_e)
    tr = simulate(params, inputs, duration=float(t[-1]), dt=dt, variant=variant, save_every=se)
    omega = np.asarray(tr.omega)[: t.shape[0]]
    theta = np.asarray(tr.theta)[: t.shape[0]]
    if not np.all(np.isfinite(omega)):
        raise ValueError("synthetic_recording: the simulation produced NaN (check the parameters / protocol)")
    noise = sensor_noise(key, t.shape[0], protocol.sampling_rate, noise_std=noise_std, bias=bias,
                         bias_walk=bias_walk, angle_noise_std=angle_noise_std)
    white, walk = noise["white"], noise["bias"]
    angle = None if angle_noise_std is None else theta + noise["angle"]
    meta = {"format": FORMAT, "sampling_rate_hz": f"{protocol.sampling_rate:g}", "subject": subject,
            "session": protocol.name, "sensor_axis": "flexion",
            "generator": f"wristjax.synthetic_recording(variant={variant}, noise_std={noise_std}, bias={bias}, "
                         f"bias_walk={bias_walk}, angle_noise_std={angle_noise_std}, dt={dt})"}
    if tremor_drive is not None:
        meta["tremor_drive"] = (f"f0={float(tremor_drive.f0):g} Hz, half_width={float(tremor_drive.half_width):g} Hz, "
                                f"rms={float(tremor_drive.rms):g} N·m")
    rec = Recording(t=t, angular_rate=omega + white + walk, angle=angle,
                    stim={k: np.asarray(v, float) for k, v in protocol.stim.items()},
                    sampling_rate=float(protocol.sampling_rate), metadata=meta)
    if path is not None:
        save_recording(rec, path, units=units)
        rec = rec.replace(source=str(path))
    return rec
