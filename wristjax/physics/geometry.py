"""Musculotendon geometry: L_MT(θ) polynomial and the derived moment arm r = -dL_MT/dθ.

Paper §II-A uses Lemay & Crago's polynomials (not obtainable, MODEL.md §1); the
defaults are 5th-order fits to MoBL-ARMS 4.1 (dossier §4.2, RECON), valid on
θ ∈ [-1.22, 1.22] rad.  The moment arm is derived from the length, so the
virtual-work identity holds exactly: a muscle's moment is F·r(θ), positive =
flexing.  Signed moment arms are used everywhere (never |r|).
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["mt_length", "moment_arm", "moment_arm_slope"]


def mt_length(theta, coef):
    """Musculotendon length L_MT(θ) = Σ_k coef[k] θ^k [m].

    Args:
        theta: wrist angle [rad], + = flexion; any shape.
        coef: ``(6,)`` polynomial coefficients [m], lowest order first.
    """
    out = jnp.zeros_like(theta) + coef[-1]
    for c in coef[-2::-1]:
        out = out * theta + c
    return out


def moment_arm(theta, coef):
    """Signed moment arm r(θ) = -dL_MT/dθ [m] (positive = flexor action)."""
    n = coef.shape[-1]
    out = jnp.zeros_like(theta) + (n - 1) * coef[-1]
    for k in range(n - 2, 0, -1):
        out = out * theta + k * coef[k]
    return -out


def moment_arm_slope(theta, coef):
    """dr/dθ = -d²L_MT/dθ² [m/rad] (enters the stiffness through the F·dr/dθ term)."""
    n = coef.shape[-1]
    out = jnp.zeros_like(theta) + (n - 1) * (n - 2) * coef[-1]
    for k in range(n - 2, 1, -1):
        out = out * theta + k * (k - 1) * coef[k]
    return -out
