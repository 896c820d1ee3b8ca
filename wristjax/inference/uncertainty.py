"""Uncertainty of a least-squares fit: Gauss–Newton covariance and identifiability.

At the best point, J = ∂r/∂x (x the free parameters in their natural units), σ̂² = Σr²/(N − P),
cov = σ̂² (JᵀJ)⁻¹ (through the SVD of the column-normalised Jacobian), standard errors
√diag(cov) and the correlation matrix.  Singular values below ``rcond`` times the largest
name combinations the data cannot identify.

:func:`zero_sensitivity` is the one check, used by :func:`wristjax.fit` (Jacobian columns) and by
:func:`wristjax.fit_whittle` (gradient and Hessian columns), that a loss depends on each free parameter:
a parameter whose sensitivity in relative units (per unit of its unconstrained coordinate: per e-fold of
a log-transformed value) is below ``ZERO_RTOL`` times the largest is reported as having no effect, its
standard error is inf (never a finite number from rounding noise), and an
:class:`IdentifiabilityWarning` is issued by the caller.
"""

from __future__ import annotations

import numpy as np

__all__ = ["IdentifiabilityWarning", "uncertainty", "zero_sensitivity", "hessian_uncertainty", "ZERO_RTOL"]

#: relative sensitivity below which a free parameter counts as having no effect on the loss
ZERO_RTOL = 1e-9


class IdentifiabilityWarning(UserWarning):
    """The data cannot identify some combination of the free parameters."""


def zero_sensitivity(rel_sens, names, rtol: float = ZERO_RTOL):
    """Which free parameters the loss does not depend on.

    Args:
        rel_sens: (P,) size of each parameter's sensitivity in its unconstrained coordinate (e.g. the
            norm of a Jacobian column ∂r/∂z_i, or |∂ℓ/∂z_i| + ‖∂²ℓ/∂z ∂z_i‖); names: (P,).
        rtol: relative threshold (against the largest).

    Returns:
        (mask (P,) bool, messages list of str).
    """
    s = np.abs(np.asarray(rel_sens, float))
    top = np.max(s) if s.size and np.isfinite(s).all() else 0.0
    mask = ~(s > rtol * top) if top > 0 else np.ones(s.shape, bool)
    msgs = [f"{names[i]} has no effect on the loss (relative sensitivity {s[i] / top if top > 0 else 0.0:.2g} of "
            f"the largest, below {rtol:g}): the data say nothing about it; its standard error is inf"
            for i in np.flatnonzero(mask)]
    return mask, msgs


def uncertainty(r, J_z, dxdz, x, names, n_data, rcond):
    """Gauss–Newton covariance in natural units and the identifiability analysis."""
    r = np.asarray(r)
    J = np.asarray(J_z) / np.asarray(dxdz)[None, :]  # dr/dx
    P = J.shape[1]
    rss = float(np.sum(r**2))
    sigma2 = rss / max(n_data - P, 1)
    colnorm = np.linalg.norm(J, axis=0)
    bad_col, zero_msgs = zero_sensitivity(np.linalg.norm(np.asarray(J_z), axis=0), names)
    bad_col = bad_col | (colnorm == 0)
    J = np.where(bad_col[None, :], 0.0, J)
    colnorm = np.where(bad_col, 0.0, colnorm)
    Js = J / np.where(bad_col, 1.0, colnorm)[None, :]
    U, S, Vt = np.linalg.svd(Js, full_matrices=False)
    smax = S[0] if S.size and S[0] > 0 else 1.0
    rel = S / smax
    weak = [k for k in range(P) if rel[k] < rcond]
    # covariance via the SVD of the scaled Jacobian: cov_s = σ² V S^-2 Vᵀ, then unscale
    with np.errstate(divide="ignore"):
        inv_s2 = np.where(rel > 1e-13, 1.0 / S**2, 0.0)
    cov_s = sigma2 * (Vt.T * inv_s2) @ Vt
    scale = np.where(bad_col, 1.0, colnorm)
    cov = cov_s / np.outer(scale, scale)
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    null = [k for k in range(P) if rel[k] <= 1e-13] + [None] * 0
    for k in null:
        se = np.where(np.abs(Vt[k]) > 1e-3, np.inf, se)
    se = np.where(bad_col, np.inf, se)
    d = np.where(np.isfinite(se) & (se > 0), se, np.nan)
    corr = cov / np.outer(d, d)
    messages = list(zero_msgs)
    for k in weak:
        v = Vt[k]
        terms = [(abs(v[i]), i) for i in range(P) if abs(v[i]) > 0.1 and not bad_col[i]]
        terms.sort(reverse=True)
        desc = " ".join(f"{'+' if v[i] >= 0 else '-'}{abs(v[i]):.2f}·{names[i]}" for _, i in terms)
        messages.append(f"direction ({desc.lstrip('+')}) in relative units has singular value "
                        f"{rel[k]:.2g} of the largest (below rcond = {rcond:g}): the data constrain only "
                        f"the complementary combination of {', '.join(names[i] for _, i in terms)}")
    return dict(sigma2=sigma2, cov=cov, se=se, corr=corr, singular_values=rel, messages=messages)


def hessian_uncertainty(H, grad, dxdz, names, rcond, meat=None):
    """Laplace covariance cov = H⁻¹ of a negative log-likelihood from its Hessian H (P, P) in natural units,
    or with ``meat`` the sandwich (Godambe) covariance H⁻¹ M H⁻¹.

    Args:
        H: Hessian ∂²ℓ/∂x² at the optimum (natural units x; exact, or the expected (Fisher) information);
        grad: ∂ℓ/∂x (P,) there; dxdz: (P,) dx/dz of the unconstrained coordinates (for the relative
            sensitivity check); names: (P,); rcond: relative eigenvalue (of the diagonally scaled Hessian)
            below which a direction counts as not identified.
        meat: None, or the variance M (P, P) of the score ∂ℓ/∂x (e.g. Σ_b g_b g_bᵀ over independent blocks
            of the data, or its model expectation): then cov = H⁺ M H⁺ with H⁺ the same pseudo-inverse
            (a likelihood whose terms are correlated or misspecified has Var(score) ≠ H).

    Returns:
        dict: ``cov`` (P, P), ``se`` (P,) (inf for parameters without effect or in unidentified
        directions), ``corr``, ``eigenvalues`` (relative, ascending), ``messages`` (zero sensitivity, weak
        or non-positive directions) and ``zero`` (P,) bool.
    """
    H = 0.5 * (np.asarray(H, float) + np.asarray(H, float).T)
    P = H.shape[0]
    dz = np.asarray(dxdz, float)
    Hz = H * np.outer(dz, dz)  # in the unconstrained coordinates (relative units for log parameters)
    sens = np.abs(np.asarray(grad, float) * dz) + np.linalg.norm(Hz, axis=0)
    zero, messages = zero_sensitivity(sens, names)
    keep = ~zero
    d = np.sqrt(np.abs(np.diag(H)))
    d = np.where(keep & (d > 0), d, 1.0)
    Hs = H / np.outer(d, d)
    Hs = np.where(np.outer(keep, keep), Hs, 0.0) + np.diag(np.where(keep, 0.0, 1.0))
    w, V = np.linalg.eigh(Hs)
    top = np.max(np.abs(w)) if w.size else 1.0
    rel = w / top
    bad = rel < rcond
    inv = np.where(bad, 0.0, 1.0 / np.where(bad, 1.0, w))
    cov = ((V * inv) @ V.T) / np.outer(d, d)
    if meat is not None:
        cov = cov @ np.asarray(meat, float) @ cov
        cov = 0.5 * (cov + cov.T)
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    for k in np.flatnonzero(bad):
        v = V[:, k]
        terms = sorted([(abs(v[i]), i) for i in range(P) if abs(v[i]) > 0.1 and keep[i]], reverse=True)
        if not terms:
            continue
        se = np.where((np.abs(v) > 1e-3) & keep, np.inf, se)
        desc = " ".join(f"{'+' if v[i] >= 0 else '-'}{abs(v[i]):.2f}·{names[i]}" for _, i in terms)
        kind = "is not a minimum (negative curvature)" if rel[k] < 0 else "is flat"
        messages.append(f"direction ({desc.lstrip('+')}) in scaled units {kind}: relative eigenvalue {rel[k]:.2g} "
                        f"(below rcond = {rcond:g}); the data do not identify that combination")
    se = np.where(zero, np.inf, se)
    dd = np.where(np.isfinite(se) & (se > 0), se, np.nan)
    corr = cov / np.outer(dd, dd)
    return dict(cov=cov, se=se, corr=corr, eigenvalues=np.sort(rel), messages=messages, zero=zero)
