"""The reflex delay line read at a fractional position (wristjax.dynamics, MODEL.md §4/§8).

With τ_d / dt = n + φ the delayed reflex averaged over step k is (1 - φ) buf[k - n] + φ buf[k - n - 1].
At a dt that divides every delay φ = 0 exactly (the whole-step read); at any other dt <= min τ_d the
run converges to the independent method-of-steps reference, and θ(T) is differentiable in τ_d.
"""

import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wristjax as wj
from wristjax.dynamics import _delay_read, delay_steps

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import reference_numpy as R  # noqa: E402

A_TREMOR, F_TREMOR, DURATION = 0.05, 5.0, 0.4  # ECRB's spindle is stretched past threshold and fires


@pytest.mark.parametrize("dt", [2e-4, 1e-4, 5e-5])
def test_whole_step_delays_read_with_zero_fraction(p5, dt):
    """τ_d / dt is not an exact integer in floating point (28.6e-3 / 2e-4 = 142.99999999999997), yet the
    read at a dividing dt is the whole-step read: φ = 0 exactly, n = round(τ_d / dt)."""
    tau = np.asarray(p5.muscles.tau_d)
    whole = np.abs(tau / dt - np.rint(tau / dt)) < 1e-9
    n, phi = _delay_read(jnp.asarray(tau), dt, 10_000)
    np.testing.assert_array_equal(np.asarray(n)[whole], np.rint(tau / dt)[whole])
    assert np.all(np.asarray(phi)[whole] == 0.0)
    nf = np.floor(tau / dt)
    np.testing.assert_array_equal(np.asarray(n)[~whole], nf[~whole])
    np.testing.assert_allclose(np.asarray(phi)[~whole], (tau / dt - nf)[~whole], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(delay_steps(p5, dt), np.where(whole, np.rint(tau / dt), np.ceil(tau / dt)))


def _reflex_inputs():
    return wj.make_inputs(3, e_af=0.0, e_ae=0.0, M_e=wj.sinusoid(A_TREMOR, F_TREMOR))


@pytest.fixture(scope="module")
def reference():
    """The delay equation by the method of steps (benchmarks/reference_numpy.py), every 35 ms."""
    p = wj.default_params()
    th0 = float(wj.simulate(p, _reflex_inputs(), duration=0.001).theta[0])  # the release equilibrium
    t_eval = np.arange(0, int(DURATION / 0.035) + 1) * 0.035
    _, y = R.simulate_delayed_np(R.numpy_params(p),
                                 R.InputsNP(M_e=lambda t: A_TREMOR * math.sin(2 * math.pi * F_TREMOR * t)),
                                 DURATION, th0, t_eval=t_eval, rtol=1e-10, atol=1e-12)
    return t_eval, y


def _error(dt, t_eval, y):
    p = wj.default_params()
    assert np.all(np.abs(np.asarray(p.muscles.tau_d) / dt - np.rint(np.asarray(p.muscles.tau_d) / dt)) > 0.1)
    every = int(round(0.035 / dt))
    assert abs(every * dt - 0.035) < 1e-12
    tr = wj.simulate(p, _reflex_inputs(), duration=DURATION, dt=dt, save_every=every)
    np.testing.assert_allclose(np.asarray(tr.t), t_eval[:len(tr.t)], atol=1e-12)
    u = np.asarray(tr.u_rf)
    assert (u[:, 2] > 0.005).sum() >= 5 and u[:, :2].max() == 0.0  # the reflex is exercised, by ECRB
    return np.abs(np.asarray(tr.theta) - y[0, :len(tr.t)]).max()


def test_non_dividing_dt_converges_to_the_delay_equation(reference):
    """dt = 0.35 ms and 0.175 ms divide no default delay (25.8 ms / dt = 73.7, 28.6 ms / dt = 81.7 and
    147.4, 163.4).  The fractional read converges to the reference; measured (this run's setup)
    in benchmarks/results/accuracy_cost.md."""
    t_eval, y = reference
    e1 = _error(3.5e-4, t_eval, y)
    e2 = _error(1.75e-4, t_eval, y)
    # the whole-step read at the dividing dt = 0.2 ms is within 1e-4 rad of the reference (test_reference.py)
    assert e1 < 1e-4 and e2 < 0.7 * e1, (e1, e2)


def test_theta_is_differentiable_in_the_delay():
    """d θ(T) / d τ_d of ECRB (the firing spindle) by forward-mode autodiff against central differences,
    at a τ_d that is 0.4 steps past a whole step (the difference stays inside one step).
    Measured: -0.3087100 rad/s vs central differences -0.3087100 (h = 0.005 dt)."""
    p = wj.default_params()
    dt, T = 2e-4, 0.3
    tau0 = np.asarray(p.muscles.tau_d).copy()
    tau0[2] = (143 + 0.4) * dt
    inp = _reflex_inputs()

    def theta_T(tau_ecrb):
        tau = jnp.asarray(tau0).at[2].set(tau_ecrb)
        return wj.simulate(p.replace(tau_d=tau), inp, duration=T, dt=dt, theta0=0.0, save_every=50,
                           n_buffer=144).theta[-1]

    f = jax.jit(theta_T)
    x = jnp.asarray(tau0[2])
    _, g = jax.jvp(f, (x,), (jnp.ones_like(x),))
    h = 0.005 * dt  # the spindle's slack/taut kinks make larger steps noisy (h = 0.05 dt: 1.2e-4 off)
    fd = (f(x + h) - f(x - h)) / (2 * h)
    assert abs(float(g)) > 1e-3  # the delay matters (rad/s)
    assert float(g) == pytest.approx(float(fd), rel=1e-5)
