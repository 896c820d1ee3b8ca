"""Equilibrium and stiffness (issue 3): statuses, residuals, implicit vs FD, SciPy reference, robustness."""

import jax

jax.config.update("jax_enable_x64", True)

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.statics import AT_EXTENSION_LIMIT, AT_FLEXION_LIMIT, CONVERGED, FAILED  # noqa: E402
from wristjax.physics.geometry import moment_arm_slope  # noqa: E402
from wristjax.model import channel_to_muscles, net_moment_static  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import reference_numpy as ref  # noqa: E402

P = wj.default_params()
N_MAP = 5  # levels 0, .25, .5, .75, 1: the four corners and low activation

# The 21² map of any parameter set through the table path and the reference scan path: one compiled
# program each, shared by this file's random-parameter test and tests/test_map_tables.py (the run's
# compilation cache serves the second worker when the files run on different ones)
MAP21 = jax.jit(lambda p: wj.equilibrium_map(p, 21))
MAP21_SCAN = jax.jit(lambda p: wj.equilibrium_map(p, 21, method="scan"))


@pytest.fixture(scope="module")
def emap():
    return wj.equilibrium_map(P, N_MAP)


_net = jax.jit(jax.vmap(lambda th, ef, ee: net_moment_static(P, th, channel_to_muscles(P, jnp.stack([ef, ee])),
                                                                   jnp.zeros(3))))


def _indep_net(theta, ef, ee):
    return np.asarray(_net(jnp.ravel(theta), jnp.ravel(ef), jnp.ravel(ee))).reshape(np.shape(theta))


def test_map_statuses_and_residuals(emap):
    st = np.asarray(emap.status)
    assert st.shape == (N_MAP, N_MAP)
    assert not np.any(st == FAILED), emap.status_counts()
    for c in [(0, 0), (0, -1), (-1, 0), (-1, -1)]:  # corners
        assert st[c] in (CONVERGED, AT_FLEXION_LIMIT, AT_EXTENSION_LIMIT)
    conv = st == CONVERGED
    assert conv.sum() >= N_MAP  # the diagonal region has equilibria
    # residual re-checked independently of the solver, and the flag agrees with it
    net = _indep_net(emap.theta, emap.e_af, emap.e_ae)
    assert np.all(np.abs(net[conv]) < 1e-8)
    np.testing.assert_allclose(np.abs(net[conv]), np.asarray(emap.residual)[conv], atol=1e-10)
    assert np.all(np.asarray(emap.stable)[conv]) and np.all(np.asarray(emap.k_total)[conv] > 0)
    # at a limit the net moment there still pushes against it: no equilibrium in range
    th = np.asarray(emap.theta)
    assert np.all(net[st == AT_EXTENSION_LIMIT] < 0) and np.all(th[st == AT_EXTENSION_LIMIT] == -1.22)
    assert np.all(net[st == AT_FLEXION_LIMIT] > 0)
    for k in ("theta", "k_c", "k_total", "l_m", "F", "a", "eps_if"):
        assert np.all(np.isfinite(np.asarray(getattr(emap, k))))


def test_generic_solve_matches_map(emap):
    r = wj.solve_equilibrium(P, emap.e_af, emap.e_ae)
    np.testing.assert_array_equal(np.asarray(r.status), np.asarray(emap.status))
    np.testing.assert_allclose(np.asarray(r.theta), np.asarray(emap.theta), atol=1e-11)
    np.testing.assert_allclose(np.asarray(r.k_c), np.asarray(emap.k_c), atol=1e-9)
    assert r.l_m.shape == (N_MAP, N_MAP, 3)


def test_against_scipy_reference(emap):
    """Independent NumPy/SciPy implementation (brentq, point by point) on a subset of the grid."""
    Pn = ref.numpy_params(P)
    rng = np.random.default_rng(3)
    idx = [(0, 0), (N_MAP - 1, N_MAP - 1)] + [tuple(rng.integers(0, N_MAP, 2)) for _ in range(3)]
    names = {CONVERGED: "converged", AT_FLEXION_LIMIT: "at_flexion_limit", AT_EXTENSION_LIMIT: "at_extension_limit"}
    for i, k in idx:
        ef, ee = float(emap.e_af[i, k]), float(emap.e_ae[i, k])
        th, status = ref.equilibrium_np(ef, ee, Pn)
        assert status == names[int(emap.status[i, k])], (ef, ee)
        assert abs(th - float(emap.theta[i, k])) < 1e-8, (ef, ee, th, float(emap.theta[i, k]))
        if status == "converged":
            kf = ref.stiffness_fd_np(th, ef, ee, Pn)
            assert abs(kf["k_c"] - float(emap.k_c[i, k])) < 1e-6 * (1 + abs(kf["k_c"]))
            assert abs(kf["k_total"] - float(emap.k_total[i, k])) < 1e-6 * (1 + abs(kf["k_total"]))


def test_implicit_vs_finite_difference_and_naive(emap):
    th, ef, ee = emap.theta, emap.e_af, emap.e_ae
    ki = wj.stiffness(P, th, ef, ee, method="implicit")
    kf = wj.stiffness(P, th, ef, ee, method="fd", fd_step=1e-4)
    # at the range ends (points resting at a limit) L_MT is only C¹ (its linear continuation starts
    # there, MODEL.md §5): a central difference straddles that kink, the implicit rule takes the inside
    inside = np.abs(np.asarray(th)) < 1.22 - 2e-4
    assert inside.sum() > 0.5 * inside.size
    for k in ("k_mtf", "k_mte", "k_c", "k_total"):
        err = np.max(np.abs(np.asarray(ki[k]) - np.asarray(kf[k]))[inside])
        assert err < 1e-6, (k, err)  # measured ~1e-8 N·m/rad: the O(h²) error of the central difference
    np.testing.assert_allclose(np.asarray(ki["k_c"]), np.asarray(emap.k_c), atol=1e-10)
    # k_c = Σ k_mt r² - Σ F dr/dθ exactly; the geometric term is not negligible
    np.testing.assert_allclose(np.asarray(ki["k_c"]), np.asarray(ki["k_naive"] + ki["k_geom"]), atol=1e-9)
    conv = np.asarray(emap.converged)
    rel = np.abs(np.asarray(ki["k_geom"]))[conv] / np.abs(np.asarray(ki["k_c"]))[conv]
    assert rel.max() > 0.1, rel
    # k_geom from the geometry module directly
    F = np.asarray(emap.F)
    drdth = np.stack([np.asarray(moment_arm_slope(jnp.asarray(th), P.muscles.lmt_coef[m])) for m in range(3)], -1)
    np.testing.assert_allclose(np.asarray(ki["k_geom"]), -(F * drdth).sum(-1), atol=1e-9)


@pytest.mark.slow  # one extra compilation of the reverse-mode program (~30 s quiet, minutes when loaded)
def test_theta_gradient_matches_finite_differences():
    """dθ*/dp by the implicit function theorem vs central differences (p: FCR F0 scale, k_p)."""

    def theta_of(s, kp):
        p = P.replace(F0=P.muscles.F0 * jnp.array([s, 1.0, 1.0]), k_p=kp)
        r = wj.solve_equilibrium(p, jnp.array([0.5]), jnp.array([0.25]))
        return r.theta[0]

    g = jax.grad(theta_of, argnums=(0, 1))(1.0, 0.3)
    h = 1e-5
    fd0 = (theta_of(1.0 + h, 0.3) - theta_of(1.0 - h, 0.3)) / (2 * h)
    fd1 = (theta_of(1.0, 0.3 + h) - theta_of(1.0, 0.3 - h)) / (2 * h)
    assert abs(float(g[0]) - float(fd0)) < 1e-6 * (1 + abs(float(fd0)))
    assert abs(float(g[1]) - float(fd1)) < 1e-6 * (1 + abs(float(fd1)))
    assert abs(float(g[0])) > 1e-3  # a real dependence


def _random_params(rng):
    """A parameter set drawn within the dossier / MODEL.md ranges (uniform, seeded)."""
    M = 3
    u = lambda lo, hi, size=None: rng.uniform(lo, hi, size)  # noqa: E731
    return P.replace(F0=P.muscles.F0 * u(0.6, 1.4, M), l_ts=P.muscles.l_ts * u(0.97, 1.03, M),
                     l0=P.muscles.l0 * u(0.9, 1.1, M), eps0_se=u(0.025, 0.05), l_sh=u(0.35, 0.55),
                     l_shft=u(0.0, 0.25), pe_sh=u(4.0, 6.0), k_rfs=u(0.0, 30.0), phi_if=u(0.15, 0.25),
                     k_p=u(0.1, 0.6), k_pg_f=u(2e-7, 1e-6), k_pg_e=u(5e-7, 2e-6),
                     pronation=rng.choice([0.0, np.pi / 2, np.pi]))


def test_random_parameters_no_silent_failures():  # ~14 s quiet
    """Seeded random parameter sets: no NaN, and every 'converged' flag verified independently."""
    rng = np.random.default_rng(20260)
    f = MAP21
    netf = jax.jit(jax.vmap(lambda p, th, ef, ee: net_moment_static(
        p, th, channel_to_muscles(p, jnp.stack([ef, ee])), jnp.zeros(3)), in_axes=(None, 0, 0, 0)))
    n_conv = 0
    for _ in range(4):
        p = _random_params(rng)
        r = f(p)
        st = np.asarray(r.status).ravel()
        th = np.asarray(r.theta).ravel()
        assert np.all(np.isfinite(th[st != FAILED]))
        assert np.all(np.isfinite(np.asarray(r.k_c)).ravel()[st != FAILED])
        net = np.asarray(netf(p, jnp.asarray(th), jnp.ravel(r.e_af), jnp.ravel(r.e_ae)))
        conv = st == CONVERGED
        n_conv += conv.sum()
        assert np.all(np.abs(net[conv]) < 1e-8)
        # stability of a converged root checked by an independent finite difference
        dn = (np.asarray(netf(p, jnp.asarray(th + 1e-5), jnp.ravel(r.e_af), jnp.ravel(r.e_ae)))
              - np.asarray(netf(p, jnp.asarray(th - 1e-5), jnp.ravel(r.e_af), jnp.ravel(r.e_ae)))) / 2e-5
        assert np.all(dn[conv] < 0)
        lim = (st == AT_FLEXION_LIMIT) | (st == AT_EXTENSION_LIMIT)
        assert np.all(np.sign(net[lim]) == np.where(st[lim] == AT_FLEXION_LIMIT, 1, -1))
    assert n_conv > 0


def test_float32_map_uses_a_dtype_aware_tolerance(emap):
    """float32 maps: same statuses as float64 (default tol = sqrt(eps) N·m), θ* within 1e-4 rad."""
    m64 = emap
    m32 = wj.equilibrium_map(wj.default_params(dtype=jnp.float32), N_MAP)
    assert m32.theta.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(m32.status), np.asarray(m64.status))
    assert np.asarray(m32.converged).sum() >= 5
    assert np.max(np.abs(np.asarray(m32.theta, np.float64) - np.asarray(m64.theta))) < 1e-4
    conv = np.asarray(m64.converged)
    assert np.max(np.asarray(m32.residual)[conv]) <= wj.default_tol(jnp.float32)
    assert wj.default_tol(jnp.float64) == pytest.approx(1.49e-8, rel=1e-2)


def test_bad_inputs_raise_naming_argument():
    with pytest.raises(ValueError, match="e_af"):
        wj.solve_equilibrium(P, 1.5, 0.2)
    with pytest.raises(ValueError, match="e_ae"):
        wj.solve_equilibrium(P, 0.2, np.nan)
    with pytest.raises(ValueError, match="variant"):
        wj.solve_equilibrium(P, 0.2, 0.2, variant="reduced")
    with pytest.raises(ValueError, match="stiffness_method"):
        wj.solve_equilibrium(P, 0.2, 0.2, stiffness_method="spline")
    with pytest.raises(ValueError, match="u_h"):
        wj.solve_equilibrium(P, 0.2, 0.2, u_h=[0.1, 0.2])
    with pytest.raises(ValueError, match="n must"):
        wj.equilibrium_map(P, 1)
