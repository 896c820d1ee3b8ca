"""Joint-level moments and dynamics, eqs. (1)-(2) (two-sided passive term, MODEL.md §5).

Sign convention: θ > 0 is flexion.  Muscle moments are signed, Σ_i F_i r_i(θ);
``M_mtf`` is the flexors' part and ``M_mte = -Σ_extensors F_i r_i`` a positive
magnitude, so eq. (1) reads J θ̈ = M_mtf - M_mte - M_p + M_g + M_e.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["passive_moment", "gravity_moment", "angular_acceleration"]


def passive_moment(theta, omega, jp):
    """Non-muscular passive moment M_p [N·m], eq. (2) made two-sided (dossier §1.3).

    M_p = k_p θ + b_p ω + k_pg_f (e^{k_pe_f θ} - 1) - k_pg_e (e^{-k_pe_e θ} - 1).

    Args:
        theta: [rad]; omega: [rad/s]; jp: :class:`~wristjax.params.JointParams`.
    """
    return (jp.k_p * theta + jp.b_p * omega + jp.k_pg_f * jnp.expm1(jp.k_pe_f * theta)
            - jp.k_pg_e * jnp.expm1(-jp.k_pe_e * theta))


def gravity_moment(theta, jp):
    """Gravity moment M_g [N·m] = m_h g d_h cos(pronation) cos(θ + elevation).

    ``pronation`` = 0: forearm pronated, hand weight flexes the wrist; π/2 (default):
    neutral, no flexion moment; π: supinated.
    """
    return jp.m_h * jp.g * jp.d_h * jnp.cos(jp.pronation) * jnp.cos(theta + jp.elevation)


def angular_acceleration(M_muscle, theta, omega, M_e, jp):
    """θ̈ [rad/s²] from eq. (1): (Σ F_i r_i - M_p + M_g + M_e) / J."""
    return (M_muscle - passive_moment(theta, omega, jp) + gravity_moment(theta, jp) + M_e) / jp.J
