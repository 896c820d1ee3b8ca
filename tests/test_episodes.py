"""Tremor episodes (issue 14 item 2): detector, per-episode spectra, distribution, figure, real trace."""

from __future__ import annotations

import math
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from wristjax.data.episodes import detect_episodes, frequency_distribution  # noqa: E402
from wristjax.data.imu import load_imu  # noqa: E402
from wristjax.plotting import plot_episodes  # noqa: E402
from wristjax.signal import frame_spectra, half_power_band, welch_psd  # noqa: E402
from wristjax.tremor.stochastic import TremorDrive, sample_drive  # noqa: E402

REAL = Path(__file__).resolve().parents[1] / "data" / "paradigma_ppp_watch" / "gyroscope_0_365s.csv"
FS = 100.0


def trace(seed=0, f0=5.5, amp=0.04, spans=((20.0, 35.0), (50.0, 58.0)), short=(70.0, 71.5), seconds=80.0):
    """Voluntary movement (large, < 1 Hz) everywhere except in ``spans``, where a tremor
    sinusoid of amplitude ``amp`` [rad/s] at ``f0`` rides on a still arm; plus a too-short burst."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * FS)) / FS
    still = np.zeros_like(t, bool)
    gate = np.ones_like(t)  # the arm comes to rest over 1 s (raised cosine) before a span and leaves after it
    for a, b in spans:
        still |= (t >= a) & (t < b)
        d = np.clip(np.maximum(a - t, t - b), 0.0, 1.0)  # distance outside the span, capped at 1 s
        gate *= 1.0 - (0.5 + 0.5 * np.cos(np.pi * d))
    vol = 0.8 * np.sin(2 * np.pi * 0.35 * t) + 0.5 * np.sin(2 * np.pi * 0.8 * t + 1.0)
    x = gate * vol + 2e-4 * rng.standard_normal(t.size)
    trem = amp * np.sin(2 * np.pi * f0 * t + 0.4)
    x = x + np.where(still, trem, 0.0)
    b = (t >= short[0]) & (t < short[1])
    x = np.where(b, trem, x)
    return t, x


def test_detector_finds_the_tremor_spans_and_their_spectra():
    t, x = trace()
    res = detect_episodes(t, x)
    eps = res.episodes
    assert len(eps) == 2, [(e.t_start_s, e.t_end_s) for e in eps]  # the 1.5 s burst is below min_duration
    for e, (a, b) in zip(eps, ((20.0, 35.0), (50.0, 58.0)), strict=True):
        # a 2 s frame is tremor when its movement part is small: the edges are known to within a frame
        assert abs(e.t_start_s - a) <= 2.0 and abs(e.t_end_s - b) <= 2.0
        assert e.peak_frequency_hz == pytest.approx(5.5, abs=0.02)
        # rms of the tremor itself over the detected span (the span may overhang the tremor by < 1 frame)
        sel = (t >= e.t_start_s - 1e-9) & (t <= e.t_end_s + 1e-9)
        true_rms = 0.04 / math.sqrt(2) * math.sqrt(np.mean((t[sel] >= a) & (t[sel] < b)))
        assert e.rms_rad_s == pytest.approx(true_rms, rel=0.03)
        # a pure tone: the half-power width is the Hann kernel's own (resolution-limited)
        assert e.bandwidth_hz == pytest.approx(e.resolution_hz, rel=0.15)
        assert e.f_lo_hz < 5.5 < e.f_hi_hz and e.median_frame_peak_hz == pytest.approx(5.5, abs=0.05)
        # a pure tone is no resonance: at most the Hann kernel's width (a fit may also fail: NaN)
        assert not (e.fit_half_width_hz > e.resolution_hz)
    d = res.distribution
    assert d["n"] > 20 and d["median_hz"] == pytest.approx(5.5, abs=0.05) and d["std_hz"] < 0.1
    assert sum(d["histogram"]["counts"]) == d["n"]
    js = res.to_dict()
    assert js["episodes"][0]["duration_s"] == pytest.approx(eps[0].duration_s)
    # a weaker tremor, below min_rms, is not detected; neither is sensor noise alone
    assert detect_episodes(t, x * 0 + 2e-4 * np.random.default_rng(3).standard_normal(t.size)).episodes == ()
    t2, x2 = trace(amp=0.004)
    assert detect_episodes(t2, x2).episodes == ()
    assert len(detect_episodes(t2, x2, min_rms=0.001).episodes) == 2


def test_frame_spectra_parseval_white_noise_and_jax():
    rng = np.random.default_rng(1)
    x = rng.standard_normal(20000)
    _, f, P = frame_spectra(x, FS, 2.0, 1.0)
    assert P.shape == (1 + (20000 - 200) // 100, 101)
    w = np.hanning(202)[1:-1]
    fr = x[:200] - x[:200].mean()
    np.testing.assert_allclose(P[0].sum() * (f[1] - f[0]), np.sum((fr * w) ** 2) / np.sum(w**2), rtol=1e-10)
    fw, Pw = welch_psd(x, FS, 4.0)
    flat = Pw[(fw > 1) & (fw < 49)]
    assert abs(flat.mean() / (2 / FS) - 1) < 0.03  # one-sided white PSD 2σ²/fs
    fj, Pj = jax.jit(lambda v: welch_psd(v, FS, 4.0))(jnp.asarray(x))
    np.testing.assert_allclose(np.asarray(Pj), Pw, rtol=1e-10)
    # batch of realisations averages too
    fb, Pb = welch_psd(np.stack([x, x]), FS, 4.0)
    np.testing.assert_allclose(Pb, Pw, rtol=1e-12)


def test_half_power_band_on_a_known_peak():
    f = np.linspace(0, 20, 4001)
    f0, h = 6.0, 0.4
    psd = 1.0 / (1.0 + ((f - f0) / h) ** 2)
    fk, lo, hi = half_power_band(f, psd, 3.0, 8.0)
    assert fk == pytest.approx(f0) and lo == pytest.approx(f0 - h, abs=1e-4) and hi == pytest.approx(f0 + h, abs=1e-4)
    with pytest.raises(ValueError, match=r"no frequency bins in \[30"):
        half_power_band(f, psd, 30.0, 40.0)


def test_distribution_and_bad_settings():
    d = frequency_distribution([4.0, 5.0, 6.0, np.nan, 3.05], band=(3.0, 8.0))
    assert d["n"] == 4 and d["median_hz"] == pytest.approx(4.5) and d["n_at_band_edge"] == 1
    assert math.isnan(frequency_distribution([np.nan])["median_hz"])
    t, x = trace(seconds=30.0)
    with pytest.raises(ValueError, match="unknown detector setting"):
        detect_episodes(t, x, windw=2.0)
    with pytest.raises(ValueError, match="bands must satisfy"):
        detect_episodes(t, x, band=(3.0, 30.0))
    with pytest.raises(ValueError, match="min_rms must be"):
        detect_episodes(t, x, min_rms=-1.0)


def test_figure(tmp_path):
    t, x = trace(seconds=40.0)
    res = detect_episodes(t, x)
    out = tmp_path / "episodes.png"
    plot_episodes(res, t, x, path=out, title="synthetic")
    assert out.stat().st_size > 10_000


def test_real_trace_tremor_where_its_readme_says():
    """The README of ../shared/data/paradigma_ppp_watch/ reports tremor near t = 170 s, 210-225 s and
    250-365 s with 60-90 % of the 0.5-20 Hz power in 3-8 Hz and rms 1-3 deg/s: the detector (defaults)
    must find episodes there."""
    r = load_imu(REAL)
    res = detect_episodes(r.t, r.rate)
    inside = lambda tt: any(e.t_start_s <= tt <= e.t_end_s for e in res.episodes)  # noqa: E731
    for tt in (170.0, 215.0, 260.0, 300.0, 350.0):
        assert inside(tt), tt
    late = [e for e in res.episodes if e.t_start_s >= 150]
    for e in late:
        assert 0.5 <= e.mean_ratio <= 1.0 and math.radians(0.5) < e.rms_rad_s < math.radians(5.0)
    assert 3.0 <= res.distribution["median_hz"] <= 8.0


def test_narrow_band_random_tremor_gives_its_resonance():
    """Rate = one 120 s realisation of the narrow-band drive process (f0 5.5 Hz, half-width 0.3 Hz):
    one episode; its resonator fit within the scatter of one realisation (≈ 10 % on the width, plus
    the 8 s Hann kernel's broadening, ≈ +8 %) and the Welch peak near f0."""
    x = np.asarray(sample_drive(jax.random.PRNGKey(11), TremorDrive(5.5, 0.3, 0.03), 12000, 0.01))
    t = np.arange(x.size) / FS
    res = detect_episodes(t, x)
    assert len(res.episodes) == 1
    e = res.episodes[0]
    assert e.duration_s > 110
    assert e.fit_f0_hz == pytest.approx(5.5, abs=0.1) and e.fit_half_width_hz == pytest.approx(0.3, rel=0.3)
    assert e.peak_frequency_hz == pytest.approx(5.5, abs=0.25)
    assert e.rms_rad_s == pytest.approx(0.03, rel=0.15)


def test_frame_spectra_zero_padding_samples_the_same_spectrum():
    """n_fft = 4 W interpolates the frames' spectrum: every 4th padded bin is the unpadded bin, and
    the PSD integrates to the same windowed variance (Parseval), so padding changes no level."""
    rng = np.random.default_rng(3)
    x = rng.standard_normal(1000)
    _, f, P = frame_spectra(x, 100.0, 2.0, 1.0)
    _, fp, Pp = frame_spectra(x, 100.0, 2.0, 1.0, n_fft=800)
    np.testing.assert_allclose(fp[::4], f, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Pp[:, ::4], P, rtol=1e-10)
    np.testing.assert_allclose(Pp.sum(axis=1) * (fp[1] - fp[0]), P.sum(axis=1) * (f[1] - f[0]), rtol=1e-10)
    with pytest.raises(ValueError, match="n_fft"):
        frame_spectra(x, 100.0, 2.0, 1.0, n_fft=100)
