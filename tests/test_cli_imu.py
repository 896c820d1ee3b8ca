"""``wristjax imu`` and ``wristjax prescribe`` (issue 14 items 2 and 6): files, summary.json keys, errors
naming the flag, and the shipped real watch trace (shipped in data/)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from wristjax.cli import main
from wristjax.commands.imu import EPISODE_COLUMNS
from wristjax.commands.prescribe import is_recording

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
#: the shipped real trace, relative to the repository root (not copied into the repo)
REAL = REPO / "data" / "paradigma_ppp_watch" / "gyroscope_0_365s.csv"
F_TREMOR = 5.5


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    """A 40 s watch-like trace in deg/s: tremor at 5.5 Hz in 4-18 s and 24-38 s along one direction,
    slow voluntary motion throughout, sensor noise."""
    rng = np.random.default_rng(1)
    fs = 100.0
    t = np.arange(int(40 * fs)) / fs
    d = np.array([0.6, 0.7, 0.38]) / np.linalg.norm([0.6, 0.7, 0.38])
    on = ((t > 4) & (t < 18)) | ((t > 24) & (t < 38))
    trem = 6.0 * on * np.sin(2 * np.pi * F_TREMOR * t + 0.2 * np.sin(2 * np.pi * 0.3 * t))
    slow = np.stack([8 * np.sin(2 * np.pi * 0.3 * t), 5 * np.cos(2 * np.pi * 0.5 * t), 3 * np.sin(0.7 * t)], 1)
    g = trem[:, None] * d + slow + 0.2 * rng.standard_normal((t.size, 3))
    path = tmp_path_factory.mktemp("imu") / "watch.csv"
    lines = ["# a synthetic watch", "# sampling_rate_hz: 100", "time_s,gyro_x_deg_s,gyro_y_deg_s,gyro_z_deg_s"]
    lines += [f"{t[i]:.2f}," + ",".join(f"{v:.5f}" for v in g[i]) for i in range(t.size)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_imu_command_writes_episodes(trace, tmp_path):
    out = tmp_path / "imu"
    assert main(["imu", str(trace), "--out", str(out)]) == 0
    info = json.loads((out / "episodes.json").read_text())
    eps = info["episodes"]
    assert len(eps) == 2
    for e, (a, b) in zip(eps, ((4, 18), (24, 38)), strict=True):
        assert abs(e["peak_frequency_hz"] - F_TREMOR) < 0.1
        assert a - 1.5 < e["t_start_s"] < a + 1.5 and b - 1.5 < e["t_end_s"] < b + 1.5
    assert info["axis"]["method"] == "pca" and info["axis"]["tremor_power_fraction"] > 0.95
    with open(out / "episodes.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == EPISODE_COLUMNS and len(rows) == 3
    assert float(rows[1][EPISODE_COLUMNS.index("peak_frequency_hz")]) == pytest.approx(eps[0]["peak_frequency_hz"],
                                                                                      rel=1e-5)
    assert (out / "episodes.png").stat().st_size > 0


@pytest.mark.parametrize("extra, words", [
    (["--units", "gyro_x_deg_s"], ["--units"]),
    (["--axis", "w"], ["'w'"]),
    (["--axis", "1,x,0"], ["--axis"]),
    (["--band", "3"], ["--band"]),
])
def test_imu_bad_options_name_the_flag(trace, tmp_path, capsys, extra, words):
    assert main(["imu", str(trace), "--out", str(tmp_path / "o")] + extra) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)


def test_prescribe_summary(trace, tmp_path):
    out = tmp_path / "pr"
    argv = ["prescribe", str(trace), "--out", str(out), "--variant", "simplified", "--n-samples", "4", "--n-u", "9",
            "--simulate-check", "8"]
    assert main(argv) == 0
    s = json.loads((out / "summary.json").read_text())
    assert {"episodes", "fit", "prescription", "assumptions"} <= set(s)
    assert len(s["episodes"]) == 2
    for e in s["episodes"]:
        assert {"t_start_s", "t_end_s", "peak_frequency_hz", "rms_rad_s"} <= set(e)
    for name in ("drive_f0", "drive_half_width", "drive_rms", "gyro_noise"):
        assert {"estimate", "stderr", "unit"} <= set(s["fit"][name])
        assert math.isfinite(s["fit"][name]["stderr"]) and s["fit"][name]["stderr"] > 0
    assert s["fit"]["drive_f0"]["estimate"] == pytest.approx(F_TREMOR, abs=0.1)
    # both episodes share the peak: both fitted, none excluded; the spectrum check is reported
    assert len(s["episodes_used"]["used"]) == 2 and s["episodes_used"]["excluded"] == []
    assert {"peak_measured_hz", "peak_model_hz", "band_power_ratio"} <= set(s["spectrum_check"])
    p = s["prescription"]
    assert {"target_reduction", "u_c0", "e_af", "e_ae", "predicted_reduction", "predicted_reduction_interval",
            "pulse_amplitude_a"} <= set(p)
    lo, hi = p["predicted_reduction_interval"]
    assert lo <= p["predicted_reduction"] <= hi
    # the no-FES default also fits the passive joint damping; the nonlinear check ran 8 s
    assert {"estimate", "stderr", "unit"} <= set(s["fit"]["b_p"])
    sim = p["simulated_check"]
    assert sim["duration_s"] == 8.0 and math.isfinite(sim["reduction"]) and sim["rms_off"] > sim["rms_on"] > 0
    assert p["predicted_reduction"] >= p["target_reduction"] or p["warnings"]
    assert all(isinstance(a, str) for a in s["assumptions"])
    assert any("Whittle likelihood" in a for a in s["assumptions"])
    assert any("no FES condition" in a for a in s["assumptions"])
    # the fit's stability check: one condition (FES off), the simplified model's rest response is stable
    (st,) = s["whittle"]["stability"]
    assert st["stable"] and st["abscissa_per_s"] < 0 and st["e_af"] == 0.0 == st["e_ae"]
    assert not any("UNSTABLE" in w for w in p["warnings"])
    for fig in s["figures"]:
        assert (out / fig).stat().st_size > 0


def test_prescribe_recording_format_and_errors(tmp_path, capsys, trace):
    assert is_recording(DATA / "fig3_full.csv") and is_recording(DATA / "sinusoid_full.npz")
    assert not is_recording(trace)
    # a raw trace has no FES condition: a model fit is refused, naming the flag
    assert main(["prescribe", str(trace), "--out", str(tmp_path / "a"), "--free", "F0"]) == 2
    assert "--free" in capsys.readouterr().err
    # a recording too short for the episode detector: said so, naming the recording and the setting
    assert main(["prescribe", str(DATA / "sinusoid_simplified.csv"), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "sinusoid_simplified.csv" in err and "window" in err
    assert main(["prescribe", str(trace), "--out", str(tmp_path / "c"), "--target", "1.2"]) == 2
    assert "--target" in capsys.readouterr().err
    assert main(["prescribe", str(trace), "--out", str(tmp_path / "c"), "--simulate-check", "3"]) == 2
    assert "--simulate-check" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


@pytest.mark.slow  # the main job's real_trace stage runs the whole trace; this keeps the default run < 8 min
def test_real_watch_trace_first_150_s(tmp_path):
    """The shipped Parkinson's watch trace (first 150 s, header kept): episodes in the 3-8 Hz band."""
    lines = REAL.read_text().splitlines()
    head = [ln for ln in lines[:20] if ln.startswith("#")]
    body = lines[len(head):]
    short = tmp_path / "real_150s.csv"
    short.write_text("\n".join(head + body[: 1 + 15000]) + "\n")
    out = tmp_path / "real"
    assert main(["imu", str(short), "--out", str(out)]) == 0
    eps = json.loads((out / "episodes.json").read_text())["episodes"]
    assert len(eps) >= 2
    assert all(3.0 <= e["peak_frequency_hz"] <= 8.0 and math.isfinite(e["rms_rad_s"]) for e in eps)
