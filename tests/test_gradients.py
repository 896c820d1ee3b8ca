"""Gradients of a simulation output w.r.t. parameters match central finite differences (float64).

Parameters: a curve shape (l_sh, eq. (4)), FCR's F0, the static reflex gain k_rfs
(eq. (12)) and the hand inertia J (eq. (1)).  Output: θ(t) every 20 ms of a 0.2 s
co-contraction + 5 Hz tremor run of the full model (compliant tendon, spindle,
delayed reflex).

"Away from non-smooth points" (MODEL.md §9) is arranged by the parameter point, not
by luck: T_act = T_deact (no activation/deactivation switch), v_shl = (v_ml - 1)/(1 + v_sh)
(f_v is C¹ at v = 0), a fusimotor background u_gamma = 0.2 and k_rfd = 0.5 (every spindle
stays taut and the reflex output stays > 0, so neither its clip nor the slack branch
is ever hit); the asserts below check that this holds along the run.  The forward
runs for the finite differences reuse the shared compiled simulation (conftest).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import N_BUFFER3, SIM, canonical_inputs

import wristjax as wj

NAMES = ("l_sh", "F0[FCR]", "k_rfs", "J")


@pytest.fixture(scope="module")
def setup(p3, theta_eq02):
    base = p3.replace(T_act=0.02, T_deact=0.02, v_shl=0.32, u_gamma=0.2, k_rfd=0.5)
    inp = canonical_inputs(e_af=0.2, e_ae=0.2, amp=0.1, freq=5.0)

    def build(x):
        return base.replace(l_sh=x[0], F0=base.muscles.F0.at[0].set(x[1]), k_rfs=x[2], J=x[3])

    def run(x):
        return wj.simulate(build(x), inp, **SIM, theta0=theta_eq02, n_buffer=N_BUFFER3)

    x0 = np.array([0.45, 407.9, 18.0, 0.0029])
    return run, x0


def test_run_is_away_from_nonsmooth_points(setup):
    run, x0 = setup
    tr = run(jnp.asarray(x0))
    assert np.min(np.asarray(tr.eps_if)) > 0.01  # spindles taut throughout
    assert np.min(np.asarray(tr.u_rf)) > 0.1  # reflex output never clipped
    assert 0.05 < np.min(np.asarray(tr.e_m)) and np.max(np.asarray(tr.e_m)) < 0.99  # no saturation
    assert np.ptp(np.asarray(tr.theta)) > 0.02  # and the wrist actually moves


def test_simulation_gradients_match_central_differences(setup):
    run, x0 = setup

    def out(x):
        return run(x).theta[::100]

    jac = np.asarray(jax.jacfwd(out)(jnp.asarray(x0)))  # (11, 4)
    assert np.all(np.abs(jac[-1]) > 1e-4)  # every parameter matters for the output
    for i, name in enumerate(NAMES):
        h = 1e-5 * x0[i]
        e = np.zeros(4)
        e[i] = h
        fd = (np.asarray(out(jnp.asarray(x0 + e))) - np.asarray(out(jnp.asarray(x0 - e)))) / (2 * h)
        scale = np.max(np.abs(fd))
        np.testing.assert_allclose(jac[:, i], fd, rtol=0, atol=1e-6 * scale, err_msg=name)


@pytest.mark.slow  # one reverse-mode compilation of a 2.5 s full-model run (~40 s quiet)
def test_default_model_long_run_gradients_match_fd():
    """Default parameters (spindles switching slack/taut, reflex clipping): the gradient of the
    steady tremor RMS over a 2.5 s run matches central differences.  (Before the exact reflex step
    average and the slack-muscle derivative fix, AD and FD parted after ≈ 0.3 s.)"""
    p = wj.default_params()
    inp = wj.make_inputs(3, e_af=0.2, e_ae=0.1353, M_e=wj.sinusoid(0.2, 5.0))

    def rms(x):
        q = p.replace(l_ts=p.muscles.l_ts * x[0], F0=p.muscles.F0 * x[1], J=x[2])
        th = wj.simulate(q, inp, duration=2.5, save_every=10, n_buffer=N_BUFFER3).theta[500:]
        return jnp.sqrt(jnp.mean((th - th.mean()) ** 2))

    x0 = np.array([1.0, 1.0, float(p.joint.J)])
    g = np.asarray(jax.jit(jax.grad(rms))(jnp.asarray(x0)))
    f = jax.jit(rms)
    for i, h in enumerate((1e-6, 1e-5, 1e-8)):
        e = np.zeros(3)
        e[i] = h
        fd = (float(f(jnp.asarray(x0 + e))) - float(f(jnp.asarray(x0 - e)))) / (2 * h)
        assert g[i] == pytest.approx(fd, rel=1e-6), (i, g[i], fd)  # measured: 5e-10 .. 6e-9 relative
        assert abs(fd) > 1e-3
