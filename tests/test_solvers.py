"""wristjax.solvers: root finding against SciPy's brentq on random problems, implicit derivatives against
finite differences (first and second order), and implicit_root sharing the same rule."""

from __future__ import annotations

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.optimize import brentq  # noqa: E402

from wristjax.solvers import implicit_root, root_scalar, root_scalar_with_info  # noqa: E402


def _f(x, args):
    a, b = args
    return jnp.tanh(a * (x - b)) + 0.1 * x ** 3 - 0.2


@pytest.mark.parametrize("method", ["newton", "chandrupatla"])
def test_roots_match_brentq_on_random_problems(method):
    rng = np.random.default_rng(5)
    for _ in range(10):
        a, b = rng.uniform(0.5, 3.0), rng.uniform(-0.5, 0.5)
        ref = brentq(lambda x: float(_f(x, (a, b))), -3.0, 3.0, xtol=1e-15)
        x, res = root_scalar_with_info(_f, (jnp.asarray(a), jnp.asarray(b)), -3.0, 3.0, 0.0, 60, method)
        assert abs(float(x) - ref) < 1e-12 and float(res) < 1e-12


@pytest.mark.parametrize("method", ["newton", "chandrupatla"])
def test_implicit_derivatives_match_finite_differences(method):
    args = (jnp.asarray(1.7), jnp.asarray(0.2))

    def x_of(a, b):
        return root_scalar(_f, (a, b), -3.0, 3.0, 0.0, 60, method)

    h = 1e-6
    ga, gb = jax.grad(x_of, argnums=(0, 1))(*args)
    fa = (x_of(args[0] + h, args[1]) - x_of(args[0] - h, args[1])) / (2 * h)
    fb = (x_of(args[0], args[1] + h) - x_of(args[0], args[1] - h)) / (2 * h)
    assert abs(float(ga) - float(fa)) < 1e-7 and abs(float(gb) - float(fb)) < 1e-7
    # second derivative (the rule is itself differentiable)
    h2 = 1e-4
    d2 = jax.grad(jax.grad(x_of))(*args)
    fd2 = (x_of(args[0] + h2, args[1]) - 2 * x_of(*args) + x_of(args[0] - h2, args[1])) / h2**2
    assert abs(float(d2) - float(fd2)) < 1e-5 * max(1.0, abs(float(fd2)))


def test_implicit_root_uses_the_same_rule():
    args = (jnp.asarray(1.7), jnp.asarray(0.2))

    def via_root(a):
        return root_scalar(_f, (a, args[1]), -3.0, 3.0, 0.0, 60, "chandrupatla")

    def via_implicit(a):
        x = jax.lax.stop_gradient(via_root(a))  # found without derivatives, then made differentiable
        return implicit_root(_f, x, (a, args[1]))

    assert float(jax.grad(via_implicit)(args[0])) == pytest.approx(float(jax.grad(via_root)(args[0])), rel=1e-12)


def test_bad_method_is_a_value_error():
    with pytest.raises(ValueError, match="method must be one of"):
        root_scalar(_f, (1.0, 0.0), -3.0, 3.0, method="secant")


def test_newton_with_xtol_stops_when_converged_batched_and_differentiable():
    """``xtol``: under vmap, problems that converge at different speeds all reach brentq's root to
    1e-14 within the budget; a budget too small for the slowest is not hidden (it stops at n_iter);
    the implicit derivative is the fixed-count solve's; xtol belongs to Newton only."""
    rng = np.random.default_rng(11)
    a = jnp.asarray(rng.uniform(0.5, 3.0, 16))
    b = jnp.asarray(rng.uniform(-0.5, 0.5, 16))
    x0 = jnp.asarray(rng.uniform(-2.5, 2.5, 16))  # far and near starts: different step counts
    ref = np.array([brentq(lambda x, i=i: float(_f(x, (a[i], b[i]))), -3.0, 3.0, xtol=1e-15) for i in range(16)])

    def solve(a_, b_, s, n, tol):
        return root_scalar(_f, (a_, b_), -3.0, 3.0, s, n, "newton", tol)

    x = jax.jit(jax.vmap(lambda a_, b_, s: solve(a_, b_, s, 60, 1e-13)))(a, b, x0)
    np.testing.assert_allclose(np.asarray(x), ref, atol=1e-14, rtol=0)
    # the budget binds: after 2 evaluations from far starts the answer is not the root
    x2 = jax.vmap(lambda a_, b_, s: solve(a_, b_, s, 2, 1e-13))(a, b, x0)
    assert np.max(np.abs(np.asarray(x2) - ref)) > 1e-6
    # the implicit derivative does not depend on how the root was found
    g_tol = jax.grad(lambda a_: solve(a_, b[0], x0[0], 60, 1e-13))(a[0])
    g_fix = jax.grad(lambda a_: solve(a_, b[0], x0[0], 60, None))(a[0])
    assert abs(float(g_tol) - float(g_fix)) < 1e-12 * max(1.0, abs(float(g_fix)))
    with pytest.raises(ValueError, match="xtol"):
        root_scalar(_f, (a[0], b[0]), -3.0, 3.0, 0.0, 60, "chandrupatla", 1e-12)
