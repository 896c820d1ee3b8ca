"""Validation of the arguments shared by the static solves (one place for every statics product).

Everything here runs at the public boundary, before tracing: a bad value raises a
``ValueError`` naming the argument; traced values pass through unchecked.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ..model import VARIANTS, check_variant
from ..params import Params

__all__ = ["dtype_of", "is_concrete", "check_params", "u_h_vector", "check_excitation", "check_grid_size",
           "StaticOptions", "static_options"]


def dtype_of(params):
    """The floating dtype of a parameter set (that of ``theta_max``)."""
    return jnp.result_type(params.joint.theta_max)


def is_concrete(x) -> bool:
    """True unless ``x`` is a tracer (values can then be checked in Python)."""
    return not isinstance(x, jax.core.Tracer)


def check_params(params) -> None:
    """ValueError unless ``params`` is a :class:`~wristjax.params.Params`."""
    if not isinstance(params, Params):
        raise ValueError(f"params must be a wristjax Params, got {type(params).__name__}")


def check_grid_size(n, what: str) -> int:
    """``n`` as an int >= 2 (ValueError naming ``n`` and ``what`` it counts)."""
    if not (isinstance(n, (int, np.integer)) and n >= 2):
        raise ValueError(f"n must be an int >= 2 ({what}), got {n!r}")
    return int(n)


def u_h_vector(params, u_h):
    """The descending drive as an (M,) array in [0, 1] (scalar broadcast; default 0)."""
    M = params.n_muscles
    dt = dtype_of(params)
    if u_h is None:
        return jnp.zeros((M,), dt)
    u = jnp.asarray(u_h, dt)
    if u.ndim == 0:
        u = jnp.full((M,), u)
    if u.shape != (M,):
        raise ValueError(f"u_h must be a scalar or have shape ({M},) (one value per muscle), got {u.shape}")
    if is_concrete(u) and (np.any(~np.isfinite(np.asarray(u))) or np.any(np.asarray(u) < 0)
                           or np.any(np.asarray(u) > 1)):
        raise ValueError(f"u_h must lie in [0, 1], got {np.asarray(u)}")
    return u


def check_excitation(name, e, dt):
    """An FES excitation array in [0, 1] (ValueError naming ``name`` otherwise)."""
    e = jnp.asarray(e, dt)
    if is_concrete(e):
        v = np.asarray(e)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name} contains NaN or infinite values")
        if np.any(v < 0) or np.any(v > 1):
            raise ValueError(f"{name} must lie in [0, 1] (FES excitation), got values in [{v.min()}, {v.max()}]")
    return e


@dataclass(frozen=True)
class StaticOptions:
    """Options of the equilibrium solves (hashable: a static argument of the compiled solves).

    Attributes:
        variant: "full", "simplified" or "no_muscle".
        stiffness_method: "implicit" (exact derivative through the solves) or "fd" (central
            difference of the re-settled moments, step ``fd_step`` [rad]).
        fd_step: [rad]; n_scan: scan cells per side; n_polish: Newton steps.
        tol: |net moment| [N·m] below which a root counts as converged; None = the dtype default
            (:func:`wristjax.statics.release.default_tol`).
        map_method: how the maps find each point's root: "tables" (per-muscle moment tables with
            exact slopes, a Hermite root, one exact Newton step) or "scan" (the reference path:
            the scan's bracket polished by ``n_polish`` Newton steps per point).
        table_refine: sub-cells per scan cell of the tables of "tables" (static int >= 1).
    """

    variant: str = "full"
    stiffness_method: str = "implicit"
    fd_step: float = 1e-4
    n_scan: int = 24
    n_polish: int = 3
    tol: float | None = None
    map_method: str = "tables"
    table_refine: int = 2


def static_options(variant="full", stiffness_method="implicit", fd_step=1e-4, n_scan=24, n_polish=3,
                   tol=None, map_method="tables", table_refine=2) -> StaticOptions:
    """Validated :class:`StaticOptions` (ValueError naming the argument)."""
    check_variant(variant, VARIANTS)
    if stiffness_method not in ("implicit", "fd"):
        raise ValueError(f"stiffness_method must be 'implicit' or 'fd', got {stiffness_method!r}")
    if not (isinstance(fd_step, (int, float)) and fd_step > 0):
        raise ValueError(f"fd_step must be a positive angle in rad, got {fd_step!r}")
    if not (isinstance(n_scan, int) and n_scan >= 2):
        raise ValueError(f"n_scan must be an int >= 2, got {n_scan!r}")
    if not (isinstance(n_polish, int) and n_polish >= 0):
        raise ValueError(f"n_polish must be an int >= 0, got {n_polish!r}")
    if tol is not None and not (isinstance(tol, (int, float)) and tol > 0):
        raise ValueError(f"tol must be a positive moment in N·m (or None for the dtype default), got {tol!r}")
    if map_method not in ("tables", "scan"):
        raise ValueError(f"method must be 'tables' or 'scan' (how the map finds its roots), got {map_method!r}")
    if not (isinstance(table_refine, int) and table_refine >= 1):
        raise ValueError(f"table_refine must be an int >= 1, got {table_refine!r}")
    return StaticOptions(variant, stiffness_method, float(fd_step), int(n_scan), int(n_polish),
                         None if tol is None else float(tol), map_method, int(table_refine))
