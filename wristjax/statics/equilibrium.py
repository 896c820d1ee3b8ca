"""Static equilibria and stiffness maps over FES co-activations (paper §III-B, Figs. 6-7; MODEL.md §6).

* :func:`solve_equilibrium` - for co-activations of any broadcastable shapes, the stable
  equilibrium reached on release from θ = 0 (:mod:`wristjax.statics.release`), its residual and
  status, the settled muscles and the stiffnesses ``k_mtf, k_mte, k_c, k_total, k_naive``.
* :func:`equilibrium_map` - the same on the n×n grid e_af, e_ae ∈ [0, 1]², one compiled call
  (separable scan: M·n steady-state curves instead of n²).
* :func:`sharded_equilibrium_map` - the map with its points split over devices (``jax.sharding``).

All SI units; jit/vmap-able and differentiable with respect to every parameter.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.sharding import PartitionSpec as P

from ..model import channel_to_muscles
from ..physics.joint import gravity_moment, passive_moment
from ..physics.muscle import steady_state
from ..solvers import implicit_root
from .arguments import (
    StaticOptions,
    check_excitation,
    check_grid_size,
    check_params,
    dtype_of,
    static_options,
    u_h_vector,
)
from .release import (
    AT_EXTENSION_LIMIT,
    AT_FLEXION_LIMIT,
    CONVERGED,
    FAILED,
    NET_MOMENT,
    STATUS_NAMES,
    default_tol,
    limit_status,
    hermite,
    refine_grid,
    polish_step,
    release_solve,
    release_table_root,
    scan_grid,
)
from .stiffness import point_stiffness, settled_slope

__all__ = [
    "Equilibrium",
    "solve_equilibrium",
    "equilibrium_map",
    "equilibrium_row",
    "map_rows",
    "sharded_equilibrium_map",
    "device_mesh",
    "STATUS_NAMES",
    "CONVERGED",
    "AT_FLEXION_LIMIT",
    "AT_EXTENSION_LIMIT",
    "FAILED",
    "default_tol",
]

_REDO_DIV = 32  # the map redoes up to N // _REDO_DIV + 8 points by the reference polish (see map_rows)
_MAP_WARM_ITERS = 2  # Newton steps of the map's warm muscle solves (table-interpolated starts; 1 is not enough)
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


# ---------------------------------------------------------------------------------------
# one co-activation: the release solve, then the stiffness row at θ*
# ---------------------------------------------------------------------------------------
def equilibrium_row(params, e_a, u_h, M_e, grid, mg, opts: StaticOptions, lif_grid=None) -> dict:
    """One co-activation from its scan values ``mg`` (net moment on ``grid``) to an Equilibrium row.

    The release solve (:func:`wristjax.statics.release.release_solve`), then the settled muscles
    and the stiffnesses at θ* (:func:`wristjax.statics.stiffness.point_stiffness`).  Beyond
    :func:`~wristjax.statics.release.release_equilibrium`, the status requires static stability
    (k_total > 0) and the residual includes each muscle's own force-balance error.
    ``lif_grid``: optional (M, G) intrafusal lengths of the muscles on ``grid`` (from the scan).
    """
    sol = release_solve(params, e_a, u_h, M_e, grid, mg, opts.variant, opts.n_scan, opts.n_polish, lif_grid,
                        method="newton")
    theta = sol["theta"]
    k = point_stiffness(params, theta, e_a, u_h, M_e, opts.variant, opts.stiffness_method, opts.fd_step,
                        sol["guess"])
    return finish_rows(params, theta, sol["at_limit"], sol["flex"], sol["multiple"], k, opts)


def finish_rows(params, theta, at_limit, flex, multiple, k, opts: StaticOptions) -> dict:
    """Equilibrium row(s) from a solved angle ``theta`` (scalar or (N,)), the release flags and the
    :func:`~wristjax.statics.stiffness.point_stiffness` dict ``k`` at ``theta``: residual, status,
    stability and the per-muscle fields (the one place the status of a static equilibrium is set)."""
    ss = k["ss"]
    # |net moment| plus the moment equivalent of every muscle's own force-balance error, so that a
    # muscle solve that did not converge cannot hide behind a small net moment
    residual = lax.stop_gradient(jnp.abs(k["net"]) + k["muscle_error"])
    finite = jnp.isfinite(theta) & jnp.isfinite(residual) & jnp.isfinite(k["k_total"])
    stable = k["k_total"] > 0.0
    tol = default_tol(dtype_of(params)) if opts.tol is None else opts.tol
    status = limit_status(at_limit, flex, (residual <= tol) & stable, finite)
    row = dict(theta=theta, residual=residual, converged=status == CONVERGED, status=status, stable=stable,
               multiple=multiple)
    row.update({n: k[n] for n in ("M_mtf", "M_mte", "k_mtf", "k_mte", "k_c", "k_total", "k_naive")})
    row.update({n: ss[n] for n in _PER_MUSCLE})
    return row


@partial(jax.jit, static_argnums=(5,))
def _solve_points(params, e_af, e_ae, u_h, M_e, opts):
    """Flat (N,) co-activations: scan each point's net moment, then finish it."""
    grid = scan_grid(params, opts.n_scan)
    f = NET_MOMENT[opts.variant]

    def one(ef, ee):
        e_a = channel_to_muscles(params, jnp.stack([ef, ee]))
        args = (params, e_a, u_h, M_e)
        mg = jax.vmap(lambda th: f(th, lax.stop_gradient(args)))(grid)
        return equilibrium_row(params, e_a, u_h, M_e, grid, mg, opts)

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
    check_params(params)
    opts = static_options(variant, stiffness_method, fd_step, n_scan, n_polish, tol)
    dt = dtype_of(params)
    e_af = check_excitation("e_af", e_af, dt)
    e_ae = check_excitation("e_ae", e_ae, dt)
    e_af, e_ae = jnp.broadcast_arrays(e_af, e_ae)
    shape = e_af.shape
    uh = u_h_vector(params, u_h)
    rows = _solve_points(params, e_af.reshape(-1), e_ae.reshape(-1), uh, jnp.asarray(M_e, dt), opts)
    return _to_result(rows, e_af, e_ae, shape)


# ---------------------------------------------------------------------------------------
# the map over the co-activation grid (separable scan)
# ---------------------------------------------------------------------------------------
def _muscle_tables(params, levels, grid, u_h, variant, slopes=False):
    """Per-muscle settled moments and intrafusal lengths on (levels × grid): two (M, L, G) arrays.

    The net moment is separable: muscle i only sees its own channel's excitation, so the
    scan of the whole n×n grid needs M·n·G steady states instead of n²·M·G.  The lengths
    warm-start each point's polish.  With ``slopes``, also their exact θ-derivatives (one jvp:
    the implicit-function rule of the muscle solve, :func:`wristjax.solvers.implicit_tangent`):
    four arrays (moment, x_warm, dmoment/dθ [N·m/rad], dx_warm/dθ [1/rad]).
    """
    def one_muscle(mp, uh):
        def at(e, th):
            ss = steady_state(th, e, uh, mp, variant)
            return ss["moment"], ss["x_warm"]

        def at_slope(e, th):
            (mo, xw), (dmo, dxw) = jax.jvp(lambda t: at(e, t), (th,), (jnp.ones_like(th),))
            return mo, xw, dmo, dxw

        f = at_slope if slopes else at
        return jax.vmap(lambda e: jax.vmap(lambda th: f(e, th))(grid))(levels)

    return jax.vmap(one_muscle)(params.muscles, u_h)


def map_rows(params, ef_idx, ee_idx, levels, u_h, M_e, opts):
    """Equilibrium rows for the points (levels[ef_idx], levels[ee_idx]) (flat (N,) index arrays).

    ``opts.map_method`` "tables" (default): per-muscle tables of the settled moment and its exact
    θ-slope over (levels × the scan grid refined ``opts.table_refine`` times), summed per channel
    (the muscles of a channel share its excitation); each point's release root on the cubic
    Hermite interpolant of its table (:func:`release_table_root`: the scan's bracket and flags
    exactly), one exact Newton step with the muscles solved at the table root, and the stiffness
    row at the result (:func:`~wristjax.statics.stiffness.point_stiffness`), every point
    evaluation batched muscle-outer.  A point whose Newton step was not accepted, or whose next
    Newton correction at θ* exceeds 1000 eps rad (a kink of the net moment, e.g. a spindle
    threshold, between the table root and θ*), is redone from there by the reference polish
    (``opts.n_polish`` safeguarded Newton steps in its scan cell, :func:`_polish_rows`), up to
    N // _REDO_DIV + 8 such points (83 of the default 101² map's 10,201); beyond that the rest keep
    the fast result with status FAILED if they would otherwise count as converged (flagged, never
    silently inaccurate).
    "scan": the reference path, the scan's bracket polished by ``opts.n_polish`` Newton steps per
    point (:func:`~wristjax.statics.release.release_solve`).
    """
    if opts.map_method == "scan":
        return _map_rows_scan(params, ef_idx, ee_idx, levels, u_h, M_e, opts)
    cst = lax.stop_gradient
    m = opts.table_refine
    jp = params.joint
    dt = dtype_of(params)
    fine = refine_grid(scan_grid(params, opts.n_scan), m)
    T, W, dT, dW = cst(_muscle_tables(params, levels, fine, u_h, opts.variant, slopes=True))
    base, dbase = jax.jvp(lambda th: -passive_moment(th, 0.0, jp) + gravity_moment(th, jp), (fine,),
                          (jnp.ones_like(fine),))
    ch = np.asarray(params.muscles.channels)
    # per channel: Σ of its muscles' tables, the joint's own moment added to channel 0.  Both go
    # through one dot because XLA CPU drops optimization barriers and fused the joint moment (and
    # its cos and expm1) into every consumer of the (L², G) table below, recomputing it per element:
    # the table roots cost 9x more (measured); a dot's output is materialised.
    L0 = levels.shape[0]
    onehot = jnp.asarray(np.stack([np.append(ch == 0, True), np.append(ch == 1, False)]).astype(np.dtype(dt)))
    Tc, dTc = (jnp.einsum("cm,mlg->clg", onehot, jnp.concatenate([X, jnp.broadcast_to(b, (1, L0) + b.shape)]),
                          precision=lax.Precision.HIGHEST) for X, b in ((T, base), (dT, dbase)))
    rm = jnp.arange(len(ch))
    limits = (jp.theta_min, jp.theta_max)

    def table_row(i, k):
        idx = jnp.where(jnp.asarray(ch == 0), i, k)  # (M,) level index of each muscle
        mf = cst(Tc[0, i] + Tc[1, k] + M_e)
        dmf = cst(dTc[0, i] + dTc[1, k])
        return mf, dmf, idx

    def table_root(mf, dmf):
        return release_table_root(fine, mf, dmf, opts.n_scan, m, limits)

    L, N = levels.shape[0], ef_idx.shape[0]
    if L * L <= 4 * N:
        # every level pair at once from the dense (L, L, G) table (XLA CPU runs the per-point root on
        # gathered table rows ~8x slower than on this broadcast), then each point's pair picked out
        G = fine.shape[0]
        MF = cst((Tc[0][:, None, :] + Tc[1][None, :, :] + M_e).reshape(L * L, G))
        dMF = cst((dTc[0][:, None, :] + dTc[1][None, :, :]).reshape(L * L, G))
        sol = jax.tree.map(lambda v: v[ef_idx * L + ee_idx], jax.vmap(table_root)(MF, dMF))
    else:
        sol = jax.vmap(lambda i, k: table_root(*table_row(i, k)[:2]))(ef_idx, ee_idx)

    def warm(i, k, x, ia, ib):
        idx = jnp.where(jnp.asarray(ch == 0), i, k)
        guess, _ = hermite(x, fine[ia], fine[ib], W[rm, idx, ia], W[rm, idx, ib], dW[rm, idx, ia], dW[rm, idx, ib])
        return levels[idx], guess

    e_a, guess0 = jax.vmap(warm)(ef_idx, ee_idx, sol["x"], sol["ia"], sol["ib"])
    sol = dict(sol, e_a=e_a, guess=guess0)
    e_a, x_h, at_limit, lim = sol["e_a"], sol["x"], sol["at_limit"], sol["lim"]
    # one exact Newton step on the net moment (muscles solved at the table root)
    ss, dss, net, dnet = settled_slope(cst(params), x_h, e_a, cst(u_h), cst(M_e), opts.variant, sol["guess"],
                                       _MAP_WARM_ITERS)
    xn = x_h - net / jnp.where(dnet != 0.0, dnet, -1.0)
    ok = ((dnet < 0.0) & (xn >= sol["lo"]) & (xn <= sol["hi"]) & jnp.isfinite(xn)) | (net == 0.0)
    x1 = jnp.where(at_limit, lim, jnp.where(net != 0.0, xn, x_h))
    guess = cst(ss["x_warm"] + dss["x_warm"] * (x1 - x_h)[:, None])
    f = NET_MOMENT[opts.variant]
    theta = jax.vmap(lambda x, e: implicit_root(f, x, (params, e, u_h, M_e)))(cst(x1), e_a)
    theta = jnp.where(at_limit, cst(lim), theta)
    k = point_stiffness(params, theta, e_a, u_h, M_e, opts.variant, opts.stiffness_method, opts.fd_step, guess,
                        _MAP_WARM_ITERS)
    rows = finish_rows(params, theta, at_limit, sol["flex"], sol["multiple"], k, opts)
    # the points the one Newton step cannot vouch for: redone by the reference path
    k2 = cst(k["net"] / jnp.where(k["k_total"] != 0.0, k["k_total"], 1.0))  # next Newton correction [rad]
    xtol = 1e3 * float(np.finfo(np.dtype(dt)).eps)
    bad = ~at_limit & ~(ok & (jnp.abs(k2) <= xtol))
    K = min(N, N // _REDO_DIV + 8)
    (sel,) = jnp.nonzero(bad, size=K, fill_value=N)
    fix = _polish_rows(params, {n: v[jnp.minimum(sel, N - 1)] for n, v in
                                dict(x=x1, lo=sol["lo"], hi=sol["hi"], e_a=e_a, guess=guess, lim=lim,
                                     at_limit=at_limit, flex=sol["flex"], multiple=sol["multiple"]).items()},
                       u_h, M_e, opts)
    rows = {n: v.at[sel].set(fix[n], mode="drop") for n, v in rows.items()}
    # beyond the buffer: flagged, never silently inaccurate
    done = jnp.zeros((N,), bool).at[sel].set(True, mode="drop")
    unfixed = bad & ~done
    status = jnp.where(unfixed & (rows["status"] == CONVERGED), FAILED, rows["status"]).astype(jnp.int32)
    return dict(rows, status=status, converged=status == CONVERGED)


def _polish_rows(params, pts, u_h, M_e, opts):
    """Rows of a batch of points from a start ``x`` in the release cell [lo, hi]: ``opts.n_polish``
    safeguarded Newton steps (:func:`~wristjax.statics.release.polish_step`, as the reference
    :func:`~wristjax.statics.release.release_solve`), then the stiffness row at θ*; batched."""
    cst = lax.stop_gradient
    cargs = (cst(params), pts["e_a"], cst(u_h), cst(M_e))
    x, lo, hi, guess = pts["x"], pts["lo"], pts["hi"], pts["guess"]
    if opts.n_polish > 0:
        x, lo, hi, guess = lax.fori_loop(0, opts.n_polish, lambda _, st: polish_step(*cargs, opts.variant, *st),
                                         (x, lo, hi, guess))
    f = NET_MOMENT[opts.variant]
    at_limit, lim = pts["at_limit"], pts["lim"]
    theta = jax.vmap(lambda x, e: implicit_root(f, x, (params, e, u_h, M_e)))(cst(jnp.where(at_limit, lim, x)),
                                                                              pts["e_a"])
    theta = jnp.where(at_limit, cst(lim), theta)
    k = point_stiffness(params, theta, pts["e_a"], u_h, M_e, opts.variant, opts.stiffness_method, opts.fd_step,
                        cst(guess))
    return finish_rows(params, theta, at_limit, pts["flex"], pts["multiple"], k, opts)


def _map_rows_scan(params, ef_idx, ee_idx, levels, u_h, M_e, opts):
    """The reference map path: scan tables, then :func:`equilibrium_row` per point."""
    grid = scan_grid(params, opts.n_scan)
    jp = params.joint
    T, T_lif = lax.stop_gradient(_muscle_tables(params, levels, grid, u_h, opts.variant))  # (M, L, G) each
    ch = np.asarray(params.muscles.channels)
    base = -passive_moment(grid, 0.0, jp) + gravity_moment(grid, jp) + M_e

    def one(i, k):
        idx = jnp.where(jnp.asarray(ch == 0), i, k)  # (M,) level index of each muscle
        mg = jnp.sum(T[jnp.arange(len(ch)), idx, :], 0) + base
        e_a = levels[idx]
        return equilibrium_row(params, e_a, u_h, M_e, grid, lax.stop_gradient(mg), opts,
                               lif_grid=T_lif[jnp.arange(len(ch)), idx, :])

    return jax.vmap(one)(ef_idx, ee_idx)


@partial(jax.jit, static_argnums=(1, 4))
def _equilibrium_map(params, n, u_h, M_e, opts):
    dt = dtype_of(params)
    levels = jnp.linspace(0.0, 1.0, n, dtype=dt)
    I, K = jnp.meshgrid(jnp.arange(n), jnp.arange(n), indexing="ij")
    rows = map_rows(params, I.reshape(-1), K.reshape(-1), levels, u_h, M_e, opts)
    return _to_result(rows, levels[I], levels[K], (n, n))


def equilibrium_map(params, n: int = 101, *, u_h=None, M_e=0.0, variant: str = "full",
                    stiffness_method: str = "implicit", fd_step: float = 1e-4, n_scan: int = 24,
                    n_polish: int = 3, tol: float | None = None, method: str = "tables",
                    table_refine: int = 2) -> Equilibrium:
    """Equilibria and stiffnesses on the n×n co-activation grid e_af, e_ae ∈ [0, 1] (paper Figs. 6-7).

    Same answers as :func:`solve_equilibrium` on the grid points (``e_af`` along axis 0,
    ``e_ae`` along axis 1, both ``linspace(0, 1, n)``), in one compiled call.  The static problem
    is separable (each muscle sees θ and its own channel only), so with ``method="tables"`` the
    map tabulates every muscle's settled moment and its exact θ-slope over (n levels × the scan
    grid refined ``table_refine`` times): M·n·(48 table_refine + 1) steady states in all; each
    point's release root is read off the cubic Hermite interpolant of its table (the scan's
    bracket, so the same root and status as the scan) and polished by one exact Newton step,
    then its stiffness row is evaluated exactly at θ* (:func:`map_rows`).  ``method="scan"``
    is the reference path (the scan's bracket, ``n_polish`` Newton steps per point).

    Args:
        params: unbatched :class:`~wristjax.params.Params` (vmap for parameter batches).
        n: grid points per axis (static, >= 2; default 101).
        method: "tables" (default) or "scan" (see above); table_refine: sub-cells per scan cell.
        Other arguments as in :func:`solve_equilibrium`.

    Returns:
        :class:`Equilibrium` with ``(n, n)`` fields (per-muscle fields ``(n, n, M)``).
    """
    check_params(params)
    n = check_grid_size(n, "grid points per axis")
    opts = static_options(variant, stiffness_method, fd_step, n_scan, n_polish, tol, method, table_refine)
    dt = dtype_of(params)
    return _equilibrium_map(params, int(n), u_h_vector(params, u_h), jnp.asarray(M_e, dt), opts)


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
                            n_polish: int = 3, tol: float | None = None, method: str = "tables",
                    table_refine: int = 2) -> Equilibrium:
    """:func:`equilibrium_map` with the n² grid points split over the devices of ``mesh``.

    The points are padded to a multiple of the device count and processed by
    :func:`jax.shard_map` (one shard per device, parameters replicated); the numbers are
    those of the single-device call.  On several hosts, call ``jax.distributed.initialize()``
    in every process first and pass ``device_mesh()`` (the global device list).
    """
    check_params(params)
    n = check_grid_size(n, "grid points per axis")
    opts = static_options(variant, stiffness_method, fd_step, n_scan, n_polish, tol, method, table_refine)
    mesh = device_mesh() if mesh is None else mesh
    dt = dtype_of(params)
    return _sharded_map(params, int(n), u_h_vector(params, u_h), jnp.asarray(M_e, dt), opts, mesh)


@partial(jax.jit, static_argnums=(1, 4, 5))
def _sharded_map(params, n, u_h, M_e, opts, mesh):
    dt = dtype_of(params)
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
        return map_rows(params, i, k, levels, u_h, M_e, opts)

    f = jax.shard_map(local, mesh=mesh, in_specs=(P(axis), P(axis), P(), P(), P(), P()), out_specs=P(axis))
    rows = f(I, K, params, levels, u_h, M_e)
    rows = {k: v[:N] for k, v in rows.items()}
    return _to_result(rows, levels[I[:N]], levels[K[:N]], (n, n))
