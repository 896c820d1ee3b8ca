"""The linearisation about a solved equilibrium: :class:`LinearSystem` and :func:`linearise` (package docstring)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..model import channel_to_muscles, check_variant, muscle_steady_states, state_rates
from ..params import Params
from ..physics.joint import gravity_moment, passive_moment
from ..statics import solve_equilibrium

LINEAR_VARIANTS = ("full", "simplified", "no_muscle", "reduced")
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
    return LinearSystem(A0=A0, A_pos=A_pos, A_neg=A_neg, B_d=Bd, G=G, G_lin=G_lin, z_rf=z_rf, tau=tau, b=b, x=x,
                        theta=theta, e_af=e_af, e_ae=e_ae,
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
    n = int(np.prod(shape, dtype=int))
    nb = _batch_bucket(n)
    out = _linearise_flat(params, *(_pad_to(v.reshape(-1), nb) for v in (e_af, e_ae)), uh, _pad_to(kc.reshape(-1), nb),
                          variant, opts)
    return jax.tree.map(lambda v: v[:n].reshape(shape + v.shape[1:]), out)


def _batch_bucket(n: int) -> int:
    """Batch size the compiled linearisation runs at for ``n`` points: the next power of two up to 64, then
    the next multiple of 64, so calls of nearby sizes share one compiled program (the points are
    independent; the padding repeats the last point and is dropped)."""
    if n <= 1:
        return n
    return 1 << (n - 1).bit_length() if n <= 64 else -(-n // 64) * 64


def _pad_to(v, nb):
    """(n,) -> (nb,) by repeating the last entry."""
    n = v.shape[0]
    return v if nb == n else jnp.concatenate([v, jnp.broadcast_to(v[-1:], (nb - n,))])


@partial(jax.jit, static_argnums=(5, 6))
def _linearise_flat(params, e_af, e_ae, u_h, k_c, variant, opts):
    fn = partial(_linearise_one, params, u_h=u_h, variant=variant, eq_opts=dict(opts))
    return jax.vmap(lambda a, b, k: fn(a, b, k_c=k))(e_af, e_ae, k_c)
