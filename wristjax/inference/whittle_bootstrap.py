"""Parametric bootstrap of a Whittle fit (``wristjax.fit_whittle(..., covariance="bootstrap")``).

The sandwich, Fisher and Laplace errors describe the likelihood's local curvature.  On short segments
around a narrow peak the Whittle estimator need not be Gaussian yet: along the ridge where a stiffer,
stronger wrist and a weaker drive trade off, its spread could be wider than the curvature says.  The
parametric bootstrap measures that spread directly (measured in the simplified-model coverage study,
``benchmarks/results/whittle_coverage_bootstrap.md``: it covers like the sandwich, 80-100 % on 20 seeds, so
the sandwich is not too narrow there; the sandwich's own 60-seed coverage is 90-98 %):

1. at the estimate x̂, each segment's autocovariance c(τ) (the fitted model's, linear or simulated) and
   the fitted gyroscope noise σ_g give its exact Gaussian law: Toeplitz covariance Γ = toeplitz(c[:N]) + σ_g² I;
2. ``n_boot`` replicate recordings: per segment x = chol(Γ) ε, ε ~ N(0, I) (numpy generator seeded by
   ``seed``), and their periodograms at the fit's bins;
3. each replicate is refitted by the same Levenberg-Marquardt from x̂ (the compiled problem is shared);
4. the covariance is the replicates' sample covariance (natural SI units); a refit that did not converge is
   counted, and the covariance uses the converged ones.

Cost: ``n_boot`` refits (each a few LM steps from x̂).  It inherits the model's assumptions: it measures
the estimator's spread *under the fitted model*, not a misspecification.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import lm
from .whittle import periodogram

__all__ = ["parametric_bootstrap", "segment_laws"]


def segment_laws(prob, x):
    """Per segment (n, bins, Cholesky factor (n, n)) of its Gaussian law at natural x (module docstring).
    Factors are shared by segments of one condition and length."""
    c, noise = prob.autocov(np.asarray(x))
    c, s2 = np.asarray(c, float), float(noise) ** 2
    cache, out = {}, []
    for i, (n, ci) in enumerate(zip(prob.seg_n, prob.seg_condition, strict=True)):
        m = prob.seg_index == i
        bins = np.rint(prob.freq[m] * n / prob.fs).astype(int)
        if (ci, n) not in cache:
            lag = np.arange(n)
            G = c[ci][np.abs(lag[:, None] - lag[None, :])] + s2 * np.eye(n)
            try:
                Lc = np.linalg.cholesky(G)
            except np.linalg.LinAlgError:  # a simulated c need not be exactly positive definite
                w, V = np.linalg.eigh(G)
                Lc = V * np.sqrt(np.clip(w, 0.0, None))[None, :]
            cache[(ci, n)] = Lc
        out.append((n, bins, cache[(ci, n)]))
    return out


def parametric_bootstrap(prob, z_hat, opts, *, n_boot: int = 100, seed: int = 0, n_steps: int = 60) -> dict:
    """The parametric bootstrap of the fit at unconstrained z_hat (P,) (module docstring).

    Args:
        prob: the fit's :class:`~wristjax.inference.whittle_fit.WhittleProblem`; z_hat: its best point;
        opts: the fit's :class:`~wristjax.inference.lm.LMOptions`; n_boot: replicates; seed: numpy seed;
        n_steps: LM step limit per refit.

    Returns:
        dict: ``cov`` (P, P) and ``se`` (P,) in natural units (NaN if fewer than 10 refits converged),
        ``estimates`` (n_boot, P) natural (NaN rows for refits that did not converge), ``n_boot``,
        ``n_converged``, ``seed``.
    """
    from .whittle_fit import lm_solve  # the fit's own loop (imported here: whittle_fit imports this module)

    x_hat, _ = prob.natural(z_hat)
    laws = segment_laws(prob, x_hat)
    rng = np.random.default_rng(seed)
    P = len(prob.spec)
    est = np.full((n_boot, P), np.nan)
    for b in range(n_boot):
        I_b = []
        for n, bins, Lc in laws:
            xs = Lc @ rng.standard_normal(n)
            I_b.append(periodogram(xs, prob.fs)[1][bins])
        pb = dataclasses.replace(prob, I=np.concatenate(I_b))
        state, _, _ = lm_solve(pb, z_hat, opts, n_steps)
        if int(state.code) in (lm.CONVERGED, lm.CONVERGED_FTOL, lm.STALLED) and np.isfinite(float(state.best_f)):
            est[b] = prob.natural(np.asarray(state.best_z))[0]
    ok = np.all(np.isfinite(est), axis=1)
    if ok.sum() >= 10:
        cov = np.cov(est[ok].T).reshape(P, P)
        se = np.sqrt(np.diag(cov))
    else:
        cov, se = np.full((P, P), np.nan), np.full(P, np.nan)
    return dict(cov=cov, se=se, estimates=est, n_boot=int(n_boot), n_converged=int(ok.sum()), seed=int(seed))
