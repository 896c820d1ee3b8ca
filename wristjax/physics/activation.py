"""Natural excitation, eq. (10), excitation sum, and activation dynamics (paper §II-C).

All functions act on one muscle (scalars) and broadcast.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["natural_excitation_rate", "total_excitation", "activation_rate"]


def natural_excitation_rate(e_n, u_n, T_en):
    """ė_n = (u_n - e_n) / T_en, eq. (10).  u_n = u_h + u_rf (descending drive + reflex). [1/s]"""
    return (u_n - e_n) / T_en


def total_excitation(e_n, e_a):
    """e_m = clip(e_n + e_a, 0, 1): the paper's sum of natural and FES excitation, saturated."""
    return jnp.clip(e_n + e_a, 0.0, 1.0)


def activation_rate(a, e_m, T_act, T_deact):
    """ȧ = (e_m - a) / T, T = T_act when e_m > a (activation) else T_deact. [1/s]

    First order with different activation/deactivation time constants (MODEL.md §3).
    Non-smooth at e_m = a (documented; gradients are checked away from it).
    """
    return (e_m - a) / jnp.where(e_m > a, T_act, T_deact)
