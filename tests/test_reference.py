"""wristjax against the independent NumPy/SciPy reference (benchmarks/reference_numpy.py).

Seeded random points over the valid range: steady-state force and moment of every
muscle, static net moment, release equilibrium angle, total static stiffness
(-d net/dθ by implicit differentiation vs the reference's central finite
difference with re-settled muscles), the ODE right-hand side at random states,
and a short reflex-free simulation against ``solve_ivp``.
"""

import jax

jax.config.update("jax_enable_x64", True)

import math  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import reference_numpy as R  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.model import channel_to_muscles, muscle_steady_states, net_moment_static, state_rates  # noqa: E402
from wristjax.statics import release_equilibrium  # noqa: E402

N = 20


@pytest.fixture(scope="module")
def setup():
    p = wj.default_params()
    return p, R.numpy_params(p)


@pytest.fixture(scope="module")
def points():
    rng = np.random.default_rng(20261213)
    th = rng.uniform(-1.2, 1.2, N)
    ef = rng.uniform(0.0, 1.0, N)
    ee = rng.uniform(0.0, 1.0, N)
    uh = rng.uniform(0.0, 0.3, N)
    uh[: N // 4] = 0.0  # passive spindles too
    ef[0], ee[0] = 0.0, 0.0  # the slack corner
    return th, ef, ee, uh


def _e(p, a, b):
    return channel_to_muscles(p, jnp.stack([a, b]))


@pytest.fixture(scope="module")
def jax_statics(setup, points):
    """One compiled call: steady states, net moment and d(net)/dθ (full), and the simplified ones."""
    p, _ = setup
    th, ef, ee, uh = points

    def one(t, a, b, u):
        e, uu = _e(p, a, b), jnp.full(3, u)
        net, dnet = jax.value_and_grad(lambda tt: net_moment_static(p, tt, e, uu, 0.0, "full"))(t)
        return dict(full=muscle_steady_states(p, t, e, uu, "full"), net_full=net, dnet=dnet,
                    simplified=muscle_steady_states(p, t, e, uu, "simplified"),
                    net_simplified=net_moment_static(p, t, e, uu, 0.0, "simplified"))

    return jax.jit(jax.vmap(one))(th, ef, ee, uh)


@pytest.mark.parametrize("variant", ["full", "simplified"])
def test_steady_state_and_net_moment(setup, points, jax_statics, variant):
    _, P = setup
    th, ef, ee, uh = points
    ss, nm = jax_statics[variant], jax_statics["net_" + variant]
    for k in range(N):
        for i, m in enumerate(P["muscles"]):
            e = ef[k] if m["channel"] == 0 else ee[k]
            s = R.steady_state_np(th[k], e, uh[k], m, variant)
            assert abs(s["F"] - float(ss["F"][k, i])) <= 1e-8 * (1.0 + abs(s["F"])), (k, i)
            assert abs(s["moment"] - float(ss["moment"][k, i])) <= 1e-9 * (1.0 + abs(s["moment"]))
            assert abs(s["a"] - float(ss["a"][k, i])) <= 1e-9
        ref = R.net_moment_np(th[k], ef[k], ee[k], uh[k], P, 0.0, variant)
        assert abs(ref - float(nm[k])) <= 1e-9 * (1.0 + abs(ref)), k


def test_release_equilibrium_matches_reference(setup, points):
    p, P = setup
    _, ef, ee, uh = points
    th_j, res_j, st_j = jax.jit(jax.vmap(lambda a, b, u: release_equilibrium(p, _e(p, a, b), jnp.full(3, u))))(
        ef, ee, uh)
    names = {0: "converged", 1: "at_flexion_limit", 2: "at_extension_limit"}
    for k in range(N):
        th_r, st_r = R.equilibrium_np(ef[k], ee[k], P, uh[k])
        assert names.get(int(st_j[k])) == st_r, k
        assert abs(th_r - float(th_j[k])) <= 1e-8, (k, th_r, float(th_j[k]))


def test_static_stiffness_matches_finite_difference(setup, points, jax_statics):
    """Total static stiffness -d net/dθ (implicit differentiation) vs the reference's central FD."""
    _, P = setup
    th, ef, ee, uh = points
    k_j = -np.asarray(jax_statics["dnet"])
    for k in range(8):
        k_r = R.stiffness_fd_np(th[k], ef[k], ee[k], P, uh[k])["k_total"]
        assert abs(k_r - k_j[k]) <= 1e-6 * (1.0 + abs(k_j[k])), (k, k_r, k_j[k])


@pytest.mark.parametrize("variant", ["full", "simplified"])
def test_rhs_matches_state_rates(setup, variant):
    p, P = setup
    rng = np.random.default_rng(7)
    f = jax.jit(lambda y, u, e, me: state_rates(p, y, u, e, me, jnp.zeros(3), variant)[0])
    for _ in range(10):
        y = np.concatenate([[rng.uniform(-1, 1), rng.uniform(-3, 3)], rng.uniform(0, 0.5, 3), rng.uniform(0, 1, 3),
                            rng.uniform(0.6, 1.3, 3), rng.uniform(0.6, 1.3, 3), rng.uniform(0, 0.3, 3)])
        ef, ee, uh, me = rng.uniform(0, 1), rng.uniform(0, 1), rng.uniform(0, 0.2), rng.uniform(-1, 1)
        names = ["theta", "omega", "e_n", "a", "l_m", "l_if", "a_if"]
        sl = [slice(0, 1), slice(1, 2)] + [slice(2 + 3 * i, 5 + 3 * i) for i in range(5)]
        yd = {n: jnp.asarray(y[s] if s.stop - s.start > 1 else y[s.start]) for n, s in zip(names, sl)}
        dy = f(yd, jnp.full(3, uh), _e(p, jnp.asarray(ef), jnp.asarray(ee)), me)
        dj = np.concatenate([np.atleast_1d(np.asarray(dy[n])) for n in names])
        dr = R.rhs_np(0.0, y, P, R.InputsNP(u_h=uh, e_af=ef, e_ae=ee, M_e=me), variant)
        n_cmp = 2 + 5 * 3 if variant == "full" else 2 + 2 * 3  # simplified: l_m, l_if, a_if unused
        np.testing.assert_allclose(dj[:n_cmp], dr[:n_cmp], rtol=1e-9, atol=1e-9)


@pytest.mark.slow  # ~13 s: compiles the full simulator
def test_short_simulation_matches_solve_ivp():
    """Reflex-free full model under a 5 Hz tremor moment, 0.2 s: RK4 (dt = 0.2 ms) vs LSODA."""
    p = wj.default_params().replace(k_rfs=0.0, k_rfd=0.0)
    P = R.numpy_params(p)
    A, f = 0.1, 5.0
    tr = wj.simulate(p, wj.make_inputs(3, e_af=0.2, e_ae=0.3, M_e=wj.sinusoid(A, f)), duration=0.2, theta0=0.0,
                     save_every=50)
    sol = R.simulate_np(P, R.InputsNP(e_af=0.2, e_ae=0.3, M_e=lambda t: A * math.sin(2 * math.pi * f * t)), 0.2,
                        theta0=0.0, t_eval=np.asarray(tr.t), rtol=1e-9, atol=1e-11)
    assert np.abs(np.asarray(tr.theta)).max() > 0.05  # the drive moves the wrist
    np.testing.assert_allclose(sol.y[0], np.asarray(tr.theta), atol=1e-7)
    np.testing.assert_allclose(sol.y[1], np.asarray(tr.omega), atol=1e-5)


# ------------------------------------------------------------ the delayed stretch reflex (MODEL.md §4/§8)
def _delayed_pair(p, e_af, e_ae, A, f, duration, save_every=5):
    """wristjax (RK4, ring buffer, default dt) and the reference's method of steps, from the same rest state."""
    P = R.numpy_params(p)
    tr = wj.simulate(p, wj.make_inputs(3, e_af=e_af, e_ae=e_ae, M_e=wj.sinusoid(A, f)), duration=duration,
                     save_every=save_every)
    _, y = R.simulate_delayed_np(P, R.InputsNP(e_af=e_af, e_ae=e_ae, M_e=lambda t: A * math.sin(2 * math.pi * f * t)),
                                 duration, float(tr.theta[0]), t_eval=np.asarray(tr.t), rtol=1e-10, atol=1e-12)
    return tr, y


def test_delayed_reflex_simulation_from_rest_matches_the_reference():
    """No FES, a 5 Hz tremor: ECRB (l_m ≈ 0.98 at rest) is stretched past its threshold and fires; FCR and
    ECRL rest slack at l_if = 1 and stay silent.  wristjax agrees with the reference's delay equation to
    the integrator's accuracy (measured 3.0e-5 rad / 4.5e-4 rad/s at dt = 0.2 ms over 0.6 s, 1.6e-5 at
    0.1 ms, 9e-7 at 0.05 ms: it converges to the reference)."""
    tr, y = _delayed_pair(wj.default_params(), 0.0, 0.0, 0.05, 5.0, 0.4)
    u = np.asarray(tr.u_rf)
    assert u[:, 2].max() > 0.1 and u[:, :2].max() == 0.0  # the reflex is exercised, by ECRB only
    np.testing.assert_array_equal(y[2 + 3 * 3:2 + 3 * 3 + 2, 0], 1.0)  # the reference rests FCR, ECRL at l_if = 1
    np.testing.assert_allclose(y[0], np.asarray(tr.theta), atol=1e-4)
    np.testing.assert_allclose(y[1], np.asarray(tr.omega), atol=2e-3)


@pytest.mark.slow  # ~40 s: 2.5 s and 6 s of the delay equation in the reference
def test_fig5_and_fig3_type_rates_match_the_reference_with_the_reflex_on():
    """The Fig. 5 point (full model, 0.2 N·m at 5 Hz on C0 at e_af = 0.2) and a Fig. 3-type recording
    (5 Hz extensor excitation bursts, co-contraction from 3 s, sampled at 100 Hz): θ amplitude and the
    angular rate agree with the independent delayed-reflex reference (which integrates with breaks at
    the input switches: this is what caught the held-input error fixed in ``dynamics._RK4_C_INPUT``)."""
    p = wj.default_params()
    tr, y = _delayed_pair(p, 0.2, 0.1353, 0.2, 5.0, 2.5)
    t = np.asarray(tr.t)
    a_jax = float(wj.harmonic_fit(tr.theta, tr.t, 5.0, t_start=1.0)[0])
    a_ref = float(wj.harmonic_fit(jnp.asarray(y[0]), tr.t, 5.0, t_start=1.0)[0])
    assert a_jax == pytest.approx(a_ref, rel=1e-4)
    np.testing.assert_allclose(y[1], np.asarray(tr.omega), atol=1e-4)
    # Fig. 3-type recording, excitation form of the protocol (held at 100 Hz as a recording's columns)
    fs, dur = 100.0, 6.0
    ts = np.arange(int(dur * fs) + 1) / fs
    burst = (np.mod(ts * 5.0 + 1e-9, 1.0) < 0.5).astype(float)
    cc = (ts >= 3.0 - 1e-12).astype(float)
    stim = {"excitation_flexor": 0.38 * cc, "excitation_extensor": np.clip(0.13 * burst + 0.28 * cc, 0, 1)}
    inp = wj.data.recording_inputs(3, stim, ts)
    tr = wj.simulate(p, inp, duration=dur, save_every=50)
    hold = lambda col: (lambda s: float(col[min(int(math.floor(s * fs + 1e-9)), len(col) - 1)]))  # noqa: E731
    breaks = ts[1:][np.diff(stim["excitation_extensor"]) != 0]
    _, y = R.simulate_delayed_np(R.numpy_params(p), R.InputsNP(e_af=hold(stim["excitation_flexor"]),
                                                              e_ae=hold(stim["excitation_extensor"])),
                                 dur, float(tr.theta[0]), breaks=breaks, t_eval=np.asarray(tr.t), rtol=1e-10,
                                 atol=1e-12)
    om = np.asarray(tr.omega)
    assert np.std(om[np.asarray(tr.t) < 3.0]) > 0.3  # the bursts make a tremor
    # measured: 9.4e-5 rad/s rms (4.5e-5 at dt = 0.1 ms) on a rate of 1.5 rad/s rms
    assert np.sqrt(np.mean((y[1] - om) ** 2)) < 2e-4
