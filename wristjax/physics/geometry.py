"""Musculotendon geometry: L_MT(θ) polynomial and the derived moment arm r = -dL_MT/dθ.

Paper §II-A uses Lemay & Crago's polynomials (not obtainable, MODEL.md §1); the
defaults are 5th-order fits to MoBL-ARMS 4.1 (dossier §4.2, RECON), valid on
θ ∈ [-1.22, 1.22] rad (:data:`FIT_RANGE`).  The moment arm is derived from the length, so the
virtual-work identity holds exactly: a muscle's moment is F·r(θ), positive =
flexing.  Signed moment arms are used everywhere (never |r|).

Beyond the fit's range (MODEL.md §5) each L_MT(θ) is continued linearly (C¹) from the end
of the range: the moment arm keeps its end value and dr/dθ = 0 there.  An extrapolated
5th-order fit flips moment arms (FCR's arm is 2 mm at -2 rad and -117 mm at -3.8 rad; ECRL
turns into a flexor at +2 rad), which let strong FES drive a simulation to a meaningless
rest at -3.8 rad; with the continuation the two-sided passive moment stops the joint.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["FIT_RANGE", "mt_length", "moment_arm", "moment_arm_slope"]

#: θ range [rad] of the data behind the default L_MT fits (MoBL-ARMS 4.1 coordinate range,
#: dossier §4.2/§10); the polynomials hold inside it and are continued linearly outside.
FIT_RANGE = (-1.22, 1.22)


def _poly(theta, coef, order):
    """The ``order``-th derivative of Σ_k coef[k] θ^k, by Horner's rule."""
    n = coef.shape[-1]
    fac = [1.0] * n
    for k in range(n):
        for j in range(order):
            fac[k] *= max(k - j, 0)
    out = jnp.zeros_like(theta) + fac[-1] * coef[-1]
    for k in range(n - 2, order - 1, -1):
        out = out * theta + fac[k] * coef[k]
    return out


def _split(theta):
    """θ clipped to :data:`FIT_RANGE` and the distance beyond it (0 inside).

    The range ends belong to the inside (the polynomial's derivatives there, as before the
    continuation); ``jnp.clip`` alone would halve the derivative at exactly θ = ±1.22 rad,
    where the maps pin their limit points.
    """
    inside = (theta >= FIT_RANGE[0]) & (theta <= FIT_RANGE[1])
    th_c = jnp.where(inside, theta, jnp.clip(theta, FIT_RANGE[0], FIT_RANGE[1]))
    return th_c, jnp.where(inside, 0.0, theta - th_c)


def mt_length(theta, coef):
    """Musculotendon length L_MT(θ) [m]: Σ_k coef[k] θ^k on :data:`FIT_RANGE`, continued
    linearly (C¹) beyond it.

    Args:
        theta: wrist angle [rad], + = flexion; any shape.
        coef: ``(6,)`` polynomial coefficients [m], lowest order first.
    """
    th_c, d = _split(theta)
    return _poly(th_c, coef, 0) + _poly(th_c, coef, 1) * d


def moment_arm(theta, coef):
    """Signed moment arm r(θ) = -dL_MT/dθ [m] (positive = flexor action); constant beyond
    :data:`FIT_RANGE`."""
    th_c, _ = _split(theta)
    return -_poly(th_c, coef, 1)


def moment_arm_slope(theta, coef):
    """dr/dθ = -d²L_MT/dθ² [m/rad] (enters the stiffness through the F·dr/dθ term); 0 beyond
    :data:`FIT_RANGE`."""
    th_c, d = _split(theta)
    return jnp.where(d == 0.0, -_poly(th_c, coef, 2), 0.0)
