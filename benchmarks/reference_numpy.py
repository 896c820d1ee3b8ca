"""Independent NumPy/SciPy reference implementation of the wrist model, point by point.

Written from ``../shared/MODEL.md`` §2-§6/§8 and the paper (Bó et al., eqs. (1)-(12)),
WITHOUT importing wristjax's physics: only the parameter values are taken from
:func:`wristjax.params.default_params` (or any :class:`wristjax.params.Params`),
converted to plain Python floats by :func:`numpy_params`.  Everything here is
scalar, plain Python / ``math`` / SciPy (``brentq``, ``solve_ivp``); it is the
same-model baseline of the benchmark suite and the cross-check of the tests
(``tests/test_reference.py``).

Conventions (the same as wristjax, so results are comparable):

* θ [rad], + = flexion; moment arms signed, r(θ) = -dL_MT/dθ [m]; a muscle's
  moment is F·r [N·m] (+ = flexing).  M_mtf = Σ_flexors F r, M_mte = -Σ_extensors F r.
* Normalised muscle units: force / F0, CE length / l0, CE velocity in l0/s,
  tendon strain ε = (L_MT - l0 l_m - l_ts)/l_ts.  The intrafusal CE length l_if
  is in units of its optimum (1 - φ) l0, with l_m = (1 - φ) l_if + φ (1 + ε_if).
* State vector of the ODE (``rhs_np``): y = [θ, ω, e_n(M), a(M), l_m(M), l_if(M),
  a_if(M)] (the ordering of wristjax's continuous state), length 2 + 5M.  In the
  simplified variant l_m, l_if and a_if are carried with zero rate (unused).
* FES enters as the direct excitations e_af (flexor channel, muscles with
  channel 0) and e_ae (extensor channel, channel 1), as in the paper's maps; no
  pulse-level FES here.

Reflex in the ODE: the delay-free right-hand side has **no delay line**.
``reflex="off"`` (default) sets u_rf = 0 (equivalently k_rfs = k_rfd = 0; compare
with wristjax run with ``params.replace(k_rfs=0.0, k_rfd=0.0)``);
``reflex="undelayed"`` feeds u_rf = max(k_rfs ε⁺ + k_rfd ε̇⁺, 0) back with zero
delay (not the wristjax model, which delays it by τ_d).  The static functions
(steady state, net moment, equilibrium, stiffness) include the static reflex
u_rf = k_rfs ε_if, as MODEL.md §6 prescribes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

__all__ = [
    "numpy_params",
    "f_l", "v_max_of", "f_v", "F_pe", "k_se_of", "F_se",
    "mt_length_np", "moment_arm_np",
    "passive_moment_np", "gravity_moment_np",
    "spindle_static_strain_np", "steady_state_np",
    "net_moment_np", "muscle_moments_np", "equilibrium_np", "stiffness_fd_np",
    "solve_velocity_np", "InputsNP", "rhs_np", "initial_state_np", "simulate_np", "simulate_delayed_np",
]

_XTOL = 1e-14
_RTOL = 8.9e-16

MUSCLE_KEYS = ("F0", "l0", "l_ts", "l_sh", "l_oo", "l_shft", "v_sh", "v_shl", "v_ml", "v_vm", "v_rat",
               "pe_sh", "pe_xm", "se_sh", "eps0_se", "d_ce", "T_en", "T_act", "T_deact", "phi_if", "eps0_if",
               "v_vm_if", "d_if", "u_gamma", "k_rfs", "k_rfd", "tau_d")
JOINT_KEYS = ("J", "k_p", "b_p", "k_pg_f", "k_pe_f", "k_pg_e", "k_pe_e", "m_h", "d_h", "g", "pronation",
              "elevation", "theta_min", "theta_max")


# ---------------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------------
def numpy_params(params=None) -> dict:
    """Plain-Python copy of a wristjax parameter set.

    Args:
        params: a :class:`wristjax.params.Params` (unbatched) or None for
            ``default_params()`` (FCR, ECRL, ECRB).

    Returns:
        dict(muscles=[dict per muscle: floats, ``coef`` tuple of 6 floats [m],
        ``channel`` 0/1, ``role``, ``name``], joint=dict of floats).
    """
    if params is None:
        from wristjax.params import default_params  # parameter VALUES only

        params = default_params()
    mp, jp = params.muscles, params.joint
    M = len(mp.names)
    muscles = []
    for i in range(M):
        d = {k: float(np.asarray(getattr(mp, k))[i]) for k in MUSCLE_KEYS}
        d["coef"] = tuple(float(c) for c in np.asarray(mp.lmt_coef)[i])
        d["channel"] = int(mp.channels[i])
        d["role"] = mp.roles[i]
        d["name"] = mp.names[i]
        muscles.append(d)
    joint = {k: float(np.asarray(getattr(jp, k))) for k in JOINT_KEYS}
    return dict(muscles=muscles, joint=joint)


# ---------------------------------------------------------------------------------------
# Winters curves, eqs. (3)-(9) with the MODEL.md §2 fixes
# ---------------------------------------------------------------------------------------
def f_l(l, a, m):
    """Force-length factor, eqs. (4)-(5): exp(-((l - l_oo - l_shft (1 - a)) / l_sh)^2)."""
    lmax = m["l_oo"] + m["l_shft"] * (1.0 - a)
    return math.exp(-(((l - lmax) / m["l_sh"]) ** 2))


def v_max_of(a, v_vm, v_rat):
    """v_max [l0/s], eq. (7)."""
    return v_vm * (v_rat + a * (1.0 - v_rat))


def f_v(v, vmax, m):
    """Force-velocity factor, eq. (6) (0 below -vmax, Hill hyperbola, eccentric branch)."""
    if v < -vmax:
        return 0.0
    if v <= 0.0:
        return m["v_sh"] * (vmax + v) / (m["v_sh"] * vmax - v)
    c = m["v_sh"] * m["v_shl"] * vmax
    return (c + m["v_ml"] * v) / (c + v)


def F_pe(l, m):
    """Parallel element, eq. (8) with the sign fixed: (e^{pe_sh (l-1)/pe_xm} - 1)/(e^{pe_sh} - 1), l > 1."""
    if l <= 1.0:
        return 0.0
    return math.expm1(m["pe_sh"] * (l - 1.0) / m["pe_xm"]) / math.expm1(m["pe_sh"])


def k_se_of(se_sh, eps0):
    """Linear-branch slope of eq. (9) from slope continuity at eps0 (σ0 = 1)."""
    # d/dε [(e^{se_sh ε/ε0} - 1)/(e^{se_sh} - 1)] at ε0
    return se_sh / eps0 * math.exp(se_sh) / math.expm1(se_sh)


def F_se(eps, se_sh, eps0):
    """Series element, eq. (9): 0 for ε <= 0, exponential toe to 1 at ε0, then linear."""
    if eps <= 0.0:
        return 0.0
    if eps <= eps0:
        return math.expm1(se_sh * eps / eps0) / math.expm1(se_sh)
    return 1.0 + k_se_of(se_sh, eps0) * (eps - eps0)


# ---------------------------------------------------------------------------------------
# geometry and joint
# ---------------------------------------------------------------------------------------
#: θ range [rad] of the L_MT fits; outside it L_MT continues linearly (C¹), MODEL.md §5.
FIT_LO, FIT_HI = -1.22, 1.22


def _poly_np(theta, coef):
    return sum(c * theta ** k for k, c in enumerate(coef))


def _dpoly_np(theta, coef):
    return sum(k * c * theta ** (k - 1) for k, c in enumerate(coef) if k > 0)


def mt_length_np(theta, coef):
    """L_MT(θ) = Σ c_k θ^k [m] on [FIT_LO, FIT_HI]; beyond, the tangent line at the range end."""
    if theta > FIT_HI:
        return _poly_np(FIT_HI, coef) + _dpoly_np(FIT_HI, coef) * (theta - FIT_HI)
    if theta < FIT_LO:
        return _poly_np(FIT_LO, coef) + _dpoly_np(FIT_LO, coef) * (theta - FIT_LO)
    return _poly_np(theta, coef)


def moment_arm_np(theta, coef):
    """r(θ) = -dL_MT/dθ [m] (the range-end value beyond the fit's range)."""
    return -_dpoly_np(min(max(theta, FIT_LO), FIT_HI), coef)


def passive_moment_np(theta, omega, j):
    """Two-sided passive joint moment M_p [N·m] (MODEL.md §8, dossier §1.3)."""
    return (j["k_p"] * theta + j["b_p"] * omega + j["k_pg_f"] * math.expm1(j["k_pe_f"] * theta)
            - j["k_pg_e"] * math.expm1(-j["k_pe_e"] * theta))


def gravity_moment_np(theta, j):
    """M_g = m_h g d_h cos(pronation) cos(θ + elevation) [N·m] (MODEL.md §5)."""
    return j["m_h"] * j["g"] * j["d_h"] * math.cos(j["pronation"]) * math.cos(theta + j["elevation"])


# ---------------------------------------------------------------------------------------
# steady state of one muscle
# ---------------------------------------------------------------------------------------
def spindle_static_strain_np(l_m, a_if, m):
    """Static sensory-region strain ε_if >= 0 (intrafusal CE at rest), MODEL.md §4/§8.

    Solves F_se(ε; se_sh, eps0_if) = a_if f_l(l_if) + F_pe(l_if) with
    l_if = (l_m - φ(1 + ε))/(1 - φ); 0 when the balance holds at ε <= 0 (slack).
    """
    phi = m["phi_if"]

    def g(eps):
        l_if = (l_m - phi * (1.0 + eps)) / (1.0 - phi)
        return F_se(eps, m["se_sh"], m["eps0_if"]) - a_if * f_l(l_if, a_if, m) - F_pe(l_if, m)

    if g(0.0) >= 0.0:
        return 0.0
    hi = m["eps0_if"]
    while g(hi) <= 0.0:
        hi *= 2.0
        if hi > 1e3:
            raise RuntimeError("spindle strain bracket not found")
    return brentq(g, 0.0, hi, xtol=_XTOL, rtol=_RTOL)


def _activation_static(l_m, e_a, u_h, m):
    a_if = min(max(u_h + m["u_gamma"], 0.0), 1.0)
    eps_if = spindle_static_strain_np(l_m, a_if, m)
    u_rf = max(m["k_rfs"] * eps_if, 0.0)
    return min(max(u_h + e_a + u_rf, 0.0), 1.0), eps_if, u_rf, a_if


def steady_state_np(theta, e_a, u_h, m, variant="full"):
    """Steady state of one muscle at a fixed angle (v = 0, a = e_m, static reflex).

    Full: fibre length from F_se(ε_t(l_m)) = a f_l(l_m, a) + F_pe(l_m) by brentq on
    [l_lo, l_rigid] (l_rigid: tendon at slack length; l_lo: tendon force 1 + F_pe(l_rigid),
    above anything the fibre can hold), with a = clip(u_h + e_a + k_rfs ε_if(l_m), 0, 1).
    A slack muscle (zero force at l_rigid) takes l_rigid.  Simplified/no_muscle: rigid
    tendon, no reflex (force 0 for no_muscle).

    Args: theta [rad]; e_a FES excitation; u_h descending drive; m one muscle (dict from
        :func:`numpy_params`); variant "full" | "simplified" | "no_muscle".

    Returns: dict(l_m, a, eps_if, u_rf, eps_t, F_norm, F [N], r [m], moment [N·m], residual).
    """
    L = mt_length_np(theta, m["coef"])
    r = moment_arm_np(theta, m["coef"])
    l_rigid = (L - m["l_ts"]) / m["l0"]
    if variant == "full":
        def q(l):
            eps = (L - m["l0"] * l - m["l_ts"]) / m["l_ts"]
            a, _, _, _ = _activation_static(l, e_a, u_h, m)
            return F_se(eps, m["se_sh"], m["eps0_se"]) - a * f_l(l, a, m) - F_pe(l, m)

        q_hi = q(l_rigid)
        if q_hi >= 0.0:  # slack muscle: zero force with the tendon just taut
            l_m = l_rigid
        else:
            F_top = 1.0 + F_pe(l_rigid, m) + 1e-9
            # invert the tendon curve for the bracket end (toe or linear branch)
            if F_top <= 1.0:
                eps_top = m["eps0_se"] * math.log1p(F_top * math.expm1(m["se_sh"])) / m["se_sh"]
            else:
                eps_top = m["eps0_se"] + (F_top - 1.0) / k_se_of(m["se_sh"], m["eps0_se"])
            l_lo = l_rigid - eps_top * m["l_ts"] / m["l0"]
            l_m = brentq(q, l_lo, l_rigid, xtol=_XTOL, rtol=_RTOL)
        a, eps_if, u_rf, _ = _activation_static(l_m, e_a, u_h, m)
        eps_t = (L - m["l0"] * l_m - m["l_ts"]) / m["l_ts"]
        F_norm = F_se(eps_t, m["se_sh"], m["eps0_se"])
        residual = F_norm - a * f_l(l_m, a, m) - F_pe(l_m, m)
    elif variant in ("simplified", "no_muscle"):
        l_m = l_rigid
        a = min(max(u_h + e_a, 0.0), 1.0)
        eps_if = u_rf = eps_t = residual = 0.0
        F_norm = a * f_l(l_m, a, m) + F_pe(l_m, m) if variant == "simplified" else 0.0
    else:
        raise ValueError(f"variant must be 'full', 'simplified' or 'no_muscle', got {variant!r}")
    F = m["F0"] * F_norm
    return dict(l_m=l_m, a=a, eps_if=eps_if, u_rf=u_rf, eps_t=eps_t, F_norm=F_norm, F=F, r=r,
                moment=F * r, residual=residual)


# ---------------------------------------------------------------------------------------
# joint statics
# ---------------------------------------------------------------------------------------
def _per_muscle(x, M):
    x = np.broadcast_to(np.asarray(x, dtype=float), (M,))
    return [float(v) for v in x]


def muscle_moments_np(theta, e_af, e_ae, u_h, P, variant="full"):
    """Signed per-muscle static moments F_i r_i [N·m] (list), at θ with settled muscles."""
    ms = P["muscles"]
    uh = _per_muscle(u_h, len(ms))
    out = []
    for m, u in zip(ms, uh):
        e_a = e_af if m["channel"] == 0 else e_ae
        out.append(steady_state_np(theta, e_a, u, m, variant)["moment"])
    return out


def net_moment_np(theta, e_af, e_ae, u_h, P, M_e=0.0, variant="full"):
    """Static net moment Σ F_i r_i - M_p(θ, 0) + M_g(θ) + M_e [N·m] (eq. (1) at rest).

    Args: theta [rad]; e_af, e_ae FES channel excitations in [0, 1]; u_h scalar or (M,);
        P from :func:`numpy_params`; M_e external moment [N·m]; variant.
    """
    j = P["joint"]
    return (sum(muscle_moments_np(theta, e_af, e_ae, u_h, P, variant)) - passive_moment_np(theta, 0.0, j)
            + gravity_moment_np(theta, j) + M_e)


def equilibrium_np(e_af, e_ae, P, u_h=0.0, M_e=0.0, variant="full", step=0.02):
    """Stable equilibrium reached on release from θ = 0 (MODEL.md §6/§8).

    Marches from θ = 0 in steps of ``step`` rad in the direction the net moment pushes
    (flexion if M(0) >= 0) up to the limit of the valid range, and refines the first
    sign change (a stable root, dM/dθ < 0) with brentq.

    Returns:
        (theta [rad], status): status "converged", "at_flexion_limit" or
        "at_extension_limit" (theta is then the limit).
    """
    j = P["joint"]

    def f(th):
        return net_moment_np(th, e_af, e_ae, u_h, P, M_e, variant)

    m0 = f(0.0)
    if m0 == 0.0:
        return 0.0, "converged"
    s = 1.0 if m0 > 0.0 else -1.0
    lim = j["theta_max"] if s > 0 else j["theta_min"]
    n = int(math.ceil(abs(lim) / step))
    th_prev, f_prev = 0.0, m0
    for k in range(1, n + 1):
        th = lim if k == n else s * k * step
        fk = f(th)
        if s * fk < 0.0:
            return brentq(f, min(th_prev, th), max(th_prev, th), xtol=1e-13, rtol=_RTOL), "converged"
        if fk == 0.0:
            return th, "converged"
        th_prev, f_prev = th, fk
    return lim, ("at_flexion_limit" if s > 0 else "at_extension_limit")


def stiffness_fd_np(theta, e_af, e_ae, P, u_h=0.0, variant="full", h=1e-4):
    """Low-frequency stiffnesses by central finite differences with re-settled muscles.

    k_mtf = -dM_mtf/dθ, k_mte = dM_mte/dθ (= -d(Σ_ext F r)/dθ), k_c = k_mtf + k_mte
    = -dΣ F r/dθ, k_total = k_c + dM_p/dθ - dM_g/dθ (= -d net/dθ), all [N·m/rad].
    """
    ms, j = P["muscles"], P["joint"]
    mp = muscle_moments_np(theta + h, e_af, e_ae, u_h, P, variant)
    mm = muscle_moments_np(theta - h, e_af, e_ae, u_h, P, variant)
    fl = [m["role"] == "flexor" for m in ms]
    d = [(a - b) / (2 * h) for a, b in zip(mp, mm)]
    k_mtf = -sum(x for x, f in zip(d, fl) if f)
    k_mte = -sum(x for x, f in zip(d, fl) if not f)
    k_c = k_mtf + k_mte
    dMp = (passive_moment_np(theta + h, 0.0, j) - passive_moment_np(theta - h, 0.0, j)) / (2 * h)
    dMg = (gravity_moment_np(theta + h, j) - gravity_moment_np(theta - h, j)) / (2 * h)
    return dict(k_mtf=k_mtf, k_mte=k_mte, k_c=k_c, k_total=k_c + dMp - dMg)


# ---------------------------------------------------------------------------------------
# dynamics
# ---------------------------------------------------------------------------------------
def solve_velocity_np(A, R, d, vmax, m):
    """CE velocity v with A f_v(v) + d v = R (compliant-tendon force balance, MODEL.md §2/§8).

    A = a f_l >= 0, R = F_se - F_pe, d > 0 the regularising parallel damping.  The left
    side increases monotonically, so the root is unique: v = R/d below -vmax, else brentq
    on [-vmax, max(0, (R - A)/d)].  With d = 0 the closed-form inverse of eq. (6) is used.
    """
    if d <= 0.0:
        if A <= 0.0:
            raise ValueError("d = 0 and A = 0: the velocity balance has no solution (regularise with d > 0)")
        f = R / A
        if f <= 0.0:
            return -vmax
        if f <= 1.0:
            return m["v_sh"] * vmax * (f - 1.0) / (m["v_sh"] + f)
        if f >= m["v_ml"]:
            raise ValueError("tendon force beyond the eccentric asymptote with d = 0")
        c = m["v_sh"] * m["v_shl"] * vmax
        return c * (f - 1.0) / (m["v_ml"] - f)
    if R < -d * vmax or A <= 0.0:
        return R / d

    def h(v):
        return A * f_v(v, vmax, m) + d * v - R

    hi = max(0.0, (R - A) / d)
    while h(hi) < 0.0:  # only by rounding: widen a little
        hi = hi + 1e-9 * (1.0 + abs(hi))
    if h(hi) == 0.0:
        return hi
    return brentq(h, -vmax, hi, xtol=1e-13, rtol=_RTOL)


def _sig(x):
    if callable(x):
        return x
    return lambda t, _x=x: _x


@dataclass
class InputsNP:
    """Inputs of :func:`rhs_np`: each a constant or a callable of t [s].

    u_h: descending drive, scalar or (M,); e_af, e_ae: FES channel excitations in [0, 1];
    M_e: external moment [N·m].
    """

    u_h: Any = 0.0
    e_af: Any = 0.0
    e_ae: Any = 0.0
    M_e: Any = 0.0

    def at(self, t, M):
        return (_per_muscle(_sig(self.u_h)(t), M), float(_sig(self.e_af)(t)), float(_sig(self.e_ae)(t)),
                float(_sig(self.M_e)(t)))


def rhs_np(t, y, P, inputs: InputsNP, variant="full", reflex="off", u_rf_in=None, spindle_out=None):
    """Delay-free right-hand side dy/dt of the wrist ODE, for ``scipy.integrate.solve_ivp``.

    y = [θ, ω, e_n(M), a(M), l_m(M), l_if(M), a_if(M)].  Eq. (1) for the joint; eq. (10)
    for e_n; first-order activation (T_act / T_deact); compliant tendon: l̇_m = v_m from
    F_se(ε_t) = a f_l f_v(v_m) + F_pe + d_ce v_m; spindle: l̇_if = v_if from
    F_se(ε_if; eps0_if) = a_if f_l(l_if) f_v(v_if) + F_pe(l_if) + d_if v_if, a_if -> clip(u_h +
    u_gamma).  Simplified: rigid tendon (l = l_rigid(θ), v_m = -r ω / l0), no reflex.

    Args:
        t [s]; y state; P from :func:`numpy_params`; inputs :class:`InputsNP`;
        variant "full" | "simplified" | "no_muscle"; reflex "off" (u_rf = 0),
        "undelayed" (u_rf = max(k_rfs ε⁺ + k_rfd ε̇⁺, 0) without delay) or "delayed"
        (u_rf = ``u_rf_in[i]``, the delayed spindle output supplied by the caller:
        :func:`simulate_delayed_np`); ``spindle_out``: optional list, filled with each
        muscle's undelayed spindle output max(k_rfs ε⁺ + k_rfd ε̇⁺, 0) at (t, y).
    """
    ms, j = P["muscles"], P["joint"]
    M = len(ms)
    th, om = y[0], y[1]
    uh, e_af, e_ae, M_e = inputs.at(t, M)
    dy = np.zeros_like(y)
    dy[0] = om
    M_mus = 0.0
    for i, m in enumerate(ms):
        e_n, a, l_m, l_if, a_if = y[2 + i], y[2 + M + i], y[2 + 2 * M + i], y[2 + 3 * M + i], y[2 + 4 * M + i]
        e_a = e_af if m["channel"] == 0 else e_ae
        L = mt_length_np(th, m["coef"])
        r = moment_arm_np(th, m["coef"])
        u_rf = 0.0
        if variant == "full":
            eps_t = (L - m["l0"] * l_m - m["l_ts"]) / m["l_ts"]
            Ft = F_se(eps_t, m["se_sh"], m["eps0_se"])
            A = a * f_l(l_m, a, m)
            v_m = solve_velocity_np(A, Ft - F_pe(l_m, m), m["d_ce"], v_max_of(a, m["v_vm"], m["v_rat"]), m)
            phi = m["phi_if"]
            eps_if = (l_m - (1.0 - phi) * l_if) / phi - 1.0
            Fs = F_se(eps_if, m["se_sh"], m["eps0_if"])
            A_if = a_if * f_l(l_if, a_if, m)
            v_if = solve_velocity_np(A_if, Fs - F_pe(l_if, m), m["d_if"], v_max_of(a_if, m["v_vm_if"], m["v_rat"]),
                                     m)
            u_now = 0.0
            if eps_if > 0.0:
                deps = (v_m - (1.0 - phi) * v_if) / phi
                u_now = max(m["k_rfs"] * eps_if + m["k_rfd"] * deps, 0.0)
            if spindle_out is not None:
                spindle_out.append(u_now)
            if reflex == "undelayed":
                u_rf = u_now
            elif reflex == "delayed":
                u_rf = float(u_rf_in[i])
            elif reflex != "off":
                raise ValueError(f"reflex must be 'off', 'undelayed' or 'delayed', got {reflex!r}")
            dy[2 + 2 * M + i] = v_m
            dy[2 + 3 * M + i] = v_if
        elif variant in ("simplified", "no_muscle"):
            l = (L - m["l_ts"]) / m["l0"]
            v_m = -r * om / m["l0"]
            if variant == "simplified":
                vmax = v_max_of(a, m["v_vm"], m["v_rat"])
                Ft = a * f_l(l, a, m) * f_v(v_m, vmax, m) + F_pe(l, m) + m["d_ce"] * v_m
            else:
                Ft = 0.0
        else:
            raise ValueError(f"variant must be 'full', 'simplified' or 'no_muscle', got {variant!r}")
        dy[2 + i] = (uh[i] + u_rf - e_n) / m["T_en"]
        e_m = min(max(e_n + e_a, 0.0), 1.0)
        dy[2 + M + i] = (e_m - a) / (m["T_act"] if e_m > a else m["T_deact"])
        if variant == "full":
            tgt = min(max(uh[i] + m["u_gamma"], 0.0), 1.0)
            dy[2 + 4 * M + i] = (tgt - a_if) / (m["T_act"] if tgt > a_if else m["T_deact"])
        M_mus += m["F0"] * Ft * r
    dy[1] = (M_mus - passive_moment_np(th, om, j) + gravity_moment_np(th, j) + M_e) / j["J"]
    return dy


def initial_state_np(theta0, P, inputs: InputsNP, variant="full", reflex="off"):
    """Initial state at rest at θ0 with muscles at steady state for the t = 0 inputs.

    With ``reflex="off"`` the steady state is computed with k_rfs = 0 (consistent with
    the reflex-free ODE).  A slack passive spindle (a_if = 0, l_m <= 1) rests with its
    intrafusal CE at the optimum, l_if = 1 (MODEL.md §8); otherwise l_if follows from the
    static sensory strain.  Returns y (2 + 5M,).
    """
    ms = P["muscles"]
    M = len(ms)
    uh, e_af, e_ae, _ = inputs.at(0.0, M)
    y = np.zeros(2 + 5 * M)
    y[0] = theta0
    for i, m in enumerate(ms):
        mm = dict(m, k_rfs=0.0) if reflex == "off" else m
        e_a = e_af if m["channel"] == 0 else e_ae
        ss = steady_state_np(theta0, e_a, uh[i], mm, "full" if variant == "full" else variant)
        y[2 + i] = uh[i] + ss["u_rf"]
        y[2 + M + i] = ss["a"]
        y[2 + 2 * M + i] = ss["l_m"]
        phi = m["phi_if"]
        a_if = min(max(uh[i] + m["u_gamma"], 0.0), 1.0)
        if a_if == 0.0 and ss["l_m"] <= 1.0:
            y[2 + 3 * M + i] = 1.0
        else:
            y[2 + 3 * M + i] = (ss["l_m"] - phi * (1.0 + ss["eps_if"])) / (1.0 - phi)
        y[2 + 4 * M + i] = a_if
    return y


def simulate_np(P, inputs: InputsNP, duration, theta0=0.0, variant="full", reflex="off", method="LSODA",
                rtol=1e-8, atol=1e-10, t_eval=None, max_step=np.inf):
    """Integrate :func:`rhs_np` with ``scipy.integrate.solve_ivp`` from rest at θ0.

    Returns the ``solve_ivp`` result (``.t`` [s], ``.y`` (2 + 5M, T)); raises RuntimeError
    when the integrator fails.
    """
    y0 = initial_state_np(theta0, P, inputs, variant, reflex)
    sol = solve_ivp(rhs_np, (0.0, duration), y0, method=method, t_eval=t_eval, rtol=rtol, atol=atol,
                    args=(P, inputs, variant, reflex), max_step=max_step)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    return sol


def simulate_delayed_np(P, inputs: InputsNP, duration, theta0=0.0, *, breaks=(), method="LSODA", rtol=1e-9,
                        atol=1e-11, t_eval=None, max_step=np.inf):
    """The full model WITH the delayed stretch reflex (eq. (12), MODEL.md §4), by the method of steps.

    The delay-differential equation is integrated in chunks no longer than the shortest reflex
    delay, each with ``solve_ivp`` (dense output): inside a chunk every delayed time t - τ_i lies
    in an earlier, finished chunk, so the delayed spindle output u_rf,i(t - τ_i) =
    max(k_rfs ε⁺ + k_rfd ε̇⁺, 0) is evaluated exactly from that chunk's dense solution (ε̇ from
    the right-hand side there).  Before t = 0 the history is the rest state, whose spindle output
    is the static reflex k_rfs ε_if.  This is the continuous model; wristjax feeds each RK4 step's
    average of u_rf into its delay line instead, which agrees to the integrator's order.

    Args:
        P: from :func:`numpy_params`; inputs: :class:`InputsNP` (callables of t allowed);
        duration [s]; theta0 [rad]: initial angle, muscles at steady state (reflex on);
        breaks: times [s] where an input jumps (chunks end there, so no step straddles one);
        method, rtol, atol, max_step: passed to ``solve_ivp``; t_eval: output times [s].

    Returns:
        ``(t, y)``: t (N,) and the states (2 + 5M, N) at ``t_eval`` (default: every 1 ms).
    """
    ms = P["muscles"]
    M = len(ms)
    tau = np.array([m["tau_d"] for m in ms])
    y0 = initial_state_np(theta0, P, inputs, "full", reflex="delayed")
    u_hist0 = []
    uh, e_af, e_ae, _ = inputs.at(0.0, M)
    for i, m in enumerate(ms):
        e_a = e_af if m["channel"] == 0 else e_ae
        u_hist0.append(steady_state_np(theta0, e_a, uh[i], m, "full")["u_rf"])
    chunks = []  # (t0, t1, dense solution)

    def spindle_at(s):
        if s <= 0.0:
            return np.array(u_hist0)
        for t0, t1, sol in reversed(chunks):
            # the solver may probe a little past its chunk's end: the last chunk's dense output
            # extends there (its accepted steps never go beyond)
            if t0 <= s and (s <= t1 or t1 == chunks[-1][1]):
                out = []
                rhs_np(s, sol(s), P, inputs, "full", "off", spindle_out=out)
                return np.array(out)
        raise RuntimeError(f"delayed time {s} not in the computed history")

    def rhs(t, y):
        u_del = np.array([spindle_at(t - tau[i])[i] for i in range(M)])
        return rhs_np(t, y, P, inputs, "full", "delayed", u_rf_in=u_del)

    stops = sorted({float(b) for b in breaks if 0.0 < b < duration} | {float(duration)})
    t, y = 0.0, y0
    h = float(np.min(tau))
    while t < duration - 1e-15:
        t1 = min(t + h, next(b for b in stops if b > t + 1e-15))
        sol = solve_ivp(rhs, (t, t1), y, method=method, rtol=rtol, atol=atol, dense_output=True,
                        max_step=max_step)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed at t = {t}: {sol.message}")
        chunks.append((t, t1, sol.sol))
        t, y = t1, sol.y[:, -1]
    t_eval = np.arange(0.0, duration + 1e-12, 1e-3) if t_eval is None else np.asarray(t_eval, float)
    out = np.empty((len(y0), len(t_eval)))
    for k, s in enumerate(t_eval):
        out[:, k] = y0 if s <= 0.0 else next(c[2] for c in chunks if c[0] <= s <= c[1])(s)
    return t_eval, out
