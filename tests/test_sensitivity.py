"""Tests of wristjax.sensitivity: parameter handles, local (autodiff vs finite differences),
Sobol estimators against analytic indices, identifiability bookkeeping.

Default tests use the simplified model (rigid tendon: no nested solves, cheap to
compile) for the autodiff-vs-FD checks of the machinery; the same checks on the full
model (nested tendon/spindle solves, second derivatives for dk_c/dp), the attenuation
and the Fisher-information pipeline are marked slow (each compiles for minutes on 2 cores).
"""

from __future__ import annotations

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax import sensitivity as ws  # noqa: E402


@pytest.fixture(scope="module")
def params():
    return wj.default_params()


@pytest.fixture(scope="module")
def spec3(params):
    return ws.parameter_spec(params, ["F0", "l_ts", "k_p"], per_muscle=True)


# ------------------------------------------------------------------------------ handles
def test_parameter_spec_labels_and_exclusions(params):
    full = ws.parameter_spec(params)
    assert "F0[FCR]" in full.labels and "lmt_coef[ECRB,5]" in full.labels and "k_p" in full.labels
    assert not any(lab.startswith(("tau_d", "theta_min", "theta_max")) for lab in full.labels)
    shared = ws.parameter_spec(params, per_muscle=False, geometry=False)
    assert "F0" in shared.labels and not any("lmt_coef" in lab for lab in shared.labels)
    with pytest.raises(ValueError, match="tau_d"):
        ws.parameter_spec(params, ["tau_d"])
    with pytest.raises(ValueError, match="unknown"):
        ws.parameter_spec(params, ["nope"])


def test_scale_params_scales_exactly_one_entry(params, spec3):
    z = np.zeros(len(spec3))
    same = ws.scale_params(params, spec3, z)
    for a, b in zip(jax.tree.leaves(same), jax.tree.leaves(params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    i = spec3.index("l_ts[ECRL]")
    z[i] = np.log(1.1)
    q = ws.scale_params(params, spec3, z)
    np.testing.assert_allclose(np.asarray(q.muscles.l_ts), np.asarray(params.muscles.l_ts) * [1, 1.1, 1])
    np.testing.assert_array_equal(np.asarray(q.muscles.F0), np.asarray(params.muscles.F0))
    g = ws.parameter_spec(params, ["lmt_coef", "F0"], per_muscle=False)
    z = np.zeros(len(g))
    z[g.index("lmt_coef[1]")] = np.log(2.0)
    z[g.index("F0")] = np.log(0.5)
    q = ws.scale_params(params, g, z)
    np.testing.assert_allclose(np.asarray(q.muscles.lmt_coef)[:, 1], 2 * np.asarray(params.muscles.lmt_coef)[:, 1])
    np.testing.assert_allclose(np.asarray(q.muscles.lmt_coef)[:, 0], np.asarray(params.muscles.lmt_coef)[:, 0])
    np.testing.assert_allclose(np.asarray(q.muscles.F0), 0.5 * np.asarray(params.muscles.F0))
    with pytest.raises(ValueError, match="z"):
        ws.scale_params(params, spec3, np.zeros(2))
    np.testing.assert_allclose(ws.nominal_values(params, g)[g.index("F0")], np.mean(np.asarray(params.muscles.F0)))


# ------------------------------------------------------------------------------ local
def _fd_static(params, spec, points, h=1e-5):
    f = jax.jit(jax.vmap(lambda z, c: ws.static_quantities(ws.scale_params(params, spec, z), c, None, 0.0,
                                                           "simplified")[0], in_axes=(None, 0)))
    cols = []
    for i in range(len(spec)):
        e = np.zeros(len(spec))
        e[i] = h
        cols.append((np.asarray(f(jnp.asarray(e), points)) - np.asarray(f(jnp.asarray(-e), points))) / (2 * h))
    return np.stack(cols, -1)


@pytest.fixture(scope="module")
def local_simpl(params, spec3):
    pts = np.array([[0.2, 0.15], [0.4, 0.3], [0.1, 0.1]])
    return ws.local_sensitivity(params, pts, spec=spec3, variant="simplified")


def test_local_sensitivity_matches_finite_differences(params, spec3, local_simpl):
    r = local_simpl
    assert r.S.shape == (3, 3, len(spec3)) and np.all(r.status == 0)
    fd = _fd_static(params, spec3, jnp.asarray(r.points))
    np.testing.assert_allclose(r.dy_dlogp, fd, rtol=2e-5, atol=1e-7)
    # normalised = semi-normalised / y
    np.testing.assert_allclose(r.S[:, 1], r.dy_dlogp[:, 1] / r.values[:, 1:2], rtol=1e-12)
    # k_joint - k_c = dM_p/dθ - dM_g/dθ, so k_p ∂/∂k_p of the difference is k_p itself plus the
    # curvature of the passive and gravity terms times the shift of θ* (a physics identity)
    from wristjax.physics.joint import gravity_moment, passive_moment

    i = spec3.index("k_p")
    d = r.dy_dlogp[:, 2, i] - r.dy_dlogp[:, 1, i]
    curv = jax.vmap(jax.grad(jax.grad(lambda th: passive_moment(th, 0.0, params.joint)
                                      - gravity_moment(th, params.joint))))(jnp.asarray(r.values[:, 0]))
    np.testing.assert_allclose(d, float(params.joint.k_p) + np.asarray(curv) * r.dy_dlogp[:, 0, i], rtol=1e-6)


@pytest.mark.slow  # a second compiled program (~15 s); the default run checks reverse mode against FD
def test_forward_and_reverse_modes_agree(params, spec3, local_simpl):
    fwd = ws.local_sensitivity(params, local_simpl.points, spec=spec3, variant="simplified", mode="fwd")
    np.testing.assert_allclose(fwd.dy_dlogp, local_simpl.dy_dlogp, rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="mode"):
        ws.local_sensitivity(params, local_simpl.points, spec=spec3, variant="simplified", mode="sideways")


def test_ranked_table_and_heatmap(local_simpl):
    rows = ws.ranked_table(local_simpl, "k_c", top=4)
    rms = [r["rms"] for r in rows]
    assert rms == sorted(rms, reverse=True) and len(rows) == 4
    X = local_simpl.S[:, 1, local_simpl.labels.index(rows[0]["parameter"])]
    assert np.isclose(rows[0]["rms"], np.sqrt(np.mean(X ** 2)))
    assert "| 1 |" in ws.ranked_table_markdown(rows)
    import matplotlib

    matplotlib.use("Agg")
    fig = ws.plot_sensitivity_heatmap(local_simpl, "k_c", top=3)
    assert fig.axes
    with pytest.raises(ValueError, match="quantity"):
        ws.ranked_table(local_simpl, "nope")


def test_zero_torque_sensitivity_matches_fd(params, spec3):
    u = [0.3, 0.7]
    r = ws.zero_torque_sensitivity(params, u, spec=spec3, variant="simplified")
    assert np.all(r.status == 0)
    base = ws.zero_torque_stiffness(params, u, variant="simplified")
    np.testing.assert_allclose(r.values[:, 1], base["k_c"], rtol=1e-10)
    # on C0 the net moment at theta = 0 vanishes
    from wristjax.model import channel_to_muscles, net_moment_static

    for ef, ee in r.points:
        e_a = channel_to_muscles(params, jnp.asarray([ef, ee]))
        assert abs(float(net_moment_static(params, 0.0, e_a, jnp.zeros(3), 0.0, "simplified"))) < 1e-8
    # FD: hold e_af, re-solve e_ae on perturbed parameters
    f = jax.jit(jax.vmap(lambda z, e: ws.c0_values(ws.scale_params(params, spec3, z), e, jnp.zeros(3),
                                                    "simplified")[0], in_axes=(None, 0)))
    e_af = jnp.asarray(r.points[:, 0])
    h = 1e-5
    for i in range(len(spec3)):
        dz = np.zeros(len(spec3))
        dz[i] = h
        fd = (np.asarray(f(jnp.asarray(dz), e_af)) - np.asarray(f(jnp.asarray(-dz), e_af))) / (2 * h)
        np.testing.assert_allclose(r.dy_dlogp[:, :, i], fd, rtol=2e-5, atol=1e-7)


def test_bad_inputs_name_the_argument(params, spec3):
    with pytest.raises(ValueError, match="coactivations"):
        ws.local_sensitivity(params, [0.2, 0.2], spec=spec3)
    with pytest.raises(ValueError, match="coactivations"):
        ws.local_sensitivity(params, [[0.2, 1.2]], spec=spec3)
    with pytest.raises(ValueError, match="u_c0"):
        ws.zero_torque_points(params, [1.5])
    with pytest.raises(ValueError, match="variant"):
        ws.local_sensitivity(params, [[0.2, 0.2]], spec=spec3, variant="reduced")


# ------------------------------------------------------------------------------ global
def _ishigami(x, a=7.0, b=0.1):
    x = -np.pi + 2 * np.pi * x
    return jnp.sin(x[:, 0]) + a * jnp.sin(x[:, 1]) ** 2 + b * x[:, 2] ** 4 * jnp.sin(x[:, 0])


def test_saltelli_sample_structure():
    X = np.asarray(ws.saltelli_sample(jax.random.PRNGKey(0), 5, 3))
    A, B, AB = X[:5], X[5:10], X[10:].reshape(3, 5, 3)
    for i in range(3):
        np.testing.assert_array_equal(AB[i][:, i], B[:, i])
        np.testing.assert_array_equal(np.delete(AB[i], i, 1), np.delete(A, i, 1))
    with pytest.raises(ValueError):
        ws.saltelli_sample(jax.random.PRNGKey(0), 1, 3)


def test_sobol_sequence_matches_scipy_and_scrambling_keeps_the_net():
    from scipy.stats import qmc

    from wristjax.sensitivity.qmc import sobol_points

    for d in (1, 3, 24, 64):  # unscrambled: SciPy's Sobol (same Joe-Kuo numbers, Gray-code order)
        np.testing.assert_array_equal(sobol_points(256, d), qmc.Sobol(d, scramble=False).random(256))
    X = sobol_points(1024, 8, seed=5)
    assert np.all((X > 0) & (X < 1))
    for j in range(8):  # a (0, 10, 1)-net in each dimension: one point in each interval of width 1/1024
        assert np.bincount((X[:, j] * 1024).astype(int), minlength=1024).max() == 1
    assert not np.array_equal(X, sobol_points(1024, 8, seed=6))
    # the Saltelli design from it: pairs of A and B columns are 2-D nets too (16 x 16 cells, 4 points each)
    S = np.asarray(ws.saltelli_sample(jax.random.PRNGKey(2), 1024, 3))
    H = np.histogram2d(S[:1024, 0], S[1024:2048, 0], bins=16, range=[[0, 1], [0, 1]])[0]
    assert H.min() == H.max() == 4


def test_sobol_indices_ishigami_and_linear():
    n, k = 8192, 3
    X = ws.saltelli_sample(jax.random.PRNGKey(3), n, k)
    Y = _ishigami(X)
    res = ws.sobol_indices(Y, n, k, n_boot=100, names=("x1", "x2", "x3"))
    # analytic indices of the Ishigami function (a = 7, b = 0.1)
    S1 = np.array([0.3139, 0.4424, 0.0])
    ST = np.array([0.5576, 0.4424, 0.2437])
    np.testing.assert_allclose(res.S1[0], S1, atol=0.05)
    np.testing.assert_allclose(res.ST[0], ST, atol=0.05)
    assert np.all(res.S1_ci[0, :, 0] <= res.S1_ci[0, :, 1])
    assert res.ranking(0)[0]["parameter"] == "x1"
    # linear additive model: S1 = ST = c_i^2 / sum c^2 (uniform inputs have equal variance)
    c = np.array([1.0, 2.0, 0.5])
    Yl = np.asarray(X) @ c
    res = ws.sobol_indices(np.stack([Yl, 2 * Yl], 1), n, k, n_boot=20)
    np.testing.assert_allclose(res.S1[0], c ** 2 / np.sum(c ** 2), atol=0.02)
    np.testing.assert_allclose(res.ST[0], c ** 2 / np.sum(c ** 2), atol=0.02)
    np.testing.assert_allclose(res.S1[0], res.S1[1], atol=1e-12)
    # an output with a large mean against its spread (like k_c): the centred estimator is shift-invariant
    res0 = ws.sobol_indices(np.asarray(Y)[:, None], n, k, n_boot=10)
    res_shift = ws.sobol_indices(np.asarray(Y)[:, None] + 1e3, n, k, n_boot=10)
    np.testing.assert_allclose(res_shift.S1, res0.S1, atol=1e-9)
    np.testing.assert_allclose(res_shift.ST, res0.ST, atol=1e-9)
    with pytest.raises(ValueError, match="rows"):
        ws.sobol_indices(Y[:-1], n, k)


def test_sobol_drops_nonfinite_rows_per_output():
    n, k = 200, 2
    X = np.asarray(ws.saltelli_sample(jax.random.PRNGKey(0), n, k))
    Y = X[:, 0] + 0.1 * X[:, 1]
    Y2 = np.stack([Y, Y.copy()], 1)
    Y2[3, 1] = np.nan  # a failed evaluation of output 1 in A
    Y2[2 * n + 5, 1] = np.inf  # and one in A_B^(1): base row 5
    res = ws.sobol_indices(Y2, n, k, n_boot=10)
    np.testing.assert_array_equal(res.n_dropped, [0, 2])
    assert np.all(np.isfinite(res.S1)) and np.all(np.isfinite(res.ST))
    # output 0 keeps every row: the same indices as estimated alone
    alone = ws.sobol_indices(Y, n, k, n_boot=10)
    np.testing.assert_allclose(res.S1[0], alone.S1[0], rtol=1e-12)
    np.testing.assert_allclose(res.ST[0], alone.ST[0], rtol=1e-12)


def test_global_ranges_table_is_consistent(params):
    from wristjax.params import JOINT_FIELDS, MUSCLE_FIELDS

    for name, lo, hi, kind, unit, src in ws.GLOBAL_RANGES:
        assert name in MUSCLE_FIELDS + JOINT_FIELDS and lo < hi and kind in ("value", "scale") and src
        if kind == "value":  # the default lies inside its range
            v = np.asarray(getattr(params.muscles, name) if name in MUSCLE_FIELDS else getattr(params.joint, name))
            assert np.all((v >= lo) & (v <= hi)), name
    q = ws.params_from_unit(params, ("l_sh", "F0"), jnp.asarray([0.0, 1.0]))
    np.testing.assert_allclose(np.asarray(q.muscles.l_sh), 0.35)
    np.testing.assert_allclose(np.asarray(q.muscles.F0), 1.3 * np.asarray(params.muscles.F0))


@pytest.mark.slow  # ~20 s of compilation; notebook 05 (quick mode) also runs this pipeline by default
def test_global_sensitivity_simplified_small(params):
    res = ws.global_sensitivity(params, names=("F0", "l_ts", "l_sh"), n_base=16, n_boot=20, u_c0=(0.5,),
                                variant="simplified")
    assert res.S1.shape == (3, 3) and res.n_eval == 16 * 5
    assert np.all(np.isfinite(res.ST[1])) and res.outputs[1] == "k_c mean"
    # k_c(u) with one point equals its mean
    np.testing.assert_allclose(res.ST[0], res.ST[1])


# ------------------------------------------------------------------------------ identifiability
def test_fisher_bookkeeping():
    F = np.diag([1e4, 1.0, 0.0])
    C = np.linalg.inv(F + np.eye(3))
    r = ws.FisherResult("x", ("a", "b", "c"), F, np.array([1e4, 1.0, 0.0]), np.eye(3), np.sqrt(np.diag(C)), 1, 10,
                        0.02, 1.0)
    s = r.subset_score(["a", "c"])
    np.testing.assert_allclose(s["rel_std"]["a"], 1 / np.sqrt(1e4 + 1))
    np.testing.assert_allclose(s["rel_std"]["c"], 1.0)
    np.testing.assert_allclose(s["log_det"], np.log(1 / (1e4 + 1)))
    better = ws.FisherResult("y", ("a", "b", "c"), F + np.diag([0, 0, 100.0]), None, None,
                             np.sqrt(np.diag(np.linalg.inv(F + np.diag([1, 1, 101.0])))), 2, 10, 0.02, 1.0)
    rank = ws.compare_protocols([r, better], impedance=("a", "c"))
    assert rank[0]["protocol"] == "y"


# ------------------------------------------------------------------------------ slow: full model
@pytest.mark.slow
def test_full_model_kc_sensitivity_matches_fd_and_equilibrium(params):
    spec = ws.parameter_spec(params, ["l_ts", "eps0_se", "F0"], per_muscle=False)
    u = [0.5]
    r = ws.zero_torque_sensitivity(params, u, spec=spec)
    base = ws.zero_torque_stiffness(params, u)
    from wristjax import statics as weq

    k = weq.stiffness(params, 0.0, base["e_af"], base["e_ae"])["k_c"]
    np.testing.assert_allclose(base["k_c"], np.asarray(k), rtol=1e-6)
    h = 1e-4
    for i in range(len(spec)):
        dz = np.zeros(len(spec))
        dz[i] = h
        # hold the point's e_af (as zero_torque_sensitivity does) and re-solve e_ae
        f = jax.jit(lambda z: ws.c0_values(ws.scale_params(params, spec, z), jnp.asarray(base["e_af"][0]),
                                           jnp.zeros(3), "full")[0])
        fd = (np.asarray(f(jnp.asarray(dz))) - np.asarray(f(jnp.asarray(-dz)))) / (2 * h)
        np.testing.assert_allclose(r.dy_dlogp[0, :, i], fd, rtol=1e-3, atol=1e-6)


@pytest.mark.slow
def test_fisher_information_window_ad_matches_fd(params):
    pr = ws.tremor_protocols(params)[:2]
    pr = [ws.FisherProtocol(p.name, p.start[:1], p.end[:1]) for p in pr]
    fields = ("F0", "J", "b_p")
    res = ws.fisher_information(params, pr, fields=fields, window=0.2)
    assert len(res) == 2 and res[0].F.shape == (3, 3)
    assert np.all(np.linalg.eigvalsh(res[0].F) > -1e-6 * np.abs(res[0].F).max())
    # AD trajectory sensitivities over one short window agree with central differences
    spec = ws.parameter_spec(params, list(fields), per_muscle=False)
    dtype = jnp.float64
    args = (jnp.asarray(pr[1].start, dtype), jnp.asarray(pr[1].end, dtype), jnp.asarray(0.1, dtype),
            jnp.asarray(0.2, dtype), jnp.asarray(5.0, dtype), spec, 0.2, 2e-4, 25, 143, "fwd")
    om, J = ws.rate_jacobian(params, *args)
    h = 1e-5
    for i in range(3):
        dz = np.zeros(3)
        dz[i] = h
        op, _ = ws.rate_jacobian(ws.scale_params(params, spec, dz), *args)
        omn, _ = ws.rate_jacobian(ws.scale_params(params, spec, -dz), *args)
        fd = (np.asarray(op) - np.asarray(omn)) / (2 * h)
        np.testing.assert_allclose(np.asarray(J)[..., i], fd, rtol=1e-3, atol=1e-4 * np.abs(fd).max())
