"""Zero-torque curve C0, f0(u_c0), k_c along it, and the reduced model (issue 3)."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.model import channel_to_muscles, net_moment_static  # noqa: E402

P = wj.default_params()
N = 21


@pytest.fixture(scope="module")
def curve():
    return wj.zero_torque_curve(P, N)


def _net0(p, ef, ee):
    f = jax.vmap(lambda a, b: net_moment_static(p, 0.0, channel_to_muscles(p, jnp.stack([a, b])), jnp.zeros(3)))
    return np.asarray(f(jnp.asarray(ef), jnp.asarray(ee)))


def test_curve_is_zero_torque_and_parametrised(curve):
    assert bool(curve.exists) and bool(np.all(curve.valid))
    ef, ee, u = np.asarray(curve.e_af), np.asarray(curve.e_ae), np.asarray(curve.u_c0)
    # independent check: net moment at θ = 0 vanishes on every point
    assert np.max(np.abs(_net0(P, ef, ee))) < 1e-9
    assert u[0] == 0.0 and u[-1] == pytest.approx(1.0) and np.all(np.diff(u) > 0)
    # starts on an edge of the unit square (e_af = 0 or e_ae = 0) and leaves it on e_af = 1 or e_ae = 1
    assert min(ef[0], ee[0]) == pytest.approx(0.0, abs=1e-12)
    assert max(ef[-1], ee[-1]) == pytest.approx(1.0, abs=1e-12)
    assert np.all((ef >= 0) & (ef <= 1) & (ee >= 0) & (ee <= 1))
    # arc length normalisation
    s = np.concatenate([[0], np.cumsum(np.hypot(np.diff(ef), np.diff(ee)))])
    np.testing.assert_allclose(u, s / s[-1], atol=1e-12)
    assert np.all(np.asarray(curve.stable))
    k = np.asarray(curve.k_c)
    assert np.all(k > 0) and k[-1] > 2 * k[N // 4]  # stiffness grows with co-contraction


def test_f0_and_k_c_at(curve):
    e_af, e_ae = wj.f0(curve, jnp.array([0.0, 0.5, 1.0]))
    assert float(e_af[0]) == pytest.approx(float(curve.e_af[0]))
    assert float(e_ae[-1]) == pytest.approx(float(curve.e_ae[-1]))
    k = wj.k_c_at(curve, 0.5)
    assert float(curve.k_c.min()) <= float(k) <= float(curve.k_c.max())
    # the equilibrium solver agrees: θ* = 0 at f0(u), and the same k_c there
    r = wj.solve_equilibrium(P, curve.e_af[::5], curve.e_ae[::5])
    assert np.all(np.asarray(r.status) == 0)
    assert np.max(np.abs(np.asarray(r.theta))) < 1e-9
    np.testing.assert_allclose(np.asarray(r.k_c), np.asarray(curve.k_c[::5]), atol=1e-8)
    # df0/du exists and is the polyline direction
    d = jax.jacfwd(lambda u: jnp.stack(wj.f0(curve, u)))(0.5)
    assert np.all(np.isfinite(np.asarray(d))) and float(jnp.linalg.norm(d)) == pytest.approx(
        float(curve.length), rel=1e-6)
    with pytest.raises(ValueError, match="u"):
        wj.f0(curve, 1.5)


@pytest.mark.slow  # forward-mode compilation through every curve solve (~30 s quiet)
def test_curve_differentiable_in_parameters():
    """d k_c(f0(u))/dk_rfs and d e_ae(f0(u))/dF0 by autodiff through the root solves vs central FD."""
    u = 0.6

    def g(s, krfs):
        p = P.replace(F0=P.muscles.F0 * jnp.array([s, 1.0, 1.0]), k_rfs=krfs)
        c = wj.zero_torque_curve(p, 11)
        return jnp.stack([wj.f0(c, u)[1], wj.k_c_at(c, u)])

    J = jax.jacfwd(g, argnums=(0, 1))(1.0, 18.0)
    h = 1e-5
    fd_s = (g(1.0 + h, 18.0) - g(1.0 - h, 18.0)) / (2 * h)
    fd_k = (g(1.0, 18.0 + h) - g(1.0, 18.0 - h)) / (2 * h)
    np.testing.assert_allclose(np.asarray(J[0]), np.asarray(fd_s), rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(np.asarray(J[1]), np.asarray(fd_k), rtol=1e-5, atol=1e-8)
    assert abs(float(J[0][1])) > 1e-3


def test_reduced_model_from_curve(curve):
    """Eqs. (13)-(14) with k_c(f0(u_c0)): free response frequency matches sqrt(k/J)."""
    inputs = wj.make_inputs(3, e_af=0.0, e_ae=0.0, M_e=0.0)
    p = P.replace(b_p=0.0, k_p=0.0, k_pg_f=0.0, k_pg_e=0.0)
    tr = wj.simulate_reduced_at(p, curve, 0.8, inputs, duration=0.4, dt=2e-4, theta0=0.01)
    k = float(wj.k_c_at(curve, 0.8))
    w = np.sqrt(k / float(p.joint.J))
    t = np.asarray(tr.t)
    np.testing.assert_allclose(np.asarray(tr.theta), 0.01 * np.cos(w * t), atol=1e-7)
