"""Static equilibrium of the wrist at one co-activation: the angle reached on release.

:func:`release_equilibrium` finds the stable root of the static net moment
(:func:`wristjax.model.net_moment_static`) that the wrist reaches when released
from θ = 0 (MODEL.md §6/§8): it scans from 0 in the direction the net moment
pushes, takes the first sign change (a crossing from pushing-forward to
pushing-back is a stable root, dM/dθ < 0) and refines it with the implicitly
differentiated bracketed Newton of :mod:`wristjax.solvers`.  When no root lies in
the valid range the wrist rests at that limit, and the status says so.

Status codes (ints, usable inside jit/vmap):
``CONVERGED = 0``, ``AT_FLEXION_LIMIT = 1``, ``AT_EXTENSION_LIMIT = 2``, ``FAILED = 3``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .model import net_moment_static
from .solvers import root_scalar_with_info

__all__ = ["CONVERGED", "AT_FLEXION_LIMIT", "AT_EXTENSION_LIMIT", "FAILED", "STATUS_NAMES",
           "release_equilibrium", "release_bracket"]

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


NET_MOMENT = {"full": _net_full, "simplified": _net_simplified, "no_muscle": _net_none}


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


def release_equilibrium(params, e_a, u_h, M_e=0.0, variant="full", n_scan: int = 24, n_iter: int = 16,
                        tol: float = 1e-9):
    """Stable equilibrium angle reached on release from θ = 0, for one co-activation.

    Args:
        params: unbatched :class:`~wristjax.params.Params`.
        e_a: (M,) FES excitation per muscle; u_h: (M,) descending drive; M_e: external
            moment [N·m]; variant: "full", "simplified" or "no_muscle".
        n_scan: scan cells between 0 and each limit; n_iter: Newton iterations.
        tol: residual [N·m] below which the root counts as converged.

    Returns:
        (theta [rad], |residual| [N·m], status int) - differentiable in theta through the
        implicit function theorem.  At a limit, theta is the limit and residual the
        unbalanced net moment there.
    """
    f = NET_MOMENT[variant]
    args = (params, e_a, u_h, jnp.asarray(M_e, dtype=jnp.result_type(params.joint.theta_max)))
    jp = params.joint
    dtype = jnp.result_type(jp.theta_max)
    # one batched evaluation on a grid over the whole range, with 0 in the middle
    u = jnp.linspace(0.0, 1.0, n_scan + 1, dtype=dtype)
    grid = jnp.concatenate([jp.theta_min * u[::-1], jp.theta_max * u[1:]])
    mg = jax.vmap(lambda th: f(th, args))(grid)
    flex, any_cross, j, side, gside = release_bracket(mg, grid, n_scan)
    lo, hi = gside[j], gside[j + 1]
    theta, res = root_scalar_with_info(f, args, lo, hi, 0.5 * (lo + hi), n_iter, "chandrupatla",
                                       f_ends=(side[j], side[j + 1]))
    lim = jnp.where(flex, jp.theta_max, jp.theta_min)
    at_limit = ~any_cross
    theta = jnp.where(at_limit, lim, theta)
    res = jnp.where(at_limit, jnp.abs(side[-1]), res)
    ok = jnp.isfinite(theta) & jnp.isfinite(res)
    status = jnp.where(at_limit, jnp.where(flex, AT_FLEXION_LIMIT, AT_EXTENSION_LIMIT),
                       jnp.where(ok & (res <= tol), CONVERGED, FAILED))
    status = jnp.where(ok, status, FAILED)
    return theta, res, status
