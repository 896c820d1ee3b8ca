"""The Whittle likelihood with a simulated model spectrum (``spectrum="simulated"``,
:mod:`wristjax.inference.whittle_sim`): the pooled autocovariance against direct sums, the simulated
spectrum of the passive joint against its exact linear one, forward-mode derivatives against central
differences, the covariance inflation, a recovery, and the option errors.

The default run has the direct sums, the recovery (whose derivative check compares forward mode with central
differences along a random direction), the bootstrap's law, the inflation and the errors; the slow set adds
the linear-spectrum comparison, the per-parameter central differences and the bootstrap against the sandwich.

Cheap problems: the passive joint ("no_muscle", linear at these amplitudes), data drawn as a stationary
Gaussian series with the linear model's own spectrum (as in test_whittle.py).
"""

from __future__ import annotations

import warnings

import jax.numpy as jnp
import numpy as np
import pytest

import wristjax as wj
from wristjax.inference.whittle_fit import make_whittle_problem
from wristjax.inference.whittle_sim import inflation, simulated_autocovariance
from test_whittle import passive_data  # noqa: E402  (the same Gaussian data as the linear tests)

FS = 100.0
#: one set of simulation options for the default tests here (one compiled problem structure serves them);
#: the slow comparison with the linear spectrum needs more realisations (SIM_MC)
SIM = dict(n_realisations=8, burn=1.0)
SIM_MC = dict(n_realisations=32, burn=1.0)
FREE = ["k_p", "b_p", "drive_f0", "drive_half_width", "drive_rms", "gyro_noise"]


@pytest.fixture(scope="module")
def case():
    """test_whittle's passive-joint data, 12 s (rng 5), and its true parameters."""
    return (*passive_data(1200, 5), wj.default_params().replace(k_p=0.36, b_p=0.025))


def test_pooled_autocovariance_equals_direct_sums():
    rng = np.random.default_rng(0)
    w = rng.standard_normal((3, 50))
    c = np.asarray(simulated_autocovariance(jnp.asarray(w), 60))
    ref = [sum(np.dot(w[r, : 50 - k], w[r, k:]) for r in range(3)) / (3 * (50 - k)) for k in range(50)]
    np.testing.assert_allclose(c[:50], ref, rtol=1e-12, atol=1e-14)
    assert np.all(c[50:] == 0.0)


@pytest.mark.slow  # 8-22 s: the default run keeps the cheap checks and the recovery
def test_simulated_spectrum_of_the_passive_joint_is_its_linear_one(case):
    """The passive joint is linear at these amplitudes: R = 32 realisations of 12 s give the linear
    autocovariance to Monte-Carlo accuracy (c(0) within 15 %, the lag curves correlated > 0.97), and the
    expected periodogram's in-band power within 10 %."""
    t, x, seg, truth, p_true = case
    xt = np.array([truth[n] for n in FREE])
    lin = make_whittle_problem((t, x), p_true, segments=seg, free=FREE, variant="no_muscle")
    sim = make_whittle_problem((t, x), p_true, segments=seg, free=FREE, variant="no_muscle", spectrum="simulated",
                               sim_options=SIM_MC)
    c_lin = np.asarray(lin.autocov(xt)[0])[0]
    c_sim = np.asarray(sim.autocov(xt)[0])[0]
    assert abs(c_sim[0] / c_lin[0] - 1) < 0.15
    assert np.corrcoef(c_lin[:300], c_sim[:300])[0, 1] > 0.97
    E_lin, E_sim = np.asarray(lin.expected(xt)), np.asarray(sim.expected(xt))
    assert abs(E_sim.sum() / E_lin.sum() - 1) < 0.10
    assert np.all(np.isfinite(E_sim)) and np.all(E_sim > 0)


@pytest.mark.slow  # 8-22 s: the default run keeps the cheap checks and the recovery
def test_forward_mode_derivative_matches_central_differences(case):
    t, x, seg, truth, p_true = case
    prob = make_whittle_problem((t, x), p_true, segments=seg, free=FREE, variant="no_muscle", spectrum="simulated",
                                sim_options=SIM)
    xt = np.array([truth[n] for n in FREE])
    L = np.asarray(prob.evaluate(xt)[1])
    for j, name in enumerate(FREE):
        h = 1e-5 * xt[j]
        xp, xm = xt.copy(), xt.copy()
        xp[j] += h
        xm[j] -= h
        fd = (np.log(np.asarray(prob.expected(xp))) - np.log(np.asarray(prob.expected(xm)))) / (2 * h)
        err = np.abs(fd - L[:, j]).max() / np.abs(L[:, j]).max()
        assert err < 1e-5, (name, err)


def test_fit_recovers_the_passive_joint_with_inflated_errors(case):
    """A fit from the defaults with the simulated spectrum (R = 8) converges, covers the truth within
    3 s.e. and reports the inflation 1 + 1/ρ (ρ = 8: the simulations are 8 times the data)."""
    t, x, seg, truth, p_true = case
    p0 = wj.default_params()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = wj.fit_whittle((t, x), p0, segments=seg, free=FREE, variant="no_muscle", spectrum="simulated",
                             sim_options=SIM, progress=False)
    assert res.status == "converged"
    assert res.extra["spectrum"] == "simulated"
    assert res.extra["covariance_inflation"] == pytest.approx(1 + 1 / 8)
    assert "stability" not in res.extra
    dc = res.extra["derivative_check"]
    assert dc["ok"] and max(dc["rel_error"]) < 1e-3, dc
    assert any("model spectrum simulated" in a for a in res.assumptions)
    for n in ("k_p", "b_p", "drive_f0", "drive_rms"):
        e, s = res.estimate(n)
        assert np.isfinite(s) and s > 0
        assert abs(e - truth[n]) < 3 * s, (n, e, truth[n], s)


def test_inflation_factor():
    assert inflation(32, 600, [600, 600], [0, 1], 2) == pytest.approx(1 + 1 / 32)
    assert inflation(10, 500, [500, 300, 200], [0, 0, 1], 2) == pytest.approx(1 + 800 / 5000)


@pytest.mark.parametrize("kwargs, match", [
    (dict(spectrum="exact"), "spectrum must be one of"),
    (dict(sim_options=dict(n_realisations=4)), "only with spectrum='simulated'"),
    (dict(spectrum="simulated", sim_options=dict(realisations=4)), "unknown key"),
    (dict(spectrum="simulated", sim_options=dict(n_realisations=1)), "n_realisations"),
    (dict(spectrum="simulated", sim_options=dict(dt=3e-3)), "must divide the sampling interval"),
    (dict(spectrum="simulated", sim_options=dict(burn=-1.0)), "burn"),
])
def test_option_errors_name_the_option(case, kwargs, match):
    t, x, seg, _, p_true = case
    with pytest.raises(ValueError, match=match):
        make_whittle_problem((t, x), p_true, segments=seg, free=FREE, variant="no_muscle", **kwargs)


# --------------------------------------------------------------------------------------------------------------
# the parametric bootstrap (covariance="bootstrap", wristjax.inference.whittle_bootstrap)
# --------------------------------------------------------------------------------------------------------------
def test_bootstrap_laws_reproduce_the_expected_periodogram(case):
    """chol(Γ) chol(Γ)ᵀ = Γ (the Toeplitz law of the segment), and the mean periodogram of 400 replicates
    drawn from it equals the likelihood's expected periodogram Ī within Monte-Carlo error (in-band sums
    within 3 %, 1 Hz bands within 15 %)."""
    from wristjax.inference.whittle import periodogram
    from wristjax.inference.whittle_bootstrap import segment_laws

    t, x, seg, truth, p_true = case
    prob = make_whittle_problem((t, x), p_true, segments=seg, free=FREE, variant="no_muscle")
    xt = np.array([truth[n] for n in FREE])
    (n, bins, Lc), = segment_laws(prob, xt)
    c, noise = prob.autocov(xt)
    lag = np.arange(n)
    G = np.asarray(c)[0][np.abs(lag[:, None] - lag[None, :])] + float(noise) ** 2 * np.eye(n)
    np.testing.assert_allclose(Lc @ Lc.T, G, rtol=1e-10, atol=1e-12 * np.abs(G).max())
    rng = np.random.default_rng(1)
    Ib = np.mean([periodogram(Lc @ rng.standard_normal(n), FS)[1][bins] for _ in range(400)], axis=0)
    E = np.asarray(prob.expected(xt))
    assert abs(Ib.sum() / E.sum() - 1) < 0.03
    f = prob.freq
    for lo in range(1, 15):
        m = (f >= lo) & (f < lo + 1)
        assert abs(Ib[m].sum() / E[m].sum() - 1) < 0.15, lo


@pytest.mark.slow  # 8-22 s: the default run keeps the cheap checks and the recovery
def test_bootstrap_errors_agree_with_the_sandwich_on_gaussian_data(case):
    """Gaussian data with the model's own spectrum: the sandwich is the estimator's spread to first order,
    so 40 bootstrap refits give standard errors within a factor 1.6 of it, and the result says how many
    refits converged."""
    t, x, seg, truth, p_true = case
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = wj.fit_whittle((t, x), wj.default_params(), segments=seg, free=FREE, variant="no_muscle",
                             covariance="bootstrap", n_boot=40, progress=False, check_stability=False)
    b = res.extra["bootstrap"]
    assert b["n_boot"] == 40 and b["n_converged"] >= 36 and b["estimates"].shape == (40, len(FREE))
    se_b, se_s = res.extra["stderr_by_method"]["bootstrap"], res.extra["stderr_by_method"]["sandwich"]
    np.testing.assert_array_equal(res.stderr, se_b)
    ratio = np.asarray(se_b) / np.asarray(se_s)
    assert np.all((ratio > 1 / 1.6) & (ratio < 1.6)), ratio


def test_bootstrap_needs_enough_refits(case):
    t, x, seg, _, p_true = case
    with pytest.raises(ValueError, match="n_boot"):
        wj.fit_whittle((t, x), p_true, segments=seg, free=FREE, variant="no_muscle", covariance="bootstrap", n_boot=5)


@pytest.mark.slow
def test_derivative_check_flags_the_full_model_at_rest():
    """The full model at rest is too sensitive to its parameters for pathwise derivatives
    (benchmarks/results/simulated_spectrum.md): the check must say so, where it passes the passive joint."""
    from wristjax.data import sinusoid_protocol, synthetic_recording
    from wristjax.inference.whittle_sim import derivative_check

    import jax

    p = wj.default_params()
    prot = sinusoid_protocol(duration=8.0, tremor_amplitude=0.0, steps=((0.0, 0.0, 0.0),), sampling_rate=FS)
    rec = synthetic_recording(p, prot, jax.random.PRNGKey(0), tremor_drive=wj.TremorDrive(3.9, 0.23, 0.016))
    prob = make_whittle_problem(rec, p, free=["k_p", "b_p", "drive_rms"], variant="full", spectrum="simulated",
                                sim_options=dict(n_realisations=4))
    z = prob.z0
    L = np.asarray(prob.evaluate(prob.natural(z)[0])[1])
    dc = derivative_check(prob, z, L)
    # rel_error = ||FD - AD|| / ||AD||: it tends to 1 where AD dwarfs the difference quotient (the pathwise
    # derivative of a trajectory that decorrelates) and exceeds 1 where FD points elsewhere.  Which of the two
    # a run shows depends on rounding: the small-loop setting's recompiled step moved it from > 1 to 0.99997.
    assert not dc["ok"] and max(dc["rel_error"]) > 0.5, dc
