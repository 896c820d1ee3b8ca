"""Equilibrium and stiffness maps, the zero-torque curve C0 and the reduced model (paper §III-B).

Public API (MODEL.md §6; all SI units; every function jit/vmap-able and
differentiable with respect to every parameter):

* ``solve_equilibrium(params, e_af, e_ae, *, u_h=None, M_e=0.0, variant="full",
  stiffness_method="implicit", fd_step=1e-4, n_scan=24, n_polish=3, tol=None)
  -> Equilibrium``: for FES co-activations of any (broadcastable) shapes, the stable
  equilibrium angle reached on release from θ = 0, its residual, ``converged``,
  ``status`` (0 converged / 1 rests at the flexion limit / 2 rests at the extension
  limit / 3 failed), per-muscle steady states (``l_m, l_if, a, eps_if, u_rf, F,
  moment, r``: shape ``batch + (M,)``) and the stiffnesses ``k_mtf, k_mte, k_c,
  k_total, k_naive`` [N·m/rad].
* ``stiffness(params, theta, e_af, e_ae, *, u_h=None, variant="full", method="implicit",
  fd_step=1e-4) -> dict``: k = -dM/dθ with every internal state re-settled.
* ``equilibrium_map(params, n=101, *, ...) -> Equilibrium`` with ``(n, n)`` fields over
  ``e_af`` (axis 0) × ``e_ae`` (axis 1) ∈ [0, 1]², in one compiled call.
* ``zero_torque_curve(params, n=201, *, u_h=None, variant="full") -> ZeroTorqueCurve``
  with fields ``u_c0, e_af, e_ae, theta, k_c, k_total, residual, valid`` (each ``(n,)``),
  computed by root finding on the lines e_af + e_ae = σ (not by contouring).
* ``f0(curve, u) -> (e_af, e_ae)`` and ``k_c_at(curve, u) -> k_c`` [N·m/rad]:
  the paper's f0(u_c0) and k_c(f0(u_c0)) for u ∈ [0, 1] (any shape), by interpolation
  along the dense polyline; differentiable in u and in the parameters.
* ``simulate_reduced_at(params, curve, u_c0, inputs, *, duration, dt) -> Trajectory``
  (eqs. (13)-(14)) and ``compare_full_reduced(...)`` for full and reduced side by side.
* ``sharded_equilibrium_map(params, n, *, mesh=None, ...)``: the same map with the grid
  rows split over all devices (``jax.sharding``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .geometry import moment_arm_slope
from .joint import gravity_moment, passive_moment
from .model import channel_to_muscles, check_variant, muscle_steady_states
from .params import Params
from .solvers import root_scalar
from .statics import (
    AT_EXTENSION_LIMIT,
    AT_FLEXION_LIMIT,
    CONVERGED,
    FAILED,
    NET_MOMENT,
    STATUS_NAMES,
    release_bracket,
)

__all__ = [
    "Equilibrium",
    "ZeroTorqueCurve",
    "solve_equilibrium",
    "stiffness",
    "equilibrium_map",
    "zero_torque_curve",
    "f0",
    "k_c_at",
    "simulate_reduced_at",
    "compare_full_reduced",
    "sharded_equilibrium_map",
    "device_mesh",
    "STATUS_NAMES",
    "CONVERGED",
    "AT_FLEXION_LIMIT",
    "AT_EXTENSION_LIMIT",
    "FAILED",
    "default_tol",
]

STATIC_VARIANTS = ("full", "simplified", "no_muscle")
_PER_MUSCLE = ("l_m", "l_if", "a", "eps_if", "u_rf", "eps_t", "F", "moment", "r")


# ---------------------------------------------------------------------------------------
# result types
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Equilibrium:
    """Static equilibria of a batch of co-activations (MODEL.md §6).

    Batch shape ``B`` = the broadcast shape of ``e_af`` and ``e_ae``.  Fields of shape ``B``:
    ``e_af``, ``e_ae`` (FES excitations of the two channels), ``theta`` [rad] (the stable
    equilibrium reached on release from θ = 0; the limit angle when none lies in the range),
    ``residual`` [N·m] (|net moment| at ``theta``, evaluated after the last solver step, plus
    Σ_i |F0_i r_i × muscle i's own force-balance residual|: an upper bound on the net-moment error),
    ``converged`` (bool), ``status`` (int: 0 converged, 1 no equilibrium in range, rests at the
    flexion limit, 2 same at the extension limit, 3 solver failed), ``stable`` (bool,
    dM_net/dθ < 0 at ``theta``), ``multiple`` (bool: the scan saw more than one stable root in
    the valid range; the one reached from θ = 0 is returned), ``M_mtf``, ``M_mte`` [N·m]
    (flexor moment and extensor moment magnitude, eq. (1)), and the low-frequency stiffnesses
    [N·m/rad], k = -dM/dθ with every internal state re-settled (fibre and spindle lengths in
    force balance, activation and static reflex at their new values): ``k_mtf`` (flexors),
    ``k_mte`` (extensors), ``k_c = k_mtf + k_mte`` (muscles), ``k_total`` (k_c + dM_p/dθ -
    dM_g/dθ: the whole joint) and ``k_naive`` = Σ k_mt,i r_i² (the naive estimate that omits
    the -F_i dr_i/dθ term).  Per muscle, shape ``B + (M,)``: ``l_m`` (CE length / l0),
    ``l_if`` (intrafusal CE length / its optimum), ``a`` (activation = e_m), ``eps_if``
    (spindle strain), ``u_rf`` (static reflex), ``eps_t`` (tendon strain), ``F`` [N],
    ``moment`` [N·m] (signed, + flexing), ``r`` [m] (signed moment arm).

    The answer is *static* stability: near a spindle threshold a statically stable
    equilibrium can still oscillate under the delayed reflex (MODEL.md §8); use
    :func:`wristjax.simulate` for the dynamics.
    """

    e_af: Any
    e_ae: Any
    theta: Any
    residual: Any
    converged: Any
    status: Any
    stable: Any
    multiple: Any
    M_mtf: Any
    M_mte: Any
    k_mtf: Any
    k_mte: Any
    k_c: Any
    k_total: Any
    k_naive: Any
    l_m: Any
    l_if: Any
    a: Any
    eps_if: Any
    u_rf: Any
    eps_t: Any
    F: Any
    moment: Any
    r: Any

    def status_counts(self) -> dict:
        """Number of points per status name (concrete results only)."""
        s = np.asarray(self.status).reshape(-1)
        return {STATUS_NAMES[c]: int(np.sum(s == c)) for c in STATUS_NAMES}


Equilibrium = jax.tree_util.register_dataclass(
    Equilibrium, data_fields=[f.name for f in fields(Equilibrium)], meta_fields=[])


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


# ---------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------
def _dtype(params):
    return jnp.result_type(params.joint.theta_max)


def _is_concrete(x):
    return not isinstance(x, jax.core.Tracer)


def _check_params(params):
    if not isinstance(params, Params):
        raise ValueError(f"params must be a wristjax Params, got {type(params).__name__}")


def _u_h_vector(params, u_h):
    M = params.n_muscles
    dt = _dtype(params)
    if u_h is None:
        return jnp.zeros((M,), dt)
    u = jnp.asarray(u_h, dt)
    if u.ndim == 0:
        u = jnp.full((M,), u)
    if u.shape != (M,):
        raise ValueError(f"u_h must be a scalar or have shape ({M},) (one value per muscle), got {u.shape}")
    if _is_concrete(u) and (np.any(~np.isfinite(np.asarray(u))) or np.any(np.asarray(u) < 0)
                            or np.any(np.asarray(u) > 1)):
        raise ValueError(f"u_h must lie in [0, 1], got {np.asarray(u)}")
    return u


def _check_excitation(name, e, dt):
    e = jnp.asarray(e, dt)
    if _is_concrete(e):
        v = np.asarray(e)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name} contains NaN or infinite values")
        if np.any(v < 0) or np.any(v > 1):
            raise ValueError(f"{name} must lie in [0, 1] (FES excitation), got values in [{v.min()}, {v.max()}]")
    return e


def _net_terms(params, theta, ss, M_e):
    jp = params.joint
    return jnp.sum(ss["moment"], -1) - passive_moment(theta, 0.0, jp) + gravity_moment(theta, jp) + M_e


def _ss_and_slope(params, theta, e_a, u_h, M_e, variant, guess=None):
    """Steady states at θ and their total θ-derivatives (one jvp), plus net moment and slope.

    ``guess``: optional (M,) warm start for the muscles' solves (their ``x_warm`` at a nearby θ).
    """

    def fn(th):
        ss = muscle_steady_states(params, th, e_a, u_h, variant, guess)
        return ss, _net_terms(params, th, ss, M_e)

    (ss, net), (dss, dnet) = jax.jvp(fn, (theta,), (jnp.ones_like(theta),))
    return ss, dss, net, dnet


def _moment_slopes(params, theta, e_a, u_h, M_e, variant, method, fd_step, dss, dnet):
    """(dmoment_i/dθ (M,), dF_i/dθ (M,), dnet/dθ) at θ: the exact jvp values ``dss``, ``dnet`` for
    method "implicit", or the paper's central difference of the re-settled muscles for "fd"."""
    if method != "fd":
        return dss["moment"], dss["F"], dnet
    ssp = muscle_steady_states(params, theta + fd_step, e_a, u_h, variant)
    ssm = muscle_steady_states(params, theta - fd_step, e_a, u_h, variant)
    h2 = 2.0 * fd_step
    dnet = (_net_terms(params, theta + fd_step, ssp, M_e) - _net_terms(params, theta - fd_step, ssm, M_e)) / h2
    return (ssp["moment"] - ssm["moment"]) / h2, (ssp["F"] - ssm["F"]) / h2, dnet


@partial(jax.custom_jvp, nondiff_argnums=(0,))
def _ift(f, x, args):
    """x (a root of f(·, args), found without derivatives) made implicitly differentiable."""
    return x


@_ift.defjvp
def _ift_jvp(f, primals, tangents):
    x, args = primals
    targs = tangents[1]
    _, f_lin = jax.linearize(f, x, args)
    dfdx = f_lin(jnp.ones_like(x), jax.tree.map(jnp.zeros_like, args))
    dfda = f_lin(jnp.zeros_like(x), targs)
    safe = jnp.where(dfdx != 0.0, dfdx, 1.0)
    return x, jnp.where(dfdx != 0.0, -dfda / safe, 0.0)


def _scan_grid(params, n_scan):
    jp = params.joint
    u = jnp.linspace(0.0, 1.0, n_scan + 1, dtype=_dtype(params))
    return jnp.concatenate([jp.theta_min * u[::-1], jp.theta_max * u[1:]])


# ---------------------------------------------------------------------------------------
# the per-point solve: bracket from a scan, safeguarded Newton polish, final evaluation
# ---------------------------------------------------------------------------------------
def _finish_point(params, e_a, u_h, M_e, grid, mg, variant, n_scan, n_polish, tol, stiffness_method, fd_step,
                  lif_grid=None):
    """One co-activation from its scan values ``mg`` (net moment on ``grid``) to an Equilibrium row.

    ``lif_grid``: optional (M, G) intrafusal lengths of the muscles on ``grid`` (from the scan);
    when given, the first polish step starts the muscle solves from their interpolation.
    """
    jp = params.joint
    f = NET_MOMENT[variant]
    args = (params, e_a, u_h, M_e)
    flex, any_cross, j, side, gside = release_bracket(mg, grid, n_scan)
    a_, b_ = gside[j], gside[j + 1]
    fa, fb = side[j], side[j + 1]
    # increasing-θ orientation: f(lo) >= 0 >= f(hi) for a stable root
    lo, hi = jnp.minimum(a_, b_), jnp.maximum(a_, b_)
    x0 = a_ - fa * (b_ - a_) / jnp.where(fb != fa, fb - fa, 1.0)  # regula falsi
    x0 = jnp.clip(x0, lo, hi)
    # stable roots anywhere on the scan: f > 0 then f <= 0 with increasing θ
    n_stable = jnp.sum((mg[:-1] > 0.0) & (mg[1:] <= 0.0))
    cst = lax.stop_gradient

    def step(x, lo, hi, guess):
        ss, _, fx, dfx = _ss_and_slope(cst(params), x, cst(e_a), cst(u_h), cst(M_e), variant, guess)
        lo = jnp.where(fx >= 0.0, x, lo)
        hi = jnp.where(fx <= 0.0, x, hi)
        xn = x - fx / jnp.where(dfx != 0.0, dfx, -1.0)
        ok = (dfx < 0.0) & (xn >= lo) & (xn <= hi) & jnp.isfinite(xn)
        xn = jnp.where(ok, xn, 0.5 * (lo + hi))
        xn = jnp.where(fx == 0.0, x, xn)
        return xn, lo, hi, ss["x_warm"]

    # the first step solves the muscles cold; the others start from the previous step's l_if.
    # Without a crossing the polish is pinned at the limit (so its warm start is the limit's state).
    lim = jnp.where(flex, jp.theta_max, jp.theta_min)
    at_limit = ~any_cross
    x0, lo, hi = (jnp.where(at_limit, lim, v) for v in (x0, lo, hi))
    x, lo, hi = cst(x0), cst(lo), cst(hi)
    guess = None
    if lif_grid is not None:
        side_lif = jnp.where(flex, lif_grid[:, n_scan:], lif_grid[:, n_scan::-1])
        w = (x0 - a_) / jnp.where(b_ != a_, b_ - a_, 1.0)
        guess = cst(jnp.where(at_limit, side_lif[:, -1], side_lif[:, j] + w * (side_lif[:, j + 1] - side_lif[:, j])))
    if n_polish > 0:
        x, lo, hi, guess = step(x, lo, hi, guess)
        x, lo, hi, guess = lax.fori_loop(1, n_polish, lambda _, st: step(*st), (x, lo, hi, guess))
    x = jnp.where(at_limit, lim, x)
    theta = _ift(f, x, args)
    theta = jnp.where(at_limit, cst(lim), theta)
    ss, dss, net, dnet = _ss_and_slope(params, theta, e_a, u_h, M_e, variant, None if guess is None else cst(guess))
    dmom, dF, dnet = _moment_slopes(params, theta, e_a, u_h, M_e, variant, stiffness_method, fd_step, dss, dnet)
    roles = np.array([r == "flexor" for r in params.muscles.roles])
    k_i = -dmom
    k_mtf = jnp.sum(jnp.where(roles, k_i, 0.0), -1)
    k_mte = jnp.sum(jnp.where(roles, 0.0, k_i), -1)
    k_c = k_mtf + k_mte
    k_total = -dnet
    k_naive = jnp.sum(-dF * ss["r"], -1)
    M_mtf = jnp.sum(jnp.where(roles, ss["moment"], 0.0), -1)
    M_mte = -jnp.sum(jnp.where(roles, 0.0, ss["moment"]), -1)
    # |net moment| plus the moment equivalent of every muscle's own force-balance error, so that a
    # muscle solve that did not converge cannot hide behind a small net moment
    residual = cst(jnp.abs(net) + jnp.sum(jnp.abs(ss["residual"] * params.muscles.F0 * ss["r"]), -1))
    finite = jnp.isfinite(theta) & jnp.isfinite(residual) & jnp.isfinite(k_total)
    stable = k_total > 0.0
    tol = default_tol(_dtype(params)) if tol is None else tol
    status = jnp.where(at_limit, jnp.where(flex, AT_FLEXION_LIMIT, AT_EXTENSION_LIMIT),
                       jnp.where((residual <= tol) & stable, CONVERGED, FAILED))
    status = jnp.where(finite, status, FAILED).astype(jnp.int32)
    row = dict(theta=theta, residual=residual, converged=status == CONVERGED, status=status, stable=stable,
               multiple=n_stable > 1, M_mtf=M_mtf, M_mte=M_mte, k_mtf=k_mtf, k_mte=k_mte, k_c=k_c,
               k_total=k_total, k_naive=k_naive)
    row.update({k: ss[k] for k in _PER_MUSCLE})
    return row


def _options(variant, stiffness_method, fd_step, n_scan, n_polish, tol):
    check_variant(variant, STATIC_VARIANTS)
    if stiffness_method not in ("implicit", "fd"):
        raise ValueError(f"stiffness_method must be 'implicit' or 'fd', got {stiffness_method!r}")
    if not (isinstance(fd_step, (int, float)) and fd_step > 0):
        raise ValueError(f"fd_step must be a positive angle in rad, got {fd_step!r}")
    if not (isinstance(n_scan, int) and n_scan >= 2):
        raise ValueError(f"n_scan must be an int >= 2, got {n_scan!r}")
    if not (isinstance(n_polish, int) and n_polish >= 0):
        raise ValueError(f"n_polish must be an int >= 0, got {n_polish!r}")
    if tol is not None and not (isinstance(tol, (int, float)) and tol > 0):
        raise ValueError(f"tol must be a positive moment in N·m (or None for the dtype default), got {tol!r}")
    return (variant, stiffness_method, float(fd_step), int(n_scan), int(n_polish), None if tol is None else float(tol))


def default_tol(dtype) -> float:
    """Default convergence tolerance on |net moment| [N·m]: sqrt(machine eps of ``dtype``) × 1 N·m.

    1.5e-8 N·m in float64 (the default map's residuals stay below 3e-11), 3.5e-4 N·m in float32
    (residuals up to 1.6e-4 on the 101² map: the muscle solves and the net moment, a difference of
    moments of several N·m, lose digits), so float32 maps are not all "failed".
    """
    return float(np.sqrt(np.finfo(np.dtype(dtype)).eps))


@partial(jax.jit, static_argnums=(5,))
def _solve_points(params, e_af, e_ae, u_h, M_e, opts):
    """Flat (N,) co-activations: scan each point's net moment, then finish it."""
    variant, method, fd_step, n_scan, n_polish, tol = opts
    grid = _scan_grid(params, n_scan)
    f = NET_MOMENT[variant]

    def one(ef, ee):
        e_a = channel_to_muscles(params, jnp.stack([ef, ee]))
        args = (params, e_a, u_h, M_e)
        mg = jax.vmap(lambda th: f(th, lax.stop_gradient(args)))(grid)
        row = _finish_point(params, e_a, u_h, M_e, grid, mg, variant, n_scan, n_polish, tol, method, fd_step)
        return row

    return jax.vmap(one)(e_af, e_ae)


def _to_result(rows, e_af, e_ae, shape):
    rows = {k: v.reshape(shape + v.shape[1:]) for k, v in rows.items()}
    return Equilibrium(e_af=e_af.reshape(shape), e_ae=e_ae.reshape(shape), **rows)


def solve_equilibrium(params, e_af, e_ae, *, u_h=None, M_e=0.0, variant: str = "full",
                      stiffness_method: str = "implicit", fd_step: float = 1e-4, n_scan: int = 24,
                      n_polish: int = 3, tol: float | None = None) -> Equilibrium:
    """Stable static equilibria and stiffnesses for a batch of FES co-activations (MODEL.md §6).

    For each co-activation c = (e_af, e_ae) (the FES excitations of the flexor and the
    extensor channel, standing for e_a at steady state), finds the angle θ* with θ̇ = 0 and
    every internal state at steady state (:func:`wristjax.muscle.steady_state`) where the net
    static moment of eq. (1), Σ F_i r_i - M_p + M_g + M_e, vanishes with dM/dθ < 0, as reached
    when the wrist is released from θ = 0: the net moment is scanned from 0 in the direction it
    pushes (``n_scan`` cells to each limit) and the first stable crossing is polished with
    ``n_polish`` safeguarded Newton steps (dM/dθ from implicit differentiation of the nested
    steady-state solves).  Without a crossing the wrist rests against the limit it is pushed to
    (status 1 or 2, ``theta`` = that limit).  θ* is differentiable (implicit function theorem).

    Args:
        params: unbatched :class:`~wristjax.params.Params` (vmap this function for batches).
        e_af, e_ae: FES excitations in [0, 1], any broadcastable shapes.
        u_h: descending drive, scalar or (M,) (default 0).
        M_e: constant external moment [N·m] (default 0).
        variant: "full" (compliant tendon + spindle reflex), "simplified" or "no_muscle".
        stiffness_method: "implicit" (exact total derivative through the solves) or "fd" (the
            paper's perturbation: central difference of the settled moments, step ``fd_step`` [rad]).
        n_scan, n_polish: scan cells per side and Newton steps (static ints).
        tol: |net moment| [N·m] below which a root counts as converged (default
            :func:`default_tol` of the parameters' dtype: 1.5e-8 in float64, 3.5e-4 in float32).

    Returns:
        :class:`Equilibrium` with fields of the broadcast shape (per-muscle fields add (M,)).

    Raises:
        ValueError: excitations outside [0, 1] or non-finite, bad options (naming the argument).
    """
    _check_params(params)
    opts = _options(variant, stiffness_method, fd_step, n_scan, n_polish, tol)
    dt = _dtype(params)
    e_af = _check_excitation("e_af", e_af, dt)
    e_ae = _check_excitation("e_ae", e_ae, dt)
    e_af, e_ae = jnp.broadcast_arrays(e_af, e_ae)
    shape = e_af.shape
    uh = _u_h_vector(params, u_h)
    rows = _solve_points(params, e_af.reshape(-1), e_ae.reshape(-1), uh, jnp.asarray(M_e, dt), opts)
    return _to_result(rows, e_af, e_ae, shape)


# ---------------------------------------------------------------------------------------
# stiffness at given angles
# ---------------------------------------------------------------------------------------
@partial(jax.jit, static_argnums=(6, 7, 8))
def _stiffness_points(params, theta, e_af, e_ae, u_h, M_e, variant, method, fd_step):
    roles = np.array([r == "flexor" for r in params.muscles.roles])

    def one(th, ef, ee):
        e_a = channel_to_muscles(params, jnp.stack([ef, ee]))
        ss, dss, net, dnet = _ss_and_slope(params, th, e_a, u_h, M_e, variant)
        dmom, dF, dnet = _moment_slopes(params, th, e_a, u_h, M_e, variant, method, fd_step, dss, dnet)
        k_i = -dmom
        k_mtf = jnp.sum(jnp.where(roles, k_i, 0.0))
        k_mte = jnp.sum(jnp.where(roles, 0.0, k_i))
        return dict(k_i=k_i, k_mtf=k_mtf, k_mte=k_mte, k_c=k_mtf + k_mte, k_total=-dnet,
                    k_naive=jnp.sum(-dF * ss["r"]), k_geom=jnp.sum(-ss["F"] * jax.vmap(moment_arm_slope)(
                        jnp.broadcast_to(th, ss["F"].shape), params.muscles.lmt_coef)), net=net)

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
    _check_params(params)
    check_variant(variant, STATIC_VARIANTS)
    if method not in ("implicit", "fd"):
        raise ValueError(f"method must be 'implicit' or 'fd', got {method!r}")
    if not (isinstance(fd_step, (int, float)) and fd_step > 0):
        raise ValueError(f"fd_step must be a positive angle in rad, got {fd_step!r}")
    dt = _dtype(params)
    e_af = _check_excitation("e_af", e_af, dt)
    e_ae = _check_excitation("e_ae", e_ae, dt)
    theta = jnp.asarray(theta, dt)
    theta, e_af, e_ae = jnp.broadcast_arrays(theta, e_af, e_ae)
    shape = theta.shape
    out = _stiffness_points(params, theta.reshape(-1), e_af.reshape(-1), e_ae.reshape(-1), _u_h_vector(params, u_h),
                            jnp.asarray(M_e, dt), variant, method, float(fd_step))
    return {k: v.reshape(shape + v.shape[1:]) for k, v in out.items()}


# ---------------------------------------------------------------------------------------
# the map over the co-activation grid (separable scan)
# ---------------------------------------------------------------------------------------
def _muscle_tables(params, levels, grid, u_h, variant):
    """Per-muscle settled moments and intrafusal lengths on (levels × grid): two (M, L, G) arrays.

    The net moment is separable: muscle i only sees its own channel's excitation, so the
    scan of the whole n×n grid needs M·n·G steady states instead of n²·M·G.  The lengths
    warm-start each point's polish.
    """
    from .muscle import steady_state  # noqa: PLC0415

    def one_muscle(mp, uh):
        def at(e, th):
            ss = steady_state(th, e, uh, mp, variant)
            return ss["moment"], ss["x_warm"]

        return jax.vmap(lambda e: jax.vmap(lambda th: at(e, th))(grid))(levels)

    return jax.vmap(one_muscle)(params.muscles, u_h)


def _map_rows(params, ef_idx, ee_idx, levels, u_h, M_e, opts):
    """Equilibrium rows for the points (levels[ef_idx], levels[ee_idx])."""
    variant, method, fd_step, n_scan, n_polish, tol = opts
    grid = _scan_grid(params, n_scan)
    jp = params.joint
    T, T_lif = lax.stop_gradient(_muscle_tables(params, levels, grid, u_h, variant))  # (M, L, G) each
    ch = np.asarray(params.muscles.channels)
    base = -passive_moment(grid, 0.0, jp) + gravity_moment(grid, jp) + M_e

    def one(i, k):
        idx = jnp.where(jnp.asarray(ch == 0), i, k)  # (M,) level index of each muscle
        mg = jnp.sum(T[jnp.arange(len(ch)), idx, :], 0) + base
        e_a = levels[idx]
        return _finish_point(params, e_a, u_h, M_e, grid, lax.stop_gradient(mg), variant, n_scan, n_polish, tol,
                             method, fd_step, lif_grid=T_lif[jnp.arange(len(ch)), idx, :])

    return jax.vmap(one)(ef_idx, ee_idx)


@partial(jax.jit, static_argnums=(1, 4))
def _equilibrium_map(params, n, u_h, M_e, opts):
    dt = _dtype(params)
    levels = jnp.linspace(0.0, 1.0, n, dtype=dt)
    I, K = jnp.meshgrid(jnp.arange(n), jnp.arange(n), indexing="ij")
    rows = _map_rows(params, I.reshape(-1), K.reshape(-1), levels, u_h, M_e, opts)
    return _to_result(rows, levels[I], levels[K], (n, n))


def equilibrium_map(params, n: int = 101, *, u_h=None, M_e=0.0, variant: str = "full",
                    stiffness_method: str = "implicit", fd_step: float = 1e-4, n_scan: int = 24,
                    n_polish: int = 3, tol: float | None = None) -> Equilibrium:
    """Equilibria and stiffnesses on the n×n co-activation grid e_af, e_ae ∈ [0, 1] (paper Figs. 6-7).

    Same answers as :func:`solve_equilibrium` on the grid points (``e_af`` along axis 0,
    ``e_ae`` along axis 1, both ``linspace(0, 1, n)``), in one compiled call.  The release
    scan uses the separability of the net moment (each muscle sees one channel), so it costs
    M·n steady-state curves instead of n²; every point is then polished and evaluated
    exactly at its own θ*.

    Args:
        params: unbatched :class:`~wristjax.params.Params` (vmap for parameter batches).
        n: grid points per axis (static, >= 2; default 101).
        Other arguments as in :func:`solve_equilibrium`.

    Returns:
        :class:`Equilibrium` with ``(n, n)`` fields (per-muscle fields ``(n, n, M)``).
    """
    _check_params(params)
    if not (isinstance(n, (int, np.integer)) and n >= 2):
        raise ValueError(f"n must be an int >= 2 (grid points per axis), got {n!r}")
    opts = _options(variant, stiffness_method, fd_step, n_scan, n_polish, tol)
    dt = _dtype(params)
    return _equilibrium_map(params, int(n), _u_h_vector(params, u_h), jnp.asarray(M_e, dt), opts)


# ---------------------------------------------------------------------------------------
# zero-torque curve C0 (MODEL.md §6), by root finding on the lines e_af + e_ae = σ
# ---------------------------------------------------------------------------------------
def _m0(params, c, u_h, M_e, variant):
    """Net static moment at θ = 0 for the co-activation c = (e_af, e_ae) [N·m]."""
    e_a = channel_to_muscles(params, c)
    th = jnp.zeros((), _dtype(params))
    return NET_MOMENT[variant](th, (params, e_a, u_h, M_e))


def _g_seg(t, args, variant):
    params, u_h, M_e, P0, P1 = args
    return _m0(params, P0 + t * (P1 - P0), u_h, M_e, variant)


_G_SEG = {v: partial(_g_seg, variant=v) for v in STATIC_VARIANTS}
_ZT_ITERS = 40


def _seg_root(params, u_h, M_e, P0, P1, variant):
    """t ∈ [0, 1] with m0(P0 + t (P1 - P0)) = 0 (clamped to an end when not bracketed)."""
    g = _G_SEG[variant]
    args = (params, u_h, M_e, P0, P1)
    one = jnp.ones((), _dtype(params))
    t = root_scalar(g, args, 0.0 * one, one, 0.5 * one, _ZT_ITERS, "chandrupatla")
    g01 = lax.stop_gradient(jax.vmap(g, in_axes=(0, None))(jnp.stack([0.0 * one, one]), args))  # one traced copy
    g0, g1 = g01[0], g01[1]
    up = g1 >= g0  # orientation along the segment
    below0 = jnp.where(up, g0 >= 0.0, g0 <= 0.0)  # already past the root at t = 0
    above1 = jnp.where(up, g1 <= 0.0, g1 >= 0.0)
    t = jnp.where(below0, 0.0 * t, jnp.where(above1, one + 0.0 * t, t))
    return t


@partial(jax.jit, static_argnums=(3, 4))
def _zero_torque_curve(params, u_h, M_e, n, variant):
    dt = _dtype(params)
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
    s_edges = jax.vmap(lambda a, b: _seg_root(params, u_h, M_e, a, b, variant))(P0s, P1s)
    s_left, s_bottom, s_top, s_right = s_edges[0], s_edges[1], s_edges[2], s_edges[3]
    sig0 = jnp.where(m00 > 0.0, s_left, jnp.where(m00 < 0.0, s_bottom, z))
    sig1 = 1.0 + jnp.where(m11 > 0.0, s_top, s_right)
    u = jnp.linspace(0.0, 1.0, n, dtype=dt)
    sig = sig0 + u * (sig1 - sig0)

    def point(s):
        P0 = jnp.stack([jnp.maximum(0.0, s - 1.0), jnp.minimum(1.0, s)])  # extensor-most end
        P1 = jnp.stack([jnp.minimum(1.0, s), jnp.maximum(0.0, s - 1.0)])  # flexor-most end
        t = _seg_root(params, u_h, M_e, P0, P1, variant)
        c = P0 + t * (P1 - P0)
        e_a = channel_to_muscles(params, c)
        ss, dss, net, dnet = _ss_and_slope(params, jnp.zeros((), dt), e_a, u_h, M_e, variant)
        roles = np.array([r == "flexor" for r in params.muscles.roles])
        k_i = -dss["moment"]
        k_mtf = jnp.sum(jnp.where(roles, k_i, 0.0))
        k_mte = jnp.sum(jnp.where(roles, 0.0, k_i))
        return c, jnp.abs(lax.stop_gradient(net)), k_mtf, k_mte, -dnet

    c, res, k_mtf, k_mte, k_tot = jax.vmap(point)(sig)
    e_af, e_ae = c[:, 0], c[:, 1]
    seg = jnp.sqrt(jnp.diff(e_af) ** 2 + jnp.diff(e_ae) ** 2 + 1e-30)
    s_len = jnp.concatenate([jnp.zeros((1,), dt), jnp.cumsum(seg)])
    length = s_len[-1]
    u_c0 = s_len / jnp.where(length > 0.0, length, 1.0)
    scale = 1.0 + jnp.abs(m10) + jnp.abs(m01)
    valid = exists & (res <= 0.1 * default_tol(dt) * scale)  # 1.5e-9·scale in float64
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
    _check_params(params)
    check_variant(variant, STATIC_VARIANTS)
    if not (isinstance(n, (int, np.integer)) and n >= 2):
        raise ValueError(f"n must be an int >= 2 (points on the curve), got {n!r}")
    return _zero_torque_curve(params, _u_h_vector(params, u_h), jnp.asarray(M_e, _dtype(params)), int(n), variant)


def _check_u(u):
    u = jnp.asarray(u)
    if _is_concrete(u):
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


# ---------------------------------------------------------------------------------------
# reduced model from the curve, eqs. (13)-(14)
# ---------------------------------------------------------------------------------------
def simulate_reduced_at(params, curve: ZeroTorqueCurve, u_c0, inputs, *, duration: float, dt: float = 2e-4,
                        theta0=None, save_every: int = 1):
    """Simulate the reduced model J θ̈ = -M_p - k_c(f0(u_c0)) θ + M_g + M_e (eqs. (13)-(14)).

    Args:
        params: :class:`~wristjax.params.Params`; curve: from :func:`zero_torque_curve`;
        u_c0: co-contraction level in [0, 1] (scalar); inputs: :class:`~wristjax.inputs.Inputs`
            (only ``M_e`` is used); duration, dt [s]; theta0 [rad] (default 0).

    Returns:
        :class:`~wristjax.simulate.Trajectory` (muscle fields zero, M_muscle = -k_c θ).
    """
    from .simulate import simulate  # noqa: PLC0415

    k = k_c_at(curve, u_c0)
    return simulate(params, inputs, duration=duration, dt=dt, variant="reduced", reduced_stiffness=k,
                    theta0=theta0, save_every=save_every)


def compare_full_reduced(params, curve: ZeroTorqueCurve, u_c0, M_e, *, duration: float, dt: float = 2e-4,
                         save_every: int = 1, variant: str = "full"):
    """Full (or simplified) model at the co-activation f0(u_c0) and the reduced model, same M_e.

    Args:
        params: :class:`~wristjax.params.Params`; curve: :class:`ZeroTorqueCurve`;
        u_c0: co-contraction level in [0, 1] (Python float or concrete scalar);
        M_e: external moment, a :class:`~wristjax.inputs.Signal` (e.g. ``sinusoid(0.1, 5.0)``) or
            a constant [N·m]; duration, dt [s]; variant: "full" or "simplified".

    Returns:
        (full Trajectory, reduced Trajectory, dict(e_af, e_ae, k_c)).  Both start at θ = 0,
        the zero-torque posture of f0(u_c0).
    """
    from .inputs import make_inputs  # noqa: PLC0415
    from .simulate import simulate  # noqa: PLC0415

    e_af, e_ae = f0(curve, u_c0)
    k = k_c_at(curve, u_c0)
    inputs = make_inputs(params.n_muscles, e_af=float(e_af), e_ae=float(e_ae), M_e=M_e)
    full = simulate(params, inputs, duration=duration, dt=dt, variant=variant, theta0=0.0, save_every=save_every)
    red = simulate(params, inputs, duration=duration, dt=dt, variant="reduced", reduced_stiffness=k, theta0=0.0,
                   save_every=save_every)
    return full, red, dict(e_af=e_af, e_ae=e_ae, k_c=k)


# ---------------------------------------------------------------------------------------
# sharding over devices (jax.sharding); the same code runs multi-host under jax.distributed
# ---------------------------------------------------------------------------------------
def device_mesh(devices=None, axis: str = "points"):
    """A 1-D :class:`jax.sharding.Mesh` over ``devices`` (default: all of ``jax.devices()``, which on
    several hosts, after ``jax.distributed.initialize()``, are the devices of every process)."""
    devs = np.asarray(jax.devices() if devices is None else devices)
    return jax.sharding.Mesh(devs.reshape(-1), (axis,))


def sharded_equilibrium_map(params, n: int = 101, *, mesh=None, u_h=None, M_e=0.0, variant: str = "full",
                            stiffness_method: str = "implicit", fd_step: float = 1e-4, n_scan: int = 24,
                            n_polish: int = 3, tol: float | None = None) -> Equilibrium:
    """:func:`equilibrium_map` with the n² grid points split over the devices of ``mesh``.

    The points are padded to a multiple of the device count and processed by
    :func:`jax.shard_map` (one shard per device, parameters replicated); the numbers are
    those of the single-device call.  On several hosts, call ``jax.distributed.initialize()``
    in every process first and pass ``device_mesh()`` (the global device list).
    """
    _check_params(params)
    if not (isinstance(n, (int, np.integer)) and n >= 2):
        raise ValueError(f"n must be an int >= 2 (grid points per axis), got {n!r}")
    opts = _options(variant, stiffness_method, fd_step, n_scan, n_polish, tol)
    mesh = device_mesh() if mesh is None else mesh
    dt = _dtype(params)
    return _sharded_map(params, int(n), _u_h_vector(params, u_h), jnp.asarray(M_e, dt), opts, mesh)


@partial(jax.jit, static_argnums=(1, 4, 5))
def _sharded_map(params, n, u_h, M_e, opts, mesh):
    from jax.sharding import PartitionSpec as P  # noqa: PLC0415

    dt = _dtype(params)
    axis = mesh.axis_names[0]
    n_dev = mesh.devices.size
    levels = jnp.linspace(0.0, 1.0, n, dtype=dt)
    I, K = jnp.meshgrid(jnp.arange(n), jnp.arange(n), indexing="ij")
    I, K = I.reshape(-1), K.reshape(-1)
    N = n * n
    pad = (-N) % n_dev
    I = jnp.concatenate([I, jnp.zeros((pad,), I.dtype)])
    K = jnp.concatenate([K, jnp.zeros((pad,), K.dtype)])

    def local(i, k, params, levels, u_h, M_e):
        return _map_rows(params, i, k, levels, u_h, M_e, opts)

    f = jax.shard_map(local, mesh=mesh, in_specs=(P(axis), P(axis), P(), P(), P(), P()), out_specs=P(axis))
    rows = f(I, K, params, levels, u_h, M_e)
    rows = {k: v[:N] for k, v in rows.items()}
    return _to_result(rows, levels[I[:N]], levels[K[:N]], (n, n))
