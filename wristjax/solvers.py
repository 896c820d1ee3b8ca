"""Scalar root finding with implicit differentiation (optimistix-style, vmap-friendly).

:func:`root_scalar` solves ``f(x, args) = 0`` for a scalar ``x`` on a bracket
``[lo, hi]`` with a fixed budget of safeguarded Newton steps (a Newton step that
leaves the current bracket is replaced by bisection).  It never loops in Python
and has a static iteration count, so it batches cleanly under ``vmap``.

Its derivative is defined by the implicit function theorem through a
``jax.custom_jvp``: dx/dargs = -(df/dx)^-1 df/dargs at the solution.  The rule is
written in differentiable JAX operations, so higher-order derivatives (e.g. the
parameter sensitivity of a stiffness, itself a derivative) are exact too, and
reverse mode works by transposition.  Gradients never unroll the iterations.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["root_scalar", "root_scalar_with_info", "implicit_root", "implicit_tangent"]


def _solve(f, args, lo, hi, x0, n_iter, xtol=None):
    """Safeguarded Newton; ``f`` must change sign on [lo, hi] (either orientation).

    ``n_iter`` evaluations of f; the last one's point and |f| are returned (its Newton step is
    the error estimate).  With ``xtol``, the loop stops early after the first Newton step of at
    most ``xtol · max(1, |x|)`` and returns the point that step reaches (quadratic convergence:
    its error is of the order of the step squared) with |f| at the point it started from (a
    ``while_loop``: batched under ``vmap``, it runs until the batch's slowest element has
    converged; converged elements are held; never more than ``n_iter`` evaluations).
    """
    a, b = jnp.minimum(lo, hi), jnp.maximum(lo, hi)
    sgn = jnp.where(f(a, args) <= 0.0, 1.0, -1.0)  # orient so that g = sgn f is increasing

    def g(x):
        return sgn * f(x, args)

    x0 = jnp.clip(x0, a, b)

    def body(_, state):
        x, a, b, _, _ = state
        gx, dg = jax.jvp(g, (x,), (jnp.ones_like(x),))
        a = jnp.where(gx <= 0.0, x, a)
        b = jnp.where(gx >= 0.0, x, b)
        xn = x - gx / jnp.where(dg != 0.0, dg, 1.0)
        ok = (dg > 0.0) & (xn >= a) & (xn <= b) & jnp.isfinite(xn)
        xn = jnp.where(ok, xn, 0.5 * (a + b))
        xn = jnp.where(gx == 0.0, x, xn)
        return xn, a, b, x, gx

    init = (x0, a, b, x0, jnp.full_like(x0, jnp.inf))
    if xtol is None:
        x, a, b, xe, ge = lax.fori_loop(0, n_iter, body, init)
        return xe, jnp.abs(ge)

    def going(st):
        i, (x, _, _, xe, _) = st
        return (i < n_iter) & ((i == 0) | (jnp.abs(x - xe) > xtol * jnp.maximum(1.0, jnp.abs(xe))))

    _, (x, a, b, xe, ge) = lax.while_loop(going, lambda st: (st[0] + 1, body(st[0], st[1])), (0, init))
    return x, jnp.abs(ge)


def _solve_chandrupatla(f, args, lo, hi, x0, n_iter, f_ends=None):
    """Chandrupatla's bracketing method (inverse quadratic interpolation or bisection).

    Derivative-free, so nested solves (a residual that itself contains a solve) trace
    no derivative rules inside the loop; superlinear, never leaves the bracket.
    The first trial point is the initial guess ``x0``.
    """
    a, b = lo, hi
    if f_ends is None:
        fab = jax.vmap(f, in_axes=(0, None))(jnp.stack([a, b]), args)  # one traced copy of f
        fa, fb = fab[0], fab[1]
    else:
        fa, fb = f_ends
    c, fc = a, fa
    span = b - a
    t = jnp.clip(jnp.where(span != 0.0, (x0 - a) / jnp.where(span != 0.0, span, 1.0), 0.5), 0.02, 0.98)
    tiny = jnp.finfo(jnp.result_type(a)).eps
    done = (fa == 0.0) | (fb == 0.0)

    def body(_, st):
        a, b, c, fa, fb, fc, t, done = st
        xt = a + t * (b - a)
        ft = jnp.asarray(f(xt, args), jnp.result_type(fa))  # the bracket's dtype (no float64 leak into float32)
        same = jnp.sign(ft) == jnp.sign(fa)
        c_n, fc_n = jnp.where(same, a, b), jnp.where(same, fa, fb)
        b_n, fb_n = jnp.where(same, b, a), jnp.where(same, fb, fa)
        a_n, fa_n = xt, ft
        xm = jnp.where(jnp.abs(fa_n) < jnp.abs(fb_n), a_n, b_n)
        fm = jnp.where(jnp.abs(fa_n) < jnp.abs(fb_n), fa_n, fb_n)
        tol = 4.0 * tiny * jnp.abs(xm) + 1e-300
        tl = tol / jnp.maximum(jnp.abs(b_n - c_n), 1e-300)
        new_done = done | (tl > 0.5) | (fm == 0.0)
        denom_ok = (fb_n != fa_n) & (fb_n != fc_n) & (fc_n != fa_n) & (c_n != b_n) & (b_n != a_n)
        xi = (a_n - b_n) / jnp.where(c_n != b_n, c_n - b_n, 1.0)
        ph = (fa_n - fb_n) / jnp.where(fc_n != fb_n, fc_n - fb_n, 1.0)
        iqi = denom_ok & (ph ** 2 < xi) & ((1.0 - ph) ** 2 < 1.0 - xi)

        def sd(x):
            return jnp.where(x != 0.0, x, 1.0)

        t_iqi = (fa_n / sd(fb_n - fa_n) * fc_n / sd(fb_n - fc_n)
                 + (c_n - a_n) / sd(b_n - a_n) * fa_n / sd(fc_n - fa_n) * fb_n / sd(fc_n - fb_n))
        t_n = jnp.where(iqi, t_iqi, 0.5)
        t_n = jnp.clip(t_n, jnp.minimum(tl, 0.5), 1.0 - jnp.minimum(tl, 0.5))
        keep = lambda old, new: jnp.where(done, old, new)  # noqa: E731
        return (keep(a, a_n), keep(b, b_n), keep(c, c_n), keep(fa, fa_n), keep(fb, fb_n), keep(fc, fc_n),
                keep(t, t_n), new_done)

    a, b, c, fa, fb, fc, t, done = lax.fori_loop(0, n_iter, body, (a, b, c, fa, fb, fc, t, done))
    better = jnp.abs(fa) < jnp.abs(fb)
    return jnp.where(better, a, b), jnp.where(better, jnp.abs(fa), jnp.abs(fb))


_METHODS = {"newton": _solve, "chandrupatla": _solve_chandrupatla}


@partial(jax.custom_jvp, nondiff_argnums=(0, 5, 6, 7))
def _root(f, args, lo, hi, x0, n_iter, method, xtol=None, f_ends=None):
    if f_ends is not None:
        return _solve_chandrupatla(f, jax.lax.stop_gradient(args), lo, hi, x0, n_iter, f_ends)
    if xtol is not None:
        return _solve(f, jax.lax.stop_gradient(args), lo, hi, x0, n_iter, xtol)
    return _METHODS[method](f, jax.lax.stop_gradient(args), lo, hi, x0, n_iter)


def implicit_tangent(f, x, args, targs):
    """Tangent of a root x of ``f(·, args) = 0`` along the tangent ``targs`` of ``args``.

    The implicit function theorem: dx = -(∂f/∂x)⁻¹ (∂f/∂args · targs), 0 where ∂f/∂x = 0.
    Written in differentiable JAX operations (higher derivatives are exact, reverse mode
    works by transposition).  The one JVP rule of every implicitly differentiated solve.
    """
    _, f_lin = jax.linearize(f, x, args)
    dfdx = f_lin(jnp.ones_like(x), jax.tree.map(jnp.zeros_like, args))
    dfda = f_lin(jnp.zeros_like(x), targs)
    safe = jnp.where(dfdx != 0.0, dfdx, 1.0)
    return jnp.where(dfdx != 0.0, -dfda / safe, 0.0)


@_root.defjvp
def _root_jvp(f, n_iter, method, xtol, primals, tangents):
    args, lo, hi, x0, f_ends = primals
    x, res = _root(f, args, lo, hi, x0, n_iter, method, xtol, f_ends)
    return (x, res), (implicit_tangent(f, x, args, tangents[0]), jnp.zeros_like(res))


@partial(jax.custom_jvp, nondiff_argnums=(0,))
def implicit_root(f, x, args):
    """``x`` (a root of ``f(·, args)`` found by any means, e.g. a solve under ``stop_gradient``)
    made implicitly differentiable in ``args`` (:func:`implicit_tangent`).  Returns ``x``."""
    return x


@implicit_root.defjvp
def _implicit_root_jvp(f, primals, tangents):
    x, args = primals
    return x, implicit_tangent(f, x, args, tangents[1])


def root_scalar(f, args, lo, hi, x0=None, n_iter: int = 30, method: str = "newton", xtol: float | None = None):
    """Root of ``f(x, args) = 0`` on ``[lo, hi]``, differentiable w.r.t. ``args``.

    Args:
        f: a module-level (hashable) function ``f(x, args) -> scalar``; ``args`` is any
            pytree of arrays carrying every parameter (no closures over traced values).
        args: pytree passed to ``f``; derivatives flow through it.
        lo, hi: bracket with ``f(lo) * f(hi) <= 0`` (not differentiated: the root does
            not depend on the bracket).
        x0: initial guess inside the bracket (default: midpoint).
        n_iter: static number of iterations (with ``xtol``: at most this many).
        method: "newton" (safeguarded Newton, uses df/dx; best for cheap residuals with a
            good ``x0``) or "chandrupatla" (derivative-free bracketing; best for nested
            residuals that contain solves themselves).
        xtol: optional static tolerance of "newton" (units of x): stop after the first Newton
            step of at most ``xtol · max(1, |x|)`` and return the point it reaches (quadratic
            convergence: its error is of the order of the step squared).  Under ``vmap`` the
            batch runs until its slowest element has converged, never beyond ``n_iter``
            evaluations.

    Returns:
        The root (scalar).  Use :func:`root_scalar_with_info` for the residual.
    """
    if x0 is None:
        x0 = 0.5 * (lo + hi)
    if method not in _METHODS:
        raise ValueError(f"method must be one of {tuple(_METHODS)}, got {method!r}")
    if xtol is not None and method != "newton":
        raise ValueError(f"xtol is an option of method 'newton' only, got method {method!r}")
    lo, hi, x0 = (lax.stop_gradient(jnp.asarray(v)) for v in (lo, hi, x0))
    return _root(f, args, lo, hi, x0, n_iter, method, None if xtol is None else float(xtol), None)[0]


def root_scalar_with_info(f, args, lo, hi, x0=None, n_iter: int = 30, method: str = "newton", f_ends=None):
    """Like :func:`root_scalar`, also returning the residual ``|f(x, args)|`` at the root.

    The residual is a diagnostic: its derivative is defined as zero.  ``f_ends``
    optionally passes the known values (f(lo), f(hi)) to the "chandrupatla" method.
    """
    if x0 is None:
        x0 = 0.5 * (lo + hi)
    if method not in _METHODS:
        raise ValueError(f"method must be one of {tuple(_METHODS)}, got {method!r}")
    lo, hi, x0 = (lax.stop_gradient(jnp.asarray(v)) for v in (lo, hi, x0))
    if f_ends is not None:
        f_ends = tuple(lax.stop_gradient(jnp.asarray(v)) for v in f_ends)
    return _root(f, args, lo, hi, x0, n_iter, method, None, f_ends)
