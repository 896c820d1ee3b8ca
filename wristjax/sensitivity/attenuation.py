"""Sensitivity of the tremor attenuation ratio at points of C0 (central differences in log-parameters).

The simulations are :func:`wristjax.tremor.tremor_point` (one compiled, vmapped call over every
perturbed parameter set); the reference is the passive joint's analytic steady amplitude.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..handles import EXCLUDED_FIELDS, ParamSpec, nominal_values, parameter_spec, scale_params
from ..params import JOINT_FIELDS, MUSCLE_FIELDS, Params
from ..dynamics import delay_steps
from ..trajectory import DEFAULT_DT
from ..tremor.points import tremor_point
from .static import LocalSensitivity, normalise, zero_torque_points

__all__ = ["attenuation_sensitivity", "no_muscle_amplitude", "ATTENUATION_SKIP"]

#: FES pulse fields, which the direct excitation of the attenuation study does not use
ATTENUATION_SKIP = ("i_rh", "p_ch", "x_mid", "x_slope", "k_ea_rise", "T_ea_rise", "T_ea_fall")


def no_muscle_amplitude(params, amplitude, frequency):
    """Steady amplitude [rad] of the linear passive joint J θ̈ + b_p θ̇ + k_p θ = A sin(ωt)."""
    jp = params.joint
    w = 2 * jnp.pi * frequency
    return amplitude / jnp.sqrt((jp.k_p - jp.J * w ** 2) ** 2 + (jp.b_p * w) ** 2)


@partial(jax.jit, static_argnames=("duration", "dt", "save_every", "n_buffer"))
def _attenuation_batch(pbatch, e_af, e_ae, amplitude, frequency, t_start, *, duration, dt, save_every, n_buffer):
    def one(p, ef, ee):
        m, _, _ = tremor_point(p, ef, ee, amplitude, frequency, jnp.zeros_like(ef), t_start, variant="full",
                               duration=duration, dt=dt, save_every=save_every, n_buffer=n_buffer, vectorize="batch")
        return m.theta_amplitude / no_muscle_amplitude(p, amplitude, frequency)

    return jax.vmap(one)(pbatch, e_af, e_ae)


def attenuation_sensitivity(params: Params, u_c0=(0.25, 0.5, 0.75), *, spec: ParamSpec | None = None,
                            rel_step: float = 0.01, amplitude: float = 0.2, frequency: float = 5.0,
                            duration: float = 1.5, t_transient: float = 0.9, dt: float = DEFAULT_DT,
                            save_every: int = 10) -> LocalSensitivity:
    """Normalised sensitivities of the tremor attenuation ratio at points of C0.

    The attenuation ratio is the steady amplitude of θ at the tremor frequency (least
    squares over t >= ``t_transient``) of the full model under M_e = A sin(2π f t) at
    constant co-activation f0(u_c0), divided by the steady amplitude of the passive joint
    without muscles (eq. (1) with M_mt = 0, linear: A / |k_p - J ω² + i b_p ω|; the
    exponential range-of-motion terms are negligible at these amplitudes).

    The derivative is a central difference in log-parameters (p e^{±h}), all 2 P + 1
    simulations of every point in ONE vmapped call.  Why not autodiff: the delayed
    stretch reflex switches on and off as the spindles cross their slack threshold
    every tremor cycle, and forward-mode trajectory sensitivities of the full model
    then grow without bound after ~0.3 s (checked against finite differences; without
    the reflex AD and FD agree), so a 1 % difference is the meaningful, smoothed
    sensitivity of a tremor amplitude.

    Args:
        params: unbatched :class:`Params`; u_c0: (K,) points on C0;
        spec: parameter handles (default: one per field, all muscles together, no
            geometry: ``parameter_spec(params, per_muscle=False, geometry=False)``
            minus the FES pulse fields, which direct excitation does not use).
        rel_step: h in log-parameters; amplitude [N·m], frequency [Hz]: tremor drive;
        duration, t_transient, dt [s]; save_every: output decimation.

    Returns:
        :class:`LocalSensitivity` with quantities ("attenuation",) (dimensionless
        ratio, < 1 = attenuated); ``dy_dlogp`` = p ∂(ratio)/∂p.
    """
    if spec is None:
        fields = [f for f in MUSCLE_FIELDS + JOINT_FIELDS if f not in EXCLUDED_FIELDS and f not in ATTENUATION_SKIP
                  and f != "lmt_coef"]
        spec = parameter_spec(params, fields, per_muscle=False)
    if not (0 < rel_step < 0.5):
        raise ValueError(f"rel_step must lie in (0, 0.5), got {rel_step}")
    if not (0 <= t_transient < duration - 1.0 / frequency):
        raise ValueError("t_transient must leave at least one tremor period before the end of the simulation")
    u = np.atleast_1d(np.asarray(u_c0, dtype=float))
    pts = zero_torque_points(params, u)
    P, K = len(spec), len(u)
    dtype = jnp.result_type(params.joint.J)
    Z = np.concatenate([np.zeros((1, P)), rel_step * np.eye(P), -rel_step * np.eye(P)])  # (2P+1, P)
    pb = jax.vmap(lambda z: scale_params(params, spec, z))(jnp.asarray(Z, dtype))
    pb = jax.tree.map(lambda x: jnp.tile(x, (K,) + (1,) * (x.ndim - 1)), pb)  # (K (2P+1), ...)
    ef = jnp.asarray(np.repeat(pts[:, 0], 2 * P + 1), dtype)
    ee = jnp.asarray(np.repeat(pts[:, 1], 2 * P + 1), dtype)
    nb = int(delay_steps(params, dt).max())
    r = _attenuation_batch(pb, ef, ee, jnp.asarray(amplitude, dtype), jnp.asarray(frequency, dtype),
                           jnp.asarray(t_transient, dtype), duration=float(duration), dt=float(dt),
                           save_every=int(save_every), n_buffer=nb)
    r = np.asarray(r).reshape(K, 2 * P + 1)
    val = r[:, :1]
    jac = ((r[:, 1:P + 1] - r[:, P + 1:]) / (2 * rel_step))[:, None, :]
    good = np.all(np.isfinite(r), axis=1)
    return LocalSensitivity(pts, ("attenuation",), val, jac, normalise(val, jac, good), spec.labels,
                            nominal_values(params, spec), np.where(good, 0, 3), u_c0=u)
