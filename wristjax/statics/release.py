"""The release equilibrium: the stable angle the wrist reaches when released from θ = 0.

The one implementation (MODEL.md §6/§8): the net static moment
(:func:`wristjax.model.net_moment_static`) is scanned from 0 in the direction it pushes
(``n_scan`` cells to each limit); the first sign change from pushing-forward to pushing-back
(a stable root, dM/dθ < 0) is refined in its cell (:func:`release_solve`) either by safeguarded
Newton steps (dM/dθ by one forward-mode derivative through the implicitly differentiated muscle
solves, warm-started; the maps) or by the derivative-free bracketing solver of
:mod:`wristjax.solvers` (quick to compile inside simulations; the default of
:func:`release_equilibrium`).  Both are implicitly differentiable through the one rule of
:func:`wristjax.solvers.implicit_tangent`.  Without a crossing the wrist rests at the limit it is
pushed to.  :mod:`wristjax.statics.equilibrium` adds the stiffness row and the map.

Status codes (ints, usable inside jit/vmap):
``CONVERGED = 0``, ``AT_FLEXION_LIMIT = 1``, ``AT_EXTENSION_LIMIT = 2``, ``FAILED = 3``.

Tolerance policy (one for every static solve): a root counts as converged when its
|net moment| is at most :func:`default_tol` (√eps of the dtype × 1 N·m) unless the caller
passes ``tol``; a point of C0 is held to a tenth of it times the size of the moments involved.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..model import net_moment_static
from ..solvers import implicit_root, root_scalar_with_info
from .arguments import dtype_of
from .stiffness import settled_slope

__all__ = ["CONVERGED", "AT_FLEXION_LIMIT", "AT_EXTENSION_LIMIT", "FAILED", "STATUS_NAMES", "NET_MOMENT",
           "default_tol", "scan_grid", "refine_grid", "hermite", "release_bracket", "release_solve",
           "release_table_root", "polish_step", "limit_status", "release_equilibrium"]

CONVERGED, AT_FLEXION_LIMIT, AT_EXTENSION_LIMIT, FAILED = 0, 1, 2, 3
STATUS_NAMES = {CONVERGED: "converged", AT_FLEXION_LIMIT: "no equilibrium in range (rests at flexion limit)",
                AT_EXTENSION_LIMIT: "no equilibrium in range (rests at extension limit)", FAILED: "solver failed"}


def _net_full(theta, args):
    params, e_a, u_h, M_e = args
    return net_moment_static(params, theta, e_a, u_h, M_e, "full")


def _net_simplified(theta, args):
    params, e_a, u_h, M_e = args
    return net_moment_static(params, theta, e_a, u_h, M_e, "simplified")


def _net_none(theta, args):
    params, e_a, u_h, M_e = args
    return net_moment_static(params, theta, e_a, u_h, M_e, "no_muscle")


#: variant -> module-level (hashable) residual f(θ, (params, e_a, u_h, M_e)) = net static moment [N·m]
NET_MOMENT = {"full": _net_full, "simplified": _net_simplified, "no_muscle": _net_none}


def default_tol(dtype) -> float:
    """Default convergence tolerance on |net moment| [N·m]: sqrt(machine eps of ``dtype``) × 1 N·m.

    1.5e-8 N·m in float64 (the default map's residuals stay below 3e-11), 3.5e-4 N·m in float32
    (residuals up to 1.6e-4 on the 101² map: the muscle solves and the net moment, a difference of
    moments of several N·m, lose digits), so float32 maps are not all "failed".
    """
    return float(np.sqrt(np.finfo(np.dtype(dtype)).eps))


def scan_grid(params, n_scan: int):
    """(2 n_scan + 1,) angles [rad] from θ_min to θ_max with θ = 0 at index ``n_scan``."""
    jp = params.joint
    u = jnp.linspace(0.0, 1.0, n_scan + 1, dtype=dtype_of(params))
    return jnp.concatenate([jp.theta_min * u[::-1], jp.theta_max * u[1:]])


def release_bracket(mg, grid, n_scan: int):
    """Where the wrist released from θ = 0 stops, read off a scan of the net static moment.

    Args:
        mg: (2 n_scan + 1,) net moment [N·m] on ``grid``; grid: angles [rad], θ = 0 at index n_scan.
        n_scan: static number of cells on each side of 0.

    Returns:
        (flex, any_cross, j, side, gside): ``flex`` (the moment at 0 pushes into flexion),
        ``side``/``gside`` the moment and angles of the half it pushes into, ordered from 0
        outwards, ``any_cross`` (a sign change, i.e. a stable root, lies on that half) and ``j``
        the first cell [gside[j], gside[j+1]] holding it.
    """
    flex = mg[n_scan] >= 0.0
    side = jnp.where(flex, mg[n_scan:], mg[n_scan::-1])
    gside = jnp.where(flex, grid[n_scan:], grid[n_scan::-1])
    crossed = jnp.where(flex, 1.0, -1.0) * side[1:] < 0.0
    return flex, jnp.any(crossed), jnp.argmax(crossed), side, gside


def polish_step(params, e_a, u_h, M_e, variant, x, lo, hi, guess):
    """One safeguarded Newton step on the net moment (a step leaving [lo, hi] bisects instead).

    Scalar, or batched: ``x``, ``lo``, ``hi`` (N,), ``e_a``, ``guess`` (N, M)
    (:func:`~wristjax.statics.stiffness.settled_slope`)."""
    ss, _, fx, dfx = settled_slope(params, x, e_a, u_h, M_e, variant, guess)
    lo = jnp.where(fx >= 0.0, x, lo)
    hi = jnp.where(fx <= 0.0, x, hi)
    xn = x - fx / jnp.where(dfx != 0.0, dfx, -1.0)
    ok = (dfx < 0.0) & (xn >= lo) & (xn <= hi) & jnp.isfinite(xn)
    xn = jnp.where(ok, xn, 0.5 * (lo + hi))
    xn = jnp.where(fx == 0.0, x, xn)
    return xn, lo, hi, ss["x_warm"]


def release_solve(params, e_a, u_h, M_e, grid, mg, variant, n_scan, n_iter, lif_grid=None, method="newton"):
    """The release equilibrium of one co-activation from its scan ``mg`` (net moment on ``grid``).

    Args:
        params, e_a (M,), u_h (M,), M_e: as in :func:`release_equilibrium`; grid, mg: the scan
        (:func:`scan_grid`); variant; n_scan, n_iter: static ints (refinement iterations);
        lif_grid: optional (M, G) intrafusal lengths on ``grid`` (warm start of the first Newton
        step, by interpolation); method: how the bracketing cell is refined, "newton" (safeguarded
        Newton with dM/dθ by one forward-mode derivative and warm-started muscle solves: fewest
        evaluations, used by the maps) or "bracket" (derivative-free Chandrupatla of
        :mod:`wristjax.solvers`: no derivative traced inside the loop, so it compiles quickly
        inside simulations).

    Returns:
        dict: ``theta`` [rad] (implicitly differentiable; the limit when ``at_limit``),
        ``at_limit``, ``flex`` (bools), ``multiple`` (more than one stable root on the scan),
        ``guess`` ((M,) l_if of the last Newton step, or None), ``residual`` (|net moment| at
        theta from the bracketing solver, or None for "newton").
    """
    jp = params.joint
    args = (params, e_a, u_h, M_e)
    flex, any_cross, j, side, gside = release_bracket(mg, grid, n_scan)
    a_, b_ = gside[j], gside[j + 1]
    fa, fb = side[j], side[j + 1]
    n_stable = jnp.sum((mg[:-1] > 0.0) & (mg[1:] <= 0.0))  # stable roots anywhere on the scan
    lim = jnp.where(flex, jp.theta_max, jp.theta_min)
    at_limit = ~any_cross
    cst = lax.stop_gradient
    out = dict(at_limit=at_limit, flex=flex, multiple=n_stable > 1, guess=None, residual=None)
    if method == "bracket":
        theta, res = root_scalar_with_info(NET_MOMENT[variant], args, a_, b_, 0.5 * (a_ + b_), n_iter,
                                           "chandrupatla", f_ends=(fa, fb))
        return dict(out, theta=jnp.where(at_limit, lim, theta), residual=jnp.where(at_limit, jnp.abs(side[-1]), res))
    # increasing-θ orientation: f(lo) >= 0 >= f(hi) for a stable root
    lo, hi = jnp.minimum(a_, b_), jnp.maximum(a_, b_)
    x0 = jnp.clip(a_ - fa * (b_ - a_) / jnp.where(fb != fa, fb - fa, 1.0), lo, hi)  # regula falsi
    # the first step solves the muscles cold (or from the scan); the others start from the previous
    # step's x_warm.  Without a crossing the polish is pinned at the limit.
    x0, lo, hi = (jnp.where(at_limit, lim, v) for v in (x0, lo, hi))
    x, lo, hi = cst(x0), cst(lo), cst(hi)
    guess = None
    if lif_grid is not None:
        side_lif = jnp.where(flex, lif_grid[:, n_scan:], lif_grid[:, n_scan::-1])
        w = (x0 - a_) / jnp.where(b_ != a_, b_ - a_, 1.0)
        guess = cst(jnp.where(at_limit, side_lif[:, -1], side_lif[:, j] + w * (side_lif[:, j + 1] - side_lif[:, j])))
    cargs = tuple(cst(v) for v in (params, e_a, u_h, M_e))
    if n_iter > 0:
        x, lo, hi, guess = polish_step(*cargs, variant, x, lo, hi, guess)
        x, lo, hi, guess = lax.fori_loop(1, n_iter, lambda _, st: polish_step(*cargs, variant, *st),
                                         (x, lo, hi, guess))
    x = jnp.where(at_limit, lim, x)
    theta = implicit_root(NET_MOMENT[variant], x, args)
    theta = jnp.where(at_limit, cst(lim), theta)
    return dict(out, theta=theta, guess=None if guess is None else cst(guess))


def refine_grid(grid, m: int):
    """The scan ``grid`` with each cell split into ``m`` equal sub-cells: (m (G - 1) + 1,) angles [rad].

    Node ``m k`` is ``grid[k]`` bit for bit, so the scan's signs (and the release bracket) read off
    a table on this grid are those of the scan itself."""
    if m == 1:
        return grid
    s = jnp.arange(m, dtype=grid.dtype) / m
    inner = (grid[:-1, None] + s[None, :] * (grid[1:] - grid[:-1])[:, None]).reshape(-1)
    return jnp.concatenate([inner, grid[-1:]])


def hermite(x, xa, xb, fa, fb, da, db):
    """Cubic Hermite interpolant at ``x`` of values fa, fb and θ-slopes da, db at nodes xa, xb: (value, slope)."""
    h = xb - xa
    t = (x - xa) / jnp.where(h != 0.0, h, 1.0)
    t2, t3 = t * t, t * t * t
    f = (2 * t3 - 3 * t2 + 1) * fa + (t3 - 2 * t2 + t) * h * da + (-2 * t3 + 3 * t2) * fb + (t3 - t2) * h * db
    df = ((6 * t2 - 6 * t) * fa + (3 * t2 - 4 * t + 1) * h * da + (-6 * t2 + 6 * t) * fb
          + (3 * t2 - 2 * t) * h * db) / jnp.where(h != 0.0, h, 1.0)
    return f, df


def release_table_root(fine, mf, dmf, n_scan: int, m: int, limits, n_iter: int = 12):
    """The release bracket and a table-level root from a net-moment table on :func:`refine_grid`.

    Args:
        fine: (2 n_scan m + 1,) angles [rad] (:func:`refine_grid` of :func:`scan_grid`); mf, dmf:
            the net moment [N·m] there and its exact θ-slope [N·m/rad]; n_scan, m, n_iter: static ints;
            limits: (θ_min, θ_max) [rad].

    The scan (every m-th node) gives the release bracket exactly as :func:`release_bracket`
    (same cell, same flags); inside that cell the first sub-cell whose far end pushes back is
    taken and the cubic Hermite interpolant of the table is solved there by safeguarded Newton
    (``n_iter`` steps on the cubic; no muscle solve).

    Returns:
        dict: ``x`` [rad] (the table root; the limit when ``at_limit``), ``lo``, ``hi`` (the scan
        cell, increasing), ``at_limit``, ``flex``, ``multiple`` (as :func:`release_solve`), ``lim``,
        ``ia``, ``ib`` (indices into ``fine`` of the sub-cell's ends; the limit node twice when
        ``at_limit``), for interpolating other tables at ``x`` (:func:`hermite`).
    """
    mg = mf[::m]
    flex, any_cross, j, side, gside = release_bracket(mg, fine[::m], n_scan)
    c = n_scan * m
    sgn = jnp.where(flex, 1.0, -1.0)
    step = jnp.where(flex, 1, -1)
    sub = mf[c + step * (j * m + jnp.arange(1, m + 1))]  # far ends of the sub-cells of cell j
    q = jnp.argmax(sgn * sub < 0.0)  # first sub-cell of cell j whose far end pushes back
    ia = c + step * (j * m + q)
    ib = ia + step
    xa, xb, fa, fb, da, db = fine[ia], fine[ib], mf[ia], mf[ib], dmf[ia], dmf[ib]
    # safeguarded Newton on the cubic in t in [0, 1]; g(t) = sgn p(t): g(0) >= 0 > g(1)
    h = xb - xa

    def g(t):
        f, df = hermite(xa + t * h, xa, xb, fa, fb, da, db)
        return sgn * f, sgn * df * h

    t0 = jnp.clip(fa / jnp.where(fa != fb, fa - fb, 1.0), 0.0, 1.0)

    def body(_, st):
        t, lo, hi = st
        gt, dg = g(t)
        lo = jnp.where(gt >= 0.0, t, lo)
        hi = jnp.where(gt <= 0.0, t, hi)
        tn = t - gt / jnp.where(dg != 0.0, dg, -1.0)
        ok = (dg < 0.0) & (tn >= lo) & (tn <= hi) & jnp.isfinite(tn)
        tn = jnp.where(ok, tn, 0.5 * (lo + hi))
        return jnp.where(gt == 0.0, t, tn), lo, hi

    w, _, _ = lax.fori_loop(0, n_iter, body, (t0, jnp.zeros_like(t0), jnp.ones_like(t0)))
    lim = jnp.where(flex, limits[1], limits[0])
    at_limit = ~any_cross
    n_stable = jnp.sum((mg[:-1] > 0.0) & (mg[1:] <= 0.0))
    a_, b_ = gside[j], gside[j + 1]
    end = jnp.where(flex, fine.shape[0] - 1, 0)
    return dict(x=jnp.where(at_limit, lim, xa + w * h), lo=jnp.where(at_limit, lim, jnp.minimum(a_, b_)),
                hi=jnp.where(at_limit, lim, jnp.maximum(a_, b_)), at_limit=at_limit, flex=flex,
                multiple=n_stable > 1, lim=lim, ia=jnp.where(at_limit, end, ia), ib=jnp.where(at_limit, end, ib))


def limit_status(at_limit, flex, converged, finite):
    """Status codes from the solve's flags (the limit codes win; non-finite is FAILED)."""
    status = jnp.where(at_limit, jnp.where(flex, AT_FLEXION_LIMIT, AT_EXTENSION_LIMIT),
                       jnp.where(converged, CONVERGED, FAILED))
    return jnp.where(finite, status, FAILED).astype(jnp.int32)


def release_equilibrium(params, e_a, u_h, M_e=0.0, variant="full", n_scan: int = 24, n_iter: int = 16,
                        tol: float | None = None, method: str = "bracket"):
    """Stable equilibrium angle reached on release from θ = 0, for one co-activation.

    Args:
        params: unbatched :class:`~wristjax.params.Params`.
        e_a: (M,) FES excitation per muscle; u_h: (M,) descending drive; M_e: external
            moment [N·m]; variant: "full", "simplified" or "no_muscle".
        n_scan: scan cells between 0 and each limit; n_iter: refinement iterations (static ints).
        tol: residual [N·m] below which the root counts as converged (default :func:`default_tol`).
        method: "bracket" (default: derivative-free, quick to compile inside simulations) or
            "newton" (as the maps; use n_iter = 3), see :func:`release_solve`.

    Returns:
        (theta [rad], |residual| [N·m], status int) - differentiable in theta through the
        implicit function theorem.  At a limit, theta is the limit and residual the
        unbalanced net moment there.
    """
    if method not in ("bracket", "newton"):
        raise ValueError(f"method must be 'bracket' or 'newton', got {method!r}")
    f = NET_MOMENT[variant]
    dtype = dtype_of(params)
    # the parameters' dtype throughout (a float64 e_a with float32 params would leak into the solve)
    args = (params, jnp.asarray(e_a, dtype), jnp.asarray(u_h, dtype), jnp.asarray(M_e, dtype=dtype))
    e_a, u_h = args[1], args[2]
    grid = scan_grid(params, n_scan)
    mg = jax.vmap(lambda th: f(th, args))(grid)
    sol = release_solve(params, e_a, u_h, args[3], grid, mg, variant, n_scan, n_iter, method=method)
    theta = sol["theta"]
    res = sol["residual"] if method == "bracket" else lax.stop_gradient(jnp.abs(f(theta, args)))
    tol = default_tol(dtype) if tol is None else tol
    ok = jnp.isfinite(theta) & jnp.isfinite(res)
    status = limit_status(sol["at_limit"], sol["flex"], res <= tol, ok)
    return theta, res, status
