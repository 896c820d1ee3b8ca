"""Uncertainty of a least-squares fit: Gauss–Newton covariance and identifiability.

At the best point, J = ∂r/∂x (x the free parameters in their natural units), σ̂² = Σr²/(N − P),
cov = σ̂² (JᵀJ)⁻¹ (through the SVD of the column-normalised Jacobian), standard errors
√diag(cov) and the correlation matrix.  Singular values below ``rcond`` times the largest
name combinations the data cannot identify.
"""

from __future__ import annotations

import numpy as np

__all__ = ["IdentifiabilityWarning", "uncertainty"]


class IdentifiabilityWarning(UserWarning):
    """The data cannot identify some combination of the free parameters."""


def uncertainty(r, J_z, dxdz, x, names, n_data, rcond):
    """Gauss–Newton covariance in natural units and the identifiability analysis."""
    r = np.asarray(r)
    J = np.asarray(J_z) / np.asarray(dxdz)[None, :]  # dr/dx
    P = J.shape[1]
    rss = float(np.sum(r**2))
    sigma2 = rss / max(n_data - P, 1)
    colnorm = np.linalg.norm(J, axis=0)
    bad_col = colnorm == 0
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
    messages = []
    for i in np.where(bad_col)[0]:
        messages.append(f"{names[i]} has no effect on the residuals (zero sensitivity)")
    for k in weak:
        v = Vt[k]
        terms = [(abs(v[i]), i) for i in range(P) if abs(v[i]) > 0.1 and not bad_col[i]]
        terms.sort(reverse=True)
        desc = " ".join(f"{'+' if v[i] >= 0 else '-'}{abs(v[i]):.2f}·{names[i]}" for _, i in terms)
        messages.append(f"direction ({desc.lstrip('+')}) in relative units has singular value "
                        f"{rel[k]:.2g} of the largest (below rcond = {rcond:g}): the data constrain only "
                        f"the complementary combination of {', '.join(names[i] for _, i in terms)}")
    return dict(sigma2=sigma2, cov=cov, se=se, corr=corr, singular_values=rel, messages=messages)
