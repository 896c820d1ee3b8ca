"""The muscle hot path as it was before the optimisation of issue 7 (commit e875d44), for before/after timing.

Not part of the library.  Two pieces were replaced in ``wristjax/muscle.py``:

* ``_solve_velocity``: the compliant-tendon CE velocity by 8 safeguarded Newton steps from the
  closed-form d = 0 inverse (now: the closed-form root of a quadratic on each force-velocity branch);
* ``steady_state`` (full variant): the fibre length by 12 Chandrupatla steps, each of whose residual
  evaluations solved the spindle strain by another 12 Chandrupatla steps (now: one 10-step Newton
  solve in the intrafusal length, in which the spindle balance is explicit).

:func:`patched` swaps these old versions into wristjax for the duration of a ``with`` block (and clears
JAX's caches on entry and exit), so the same public calls can be timed both ways in one process.
"""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp

from wristjax.physics.curves import (
    force_length,
    force_velocity,
    force_velocity_inverse,
    passive_force,
    tendon_force,
    tendon_force_inverse,
)
from wristjax.physics.geometry import moment_arm
from wristjax.physics.muscle import rigid_fibre_length, spindle_static_strain, tendon_strain
from wristjax.physics.muscle import steady_state as _current_steady_state
from wristjax.solvers import root_scalar

_V_ITERS = 8
_LM_ITERS = 12


def _h_velocity(v, args):
    A, R, d, vmax, v_sh, v_shl, v_ml = args
    return A * force_velocity(v, vmax, v_sh, v_shl, v_ml) + d * v - R


def _solve_velocity(A, R, d, vmax, v_sh, v_shl, v_ml):
    """v with A f_v(v) + d v = R; A = a f_l >= 0, d > 0 (monotone, unique root).

    Region analysis gives a tight bracket and an exact d = 0 initial guess from the
    closed-form inverse of eq. (6): R < -d vmax -> v = R/d (below -vmax); R <= A ->
    v in [-vmax, 0]; else v > 0.
    """
    d = jnp.maximum(d, 1e-12)
    Asafe = jnp.maximum(A, 1e-30)
    v_cf = force_velocity_inverse(R / Asafe, vmax, v_sh, v_shl, v_ml)
    # region B: [-vmax, 0]
    loB, hiB = -vmax, jnp.zeros_like(vmax)
    x0B = jnp.clip(v_cf, -vmax, 0.0)
    # region C: v > 0, bracket [max(0, (R - A v_ml)/d), min((R - A)/d, v_cf)]
    loC = jnp.maximum(0.0, (R - A * v_ml) / d)
    hiC = (R - A) / d
    hiC = jnp.where(R < A * v_ml, jnp.minimum(hiC, v_cf), hiC)
    hiC = jnp.maximum(hiC, loC)
    x0C = hiC
    inA = R < -d * vmax
    inB = (~inA) & (R <= A)
    lo = jnp.where(inB, loB, loC)
    hi = jnp.where(inB, hiB, hiC)
    x0 = jnp.where(inB, x0B, x0C)
    # region A handled exactly; give the solver a harmless bracket there
    lo = jnp.where(inA, -2.0 * vmax, lo)
    hi = jnp.where(inA, -vmax, hi)
    v = root_scalar(_h_velocity, (A, R, d, vmax, v_sh, v_shl, v_ml), lo, hi, x0, _V_ITERS)
    return jnp.where(inA, R / d, v)


def _activation_static(l_m, e_a, u_h, a_if, mp):
    eps_if = spindle_static_strain(l_m, a_if, mp)
    u_rf = jnp.maximum(mp.k_rfs * eps_if, 0.0)
    return jnp.clip(u_h + u_rf + e_a, 0.0, 1.0), eps_if, u_rf


def _q_fibre(l_m, args):
    theta, e_a, u_h, a_if, mp = args
    eps = tendon_strain(l_m, theta, mp)
    a, _, _ = _activation_static(l_m, e_a, u_h, a_if, mp)
    return (tendon_force(eps, mp.se_sh, mp.eps0_se) - a * force_length(l_m, a, mp.l_sh, mp.l_oo, mp.l_shft)
            - passive_force(l_m, mp.pe_sh, mp.pe_xm))


def steady_state(theta, e_a, u_h, mp, variant: str = "full", guess=None):  # guess: ignored (no warm start then)
    """The old steady state: fibre length by Chandrupatla around a nested spindle solve.

    Same signature and outputs as :func:`wristjax.physics.muscle.steady_state` (``guess`` is ignored).
    """
    if variant != "full":  # unchanged by the optimisation: the library's own code
        return _current_steady_state(theta, e_a, u_h, mp, variant)
    a_if = jnp.clip(u_h + mp.u_gamma, 0.0, 1.0)
    r = moment_arm(theta, mp.lmt_coef)
    l_rigid = rigid_fibre_length(theta, mp)
    args = (theta, e_a, u_h, a_if, mp)
    F_hi = 1.0 + passive_force(l_rigid, mp.pe_sh, mp.pe_xm)
    eps_lo = tendon_force_inverse(F_hi + 1e-9, mp.se_sh, mp.eps0_se)
    l_lo = l_rigid - eps_lo * mp.l_ts / mp.l0
    # initial guess: tendon stretched by the force at the rigid length (no reflex)
    a0 = jnp.clip(u_h + e_a, 0.0, 1.0)
    F_g = a0 * force_length(l_rigid, a0, mp.l_sh, mp.l_oo, mp.l_shft) + passive_force(
        l_rigid, mp.pe_sh, mp.pe_xm)
    x0 = l_rigid - tendon_force_inverse(F_g, mp.se_sh, mp.eps0_se) * mp.l_ts / mp.l0
    l_m = root_scalar(_q_fibre, args, l_lo, l_rigid, x0, _LM_ITERS, "chandrupatla")
    a, eps_if, u_rf = _activation_static(l_m, e_a, u_h, a_if, mp)
    eps_t = tendon_strain(l_m, theta, mp)
    F_norm = tendon_force(eps_t, mp.se_sh, mp.eps0_se)
    residual = F_norm - a * force_length(l_m, a, mp.l_sh, mp.l_oo, mp.l_shft) - passive_force(
        l_m, mp.pe_sh, mp.pe_xm)
    l_if = (l_m - mp.phi_if * (1.0 + eps_if)) / (1.0 - mp.phi_if)
    return dict(l_m=l_m, l_if=l_if, a=a, a_if=a_if, e_n=u_h + u_rf, eps_if=eps_if, u_rf=u_rf, eps_t=eps_t,
                F_norm=F_norm, F=mp.F0 * F_norm, r=r, moment=mp.F0 * F_norm * r, residual=residual,
                x_warm=l_if)  # the solve coordinate the warm starts read (taut-spindle length here)


@contextlib.contextmanager
def patched():
    """Run wristjax with the old velocity solve and the old nested steady state inside the block."""
    import wristjax.model as model
    import wristjax.physics.muscle as muscle

    saved = (muscle._solve_velocity, muscle.steady_state, model.steady_state)
    jax.clear_caches()
    muscle._solve_velocity = _solve_velocity
    muscle.steady_state = steady_state
    model.steady_state = steady_state
    try:
        yield
    finally:
        muscle._solve_velocity, muscle.steady_state, model.steady_state = saved
        jax.clear_caches()
