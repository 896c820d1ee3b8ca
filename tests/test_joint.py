"""wristjax.physics.joint: eq. (1)-(2) against hand-written NumPy formulas, gradients against finite differences."""

from __future__ import annotations

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.physics.joint import angular_acceleration, gravity_moment, passive_moment  # noqa: E402

JP = wj.default_params().joint
RNG = np.random.default_rng(11)


def _np_passive(th, om):
    j = {k: float(getattr(JP, k)) for k in ("k_p", "b_p", "k_pg_f", "k_pe_f", "k_pg_e", "k_pe_e")}
    return (j["k_p"] * th + j["b_p"] * om + j["k_pg_f"] * (np.exp(j["k_pe_f"] * th) - 1)
            - j["k_pg_e"] * (np.exp(-j["k_pe_e"] * th) - 1))


def test_moments_match_numpy_on_random_points():
    th = RNG.uniform(-1.2, 1.2, 50)
    om = RNG.normal(0, 3, 50)
    np.testing.assert_allclose(np.asarray(passive_moment(jnp.asarray(th), jnp.asarray(om), JP)), _np_passive(th, om),
                               rtol=1e-12, atol=1e-14)
    g = float(JP.m_h) * float(JP.g) * float(JP.d_h) * np.cos(float(JP.pronation))
    np.testing.assert_allclose(np.asarray(gravity_moment(jnp.asarray(th), JP)),
                               g * np.cos(th + float(JP.elevation)), rtol=1e-12, atol=1e-15)
    Mm, Me = RNG.normal(size=50), RNG.normal(size=50)
    ref = (Mm - _np_passive(th, om) + g * np.cos(th + float(JP.elevation)) + Me) / float(JP.J)
    np.testing.assert_allclose(np.asarray(angular_acceleration(Mm, th, om, Me, JP)), ref, rtol=1e-11)


def test_passive_moment_is_odd_free_and_increasing():
    """M_p(0, 0) = 0 and dM_p/dθ > 0 everywhere in range (a restoring stiffness)."""
    assert float(passive_moment(0.0, 0.0, JP)) == 0.0
    k = jax.vmap(jax.grad(lambda t: passive_moment(t, 0.0, JP)))(jnp.linspace(-1.2, 1.2, 41))
    assert np.all(np.asarray(k) > 0)


def test_gradients_match_central_differences():
    for th in RNG.uniform(-1.0, 1.0, 5):
        h = 1e-6
        for f in (lambda t: passive_moment(t, 0.3, JP), lambda t: gravity_moment(t, JP)):
            fd = (float(f(th + h)) - float(f(th - h))) / (2 * h)
            assert abs(float(jax.grad(f)(th)) - fd) <= 1e-7 * max(1.0, abs(fd))
