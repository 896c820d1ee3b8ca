"""Global sensitivity: Sobol indices with Saltelli's sampling scheme, bootstrap intervals.

Variance-based Sobol indices over the parameter ranges of :data:`GLOBAL_RANGES` (from the
dossier), with Saltelli's sampling scheme (matrices A, B and the N·k "radial" matrices A_B^(i)),
the first-order estimator of Saltelli et al. (2010, Comput. Phys. Commun. 181:259, Table 2 (b))
and the total-order estimator of Jansen (1999, Comput. Phys. Commun. 117:35; Saltelli 2010
Table 2 (f)), and percentile bootstrap confidence intervals (Archer, Saltelli & Sobol 1997).
The N (k + 2) model evaluations run as one ``vmap``; A and B come from a scrambled Sobol' sequence
(:mod:`wristjax.sensitivity.qmc`), plain Monte Carlo on request.  We wrote these few lines instead of using
SALib so that the model evaluations stay one compiled JAX call and the package gains no dependency.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..model import MUSCLE_VARIANTS, check_variant
from ..params import MUSCLE_FIELDS, Params
from ..statics.release import CONVERGED
from .qmc import MAX_DIM, sobol_points
from .static import c0_values, static_quantities, zero_torque_points

__all__ = ["GLOBAL_RANGES", "STATIC_GLOBAL_NAMES", "saltelli_sample", "sobol_estimates", "SobolResult",
           "sobol_indices", "params_from_unit", "global_sensitivity"]


# name, low, high, kind ("value": the field of every muscle is set to the value;
# "scale": the nominal field is multiplied by the factor), unit, source.
GLOBAL_RANGES: tuple = (
    ("l_sh", 0.35, 0.67, "value", "-", "dossier §5.1 range"),
    ("l_oo", 0.95, 1.05, "value", "-", "dossier §5.1 range"),
    ("l_shft", 0.0, 0.3, "value", "-", "dossier §5.1 range"),
    ("v_sh", 0.1, 0.5, "value", "-", "dossier §5.2 range"),
    ("v_shl", 0.1, 0.35, "value", "-", "dossier §5.2 range"),
    ("v_ml", 1.2, 1.8, "value", "-", "dossier §5.2 range"),
    ("v_vm", 5.0, 15.0, "value", "l0/s", "dossier §5.2 range"),
    ("v_rat", 0.4, 1.0, "value", "-", "dossier §5.2 range"),
    ("pe_sh", 4.0, 10.0, "value", "-", "dossier §5.3 range"),
    ("pe_xm", 0.5, 0.7, "value", "-", "dossier §5.3 range"),
    ("se_sh", 2.0, 4.0, "value", "-", "dossier §5.4 range"),
    ("eps0_se", 0.02, 0.05, "value", "-", "dossier §3.2 / §5.4 range"),
    ("T_en", 0.02, 0.05, "value", "s", "dossier §7 range"),
    ("T_act", 0.005, 0.020, "value", "s", "dossier §7 range"),
    ("T_deact", 0.030, 0.060, "value", "s", "dossier §7 range"),
    ("eps0_if", 0.05, 0.15, "value", "-", "dossier §9 (IF sensory-region strain 0.05-0.15)"),
    ("v_vm_if", 3.0, 5.0, "value", "l_if0/s", "dossier §9 (0.3-0.5 x v_vm)"),
    ("k_rfs", 9.0, 36.0, "value", "1/strain", "ASSUMED: x0.5-2 around MODEL.md §8 (Winters criterion)"),
    ("k_rfd", 0.45, 1.8, "value", "s", "ASSUMED: x0.5-2 around MODEL.md §8"),
    ("J", 0.0015, 0.0045, "value", "kg m^2", "dossier §1.1 range"),
    ("k_p", 0.2, 0.5, "value", "N m/rad", "dossier §1.3 (non-muscular tissue)"),
    ("b_p", 0.01, 0.03, "value", "N m s/rad", "dossier §1.3"),
    ("F0", 0.7, 1.3, "scale", "x nominal", "ASSUMED: ±30 % ~ SD of max moments, Delp 1996 (dossier §10)"),
    ("l_ts", 0.98, 1.02, "scale", "x nominal", "ASSUMED: ±2 % subject scaling of the MoBL tendon lengths"),
)
_GR = {r[0]: r for r in GLOBAL_RANGES}
# the parameters that can change a static (v = 0) quantity such as θ*, k_c on C0
STATIC_GLOBAL_NAMES = ("l_sh", "l_oo", "l_shft", "pe_sh", "pe_xm", "se_sh", "eps0_se", "eps0_if", "k_rfs", "k_p",
                       "F0", "l_ts")


def saltelli_sample(key, n: int, k: int, dtype=None, *, method: str = "sobol"):
    """Saltelli's sampling matrices on the unit cube.

    Args:
        key: ``jax.random`` key (seeds the scramble, or the random numbers); n: base sample size N
            (a power of two for "sobol"); k: number of parameters (at most 32 for "sobol").
        method: "sobol" (default): A and B are the two halves of a scrambled 2k-dimensional Sobol'
            sequence (:mod:`wristjax.sensitivity.qmc`; Saltelli et al. 2010 §3); "random": plain
            Monte Carlo from ``jax.random``.

    Returns:
        (N (k + 2), k) array: rows [A; B; A_B^(1); ...; A_B^(k)], where A_B^(i) is A
        with column i taken from B (Saltelli 2002, Comput. Phys. Commun. 145:280).
    """
    if n < 2 or k < 1:
        raise ValueError(f"need n >= 2 and k >= 1, got n={n}, k={k}")
    dtype = dtype or jnp.result_type(float)
    if method == "sobol":
        if 2 * k > MAX_DIM:
            raise ValueError(f"k must be at most {MAX_DIM // 2} for method 'sobol', got {k}")
        X = sobol_points(int(n), 2 * k, seed=int(jax.random.randint(key, (), 0, 2**31 - 1)))
        A, B = jnp.asarray(X[:, :k], dtype), jnp.asarray(X[:, k:], dtype)
    elif method == "random":
        ka, kb = jax.random.split(key)
        A = jax.random.uniform(ka, (n, k), dtype)
        B = jax.random.uniform(kb, (n, k), dtype)
    else:
        raise ValueError(f"method must be 'sobol' or 'random', got {method!r}")
    eye = jnp.eye(k, dtype=bool)
    AB = jnp.where(eye[:, None, :], B[None], A[None])  # (k, N, k)
    return jnp.concatenate([A, B, AB.reshape(k * n, k)], 0)


def sobol_estimates(fA, fB, fAB):
    """First- and total-order Sobol indices from Saltelli-scheme outputs.

    Args:
        fA, fB: (N,) outputs on A and B; fAB: (k, N) outputs on A_B^(i).

    Returns:
        (S1 (k,), ST (k,)): S1_i = mean(f_B (f_AB^(i) - f_A)) / V (Saltelli 2010),
        ST_i = mean((f_A - f_AB^(i))²) / (2 V) (Jansen 1999), V = var([f_A; f_B]), with every
        output centred on the mean of [f_A; f_B] first.
    """
    # centre the outputs first (as SALib does): it leaves both estimators' expectations unchanged
    # (E[f_AB - f_A] = 0) but removes the mean's contribution to the variance of the S1 estimator,
    # which dominated it for outputs like k_c whose mean is large against their spread
    mu = jnp.mean(jnp.concatenate([fA, fB]))
    fA, fB, fAB = fA - mu, fB - mu, fAB - mu
    V = jnp.var(jnp.concatenate([fA, fB]))
    Vs = jnp.where(V > 0, V, 1.0)
    S1 = jnp.mean(fB[None] * (fAB - fA[None]), axis=1) / Vs
    ST = 0.5 * jnp.mean((fA[None] - fAB) ** 2, axis=1) / Vs
    return S1, ST


@dataclass(frozen=True)
class SobolResult:
    """Sobol indices (numpy).  ``S1``, ``ST``: (Q, k); ``S1_ci``, ``ST_ci``: (Q, k, 2)
    95 % percentile-bootstrap intervals; ``names`` (k,), ``outputs`` (Q,) labels,
    ``n_base`` N, ``n_eval`` model evaluations, ``n_dropped`` (Q,) base rows each output lost to
    its own non-finite values, ``mean``/``var`` (Q,) of the output."""

    names: tuple
    outputs: tuple
    S1: np.ndarray
    ST: np.ndarray
    S1_ci: np.ndarray
    ST_ci: np.ndarray
    n_base: int
    n_eval: int
    n_dropped: np.ndarray
    mean: np.ndarray
    var: np.ndarray

    def ranking(self, output: int | str = 0, by: str = "ST"):
        """Rows (name, S1, S1 CI, ST, ST CI) sorted by ``by`` ("ST" or "S1"), descending."""
        q = self.outputs.index(output) if isinstance(output, str) else output
        key = self.ST[q] if by == "ST" else self.S1[q]
        return [dict(parameter=self.names[i], S1=float(self.S1[q, i]), S1_ci=tuple(self.S1_ci[q, i]),
                     ST=float(self.ST[q, i]), ST_ci=tuple(self.ST_ci[q, i])) for i in np.argsort(-key)]


@jax.jit
def _sobol_boot(fA, fB, fAB, idx):
    """Estimates on each bootstrap resample ``idx`` (B, N') of the base rows of one output."""
    return jax.vmap(lambda i: sobol_estimates(fA[i], fB[i], fAB[:, i]))(idx)


def sobol_indices(Y, n: int, k: int, *, key=None, n_boot: int = 200, names=None, outputs=None) -> SobolResult:
    """Sobol indices and bootstrap CIs from outputs on a :func:`saltelli_sample` design.

    Args:
        Y: (N (k + 2),) or (N (k + 2), Q) model outputs in the order of :func:`saltelli_sample`.
        n, k: base sample size and number of parameters.
        key: ``jax.random`` key for the bootstrap (default PRNGKey(1)).
        n_boot: bootstrap resamples of the N base rows.
        names, outputs: labels.

    Returns:
        :class:`SobolResult`.  Each output is estimated from its own base rows: a base row is
        dropped for output q only when one of q's values on that row (in A, B or any A_B^(i)) is
        non-finite, so a failure of one output (e.g. θ* at a limit) does not cost the others their
        rows; ``n_dropped`` (Q,) counts the rows each output lost.  The bootstrap resamples base
        rows as if independent; on the Sobol' design (whose points are negatively correlated) its
        intervals are therefore conservative.

    Raises:
        ValueError: a wrong number of rows, or an output with fewer than two finite base rows.
    """
    Y = np.asarray(Y, dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None]
    if Y.shape[0] != n * (k + 2):
        raise ValueError(f"Y must have N (k + 2) = {n * (k + 2)} rows, got {Y.shape[0]}")
    Q = Y.shape[1]
    outputs = tuple(outputs or [f"y{i}" for i in range(Q)])
    fA, fB = Y[:n], Y[n:2 * n]
    fAB = Y[2 * n:].reshape(k, n, Q)
    good = np.isfinite(fA) & np.isfinite(fB) & np.all(np.isfinite(fAB), 0)  # (N, Q)
    key = jax.random.PRNGKey(1) if key is None else key
    S1, ST, S1_ci, ST_ci, mean, var = (np.full((Q, k), np.nan), np.full((Q, k), np.nan),
                                       np.full((Q, k, 2), np.nan), np.full((Q, k, 2), np.nan),
                                       np.full(Q, np.nan), np.full(Q, np.nan))
    for q in range(Q):
        g = good[:, q]
        ng = int(g.sum())
        if ng < 2:
            raise ValueError(f"sobol_indices: output {outputs[q]!r} has fewer than two base rows with finite values")
        a, b, ab = jnp.asarray(fA[g, q]), jnp.asarray(fB[g, q]), jnp.asarray(fAB[:, g, q])
        s1, st = sobol_estimates(a, b, ab)
        idx = jax.random.randint(jax.random.fold_in(key, q), (n_boot, ng), 0, ng)
        bs1, bst = _sobol_boot(a, b, ab, idx)  # (n_boot, k)
        S1[q], ST[q] = np.asarray(s1), np.asarray(st)
        S1_ci[q] = np.percentile(np.asarray(bs1), [2.5, 97.5], axis=0).T
        ST_ci[q] = np.percentile(np.asarray(bst), [2.5, 97.5], axis=0).T
        allq = np.concatenate([fA[g, q], fB[g, q]])
        mean[q], var[q] = allq.mean(), allq.var()
    return SobolResult(tuple(names or [f"x{i}" for i in range(k)]), outputs, S1, ST, S1_ci, ST_ci, n, n * (k + 2),
                       n - good.sum(0), mean, var)


def params_from_unit(params: Params, names: Sequence[str], x):
    """Parameters with the :data:`GLOBAL_RANGES` entries ``names`` set from unit-cube ``x`` (k,).

    ``value`` entries set the field (all muscles) to lo + x (hi - lo); ``scale`` entries
    multiply the nominal field by lo + x (hi - lo).
    """
    ch = {}
    for i, n in enumerate(names):
        _, lo, hi, kind, _, _ = _GR[n]
        v = lo + x[i] * (hi - lo)
        ref = getattr(params.muscles, n) if n in MUSCLE_FIELDS else getattr(params.joint, n)
        ch[n] = ref * v if kind == "scale" else jnp.broadcast_to(v, jnp.shape(ref))
    return params.replace(**ch)


@partial(jax.jit, static_argnames=("names", "variant"))
def _global_eval(params, X, e_af, names, variant):
    uh = jnp.zeros((params.n_muscles,), X.dtype)

    def one(x):
        p = params_from_unit(params, names, x)
        vals, ok = jax.vmap(lambda e: c0_values(p, e, uh, variant))(e_af)
        kc = jnp.where(ok, vals[:, 1], jnp.nan)
        th, st = static_quantities(p, jnp.stack([e_af[0], e_af[0]]), uh, 0.0, variant)
        return jnp.concatenate([kc, jnp.mean(kc)[None], jnp.where(st == CONVERGED, th[0], jnp.nan)[None]])

    return jax.vmap(one)(X)


def global_sensitivity(params: Params, *, names: Sequence[str] = STATIC_GLOBAL_NAMES, u_c0=(0.25, 0.5, 0.75),
                       n_base: int = 256, n_boot: int = 200, seed: int = 0, variant: str = "full") -> SobolResult:
    """Sobol indices of k_c along the zero-torque curve over the dossier ranges.

    Outputs: k_c [N·m/rad] at the C0 points of the nominal curve at arc lengths
    ``u_c0`` (held at their e_af; e_ae re-solved for each sample), their mean, and the
    equilibrium angle θ* [rad] at the symmetric co-activation (e_af, e_af) of the
    first point.  All N (k + 2) samples are evaluated in one vmapped, jitted call.

    Args:
        params: nominal :class:`Params` (fields not in ``names`` stay nominal).
        names: entries of :data:`GLOBAL_RANGES` to vary (default: the parameters that
            can affect static quantities).
        u_c0: arc lengths of the C0 points; n_base: N; n_boot: bootstrap resamples;
        seed: random seed; variant: "full" (default) or "simplified".

    Returns:
        :class:`SobolResult` with outputs ``k_c(u=...)``..., ``k_c mean``, ``theta*``.
    """
    names = tuple(names)
    for n in names:
        if n not in _GR:
            raise ValueError(f"names: {n!r} has no range in GLOBAL_RANGES")
    pts = zero_torque_points(params, u_c0, variant=check_variant(variant, MUSCLE_VARIANTS))
    k = len(names)
    dtype = jnp.result_type(params.joint.J)
    X = saltelli_sample(jax.random.PRNGKey(seed), int(n_base), k, dtype)
    Y = _global_eval(params, X, jnp.asarray(pts[:, 0], dtype), names, variant)
    outs = [f"k_c(u_c0={u:g})" for u in np.atleast_1d(u_c0)] + ["k_c mean", "theta*"]
    return sobol_indices(np.asarray(Y), int(n_base), k, key=jax.random.PRNGKey(seed + 1), n_boot=n_boot,
                         names=names, outputs=outs)
