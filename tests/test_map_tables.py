"""The separable table map (issue 15 item 3) against the reference scan path, and its pieces."""

import jax

jax.config.update("jax_enable_x64", True)

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.statics.release import hermite, refine_grid, release_bracket, release_table_root, scan_grid  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_equilibrium import MAP21, MAP21_SCAN, _random_params  # noqa: E402

P = wj.default_params()
_FIELDS = ("theta", "k_c", "k_total", "k_mtf", "k_mte", "M_mtf", "M_mte", "l_m", "F", "u_rf")


def _assert_same(a, b, atol=1e-10):
    np.testing.assert_array_equal(np.asarray(a.status), np.asarray(b.status))
    np.testing.assert_array_equal(np.asarray(a.multiple), np.asarray(b.multiple))
    for f in _FIELDS:
        x, y = np.asarray(getattr(a, f)), np.asarray(getattr(b, f))
        scale = 1.0 if f != "F" else 100.0  # forces in N (up to ~1e3)
        assert np.max(np.abs(x - y)) <= atol * scale, (f, np.max(np.abs(x - y)))


def test_refine_grid_keeps_the_scan_nodes_bit_for_bit():
    g = scan_grid(P, 24)
    for m in (1, 2, 3):
        f = refine_grid(g, m)
        assert f.shape == (48 * m + 1,)
        np.testing.assert_array_equal(np.asarray(f[::m]), np.asarray(g))
        assert np.all(np.diff(np.asarray(f)) > 0)


def test_table_root_of_an_analytic_moment():
    """Known roots: bracket flags as release_bracket, root to the Hermite accuracy, limits."""
    g = scan_grid(P, 24)
    fine = refine_grid(g, 2)
    for r0 in (0.3141, -0.42, 0.05):
        f = lambda th: jnp.sin(2.0 * (r0 - th)) * (1.0 + th ** 2)  # noqa: E731  stable root at r0
        mf, dmf = jax.jvp(jax.vmap(f), (fine,), (jnp.ones_like(fine),))
        sol = release_table_root(fine, mf, dmf, 24, 2, (P.joint.theta_min, P.joint.theta_max))
        flex, cross, *_ = release_bracket(mf[::2], g, 24)
        assert bool(sol["flex"]) == bool(flex) == (r0 > 0) and not bool(sol["at_limit"]) and bool(cross)
        assert abs(float(sol["x"]) - r0) < 1e-6  # cubic Hermite on sub-cells of ~0.025 rad
        assert float(sol["lo"]) <= r0 <= float(sol["hi"])
    f = lambda th: 1.0 + 0.0 * th  # noqa: E731  pushes into flexion everywhere: rests at the limit
    mf, dmf = jax.jvp(jax.vmap(f), (fine,), (jnp.ones_like(fine),))
    sol = release_table_root(fine, mf, dmf, 24, 2, (P.joint.theta_min, P.joint.theta_max))
    assert bool(sol["at_limit"]) and float(sol["x"]) == float(P.joint.theta_max)
    x = jnp.linspace(0.1, 0.2, 7)
    v, d = hermite(x, 0.1, 0.2, 1.0, 3.0, 20.0, 20.0)  # a line of slope 20 is reproduced
    np.testing.assert_allclose(np.asarray(v), 1.0 + 20.0 * (np.asarray(x) - 0.1), atol=1e-12)
    np.testing.assert_allclose(np.asarray(d), 20.0, atol=1e-10)


def test_tables_equal_the_scan_path_on_a_map():
    """Same statuses and the same numbers (<= 1e-10) as the reference scan path, 21² default map."""
    a, b = MAP21_SCAN(P), MAP21(P)  # one compiled program per path (test_equilibrium)
    assert a.status_counts()["converged"] > 100
    _assert_same(a, b)


@pytest.mark.slow  # two compilations of the 101² map (~1-2 min loaded)
def test_tables_equal_the_scan_path_on_the_default_map():
    _assert_same(wj.equilibrium_map(P, 101, method="scan"), wj.equilibrium_map(P, 101))


def test_tables_equal_the_scan_path_on_random_parameters():
    rng = np.random.default_rng(15)
    for _ in range(4):
        p = _random_params(rng)
        _assert_same(MAP21_SCAN(p), MAP21(p))


@pytest.mark.slow  # compiles the float32 scan path too (~14 s); the default float32 map is checked against
# float64 in tests/test_equilibrium.py::test_float32_map_uses_a_dtype_aware_tolerance
def test_float32_tables_equal_float32_scan_statuses():
    p32 = wj.default_params(dtype=jnp.float32)
    a, b = wj.equilibrium_map(p32, 11, method="scan"), wj.equilibrium_map(p32, 11)
    assert b.theta.dtype == jnp.float32 and b.k_c.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(a.status), np.asarray(b.status))
    assert np.max(np.abs(np.asarray(a.theta) - np.asarray(b.theta))) < 1e-4


@pytest.mark.slow  # reverse mode through two map programs
def test_map_gradient_matches_finite_differences_and_the_scan_path():
    """d(Σ θ* over the map)/d(k_p, FCR F0 scale): tables = scan = central differences."""

    def total(s, kp, method):
        p = P.replace(F0=P.muscles.F0 * jnp.array([s, 1.0, 1.0]), k_p=kp)
        r = wj.equilibrium_map(p, 5, method=method)
        return jnp.sum(jnp.where(r.converged, r.theta, 0.0)) + jnp.sum(jnp.where(r.converged, r.k_c, 0.0))

    gt = jax.grad(lambda s, kp: total(s, kp, "tables"), argnums=(0, 1))(1.0, 0.3)
    gs = jax.grad(lambda s, kp: total(s, kp, "scan"), argnums=(0, 1))(1.0, 0.3)
    h = 1e-5
    fd = ((total(1.0 + h, 0.3, "tables") - total(1.0 - h, 0.3, "tables")) / (2 * h),
          (total(1.0, 0.3 + h, "tables") - total(1.0, 0.3 - h, "tables")) / (2 * h))
    for a, b, c in zip(gt, gs, fd):
        assert abs(float(a) - float(b)) < 1e-8 * (1 + abs(float(b)))
        assert abs(float(a) - float(c)) < 1e-5 * (1 + abs(float(c)))
    assert abs(float(gt[0])) > 1e-3


def test_bad_method_raises_naming_it():
    with pytest.raises(ValueError, match="method"):
        wj.equilibrium_map(P, 5, method="fast")
    with pytest.raises(ValueError, match="table_refine"):
        wj.equilibrium_map(P, 5, table_refine=0)
