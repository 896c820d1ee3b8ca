"""Low-frequency stiffness k = -dM/dθ with every internal state re-settled (MODEL.md §6).

The one implementation of k_c (the muscles' stiffness, paper Fig. 7) and of the joint's
total static stiffness: :func:`point_stiffness` at one angle and co-activation, by one
forward-mode derivative through the implicitly differentiated muscle steady states
(:func:`wristjax.model.muscle_steady_states`), or, for ``method="fd"``, the paper's
central difference of the re-settled moments.  The equilibrium rows, the map, the
zero-torque curve, the tremor study and the sensitivity studies all call it.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..model import VARIANTS, channel_to_muscles, check_variant, muscle_steady_states, muscle_sums
from ..physics.geometry import moment_arm_slope
from ..physics.joint import gravity_moment, passive_moment
from ..physics.muscle import steady_state
from .arguments import check_excitation, check_params, dtype_of, u_h_vector

__all__ = ["net_terms", "settled_muscles", "settled_slope", "moment_slopes", "point_stiffness", "stiffness"]


def net_terms(params, theta, ss, M_e):
    """Net static moment [N·m] at θ from the settled muscles ``ss``: Σ F r - M_p(θ, 0) + M_g + M_e."""
    jp = params.joint
    return muscle_sums(params, ss["moment"])[..., 0] - passive_moment(theta, 0.0, jp) + gravity_moment(theta, jp) + M_e


def settled_muscles(params, theta, e_a, u_h, variant, guess=None, n_iter=None):
    """Steady states of every muscle at θ: :func:`wristjax.model.muscle_steady_states` for a scalar θ;
    for a batch θ (N,) with ``e_a`` (N, M) and ``guess`` (N, M) or None, the same steady states laid
    out muscle-outer (one vmap over the muscles around one over the points: the points are the
    vectorised minor axis, 2-3× faster on a CPU than points-outer), returned as dict of (N, M).
    ``n_iter``: optional static number of Newton steps of each solve (:func:`steady_state`)."""
    if jnp.ndim(theta) == 0:
        return muscle_steady_states(params, theta, e_a, u_h, variant, guess, n_iter)

    def one_muscle(e, u, mp, g):
        if g is None:
            return jax.vmap(lambda t, ee: steady_state(t, ee, u, mp, variant, None, n_iter))(theta, e)
        return jax.vmap(lambda t, ee, gg: steady_state(t, ee, u, mp, variant, gg, n_iter))(theta, e, g)

    out = jax.vmap(one_muscle, in_axes=(1, 0, 0, None if guess is None else 1))(e_a, u_h, params.muscles, guess)
    return {k: jnp.moveaxis(v, 0, -1) for k, v in out.items()}


def settled_slope(params, theta, e_a, u_h, M_e, variant, guess=None, n_iter=None):
    """Steady states at θ and their total θ-derivatives (one jvp), plus net moment and its slope.

    ``theta`` scalar with ``e_a`` (M,), or a batch: ``theta`` (N,), ``e_a`` (N, M) (each point's
    derivative along its own θ; see :func:`settled_muscles`).  ``guess``: optional (M,) (or (N, M))
    warm start for the muscles' solves (their ``x_warm`` at a nearby θ); ``n_iter``: see
    :func:`settled_muscles`.

    Returns:
        (ss dict of (M,) or (N, M), dss (their d/dθ), net [N·m], dnet [N·m/rad]).
    """

    def fn(th):
        ss = settled_muscles(params, th, e_a, u_h, variant, guess, n_iter)
        return ss, net_terms(params, th, ss, M_e)

    (ss, net), (dss, dnet) = jax.jvp(fn, (theta,), (jnp.ones_like(theta),))
    return ss, dss, net, dnet


def moment_slopes(params, theta, e_a, u_h, M_e, variant, method, fd_step, dss, dnet):
    """(dmoment_i/dθ (M,), dF_i/dθ (M,), dnet/dθ) at θ: the exact jvp values ``dss``, ``dnet`` for
    method "implicit", or the paper's central difference of the re-settled muscles for "fd"."""
    if method != "fd":
        return dss["moment"], dss["F"], dnet
    ssp = settled_muscles(params, theta + fd_step, e_a, u_h, variant)
    ssm = settled_muscles(params, theta - fd_step, e_a, u_h, variant)
    h2 = 2.0 * fd_step
    dnet = (net_terms(params, theta + fd_step, ssp, M_e) - net_terms(params, theta - fd_step, ssm, M_e)) / h2
    return (ssp["moment"] - ssm["moment"]) / h2, (ssp["F"] - ssm["F"]) / h2, dnet


def point_stiffness(params, theta, e_a, u_h, M_e=0.0, variant="full", method="implicit", fd_step=1e-4, guess=None,
                    n_iter=None):
    """Stiffnesses at one angle θ [rad] and per-muscle excitation ``e_a`` (M,) (vmap it), or at a batch
    θ (N,), ``e_a`` (N, M), ``guess`` (N, M) or None, ``n_iter`` (:func:`settled_muscles`: the fields
    gain the leading (N,)).

    Returns:
        dict: ``ss`` (the settled muscles, dict of (M,)), ``net`` [N·m], ``k_i`` (M,),
        ``k_mtf``, ``k_mte``, ``k_c = k_mtf + k_mte`` (muscles), ``k_total`` (joint: k_c + dM_p/dθ
        - dM_g/dθ), ``k_naive`` = Σ k_mt,i r_i² (omits -F dr/dθ), ``M_mtf``, ``M_mte`` [N·m]
        (flexor moment, extensor moment magnitude), ``muscle_error`` [N·m] (Σ |force-balance
        residual| F0 |r| of the muscle solves, not differentiated), all [N·m/rad] unless stated.
        Differentiable in every argument (implicit differentiation through the solves).
    """
    ss, dss, net, dnet = settled_slope(params, theta, e_a, u_h, M_e, variant, guess, n_iter)
    dmom, dF, dnet = moment_slopes(params, theta, e_a, u_h, M_e, variant, method, fd_step, dss, dnet)
    k_i = -dmom
    # every per-muscle sum in one dot (wristjax.model.muscle_sums); the last row is each muscle's force-balance
    # error as a moment, |residual| F0 |r| [N·m] (the equilibrium rows add it to |net|)
    err = lax.stop_gradient(jnp.abs(ss["residual"] * params.muscles.F0 * ss["r"]))
    S = muscle_sums(params, jnp.stack([ss["moment"], k_i, -dF * ss["r"], err], -2))  # (..., 4, 3)
    k_mtf, k_mte = S[..., 1, 1], S[..., 1, 2]
    return dict(ss=ss, net=net, k_i=k_i, k_mtf=k_mtf, k_mte=k_mte, k_c=k_mtf + k_mte, k_total=-dnet,
                k_naive=S[..., 2, 0], M_mtf=S[..., 0, 1], M_mte=-S[..., 0, 2], muscle_error=S[..., 3, 0])


@partial(jax.jit, static_argnums=(6, 7, 8))
def _stiffness_points(params, theta, e_af, e_ae, u_h, M_e, variant, method, fd_step):
    def one(th, ef, ee):
        e_a = channel_to_muscles(params, jnp.stack([ef, ee]))
        k = point_stiffness(params, th, e_a, u_h, M_e, variant, method, fd_step)
        slope = jax.vmap(moment_arm_slope)(jnp.broadcast_to(th, k["ss"]["F"].shape), params.muscles.lmt_coef)
        out = {n: k[n] for n in ("k_i", "k_mtf", "k_mte", "k_c", "k_total", "k_naive", "net")}
        return dict(out, k_geom=jnp.sum(-k["ss"]["F"] * slope))

    return jax.vmap(one)(theta, e_af, e_ae)


def stiffness(params, theta, e_af, e_ae, *, u_h=None, M_e=0.0, variant: str = "full",
              method: str = "implicit", fd_step: float = 1e-4) -> dict:
    """Low-frequency stiffness at given angles and co-activations, k = -dM/dθ (MODEL.md §6).

    The muscles re-settle at every angle (fibre and spindle lengths in force balance,
    activation a = e_m with the static reflex), as in the paper's perturbation experiment.

    Args:
        params: unbatched :class:`~wristjax.params.Params`.
        theta: wrist angles [rad]; e_af, e_ae: FES excitations in [0, 1] (broadcastable).
        u_h: descending drive, scalar or (M,); M_e: external moment [N·m] (only in ``net``).
        variant: "full", "simplified" or "no_muscle".
        method: "implicit" (exact derivative through the solves) or "fd" (central difference,
            step ``fd_step`` [rad]).

    Returns:
        dict of arrays of the broadcast shape: ``k_mtf``, ``k_mte``, ``k_c`` (muscles),
        ``k_total`` (joint, incl. M_p and gravity), ``k_naive`` = Σ k_mt r², ``k_geom`` =
        -Σ F dr/dθ (so that k_c = k_naive + k_geom), all [N·m/rad]; ``k_i`` per muscle
        (shape + (M,)); ``net`` the net static moment [N·m].
    """
    check_params(params)
    check_variant(variant, VARIANTS)
    if method not in ("implicit", "fd"):
        raise ValueError(f"method must be 'implicit' or 'fd', got {method!r}")
    if not (isinstance(fd_step, (int, float)) and fd_step > 0):
        raise ValueError(f"fd_step must be a positive angle in rad, got {fd_step!r}")
    dt = dtype_of(params)
    e_af = check_excitation("e_af", e_af, dt)
    e_ae = check_excitation("e_ae", e_ae, dt)
    theta = jnp.asarray(theta, dt)
    theta, e_af, e_ae = jnp.broadcast_arrays(theta, e_af, e_ae)
    shape = theta.shape
    out = _stiffness_points(params, theta.reshape(-1), e_af.reshape(-1), e_ae.reshape(-1), u_h_vector(params, u_h),
                            jnp.asarray(M_e, dt), variant, method, float(fd_step))
    return {k: v.reshape(shape + v.shape[1:]) for k, v in out.items()}
