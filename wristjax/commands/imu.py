"""``wristjax imu CSV --out DIR``: a raw IMU trace -> flexion rate, tremor episodes, spectrogram.

Writes into ``--out``: ``episodes.json`` (the episodes, the tremor-frequency distribution, the
detector settings and which axis was used), ``episodes.csv`` (one row per episode, SI) and
``episodes.png`` (the trace, the spectrogram with the episodes marked, the detector trace and
the frequency histogram).  The ``load_imu`` options (columns, units, axis) are shared with
``wristjax prescribe`` (:func:`add_imu_options`, :func:`load_imu_from_args`).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from ..data import detect_episodes, load_imu
from ..data.episodes import DEFAULTS as EPISODE_DEFAULTS
from ..io import atomic_path, write_json
from ..plotting import plot_episodes
from ._common import add_shared_options, progress, start_output

#: the columns of episodes.csv (Episode fields, SI)
EPISODE_COLUMNS = ("t_start_s", "t_end_s", "duration_s", "peak_frequency_hz", "f_lo_hz", "f_hi_hz", "bandwidth_hz",
                   "rms_rad_s", "mean_ratio", "fit_f0_hz", "fit_half_width_hz")


def register(sub) -> None:
    p = sub.add_parser(
        "imu",
        help="read a raw IMU CSV (gyroscope in deg/s or rad/s): flexion rate, tremor episodes, spectrogram",
        description="Read a raw IMU trace (a CSV with comment lines, a time column and 1-3 gyroscope columns "
        "whose names carry their units, e.g. time_s, gyro_x_deg_s; see wristjax.load_imu), reduce it to "
        "the flexion-extension rate and detect the tremor episodes (band-power ratio in the tremor band).",
    )
    p.add_argument("csv", type=Path, help="the IMU trace (.csv)")
    add_shared_options(p, "results/imu")
    add_imu_options(p)
    p.set_defaults(func=run)


def _pairs(text: str | None, what: str) -> dict:
    """'a=x,b=y' -> {'a': 'x', 'b': 'y'}; ValueError naming the option."""
    out = {}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        k, sep, v = item.partition("=")
        if not sep or not k.strip() or not v.strip():
            raise ValueError(f"{what}: expected COLUMN=UNIT pairs separated by commas, got {item!r}")
        out[k.strip()] = v.strip()
    return out


def _band(text: str, what: str) -> tuple:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{what}: expected LOW,HIGH in Hz, got {text!r}") from None
    return lo, hi


def add_imu_options(p: argparse.ArgumentParser) -> None:
    """The :func:`wristjax.load_imu` options and the episode detector's main settings."""
    g = p.add_argument_group("raw IMU trace (wristjax.load_imu)")
    g.add_argument("--time-column", default=None, help="time column (default: the one named time/t/timestamp)")
    g.add_argument("--gyro-columns", default=None, help="comma-separated gyroscope columns (default: gyro*)")
    g.add_argument("--accel-columns", default=None, help="comma-separated accelerometer columns (default: acc*)")
    g.add_argument("--units", default=None, help="COLUMN=UNIT pairs for columns whose names carry no unit, e.g. "
                   "'gx=deg/s,gy=deg/s,t=ms' (time: s, ms; gyroscope: deg/s, rad/s; accelerometer: g, m/s^2)")
    g.add_argument("--axis", default=None, help="flexion-extension axis: an axis or column name, a direction "
                   "'a,b,c' in the sensor frame, or 'pca' (principal axis of the tremor band; default for >= 2 axes)")
    g.add_argument("--flexion-sign", type=float, default=1.0, choices=[1.0, -1.0],
                   help="+1 or -1: sign of the chosen direction (default: %(default)s)")
    g.add_argument("--sampling-rate", type=float, default=None, help="expected sampling rate [Hz] (default: the "
                   "file's sampling_rate_hz comment or 1 / median step)")
    g.add_argument("--events", type=Path, default=None, help="optional FES event table (CSV, wristjax.load_events)")
    d = p.add_argument_group("tremor episodes (wristjax.detect_episodes)")
    d.add_argument("--band", default=",".join(f"{v:g}" for v in EPISODE_DEFAULTS["band"]),
                   help="tremor band LOW,HIGH [Hz] (default: %(default)s)")
    d.add_argument("--ratio-threshold", type=float, default=EPISODE_DEFAULTS["ratio_threshold"],
                   help="band-power ratio above which a frame is tremor (default: %(default)s)")
    d.add_argument("--min-duration", type=float, default=EPISODE_DEFAULTS["min_duration"],
                   help="shortest episode kept [s] (default: %(default)s)")


def load_imu_from_args(path: Path, args):
    """:func:`wristjax.load_imu` with the command-line options."""
    axis = args.axis
    if axis is not None and "," in axis:
        try:
            axis = [float(v) for v in axis.split(",")]
        except ValueError:
            raise ValueError(f"--axis: a direction must be numbers 'a,b,c', got {args.axis!r}") from None
    split = (lambda s: [c.strip() for c in s.split(",") if c.strip()] if s else None)  # noqa: E731
    return load_imu(path, time_column=args.time_column, gyro_columns=split(args.gyro_columns),
                    accel_columns=split(args.accel_columns), units=_pairs(args.units, "--units") or None, axis=axis,
                    flexion_sign=args.flexion_sign, sampling_rate=args.sampling_rate, events=args.events)


def episodes_from_args(t, rate, args):
    """:func:`wristjax.detect_episodes` with the command-line settings."""
    return detect_episodes(t, rate, band=_band(args.band, "--band"), ratio_threshold=args.ratio_threshold,
                           min_duration=args.min_duration)


def write_episode_table(episodes, path: Path) -> Path:
    """episodes.csv: one row per episode (:data:`EPISODE_COLUMNS`, SI)."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(EPISODE_COLUMNS)
        for e in episodes.episodes:
            w.writerow([f"{float(getattr(e, c)):.6g}" for c in EPISODE_COLUMNS])
    return Path(path)


def axis_summary(imu) -> dict:
    """How the flexion rate was made (JSON-ready)."""
    a = imu.axis
    return dict(method=a.method, label=str(a.label), direction=np.asarray(a.direction).tolist(),
                tremor_band_hz=list(a.tremor_band), tremor_power_fraction=float(a.tremor_power_fraction),
                gyro_axes=list(imu.gyro_axes), sampling_rate_hz=float(imu.fs), n_samples=imu.n)


def run(args: argparse.Namespace) -> int:
    imu = load_imu_from_args(args.csv, args)
    progress(f"read {args.csv}: {imu.n} samples at {imu.fs:g} Hz, gyroscope axes {list(imu.gyro_axes)}; flexion "
             f"rate from {imu.axis.method} ({imu.axis.label}), keeping {imu.axis.tremor_power_fraction:.1%} of the "
             "tremor-band power")
    ep = episodes_from_args(imu.t, imu.rate, args)
    out = start_output(args, args.out)
    write_json(out / "episodes.json", dict(source=str(args.csv), axis=axis_summary(imu), **ep.to_dict()))
    write_episode_table(ep, out / "episodes.csv")
    plot_episodes(ep, imu.t, imu.rate, title=f"{args.csv.name}: {len(ep.episodes)} tremor episode(s)",
                  path=out / "episodes.png")
    for e in ep.episodes:
        print(f"episode {e.t_start_s:7.1f}-{e.t_end_s:7.1f} s: peak {e.peak_frequency_hz:.2f} Hz, half-power band "
              f"{e.f_lo_hz:.2f}-{e.f_hi_hz:.2f} Hz, rms {e.rms_rad_s:.4f} rad/s")
    progress(f"{len(ep.episodes)} episode(s); wrote episodes.json, episodes.csv, episodes.png to {out}/")
    return 0
