"""Levenberg–Marquardt as a pure ``(init, update)`` pair (optax style), batched with ``vmap``.

Each :func:`lm_update` evaluates the residuals and Jacobian at the trial point, accepts it when
the loss does not increase (the damping λ shrinks ×1/3) or rejects it (λ grows ×4; a NaN/inf
trial is a rejection), and proposes the next trial point from the damped least-squares problem

    min_δ ‖J δ + r‖² + λ ‖D δ‖²,   D = diag(column norms of J)   (Marquardt scaling),

solved by a QR factorisation of the stacked matrix [J; √λ D] (never the normal equations, which
square the condition number exactly where the parameters are poorly identified).  The step is
bounded: its largest change of a capped coordinate (log / logit units, phases) is at most
``max_step``.  Stopping (integer result codes, usable under ``vmap``):

* :data:`CONVERGED` - at an accepted point the undamped Gauss–Newton step still to go is shorter
  than ``se_tol`` standard errors (Mahalanobis length under σ̂² (JᵀJ)⁻¹; invariant to the
  parameterisation);
* :data:`CONVERGED_FTOL` - the last improvement of the best loss was below ``ftol`` (relative)
  and the remaining Gauss–Newton step is under one standard error;
* :data:`STALLED` - no downhill step (λ > ``lam_max``): at a minimum;
* :data:`NONFINITE` - the loss is NaN/inf before any finite point was found.

The best point seen so far (``best_z``, ``best_f``) is always kept.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.linalg import solve_triangular

__all__ = ["RUNNING", "CONVERGED", "CONVERGED_FTOL", "STALLED", "NONFINITE", "RESULT_NAMES", "LMOptions", "LMState",
           "damped_step", "lm_init", "lm_update"]

RUNNING, CONVERGED, CONVERGED_FTOL, STALLED, NONFINITE = 0, 1, 2, 3, 4
RESULT_NAMES = {RUNNING: "running", CONVERGED: "converged", CONVERGED_FTOL: "converged (ftol)",
                STALLED: "stalled", NONFINITE: "non-finite"}


@dataclass(frozen=True)
class LMOptions:
    """Static options of the solver (hashable).

    Attributes:
        n_data: number of data points N (loss = Σ r² / N; σ̂² = Σ r² / max(N - P, 1)).
        max_step: bound on a step's largest change of a capped coordinate.
        capped: per coordinate, whether ``max_step`` applies (tuple of bools, length P).
        se_tol, ftol: stopping tolerances (module docstring).
        lam0: initial damping; lam_min, lam_max: its floor and the stall threshold.
    """

    n_data: int
    max_step: float = 0.5
    capped: tuple = ()
    se_tol: float = 0.01
    ftol: float = 1e-10
    lam0: float = 1e-3
    lam_min: float = 1e-12
    lam_max: float = 1e12


class LMState(NamedTuple):
    """Solver state (one problem; batch with ``vmap``).  Shapes: P parameters, K residuals.

    Fields: ``z`` (P,) accepted point, ``r`` (K,) and ``J`` (K, P) there, ``f`` its loss,
    ``lam`` damping, ``z_try`` (P,) next trial point, ``best_z`` (P,) / ``best_f`` best trial
    point and loss seen, ``improvement`` last relative improvement of ``best_f``, ``decrement``
    Gauss–Newton step still to go [standard errors], ``code`` int32 result code.
    """

    z: Any
    r: Any
    J: Any
    f: Any
    lam: Any
    z_try: Any
    best_z: Any
    best_f: Any
    improvement: Any
    decrement: Any
    code: Any


def damped_step(J, r, lam, D):
    """argmin_δ ‖J δ + r‖² + λ ‖D δ‖² by QR of [J; √λ diag(D)] (J (K, P), r (K,), D (P,)) -> δ (P,)."""
    P = J.shape[1]
    A = jnp.concatenate([J, jnp.sqrt(lam) * jnp.diag(D)], axis=0)
    b = jnp.concatenate([r, jnp.zeros((P,), r.dtype)])
    Q, R = jnp.linalg.qr(A, mode="reduced")
    diag = jnp.diagonal(R)
    R = R + jnp.diag(jnp.where(diag == 0.0, jnp.finfo(R.dtype).tiny, 0.0))  # an exactly singular R stays solvable
    return -solve_triangular(R, Q.T @ b, lower=False)


def lm_init(z0, n_residuals: int, opts: LMOptions) -> LMState:
    """Initial state at ``z0`` (P,): nothing accepted yet (f = inf), the first trial is ``z0`` itself."""
    z0 = jnp.asarray(z0)
    P = z0.shape[0]
    inf = jnp.full((), jnp.inf, z0.dtype)
    return LMState(z=z0, r=jnp.zeros((n_residuals,), z0.dtype), J=jnp.zeros((n_residuals, P), z0.dtype), f=inf,
                   lam=jnp.full((), opts.lam0, z0.dtype), z_try=z0, best_z=z0, best_f=inf, improvement=inf,
                   decrement=jnp.full((), jnp.nan, z0.dtype), code=jnp.zeros((), jnp.int32))


def lm_update(res_jac: Callable, state: LMState, opts: LMOptions):
    """One Levenberg–Marquardt iteration (pure; jit and vmap it).  A finished state stays unchanged.

    Args:
        res_jac: ``z -> (r (K,), J (K, P))``.
        state: :class:`LMState`; opts: :class:`LMOptions`.

    Returns:
        (new state, info dict: ``f`` trial loss (NaN if non-finite), ``z`` the trial point,
        ``accepted``, ``finite``).
    """
    active = state.code == RUNNING
    z_try = state.z_try
    r, J = res_jac(z_try)
    f = jnp.sum(r**2) / opts.n_data
    ok = jnp.isfinite(f) & jnp.all(jnp.isfinite(J))
    acc = active & ok & (f <= state.f)
    pick = lambda a, b: jax.tree.map(lambda u, v: jnp.where(acc, u, v), a, b)  # noqa: E731
    z, r_c, J_c, f_c = pick((z_try, r, J, f), (state.z, state.r, state.J, state.f))
    lam = jnp.where(acc, jnp.maximum(state.lam / 3.0, opts.lam_min), state.lam * 4.0)
    P = z.shape[0]
    colsq = jnp.sum(J_c**2, axis=0)
    D = jnp.sqrt(colsq + 1e-12 * jnp.max(colsq) + 1e-300)
    delta = damped_step(J_c, r_c, lam, D)
    # Gauss-Newton decrement at the current point: the undamped step still to go, in standard
    # errors (Mahalanobis norm under cov = s2 (J^T J)^-1): ‖J d_gn‖ / s
    d_gn = damped_step(J_c, r_c, 1e-10, D)
    s2 = jnp.sum(r_c**2) / max(opts.n_data - P, 1)
    dec = jnp.sqrt(jnp.maximum(-(r_c @ (J_c @ d_gn)), 0.0) / jnp.maximum(s2, 1e-300))
    # step bound in the capped coordinates (log / logit units, phase in rad): a Gauss-Newton step far
    # from the optimum can otherwise send a weakly sensitive log-parameter towards 0 (z -> -inf)
    cap = jnp.asarray(opts.capped, delta.dtype) if opts.capped else jnp.ones((P,), delta.dtype)
    big = jnp.max(jnp.abs(delta) * cap)
    delta = delta * jnp.minimum(1.0, opts.max_step / jnp.maximum(big, 1e-300))
    # best point seen (trial points, accepted or not)
    better = active & ok & (f < state.best_f)
    improv = (state.best_f - f) / jnp.maximum(jnp.abs(f), 1e-300)
    improvement = jnp.where(better & jnp.isfinite(improv), improv, state.improvement)
    best_f = jnp.where(better, f, state.best_f)
    best_z = jnp.where(better, z_try, state.best_z)
    code = jnp.where(~ok & ~jnp.isfinite(best_f), NONFINITE,
                     jnp.where(acc & (dec < opts.se_tol), CONVERGED,
                               jnp.where(acc & (improvement < opts.ftol) & (dec < 1.0), CONVERGED_FTOL,
                                         jnp.where(lam > opts.lam_max, STALLED, RUNNING))))
    new = LMState(z=z, r=r_c, J=J_c, f=f_c, lam=lam, z_try=z + delta, best_z=best_z, best_f=best_f,
                  improvement=improvement, decrement=dec, code=code.astype(jnp.int32))
    new = jax.tree.map(lambda u, v: jnp.where(active, u, v), new, state)
    info = dict(f=jnp.where(ok, f, jnp.nan), z=z_try, accepted=acc, finite=ok)
    return new, info
