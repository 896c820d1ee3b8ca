"""The stochastic tremor drive (issue 14 item 3): state space, exact discretisation, PSD formula,
realisations against their parameters, jit/vmap/grad, and the use in simulate / synthetic_recording."""

from __future__ import annotations

import math

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy import integrate, linalg, optimize  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.data import sinusoid_protocol, synthetic_recording  # noqa: E402
from wristjax.signal import dominant_frequency, welch_psd  # noqa: E402
from wristjax.tremor.stochastic import (  # noqa: E402
    TremorDrive,
    discretize,
    drive_autocovariance,
    drive_matrices,
    drive_psd,
    drive_signal,
    fit_resonator_psd,
    sample_drive,
    stationary_covariance,
)

D = TremorDrive(f0=5.5, half_width=0.3, rms=0.12)
DT = 0.01


def test_state_space_and_exact_discretisation():
    A, B, C = (np.asarray(m) for m in drive_matrices(D))
    P = np.asarray(stationary_covariance(D))
    np.testing.assert_allclose(A @ P + P @ A.T + B @ B.T, 0.0, atol=1e-12)  # Lyapunov
    assert (C @ P @ C.T)[0, 0] == pytest.approx(D.rms**2)
    Ad, Qd = (np.asarray(m) for m in jax.jit(discretize)(D, DT))
    np.testing.assert_allclose(Ad, linalg.expm(A * DT), rtol=1e-12, atol=1e-14)  # independent expm
    # Qd against a quadrature of ∫ e^{As} B Bᵀ e^{Aᵀs} ds and against the stationary identity
    s = np.linspace(0.0, DT, 401)
    integrand = np.stack([linalg.expm(A * u) @ B @ B.T @ linalg.expm(A * u).T for u in s])
    np.testing.assert_allclose(Qd, integrate.simpson(integrand, x=s, axis=0), rtol=1e-7)
    np.testing.assert_allclose(Qd, P - Ad @ P @ Ad.T, rtol=1e-8)
    with pytest.raises(ValueError, match="drive.half_width must be > 0"):
        drive_matrices(TremorDrive(5.0, 0.0, 0.1))
    with pytest.raises(ValueError, match="drive.rms must be >= 0"):
        sample_drive(jax.random.PRNGKey(0), TremorDrive(5.0, 0.3, -1.0), 10, DT)


def test_psd_formula_peak_half_width_integral_and_sampling():
    Gj = jax.jit(lambda f: drive_psd(D, f))
    G = lambda f: float(Gj(f))  # noqa: E731
    total = integrate.quad(G, 0, np.inf, limit=400, points=None)[0]
    assert total == pytest.approx(D.rms**2, rel=1e-6)
    fpk = optimize.minimize_scalar(lambda f: -G(f), bounds=(4.0, 7.0), method="bounded",
                                   options=dict(xatol=1e-10)).x
    assert fpk == pytest.approx(D.f0, abs=1e-6)
    half = 0.5 * G(D.f0)
    lo = optimize.brentq(lambda f: G(f) - half, 3.0, D.f0, xtol=1e-13)
    hi = optimize.brentq(lambda f: G(f) - half, D.f0, 8.0, xtol=1e-13)
    assert (hi - lo) / 2 == pytest.approx(D.half_width, rel=1e-9) and lo * hi == pytest.approx(D.f0**2, rel=1e-9)
    # the sampled sequence's PSD is the folded continuous one (aliasing), and tends to it as dt -> 0
    f = np.linspace(0.5, 49.5, 99)
    fold = np.asarray(drive_psd(D, np.abs(f[:, None] + np.arange(-4000, 4001)[None, :] / DT))).sum(1)
    np.testing.assert_allclose(np.asarray(drive_psd(D, f, dt=DT)), fold, rtol=2e-4)
    near = np.linspace(4.5, 6.5, 21)
    np.testing.assert_allclose(np.asarray(drive_psd(D, near, dt=1e-4)), np.asarray(drive_psd(D, near)), rtol=1e-4)
    # fitting the resonator shape recovers the parameters from the exact PSD
    fit = fit_resonator_psd(near, np.asarray(drive_psd(D, near)), (4.5, 6.5))
    assert (fit.f0, fit.half_width, fit.rms) == pytest.approx((D.f0, D.half_width, D.rms), rel=1e-9)


@pytest.fixture(scope="module")
def realisations():
    keys = jax.random.split(jax.random.PRNGKey(2026), 128)
    return np.asarray(jax.jit(jax.vmap(lambda k: sample_drive(k, D, 16384, DT)))(keys))  # 128 x 163.84 s


def test_realisations_rms_and_spectrum_match_the_parameters(realisations):
    x = realisations
    B, n = x.shape
    # rms: the exact variance of the pooled mean square of a Gaussian process from its autocovariance,
    # Var(mean x²) = 2/(B n²) Σ_ij R(i-j)²  (and Var(mean x) = 1/(B n²) Σ_ij R(i-j))
    R = np.asarray(drive_autocovariance(D, DT, n))
    lag_w = np.concatenate([[n], 2 * (n - np.arange(1, n))])
    sd_ms = math.sqrt(2 * np.sum(lag_w * R**2) / (B * n**2))
    sd_m = math.sqrt(np.sum(lag_w * R) / (B * n**2))
    assert R[0] == pytest.approx(D.rms**2)
    assert abs(np.mean(x**2) - D.rms**2) < 4 * sd_ms, (np.mean(x**2), D.rms**2, sd_ms)
    assert abs(np.mean(x)) < 4 * sd_m
    # spectrum: Welch (81.92 s Hann segments, 50 % overlap) against the sampled-sequence PSD formula;
    # per bin the estimate is the mean of K periodograms, relative sd √(1.056 / K) (Hann, 50 % overlap)
    seg = 81.92
    fw, Pw = welch_psd(x, 1 / DT, seg)
    K = B * (int((n - seg / DT) // (seg / DT / 2)) + 1)
    rel_sd = math.sqrt(1.056 / K)
    G = np.asarray(drive_psd(D, fw, dt=DT))
    sel = (fw >= 1.0) & (fw <= 20.0)
    z = (Pw[sel] / G[sel] - 1) / rel_sd
    assert np.mean(z**2) < 1.5, np.mean(z**2)
    peak = (fw >= D.f0 - 2 * D.half_width) & (fw <= D.f0 + 2 * D.half_width)
    # neighbouring Hann bins are correlated: about one independent value per 2 bins
    assert abs(np.mean(Pw[peak] / G[peak]) - 1) < 4 * rel_sd / math.sqrt(peak.sum() / 2)


def test_realisations_peak_and_half_width_match_the_parameters(realisations):
    """Peak f0 and half-width from a resonator-shape fit of the pooled Welch PSD over f0 ± 3 w; the
    tolerance is 4 standard errors from batch means (8 groups of 16 realisations)."""
    x = realisations
    band = (D.f0 - 3 * D.half_width, D.f0 + 3 * D.half_width)
    fw, Pw = welch_psd(x, 1 / DT, 81.92)
    pooled = fit_resonator_psd(fw, Pw, band)
    groups = [fit_resonator_psd(*welch_psd(x[g * 16:(g + 1) * 16], 1 / DT, 81.92), band) for g in range(8)]
    for name in ("f0", "half_width"):
        vals = np.array([getattr(g, name) for g in groups])
        se = vals.std(ddof=1) / math.sqrt(len(vals))
        est, truth = getattr(pooled, name), getattr(D, name)
        assert abs(est - truth) < 4 * se, (name, est, truth, se)
        assert se < 0.02 * truth  # the check is sharp: a 2 % standard error or better


def test_jit_vmap_over_keys_and_parameters_and_gradients():
    keys = jax.random.split(jax.random.PRNGKey(1), 3)
    f = jax.jit(jax.vmap(lambda k: sample_drive(k, D, 200, DT)))
    batch = np.asarray(f(keys))
    one = jax.jit(lambda k, d: sample_drive(k, d, 200, DT))
    for i in range(3):
        np.testing.assert_allclose(batch[i], np.asarray(one(keys[i], D)), rtol=1e-10, atol=1e-12)
    drives = TremorDrive(f0=jnp.array([4.0, 6.0]), half_width=jnp.array([0.2, 0.4]), rms=jnp.array([0.1, 0.2]))
    xs = jax.jit(jax.vmap(lambda d: sample_drive(keys[0], d, 200, DT)))(drives)
    np.testing.assert_allclose(np.asarray(xs[1]), np.asarray(one(keys[0], TremorDrive(6.0, 0.4, 0.2))), rtol=1e-10,
                               atol=1e-12)

    def loss(p):
        return jnp.sum(jnp.sin(sample_drive(keys[0], TremorDrive(p[0], p[1], p[2]), 200, DT)))

    p0 = jnp.array([5.5, 0.3, 0.12])
    g = np.asarray(jax.jit(jax.grad(loss))(p0))
    lj = jax.jit(loss)
    for i in range(3):
        e = np.zeros(3)
        e[i] = 1e-6
        fd = (float(lj(p0 + e)) - float(lj(p0 - e))) / 2e-6
        assert g[i] == pytest.approx(fd, rel=1e-5, abs=1e-8)


def test_drive_signal_feeds_make_inputs_and_synthetic_recording():
    key = jax.random.PRNGKey(5)
    sig = drive_signal(key, D, duration=0.5, dt_s=1e-3, base=wj.sinusoid(0.05, 5.0))
    vals = np.asarray(sample_drive(key, D, 501, 1e-3))
    for k in (0, 123, 500):
        tk = k * 1e-3
        assert float(sig(tk)[0]) == pytest.approx(vals[k] + 0.05 * math.sin(2 * math.pi * 5.0 * tk), abs=1e-12)
    wj.make_inputs(3, M_e=sig)  # accepted as an external moment
    batched = jax.vmap(lambda k: drive_signal(k, D, duration=0.5))(jax.random.split(key, 4))
    assert batched.samples.shape == (4, 501, 1)
    with pytest.raises(ValueError, match="base must be a Signal of dimension 1 without samples"):
        drive_signal(key, D, duration=0.5, base=sig)
    # synthetic_recording: the drive moves the wrist; rms = 0 gives exactly the recording without a drive
    p = wj.default_params()
    proto = sinusoid_protocol(duration=0.5, tremor_amplitude=0.0, steps=((0.0, 0.1, 0.1),))
    kw = dict(variant="simplified", noise_std=0.0, bias=0.0, bias_walk=0.0)
    plain = synthetic_recording(p, proto, key, **kw)
    driven = synthetic_recording(p, proto, key, tremor_drive=D, **kw)
    silent = synthetic_recording(p, proto, key, tremor_drive=TremorDrive(5.5, 0.3, 0.0), **kw)
    np.testing.assert_allclose(silent.angular_rate, plain.angular_rate, rtol=1e-12, atol=1e-12)
    assert np.std(driven.angular_rate - plain.angular_rate) > 10 * np.std(plain.angular_rate) + 1e-3
    assert "rms=0.12" in driven.metadata["tremor_drive"]
    again = synthetic_recording(p, proto, key, tremor_drive=D, **kw)
    np.testing.assert_array_equal(again.angular_rate, driven.angular_rate)


def test_welch_dominant_frequency_is_the_consistent_peak_estimate(realisations):
    """signal.dominant_frequency(segment=...) averages segment spectra: on narrow-band random tremor
    its peak scatters far less than the largest bin of one long periodogram."""
    x = realisations[:32, :6000]  # 60 s each
    plain = np.array([dominant_frequency(v, sampling_rate=1 / DT, f_min=3.0, f_max=8.0, pad=8) for v in x])
    welch = np.array([dominant_frequency(v, sampling_rate=1 / DT, f_min=3.0, f_max=8.0, pad=8, segment=8.0)
                      for v in x])
    rms_plain = np.sqrt(np.mean((plain - D.f0) ** 2))
    rms_welch = np.sqrt(np.mean((welch - D.f0) ** 2))
    assert rms_welch < 0.7 * rms_plain, (rms_welch, rms_plain)
    # one segment = the plain estimate, up to the window: frame_spectra's strictly positive Hann
    # (N + 2 points, ends dropped, plain mean) against the plain form's Hann with zero ends
    # (weighted mean): 1e-5 Hz is 0.5 % of the padded bin width 1 / (60 s · 8)
    one = dominant_frequency(x[0], sampling_rate=1 / DT, f_min=3.0, f_max=8.0, pad=8, segment=60.0)
    assert float(one) == pytest.approx(plain[0], abs=1e-5)


def test_welch_dominant_frequency_jit_t_start_and_errors():
    """segment= under jit (static sampling rate) equals the eager value; segments before t_start are left out
    (a 3 Hz tone before t_start does not move the 6 Hz peak after it); bad or traced segment lengths raise."""
    fs = 100.0
    t = np.arange(4000) / fs
    x = np.where(t < 20.0, 3.0 * np.sin(2 * np.pi * 3.0 * t), np.sin(2 * np.pi * 6.0 * t))
    kw = dict(sampling_rate=fs, f_min=2.0, f_max=8.0, pad=8, segment=4.0)
    eager = float(dominant_frequency(x, **kw))
    jitted = float(jax.jit(lambda v: dominant_frequency(v, **kw))(jnp.asarray(x)))
    assert jitted == pytest.approx(eager, abs=1e-12)
    assert eager == pytest.approx(3.0, abs=0.05)  # the louder tone wins over the whole series
    late = float(dominant_frequency(x, t_start=20.0, **kw))
    assert late == pytest.approx(6.0, abs=0.02)
    assert np.isnan(float(dominant_frequency(x, t_start=37.0, **kw)))  # no whole segment after t_start
    with pytest.raises(ValueError, match="segment"):
        dominant_frequency(x, sampling_rate=fs, segment=-1.0)
    with pytest.raises(ValueError, match="segment"):
        jax.jit(lambda v, tt: dominant_frequency(v, tt, segment=4.0))(jnp.asarray(x), jnp.asarray(t))
