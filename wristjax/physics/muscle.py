"""One musculotendon unit with its spindle: contraction dynamics and steady state.

Everything here acts on ONE muscle: ``mp`` is a :class:`~wristjax.params.MuscleParams`
whose leaves are scalars (``lmt_coef``: ``(6,)``); callers ``vmap`` over muscles.

Compliant-tendon contraction (paper §II-B, MODEL.md §2): the CE length l_m is a
state; the CE velocity solves the force balance
``F_se(eps) = a f_l(l_m, a) f_v(v, a) + F_pe(l_m) + d_ce v`` (:func:`ce_velocity`).
The small parallel damping ``d_ce`` is the documented regularisation that makes
the balance solvable when a·f_l -> 0 or the tendon force exceeds the eccentric
asymptote (MODEL.md §8).

Spindle (paper §II-D, MODEL.md §4/§8): an intrafusal Hill unit spanning the fibre,
l_m = (1 - φ) l_if + φ (1 + ε_if), with l_if the intrafusal CE length in units of
its optimum (1 - φ) l0 and ε_if the strain of the sensory region.  Its CE velocity
is solved like the extrafusal one.  Intrafusal activation follows the descending
drive (α-γ co-activation), not FES.  The spindle reports max(ε_if, 0).

Steady state (:func:`steady_state`): one bracketed Newton solve per muscle, in the
intrafusal length l_if.  Given l_if, the resting spindle's strain and the fibre
length are explicit (ε_if = F_s^{-1}(a_if f_l(l_if) + F_pe(l_if)), l_m = (1 - φ) l_if
+ φ (1 + ε_if)), so no solve is nested in another; this made the steady state about
20× cheaper per evaluation than solving ε_if(l_m) inside a solve for l_m (13 µs -> 0.7 µs;
the 101² map 11× faster, benchmarks/bench_hotpath.py).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from ..solvers import root_scalar
from .curves import (
    force_length,
    passive_force,
    tendon_force,
    tendon_force_inverse,
    v_max,
)
from .geometry import moment_arm, mt_length

__all__ = [
    "tendon_strain",
    "ce_velocity",
    "spindle_strain",
    "intrafusal_velocity",
    "reflex_output",
    "spindle_static_strain",
    "steady_state",
    "rigid_fibre_length",
]

_EPS_ITERS = 12
_LIF_ITERS = 10
_LIF_ITERS_WARM = 4
_LIF_XTOL_EPS = 100.0  # a cold l_if solve stops after a Newton step <= 100 eps (relative): converged


# ---------------------------------------------------------------------------------------
# velocity solve (shared by extrafusal and intrafusal CE)
# ---------------------------------------------------------------------------------------
def _quadratic_roots(a2, b2, c2):
    """Both roots of a2 x² + b2 x + c2 = 0 (a2 > 0, b2² - 4 a2 c2 >= 0), in the cancellation-free form."""
    disc = jnp.maximum(b2 * b2 - 4.0 * a2 * c2, 0.0)
    sq = jnp.sqrt(jnp.where(disc > 0.0, disc, 1.0)) * (disc > 0.0)
    q = -0.5 * (b2 + jnp.where(b2 >= 0.0, sq, -sq))
    qs = jnp.where(q != 0.0, q, 1.0)
    r1 = jnp.where(q != 0.0, q / a2, 0.0)
    r2 = jnp.where(q != 0.0, c2 / qs, 0.0)
    return r1, r2


def _solve_velocity(A, R, d, vmax, v_sh, v_shl, v_ml):
    """v with A f_v(v) + d v = R, in closed form; A = a f_l >= 0, d > 0 (monotone, unique root).

    On each branch of eq. (6) the balance is a quadratic in v once multiplied by f_v's
    (positive) denominator, so no iteration is needed:

    * R < -d vmax: v < -vmax, where f_v = 0, so v = R/d;
    * -d vmax <= R <= A: v ∈ [-vmax, 0] (Hill hyperbola, s = v_sh):
      d v² - (A s + d s vmax + R) v - s vmax (A - R) = 0, the non-positive root;
    * R > A: v > 0 (eccentric branch, c = v_sh v_shl vmax):
      d v² + (A v_ml + d c - R) v + c (A - R) = 0, the positive root.

    In each case the product of the roots has the sign that singles out the physical one.
    Exact to rounding (an 8-step Newton solve agreed to 1e-14 rad over a tremor batch) and
    differentiable by ordinary autodiff.
    """
    d = jnp.maximum(d, 1e-12)
    conc = R <= A
    c = v_sh * v_shl * vmax
    # coefficients of the branch the root lies on (one quadratic solved, not two)
    b2 = jnp.where(conc, -(A * v_sh + d * v_sh * vmax + R), A * v_ml + d * c - R)
    c2 = jnp.where(conc, -v_sh * vmax, c) * (A - R)
    r1, r2 = _quadratic_roots(d, b2, c2)
    v = jnp.where(conc, jnp.clip(jnp.minimum(r1, r2), -vmax, 0.0), jnp.maximum(jnp.maximum(r1, r2), 0.0))
    return jnp.where(R < -d * vmax, R / d, v)


def tendon_strain(l_m, theta, mp):
    """Tendon strain ε = (L_MT(θ) - l0 l_m - l_ts) / l_ts (dimensionless)."""
    return (mt_length(theta, mp.lmt_coef) - mp.l0 * l_m - mp.l_ts) / mp.l_ts


def ce_velocity(l_m, a, F_t, mp):
    """Extrafusal CE velocity [l0/s] from the force balance with a compliant tendon.

    Solves F_t = a f_l(l_m, a) f_v(v, a) + F_pe(l_m) + d_ce v (eqs. (3)-(9)) by
    the closed-form roots of :func:`_solve_velocity`; differentiable.

    Args: l_m normalised CE length; a activation; F_t tendon force / F0; mp one muscle.
    """
    A = a * force_length(l_m, a, mp.l_sh, mp.l_oo, mp.l_shft)
    R = F_t - passive_force(l_m, mp.pe_sh, mp.pe_xm)
    return _solve_velocity(A, R, mp.d_ce, v_max(a, mp.v_vm, mp.v_rat), mp.v_sh, mp.v_shl, mp.v_ml)


def spindle_strain(l_m, l_if, mp):
    """Sensory-region strain ε_if from l_m = (1 - φ) l_if + φ (1 + ε_if)."""
    phi = mp.phi_if
    return (l_m - (1.0 - phi) * l_if) / phi - 1.0


def intrafusal_velocity(l_if, a_if, eps_if, mp):
    """Intrafusal CE velocity [l_if0/s]: F_s(ε_if) = a_if f_l f_v(v) + F_pe(l_if) + d_if v."""
    F_s = tendon_force(eps_if, mp.se_sh, mp.eps0_if)
    A = a_if * force_length(l_if, a_if, mp.l_sh, mp.l_oo, mp.l_shft)
    R = F_s - passive_force(l_if, mp.pe_sh, mp.pe_xm)
    return _solve_velocity(A, R, mp.d_if, v_max(a_if, mp.v_vm_if, mp.v_rat), mp.v_sh, mp.v_shl, mp.v_ml)


def reflex_output(eps_if, eps_if_rate, mp):
    """Spindle output u_rf = max(k_rfs ε⁺ + k_rfd ε̇⁺, 0), eq. (12), before the delay.

    The spindle reports ε⁺ = max(ε_if, 0) (a slack sensory region reports 0, never a
    negative strain; MODEL.md §8) and its rate only while taut.
    """
    taut = eps_if > 0.0
    e = jnp.where(taut, eps_if, 0.0)
    r = jnp.where(taut, eps_if_rate, 0.0)
    return jnp.maximum(mp.k_rfs * e + mp.k_rfd * r, 0.0)


def rigid_fibre_length(theta, mp):
    """Fibre length with a rigid tendon (l_t = l_ts): (L_MT(θ) - l_ts) / l0."""
    return (mt_length(theta, mp.lmt_coef) - mp.l_ts) / mp.l0


# ---------------------------------------------------------------------------------------
# steady state (v = 0, a = e_m, static reflex)
# ---------------------------------------------------------------------------------------
def _g_spindle(eps, args):
    l_m, a_if, phi, se_sh, eps0_if, l_sh, l_oo, l_shft, pe_sh, pe_xm = args
    l_if = (l_m - phi * (1.0 + eps)) / (1.0 - phi)
    return (tendon_force(eps, se_sh, eps0_if) - a_if * force_length(l_if, a_if, l_sh, l_oo, l_shft)
            - passive_force(l_if, pe_sh, pe_xm))


def spindle_static_strain(l_m, a_if, mp):
    """Steady sensory-region strain ε_if >= 0 at fibre length l_m (intrafusal v = 0).

    Solves F_s(ε) = a_if f_l(l_if) + F_pe(l_if), l_if = (l_m - φ(1 + ε))/(1 - φ);
    returns 0 when the spindle is slack (the balance holds at ε <= 0).
    """
    args = (l_m, a_if, mp.phi_if, mp.se_sh, mp.eps0_if, mp.l_sh, mp.l_oo, mp.l_shft, mp.pe_sh, mp.pe_xm)
    g0 = _g_spindle(jnp.zeros_like(l_m), args)
    l_if0 = (l_m - mp.phi_if) / (1.0 - mp.phi_if)
    hi = tendon_force_inverse(a_if + passive_force(l_if0, mp.pe_sh, mp.pe_xm) + 1e-9, mp.se_sh, mp.eps0_if)
    eps = root_scalar(_g_spindle, args, jnp.zeros_like(l_m), hi, 0.5 * hi, _EPS_ITERS, "chandrupatla")
    return jnp.where(g0 >= 0.0, 0.0, eps)


def _spindle_from_lif(l_if, a_if, mp):
    """Sensory strain ε_if >= 0 and fibre length l_m of a spindle in balance at intrafusal length l_if.

    With the intrafusal CE at rest its force a_if f_l(l_if) + F_pe(l_if) is carried by
    the sensory region, so ε_if = F_s^{-1}(that force) (closed form, eq. (9) inverted;
    0 when the force is 0: a passive spindle with l_if <= 1 is slack), and
    l_m = (1 - φ) l_if + φ (1 + ε_if).  This explicit map replaces a nested solve.
    """
    F_if = a_if * force_length(l_if, a_if, mp.l_sh, mp.l_oo, mp.l_shft) + passive_force(l_if, mp.pe_sh, mp.pe_xm)
    eps_if = tendon_force_inverse(F_if, mp.se_sh, mp.eps0_if)
    l_m = (1.0 - mp.phi_if) * l_if + mp.phi_if * (1.0 + eps_if)
    return l_m, eps_if


def _rest_intrafusal_length(l_if_taut, a_if):
    """Rest intrafusal length of a spindle whose balance is solved in the taut-parametrisation.

    The steady-state solve parametrises the fibre length by the intrafusal length at which the
    sensory region is just taut (``l_if_taut``: l_m = (1 - φ) l_if + φ (1 + ε_if)).  A passive
    spindle (a_if = 0) that is slack, l_m <= 1 (equivalently ``l_if_taut <= 1``), is in balance
    for every l_if in [l_if_taut, 1]; MODEL.md §8 takes the intrafusal CE at its optimum,
    l_if = 1, so the spindle is silent at rest and stays silent until the fibre is stretched
    past l_m = 1.  A taut spindle (l_m > 1, or a_if > 0: fusimotor drive) has a unique rest
    state, returned unchanged.
    """
    return jnp.where(a_if <= 0.0, jnp.maximum(l_if_taut, 1.0), l_if_taut)


def _static_activation(eps_if, e_a, u_h, mp):
    u_rf = jnp.maximum(mp.k_rfs * eps_if, 0.0)
    return jnp.clip(u_h + u_rf + e_a, 0.0, 1.0), u_rf


def _q_fibre(l_if, args):
    """Fibre force balance (/F0) at steady state, as a function of the intrafusal length l_if."""
    theta, e_a, u_h, a_if, mp = args
    l_m, eps_if = _spindle_from_lif(l_if, a_if, mp)
    a, _ = _static_activation(eps_if, e_a, u_h, mp)
    eps = tendon_strain(l_m, theta, mp)
    return (tendon_force(eps, mp.se_sh, mp.eps0_se) - a * force_length(l_m, a, mp.l_sh, mp.l_oo, mp.l_shft)
            - passive_force(l_m, mp.pe_sh, mp.pe_xm))


def steady_state(theta, e_a, u_h, mp, variant: str = "full", guess=None, n_iter: int | None = None):
    """Steady state of one muscle at a fixed wrist angle (θ̇ = 0).

    Fibre (and intrafusal) lengths in force balance at zero velocity, a = e_m,
    natural excitation at its static value e_n = u_h + u_rf with the static reflex
    u_rf = k_rfs ε_if (MODEL.md §6).  A slack muscle (a = 0, slack tendon) takes the
    length at which its tendon just becomes taut (MODEL.md §8).  (About 60 lines of body, one
    straight chain: bracket, solve, slack re-anchoring, rest state; split, the pieces would pass a
    dozen intermediate arrays between them.)

    Args:
        theta: wrist angle [rad]; e_a: FES excitation of this muscle; u_h: descending
            drive; mp: one muscle's parameters; variant: "full" (compliant tendon and
            spindle), "simplified" (rigid tendon, no reflex) or "no_muscle" (as
            "simplified", force reported 0); guess: optional warm start, the intrafusal
            length ``l_if`` of a nearby steady state (e.g. the previous iterate of an outer
            solve).  With a guess the solve takes ``_LIF_ITERS_WARM`` Newton steps; without one
            it stops once a Newton step is below ``_LIF_XTOL_EPS`` machine eps (relative), after
            at most ``_LIF_ITERS`` evaluations (under ``vmap`` the batch's slowest element
            decides); check ``residual`` (the solve is bracketed, so a poor guess costs
            accuracy, never a wrong bracket).
        n_iter: optional static number of Newton steps instead of those defaults (for callers
            whose guess is known to be close, e.g. the map's table-interpolated warm starts).

    Returns:
        dict with ``l_m``, ``l_if`` (the rest intrafusal length: 1 for a slack passive
        spindle, MODEL.md §8), ``a``, ``a_if``, ``e_n``, ``eps_if``, ``u_rf``,
        ``eps_t`` (tendon strain), ``F_norm`` (force / F0), ``F`` [N], ``r`` [m],
        ``moment`` [N·m] (signed, + = flexing), ``residual`` (force balance / F0) and
        ``x_warm`` (the solve's coordinate, the intrafusal length at which the sensory region
        is just taut; pass it as ``guess`` to warm-start a nearby solve).
    """
    a_if = jnp.clip(u_h + mp.u_gamma, 0.0, 1.0)
    r = moment_arm(theta, mp.lmt_coef)
    l_rigid = rigid_fibre_length(theta, mp)
    if variant == "full":
        # One bracketed solve in the intrafusal length l_if: the spindle balance is explicit
        # in l_if (see _spindle_from_lif), so no solve is nested in another.
        phi = mp.phi_if
        args = (theta, e_a, u_h, a_if, mp)
        F_hi = 1.0 + passive_force(l_rigid, mp.pe_sh, mp.pe_xm)
        eps_lo = tendon_force_inverse(F_hi + 1e-9, mp.se_sh, mp.eps0_se)
        l_lo = l_rigid - eps_lo * mp.l_ts / mp.l0  # tendon force above any fibre force: q > 0
        lif_hi = (l_rigid - phi) / (1.0 - phi)  # l_m(lif_hi) >= l_rigid: slack tendon, q <= 0
        eps_if_max = tendon_force_inverse(a_if + passive_force(lif_hi, mp.pe_sh, mp.pe_xm), mp.se_sh, mp.eps0_if)
        lif_lo = (l_lo - phi * (1.0 + eps_if_max)) / (1.0 - phi)  # l_m(lif_lo) <= l_lo
        # initial guess: tendon stretched by the force at the rigid length (no reflex)
        a0 = jnp.clip(u_h + e_a, 0.0, 1.0)
        F_g = a0 * force_length(l_rigid, a0, mp.l_sh, mp.l_oo, mp.l_shft) + passive_force(
            l_rigid, mp.pe_sh, mp.pe_xm)
        x0 = l_rigid - tendon_force_inverse(F_g, mp.se_sh, mp.eps0_se) * mp.l_ts / mp.l0
        _, eps_g = _spindle_from_lif((x0 - phi) / (1.0 - phi), a_if, mp)
        lif0 = (x0 - phi * (1.0 + eps_g)) / (1.0 - phi)
        steps = n_iter if n_iter is not None else (_LIF_ITERS if guess is None else _LIF_ITERS_WARM)
        # a cold solve stops once converged (at most _LIF_ITERS evaluations; under vmap the batch's
        # slowest element decides); warm starts and an explicit n_iter keep their fixed step count
        cold = guess is None and n_iter is None
        xtol = _LIF_XTOL_EPS * float(jnp.finfo(jnp.result_type(lif0)).eps) if cold else None
        l_if = root_scalar(_q_fibre, args, lif_lo, lif_hi, lif0 if guess is None else guess, steps, "newton", xtol)
        l_m, eps_if = _spindle_from_lif(l_if, a_if, mp)
        # A slack muscle (the fibre pulls nothing: a f_l + F_pe = 0) balances for every
        # l_m >= l_rigid; the residual is flat there, so the implicit-function rule of the
        # solve gives dl_if = 0 although the chosen length (tendon just taut, l_m = l_rigid)
        # moves with theta and the geometry.  Re-anchor l_if on l_m(l_if) = l_rigid by one
        # Newton step: same value, and the implicit derivative of that condition.
        a_s, _ = _static_activation(eps_if, e_a, u_h, mp)
        slack = a_s * force_length(l_m, a_s, mp.l_sh, mp.l_oo, mp.l_shft) + passive_force(
            l_m, mp.pe_sh, mp.pe_xm) <= 0.0
        l_if_c = lax.stop_gradient(l_if)
        dlm = lax.stop_gradient(jax.jvp(lambda x: _spindle_from_lif(x, a_if, mp)[0], (l_if_c,),
                                        (jnp.ones_like(l_if_c),))[1])
        l_if_taut = l_if_c - (_spindle_from_lif(l_if_c, a_if, mp)[0] - l_rigid) / dlm
        l_if = jnp.where(slack, l_if_taut, l_if)
        l_m, eps_if = _spindle_from_lif(l_if, a_if, mp)
        a, u_rf = _static_activation(eps_if, e_a, u_h, mp)
        eps_t = tendon_strain(l_m, theta, mp)
        x_warm = l_if
        l_if = _rest_intrafusal_length(l_if, a_if)
        F_norm = tendon_force(eps_t, mp.se_sh, mp.eps0_se)
        residual = F_norm - a * force_length(l_m, a, mp.l_sh, mp.l_oo, mp.l_shft) - passive_force(
            l_m, mp.pe_sh, mp.pe_xm)
    else:
        l_m = l_rigid
        a = jnp.clip(u_h + e_a, 0.0, 1.0)
        eps_if = jnp.zeros_like(theta)
        u_rf = jnp.zeros_like(theta)
        eps_t = jnp.zeros_like(theta)
        F_norm = a * force_length(l_m, a, mp.l_sh, mp.l_oo, mp.l_shft) + passive_force(l_m, mp.pe_sh, mp.pe_xm)
        residual = jnp.zeros_like(theta)
        if variant == "no_muscle":
            F_norm = jnp.zeros_like(F_norm)
        x_warm = (l_m - mp.phi_if * (1.0 + eps_if)) / (1.0 - mp.phi_if)
        l_if = _rest_intrafusal_length(x_warm, a_if)
    F = mp.F0 * F_norm
    return dict(l_m=l_m, l_if=l_if, a=a, a_if=a_if, e_n=u_h + u_rf, eps_if=eps_if, u_rf=u_rf,
                eps_t=eps_t, F_norm=F_norm, F=F, r=r, moment=F * r, residual=residual, x_warm=x_warm)
