"""The paper's reduced model, eqs. (13)-(14): J θ̈ = -M_p - k_c θ + M_g + M_e.

k_c = k_c(f0(u_c0)) is the muscles' low-frequency stiffness along the zero-torque
curve (:func:`wristjax.zero_torque_curve`).  The reduced model has no muscle
damping and no reflex dynamics: compare it with the full model to see where the
reduction holds.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import lax

from .physics.joint import gravity_moment, passive_moment
from .trajectory import Trajectory

__all__ = ["simulate_reduced"]


def simulate_reduced(params, inputs, k_c, *, duration: float, dt: float, theta0=None, save_every: int = 1):
    """Simulate eqs. (13)-(14) with RK4 (same time grid and output type as :func:`wristjax.simulate`).

    Args:
        params: :class:`~wristjax.params.Params` (joint part used; muscles give M).
        inputs: :class:`~wristjax.inputs.Inputs` (only ``M_e`` is used).
        k_c: co-contraction stiffness [N·m/rad], scalar (differentiable).
        duration, dt [s]; theta0 [rad] (default 0, the zero-torque posture).

    Returns:
        :class:`~wristjax.simulate.Trajectory` with muscle fields set to 0 and
        ``M_muscle = -k_c θ``.
    """
    if k_c is None:
        raise ValueError("variant='reduced' needs reduced_stiffness (k_c in N·m/rad)")
    if not (isinstance(dt, (int, float)) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if not (isinstance(duration, (int, float)) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    n_steps = int(round(duration / dt))
    return _run(params, inputs, jnp.asarray(k_c), theta0, n_steps // save_every, save_every, float(dt))


@partial(jax.jit, static_argnums=(4, 5, 6))
def _run(params, inputs, k_c, theta0, n_save, save_every, dt):
    jp = params.joint
    dtype = jnp.result_type(jp.J)
    th0 = jnp.zeros((), dtype) if theta0 is None else jnp.asarray(theta0, dtype)
    M = params.n_muscles

    def f(y, t):
        th, om = y
        acc = (-passive_moment(th, om, jp) - k_c * th + gravity_moment(th, jp) + inputs.M_e(t)[0]) / jp.J
        return jnp.stack([om, acc])

    def step(y, k):
        t = k * dt
        k1 = f(y, t)
        k2 = f(y + dt / 2 * k1, t + dt / 2)
        k3 = f(y + dt / 2 * k2, t + dt / 2)
        k4 = f(y + dt * k3, t + dt)
        return y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), None

    def block(y, i):
        y, _ = lax.scan(step, y, i * save_every + jnp.arange(save_every))
        return y, y

    y0 = jnp.stack([th0, jnp.zeros((), dtype)])
    _, ys = lax.scan(block, y0, jnp.arange(n_save))
    ys = jnp.concatenate([y0[None], ys], 0)
    T = ys.shape[0]
    t = jnp.arange(T, dtype=dtype) * dt * save_every
    th, om = ys[:, 0], ys[:, 1]
    z = jnp.zeros((T, M), dtype)
    Me = jax.vmap(inputs.M_e)(t)[:, 0]
    Mc = -k_c * th
    return Trajectory(t=t, theta=th, omega=om, e_n=z, e_at=z, e_a=z, e_m=z, a=z, l_m=z, l_if=z, a_if=z, eps_t=z,
                      eps_if=z, u_rf=z, F=z, moment=z, M_muscle=Mc, M_mtf=jnp.zeros_like(th),
                      M_mte=jnp.zeros_like(th), M_p=passive_moment(th, om, jp), M_g=gravity_moment(th, jp), M_e=Me,
                      theta_extent=jnp.stack([lax.cummin(th), lax.cummax(th)], -1))  # over the saved samples
