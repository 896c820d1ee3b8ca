"""Simulation: the three variants, rest = equilibrium, eq. (1) bookkeeping, vmap == loop, exact delay.

All full-model runs share one compiled program (conftest: ``SIM``, float ``theta0``,
``canonical_inputs``).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import N_BUFFER3, SIM, canonical_inputs

import wristjax as wj
from wristjax.physics.muscle import rigid_fibre_length


@pytest.fixture(scope="module")
def runs(p3, theta_eq02):
    inp = canonical_inputs(e_af=0.2, e_ae=0.2, amp=0.1, freq=5.0)
    return {v: wj.simulate(p3, inp, **SIM, variant=v, theta0=theta_eq02) for v in ("full", "simplified", "no_muscle")}


def test_trajectory_shapes_and_finiteness(runs):
    T = int(round(SIM["duration"] / SIM["dt"])) + 1
    for v, tr in runs.items():
        assert tr.t.shape == (T,) and tr.theta.shape == (T,) and tr.omega.shape == (T,), v
        for k in ("e_n", "e_at", "e_a", "e_m", "a", "l_m", "l_if", "a_if", "eps_t", "eps_if", "u_rf", "F", "moment"):
            assert getattr(tr, k).shape == (T, 3), (v, k)
        assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(tr)), v
        np.testing.assert_allclose(tr.t, np.arange(T) * SIM["dt"], atol=1e-12)


def test_variants_differ_as_built(runs, p3):
    full, simp, none = runs["full"], runs["simplified"], runs["no_muscle"]
    # no muscle: passive joint only
    assert np.all(np.asarray(none.F) == 0) and np.all(np.asarray(none.M_muscle) == 0)
    # simplified: rigid tendon, no spindle feedback
    assert np.all(np.asarray(simp.eps_t) == 0) and np.all(np.asarray(simp.u_rf) == 0)
    rigid = jax.vmap(lambda th: jax.vmap(rigid_fibre_length, in_axes=(None, 0))(th, p3.muscles))(simp.theta)
    np.testing.assert_allclose(simp.l_m, rigid, rtol=1e-12)
    # full: compliant tendon carries the force
    assert np.all(np.asarray(full.eps_t) > 0)
    # FES excitation reaches the muscles by channel: FCR <- e_af, ECRL/ECRB <- e_ae
    np.testing.assert_allclose(full.e_a, 0.2, rtol=1e-12)
    # co-contraction attenuates the tremor compared with the passive joint
    amp = {v: np.ptp(np.asarray(tr.theta)[500:]) for v, tr in runs.items()}
    assert amp["full"] < 0.5 * amp["no_muscle"] and amp["simplified"] < 0.5 * amp["no_muscle"]


def test_joint_equation_bookkeeping(runs, p3):
    """Moments add up as eq. (1) says, and J dω/dt matches the moment sum (central differences)."""
    for v, tr in runs.items():
        np.testing.assert_allclose(tr.M_muscle, np.sum(np.asarray(tr.moment), axis=1), atol=1e-12)
        np.testing.assert_allclose(np.asarray(tr.M_mtf) - np.asarray(tr.M_mte), tr.M_muscle, atol=1e-12)
        assert np.all(np.asarray(tr.M_mtf) >= 0) and np.all(np.asarray(tr.M_mte) >= 0)
        net = np.asarray(tr.M_muscle - tr.M_p + tr.M_g + tr.M_e)
        om = np.asarray(tr.omega)
        acc_fd = (om[2:] - om[:-2]) / (2 * SIM["dt"])
        acc = net[1:-1] / float(p3.joint.J)
        assert np.max(np.abs(acc_fd - acc)) < 1e-3 * np.max(np.abs(acc)), v
        np.testing.assert_allclose(tr.M_e, 0.1 * np.sin(2 * np.pi * 5.0 * np.asarray(tr.t)), atol=1e-12)


def test_release_equilibrium_is_a_rest_state(p3, theta_eq02):
    """Started at the static equilibrium with no tremor, the full model stays there (statics == dynamics)."""
    tr = wj.simulate(p3, canonical_inputs(e_af=0.2, e_ae=0.2, amp=0.0), **SIM, theta0=theta_eq02)
    assert np.max(np.abs(np.asarray(tr.theta) - theta_eq02)) < 1e-9
    assert np.max(np.abs(np.asarray(tr.omega))) < 1e-7
    assert np.max(np.abs(np.diff(np.asarray(tr.l_m), axis=0))) < 1e-10


def _batch_cases(p3):
    # the third case's spindles are taut (u_gamma > 0): its delayed reflex fires throughout
    scales = [(1.0, 18.0, 0.0029, 0.2, 0.10, 0.0), (1.2, 10.0, 0.0035, 0.3, 0.05, 0.0),
              (0.8, 25.0, 0.0025, 0.1, 0.15, 0.05)]
    ps, ins = [], []
    for f0s, krfs, J, e, amp, ug in scales:
        ps.append(p3.replace(F0=np.asarray(p3.muscles.F0) * f0s, k_rfs=krfs, J=J, u_gamma=ug))
        ins.append(canonical_inputs(e_af=e, e_ae=0.2, amp=amp, freq=6.0))
    return ps, ins


def _batched(p3, theta_eq02, vectorize):
    ps, ins = _batch_cases(p3)
    stack = lambda xs: jax.tree.map(lambda *a: jnp.stack(a), *xs)  # noqa: E731
    bp, bi = stack(ps), stack(ins)
    return ps, ins, jax.vmap(lambda p, i: wj.simulate(p, i, **SIM, theta0=theta_eq02, n_buffer=N_BUFFER3,
                                                      vectorize=vectorize))(bp, bi)


@pytest.fixture(scope="module")
def batched_default(p3, theta_eq02):
    return _batched(p3, theta_eq02, "muscles")


def test_vmap_over_params_and_inputs_equals_loop(batched_default, p3, theta_eq02):
    ps, ins, batched = batched_default
    assert batched.theta.shape == (3, int(round(SIM["duration"] / SIM["dt"])) + 1)
    for b, (p, i) in enumerate(zip(ps, ins, strict=True)):
        tr = wj.simulate(p, i, **SIM, theta0=theta_eq02)
        for name in ("theta", "omega", "l_m", "F", "u_rf", "e_n"):
            np.testing.assert_allclose(getattr(batched, name)[b], getattr(tr, name), rtol=1e-9, atol=1e-12,
                                       err_msg=f"case {b}, {name}")
    # the cases really differ (the test would catch a batch that ignored its axis)
    assert np.ptp(np.asarray(batched.theta[:, -1])) > 1e-3


def test_vectorize_batch_is_the_same_simulation(batched_default, p3, theta_eq02):
    """``vectorize="batch"`` (each muscle its own array inside the RK4 stages, for batched runs) computes
    the same trajectories as the default layout, every output field, with the reflex firing."""
    _, _, ref = batched_default
    _, _, new = _batched(p3, theta_eq02, "batch")
    assert float(np.max(np.asarray(ref.u_rf))) > 1e-4  # the delayed reflex is part of what is compared
    for name, a, b in zip(ref.__dataclass_fields__, jax.tree.leaves(ref), jax.tree.leaves(new), strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12, err_msg=name)
    with pytest.raises(ValueError, match="vectorize"):
        wj.simulate(p3, canonical_inputs(), **SIM, theta0=theta_eq02, vectorize="muscle")


# --------------------------------------------------------------------------- delay exactness
def _recover_u_n(e_n, T_en, dt):
    """u_n held over each step, recovered exactly from RK4 on ė_n = (u_n - e_n)/T_en (u_n constant per step)."""
    z = -dt / T_en
    R = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24  # RK4 stability polynomial: e_{k+1} = u + (e_k - u) R
    return (e_n[1:] - e_n[:-1] * R) / (1 - R)


def test_reflex_enters_u_n_exactly_tau_d_later(p3, theta_eq02):
    """A stretch pulse (M_e) changes each spindle's output; the change enters u_n exactly n_d = τ_d/dt steps later.

    u_h = 0, so u_n is the delayed reflex alone, and it is recovered exactly from the e_n trace.  The
    fibres rest below their spindles' threshold (l_m ≈ 0.76-0.98; a slack spindle stays silent until
    l_m > 1, MODEL.md §8), so a fusimotor background u_gamma = 0.05 makes every spindle taut at rest.
    The extensors (τ_d = 28.6 ms = 143 steps) respond to a flexing pulse at 20-40 ms, FCR (25.8 ms =
    129 steps) to an extending pulse at 100-120 ms.  (θ0 is the u_gamma = 0 equilibrium, so the wrist
    also settles a little: whatever its cause, every change of a spindle's output must reach u_n exactly
    n_d steps later.)
    """
    s = np.zeros(41)
    s[4:8], s[20:24] = 1.2, -2.0
    p = p3.replace(u_gamma=0.05)
    tr = wj.simulate(p, canonical_inputs(e_af=0.2, e_ae=0.2, amp=0.0, samples=s), **SIM, theta0=theta_eq02)
    dt = SIM["dt"]
    u_rf, e_n = np.asarray(tr.u_rf), np.asarray(tr.e_n)
    assert np.all(u_rf[0] > 1e-3)  # every spindle taut at rest: the buffer starts at the static reflex
    for m in range(3):
        nd = int(round(float(p.muscles.tau_d[m]) / dt))
        assert nd == {0: 129, 1: 143, 2: 143}[m]
        u_n = _recover_u_n(e_n[:, m], float(p.muscles.T_en[m]), dt)
        d_rf = u_rf[:, m] - u_rf[0, m]  # the response to the pulses (0 before them)
        j1 = int(np.argmax(np.abs(d_rf) > 1e-9))  # first sample with the spindle responding
        assert j1 > 0 and np.abs(d_rf).max() > 0.02
        d_n = u_n - u_rf[0, m]  # before the response arrives u_n is the rest output held in the buffer
        k1 = int(np.argmax(np.abs(d_n) > 1e-9))  # first step whose u_n departs from it (beyond round-off)
        assert np.all(np.abs(d_n[:k1]) < 1e-12)
        # the first step whose average output has changed is the step ending at sample j1 (or the next one)
        assert k1 - nd in (j1 - 1, j1), (m, k1, nd, j1)
        if m > 0:  # smooth extensor response: the whole pulse shape arrives at lag n_d, not n_d +- 1
            step_avg = 0.5 * (u_rf[:-1, m] + u_rf[1:, m])
            err = {lag: np.max(np.abs(u_n[lag:] - step_avg[: len(u_n) - lag])) for lag in (nd - 1, nd, nd + 1)}
            assert err[nd] < 0.1 * min(err[nd - 1], err[nd + 1]), err
            assert err[nd] < 0.01 * u_rf[:, m].max(), err


def test_float32_params_in_an_x64_session():
    """float32 parameters under x64 (a float32 throughput study): the inputs follow the params' dtype,
    the trajectory is float32 and within float32 accuracy of the float64 one."""
    p64 = wj.default_params()
    p32 = wj.default_params(dtype=jnp.float32)
    inp = wj.make_inputs(p64.n_muscles, e_af=0.2, e_ae=0.2, M_e=wj.sinusoid(0.1, 5.0))
    t64 = wj.simulate(p64, inp, duration=0.1)
    t32 = wj.simulate(p32, inp, duration=0.1)
    assert t32.theta.dtype == jnp.float32 and t64.theta.dtype == jnp.float64
    np.testing.assert_allclose(np.asarray(t32.theta), np.asarray(t64.theta), atol=1e-4)


def test_padding_muscles_change_nothing(p5):
    """One trajectory's muscles are padded to a multiple of 4 inside simulate (5 -> 8 here, copies of muscle 0
    with F0 = 0): the outputs have the 5 real muscles and equal the unpadded ``vectorize="batch"`` run."""
    inp = wj.make_inputs(5, e_af=0.2, e_ae=0.15, M_e=wj.sinusoid(0.1, 6.0))
    kw = dict(duration=0.05, dt=2e-4, theta0=0.05)
    padded, split = (wj.simulate(p5, inp, **kw, vectorize=v) for v in ("muscles", "batch"))
    assert padded.F.shape == (251, 5) and padded.moment.shape == (251, 5)
    assert np.ptp(np.asarray(padded.theta)) > 1e-3
    for name, a, b in zip(padded.__dataclass_fields__, jax.tree.leaves(padded), jax.tree.leaves(split), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12, err_msg=name)
