"""Fitting recordings (issue 5): recovery from 30 % off within the reported uncertainty,
loss gradient vs central finite differences (float64), divergence / NaN handling,
identifiability warnings, joint fits of several recordings, free-name parsing.

Default tests use the shipped ``tests/data/sinusoid_simplified.csv`` (simplified model,
1.5 s at 100 Hz, gyro noise 0.02 rad/s) with Levenberg–Marquardt, and the passive
joint ("no_muscle" variant, cheap to compile) for the machinery tests; the full-model
recoveries are ``@pytest.mark.slow`` (and in ``benchmarks/bench_fit.py``).
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.inference import IdentifiabilityWarning, fit, make_problem, parse_free, save_fit  # noqa: E402
from wristjax.data import load_recording, sensor_noise, sinusoid_protocol, synthetic_recording  # noqa: E402

DATA = Path(__file__).parent / "data"
TRUTH = json.loads((DATA / "truth.json").read_text())
TRUE_PARAMS = wj.load_params(DATA / "true_params.toml")

#: relative tolerance of the default recovery test (the 1.5 s recording gives relative
#: standard errors of 2-12 %; estimates must also lie within 3 s.e. of the truth)
REL_TOL = 0.15


def off30(p):
    """Start point: J +30 %, b_p -30 %, F0 (all muscles) +30 %."""
    return p.replace(J=float(p.joint.J) * 1.3, b_p=float(p.joint.b_p) * 0.7, F0=np.asarray(p.muscles.F0) * 1.3)


FREE = ["J", "b_p", "F0", "tremor_amplitude", "tremor_frequency", "bias"]


def mean_sensor_bias(fname, rec):
    """Time average of the walking gyroscope bias of a shipped recording (reconstructed
    from its seed): the true value of a constant ``bias`` fit.  The bias starts at
    truth.json's 0.01 rad/s and walks 0.002 rad/s/√s."""
    info = TRUTH["recordings"][fname]
    nz = info["noise"]
    noise = sensor_noise(jax.random.PRNGKey(info["seed"]), rec.n, rec.sampling_rate, noise_std=nz["noise_std"],
                         bias=nz["bias"], bias_walk=nz["bias_walk"])
    return float(np.mean(noise["bias"]))


def truth_values(fname, rec):
    drive = TRUTH["recordings"][fname]["drive"]
    return dict(J=float(TRUE_PARAMS.joint.J), b_p=float(TRUE_PARAMS.joint.b_p), F0=1 / 1.3,
                tremor_amplitude=drive["tremor_amplitude"], tremor_frequency=drive["tremor_frequency"],
                bias=mean_sensor_bias(fname, rec))


@pytest.fixture(scope="module")
def simplified_fit():
    rec = load_recording(DATA / "sinusoid_simplified.csv")
    drive = TRUTH["recordings"]["sinusoid_simplified.csv"]["drive"]
    p0 = off30(TRUE_PARAMS)
    # tremor amplitude starts 30 % low; the frequency starts from the spectral peak
    # (a sinusoid's frequency 30 % off is outside the basin of any local method)
    prob = make_problem(rec, p0, free=FREE, drive0=dict(tremor_amplitude=0.7 * drive["tremor_amplitude"]),
                        variant="simplified")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        res = fit(rec, p0, free=FREE, variant="simplified", method="lm", n_steps=40, problem=prob)
    return dict(rec=rec, prob=prob, res=res, truth=truth_values("sinusoid_simplified.csv", rec), warnings=w)


def test_recovery_within_uncertainty(simplified_fit, tmp_path):
    res, truth = simplified_fit["res"], simplified_fit["truth"]
    assert res.status == "converged", res.message
    assert not [w for w in simplified_fit["warnings"] if issubclass(w.category, IdentifiabilityWarning)]
    for i, n in enumerate(res.names):
        est, se, tv = res.estimates[i], res.stderr[i], truth[n]
        assert np.isfinite(se) and se > 0, n
        assert abs(est - tv) <= 3 * se, f"{n}: {est} vs true {tv} (s.e. {se})"
        if n != "bias":  # true mean bias 0.011 rad/s is within ~6 s.e. of zero: judged by s.e. only
            assert abs(est - tv) <= REL_TOL * abs(tv), f"{n}: {est} vs true {tv}"
        start_err = abs(res.start[i] - tv) / abs(tv)
        if n in ("J", "b_p", "F0"):  # the drive starts at fit's default variable-projection start
            assert 0.29 < start_err < 0.31, (n, start_err)  # really started 30 % off
    # the noise level is recovered: sigma^2 ~ 1 when sigma_rate = the gyro's 0.02 rad/s
    assert 0.7 < res.sigma2 < 1.5
    # 20 times better than at the given start (the fit itself starts the drive at its variable-projection start)
    prob = simplified_fit["prob"]
    assert res.loss < float(jax.jit(prob.loss)(jnp.asarray(prob.z0))) / 20
    assert res.loss <= res.loss_history[0, 0]
    # correlation matrix: symmetric, unit diagonal
    np.testing.assert_allclose(res.corr, res.corr.T, atol=1e-12)
    np.testing.assert_allclose(np.diag(res.corr), 1.0, atol=1e-12)
    # fitted parameters carry the estimates; the residuals are the weighted misfit
    np.testing.assert_allclose(float(res.params.joint.J), res.estimates[0], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(res.params.muscles.F0),
                               np.asarray(off30(TRUE_PARAMS).muscles.F0) * res.estimates[2], rtol=1e-12)
    rec = simplified_fit["rec"]
    np.testing.assert_allclose(res.residuals[0] * 0.02, res.model_rate[0] - rec.angular_rate, atol=1e-12)
    np.testing.assert_allclose(np.mean(res.residuals[0] ** 2), res.loss, rtol=1e-10)
    # outputs: params in save_params format (loads back), report with the table
    paths = save_fit(res, tmp_path, truth=truth)
    back = wj.load_params(paths["params"])
    np.testing.assert_allclose(float(back.joint.J), float(res.params.joint.J), rtol=1e-12)
    text = paths["report"].read_text()
    assert "estimate ± s.e." in text and "`tremor_amplitude`" in text


def test_loss_gradient_matches_finite_differences(simplified_fit):
    prob = simplified_fit["prob"]
    z0 = jnp.asarray(prob.z0)
    loss = jax.jit(prob.loss)
    val, g, _, _ = jax.jit(prob.forward_value_and_grad)(z0)
    g = np.asarray(g)
    np.testing.assert_allclose(float(val), float(loss(z0)), rtol=1e-12)
    h = 1e-5
    fd = np.array([(float(loss(z0.at[i].add(h))) - float(loss(z0.at[i].add(-h)))) / (2 * h)
                   for i in range(z0.shape[0])])
    np.testing.assert_allclose(g, fd, rtol=2e-5, atol=1e-6 * np.max(np.abs(fd)))


# ------------------------------------------------------------------------------------
# machinery on the passive joint (cheap to compile)
# ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def passive_recs():
    p = TRUE_PARAMS
    out = []
    for k, (n, A, f) in enumerate([(81, 0.08, 4.0), (61, 0.05, 6.0)]):
        proto = sinusoid_protocol(duration=0.8, tremor_amplitude=A, tremor_frequency=f, steps=((0.0, 0.0, 0.0),))
        r = synthetic_recording(p, proto, jax.random.PRNGKey(10 + k), variant="no_muscle", noise_std=0.02,
                                bias=0.01 * (k + 1), bias_walk=0.0)
        # same simulated length (one compilation), the second cut to 0.6 s: unequal lengths
        out.append(r.replace(t=r.t[:n], angular_rate=r.angular_rate[:n], stim={k: v[:n] for k, v in r.stim.items()}))
    return out


def test_adam_joint_fit_of_two_recordings(passive_recs):
    """Adam (the default optimiser), two recordings of different length in one batched
    computation, a per-recording bias, a bounded parameter (logit) and 2 batched restarts."""
    p0 = TRUE_PARAMS.replace(J=float(TRUE_PARAMS.joint.J) * 0.7)
    free = ["J", "b_p", "tremor_amplitude@*", "bias@*"]
    res = fit(passive_recs, p0, free=free, drive0=dict(tremor_amplitude=[0.06, 0.06], tremor_frequency=[4.0, 6.0]),
              bounds={"b_p": (0.001, 0.2)}, variant="no_muscle", method="adam", n_steps=400, learning_rate=0.05,
              n_restarts=2, key=jax.random.PRNGKey(1))
    assert res.names == ["J", "b_p", "tremor_amplitude@0", "tremor_amplitude@1", "bias@0", "bias@1"]
    assert res.loss_history.shape[1] == 2 and res.restart_losses.shape == (2,)
    assert res.best_restart == int(np.argmin(res.restart_losses))
    truth = dict(J=float(TRUE_PARAMS.joint.J), b_p=float(TRUE_PARAMS.joint.b_p), **{
        "tremor_amplitude@0": 0.08, "tremor_amplitude@1": 0.05, "bias@0": 0.01, "bias@1": 0.02})
    for i, n in enumerate(res.names):
        assert abs(res.estimates[i] - truth[n]) <= 3 * res.stderr[i] + 1e-3 * abs(truth[n]), (n, res.estimates[i])
    np.testing.assert_allclose(res.drive["tremor_amplitude"], res.estimates[2:4])
    assert len(res.residuals) == 2 and res.residuals[1].shape == (passive_recs[1].n,)
    assert 0.6 < res.sigma2 < 1.6


def test_nan_stops_cleanly_and_keeps_best(passive_recs):
    rec = passive_recs[0]
    p0 = TRUE_PARAMS.replace(J=float(TRUE_PARAMS.joint.J) * 0.7)
    prob = make_problem(rec, p0, free=["J"], drive0=dict(tremor_amplitude=0.08, tremor_frequency=4.0, bias=0.01),
                        variant="no_muscle")
    z_start = float(prob.z0[0])
    orig = prob.res_jac

    def poisoned(z):  # the model "blows up" once J has grown 5 % above its start
        r, J = orig(z)
        bad = z[0] > z_start + 0.05
        return jnp.where(bad, jnp.nan, r), jnp.where(bad, jnp.nan, J)

    prob.res_jac = poisoned
    with pytest.warns(RuntimeWarning, match="NaN"):
        res = fit(rec, p0, free=["J"], variant="no_muscle", method="adam", learning_rate=0.02, n_steps=50,
                  problem=prob)
    assert res.status == "diverged" and "kept the best parameters" in res.message
    assert res.n_steps < 50  # stopped at the NaN
    hist = res.loss_history[:, 0]
    assert np.isnan(hist[-1]) and np.all(np.isfinite(hist[:-1]))
    assert res.loss == pytest.approx(np.nanmin(hist), rel=1e-12)
    assert np.isfinite(res.estimates[0]) and math.log(res.estimates[0]) <= z_start + 0.05
    assert math.log(res.estimates[0]) > z_start  # it made progress before the NaN; progress kept
    # Levenberg-Marquardt: NaN trial steps are rejected; the fit stalls at the best point
    def nan_except_start(z):
        r, J = orig(z)
        bad = jnp.abs(z[0] - z_start) > 1e-9
        return jnp.where(bad, jnp.nan, r), jnp.where(bad, jnp.nan, J)

    prob.res_jac = nan_except_start
    res = fit(rec, p0, free=["J"], variant="no_muscle", method="lm", n_steps=60, problem=prob)
    # (it ends "stalled" when the damping blows up, or "converged" once the damped step is
    # so short that the trial lands back within 1e-9 of the start)
    assert res.status in ("stalled", "converged") and np.isfinite(res.loss)
    assert res.estimates[0] == pytest.approx(math.exp(z_start), rel=1e-8)
    # NaN already at the start: a clear error, not a silent result
    prob.res_jac = lambda z: tuple(jnp.full_like(a, jnp.nan) for a in orig(z))
    with pytest.raises(ValueError, match="NaN/inf at every starting point"):
        fit(rec, p0, free=["J"], variant="no_muscle", method="lm", n_steps=3, problem=prob)


def test_lm_step_bound_and_stopping_rule(passive_recs):
    """Levenberg-Marquardt: no step changes a log coordinate by more than ``max_step``
    (trial points in ``param_history``), and it stops on the Gauss-Newton decrement
    (``gn_step_se`` < ``se_tol`` at the accepted point), near the truth."""
    rec = passive_recs[0]
    p0 = TRUE_PARAMS.replace(J=float(TRUE_PARAMS.joint.J) * 1.6, b_p=float(TRUE_PARAMS.joint.b_p) * 0.5)
    res = fit(rec, p0, free=["J", "b_p", "bias"], drive0=dict(tremor_amplitude=0.08, tremor_frequency=4.0),
              variant="no_muscle", method="lm", n_steps=60, max_step=0.1, n_restarts=1)  # one start's path
    assert res.status == "converged" and "Gauss-Newton step" in res.message, res.message
    traj = np.log(res.param_history[:, 0, :2])
    assert np.max(np.abs(np.diff(traj, axis=0))) <= 0.1 * (1 + 1e-9)
    assert res.n_steps >= 5  # log(1.6) = 0.47 and log(2) = 0.69 need several bounded steps
    assert res.gn_step_se[res.n_steps - 1, 0] < 0.01
    truth = dict(J=float(TRUE_PARAMS.joint.J), b_p=float(TRUE_PARAMS.joint.b_p))
    for i, n in enumerate(res.names[:2]):
        assert abs(res.estimates[i] - truth[n]) <= 3 * res.stderr[i], (n, res.estimates[i], res.stderr[i])


def test_identifiability_warning_names_the_combination(passive_recs):
    """Passive joint at steady state: scaling J, b_p, k_p and the tremor amplitude together
    leaves the motion unchanged (up to the tiny range-limit exponentials), and F0 has no
    effect at all without muscles: both are reported."""
    rec = passive_recs[0]
    free = ["J", "b_p", "k_p", "tremor_amplitude", "F0"]
    with pytest.warns(IdentifiabilityWarning) as rec_w:
        res = fit(rec, TRUE_PARAMS, free=free, drive0=dict(tremor_amplitude=0.08, tremor_frequency=4.0, bias=0.01),
                  variant="no_muscle", method="lm", n_steps=2)
    msgs = " ".join(str(w.message) for w in rec_w)
    assert "F0 has no effect" in msgs
    combo = [u for u in res.unidentifiable if u.startswith("direction")]
    assert combo, res.unidentifiable
    for n in ("J", "b_p", "k_p", "tremor_amplitude"):
        assert f"·{n}" in combo[0], combo[0]
    assert np.isinf(res.stderr[4])  # F0


def test_parse_free_names_and_errors():
    p = wj.default_params()
    spec = parse_free(["F0", "k_rfs[FCR]", "J", "bias@*", "tremor_phase"], p, 2, bounds={"J": (0.001, 0.01)})
    assert [s.name for s in spec] == ["F0", "k_rfs[FCR]", "J", "bias@0", "bias@1", "tremor_phase"]
    assert [s.transform for s in spec] == ["log", "log", "logit", "identity", "identity", "identity"]
    assert spec[0].kind == "scale" and spec[0].start == 1.0
    assert spec[1].index == 0 and spec[1].start == pytest.approx(18.0)
    assert [s.name for s in parse_free("eps0_se[*]", p, 1)] == ["eps0_se[FCR]", "eps0_se[ECRL]", "eps0_se[ECRB]"]
    bad = [
        (["nope"], "unknown parameter 'nope'"),
        (["tau_d"], "cannot be fitted"),
        (["lmt_coef"], "cannot be fitted"),
        (["F0", "F0[FCR]"], "both as a scale and per muscle"),
        (["F0[XYZ]"], "muscle 'XYZ' is not in"),
        (["bias@3"], "only 2 recording"),
        (["J", "J"], "repeated"),
        (["u_gamma[FCR]"], "must be > 0 for its log transform"),
        (["J@1"], "joint parameters take no"),
    ]
    for free, msg in bad:
        with pytest.raises(ValueError, match=msg):
            parse_free(free, p, 2)
    with pytest.raises(ValueError, match="not strictly inside its bounds"):
        parse_free(["J"], p, 1, bounds={"J": (0.004, 0.01)})
    with pytest.raises(ValueError, match="method must be"):
        fit([], p, free=["J"], method="sgd")
    for kw, name in ((dict(max_step=-0.5), "max_step"), (dict(se_tol=0.0), "se_tol"),
                     (dict(learning_rate=float("nan")), "learning_rate")):
        with pytest.raises(ValueError, match=name):
            fit([], p, free=["J"], method="lm", **kw)


# ------------------------------------------------------------------------------------
# slow: full model, Adam on the simplified model, reverse-mode gradient
# ------------------------------------------------------------------------------------
@pytest.mark.slow
def test_full_model_recovery_rate_and_angle():
    """Full model (spindles, reflex, compliant tendon) on the 2 s NPZ recording with
    rate (deg/s in the file) and angle: recovery from 30 % off within 3 s.e. and 10 %.

    This was a documented known failure until the LM step was bounded (``max_step``): the first
    Gauss-Newton step from 30 % off sent b_p from 0.021 to 4e-4 and a later one to
    4e-14, where its log-coordinate column vanishes, and LM settled at loss 9.32 with
    b_p = 0 and the tremor amplitude compensating (README 'Fitting recordings')."""
    rec = load_recording(DATA / "sinusoid_full.npz")
    drive = TRUTH["recordings"]["sinusoid_full.npz"]["drive"]
    res = fit(rec, off30(TRUE_PARAMS), free=FREE, drive0=dict(tremor_amplitude=0.7 * drive["tremor_amplitude"]),
              variant="full", method="lm", n_steps=40, sigma_angle=0.002)
    truth = truth_values("sinusoid_full.npz", rec)
    assert res.status == "converged", res.message
    for i, n in enumerate(res.names):
        assert abs(res.estimates[i] - truth[n]) <= 3 * res.stderr[i], (n, res.estimates[i], res.stderr[i])
        if n != "bias":
            assert abs(res.estimates[i] - truth[n]) <= 0.10 * abs(truth[n]), (n, res.estimates[i])
    assert 0.7 < res.sigma2 < 1.5


@pytest.mark.slow
def test_adam_recovery_simplified(simplified_fit):
    rec = simplified_fit["rec"]
    drive = TRUTH["recordings"]["sinusoid_simplified.csv"]["drive"]
    res = fit(rec, off30(TRUE_PARAMS), free=FREE, drive0=dict(tremor_amplitude=0.7 * drive["tremor_amplitude"]),
              variant="simplified", method="adam", n_steps=400, learning_rate=0.03)
    truth = simplified_fit["truth"]
    for i, n in enumerate(res.names):
        assert abs(res.estimates[i] - truth[n]) <= 3 * res.stderr[i], (n, res.estimates[i], res.stderr[i])


@pytest.mark.slow
def test_reverse_mode_gradient_equals_forward(simplified_fit):
    prob = simplified_fit["prob"]
    z0 = jnp.asarray(prob.z0)
    _, g_fwd, _, _ = jax.jit(prob.forward_value_and_grad)(z0)
    g_rev = jax.jit(jax.grad(prob.loss))(z0)
    np.testing.assert_allclose(np.asarray(g_rev), np.asarray(g_fwd), rtol=1e-8, atol=1e-12)


def test_cli_fit_writes_outputs(tmp_path, capsys):
    """``wristjax fit`` end to end (passive joint, 3 LM steps: plumbing, not accuracy)."""
    from wristjax.cli import main

    truth = tmp_path / "truth.json"
    truth.write_text(json.dumps({"J": 0.0035}))
    rc = main(["fit", str(DATA / "sinusoid_simplified.csv"), "--free", "J,tremor_amplitude", "--variant",
               "no_muscle", "--method", "lm", "--n-steps", "3", "--params", str(DATA / "true_params.toml"),
               "--truth", str(truth), "--out", str(tmp_path / "out")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "/3  best loss" in out and "final loss" in out
    for f in ("params.toml", "report.md", "fit.json", "residuals.npz", "fit_rate.png", "loss_history.png"):
        assert (tmp_path / "out" / f).stat().st_size > 0, f
    rep = json.loads((tmp_path / "out" / "fit.json").read_text())
    assert rep["names"] == ["J", "tremor_amplitude"] and len(rep["stderr"]) == 2
    assert "| `J` |" in (tmp_path / "out" / "report.md").read_text()
    wj.load_params(tmp_path / "out" / "params.toml")
    j_line = next(ln for ln in (tmp_path / "out" / "params.toml").read_text().splitlines() if ln.startswith("J ="))
    assert j_line.endswith("FITTED") and "EXACT" not in j_line  # a fitted J keeps no "EXACT" label (issue 16)
    assert (tmp_path / "out" / "provenance.json").exists() and (tmp_path / "out" / "params_used.toml").exists()
    assert main(["fit", str(DATA / "sinusoid_simplified.csv"), "--free", "tau_d", "--out", str(tmp_path)]) == 2
