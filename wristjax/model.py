"""The wrist model as a state-space system: state, right-hand side, variants, statics.

Three variants are built from the same pieces (static Python choice, not copies):

* ``"full"``: compliant tendon (fibre length state, velocity solved from the force
  balance), spindle with intrafusal dynamics and the delayed stretch reflex (12);
* ``"simplified"``: the same muscle with a rigid tendon and no spindle feedback
  (the paper's Fig. 5 green curve);
* ``"no_muscle"``: passive joint only (muscle forces are zero).

``"reduced"`` (eqs. (13)-(14)) is handled by :mod:`wristjax.simulate` from a given
co-contraction stiffness.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .physics.activation import activation_rate, natural_excitation_rate, total_excitation
from .physics.curves import force_length, force_velocity, passive_force, tendon_force, v_max
from .physics.geometry import moment_arm
from .physics.joint import angular_acceleration, gravity_moment, passive_moment
from .physics.muscle import (
    ce_velocity,
    intrafusal_velocity,
    reflex_output,
    rigid_fibre_length,
    spindle_strain,
    steady_state,
    tendon_strain,
)

__all__ = ["VARIANTS", "MUSCLE_VARIANTS", "SIMULATE_VARIANTS", "State", "muscle_rates", "state_rates",
           "net_moment_static", "check_variant", "muscle_sums", "MUSCLE_STATES"]

#: the model variants built from the physics pieces (every static and dynamic computation accepts these)
VARIANTS = ("full", "simplified", "no_muscle")
#: the variants that have muscles (a co-contraction stiffness k_c, a zero-torque curve)
MUSCLE_VARIANTS = ("full", "simplified")
#: what :func:`wristjax.simulate` accepts: the variants plus the reduced model of eqs. (13)-(14)
SIMULATE_VARIANTS = VARIANTS + ("reduced",)


def check_variant(variant: str, allowed=VARIANTS) -> str:
    if variant not in allowed:
        raise ValueError(f"variant must be one of {allowed}, got {variant!r}")
    return variant


@dataclass(frozen=True)
class State:
    """Dynamic state.  Scalars: ``theta`` [rad], ``omega`` [rad/s].  Per muscle (M,):
    ``e_n`` natural excitation, ``a`` activation, ``l_m`` CE length / l0, ``l_if``
    intrafusal CE length / its optimum, ``a_if`` intrafusal activation, ``e_at`` FES
    temporal recruitment.  Per channel (2,): ``phase`` of the pulse train [cycles]."""

    theta: Any
    omega: Any
    e_n: Any
    a: Any
    l_m: Any
    l_if: Any
    a_if: Any
    e_at: Any
    phase: Any


State = jax.tree_util.register_dataclass(
    State, data_fields=["theta", "omega", "e_n", "a", "l_m", "l_if", "a_if", "e_at", "phase"], meta_fields=[])


def _one_muscle(mp, theta, omega, e_n, a, l_m, l_if, a_if, u_h, e_a, u_rf_del, variant):
    r = moment_arm(theta, mp.lmt_coef)
    if variant == "full":
        eps_t = tendon_strain(l_m, theta, mp)
        F_t = tendon_force(eps_t, mp.se_sh, mp.eps0_se)
        v_m = ce_velocity(l_m, a, F_t, mp)
        eps_if = spindle_strain(l_m, l_if, mp)
        v_if = intrafusal_velocity(l_if, a_if, eps_if, mp)
        deps_if = (v_m - (1.0 - mp.phi_if) * v_if) / mp.phi_if
        u_rf = reflex_output(eps_if, deps_if, mp)
        z_rf = mp.k_rfs * eps_if + mp.k_rfd * deps_if  # the reflex's argument, unclipped and unmasked
        u_n = u_h + u_rf_del
        l_cur = l_m
    else:
        l_cur = rigid_fibre_length(theta, mp)
        v_m = -r * omega / mp.l0
        if variant == "no_muscle":
            F_t = jnp.zeros_like(theta)
        else:
            A = a * force_length(l_cur, a, mp.l_sh, mp.l_oo, mp.l_shft)
            F_t = (A * force_velocity(v_m, v_max(a, mp.v_vm, mp.v_rat), mp.v_sh, mp.v_shl, mp.v_ml)
                   + passive_force(l_cur, mp.pe_sh, mp.pe_xm) + mp.d_ce * v_m)
        eps_t = jnp.zeros_like(theta)
        eps_if = jnp.zeros_like(theta)
        v_if = jnp.zeros_like(theta)
        u_rf = jnp.zeros_like(theta)
        z_rf = jnp.zeros_like(theta)
        u_n = u_h
    e_m = total_excitation(e_n, e_a)
    a_if_target = jnp.clip(u_h + mp.u_gamma, 0.0, 1.0)
    rates = dict(
        e_n=natural_excitation_rate(e_n, u_n, mp.T_en),
        a=activation_rate(a, e_m, mp.T_act, mp.T_deact),
        l_m=v_m,
        l_if=v_if,
        a_if=activation_rate(a_if, a_if_target, mp.T_act, mp.T_deact),
    )
    F = mp.F0 * F_t
    aux = dict(F=F, moment=F * r, r=r, eps_t=eps_t, eps_if=eps_if, u_rf=u_rf, z_rf=z_rf, e_m=e_m, v_m=v_m,
               l_fibre=l_cur)
    return rates, aux


#: the per-muscle entries of the continuous state (the rest, theta and omega, are the joint's)
MUSCLE_STATES = ("e_n", "a", "l_m", "l_if", "a_if")


def muscle_rates(params, theta, omega, e_n, a, l_m, l_if, a_if, u_h, e_a, u_rf_del, variant="full", split=False):
    """Per-muscle rates and auxiliary outputs, vmapped over the M muscles.

    Args:
        params: :class:`~wristjax.params.Params` (unbatched); theta [rad], omega [rad/s];
            per-muscle (M,) arrays e_n, a, l_m, l_if, a_if, u_h (descending drive),
            e_a (FES excitation of each muscle), u_rf_del (delayed reflex).
        split: static.  ``True``: e_n, a, l_m, l_if, a_if are tuples of M arrays (one per muscle),
            and every per-muscle output is too; the muscles are then evaluated one by one (a Python
            loop, M copies in the program) instead of as one vmap over the muscle axis.  Same
            arithmetic; under an outer ``vmap`` XLA then vectorises each muscle across the batch,
            where the (batch, M) layout vectorises over the muscle lanes only (M = 3 runs scalar;
            :func:`wristjax.simulate` pads them to 4; see its ``vectorize``).
    Returns:
        (rates dict of (M,) arrays [1/s or l0/s], aux dict: F [N], moment [N·m],
        r [m], eps_t, eps_if, u_rf, z_rf (k_rfs ε_if + k_rfd ε̇_if, the reflex's argument before the
        spindle's slack mask and the clip; 0 without spindles), e_m, v_m [l0/s], l_fibre).
    """
    if split:
        outs = [_one_muscle(jax.tree.map(lambda v: v[i], params.muscles), theta, omega, e_n[i], a[i], l_m[i],
                            l_if[i], a_if[i], u_h[..., i], e_a[..., i], u_rf_del[..., i], variant)
                for i in range(params.n_muscles)]
        return jax.tree.map(lambda *xs: tuple(xs), *outs)
    f = jax.vmap(_one_muscle, in_axes=(0, None, None, 0, 0, 0, 0, 0, 0, 0, 0, None))
    return f(params.muscles, theta, omega, e_n, a, l_m, l_if, a_if, u_h, e_a, u_rf_del, variant)


def muscle_sums(params, x):
    """Sums over the muscle axis of ``x`` (..., M): (..., 3) = (all muscles, flexors, extensors).

    One dot product, not three reductions: under ``vmap`` over many points XLA's CPU fusion
    otherwise copies the whole per-muscle computation into every reduction that consumes it (≈ 500
    ops per muscle, four times, in the settled muscles of the 101² map); a dot's operand is computed
    once (measured: README, "Equilibrium and stiffness maps").
    """
    roles = np.array([r == "flexor" for r in params.muscles.roles])
    w = np.stack([np.ones(roles.shape, bool), roles, ~roles], 1).astype(np.dtype(x.dtype))
    return jnp.einsum("...m,mk->...k", x, jnp.asarray(w), precision=lax.Precision.HIGHEST)


def flexor_extensor_moments(params, moments):
    """(M_mtf, M_mte) [N·m] from signed per-muscle moments (..., M): flexors' sum and -extensors' sum."""
    S = muscle_sums(params, moments)
    return S[..., 1], -S[..., 2]


def state_rates(params, y, u_h, e_a, M_e, u_rf_del, variant="full", split=False):
    """Time derivative of the continuous state ``y`` (dict: theta, omega, e_n, a, l_m, l_if, a_if).

    ``split`` (static): the per-muscle entries of ``y`` (and of the returned rates and aux) are
    tuples of M arrays, see :func:`muscle_rates`.
    Returns (dy dict, aux dict with per-muscle aux plus M_muscle, M_p, M_g [N·m]).
    """
    rates, aux = muscle_rates(params, y["theta"], y["omega"], y["e_n"], y["a"], y["l_m"], y["l_if"],
                              y["a_if"], u_h, e_a, u_rf_del, variant, split)
    M_mus = sum(aux["moment"][1:], aux["moment"][0]) if split else jnp.sum(aux["moment"])
    jp = params.joint
    dy = dict(theta=y["omega"], omega=angular_acceleration(M_mus, y["theta"], y["omega"], M_e, jp), **rates)
    aux = dict(aux, M_muscle=M_mus, M_p=passive_moment(y["theta"], y["omega"], jp),
               M_g=gravity_moment(y["theta"], jp))
    return dy, aux


def muscle_steady_states(params, theta, e_a, u_h, variant="full", guess=None, n_iter=None):
    """Steady state of every muscle at wrist angle ``theta`` (dict of (M,) arrays).

    See :func:`wristjax.muscle.steady_state`.  ``e_a``, ``u_h``: (M,) per muscle; ``guess``:
    optional (M,) warm start (intrafusal lengths ``l_if`` of a nearby steady state); ``n_iter``:
    optional static number of Newton steps of each solve.
    """
    if guess is None:
        f = jax.vmap(lambda th, e, u, mp: steady_state(th, e, u, mp, variant, None, n_iter), in_axes=(None, 0, 0, 0))
        return f(theta, e_a, u_h, params.muscles)
    f = jax.vmap(lambda th, e, u, mp, g: steady_state(th, e, u, mp, variant, g, n_iter), in_axes=(None, 0, 0, 0, 0))
    return f(theta, e_a, u_h, params.muscles, guess)


def net_moment_static(params, theta, e_a, u_h, M_e=0.0, variant="full"):
    """Net static moment [N·m] at θ with θ̇ = 0 and all muscle states at steady state.

    Σ_i F_i r_i - M_p(θ, 0) + M_g(θ) + M_e (eq. (1) right-hand side at rest).
    """
    ss = muscle_steady_states(params, theta, e_a, u_h, variant)
    jp = params.joint
    return (jnp.sum(ss["moment"]) - passive_moment(theta, 0.0, jp) + gravity_moment(theta, jp) + M_e)


def channel_to_muscles(params, e_channel):
    """Map a per-channel array (..., 2) (e_af, e_ae) to per-muscle (..., M) by each muscle's channel."""
    idx = np.asarray(params.muscles.channels, dtype=np.int32)
    return jnp.take(e_channel, idx, axis=-1)
