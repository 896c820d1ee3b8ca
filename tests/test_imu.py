"""Raw IMU import (issue 14 item 1): layout auto-detection, units, axis choice, event tables, errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from wristjax.data import Recording, load_recording, save_recording
from wristjax.data.imu import Events, load_events, load_imu, tremor_axis

REPO = Path(__file__).resolve().parents[1]
#: the shipped real trace, relative to the repository root (not copied into the repo)
REAL = REPO / "data" / "paradigma_ppp_watch" / "gyroscope_0_365s.csv"
DEG = math.pi / 180


def synthetic_trace(seconds=20.0, fs=100.0, direction=(0.6, 0.7, 0.38), f0=5.5, seed=0):
    """Watch-like trace in deg/s: tremor along ``direction`` + slow voluntary motion + noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * fs)) / fs
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    trem = 2.0 * np.sin(2 * np.pi * f0 * t + 0.3) * (1 + 0.2 * np.sin(2 * np.pi * 0.2 * t))
    slow = np.stack([30 * np.sin(2 * np.pi * 0.3 * t), 20 * np.cos(2 * np.pi * 0.5 * t), 10 * np.sin(0.7 * t)], 1)
    g = trem[:, None] * d[None, :] + slow + 0.05 * rng.standard_normal((t.size, 3))
    return t, g, d


def write_trace(path, t, g, header=("time_s", "gyro_x_deg_s", "gyro_y_deg_s", "gyro_z_deg_s"), extra=None,
                comments=("# a watch", "# sampling_rate_hz: 100; time: relative seconds")):
    cols = [t] + [g[:, j] for j in range(g.shape[1])] + ([] if extra is None else [extra[:, j] for j in
                                                                                    range(extra.shape[1])])
    lines = list(comments) + [",".join(header)]
    lines += [",".join(f"{c[i]:.6g}" if j else f"{c[i]:.2f}" for j, c in enumerate(cols)) for i in range(t.size)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def shipped(tmp_path):
    """The real trace when present, else a synthetic CSV in the same layout."""
    if REAL.exists():
        return REAL
    t, g, _ = synthetic_trace()
    return write_trace(tmp_path / "gyro.csv", t, g)


def test_shipped_layout_loads_with_no_options(shipped, tmp_path):
    r = load_imu(shipped)
    assert r.fs == pytest.approx(100.0) and r.gyro.shape == (r.n, 3) and r.gyro_axes == ("x", "y", "z")
    assert r.metadata["units"]["gyro_x_deg_s"] == "deg/s" and r.axis.method == "pca"
    # first data row converted to rad/s, rate = gyro · direction
    first = [ln for ln in shipped.read_text().splitlines() if ln and not ln.startswith(("#", "time"))][0]
    vals = [float(v) for v in first.split(",")]
    np.testing.assert_allclose(r.gyro[0], np.array(vals[1:]) * DEG, rtol=1e-12)
    np.testing.assert_allclose(r.rate, r.gyro @ r.axis.direction, rtol=1e-12)
    assert np.linalg.norm(r.axis.direction) == pytest.approx(1.0)
    # the principal axis keeps the most tremor-band power of any direction; fractions of x, y, z sum to 1
    fr = [tremor_axis(r.gyro, r.fs, a).tremor_power_fraction for a in "xyz"]
    assert sum(fr) == pytest.approx(1.0, rel=1e-9)
    assert r.axis.tremor_power_fraction >= max(fr) - 1e-12
    rng = np.random.default_rng(1)
    for _ in range(5):
        assert tremor_axis(r.gyro, r.fs, rng.standard_normal(3)).tremor_power_fraction <= \
            r.axis.tremor_power_fraction + 1e-12
    rec = r.to_recording()
    assert isinstance(rec, Recording) and rec.sampling_rate == pytest.approx(100.0)
    np.testing.assert_allclose(rec.angular_rate, r.rate)
    # the recording survives the recording file format (save, load), validated again on load
    back = load_recording(save_recording(rec, tmp_path / "rec.npz"))  # NPZ: exact; CSV rounds to 1e-8
    np.testing.assert_allclose(back.angular_rate, rec.angular_rate, rtol=1e-12, atol=1e-12)
    assert back.metadata["imu_axis"] == rec.metadata["imu_axis"]


def test_principal_axis_recovers_the_tremor_direction(tmp_path):
    t, g, d = synthetic_trace(direction=(0.3, -0.8, 0.52))
    r = load_imu(write_trace(tmp_path / "a.csv", t, g))
    assert abs(r.axis.direction @ d) > 0.999
    assert r.axis.tremor_power_fraction > 0.99
    named = load_imu(tmp_path / "a.csv", axis="y")
    assert named.axis.method == "named" and named.axis.tremor_power_fraction == pytest.approx(d[1] ** 2, abs=0.01)
    np.testing.assert_allclose(named.rate, g[:, 1] * DEG, rtol=1e-5)
    byname = load_imu(tmp_path / "a.csv", axis="gyro_y_deg_s", flexion_sign=-1)
    np.testing.assert_allclose(byname.rate, -named.rate)
    vec = load_imu(tmp_path / "a.csv", axis=2 * d)
    assert vec.axis.method == "direction" and vec.axis.tremor_power_fraction > 0.99
    # re-projection over a span
    sub = r.with_axis("pca", spans=[(2.0, 10.0)])
    assert sub.axis.spans == ((2.0, 10.0),) and abs(sub.axis.direction @ d) > 0.999


def test_units_by_argument_brackets_accelerometer_and_one_axis(tmp_path):
    t, g, _ = synthetic_trace(seconds=3.0)
    acc = np.tile([0.0, 0.0, 1.0], (t.size, 1))
    p = write_trace(tmp_path / "b.csv", t * 1e3, g * DEG, header=("ms", "wx", "wy", "wz", "ax", "ay", "az"),
                    extra=acc, comments=())
    r = load_imu(p, time_column="ms", gyro_columns=["wx", "wy", "wz"], accel_columns=["ax", "ay", "az"],
                 units={"ms": "ms", "wx": "rad/s", "wy": "rad/s", "wz": "rad/s", "ax": "g", "ay": "g", "az": "g"})
    assert r.fs == pytest.approx(100.0) and r.gyro_axes == ("wx", "wy", "wz")
    np.testing.assert_allclose(r.gyro, g * DEG, rtol=1e-5)
    np.testing.assert_allclose(r.accel[:, 2], 9.80665)
    p3 = write_trace(tmp_path / "d.csv", t, g * DEG, extra=acc * 9.80665, comments=(),
                     header=("t_ms", "gyr_x_rad_s", "gyr_y_rad_s", "gyr_z_rad_s", "acc_x_m_s2", "acc_y_m_s2",
                             "acc_z_m_s2"))
    lines = p3.read_text().splitlines()
    p3.write_text("\n".join([lines[0]] + [",".join([f"{float(r.split(',')[0]) * 1e3:.1f}"] + r.split(",")[1:])
                                          for r in lines[1:]]) + "\n")
    r3 = load_imu(p3)  # every unit from the names: ms, rad/s, m/s^2
    assert r3.fs == pytest.approx(100.0) and r3.accel_axes == ("x", "y", "z") and r3.gyro_axes == ("x", "y", "z")
    np.testing.assert_allclose(r3.accel[:, 2], 9.80665, rtol=1e-5)
    np.testing.assert_allclose(r3.gyro, g * DEG, rtol=1e-5)
    p2 = write_trace(tmp_path / "c.csv", t, g[:, :1], header=("time [s]", "gyro [deg/s]"), comments=())
    r2 = load_imu(p2)
    assert r2.axis.method == "named" and r2.axis.tremor_power_fraction == pytest.approx(1.0)
    np.testing.assert_allclose(r2.rate, g[:, 0] * DEG, rtol=1e-5)


def _edit(path, lineno, new):
    lines = path.read_text().splitlines()
    lines[lineno - 1] = new
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("case, match", [
    ("unknown_unit", r"unknown unit 'rpm' in column 'gyro_y \[rpm\]'"),
    ("no_unit", r"no unit for column 'wy'"),
    ("nan_gap", r"line 10 to line 11: NaN/missing value in column 'gyro_y_deg_s'"),
    ("nonuniform", r"line 20: time column 'time_s' is not uniformly sampled"),
    ("backwards", r"line 20: time goes backwards"),
    ("missing_axis", r"axis 'w' does not exist"),
    ("missing_column", r"gyro_columns: column 'gyro_q' is not in the file"),
    ("malformed_row", r"line 15: malformed row: 3 values"),
    ("not_a_number", r"line 15: column 'gyro_z_deg_s' holds 'abc'"),
    ("rate_mismatch", r"sampling rate 50 Hz does not match"),
])
def test_errors_name_the_file_line_and_column(tmp_path, case, match):
    t, g, _ = synthetic_trace(seconds=1.0)
    p = write_trace(tmp_path / "e.csv", t, g)  # lines 1-2 comments, 3 header, data from line 4 (t = 0)
    kw = {}
    if case == "unknown_unit":
        p = write_trace(p, t, g, header=("time_s", "gyro_x_deg_s", "gyro_y [rpm]", "gyro_z_deg_s"))
    elif case == "no_unit":
        p = write_trace(p, t, g, header=("time_s", "gyro_x_deg_s", "wy", "gyro_z_deg_s"))
        kw = dict(gyro_columns=["gyro_x_deg_s", "wy"])
    elif case == "nan_gap":
        for ln in (10, 11):
            cells = p.read_text().splitlines()[ln - 1].split(",")
            _edit(p, ln, ",".join([cells[0], cells[1], "nan", cells[3]]))
    elif case in ("nonuniform", "backwards"):
        cells = p.read_text().splitlines()[19].split(",")
        _edit(p, 20, ",".join([f"{float(cells[0]) + (0.003 if case == 'nonuniform' else -0.05):.3f}"] + cells[1:]))
    elif case == "missing_axis":
        kw = dict(axis="w")
    elif case == "missing_column":
        kw = dict(gyro_columns=["gyro_q"])
    elif case == "malformed_row":
        _edit(p, 15, "0.11,1,2")
    elif case == "not_a_number":
        cells = p.read_text().splitlines()[14].split(",")
        _edit(p, 15, ",".join(cells[:3] + ["abc"]))
    elif case == "rate_mismatch":
        kw = dict(sampling_rate=50.0)
    with pytest.raises(ValueError, match=match) as e:
        load_imu(p, **kw)
    assert "e.csv" in str(e.value)


def test_event_table_validated_and_held(tmp_path):
    t, g, _ = synthetic_trace(seconds=4.0)
    p = write_trace(tmp_path / "g.csv", t, g)
    ev = tmp_path / "ev.csv"
    ev.write_text("# FES log\ntime_s,channel,amplitude_mA,pulse_width_us,frequency_hz\n"
                  "1.0,extensor,20,250,40\n0.5,flexor,18,250,40\n3.0,extensor,0,250,40\n")
    r = load_imu(p, events=ev)
    assert isinstance(r.events, Events) and r.events.kind == "pulses"
    np.testing.assert_allclose(r.events.time, [0.5, 1.0, 3.0])
    rec = r.to_recording()
    a_e, a_f = rec.stim["amplitude_extensor"], rec.stim["amplitude_flexor"]
    assert a_e[t < 1.0].max() == 0 and np.allclose(a_e[(t >= 1.0) & (t < 3.0)], 0.020)
    assert np.all(a_e[t >= 3.0] == 0) and np.allclose(a_f[t >= 0.5], 0.018) and a_f[t < 0.5].max() == 0
    assert np.allclose(rec.stim["pulse_width_flexor"][t >= 0.5], 250e-6)
    ex = tmp_path / "ex.csv"
    ex.write_text("time_s,channel,excitation\n0.0,0,0.3\n2.0,1,0.2\n")
    r2 = load_imu(p, events=load_events(ex))
    assert np.allclose(r2.to_recording().stim["excitation_extensor"][t >= 2.0], 0.2)
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,channel,excitation\n0.0,0,0.3\n9.5,1,0.2\n")
    with pytest.raises(ValueError, match=r"bad.csv: line 3: event time 9.5 s is outside .*\[0, 3.99\]"):
        load_imu(p, events=bad)
    bad.write_text("time_s,channel,excitation\n0.0,wrist,0.3\n")
    with pytest.raises(ValueError, match=r"line 2: column 'channel' holds 'wrist'"):
        load_events(bad)
    bad.write_text("time_s,channel,excitation\n0.0,0,1.3\n")
    with pytest.raises(ValueError, match=r"line 2: column 'excitation' must be \[0, 1\]"):
        load_events(bad)
    bad.write_text("time_s,channel,amplitude_mA,frequency_hz\n0.0,0,10,40\n")
    with pytest.raises(ValueError, match=r"pulse columns come in threes"):
        load_events(bad)
