"""Raw IMU traces: CSV import, unit conversion, the flexion-extension axis, FES event tables.

A *raw IMU trace* is what a watch or a hand-mounted sensor gives: a time column and
1-3 gyroscope axes (deg/s or rad/s) in the sensor's own frame, optionally 1-3
accelerometer axes (g or m/s²), at a constant sampling rate, with no model-ready
columns.  :func:`load_imu` reads one into an :class:`ImuRecording` (SI units: s,
rad/s, m/s², Hz) and reduces the gyroscope to one angular rate about the hand's
flexion-extension axis, taken from

* a named axis (``axis="x"`` or a column name),
* a given direction in the sensor frame (``axis=(0.2, 0.9, 0.1)``, normalised), or
* the principal axis of the tremor band (``axis="pca"``, the default for 2-3 axes):
  the gyroscope is band-passed to ``tremor_band`` (3-8 Hz,
  :func:`wristjax.signal.bandpass`) and the axis is the leading eigenvector of the
  3 x 3 covariance of the band-passed rates.

Whatever the method, :attr:`AxisInfo.tremor_power_fraction` says how much of the
tremor-band power of all axes together the chosen axis keeps (uᵀCu / tr C for the
band-passed covariance C; 1 = all of it).  The principal axis maximises it; its sign
is arbitrary (the largest direction component is made positive): a watch cannot tell
flexion from extension, so pass ``flexion_sign=-1`` where the mounting says so.

CSV layout (the shipped trace ``../shared/data/paradigma_ppp_watch/gyroscope_0_365s.csv``
loads with no options)::

    # any comment lines; "key: value" pairs (e.g. sampling_rate_hz: 100) are kept
    time_s,gyro_x_deg_s,gyro_y_deg_s,gyro_z_deg_s[,acc_x_g,...]
    0.00,-115.671,32.0122,-26.0976
    ...

Column names carrying their unit are recognised: a suffix (``_deg_s``, ``_dps``,
``_rad_s``, ``_g``, ``_m_s2``, ``_mps2``, ``_s``, ``_ms``) or a bracket
(``gyro_x [deg/s]``, ``acc_z (m/s^2)``).  Gyroscope columns start with ``gyro``/``gyr``/
``omega``/``angular_rate``, accelerometer columns with ``acc``, the time column is
``time``/``t``/``timestamp`` (with a unit).  Anything else is given by arguments:
``time_column``, ``gyro_columns``, ``accel_columns`` (names) and ``units``
(``{column: unit}``).

An optional FES *event table* (:func:`load_events`, a separate CSV) lists stimulation
changes: ``time_s, channel, excitation`` (direct FES excitation in [0, 1]) or
``time_s, channel, amplitude_mA, pulse_width_us, frequency_hz`` (a pulse train; any
unit suffix of the recording format); each row sets that channel (``flexor``/
``extensor`` or 0/1) from its time on, until the channel's next row (zero-order hold;
0 before the first row).  Its times must lie in the recording's time range.

Every malformed input raises ``ValueError`` naming the file and the line, column or
argument: unknown units, NaN gaps, a time column that is not strictly increasing or
not uniformly sampled, a missing column or axis, a malformed row, an event out of
range.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..signal import bandpass
from .events import Events, check_event_range, events_to_stim, load_events
from .imu_table import check_finite, split_unit, unit_factor
from .recordings import FORMAT, Recording
from .table import numeric_column, read_table

__all__ = [
    "TREMOR_BAND",
    "AxisInfo",
    "Events",
    "ImuRecording",
    "load_imu",
    "load_events",
    "tremor_axis",
    "events_to_stim",
]
# Events, load_events and events_to_stim live in wristjax.data.events (re-exported here).

#: default tremor band [Hz] of the principal-axis estimate (and of :mod:`wristjax.data.episodes`)
TREMOR_BAND = (3.0, 8.0)
#: samples this close to either end [s] are left out of the band covariance: the FFT band-pass
#: (:func:`wristjax.signal.bandpass`, 0.5 Hz ramps) smears the wrap-around step over ≈ 1/0.5 Hz
EDGE_S = 2.0

_GYRO_PREFIX = ("gyroscope", "gyro", "gyr", "angular_rate", "omega")
_ACC_PREFIX = ("accelerometer", "accel", "acc")
_TIME_NAMES = ("time", "t", "timestamp")


@dataclass(frozen=True)
class AxisInfo:
    """Which flexion-extension axis was used and what it keeps.

    Attributes:
        method: ``"named"`` (one sensor axis), ``"direction"`` (a given vector) or
            ``"pca"`` (principal axis of the tremor band).
        direction: unit vector in the sensor frame, shape (K,) for K gyroscope axes
            (already multiplied by ``flexion_sign``).
        label: the axis name (``"x"``), the vector, or ``"pca"``.
        tremor_band: (low, high) [Hz] of the band the power fraction is measured in.
        tremor_power_fraction: fraction of the tremor-band power of all K axes that the
            projection keeps, uᵀCu / tr C, in [0, 1].
        spans: time spans [s] the covariance was computed over (None = whole trace).
    """

    method: str
    direction: np.ndarray
    label: str
    tremor_band: tuple
    tremor_power_fraction: float
    spans: tuple | None = None


@dataclass(frozen=True)
class ImuRecording:
    """A raw IMU trace in SI units, reduced to one flexion-extension rate.

    Attributes:
        t: sample times [s], (N,), uniform and strictly increasing.
        rate: angular rate about the flexion-extension axis [rad/s], (N,).
        gyro: the gyroscope axes [rad/s], (N, K).
        gyro_axes: names of the K axes (``"x"``, ``"y"``, ``"z"``).
        axis: :class:`AxisInfo` (how ``rate`` was made).
        fs: sampling rate [Hz].
        accel: accelerometer [m/s²], (N, KA), or None.
        accel_axes: names of the KA accelerometer axes.
        events: :class:`Events` or None.
        metadata: the comment block's ``key: value`` pairs and the column units read.
        source: file the trace was read from.
    """

    t: np.ndarray
    rate: np.ndarray
    gyro: np.ndarray
    gyro_axes: tuple
    axis: AxisInfo
    fs: float
    accel: np.ndarray | None = None
    accel_axes: tuple = ()
    events: Events | None = None
    metadata: dict = field(default_factory=dict)
    source: str = ""

    @property
    def n(self) -> int:
        """Number of samples N."""
        return int(self.t.shape[0])

    def with_axis(self, axis="pca", *, tremor_band=TREMOR_BAND, spans=None, flexion_sign: float = 1.0):
        """Copy with ``rate`` re-projected (e.g. the principal axis over detected episodes).

        Args:
            axis: as in :func:`load_imu`.
            tremor_band: (low, high) [Hz].
            spans: (start, end) pairs [s]: compute the band covariance over these only.
            flexion_sign: +1 or -1, multiplies the direction.
        """
        info = tremor_axis(self.gyro, self.fs, axis, axes=self.gyro_axes, tremor_band=tremor_band, t=self.t,
                           spans=spans, flexion_sign=flexion_sign, src=self.source or "imu")
        return dataclasses.replace(self, rate=self.gyro @ info.direction, axis=info)

    def to_recording(self, *, subject: str = "", session: str = "") -> Recording:
        """The :class:`~wristjax.data.Recording` (rate, and stimulation from the events).

        Events become zero-order-hold stimulation columns (:func:`events_to_stim`).  The
        sign convention is the axis's (see :class:`AxisInfo`); no wrist angle.
        """
        stim = events_to_stim(self.events, self.t) if self.events is not None else {}
        meta = {"format": FORMAT, "subject": subject or self.metadata.get("subject", ""), "session": session or "imu",
                "sensor_axis": "flexion", "imu_axis": self.axis.label,
                "imu_tremor_power_fraction": f"{self.axis.tremor_power_fraction:.4f}"}
        # the constructor validates the SI columns exactly as the recording loader does
        return Recording(t=self.t, angular_rate=self.rate, stim=stim, sampling_rate=float(self.fs), metadata=meta,
                         source=self.source)


def _check_time(src, col, t, lines, sampling_rate, meta, tol):
    """Strictly increasing, uniform time; returns the sampling rate [Hz]."""
    if t.shape[0] < 2:
        raise ValueError(f"{src}: a trace needs at least 2 samples, got {t.shape[0]}")
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0)) + 1
        what = "duplicated" if d[i - 1] == 0 else "goes backwards"
        raise ValueError(f"{src}: line {lines[i]}: time {what} in column '{col}' ({t[i]:g} s after "
                         f"{t[i - 1]:g} s); time must be strictly increasing")
    ts = float(np.median(d))
    fs = 1.0 / ts
    given = sampling_rate if sampling_rate is not None else meta.get("sampling_rate_hz")
    if given is not None:
        try:
            fs_g = float(str(given).split()[0])
        except ValueError:
            raise ValueError(f"{src}: sampling_rate_hz {given!r} is not a number") from None
        if not (fs_g > 0 and math.isfinite(fs_g)):
            raise ValueError(f"{src}: sampling_rate must be > 0 Hz, got {given!r}")
        if abs(fs_g * ts - 1.0) > tol:
            raise ValueError(f"{src}: sampling rate {fs_g:g} Hz does not match the time column "
                             f"(median spacing {ts:.6g} s = {fs:.6g} Hz)")
        fs, ts = fs_g, 1.0 / fs_g
    jit = np.abs(d - ts) > tol * ts
    if jit.any():
        i = int(np.argmax(jit)) + 1
        raise ValueError(f"{src}: line {lines[i]}: time column '{col}' is not uniformly sampled at {fs:g} Hz "
                         f"(step {d[i - 1]:.6g} s, expected {ts:.6g} s; tolerance {tol:g} of a step); resample "
                         f"or cut the gap first")
    return fs


def _role(base: str):
    """(role, axis label) of a column base name: role in {'time', 'gyro', 'accel', None}."""
    if base in _TIME_NAMES:
        return "time", ""
    for kind, prefixes in (("gyro", _GYRO_PREFIX), ("accel", _ACC_PREFIX)):
        for pre in prefixes:
            if base.startswith(pre):
                return kind, base[len(pre):].strip("_ ") or base
    return None, ""


def _pick_columns(src, header, time_column, gyro_columns, accel_columns):
    parsed = {c: split_unit(c) for c in header}
    roles = {c: _role(parsed[c][0]) for c in header}
    for name, cols in (("gyro_columns", gyro_columns), ("accel_columns", accel_columns),
                       ("time_column", None if time_column is None else [time_column])):
        for c in cols or ():
            if c not in header:
                raise ValueError(f"{src}: {name}: column '{c}' is not in the file (columns: {header})")
    if time_column is None:
        cand = [c for c in header if roles[c][0] == "time"]
        if len(cand) != 1:
            raise ValueError(f"{src}: cannot tell the time column ({'none' if not cand else cand} of {header} look "
                             f"like one); give time_column=")
        time_column = cand[0]
    if gyro_columns is None:
        gyro_columns = [c for c in header if roles[c][0] == "gyro"]
        if not gyro_columns:
            raise ValueError(f"{src}: no gyroscope column found in {header} (names starting with 'gyro'); give "
                             f"gyro_columns=")
    if accel_columns is None:
        accel_columns = [c for c in header if roles[c][0] == "accel"]
    for name, cols in (("gyro_columns", gyro_columns), ("accel_columns", accel_columns)):
        if len(cols) > 3:
            raise ValueError(f"{src}: {name}: at most 3 axes, got {list(cols)}")
    if not (1 <= len(gyro_columns)):
        raise ValueError(f"{src}: gyro_columns: need 1-3 gyroscope columns")
    return parsed, roles, time_column, list(gyro_columns), list(accel_columns)


def _axis_names(cols, parsed, roles):
    names = []
    for c in cols:
        lab = roles[c][1] or parsed[c][0]
        names.append(lab if lab not in names else c)
    return tuple(names)


def load_imu(path, *, time_column: str | None = None, gyro_columns=None, accel_columns=None,
             units: dict | None = None, axis=None, flexion_sign: float = 1.0, tremor_band=TREMOR_BAND,
             sampling_rate: float | None = None, events=None, time_tolerance: float = 1e-3) -> ImuRecording:
    """Read a raw IMU CSV trace into SI units and reduce it to one flexion-extension rate.

    Args:
        path: the CSV file (see the module docstring for the layout).
        time_column: name of the time column (default: the one named time/t/timestamp).
        gyro_columns: 1-3 gyroscope column names (default: those starting with ``gyro``).
        accel_columns: 0-3 accelerometer column names (default: those starting with ``acc``).
        units: ``{column: unit}`` for columns whose names carry no unit (time: s, ms;
            gyroscope: deg/s, rad/s; accelerometer: g, m/s^2).
        axis: flexion-extension axis: an axis name (``"x"``) or gyroscope column name, a
            direction vector of length K (sensor frame), or ``"pca"`` (principal axis of
            the tremor band; default for K >= 2; a single axis is used as is).
        flexion_sign: +1 or -1, multiplies the chosen direction (a watch cannot tell).
        tremor_band: (low, high) [Hz] for the principal axis and the power fraction.
        sampling_rate: expected rate [Hz]; default: the ``sampling_rate_hz`` comment if
            present, else 1 / median time step.
        events: an :class:`Events` table or the path of an event CSV (:func:`load_events`).
        time_tolerance: allowed jitter of the time step, as a fraction of a step.

    Returns:
        :class:`ImuRecording` (t [s], rate [rad/s], gyro [rad/s], accel [m/s²], fs [Hz]).

    Raises:
        ValueError: naming the file and line, column or argument at fault.
    """
    p = Path(path)
    src = str(p)
    if flexion_sign not in (1, -1, 1.0, -1.0):
        raise ValueError(f"flexion_sign must be +1 or -1, got {flexion_sign!r}")
    meta, header, rows, lines = read_table(p, pair_separator=";")
    parsed, roles, tcol, gcols, acols = _pick_columns(src, header, time_column, gyro_columns, accel_columns)
    units = dict(units or {})
    for c in units:
        if c not in header:
            raise ValueError(f"{src}: units: column '{c}' is not in the file (columns: {header})")

    def column(c, kind):
        u, raw = units.get(c, parsed[c][1]), None if c in units else parsed[c][2]
        f, canon = unit_factor(src, c, kind, u, raw)
        a = numeric_column(p, header, rows, lines, c)
        check_finite(src, c, a, lines)
        return a * f, canon

    t, tu = column(tcol, "time")
    fs = _check_time(src, tcol, t, lines, sampling_rate, meta, time_tolerance)
    read_units = {tcol: tu}

    def stacked(cols, kind):
        read = [column(c, kind) for c in cols]
        read_units.update({c: u for c, (_, u) in zip(cols, read, strict=True)})
        return np.stack([a for a, _ in read], 1) if cols else None

    gyro = stacked(gcols, "rate")
    accel = stacked(acols, "accel")
    g_axes = _axis_names(gcols, parsed, roles)
    if axis is None:
        axis = "pca" if len(gcols) > 1 else g_axes[0]
    if isinstance(axis, str) and axis in gcols:
        axis = g_axes[gcols.index(axis)]
    info = tremor_axis(gyro, fs, axis, axes=g_axes, tremor_band=tremor_band, flexion_sign=flexion_sign, src=src)
    if events is not None and not isinstance(events, Events):
        events = load_events(events, t_range=(float(t[0]), float(t[-1])))
    elif events is not None:
        check_event_range(events, (float(t[0]), float(t[-1])), events.source or "events", None)
    meta = dict(meta, units=read_units, gyro_columns=gcols, accel_columns=acols)
    return ImuRecording(t=t, rate=gyro @ info.direction, gyro=gyro, gyro_axes=g_axes, axis=info, fs=float(fs),
                        accel=accel, accel_axes=_axis_names(acols, parsed, roles), events=events, metadata=meta,
                        source=src)


# --------------------------------------------------------------------------------------
# the flexion-extension axis
# --------------------------------------------------------------------------------------
def tremor_axis(gyro, fs: float, axis="pca", *, axes=None, tremor_band=TREMOR_BAND, t=None, spans=None,
                flexion_sign: float = 1.0, src: str = "imu") -> AxisInfo:
    """The flexion-extension direction and the fraction of tremor-band power it keeps.

    Args:
        gyro: angular rates [rad/s], (N, K).
        fs: sampling rate [Hz].
        axis: an axis name in ``axes``, a direction (K,), or ``"pca"``.
        axes: names of the K axes (default x, y, z).
        tremor_band: (low, high) [Hz]; each axis is band-passed with
            :func:`wristjax.signal.bandpass` before the covariance C (K, K), which
            leaves out the first and last :data:`EDGE_S` seconds (the filter's edge
            transient; 1/8 of the trace when shorter than 16 s).
        t: sample times [s], (N,), needed with ``spans``.
        spans: (start, end) pairs [s]; restrict C to these samples (e.g. tremor episodes).
        flexion_sign: +1 or -1.
        src: name for error messages.

    Returns:
        :class:`AxisInfo`; ``tremor_power_fraction`` = uᵀCu / tr C.
    """
    gyro = np.asarray(gyro, float)
    if gyro.ndim != 2 or not (1 <= gyro.shape[1] <= 3):
        raise ValueError(f"{src}: gyro must have shape (N, K) with K in 1..3, got {gyro.shape}")
    k = gyro.shape[1]
    axes = tuple(axes) if axes is not None else ("x", "y", "z")[:k]
    lo, hi = (float(v) for v in tremor_band)
    if not (0 < lo < hi < fs / 2):
        raise ValueError(f"tremor_band must satisfy 0 < low < high < fs/2 = {fs / 2:g} Hz, got {tremor_band}")
    n = gyro.shape[0]
    xb = np.stack([bandpass(gyro[:, j], fs, lo, hi) for j in range(k)], 1)
    # leave out the FFT band-pass's wrap-around transient at both ends (EDGE_S, or 1/8 of a short trace)
    m = int(round(min(EDGE_S, n / fs / 8) * fs))
    sel = np.zeros(n, bool)
    sel[m: n - m] = True
    if spans is not None:
        if t is None:
            raise ValueError("spans needs t (the sample times)")
        inside = np.zeros(n, bool)
        for a, b in spans:
            inside |= (t >= a) & (t <= b)
        sel &= inside
        if sel.sum() < 2:
            raise ValueError(f"spans: fewer than 2 samples inside {spans} (away from the ends)")
    xb = xb[sel]
    C = xb.T @ xb / xb.shape[0]
    if isinstance(axis, str) and axis.lower() == "pca":
        w, V = np.linalg.eigh(C)
        u = V[:, -1]
        u = u * (1.0 if u[np.argmax(np.abs(u))] >= 0 else -1.0)
        method, label = "pca", "pca"
    elif isinstance(axis, str):
        if axis not in axes:
            raise ValueError(f"{src}: axis {axis!r} does not exist (gyroscope axes: {list(axes)}, or 'pca', or a "
                             f"direction vector)")
        u = np.eye(k)[axes.index(axis)]
        method, label = "named", axis
    else:
        u = np.asarray(axis, float).reshape(-1)
        if u.shape[0] != k or not np.all(np.isfinite(u)) or np.linalg.norm(u) == 0:
            raise ValueError(f"{src}: axis direction must be a finite non-zero vector of length {k} (the gyroscope "
                             f"axes {list(axes)}), got {axis!r}")
        u = u / np.linalg.norm(u)
        method, label = "direction", "(" + ", ".join(f"{v:.4g}" for v in u) + ")"
    tr = float(np.trace(C))
    frac = float(u @ C @ u / tr) if tr > 0 else float("nan")
    return AxisInfo(method=method, direction=float(flexion_sign) * u, label=label, tremor_band=(lo, hi),
                    tremor_power_fraction=frac, spans=None if spans is None else tuple(map(tuple, spans)))


