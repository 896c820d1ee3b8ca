"""Integrator correctness: RK4 convergence order and agreement with diffrax (delay-free model).

* Order: on a smooth run (release from 0.15 rad off the equilibrium, no tremor, 40 ms,
  every velocity keeps its sign, so the f_v kink at v = 0 is never crossed) classical RK4
  must show order ≈ 4: the log-log slope of the self-convergence error
  |θ_h - θ_{h/2}| over h = 0.4, 0.2, 0.1 ms.
* Reference: a 1 s co-contraction (e_af = e_ae = 0.2) + 5 Hz tremor (0.1 N·m) run against
  diffrax's Kvaerno5 (implicit, adaptive, rtol 1e-10, atol 1e-12).  diffrax has no delay
  equations, so the model is made delay-free (reflex gains k_rfs = k_rfd = 0).  Stated
  tolerance: max |θ_RK4(dt = 0.2 ms) - θ_ref| < 1e-7 rad (measured: 2.5e-11 rad for the
  simplified model, 9.8e-9 rad for the full model; benchmarks/integrator_study.py).
  The default run checks the simplified variant; the full model (compliant tendon and
  spindle dynamics) is the ``slow`` test (≈ 40 s of compilation).
"""

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wristjax as wj
from wristjax.model import channel_to_muscles, state_rates
from wristjax.dynamics import initial_state

CONT = ("theta", "omega", "e_n", "a", "l_m", "l_if", "a_if")
TOL_THETA = 1e-7  # rad, RK4 at the default dt vs the adaptive reference


@pytest.fixture(scope="module")
def p_nodelay(p3):
    # reflex gains 0: the delay line carries zeros; tau_d = 30 ms so every dt below divides it
    return p3.replace(k_rfs=0.0, k_rfd=0.0, tau_d=0.03)


def _order_run(p, variant, theta_eq, dts, duration=0.04):
    inp = wj.make_inputs(3, e_af=0.2, e_ae=0.2)
    out = []
    for dt in dts:
        tr = wj.simulate(p, inp, duration=duration, dt=dt, variant=variant, theta0=theta_eq + 0.15,
                         save_every=int(round(dts[0] / dt)))
        out.append(np.asarray(tr.theta))
    diffs = [np.max(np.abs(out[i] - out[i + 1])) for i in range(len(dts) - 1)]
    slope = np.polyfit(np.log(dts[:-1]), np.log(diffs), 1)[0]
    return diffs, slope, out


def test_rk4_fourth_order_simplified(p_nodelay, theta_eq02):
    diffs, slope, out = _order_run(p_nodelay, "simplified", theta_eq02, [4e-4, 2e-4, 1e-4])
    assert np.ptp(out[-1]) > 5e-3  # the wrist moves
    assert 3.7 < slope < 4.3, (diffs, slope)


@pytest.mark.slow
def test_rk4_fourth_order_full_delay_free(p_nodelay, theta_eq02):
    diffs, slope, _ = _order_run(p_nodelay, "full", theta_eq02, [4e-4, 2e-4, 1e-4, 5e-5])
    assert 3.7 < slope < 4.3, (diffs, slope)


def _diffrax_vs_rk4(p, variant, theta0, duration=1.0, dt=2e-4):
    inp = wj.make_inputs(3, e_af=0.2, e_ae=0.2, M_e=wj.sinusoid(0.1, 5.0))
    tr = wj.simulate(p, inp, duration=duration, dt=dt, variant=variant, theta0=theta0, save_every=50)
    st0, _, _, _ = initial_state(p, inp, variant=variant, theta0=theta0)
    y0 = {k: getattr(st0, k) for k in CONT}

    def rhs(t, y, args):
        pp, ii = args
        dy, _ = state_rates(pp, y, ii.u_h(t), channel_to_muscles(pp, ii.e_a(t)), ii.M_e(t)[0], jnp.zeros(3),
                            variant)
        return {k: dy[k] for k in CONT}

    sol = jax.jit(lambda y, a: dfx.diffeqsolve(
        dfx.ODETerm(rhs), dfx.Kvaerno5(), 0.0, duration, 1e-5, y, args=a, saveat=dfx.SaveAt(ts=tr.t),
        stepsize_controller=dfx.PIDController(rtol=1e-10, atol=1e-12), max_steps=100_000))(y0, (p, inp))
    assert sol.result == dfx.RESULTS.successful
    return tr, sol


def test_rk4_matches_diffrax_kvaerno5_simplified(p_nodelay, theta_eq02):
    tr, sol = _diffrax_vs_rk4(p_nodelay, "simplified", theta_eq02)
    err = np.max(np.abs(np.asarray(sol.ys["theta"]) - np.asarray(tr.theta)))
    assert np.ptp(np.asarray(tr.theta)) > 0.01  # a real tremor oscillation
    assert err < TOL_THETA, err
    np.testing.assert_allclose(sol.ys["omega"], tr.omega, atol=1e-5)


@pytest.mark.slow
def test_rk4_matches_diffrax_kvaerno5_full_delay_free(p_nodelay, theta_eq02):
    tr, sol = _diffrax_vs_rk4(p_nodelay, "full", theta_eq02)
    err = np.max(np.abs(np.asarray(sol.ys["theta"]) - np.asarray(tr.theta)))
    assert np.ptp(np.asarray(tr.theta)) > 0.01
    assert err < TOL_THETA, err
    np.testing.assert_allclose(sol.ys["l_m"], tr.l_m, atol=1e-7)
