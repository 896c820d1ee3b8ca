"""The Whittle likelihood under an unknown stochastic drive (issue 14 item 4): expectation, gradient, recovery,
identifiability refusals, the shared zero-sensitivity check, and the real trace (shipped in data/).

Cheap problems: the passive joint ("no_muscle" linearisation, one condition), data drawn as a stationary
Gaussian series with the model's own spectrum (circulant embedding of a series 8 times longer, so the
kept stretch has the exact autocovariance and the periodogram's leakage is real).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import wristjax as wj
from wristjax.inference.uncertainty import IdentifiabilityWarning, uncertainty, zero_sensitivity
from wristjax.inference.whittle import (autocovariance_from_psd, deviance_residuals, expected_periodogram,
                                        expected_welch, periodogram, whittle_nll)
from wristjax.inference.whittle_fit import make_whittle_problem
from wristjax.physics.joint import gravity_moment, passive_moment

FS = 100.0
REAL = Path(__file__).resolve().parents[1] / "data" / "paradigma_ppp_watch" / "gyroscope_0_365s.csv"
TRUE_DRIVE = wj.TremorDrive(5.5, 0.35, 0.01)
NOISE = 0.02


def gaussian_series(S_fn, n, fs, rng, factor=8):
    """A stationary Gaussian series (n,) with one-sided PSD S_fn(f) (circulant embedding of factor*n samples)."""
    m = factor * n
    f = np.fft.rfftfreq(m, 1.0 / fs)
    S = S_fn(f)
    S[0] = 0.0
    X = np.sqrt(S * fs * m / 4.0) * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
    X[-1] = X[-1].real * np.sqrt(2.0)
    return np.fft.irfft(X, n=m)[:n]


def passive_data(n=3000, seed=3):
    """(t, x, segments, truth) of the passive joint (k_p 0.36, b_p 0.025) under TRUE_DRIVE with gyro noise:
    a Gaussian series of n samples with the linear model's own spectrum (also used by test_whittle_sim.py)."""
    p_true = wj.default_params().replace(k_p=0.36, b_p=0.025)

    def S_fn(f):
        out = wj.model_rate_psd(p_true, TRUE_DRIVE, 0.0, 0.0, jnp.asarray(f), variant="no_muscle")
        return np.asarray(out["psd"]) + 2 * NOISE**2 / FS
    x = gaussian_series(S_fn, n, FS, np.random.default_rng(seed))
    t = np.arange(x.size) / FS
    seg = [wj.WhittleSegment(0.0, t[-1] + 1 / FS, 0.0, 0.0, "all")]
    truth = dict(k_p=0.36, b_p=0.025, drive_f0=TRUE_DRIVE.f0, drive_half_width=TRUE_DRIVE.half_width,
                 drive_rms=TRUE_DRIVE.rms, gyro_noise=NOISE)
    return t, x, seg, truth


@pytest.fixture(scope="module")
def passive_case():
    return passive_data()


def test_expected_periodogram_of_white_noise_and_of_an_ar1():
    """White noise: E[I] = 2σ²/fs exactly; AR(1) (c(τ) = φ^τ): the lag-sum form equals the brute-force
    E|DFT|² = Σ_{s,t} c(s - t) e^{-iω(s-t)} (independent reference)."""
    n, fs = 64, 50.0
    E = expected_periodogram(jnp.zeros(n), n, np.arange(1, 32), fs, noise_var=0.3**2)
    np.testing.assert_allclose(np.asarray(E), 2 * 0.09 / fs, rtol=1e-12)
    phi = 0.7
    c = phi ** np.arange(n)
    E = np.asarray(expected_periodogram(jnp.asarray(c), n, np.arange(1, 32), fs))
    k = np.arange(1, 32)
    S, T = np.meshgrid(np.arange(n), np.arange(n))
    C = phi ** np.abs(S - T)
    ref = np.array([np.real(np.sum(C * np.exp(-2j * np.pi * kk * (S - T) / n))) for kk in k]) * 2 / (fs * n)
    np.testing.assert_allclose(E, ref, rtol=1e-10)
    # the Hann-windowed (Welch frame) expectation of white noise is flat too
    f, P = expected_welch(jnp.zeros(n), n, fs, noise_var=0.09)
    np.testing.assert_allclose(np.asarray(P)[1:-1], 2 * 0.09 / fs, rtol=1e-12)


def test_autocovariance_from_psd_integrates_the_psd():
    """c(0) = ∫₀^{fs/2} S df: for the drive's PSD (no wrist) rms² less the tail beyond fs/2, which is
    2 rms² γ / (π² fs/2) to leading order (G ≈ 8 rms² γ / (2πf)² there, γ = 2π half_width)."""
    fs, M = 100.0, 8192
    f = np.linspace(0, fs / 2, M + 1)
    S = wj.drive_psd(TRUE_DRIVE, jnp.asarray(f))
    c = autocovariance_from_psd(S, fs, 10)
    g = 2 * np.pi * TRUE_DRIVE.half_width
    tail = 2 * g / (np.pi**2 * fs / 2)
    assert abs(float(c[0]) / TRUE_DRIVE.rms**2 - (1 - tail)) < 2e-4


def test_deviance_residuals_give_the_whittle_nll():
    rng = np.random.default_rng(0)
    E = rng.uniform(0.5, 2.0, 50)
    I = E * rng.exponential(size=50)
    I[3] = E[3] * (1 + 1e-5)  # the series branch near u = 1
    r = deviance_residuals(jnp.asarray(I), jnp.asarray(E))
    lhs = 0.5 * float(jnp.sum(r**2))
    rhs = float(whittle_nll(jnp.asarray(I), jnp.asarray(E))) - float(np.sum(np.log(I) + 1))
    assert abs(lhs - rhs) < 1e-10 * abs(rhs)


def test_whittle_gradient_matches_finite_differences(passive_case):
    t, x, seg, _ = passive_case
    prob = make_whittle_problem((t, x), wj.default_params(), segments=seg, variant="no_muscle",
                                free=["k_p", "b_p", "drive_f0", "drive_half_width", "drive_rms", "gyro_noise"])
    x0 = np.array([fp.start for fp in prob.spec]) * 1.05
    v, g = prob.value_and_grad(x0)
    assert np.isfinite(float(v))
    for i in range(x0.size):
        h = 1e-5 * abs(x0[i])
        xp, xm = x0.copy(), x0.copy()
        xp[i] += h
        xm[i] -= h
        fd = (float(prob.nll(xp)) - float(prob.nll(xm))) / (2 * h)
        assert abs(fd - float(g[i])) <= 1e-5 * abs(fd) + 1e-6, (prob.names[i], fd, float(g[i]))


def test_single_seed_recovery_on_the_passive_joint(passive_case):
    """Truth inside 3 s.e. for every free parameter; the Hessian, Fisher and both sandwich errors agree within
    30 % (one long segment of Gaussian data from the model itself: bins nearly independent, no misspecification)."""
    t, x, seg, truth = passive_case
    res = wj.fit_whittle((t, x), wj.default_params(), segments=seg, variant="no_muscle", progress=False,
                         free=list(truth), hessian=True)
    assert res.status in ("converged", "stalled"), res.message
    for n in truth:
        e, s = res.estimate(n)
        assert np.isfinite(s) and s > 0
        assert abs(e - truth[n]) <= 3 * s, (n, e, s, truth[n])
    # the stability check at the best point: the passive joint's roots are those of J s² + b_p s + k = 0,
    # k = d(M_p - M_g)/dθ at θ* by finite differences of the joint's moments (an independent reference)
    (st,) = res.extra["stability"]
    jp = res.params.joint
    th = float(wj.linear.linearise(res.params, 0.0, 0.0, variant="no_muscle").theta)
    h = 1e-6
    k = float((passive_moment(th + h, 0.0, jp) - gravity_moment(th + h, jp)
               - passive_moment(th - h, 0.0, jp) + gravity_moment(th - h, jp)) / (2 * h))
    s_ref = np.roots([float(jp.J), float(jp.b_p), k])
    top = s_ref[np.argmax(s_ref.real)]
    assert st["checked"] and st["stable"] and st["abscissa_per_s"] == pytest.approx(top.real, rel=1e-6)
    assert st["frequency_hz"] == pytest.approx(abs(top.imag) / (2 * np.pi), rel=1e-6)
    by = res.extra["stderr_by_method"]
    assert set(by) == {"sandwich", "block_sandwich", "fisher", "hessian"}
    np.testing.assert_array_equal(res.stderr, by[res.extra["covariance_method"]])
    for m in ("hessian", "sandwich"):
        np.testing.assert_allclose(by[m], res.stderr_fisher, rtol=0.3, err_msg=m)
    # the empirical meat comes from one realisation's 1-Hz blocks (14 here): noisy, same order
    ratio = by["block_sandwich"] / res.stderr_fisher
    assert np.all((ratio > 1 / 3) & (ratio < 3)), ratio
    assert any("J held" in a for a in res.assumptions)
    assert any("no FES condition" in a for a in res.assumptions)
    p_at, drv_at, sg_at = res.params_at(res.estimates)
    assert float(p_at.joint.k_p) == pytest.approx(res.estimate("k_p")[0]) and drv_at.f0 == pytest.approx(res.drive.f0)
    assert res.extra["hessian_asymmetry"] < 1e-6
    d = res.to_dict()
    assert set(d["fit"]) == set(truth) and d["drive"]["f0_hz"] == pytest.approx(res.drive.f0)


def test_refuses_the_scale_symmetry_and_a_bias(passive_case):
    t, x, seg, _ = passive_case
    p = wj.default_params()
    with pytest.raises(ValueError, match="J, F0, k_p, b_p and drive_rms"):
        make_whittle_problem((t, x), p, segments=seg, free=["J", "F0", "k_p", "b_p", "drive_rms"])
    with pytest.raises(ValueError, match="'bias'.*f = 0"):
        make_whittle_problem((t, x), p, segments=seg, free=["bias", "drive_rms"])
    with pytest.raises(ValueError, match="band"):
        make_whittle_problem((t, x), p, segments=seg, band=(1.0, 80.0))
    with pytest.raises(ValueError, match="segments"):
        make_whittle_problem((t, x), p)


def test_zero_sensitivity_is_flagged_in_both_fits():
    """A parameter whose Jacobian column is rounding noise gets se = inf and a message (issue 16: J =
    0.0029 ± 2e12 reported without a word), through the one shared check."""
    rng = np.random.default_rng(1)
    J = rng.standard_normal((40, 3))
    J[:, 1] *= 1e-14
    r = rng.standard_normal(40) * 0.1
    unc = uncertainty(r, J, np.ones(3), np.ones(3), ["a", "J", "c"], 40, 1e-6)
    assert np.isinf(unc["se"][1]) and np.all(np.isfinite(unc["se"][[0, 2]]))
    assert any("J has no effect" in m for m in unc["messages"])
    mask, msgs = zero_sensitivity([1.0, 0.0, 0.5], ["x", "y", "z"])
    assert mask.tolist() == [False, True, False] and "y" in msgs[0]


def test_periodogram_normalisation():
    rng = np.random.default_rng(2)
    x = 0.5 * rng.standard_normal(20000)
    f, I = periodogram(x, 200.0)
    assert abs(I[1:-1].mean() / (2 * 0.25 / 200.0) - 1) < 0.03


@pytest.mark.slow
def test_real_trace_drive_fit_reproduces_the_measured_spectrum():
    """load_imu -> detect_episodes -> drive fit on the episodes of the dominant tremor state (peak within
    0.75 Hz of the median frame peak; no FES: muscles from the defaults, J held; simplified linearisation,
    3-12 Hz) -> the predicted spectrum against the episodes' Welch spectrum: peak within 0.25 Hz, 3-8 Hz
    power within 20 % (the issue's criteria; benchmarks/whittle_real_trace.py does the same)."""
    imu = wj.load_imu(REAL)
    eps = wj.detect_episodes(imu.t, imu.rate)
    imu = imu.with_axis("pca", spans=[(e.t_start_s, e.t_end_s) for e in eps.episodes])
    eps = wj.detect_episodes(imu.t, imu.rate)
    med = eps.distribution["median_hz"]
    segs = wj.episode_segments([e for e in eps.episodes if abs(e.peak_frequency_hz - med) <= 0.75])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        res = wj.fit_whittle(imu, segments=segs, variant="simplified", band=(3.0, 12.0), progress=False)
    assert res.status in ("converged", "stalled"), res.message
    chk = wj.spectrum_check(res, imu.t, imu.rate)
    assert abs(chk["peak_model_hz"] - chk["peak_measured_hz"]) <= 0.25, (chk["peak_model_hz"], chk["peak_measured_hz"])
    assert abs(chk["band_power_ratio"] - 1) <= 0.2, chk["band_power_ratio"]


def test_periodogram_covariance_against_the_dense_formula_and_monte_carlo():
    """Cov(I_k, I_l) of a Gaussian segment: the FFT form equals the dense F Γ Fᴴ form (independent
    reference) to rounding, and Monte Carlo (40,000 draws) within its sampling error, correlations included
    (a segment only 4 decay times long: neighbouring bins correlated by up to ~0.1)."""
    from wristjax.inference.whittle import periodogram_covariance
    n, fs, noise = 48, 100.0, 0.05
    tau = np.arange(n)
    c = np.exp(-tau / 12.0) * np.cos(2 * np.pi * 0.1 * tau)  # a resonance 10 Hz, decay 0.12 s
    bins = np.arange(1, n // 2)
    C = periodogram_covariance(c, n, bins, fs, noise)
    G = c[np.abs(tau[:, None] - tau[None, :])] + noise * np.eye(n)
    F = np.exp(-2j * np.pi * np.outer(bins, tau) / n)
    dense = (2 / (fs * n)) ** 2 * (np.abs(F @ G @ F.conj().T) ** 2 + np.abs(F @ G @ F.T) ** 2)
    np.testing.assert_allclose(C, dense, rtol=1e-10, atol=1e-14 * dense.max())
    X = np.random.default_rng(0).standard_normal((40000, n)) @ np.linalg.cholesky(G).T
    Cm = np.cov((2 * np.abs(np.fft.fft(X, axis=1)[:, bins]) ** 2 / (fs * n)).T)
    assert np.max(np.abs(Cm - C)) < 0.05 * np.max(C)
    R, Rm = (M / np.sqrt(np.outer(np.diag(M), np.diag(M))) for M in (C, Cm))
    off = ~np.eye(bins.size, dtype=bool)
    assert np.max(np.abs(R - Rm)[off]) < 0.04, np.max(np.abs(R - Rm)[off])  # MC s.e. of a correlation 0.005
    assert np.max(np.abs(R[off])) > 0.05  # bins of a 48-sample segment are correlated (the largest ~0.1 here)


# its jax.jacfwd runs batched LAPACK solves side by side: it hung a fresh-clone run once, before the
# pool guard of wristjax.backend (README "A jaxlib 0.10.x deadlock on 2 cores")
def test_residual_jacobian_by_the_chain_rule_equals_forward_mode(passive_case):
    """The LM's ∂r/∂z (slope · ∂log Ī/∂x · dx/dz from one compiled evaluation) equals jax.jacfwd of the
    deviance residuals of the expected periodogram, and Σ_b g_b (the sandwich's block scores) is -∂ℓ/∂x."""
    import jax
    from wristjax.inference.problem import natural
    from wristjax.inference.whittle import score_blocks
    t, x, seg, _ = passive_case
    prob = make_whittle_problem((t, x), wj.default_params(), segments=seg, variant="no_muscle",
                                free=["k_p", "b_p", "drive_f0", "drive_half_width", "drive_rms", "gyro_noise"])
    z = jnp.asarray(prob.z0) + 0.05
    r, J = prob.res_jac(z)

    def res(zz):
        xx, _ = natural(zz, prob.spec)
        return deviance_residuals(jnp.asarray(prob.I), prob.compiled["evaluate"](xx, *prob._args())[0])

    np.testing.assert_allclose(np.asarray(r), np.asarray(res(z)), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(J), np.asarray(jax.jacfwd(res)(z)), rtol=1e-8, atol=1e-10)
    xv, _ = prob.natural(z)
    E, L = prob.evaluate(xv)[:2]
    g = score_blocks(prob.I, np.asarray(E), np.asarray(L), prob.seg_index, prob.freq, 1.0)
    _, grad = prob.value_and_grad(xv)
    np.testing.assert_allclose(-g.sum(axis=0), np.asarray(grad), rtol=1e-8)


@pytest.mark.slow  # compiles the full model's linearisation (about a minute on the loaded CPU)
def test_whittle_linearisation_is_ok_where_three_polish_steps_were_not():
    """The full-model coverage fit (seed 0) walked to k_p = 0.047 N·m/rad, F0 x1.51 (FES off), where the
    default 3 Newton polish steps leave a net moment of 7e-11 N·m and linearise flags the rest state as not
    at rest (rate residual 2.3e-8 > 1e-8): the likelihood was NaN there.  With the Whittle fit's
    EQ_OPTIONS (8 steps) it is ok and the residual is at rounding level."""
    from wristjax.inference.whittle import EQ_OPTIONS
    p = wj.default_params()
    p = p.replace(k_p=0.047, b_p=0.0214, F0=p.muscles.F0 * 1.5139)
    bad = wj.linearise(p, 0.0, 0.0, variant="full")
    good = wj.linearise(p, 0.0, 0.0, variant="full", eq_options=EQ_OPTIONS)
    assert not bool(bad.ok) and float(bad.rate_residual) > 1e-8
    assert bool(good.ok) and float(good.rate_residual) < 1e-10
    out = wj.model_rate_psd(p, TRUE_DRIVE, 0.0, 0.0, jnp.linspace(1.0, 15.0, 8), variant="full")
    assert bool(out["ok"]) and np.all(np.isfinite(np.asarray(out["psd"])))


@pytest.mark.slow
def test_condition_stability_of_the_full_model_matches_simulation():
    """The full model with the defaults: the linear response at rest (FES off) is flagged unstable and a
    C0 co-contraction stable; a simulation from θ* + 1e-6 rad (an independent reference) grows into a
    limit cycle at rest and decays on C0 (benchmarks/rest_limit_cycle.py measures the same)."""
    from wristjax.inference.whittle import condition_stability
    p = wj.default_params()
    ea, ee = (float(v) for v in wj.statics.f0(wj.statics.zero_torque_curve(p, 101), 0.5))
    st = condition_stability(p, wj.TremorDrive(5.0, 0.5, 0.01), jnp.array([0.0, ea]), jnp.array([0.0, ee]))
    stable = np.asarray(st["stable"])
    assert np.all(np.asarray(st["checked"])) and not stable[0] and stable[1]
    assert float(st["abscissa"][0]) > 10.0 and 10.0 < float(st["frequency_hz"][0]) < 20.0
    for (e_af, e_ae), grows in (((0.0, 0.0), True), ((ea, ee), False)):
        th = float(wj.linear.linearise(p, e_af, e_ae).theta)
        tr = wj.simulate(p, wj.make_inputs(3, e_af=e_af, e_ae=e_ae), duration=5.0, save_every=10,
                         theta0=th + 1e-6)
        t, w = np.asarray(tr.t), np.asarray(tr.omega)
        late = w[t > 4.0].std()
        if grows:
            assert late > 1e-4, late  # from ~1e-6 rad/s to the limit cycle's ~5e-3
        else:
            assert late < 1e-9, late
