"""Exact small-signal linearisation of the wrist about a solved equilibrium (issue 13).

The model's right-hand side (:func:`wristjax.model.state_rates`) is differentiated by
forward-mode autodiff (``jax.jacfwd``) at the steady state of a solved equilibrium.  The
delayed stretch reflex is kept exact: with u_rf = g(x) the spindle output of the current
state and u_rf,k(t - τ_k) the delayed input of muscle k,

    δx' = A0 δx + Σ_k A_k δx(t - τ_k) + b δM_e,    A_k = B_d[:, k] G[k, :],

a linear delay-differential equation (B_d = ∂f/∂u_rf,del, G = ∂g/∂x), so the transfer
function from the tremor moment M_e to θ and ω is

    H(s) = C (s I - A0 - B_d diag(e^{-s τ}) G)^{-1} b.

**Kinks.**  The steady state sits exactly on kinks of the model: the force-velocity curve at
v = 0 (eccentric slope 2× the concentric one), the activation rate at e_m = a (T_act rising,
T_deact falling) and, for a slack passive spindle, the passive force at l_if = 1.  There the
small-signal response is positively homogeneous (it scales with the tremor amplitude) but not
linear, and a one-sided derivative would depend on rounding.  :func:`linearise` takes the
Jacobians at x* ± η d (d a fixed generic direction, η = 1e-7 in state units), sorts each row
into its two one-sided slopes and averages them: arithmetically (the describing-function gain
of a kink driven by a sinusoid, f = ½(c₊ + c₋) x + ½(c₊ - c₋)|x|, |x| of a sinusoid having even
harmonics only), except on the rows of a solved CE velocity (compliant tendon), where the
damping rather than its inverse is averaged (harmonic mean of the slopes).  Where the
right-hand side is smooth both are the Jacobian to O(η²).  This linearisation is within about
2 % / 1° of simulations at small amplitude (tests/test_impedance.py); the exact small-signal
fundamental including the kinks' harmonics is :func:`describing_response` (harmonic balance of
the piecewise-linear limit of the model's own right-hand side), within 0.2 % / 0.2° of
simulations at A = 1 mN·m.  The spindle threshold max(ε_if, 0) and the reflex clip max(·, 0)
are off their kinks at rest with the MODEL.md §8 convention (a slack passive spindle rests at
l_if = 1, ε_if = (l_m - 1)/φ < 0: reflex silent; a taut one has u_rf = k_rfs ε_if > 0, clip
inactive, and its dynamic term k_rfd ε̇ enters through the velocities of the current state).
A spindle that rests *near* its threshold is switched on and off by a random tremor; for a
Gaussian drive :func:`statistical_reflex` replaces its one-sided gain by Φ(z*/σ_z) of it
(statistical linearisation; smooth in the parameters where the kink average jumps).

**FES.**  Stimulation given as excitation (``e_af``/``e_ae``, as in every map) has no
pulse state; the linearisation is about the constant-excitation steady state.

**Variants.**  "full": θ, ω and per muscle e_n, a, l_m, l_if, a_if (2 + 5M states, the
reflex delay line exact); "simplified" and "no_muscle": θ, ω (the excitation and
activation states are constant there: nothing feeds back into them); "reduced": the
joint with the muscles replaced by the spring k_c (eqs. (13)-(14)), linearised about θ = 0.

**Characteristic roots** (:func:`characteristic_roots`): the infinitesimal generator of the
delay system is discretised by Chebyshev collocation on [-τ_max, 0] (Breda, Maset &
Vermiglio, SIAM J. Sci. Comput. 27 (2005) 482; the rightmost eigenvalues of the n(N+1)
matrix converge spectrally to the rightmost characteristic roots), and each of the rightmost
eigenvalues is polished by Newton's method on det Δ(s) (step 1 / tr(Δ(s)^{-1} Δ'(s))).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
from jax.scipy.special import ndtr
import numpy as np

# --- the only names imported from the rest of the package (remap here after a re-layout) ---
from .statics import solve_equilibrium
from .physics.joint import gravity_moment, passive_moment
from .model import channel_to_muscles, check_variant, muscle_steady_states, state_rates
from .params import Params

__all__ = [
    "LINEAR_VARIANTS",
    "LinearSystem",
    "linearise",
    "frequency_response",
    "statistical_reflex",
    "joint_impedance",
    "characteristic_matrix",
    "characteristic_roots",
    "KINK_STEP",
]

LINEAR_VARIANTS = ("full", "simplified", "no_muscle", "reduced")
ROOT_TOL = 1e-8  # σ_min/σ_max of Δ(s) below which a polished root counts as converged
KINK_STEP = 1e-7  # η of the symmetrised Jacobian (state units); O(η²) error where smooth
_PER_MUSCLE = ("e_n", "a", "l_m", "l_if", "a_if")


@dataclass(frozen=True)
class LinearSystem:
    """The delay-differential linearisation δx' = A0 δx + B_d diag(δu(t - τ)) ... (module docstring).

    Shapes (n states, M muscles; batched calls add leading axes): ``A0`` (n, n) [1/s],
    ``B_d`` (n, M) (∂ rates / ∂ delayed reflex input), ``G`` (M, n) (∂ reflex output /
    ∂ state), ``tau`` (M,) [s], ``b`` (n,) (∂ rates / ∂ M_e, [1/(N·m·s)] in the ω row),
    ``x`` (n,) the steady state (θ [rad], ω [rad/s], then per muscle e_n, a, l_m, l_if, a_if
    for "full").  Scalars: ``theta`` [rad] the equilibrium, ``e_af``, ``e_ae``,
    ``J`` [kg m²], ``k_static`` [N·m/rad] (the solver's static joint stiffness k_total, or
    the reduced model's k_c + dM_p/dθ), ``k_c_static`` [N·m/rad] (muscles' part),
    ``rate_residual`` (max |f(x*)| over the states [state units/s] plus the reflex mismatch
    |g(x*) - u_rf*|: the linearised steady state is the static one when this is ~0),
    ``status`` (equilibrium status, 0 = converged) and ``ok`` (converged and residual small).
    ``A_pos``, ``A_neg`` (n, n): the one-sided Jacobians (row r on the side of its kinks where
    rate r is positive / negative; equal to ``A0`` on smooth rows).  ``G_lin`` (M, n): ∂z/∂x of the
    reflex's argument z = k_rfs ε_if + k_rfd ε̇_if before the spindle's slack mask and the clip (the
    taut-side gain), ``z_rf`` (M,) its rest value (< 0 for a slack spindle); zero without spindles
    (:func:`statistical_reflex` uses them).
    State index 0 is θ and 1 is ω (the outputs C).
    """

    A0: Any
    A_pos: Any
    A_neg: Any
    B_d: Any
    G: Any
    G_lin: Any
    z_rf: Any
    tau: Any
    b: Any
    x: Any
    theta: Any
    e_af: Any
    e_ae: Any
    J: Any
    k_static: Any
    k_c_static: Any
    rate_residual: Any
    status: Any
    ok: Any


LinearSystem = jax.tree_util.register_dataclass(
    LinearSystem, data_fields=[f.name for f in fields(LinearSystem)], meta_fields=[])


def _dtype(params):
    return jnp.result_type(params.joint.J)


def _pack(y, variant):
    head = [jnp.reshape(y["theta"], (1,)), jnp.reshape(y["omega"], (1,))]
    if variant != "full":
        return jnp.concatenate(head)
    return jnp.concatenate(head + [y[k] for k in _PER_MUSCLE])


def _unpack(x, base, variant, M):
    y = dict(base)
    y["theta"], y["omega"] = x[0], x[1]
    if variant == "full":
        for i, k in enumerate(_PER_MUSCLE):
            y[k] = x[2 + i * M:2 + (i + 1) * M]
    return y


def _direction(n, dtype):
    """A fixed generic direction (entries ±[0.5, 1], deterministic) for the symmetrised Jacobian."""
    rng = np.random.default_rng(20261216)
    d = rng.uniform(0.5, 1.0, n) * rng.choice([-1.0, 1.0], n)
    return jnp.asarray(d, dtype)


def _velocity_rows(variant, M, n):
    """Static mask of the rows whose rate is a solved CE velocity (l_m and l_if of "full")."""
    m = np.zeros(n, bool)
    if variant == "full":
        m[2 + 2 * M:2 + 4 * M] = True
    return jnp.asarray(m)


def _jacobians(params, x, base, u_del, u_h, e_a, variant):
    """One-sided and averaged Jacobians at x (module docstring, 'Kinks').

    Returns (A0, A_pos, A_neg, B_d, G, b, residual): ``A_pos``/``A_neg`` row r is the Jacobian of
    rate r on the side of its kink where that rate is positive/negative (equal rows where the
    rate is smooth).  ``A0`` is their arithmetic mean, except on the rows of a solved CE velocity
    (l_m, l_if of "full"), where it is the entrywise harmonic mean: v = g·δx / D± there, and
    g·δx / mean(D±) averages the damping D, i.e. the slope of the force-velocity curve in the
    velocity, as the arithmetic mean does where the velocity is given (rigid tendon).
    """
    M = params.n_muscles

    def f(x, d, me):
        y = _unpack(x, base, variant, M)
        dy, aux = state_rates(params, y, u_h, e_a, me, d, variant)
        return _pack(dy, variant), (aux["u_rf"], aux["z_rf"])

    me0 = jnp.zeros((), x.dtype)

    def jac_at(xx):
        (A0, Bd, b), ((G, _, _), (Gz, _, _)) = jax.jacfwd(f, argnums=(0, 1, 2))(xx, u_del, me0)
        return A0, Bd, b, (G, Gz), f(xx, u_del, me0)[0]

    step = KINK_STEP * _direction(x.shape[0], x.dtype)
    Ap, Bdp, bp, (Gp, Gzp), rp = jac_at(x + step)
    Am, Bdm, bm, (Gm, Gzm), rm = jac_at(x - step)
    up = (rp - rm >= 0.0)[:, None]  # rate r is positive at x + η d
    A_pos = jnp.where(up, Ap, Am)
    A_neg = jnp.where(up, Am, Ap)
    same = (A_pos * A_neg > 0.0) & _velocity_rows(variant, M, x.shape[0])[:, None]
    hm = 2.0 * A_pos * A_neg / jnp.where(same, A_pos + A_neg, 1.0)
    A0 = jnp.where(same, hm, 0.5 * (A_pos + A_neg))
    Bd, b, G, G_lin = 0.5 * (Bdp + Bdm), 0.5 * (bp + bm), 0.5 * (Gp + Gm), 0.5 * (Gzp + Gzm)
    rates, (u_rf, z_rf) = f(x, u_del, me0)
    res = jnp.max(jnp.abs(rates)) + jnp.max(jnp.abs(u_rf - u_del))
    return A0, A_pos, A_neg, Bd, G, b, res, G_lin, z_rf


def _joint_slope(params, theta):
    """d(M_p - M_g)/dθ at θ with ω = 0 [N·m/rad] (the passive joint's static stiffness)."""
    jp = params.joint
    return jax.grad(lambda th: passive_moment(th, 0.0, jp) - gravity_moment(th, jp))(theta)


def _rest_state(params, theta, e_a, u_h, core):
    """(base state dict, packed x*, static reflex u_rf*) of the variant ``core`` at angle θ."""
    dt = _dtype(params)
    ss = muscle_steady_states(params, theta, e_a, u_h, core)
    base = dict(theta=theta, omega=jnp.zeros((), dt), e_n=ss["e_n"], a=ss["a"], l_m=ss["l_m"],
                l_if=ss["l_if"], a_if=ss["a_if"])
    u_del = ss["u_rf"] if core == "full" else jnp.zeros((params.n_muscles,), dt)
    return base, _pack(base, core), u_del


def _linearise_one(params, e_af, e_ae, u_h, k_c, variant, eq_opts):
    dt = _dtype(params)
    M = params.n_muscles
    e_a = channel_to_muscles(params, jnp.stack([e_af, e_ae]))
    tau = jnp.asarray(params.muscles.tau_d, dt)
    if variant == "reduced":
        theta = jnp.zeros((), dt)
        k_c_static = jnp.asarray(k_c, dt)
        k_static = k_c_static + _joint_slope(params, theta)
        status = jnp.zeros((), jnp.int32)
        core = "no_muscle"
    else:
        eq = solve_equilibrium(params, e_af, e_ae, u_h=u_h, variant=variant, **eq_opts)
        theta, status, k_static, k_c_static = eq.theta, eq.status, eq.k_total, eq.k_c
        core = variant
    base, x, u_del = _rest_state(params, theta, e_a, u_h, core)
    A0, A_pos, A_neg, Bd, G, b, res, G_lin, z_rf = _jacobians(params, x, base, u_del, u_h, e_a, core)
    if variant == "reduced":
        kJ = k_c_static / params.joint.J
        A0, A_pos, A_neg = (m.at[1, 0].add(-kJ) for m in (A0, A_pos, A_neg))
    ok = (status == 0) & (res < 1e-8) & jnp.all(jnp.isfinite(A0))
    return LinearSystem(A0=A0, A_pos=A_pos, A_neg=A_neg, B_d=Bd, G=G, G_lin=G_lin, z_rf=z_rf, tau=tau, b=b, x=x, theta=theta, e_af=e_af,
                        e_ae=e_ae,
                        J=jnp.asarray(params.joint.J, dt), k_static=k_static, k_c_static=k_c_static,
                        rate_residual=res, status=status, ok=ok)


def _check_exc(name, v):
    a = np.asarray(v, float)
    if not np.all(np.isfinite(a)) or np.any(a < 0) or np.any(a > 1):
        raise ValueError(f"{name} must lie in [0, 1] (FES excitation), got {a}")


def linearise(params: Params, e_af, e_ae, *, u_h=None, variant: str = "full", k_c=None,
              eq_options: dict | None = None) -> LinearSystem:
    """Linearise the wrist about the equilibrium of a constant co-activation.

    The equilibrium is the stable one reached on release from θ = 0
    (:func:`wristjax.solve_equilibrium`); the muscles are at their steady state there
    (:func:`wristjax.model.muscle_steady_states`), the delayed reflex at its static value.

    Args:
        params: unbatched :class:`~wristjax.params.Params`.
        e_af, e_ae: FES excitations of the flexor and extensor channels in [0, 1], scalars
            or arrays of one broadcast shape ``B`` (one vmapped call).
        u_h: descending drive, scalar or (M,) (default 0).
        variant: "full", "simplified", "no_muscle" or "reduced" (needs ``k_c``).
        k_c: muscles' stiffness of the reduced model [N·m/rad], broadcastable to ``B``.
        eq_options: extra keyword arguments of :func:`wristjax.solve_equilibrium`.

    Returns:
        :class:`LinearSystem` with leading batch shape ``B``.  Check ``ok``.

    Raises:
        ValueError: unknown variant, excitations outside [0, 1], missing ``k_c``.
    """
    if not isinstance(params, Params):
        raise ValueError(f"params must be a wristjax Params, got {type(params).__name__}")
    check_variant(variant, LINEAR_VARIANTS)
    if variant == "reduced" and k_c is None:
        raise ValueError("variant='reduced' needs k_c (the muscles' stiffness in N·m/rad)")
    dt = _dtype(params)
    if not isinstance(e_af, jax.core.Tracer):
        _check_exc("e_af", e_af)
    if not isinstance(e_ae, jax.core.Tracer):
        _check_exc("e_ae", e_ae)
    M = params.n_muscles
    uh = jnp.broadcast_to(jnp.asarray(0.0 if u_h is None else u_h, dt), (M,))
    e_af, e_ae, kc = jnp.broadcast_arrays(jnp.asarray(e_af, dt), jnp.asarray(e_ae, dt),
                                          jnp.asarray(0.0 if k_c is None else k_c, dt))
    opts = tuple(sorted((eq_options or {}).items()))
    shape = e_af.shape
    out = _linearise_flat(params, e_af.reshape(-1), e_ae.reshape(-1), uh, kc.reshape(-1), variant, opts)
    return jax.tree.map(lambda v: v.reshape(shape + v.shape[1:]), out)


@partial(jax.jit, static_argnums=(5, 6))
def _linearise_flat(params, e_af, e_ae, u_h, k_c, variant, opts):
    fn = partial(_linearise_one, params, u_h=u_h, variant=variant, eq_opts=dict(opts))
    return jax.vmap(lambda a, b, k: fn(a, b, k_c=k))(e_af, e_ae, k_c)


# ---------------------------------------------------------------------------------------
# frequency response and impedance
# ---------------------------------------------------------------------------------------
def characteristic_matrix(lin: LinearSystem, s):
    """Δ(s) = s I - A0 - B_d diag(e^{-s τ}) G for one (unbatched) system; s complex [1/s]."""
    n = lin.A0.shape[-1]
    E = jnp.exp(-s * lin.tau)
    return s * jnp.eye(n, dtype=E.dtype) - lin.A0 - (lin.B_d * E[None, :]) @ lin.G


def _response_one(lin, s):
    x = jnp.linalg.solve(characteristic_matrix(lin, s), lin.b.astype(s.dtype))
    return x[0], x[1]


def frequency_response(lin: LinearSystem, frequencies):
    """Frequency response from the tremor moment M_e to θ and ω on any frequency grid.

    Args:
        lin: :class:`LinearSystem` of any batch shape ``B``.
        frequencies: (F,) [Hz] (f = 0 gives the static response).

    Returns:
        dict with complex arrays of shape ``B + (F,)``: ``theta`` H_θ(j2πf) [rad/(N·m)] and
        ``omega`` H_ω = j2πf H_θ [rad/(s·N·m)] (|H| amplitude, angle = phase of the response
        relative to the drive: M_e = A sin(2πft) gives θ = A |H_θ| sin(2πft + arg H_θ)).
    """
    f = jnp.asarray(frequencies)
    s = 2j * jnp.pi * f.astype(jnp.result_type(f.dtype, jnp.complex64))
    batch = lin.theta.shape
    flat = jax.tree.map(lambda v: v.reshape((-1,) + v.shape[len(batch):]), lin)
    th, om = jax.vmap(lambda L: jax.vmap(lambda ss: _response_one(L, ss))(s))(flat)
    return dict(theta=th.reshape(batch + f.shape), omega=om.reshape(batch + f.shape))


def _statistical_reflex_one(lin, s, wS, n_iter):
    Gl = lin.G_lin
    b = lin.b.astype(s.dtype)
    tiny = jnp.asarray(1e-30, lin.z_rf.dtype)

    def sigma(G):
        L = dataclasses.replace(lin, G=G)
        # (F, n) in chunks: under a vmap over many systems (prescribe's draws) a full (F, n, n) batch is GBs
        X = jax.lax.map(lambda ss: jnp.linalg.solve(characteristic_matrix(L, ss), b), s, batch_size=128)
        Hz = X @ Gl.T.astype(s.dtype)  # (F, M): the reflex argument's response per unit M_e
        return jnp.sqrt(jnp.sum(wS[:, None] * jnp.abs(Hz) ** 2, axis=0) + tiny)

    G = 0.5 * Gl
    w = jnp.full(lin.z_rf.shape, 0.5, lin.z_rf.dtype)
    sz = jnp.ones_like(w)
    for _ in range(int(n_iter)):
        sz = sigma(G)
        w = ndtr(lin.z_rf / sz)
        G = w[:, None] * Gl
    return G, w, sz


def statistical_reflex(lin: LinearSystem, frequencies, drive_psd_values, *, n_iter: int = 2):
    """The stretch reflex's threshold linearised for a Gaussian random drive (random-input describing function).

    At rest a spindle sits near its threshold (a passive spindle turns taut at l_m = 1, MODEL.md §8), and
    the reflex u = max(z, 0) of its argument z = k_rfs ε_if + k_rfd ε̇_if (0 while slack) switches on and
    off with the tremor.  :func:`linearise` takes the one-sided slopes at the rest point, so its gain
    jumps (0, ½ or 1 × ∂z/∂x) as a parameter moves the rest state across the threshold, and a likelihood
    built on it is discontinuous there.  For a Gaussian z with mean z* and standard deviation σ_z the
    best linear gain (Booton's statistical linearisation) is E[∂u/∂z] = Φ(z*/σ_z): this replaces G by
    Φ(z*/σ_z) ∂z/∂x, muscle by muscle, with σ_z² = ∫ |∂z/∂x · X(f)|² S(f) df the variance of z under
    the drive (X the state response per unit M_e), iterated ``n_iter`` times from the gain ½ (a fixed
    start, so the result is smooth in every parameter).  Approximations: the spindle's slack mask is
    taken as part of the clip (z < 0 for a slack spindle at rest); the mean shift of a rectified reflex
    and the other kinks' weights are not changed (A0 keeps :func:`linearise`'s averages).  Far above
    threshold Φ → 1 and far below Φ → 0: the same G as :func:`linearise`.

    Args:
        lin: :class:`LinearSystem` of any batch shape ``B`` (variants without spindles are returned
            with G = 0, as they are).
        frequencies: (F,) uniform grid [Hz] covering the drive's spectrum (e.g. 0 to 50 Hz).
        drive_psd_values: (F,) one-sided PSD of the tremor moment on that grid [(N·m)²/Hz].
        n_iter: fixed-point iterations (static int >= 1).

    Returns:
        (LinearSystem with the new ``G``, dict ``weight`` Φ(z*/σ_z) ``B + (M,)``, ``sigma_z`` ``B + (M,)``).
    """
    f = jnp.asarray(frequencies)
    Sf = jnp.asarray(drive_psd_values)
    if f.ndim != 1 or Sf.shape != f.shape:
        raise ValueError(f"frequencies and drive_psd_values must be one (F,) grid, got {f.shape} and {Sf.shape}")
    if not (isinstance(n_iter, int) and n_iter >= 1):
        raise ValueError(f"n_iter must be an int >= 1, got {n_iter!r}")
    df = (f[-1] - f[0]) / (f.shape[0] - 1)
    wS = Sf * df * jnp.ones_like(f).at[0].set(0.5).at[-1].set(0.5)  # trapezoid weights × S
    s = 2j * jnp.pi * f.astype(jnp.result_type(f.dtype, jnp.complex64))
    batch = lin.theta.shape
    flat = jax.tree.map(lambda v: v.reshape((-1,) + v.shape[len(batch):]), lin)
    G, w, sz = jax.vmap(lambda L: _statistical_reflex_one(L, s, wS, n_iter))(flat)
    out = dataclasses.replace(lin, G=G.reshape(lin.G.shape))
    return out, dict(weight=w.reshape(lin.z_rf.shape), sigma_z=sz.reshape(lin.z_rf.shape))


def joint_impedance(lin: LinearSystem, frequencies):
    """Joint impedance Z(f) = M_e/θ = 1/H_θ and its split into stiffness and damping.

    Args:
        lin: :class:`LinearSystem` (batch ``B``); frequencies: (F,) [Hz].

    Returns:
        dict of arrays ``B + (F,)``: ``Z`` (complex) [N·m/rad], ``stiffness`` K(f) = Re Z +
        J (2πf)² [N·m/rad] (inertia removed), ``damping`` B(f) = Im Z / (2πf) [N·m·s/rad]
        (NaN at f = 0), ``H_theta``, ``H_omega``; and ``J`` [kg m²] (shape ``B``).
    """
    f = jnp.asarray(frequencies)
    H = frequency_response(lin, f)
    Z = 1.0 / H["theta"]
    w = 2 * jnp.pi * f
    J = lin.J[..., None]
    K = jnp.real(Z) + J * w**2
    Bv = jnp.where(w > 0, jnp.imag(Z) / jnp.where(w > 0, w, 1.0), jnp.nan)
    return dict(Z=Z, stiffness=K, damping=Bv, H_theta=H["theta"], H_omega=H["omega"], J=lin.J)


# ---------------------------------------------------------------------------------------
# characteristic roots: Chebyshev collocation of the infinitesimal generator + Newton
# ---------------------------------------------------------------------------------------
def _cheb(N):
    """Chebyshev points x_j = cos(jπ/N) (j = 0..N) and the differentiation matrix (Trefethen)."""
    x = np.cos(np.pi * np.arange(N + 1) / N)
    c = np.ones(N + 1)
    c[0] = c[-1] = 2.0
    c = c * (-1.0) ** np.arange(N + 1)
    X = np.tile(x, (N + 1, 1)).T
    dX = X - X.T
    D = np.outer(c, 1.0 / c) / (dX + np.eye(N + 1))
    D = D - np.diag(D.sum(axis=1))
    return x, D


def _lagrange_at(xn, z):
    """Values of the Lagrange basis on the Chebyshev points ``xn`` at the points z (K,) -> (K, N+1)."""
    N = xn.shape[0] - 1
    w = (-1.0) ** np.arange(N + 1)
    w[0] *= 0.5
    w[-1] *= 0.5
    diff = z[:, None] - xn[None, :]
    hit = jnp.abs(diff) < 1e-14
    t = w[None, :] / jnp.where(hit, 1.0, diff)
    L = t / jnp.sum(t, axis=1, keepdims=True)
    return jnp.where(jnp.any(hit, axis=1, keepdims=True), hit.astype(L.dtype), L)


def _generator(lin, N):
    """The n(N+1) collocation matrix of the infinitesimal generator on [-τ_max, 0]."""
    n = lin.A0.shape[-1]
    T = jnp.max(lin.tau)
    xn, D = _cheb(N)
    z = 2.0 * (-lin.tau) / T + 1.0  # -τ_k mapped to [-1, 1] (θ = T (x - 1)/2)
    L = _lagrange_at(xn, z)  # (M, N+1)
    top = jnp.einsum("im,mj,mk->jik", lin.B_d, L, lin.G)  # (N+1, n, n): Σ_k A_k ℓ_j(-τ_k)
    top = top.at[0].add(lin.A0)
    row0 = jnp.concatenate(list(top), axis=1)  # (n, n(N+1))
    rest = jnp.kron(jnp.asarray(2.0 / T * D[1:]), jnp.eye(n, dtype=lin.A0.dtype))
    return jnp.concatenate([row0, rest], axis=0)


def _newton_root(lin, s, n_newton):
    n = lin.A0.shape[-1]

    def step(s, _):
        Dm = characteristic_matrix(lin, s)
        E = jnp.exp(-s * lin.tau)
        dD = jnp.eye(n, dtype=E.dtype) + (lin.B_d * (lin.tau * E)[None, :]) @ lin.G
        tr = jnp.trace(jnp.linalg.solve(Dm, dD))
        s_new = s - 1.0 / tr
        return jnp.where(jnp.isfinite(s_new), s_new, s), None

    s, _ = jax.lax.scan(step, s, None, length=n_newton)
    sv = jnp.linalg.svd(characteristic_matrix(lin, s), compute_uv=False)
    return s, sv[-1] / sv[0]


def characteristic_roots(lin: LinearSystem, *, n_roots: int = 6, n_cheb: int = 24, n_newton: int = 6):
    """Rightmost characteristic roots of the linearised delay system (det Δ(s) = 0).

    Chebyshev collocation of the infinitesimal generator (Breda et al. 2005; ``n_cheb`` + 1
    nodes on [-max τ, 0]), then ``n_newton`` Newton steps on det Δ(s) from each of the
    ``n_roots`` rightmost eigenvalues with Im s >= 0 (module docstring).  Only the modes that can
    move the joint are returned: states that never feed back into θ and ω (such as the neutral
    intrafusal length of a slack passive spindle) are left out.  For systems without
    a delayed feedback (B_d G = 0) this reduces to the eigenvalues of A0.  Runs on CPU (general
    eigenvalues); jit/vmap-able.

    Args:
        lin: :class:`LinearSystem` of any batch shape ``B``.
        n_roots, n_cheb, n_newton: static ints.

    Returns:
        dict: ``roots`` complex ``B + (R,)`` [1/s] sorted by decreasing real part (R = ``n_roots``, or
        2 for the joint-only variants),
        ``residual`` ``B + (n_roots,)`` (σ_min/σ_max of Δ at the root: ~1e-12 for a converged
        root; roots above ``ROOT_TOL`` are ranked last and flagged in ``converged``), ``abscissa``
        ``B`` (largest real part of a converged root [1/s]: > 0 unstable), ``frequency``
        ``B + (n_roots,)`` (Im s / 2π [Hz]) and ``damping_ratio`` ``B + (n_roots,)``
        (-Re s / |s|).
    """
    batch = lin.theta.shape
    flat = jax.tree.map(lambda v: v.reshape((-1,) + v.shape[len(batch):]), lin)
    r, res = _roots_flat(flat, int(n_roots), int(n_cheb), int(n_newton))
    k = r.shape[-1]  # n_roots, or fewer for a joint-only system (2 states, no delay)
    r, res = r.reshape(batch + (k,)), res.reshape(batch + (k,))
    valid = res < ROOT_TOL
    return dict(roots=r, residual=res, abscissa=jnp.max(jnp.where(valid, jnp.real(r), -jnp.inf), axis=-1),
                converged=valid,
                frequency=jnp.imag(r) / (2 * jnp.pi), damping_ratio=-jnp.real(r) / jnp.abs(r))


def _joint_modes_only(L):
    """The system with the states that never feed back into θ, ω (directly or through other states)
    moved to s = -1e6 (rows zeroed): block-triangular, so every root of the modes that move θ is kept.
    Such states are e.g. the intrafusal length of a slack passive spindle, neutral (s = 0) by
    MODEL.md §8 (a continuum of rest states), and its activation."""
    n = L.A0.shape[-1]
    W = (jnp.abs(L.A0) + jnp.abs(L.B_d @ L.G)) > 0.0  # W[i, j]: state j enters rate i
    seen = jnp.zeros((n,), bool).at[:2].set(True)
    seen = jax.lax.fori_loop(0, n, lambda _, s: s | jnp.any(W & s[:, None], axis=0), seen)
    keep = seen[:, None]
    A0 = jnp.where(keep, L.A0, 0.0) - jnp.diag(jnp.where(seen, 0.0, 1e6))
    return LinearSystem(**{**{f.name: getattr(L, f.name) for f in fields(L)}, "A0": A0,
                           "B_d": jnp.where(keep, L.B_d, 0.0)})


@partial(jax.jit, static_argnums=(1, 2, 3))
def _roots_flat(flat, n_roots, n_cheb, n_newton):
    joint_only = flat.A0.shape[-1] == 2  # simplified / no_muscle / reduced: no delayed feedback

    def one(L):
        L = _joint_modes_only(L)
        ev = jnp.linalg.eigvals(L.A0 if joint_only else _generator(L, n_cheb))
        key = jnp.where(jnp.imag(ev) >= -1e-9, jnp.real(ev), -jnp.inf)
        idx = jnp.argsort(-key)[:min(n_roots, ev.shape[0])]
        s0 = ev[idx]
        s0 = jnp.real(s0) + 1j * jnp.abs(jnp.imag(s0))
        s, res = jax.vmap(lambda z: _newton_root(L, z, n_newton))(s0)
        # a Newton step that wandered off (spurious collocation eigenvalue) is ranked last
        order = jnp.argsort(-jnp.where(res < ROOT_TOL, jnp.real(s), -jnp.inf))
        return s[order], res[order]

    return jax.vmap(one)(flat)


# ---------------------------------------------------------------------------------------
# the small-signal limit at the kinks: harmonic balance of the piecewise-linear model
# ---------------------------------------------------------------------------------------
HB_STEP = 1e-6  # h: the model is evaluated at x* + h δx (δx for a 1 N·m drive)
HB_TOL = 1e-6  # describing_response: converged when the fixed-point residual |G(X) - X| / |X| is below


def _hb_one(params, lin, e_a, u_h, f, core, n_harm, n_iter):
    """Fundamental of the periodic small-signal response at one frequency (see describing_response)."""
    n = lin.A0.shape[-1]
    M = params.n_muscles
    base, x0, u0 = _rest_state(params, lin.theta, e_a, u_h, core)
    K, Nt = n_harm, 4 * n_harm
    w = 2 * jnp.pi * f
    k = jnp.arange(K + 1)
    s = 1j * w * k
    Hk = jax.vmap(lambda z: jnp.linalg.inv(characteristic_matrix(lin, z)))(s[1:])  # (K, n, n)
    # k = 0: neutral modes (e.g. a slack passive spindle's intrafusal length) leave the mean of an
    # unobservable state undetermined; the minimum-norm mean is taken.  (Batched, this SVD and the
    # LUs above deadlocked jaxlib 0.10.2's 2-thread CPU pool; wristjax.backend.prepare_cpu_backend
    # prevents that with a one-thread pool, README "A jaxlib 0.10.x deadlock on 2 cores".)
    H0 = jnp.linalg.pinv(characteristic_matrix(lin, s[0]), rtol=1e-9)
    Hk = jnp.concatenate([H0[None], Hk], axis=0)
    Ek = jnp.exp(-s[:, None] * lin.tau[None, :])  # (K+1, M)
    U = jnp.zeros((K + 1,), Hk.dtype).at[1].set(-1j)  # sin(wt) = Re(-j e^{jwt})
    me0 = jnp.zeros((), x0.dtype)

    def rhs(xx):
        y = _unpack(xx, base, core, M)
        dy, aux = state_rates(params, y, u_h, e_a, me0, u0, core)
        return _pack(dy, core), aux["u_rf"]

    f0_, g0 = rhs(x0)

    def to_time(X):
        c = jnp.concatenate([X[:1] * Nt, X[1:] * (Nt / 2)], axis=0)
        return jnp.fft.irfft(c, n=Nt, axis=0)  # (Nt, n)

    def to_freq(xt):
        C = jnp.fft.rfft(xt, axis=0)[:K + 1] / Nt
        return jnp.concatenate([C[:1], 2 * C[1:]], axis=0)

    def remainder(X):
        xt = to_time(X)
        ft, gt = jax.vmap(rhs)(x0[None, :] + HB_STEP * xt)
        Nx = (ft - f0_[None, :]) / HB_STEP - xt @ lin.A0.T
        Nu = (gt - g0[None, :]) / HB_STEP - xt @ lin.G.T
        return to_freq(Nx), to_freq(Nu)

    def solve(Nx, Nu, forced=True):
        rhs_k = Nx + (Ek * Nu) @ lin.B_d.T
        if forced:
            rhs_k = rhs_k + lin.b[None, :] * U[:, None]
        return jnp.einsum("kij,kj->ki", Hk, rhs_k)

    shape = (K + 1, n)

    def pack(X):
        return jnp.concatenate([jnp.real(X).ravel(), jnp.imag(X).ravel()])

    def unpack(z):
        return (z[:z.size // 2] + 1j * z[z.size // 2:]).reshape(shape)

    def fixed_point_residual(X):
        """G(X) - X and its relative size max |G(X) - X| / max |X|."""
        d = solve(*remainder(X)) - X
        return d, jnp.max(jnp.abs(d)) / jnp.max(jnp.abs(X))

    def newton(X, _):
        # Newton on X = G(X) := solve(remainder(X)).  N is piecewise linear in X (h -> 0), so its
        # derivative is the model's Jacobian at each time sample: (I - G') δ = G(X) - X with
        # G' δ = solve(to_freq(J(t) δx(t) - A0 δx(t)), ...), assembled column by column (vmap).
        xt = to_time(X)
        Jf, Jg = jax.vmap(jax.jacfwd(rhs))(x0[None, :] + HB_STEP * xt)  # (Nt, n, n), (Nt, M, n)

        def dG(z):
            dxt = to_time(unpack(z))
            dNx = to_freq(jnp.einsum("tij,tj->ti", Jf, dxt) - dxt @ lin.A0.T)
            dNu = to_freq(jnp.einsum("tij,tj->ti", Jg, dxt) - dxt @ lin.G.T)
            return pack(solve(dNx, dNu, forced=False))

        eye = jnp.eye(2 * (K + 1) * n, dtype=x0.dtype)
        Jm = eye - jax.vmap(dG, out_axes=1)(eye)
        d, rel = fixed_point_residual(X)
        Xn = X + unpack(jnp.linalg.solve(Jm, pack(d)))
        return Xn, (X, rel, jnp.max(jnp.abs(Xn - X)) / jnp.max(jnp.abs(Xn)))

    X = solve(jnp.zeros((K + 1, n), Hk.dtype), jnp.zeros((K + 1, M), Hk.dtype))
    X_last, (Xs, res, change) = jax.lax.scan(newton, X, None, length=n_iter)
    # N is piecewise linear, so Newton's iterates can cycle between switching patterns instead of
    # settling: keep the iterate with the smallest fixed-point residual |G(X) - X| / |X| (the last
    # one included), not simply the last
    Xs = jnp.concatenate([Xs, X_last[None]], axis=0)
    res = jnp.concatenate([res, fixed_point_residual(X_last)[1][None]])
    res = jnp.where(jnp.isfinite(res), res, jnp.inf)
    i = jnp.argmin(res)
    Xb = Xs[i]
    return 1j * Xb[1, 0], 1j * Xb[1, 1], res[i], change[-1]


def describing_response(params: Params, lin: LinearSystem, frequencies, *, variant: str = "full", u_h=None,
                        n_harmonics: int = 8, n_iter: int = 12, paired: bool = False) -> dict:
    """Small-signal fundamental response M_e -> θ, ω including the kinks (harmonic balance).

    At rest the model sits on kinks (module docstring), so its small-signal response is
    positively homogeneous but not linear: the periodic response to A sin(2πft) scales with A,
    yet its fundamental differs from any single linearisation.  This computes that fundamental
    exactly in the limit A -> 0: the periodic solution of the piecewise-linear limit
    F(δx) = (f(x* + h δx) - f(x*))/h (the model's own right-hand side, h = ``HB_STEP``; the
    reflex likewise, with its delays exact in the frequency domain) by harmonic balance with
    ``n_harmonics`` harmonics on 4 × ``n_harmonics`` samples per period: the fixed point
    X_k = Δ(jkω)^{-1}(b U_k + N_k(X)) (N the remainder F - A0 δx) solved by Newton's method, the
    Jacobian of N from the model's Jacobian at each time sample.  (The plain fixed-point iteration
    diverges where the rest state has an active, delayed stretch reflex: u_c0 < 0.08 with the
    defaults.)

    Args:
        params: unbatched :class:`~wristjax.params.Params`; lin: from :func:`linearise`
            (batch ``B``) with the same ``variant`` and ``u_h``; frequencies: (F,) [Hz] (> 0).
        n_harmonics, n_iter: static ints (harmonics, Newton steps).
        paired: if True, ``frequencies`` has the batch's shape ``B`` and point i is solved at
            frequency i only (``B`` results instead of ``B + (F,)``; what a table of random
            (co-activation, frequency) points needs).

    Returns:
        dict with ``theta``, ``omega`` (complex ``B + (F,)``, as in :func:`frequency_response`;
        ``B`` when ``paired``), ``residual`` (same shape: the relative fixed-point residual
        max |G(X) - X| / max |X| of the returned iterate, the one with the smallest residual among
        the ``n_iter`` + 1 Newton iterates: on this piecewise-linear problem Newton's steps can cycle
        between switching patterns), ``change`` (relative size of the last Newton step) and
        ``converged`` (bool: ``residual`` < :data:`HB_TOL` and finite).  A response that did not
        converge is not a small-signal response and is flagged, never to be used as one.
    """
    check_variant(variant, LINEAR_VARIANTS)
    if not isinstance(frequencies, jax.core.Tracer):
        fc = np.asarray(frequencies, float).ravel()
        if fc.size == 0 or np.any(~np.isfinite(fc)) or np.any(fc <= 0):
            raise ValueError("frequencies must be a non-empty array of finite values > 0 Hz")
    batch = lin.theta.shape
    if paired and tuple(jnp.shape(frequencies)) != tuple(batch):
        raise ValueError(f"paired=True: frequencies must have the linearisation's batch shape {batch}, "
                         f"got {tuple(jnp.shape(frequencies))}")
    f = jnp.ravel(jnp.asarray(frequencies))
    if variant == "reduced":  # smooth: the linearisation is exact
        H = frequency_response(lin, f)
        th, om = H["theta"], H["omega"]
        if paired:
            th, om = (x.reshape(-1, f.size)[jnp.arange(f.size), jnp.arange(f.size)].reshape(batch) for x in (th, om))
        return dict(theta=th, omega=om, residual=jnp.zeros(th.shape), change=jnp.zeros(th.shape),
                    converged=jnp.ones(th.shape, bool))
    dt = _dtype(params)
    M = params.n_muscles
    uh = jnp.broadcast_to(jnp.asarray(0.0 if u_h is None else u_h, dt), (M,))
    flat = jax.tree.map(lambda v: v.reshape((-1,) + v.shape[len(batch):]), lin)
    th, om, res, ch = _hb_flat(params, flat, uh, f.astype(dt), variant, int(n_harmonics), int(n_iter), bool(paired))
    shp = batch if paired else batch + f.shape
    res, ch = res.reshape(shp), ch.reshape(shp)
    return dict(theta=th.reshape(shp), omega=om.reshape(shp), residual=res, change=ch,
                converged=jnp.isfinite(res) & (res < HB_TOL))


@partial(jax.jit, static_argnums=(4, 5, 6, 7))
def _hb_flat(params, flat, u_h, f, variant, n_harm, n_iter, paired):
    def at(L, ff):
        e_a = channel_to_muscles(params, jnp.stack([L.e_af, L.e_ae]))
        return _hb_one(params, L, e_a, u_h, ff, variant, n_harm, n_iter)

    if paired:
        return jax.vmap(at)(flat, f)
    return jax.vmap(lambda L: jax.vmap(lambda ff: at(L, ff))(f))(flat)
