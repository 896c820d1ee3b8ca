"""The simulation output type, shared by the full-model integrator and the reduced model."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from .params import Params

__all__ = ["Trajectory", "DEFAULT_DT"]

#: default integration step [s]; from the integrator study (README)
DEFAULT_DT = 2e-4


@dataclass(frozen=True)
class Trajectory:
    """Simulation output, sampled every ``save_every`` steps (T samples, t[0] = 0).

    Shapes: (T,) for ``t`` [s], ``theta`` [rad], ``omega`` [rad/s], ``M_muscle``,
    ``M_mtf``, ``M_mte``, ``M_p``, ``M_g``, ``M_e`` [N·m]; (T, M) per muscle for
    ``e_n``, ``e_at``, ``e_a`` (FES excitation), ``e_m`` (total excitation), ``a``,
    ``l_m`` (CE length / l0; rigid length for the simplified model), ``l_if``,
    ``a_if``, ``eps_t`` (tendon strain), ``eps_if`` (raw sensory-region strain, negative while the
    spindle is slack; the spindle reports max(eps_if, 0)), ``u_rf``
    (reflex output before the delay), ``F`` [N], ``moment`` [N·m] (signed); (T, 2) for
    ``theta_extent`` [rad], the running [min, max] of θ over EVERY integration step up to each
    sample (so an excursion between saved samples is not missed).
    Batched simulations add leading batch axes.

    Check a result with :attr:`finite` and :meth:`left_range` (MODEL.md §5: outside the valid
    range the geometry is a linear continuation, so such a run is usable but not validated).
    """

    t: Any
    theta: Any
    omega: Any
    e_n: Any
    e_at: Any
    e_a: Any
    e_m: Any
    a: Any
    l_m: Any
    l_if: Any
    a_if: Any
    eps_t: Any
    eps_if: Any
    u_rf: Any
    F: Any
    moment: Any
    M_muscle: Any
    M_mtf: Any
    M_mte: Any
    M_p: Any
    M_g: Any
    M_e: Any
    theta_extent: Any

    @property
    def finite(self):
        """True where every saved state variable is finite (batched: one flag per trajectory)."""
        ok = jnp.all(jnp.isfinite(self.theta), axis=-1) & jnp.all(jnp.isfinite(self.omega), axis=-1)
        return ok & jnp.all(jnp.isfinite(self.theta_extent), axis=(-2, -1))

    def left_range(self, params: Params):
        """True where θ left the valid range [theta_min, theta_max] of ``params`` at any step."""
        ext = self.theta_extent[..., -1, :]
        return (ext[..., 0] < params.joint.theta_min) | (ext[..., 1] > params.joint.theta_max)


Trajectory = jax.tree_util.register_dataclass(
    Trajectory, data_fields=list(Trajectory.__dataclass_fields__), meta_fields=[])
