"""wristjax.physics.activation: eq. (10) and the activation dynamics (exact solutions, saturation, gradients)."""

from __future__ import annotations

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from wristjax.physics.activation import activation_rate, natural_excitation_rate, total_excitation  # noqa: E402


def _integrate(rate, y0, T, n=20000):
    """RK4 of a scalar autonomous ODE (independent of the library's integrator)."""
    dt, y = T / n, y0
    for _ in range(n // 100):  # coarse python loop over lax-free jnp steps is slow; use numpy floats
        for _ in range(100):
            k1 = rate(y)
            k2 = rate(y + dt / 2 * k1)
            k3 = rate(y + dt / 2 * k2)
            k4 = rate(y + dt * k3)
            y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


def test_first_order_step_responses_are_exponentials():
    T_en, T_act, T_deact = 0.03, 0.01, 0.04
    t = 0.05
    e = _integrate(lambda e: float(natural_excitation_rate(e, 0.7, T_en)), 0.0, t, 2000)
    assert abs(e - 0.7 * (1 - np.exp(-t / T_en))) < 1e-9
    a_up = _integrate(lambda a: float(activation_rate(a, 0.8, T_act, T_deact)), 0.1, t, 2000)
    assert abs(a_up - (0.8 - 0.7 * np.exp(-t / T_act))) < 1e-9
    a_dn = _integrate(lambda a: float(activation_rate(a, 0.2, T_act, T_deact)), 0.9, t, 2000)
    assert abs(a_dn - (0.2 + 0.7 * np.exp(-t / T_deact))) < 1e-9


def test_total_excitation_saturates():
    e_n = jnp.asarray([-0.2, 0.1, 0.6, 0.9])
    e_a = jnp.asarray([0.1, 0.2, 0.6, -1.5])
    np.testing.assert_allclose(np.asarray(total_excitation(e_n, e_a)), [0.0, 0.3, 1.0, 0.0])


def test_rate_gradients_away_from_the_switch():
    g = jax.grad(activation_rate, argnums=(0, 1))
    da, de = g(0.3, 0.5, 0.01, 0.04)  # activating: T = T_act
    assert float(da) == -100.0 and float(de) == 100.0
    da, de = g(0.5, 0.3, 0.01, 0.04)  # deactivating: T = T_deact
    assert float(da) == -25.0 and float(de) == 25.0
