"""The zero-torque set C0, its arc-length parametrisation f0(u_c0) and k_c along it (MODEL.md §6).

C0 is the set of co-activations (e_af, e_ae) whose net static moment at θ = 0 vanishes (their
release equilibrium is θ = 0).  Every point of it is found by one root finder on a segment of the
co-activation plane (:func:`segment_root`): :func:`zero_torque_point` on the vertical segment at a
given e_af, :func:`zero_torque_curve` on the lines e_af + e_ae = σ.  :func:`f0` and
:func:`k_c_at` evaluate the curve at any u_c0 (the paper's f0(u_c0) and k_c(f0(u_c0))).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..model import VARIANTS, channel_to_muscles, check_variant
from ..solvers import root_scalar_with_info
from .arguments import check_grid_size, check_params, dtype_of, is_concrete, u_h_vector
from .release import NET_MOMENT, default_tol
from .stiffness import point_stiffness

__all__ = ["ZeroTorqueCurve", "segment_root", "c0_tol", "zero_torque_point", "stiffness_on_c0",
           "zero_torque_curve", "f0", "k_c_at"]


@dataclass(frozen=True)
class ZeroTorqueCurve:
    """The zero-torque set C0 as a dense polyline, parametrised by normalised arc length.

    All fields have shape ``(n,)`` (batched parameter sets add leading axes):
    ``u_c0`` ∈ [0, 1] (normalised arc length from the start of C0 to where it leaves the
    unit square), ``sigma`` (= e_af + e_ae of the line on which the point was solved),
    ``e_af``, ``e_ae`` (the co-activation f0(u_c0)), ``theta`` (= 0 by construction [rad]),
    ``residual`` [N·m] (|net moment at θ = 0|), ``k_mtf``, ``k_mte``, ``k_c``, ``k_total``
    [N·m/rad] (stiffness at θ = 0 with settled muscles), ``stable`` (k_total > 0: θ = 0 is a
    stable equilibrium), ``valid`` (the point lies on C0: the root was bracketed and
    converged).  Scalars: ``length`` (arc length of C0 in the (e_af, e_ae) plane) and
    ``exists`` (C0 intersects the unit square).
    """

    u_c0: Any
    sigma: Any
    e_af: Any
    e_ae: Any
    theta: Any
    residual: Any
    k_mtf: Any
    k_mte: Any
    k_c: Any
    k_total: Any
    stable: Any
    valid: Any
    length: Any
    exists: Any


ZeroTorqueCurve = jax.tree_util.register_dataclass(
    ZeroTorqueCurve, data_fields=[f.name for f in fields(ZeroTorqueCurve)], meta_fields=[])


def _m0(params, c, u_h, M_e, variant):
    """Net static moment at θ = 0 for the co-activation c = (e_af, e_ae) [N·m]."""
    e_a = channel_to_muscles(params, c)
    th = jnp.zeros((), dtype_of(params))
    return NET_MOMENT[variant](th, (params, e_a, u_h, M_e))


def _g_seg(t, args, variant):
    params, u_h, M_e, P0, P1 = args
    return _m0(params, P0 + t * (P1 - P0), u_h, M_e, variant)


_G_SEG = {v: partial(_g_seg, variant=v) for v in VARIANTS}
_ZT_ITERS = 40


def segment_root(params, u_h, M_e, P0, P1, variant):
    """The point of C0 on the segment P0 -> P1 of the co-activation plane.

    Solves m0(P0 + t (P1 - P0)) = 0 for t ∈ [0, 1] (m0: the net static moment at θ = 0) with the
    implicitly differentiated bracketing solver; t is clamped to an end when the segment holds no root.

    Returns:
        (t, |m0| at t [N·m] (a diagnostic, not differentiated), bracketed (bool), scale [N·m]
        (1 + |m0| at both ends: the size of the moments involved, for the tolerance)).
    """
    g = _G_SEG[variant]
    args = (params, u_h, M_e, P0, P1)
    one = jnp.ones((), dtype_of(params))
    g01 = lax.stop_gradient(jax.vmap(g, in_axes=(0, None))(jnp.stack([0.0 * one, one]), args))  # one traced copy
    g0, g1 = g01[0], g01[1]
    t, res = root_scalar_with_info(g, args, 0.0 * one, one, 0.5 * one, _ZT_ITERS, "chandrupatla", f_ends=(g0, g1))
    up = g1 >= g0  # orientation along the segment
    below0 = jnp.where(up, g0 >= 0.0, g0 <= 0.0)  # already past the root at t = 0
    above1 = jnp.where(up, g1 <= 0.0, g1 >= 0.0)
    t = jnp.where(below0, 0.0 * t, jnp.where(above1, one + 0.0 * t, t))
    return t, res, g0 * g1 <= 0.0, 1.0 + jnp.abs(g0) + jnp.abs(g1)


def c0_tol(dtype, scale):
    """Tolerance [N·m] on |m0| for a point of C0: 0.1 × :func:`default_tol` × the moments' size."""
    return 0.1 * default_tol(dtype) * scale


def zero_torque_point(params, e_af, *, u_h=None, M_e=0.0, variant: str = "full", tol: float | None = None):
    """e_ae that zeroes the static net moment at θ = 0 for a given e_af: a point of C0 (MODEL.md §6).

    Root finding on the segment (e_af, 0) -> (e_af, 1) (:func:`segment_root`), implicitly
    differentiable in e_af and in the parameters; jit/vmap-able.

    Args:
        params: unbatched :class:`~wristjax.params.Params`; e_af: flexor-channel FES excitation
            in [0, 1] (scalar); u_h: descending drive, scalar or (M,) (default 0); M_e: external
            moment [N·m]; variant: "full", "simplified" or "no_muscle".
        tol: residual [N·m] below which the point counts as valid (default :func:`c0_tol`).

    Returns:
        (e_ae, |residual| [N·m], valid): ``valid`` is False where no e_ae in [0, 1] zeroes the
        moment (then e_ae is the end of [0, 1] nearest to balance) or the residual exceeds ``tol``.
    """
    dtype = dtype_of(params)
    e_af = jnp.asarray(e_af, dtype)
    uh = jnp.zeros((params.n_muscles,), dtype) if u_h is None else jnp.broadcast_to(
        jnp.asarray(u_h, dtype), (params.n_muscles,))
    z, o = jnp.zeros((), dtype), jnp.ones((), dtype)
    e_ae, res, bracketed, scale = segment_root(params, uh, jnp.asarray(M_e, dtype), jnp.stack([e_af, z]),
                                               jnp.stack([e_af, o]), variant)
    tol = c0_tol(dtype, scale) if tol is None else tol
    return e_ae, res, bracketed & (res <= tol) & jnp.isfinite(e_ae)


def stiffness_on_c0(params, e_af, *, u_h=None, variant: str = "full") -> dict:
    """The point of C0 at ``e_af`` and the stiffnesses there (θ = 0, settled muscles).

    Returns:
        dict of scalars: ``e_ae``, ``k_c``, ``k_total`` [N·m/rad] (:func:`point_stiffness`) and
        ``valid`` (see :func:`zero_torque_point`).  Differentiable in the parameters.
    """
    dtype = dtype_of(params)
    e_af = jnp.asarray(e_af, dtype)
    uh = jnp.zeros((params.n_muscles,), dtype) if u_h is None else jnp.broadcast_to(
        jnp.asarray(u_h, dtype), (params.n_muscles,))
    e_ae, _, valid = zero_torque_point(params, e_af, u_h=uh, variant=variant)
    e_a = channel_to_muscles(params, jnp.stack([e_af, e_ae]))
    k = point_stiffness(params, jnp.zeros((), dtype), e_a, uh, 0.0, variant)
    return dict(e_ae=e_ae, k_c=k["k_c"], k_total=k["k_total"], valid=valid)


@partial(jax.jit, static_argnums=(3, 4))
def _zero_torque_curve(params, u_h, M_e, n, variant):
    dt = dtype_of(params)
    z, o = jnp.zeros((), dt), jnp.ones((), dt)

    def m(ef, ee):
        return _m0(params, jnp.stack([ef, ee]), u_h, M_e, variant)

    corners = lax.stop_gradient(jax.vmap(m)(jnp.stack([z, z, o, o]), jnp.stack([z, o, z, o])))
    m00, m01, m10, m11 = corners[0], corners[1], corners[2], corners[3]
    exists = (m01 <= 0.0) & (m10 >= 0.0)
    # start: on the e_af = 0 edge if the relaxed wrist flexes, else on the e_ae = 0 edge
    # end: on the e_ae = 1 edge if (1, 1) flexes, else on the e_af = 1 edge (four edge solves, one vmap)
    P0s = jnp.stack([jnp.stack([z, z]), jnp.stack([z, z]), jnp.stack([z, o]), jnp.stack([o, z])])
    P1s = jnp.stack([jnp.stack([z, o]), jnp.stack([o, z]), jnp.stack([o, o]), jnp.stack([o, o])])
    s_edges = jax.vmap(lambda a, b: segment_root(params, u_h, M_e, a, b, variant)[0])(P0s, P1s)
    s_left, s_bottom, s_top, s_right = s_edges[0], s_edges[1], s_edges[2], s_edges[3]
    sig0 = jnp.where(m00 > 0.0, s_left, jnp.where(m00 < 0.0, s_bottom, z))
    sig1 = 1.0 + jnp.where(m11 > 0.0, s_top, s_right)
    u = jnp.linspace(0.0, 1.0, n, dtype=dt)
    sig = sig0 + u * (sig1 - sig0)

    def point(s):
        P0 = jnp.stack([jnp.maximum(0.0, s - 1.0), jnp.minimum(1.0, s)])  # extensor-most end
        P1 = jnp.stack([jnp.minimum(1.0, s), jnp.maximum(0.0, s - 1.0)])  # flexor-most end
        t = segment_root(params, u_h, M_e, P0, P1, variant)[0]
        c = P0 + t * (P1 - P0)
        e_a = channel_to_muscles(params, c)
        k = point_stiffness(params, jnp.zeros((), dt), e_a, u_h, M_e, variant)
        return c, jnp.abs(lax.stop_gradient(k["net"])), k["k_mtf"], k["k_mte"], k["k_total"]

    c, res, k_mtf, k_mte, k_tot = jax.vmap(point)(sig)
    e_af, e_ae = c[:, 0], c[:, 1]
    seg = jnp.sqrt(jnp.diff(e_af) ** 2 + jnp.diff(e_ae) ** 2 + 1e-30)
    s_len = jnp.concatenate([jnp.zeros((1,), dt), jnp.cumsum(seg)])
    length = s_len[-1]
    u_c0 = s_len / jnp.where(length > 0.0, length, 1.0)
    scale = 1.0 + jnp.abs(m10) + jnp.abs(m01)
    valid = exists & (res <= c0_tol(dt, scale))  # 1.5e-9·scale in float64
    return ZeroTorqueCurve(u_c0=u_c0, sigma=sig, e_af=e_af, e_ae=e_ae, theta=jnp.zeros_like(sig), residual=res,
                           k_mtf=k_mtf, k_mte=k_mte, k_c=k_mtf + k_mte, k_total=k_tot, stable=k_tot > 0.0,
                           valid=valid, length=length, exists=exists)


def zero_torque_curve(params, n: int = 201, *, u_h=None, M_e=0.0, variant: str = "full") -> ZeroTorqueCurve:
    """The zero-torque set C0 and its arc-length parametrisation f0(u_c0) (paper §III-B, MODEL.md §6).

    C0 is the set of co-activations whose release equilibrium is θ = 0, i.e. whose net static
    moment at θ = 0 vanishes.  It is computed directly by root finding (not by contouring a
    grid): on each line e_af + e_ae = σ the net moment at θ = 0 increases monotonically from
    the extensor end to the flexor end, so each line holds one point of C0.  σ runs from the
    start of C0 (on the e_af = 0 edge if the relaxed wrist flexes, on the e_ae = 0 edge if it
    extends) to where C0 leaves the unit square (on the e_ae = 1 or the e_af = 1 edge); both
    ends are root solves too.  u_c0 is the normalised arc length of the resulting polyline in
    the (e_af, e_ae) plane.  Everything is differentiable in the parameters (implicit
    differentiation through every solve).

    Args:
        params: unbatched :class:`~wristjax.params.Params`.
        n: number of points on C0 (static, >= 2).
        u_h: descending drive, scalar or (M,); M_e: constant external moment [N·m].
        variant: "full", "simplified" or "no_muscle".

    Returns:
        :class:`ZeroTorqueCurve`.  Use :func:`f0` and :func:`k_c_at` to evaluate it at any u_c0.
    """
    check_params(params)
    check_variant(variant, VARIANTS)
    n = check_grid_size(n, "points on the curve")
    return _zero_torque_curve(params, u_h_vector(params, u_h), jnp.asarray(M_e, dtype_of(params)), int(n), variant)


def _check_u(u):
    u = jnp.asarray(u)
    if is_concrete(u):
        v = np.asarray(u)
        if not np.all(np.isfinite(v)) or np.any(v < 0) or np.any(v > 1):
            raise ValueError("u (the normalised co-contraction level u_c0) must lie in [0, 1]")
    return u


def f0(curve: ZeroTorqueCurve, u):
    """The paper's f0(u_c0): co-activation (e_af, e_ae) at normalised arc length ``u`` ∈ [0, 1].

    Piecewise-linear interpolation along the dense polyline of ``curve``; differentiable in
    ``u`` and (through the curve) in the parameters.  ``u`` may have any shape.
    """
    u = _check_u(u)
    return jnp.interp(u, curve.u_c0, curve.e_af), jnp.interp(u, curve.u_c0, curve.e_ae)


def k_c_at(curve: ZeroTorqueCurve, u):
    """k_c(f0(u_c0)) [N·m/rad]: the muscles' low-frequency stiffness along C0 (paper Fig. 7, red line)."""
    u = _check_u(u)
    return jnp.interp(u, curve.u_c0, curve.k_c)
