"""Winters-type Hill-muscle curves, eqs. (3)-(9) of Bó et al., in normalised units.

All functions are scalar-in/scalar-out (they broadcast) pure functions.  Units:
force / F0, CE length / l0, CE velocity in l0/s (negative = shortening), tendon
strain (l_t - l_ts) / l_ts.  Denominators are guarded so that ``jnp.where``
branches never produce NaN gradients.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = [
    "force_length",
    "l_max",
    "v_max",
    "force_velocity",
    "force_velocity_inverse",
    "passive_force",
    "tendon_force",
    "tendon_force_inverse",
    "tendon_stiffness_linear",
]


def l_max(a, l_oo, l_shft):
    """Optimal CE length at activation ``a``, eq. (5): l_oo + l_shft (1 - a)."""
    return l_oo + l_shft * (1.0 - a)


def force_length(l_m, a, l_sh, l_oo, l_shft):
    """Active force-length factor f_l, eqs. (4)-(5): exp(-((l_m - l_max(a)) / l_sh)^2).

    Args: l_m normalised CE length; a activation in [0, 1]; curve shapes.
    Returns: f_l in (0, 1], 1 at l_m = l_max(a).
    """
    return jnp.exp(-(((l_m - l_max(a, l_oo, l_shft)) / l_sh) ** 2))


def v_max(a, v_vm, v_rat):
    """Maximum shortening velocity [l0/s], eq. (7): v_vm (v_rat + a (1 - v_rat))."""
    return v_vm * (v_rat + a * (1.0 - v_rat))


def force_velocity(v, vmax, v_sh, v_shl, v_ml):
    """Force-velocity factor f_v, eq. (6).

    0 for v < -vmax; Hill hyperbola v_sh (vmax + v) / (v_sh vmax - v) for
    -vmax <= v <= 0; (v_sh v_shl vmax + v_ml v) / (v_sh v_shl vmax + v) for v > 0.
    Continuous at 0 (value 1); slopes (1 + v_sh)/(v_sh vmax) at 0- and
    (v_ml - 1)/(v_sh v_shl vmax) at 0+.

    Args: v CE velocity [l0/s]; vmax from :func:`v_max`; shape constants.
    """
    vc = jnp.clip(v, -vmax, 0.0)
    ve = jnp.maximum(v, 0.0)
    conc = v_sh * (vmax + vc) / (v_sh * vmax - vc)
    c = v_sh * v_shl * vmax
    ecc = (c + v_ml * ve) / (c + ve)
    return jnp.where(v > 0.0, ecc, conc)


def force_velocity_inverse(f, vmax, v_sh, v_shl, v_ml):
    """Exact inverse of eq. (6) on its invertible range: the velocity with f_v(v) = f.

    ``f`` is clipped to [0, v_ml) (f = 0 gives -vmax; f -> v_ml gives +inf, guarded
    to a large finite value).  Returns v [l0/s].
    """
    fc = jnp.clip(f, 0.0, 1.0)
    conc = v_sh * vmax * (fc - 1.0) / (v_sh + fc)
    fe = jnp.clip(f, 1.0, v_ml - 1e-9 * v_ml)
    c = v_sh * v_shl * vmax
    ecc = c * (fe - 1.0) / (v_ml - fe)
    return jnp.where(f > 1.0, ecc, conc)


def passive_force(l_m, pe_sh, pe_xm):
    """Parallel-element force F_pe, eq. (8) with its sign typo fixed (MODEL.md §2).

    (exp(pe_sh (l_m - 1) / pe_xm) - 1) / (exp(pe_sh) - 1) for l_m > 1, else 0;
    F_pe(1 + pe_xm) = 1.
    """
    x = jnp.maximum(l_m - 1.0, 0.0)
    return jnp.expm1(pe_sh * x / pe_xm) / jnp.expm1(pe_sh)


def tendon_stiffness_linear(se_sh, eps0):
    """Slope k_se of the linear branch of eq. (9) from slope continuity (MODEL.md §2).

    k_se = se_sh e^{se_sh} / (eps0 (e^{se_sh} - 1)), in F0 per unit strain.
    """
    return se_sh * jnp.exp(se_sh) / (eps0 * jnp.expm1(se_sh))


def tendon_force(eps, se_sh, eps0):
    """Series-element force F_se(eps), eq. (9), continuous in value and slope.

    0 for eps <= 0; (exp(se_sh eps / eps0) - 1) / (exp(se_sh) - 1) for 0 < eps <= eps0
    (value 1 at eps0, i.e. sigma0 = 1); 1 + k_se (eps - eps0) beyond.
    """
    ec = jnp.clip(eps, 0.0, eps0)
    toe = jnp.expm1(se_sh * ec / eps0) / jnp.expm1(se_sh)
    return toe + tendon_stiffness_linear(se_sh, eps0) * jnp.maximum(eps - eps0, 0.0)


def tendon_force_inverse(F, se_sh, eps0):
    """Exact inverse of eq. (9): the strain eps >= 0 at which F_se(eps) = F (F clipped at 0)."""
    Fc = jnp.clip(F, 0.0, 1.0)
    toe = eps0 * jnp.log1p(Fc * jnp.expm1(se_sh)) / se_sh
    return toe + jnp.maximum(F - 1.0, 0.0) / tendon_stiffness_linear(se_sh, eps0)
