"""Recording format: loader validation and error messages, unit conversion, filters,
synthetic recordings (issue 5)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.data import (  # noqa: E402
    FORMAT,
    Recording,
    load_recording,
    save_recording,
    sinusoid_protocol,
    synthetic_recording,
)
from wristjax.signal import bandpass, detrend, dominant_frequency  # noqa: E402

DATA = Path(__file__).parent / "data"
TRUTH = json.loads((DATA / "truth.json").read_text())

HEADER = [
    f"# format: {FORMAT}",
    "# sampling_rate_hz: 100",
    "# subject: S01",
    "# session: test",
    "# sensor_axis: flexion",
]


def write(tmp_path, lines, name="rec.csv"):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def good_lines(n=20, units="angular_rate=rad/s, angle=rad", axis="flexion"):
    rows = [f"{k / 100:.2f},{math.sin(k / 3):.6f},{0.01 * k:.4f}" for k in range(n)]
    head = [h if not h.startswith("# sensor_axis") else f"# sensor_axis: {axis}" for h in HEADER]
    return head + [f"# units: {units}", "time_s,angular_rate,angle"] + rows


# ------------------------------------------------------------------------------------
# good files
# ------------------------------------------------------------------------------------
def test_load_csv_units_and_metadata(tmp_path):
    rec = load_recording(write(tmp_path, good_lines()))
    assert rec.n == 20 and rec.sampling_rate == 100.0
    assert rec.metadata["subject"] == "S01" and rec.label == "S01/test"
    np.testing.assert_allclose(rec.angular_rate[3], math.sin(1.0), atol=1e-6)
    # deg/s and deg are converted to rad/s and rad
    rec_d = load_recording(write(tmp_path, good_lines(units="angular_rate=deg/s, angle=deg"), "d.csv"))
    np.testing.assert_allclose(rec_d.angular_rate, rec.angular_rate * math.pi / 180, rtol=1e-12)
    np.testing.assert_allclose(rec_d.angle, rec.angle * math.pi / 180, rtol=1e-12)
    # sensor axis 'extension' flips the sign into the model's convention
    rec_e = load_recording(write(tmp_path, good_lines(axis="extension"), "e.csv"))
    np.testing.assert_allclose(rec_e.angular_rate, -rec.angular_rate)
    np.testing.assert_allclose(rec_e.angle, -rec.angle)


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_save_load_round_trip(tmp_path, suffix):
    t = np.arange(50) / 100.0
    stim = {"amplitude_extensor": np.where(t > 0.2, 0.02, 0.0), "pulse_width_extensor": np.full(50, 250e-6),
            "frequency_extensor": np.full(50, 40.0), "on_extensor": (t > 0.1).astype(float),
            "excitation_flexor": np.where(t > 0.3, 0.25, 0.0)}
    rec = Recording(t=t, angular_rate=np.cos(7 * t), angle=np.sin(7 * t) / 7, stim=stim, sampling_rate=100.0,
                    metadata={"subject": "X", "session": "rt"})
    p = save_recording(rec, tmp_path / f"r{suffix}",
                       units={"angular_rate": "deg/s", "amplitude_extensor": "mA", "pulse_width_extensor": "us"})
    back = load_recording(p)
    np.testing.assert_allclose(back.t, t, atol=1e-12)
    np.testing.assert_allclose(back.angular_rate, rec.angular_rate, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(back.angle, rec.angle, rtol=1e-8, atol=1e-10)
    for k, v in stim.items():
        np.testing.assert_allclose(back.stim[k], v, rtol=1e-8, atol=1e-12)
    assert back.metadata["units"]["angular_rate"] == "deg/s"
    assert back.metadata["subject"] == "X"


def test_shipped_recordings_load():
    for fname, info in TRUTH["recordings"].items():
        rec = load_recording(DATA / fname)
        assert rec.sampling_rate == 100.0
        assert rec.n == int(round(info["protocol"]["duration"] * 100)) + 1
        assert (rec.angle is not None) == (info["noise"]["angle_noise_std"] is not None)
        assert np.all(np.isfinite(rec.angular_rate))
    fig3 = load_recording(DATA / "fig3_full.csv")
    assert fig3.has_pulses and fig3.metadata["units"]["angular_rate"] == "deg/s"
    # rate in rad/s after conversion: tremor of order 1 rad/s, not 57
    assert 0.3 < np.std(fig3.angular_rate) < 10


# ------------------------------------------------------------------------------------
# bad files: each error names the row (file line) or field
# ------------------------------------------------------------------------------------
def _bad(tmp_path, lines, match):
    p = write(tmp_path, lines)
    with pytest.raises(ValueError, match=match):
        load_recording(p)


def test_missing_column(tmp_path):
    lines = [ln for ln in good_lines() if not ln.startswith("# units")]
    lines = lines[:5] + ["# units: angle=rad", "time_s,angle"] + [",".join(r.split(",")[::2]) for r in lines[6:]]
    _bad(tmp_path, lines, r"missing column 'angular_rate'")


def test_duplicated_time(tmp_path):
    lines = good_lines()
    lines[7 + 5] = lines[7 + 4]  # data row 6 repeats row 5 (file line 13)
    _bad(tmp_path, lines, r"line 13 \(data row 6\): duplicated time 0.04")


def test_non_monotonic_time(tmp_path):
    lines = good_lines()
    a, b = lines[7 + 5], lines[7 + 6]
    lines[7 + 5], lines[7 + 6] = b, a
    _bad(tmp_path, lines, r"line 14 \(data row 7\): time goes backwards")


def test_nan_gap(tmp_path):
    lines = good_lines()
    for i in (9, 10, 11):
        c = lines[7 + i].split(",")
        lines[7 + i] = ",".join([c[0], "", c[2]]) if i != 10 else ",".join([c[0], "nan", c[2]])
    _bad(tmp_path, lines, r"line 17 \(data row 10\) to line 19 \(data row 12\): NaN/missing value in column "
                          r"'angular_rate'")


def test_unknown_units(tmp_path):
    _bad(tmp_path, good_lines(units="angular_rate=rpm, angle=rad"), r"unknown unit 'rpm' for column 'angular_rate'")
    _bad(tmp_path, good_lines(units="angle=rad"), r"'units' gives no unit for column 'angular_rate'")


def test_sampling_rate_mismatch(tmp_path):
    lines = [ln.replace("sampling_rate_hz: 100", "sampling_rate_hz: 200") for ln in good_lines()]
    _bad(tmp_path, lines, r"'sampling_rate_hz' = 200 Hz does not match the time column .* 100 Hz")
    lines = [ln for ln in good_lines() if "sampling_rate" not in ln]
    _bad(tmp_path, lines, r"missing metadata field 'sampling_rate_hz'")


def test_non_uniform_sampling_and_other_errors(tmp_path):
    lines = good_lines()
    c = lines[7 + 8].split(",")
    lines[7 + 8] = ",".join(["0.0805"] + c[1:])
    _bad(tmp_path, lines, r"line 16 \(data row 9\): time column is not uniformly sampled")
    lines = good_lines()
    lines[7 + 2] = "0.02,abc,0.0"
    _bad(tmp_path, lines, r"line 10: column 'angular_rate' holds 'abc', not a number")
    _bad(tmp_path, [ln for ln in good_lines() if "format" not in ln], r"missing metadata field 'format'")
    _bad(tmp_path, [ln.replace("flexion", "ulnar") for ln in good_lines()], r"'sensor_axis' must be")
    lines = good_lines()
    lines[6] = "time_s,angular_rate,elbow"
    _bad(tmp_path, lines, r"unknown column\(s\) \['elbow'\]")
    with pytest.raises(ValueError, match="not found"):
        load_recording(tmp_path / "nope.csv")


def test_stim_column_errors(tmp_path):
    base = HEADER + ["# units: angular_rate=rad/s, amplitude_flexor=mA"]
    rows = [f"{k / 100:.2f},0.0,20" for k in range(5)]
    _bad(tmp_path, base + ["time_s,angular_rate,amplitude_flexor"] + rows,
         r"pulse-train columns of channel 'flexor' come in threes; "
         r"missing \['frequency_flexor', 'pulse_width_flexor'\]")
    base = HEADER + ["# units: angular_rate=rad/s, excitation_extensor=1"]
    rows = [f"{k / 100:.2f},0.0,{0.5 if k != 3 else 1.5}" for k in range(5)]
    _bad(tmp_path, base + ["time_s,angular_rate,excitation_extensor"] + rows,
         r"line 11 \(data row 4\): column 'excitation_extensor' must lie in \[0, 1\]")


def test_npz_errors(tmp_path):
    p = tmp_path / "bad.npz"
    np.savez(p, time_s=np.arange(5) / 100.0, angular_rate=np.zeros(5))
    with pytest.raises(ValueError, match="missing array 'metadata'"):
        load_recording(p)
    meta = json.dumps({"format": FORMAT, "sampling_rate_hz": 100, "units": {"angular_rate": "rad/s"}})
    t = np.arange(5) / 100.0
    t[3] = t[2]
    np.savez(p, time_s=t, angular_rate=np.zeros(5), metadata=meta)
    with pytest.raises(ValueError, match=r"sample 3: duplicated time"):
        load_recording(p)


# ------------------------------------------------------------------------------------
# filters
# ------------------------------------------------------------------------------------
def test_detrend_and_bandpass():
    fs = 100.0
    t = np.arange(400) / fs
    tremor = 0.5 * np.sin(2 * np.pi * 5.0 * t)
    x = tremor + 0.3 + 0.2 * t + 0.2 * np.sin(2 * np.pi * 30.0 * t)
    y = bandpass(x, fs, 2.0, 12.0)
    # interior (away from the ends, where the periodic extension matters least)
    np.testing.assert_allclose(y[50:-50], tremor[50:-50], atol=0.02)
    np.testing.assert_allclose(detrend(0.3 + 0.2 * t + tremor, 1), detrend(tremor, 1), atol=1e-12)
    np.testing.assert_allclose(detrend(tremor, 1), tremor, atol=0.03)
    np.testing.assert_allclose(detrend(0.3 + 0.2 * t, 1), 0.0, atol=1e-12)
    # JAX arrays: same result, and differentiable (linear: the gradient of <w, f(x)> is f^T w)
    yj = bandpass(jnp.asarray(x), fs, 2.0, 12.0)
    np.testing.assert_allclose(np.asarray(yj), y, atol=1e-12)
    w = np.cos(np.arange(400) * 0.37)
    g = jax.grad(lambda v: jnp.dot(jnp.asarray(w), bandpass(v, fs, 2.0, 12.0)))(jnp.asarray(x))
    e = np.zeros(400)
    e[123] = 1.0
    np.testing.assert_allclose(float(g[123]), np.dot(w, bandpass(e, fs, 2.0, 12.0)), rtol=1e-9, atol=1e-12)
    f_dom = dominant_frequency(x - 0.2 * np.sin(2 * np.pi * 30.0 * t), sampling_rate=fs, f_max=20.0)
    assert abs(float(f_dom) - 5.0) < 0.05
    with pytest.raises(ValueError, match="low < high"):
        bandpass(x, fs, 5.0, 2.0)


# ------------------------------------------------------------------------------------
# synthetic recordings
# ------------------------------------------------------------------------------------
def test_synthetic_recording_noise_and_reproducibility(tmp_path):
    p = wj.default_params()
    proto = sinusoid_protocol(duration=0.5, tremor_amplitude=0.1, tremor_frequency=5.0,
                              steps=((0.0, 0.1, 0.1), (0.25, 0.3, 0.2)))
    key = jax.random.PRNGKey(3)
    kw = dict(variant="simplified", angle_noise_std=0.002)
    clean = synthetic_recording(p, proto, key, noise_std=0.0, bias=0.0, bias_walk=0.0, variant="simplified",
                                angle_noise_std=0.0)
    noisy = synthetic_recording(p, proto, key, noise_std=0.03, bias=0.05, bias_walk=0.0, path=tmp_path / "s.csv", **kw)
    again = load_recording(tmp_path / "s.csv")
    np.testing.assert_allclose(again.angular_rate, noisy.angular_rate, rtol=1e-8, atol=1e-9)
    assert again.stim.keys() == {"excitation_flexor", "excitation_extensor"}
    d = noisy.angular_rate - clean.angular_rate
    assert abs(np.mean(d) - 0.05) < 3 * 0.03 / math.sqrt(d.size) + 1e-12
    assert 0.6 * 0.03 < np.std(d) < 1.4 * 0.03
    other = synthetic_recording(p, proto, jax.random.PRNGKey(4), noise_std=0.03, bias=0.05, bias_walk=0.0, **kw)
    assert not np.allclose(other.angular_rate, noisy.angular_rate)
    # the noise-free rate is the derivative of the noise-free angle (trapezoid integration)
    integ = np.concatenate([[0.0], np.cumsum(0.5 * (clean.angular_rate[1:] + clean.angular_rate[:-1]) / 100.0)])
    assert np.max(np.abs(integ - (clean.angle - clean.angle[0]))) < 0.02 * np.ptp(clean.angle) + 1e-5
    # stimulation schedule is the protocol's (co-contraction step at 0.25 s)
    np.testing.assert_array_equal(again.stim["excitation_flexor"], np.where(proto.t >= 0.25, 0.3, 0.1))


def test_recording_constructor_validates_like_the_loader():
    t = np.arange(50) / 100.0
    rate = np.sin(2 * np.pi * 5 * t)
    rec = Recording(t=t, angular_rate=rate, sampling_rate=100.0)
    assert rec.n == 50 and rec.angular_rate.dtype == float
    bad = rate.copy()
    bad[7] = np.nan
    with pytest.raises(ValueError, match="sample 7: NaN/missing value in column 'angular_rate'"):
        Recording(t=t, angular_rate=bad, sampling_rate=100.0)
    with pytest.raises(ValueError, match="does not match the time column"):
        Recording(t=t, angular_rate=rate, sampling_rate=50.0)
    with pytest.raises(ValueError, match="column 'angular_rate' has 49 values"):
        Recording(t=t, angular_rate=rate[:-1], sampling_rate=100.0)
    with pytest.raises(ValueError, match="column 'excitation_flexor' must lie in"):
        Recording(t=t, angular_rate=rate, sampling_rate=100.0, stim={"excitation_flexor": np.full(50, 1.5)})
    with pytest.raises(ValueError, match="unknown column"):
        Recording(t=t, angular_rate=rate, sampling_rate=100.0, stim={"emg": np.zeros(50)})
    with pytest.raises(ValueError, match="time goes backwards"):
        rec.replace(t=t[::-1].copy())
