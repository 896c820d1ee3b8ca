"""Tests of wristjax.tremor: drives, metrics, linear check, batched maps, determinism (issue 4)."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax import tremor as T  # noqa: E402


@pytest.fixture(scope="module")
def params():
    return wj.default_params()


# ---------------------------------------------------------------------------------------
# metrics on synthetic signals
# ---------------------------------------------------------------------------------------
_fit = jax.jit(wj.signal.harmonic_fit, static_argnames=())
_domf = jax.jit(wj.signal.dominant_frequency)


def test_harmonic_fit_recovers_random_sinusoids():
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 3.0, 1e-3)
    for _ in range(8):
        A, f, ph, c = rng.uniform(0.01, 1.0), rng.uniform(2.0, 15.0), rng.uniform(-np.pi, np.pi), rng.normal()
        x = c + A * np.sin(2 * np.pi * f * t + ph)
        a_hat, ph_hat, c_hat = _fit(jnp.asarray(x), jnp.asarray(t), f, t_start=0.8)
        assert abs(float(a_hat) - A) < 1e-9 * max(1.0, A)
        assert abs(float(wj.signal.wrap_phase(ph_hat - ph))) < 1e-8
        assert abs(float(c_hat) - c) < 1e-9


def test_harmonic_fit_rejects_other_frequencies_over_whole_periods():
    # a second tone at an integer multiple of the analysis frequency is orthogonal over whole periods
    t = np.arange(0.0, 2.0, 5e-4)
    x = 0.1 * np.sin(2 * np.pi * 5.0 * t) + 0.05 * np.cos(2 * np.pi * 10.0 * t)
    a_hat, ph_hat, _ = _fit(jnp.asarray(x), jnp.asarray(t), 5.0, t_start=0.3)
    assert abs(float(a_hat) - 0.1) < 1e-4
    assert abs(float(ph_hat)) < 1e-3


def test_harmonic_fit_nan_when_window_shorter_than_a_period():
    t = np.arange(0.0, 1.0, 1e-3)
    a, _, _ = _fit(jnp.sin(2 * np.pi * 2 * t), jnp.asarray(t), 2.0, t_start=0.6)
    assert np.isnan(float(a))


def test_dominant_frequency_within_resolution():
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 2.5, 1e-3)
    span = 2.5 - 0.5
    for _ in range(6):
        f = rng.uniform(3.0, 12.0)
        x = 0.3 + np.sin(2 * np.pi * f * t + rng.uniform(0, 6)) + 0.01 * rng.normal(size=t.size)
        f_hat = float(_domf(jnp.asarray(x), jnp.asarray(t), t_start=0.5))
        # spectral resolution of the window is 1/span = 0.5 Hz; interpolation does far better
        assert abs(f_hat - f) < 0.05 / span, (f, f_hat)


def test_rms_of_sinusoid():
    t = np.arange(0.0, 2.0, 1e-3)
    r = wj.signal.rms(2.0 + 0.3 * np.sin(2 * np.pi * 5 * t), t, t_start=0.0)
    assert abs(float(r) - 0.3 / np.sqrt(2)) < 1e-4


def test_metrics_are_differentiable_and_match_finite_differences():
    t = jnp.arange(0.0, 2.0, 1e-3)

    def amp(p):
        A, f, ph = p
        x = 0.2 + A * jnp.sin(2 * jnp.pi * f * t + ph) + 0.1 * A * jnp.sin(2 * jnp.pi * 2.3 * f * t)
        m = T.tremor_metrics(t, x, jnp.gradient(x, t), 5.0, t_start=0.5, drive_phase=0.1)
        return jnp.stack([m.theta_amplitude, m.theta_phase, m.omega_amplitude, m.theta_rms, m.dominant_frequency])

    p0 = jnp.asarray([0.07, 5.13, 0.4])
    J = jax.jit(jax.jacfwd(amp))(p0)
    assert np.all(np.isfinite(np.asarray(J)))
    h = 1e-6
    f = jax.jit(amp)
    for i in range(3):
        e = jnp.zeros(3).at[i].set(h)
        fd = (f(p0 + e) - f(p0 - e)) / (2 * h)
        np.testing.assert_allclose(np.asarray(J[:, i]), np.asarray(fd), rtol=1e-5, atol=1e-7)
    # reverse mode too (gradient of a scalar loss)
    g = jax.grad(lambda p: amp(p)[0])(p0)
    np.testing.assert_allclose(np.asarray(g), np.asarray(J[0]), rtol=1e-10, atol=1e-12)


def test_attenuation_ratio():
    assert float(T.attenuation_ratio(0.5, 2.0)) == 0.25


# ---------------------------------------------------------------------------------------
# drives
# ---------------------------------------------------------------------------------------
def test_random_tremor_is_deterministic_and_band_limited():
    kw = dict(duration=8.0, amplitude=0.2, frequency=6.0, amplitude_drift=0.3, frequency_drift=0.5,
              drift_bandwidth=0.5)
    fn = jax.jit(lambda k: T.random_tremor_components(k, **kw))
    a = fn(jax.random.PRNGKey(3))
    b = fn(jax.random.PRNGKey(3))
    c = fn(jax.random.PRNGKey(4))
    np.testing.assert_array_equal(np.asarray(a["M_e"]), np.asarray(b["M_e"]))
    assert np.max(np.abs(np.asarray(a["M_e"]) - np.asarray(c["M_e"]))) > 1e-3
    A, f = np.asarray(a["amplitude"]), np.asarray(a["frequency"])
    assert A.min() >= 0.2 * 0.7 - 1e-12 and A.max() <= 0.2 * 1.3 + 1e-12
    assert f.min() >= 5.5 - 1e-12 and f.max() <= 6.5 + 1e-12
    assert np.ptp(f) > 0.05 and np.ptp(A) > 0.01  # it does drift
    # band-limited: the power lies within f ± (δf + B + window leakage)
    x = np.asarray(a["M_e"])
    P = np.abs(np.fft.rfft(x * np.hanning(x.size))) ** 2
    fr = np.fft.rfftfreq(x.size, 1e-3)
    inside = (fr > 6.0 - 1.5) & (fr < 6.0 + 1.5)
    assert P[inside].sum() / P.sum() > 0.999
    # the Signal reproduces the samples; vmapped keys give the individual signals
    sig = T.random_tremor(jax.random.PRNGKey(3), **kw)
    tt = jnp.asarray([0.0, 1.234, 7.5])
    np.testing.assert_allclose(np.asarray(jax.vmap(sig)(tt))[:, 0], np.interp(tt, np.asarray(a["t"]), x), atol=1e-12)
    keys = jax.random.split(jax.random.PRNGKey(9), 3)
    sigs = jax.vmap(lambda k: T.random_tremor(k, **kw))(keys)
    np.testing.assert_array_equal(np.asarray(sigs.samples[1]), np.asarray(T.random_tremor(keys[1], **kw).samples))


def test_fes_tremor_pulses_gate_and_errors():
    p = T.fes_tremor_pulses(5.0, duration=1.0, burst_amplitude=0.02, duty=0.5, t_on=0.2)
    on = p["on"]
    # extensor channel gated: on in the first half of each 0.2 s period after t_on, off before t_on
    for t, expect in ((0.1, 0.0), (0.25, 1.0), (0.35, 0.0), (0.45, 1.0), (0.59, 0.0)):
        assert float(on(t)[1]) == expect, t
    assert float(on(0.25)[0]) == 0.0  # flexor channel off (no other amplitude)
    assert p["amplitude"] == [0.0, 0.02]
    inp = wj.make_inputs(3, pulses=p)  # accepted by make_inputs
    assert inp.pulses is not None
    with pytest.raises(ValueError, match="duty"):
        T.fes_tremor_pulses(5.0, duration=1.0, duty=1.5)
    with pytest.raises(ValueError, match="channel"):
        T.fes_tremor_pulses(5.0, duration=1.0, channel=2)
    with pytest.raises(ValueError, match="tremor_frequency"):
        T.fes_tremor_pulses(-1.0, duration=1.0)


def test_random_tremor_drives_batched_simulations(params):
    # a batch of random tremors (one per key) in one vmapped simulation equals the individual ones
    kw = dict(duration=1.0, amplitude=0.2, frequency=5.0)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)

    def run(k):
        inp = wj.make_inputs(params.n_muscles, M_e=T.random_tremor(k, **kw))
        return wj.simulate(params, inp, duration=1.0, variant="reduced", reduced_stiffness=1.0, save_every=10).theta

    batched = jax.vmap(run)(keys)
    np.testing.assert_allclose(np.asarray(batched[2]), np.asarray(run(keys[2])), rtol=0, atol=1e-14)
    assert float(jnp.max(jnp.abs(batched[0] - batched[1]))) > 1e-4


def test_fes_induced_tremor_oscillates_at_the_burst_frequency(params):
    # Fig. 3 protocol on the simplified model: extensor bursts at 6 Hz make the wrist tremble at 6 Hz;
    # adding FCR/ECR co-contraction reduces the angular-rate amplitude
    f = 6.0
    pulses = T.fes_tremor_pulses(f, duration=1.3, burst_amplitude=0.025)
    out = []
    for e in (0.0, 0.3):
        inp = wj.make_inputs(params.n_muscles, e_af=e, e_ae=0.7 * e, pulses=pulses)
        tr = wj.simulate(params, inp, duration=1.2, variant="simplified", save_every=5, theta0=0.0)
        out.append(T.tremor_metrics(tr.t, tr.theta, tr.omega, f, t_start=0.4))
    assert abs(float(out[0].dominant_frequency) - f) < 0.2
    assert float(out[0].omega_amplitude) > 0.05
    assert float(out[1].omega_amplitude) < 0.8 * float(out[0].omega_amplitude)


# ---------------------------------------------------------------------------------------
# linear check: the muscles replaced by a linear spring (reduced model), linear M_p
# ---------------------------------------------------------------------------------------
def _analytic(A, f, k, b, J):
    w = 2 * np.pi * f
    H = 1.0 / (k - J * w**2 + 1j * b * w)
    return A * abs(H), np.angle(H)


def test_linear_spring_damper_matches_forced_oscillator(params):
    p = params.replace(k_pg_f=0.0, k_pg_e=0.0)  # M_p = k_p θ + b_p θ̇: linear joint
    J, k_p, b_p = float(p.joint.J), float(p.joint.k_p), float(p.joint.b_p)
    k_c = 1.3
    fn = jax.jit(lambda f: T.tremor_metrics(*_sim_reduced(p, f, k_c), f, t_start=3.0))
    for f in (3.0, 7.5):
        m = fn(f)
        amp, ph = _analytic(0.2, f, k_p + k_c, b_p, J)
        assert abs(float(m.theta_amplitude) / amp - 1) < 2e-4, (f, float(m.theta_amplitude), amp)
        assert abs(float(wj.signal.wrap_phase(m.theta_phase - ph))) < 2e-3
        assert abs(float(m.omega_amplitude) / (amp * 2 * np.pi * f) - 1) < 2e-4


def _sim_reduced(p, f, k_c):
    inp = wj.make_inputs(p.n_muscles, M_e=wj.sinusoid(0.2, f))
    tr = wj.simulate(p, inp, duration=4.5, variant="reduced", reduced_stiffness=k_c, save_every=5)
    return tr.t, tr.theta, tr.omega


def test_no_muscle_linear_joint_matches_forced_oscillator(params):
    # more damping, still underdamped (ζ ≈ 0.68): the transient decays as exp(-b t / 2J) ≈ exp(-6.9 t)
    p = params.replace(k_pg_f=0.0, k_pg_e=0.0, b_p=0.04)
    J, k_p, b_p = float(p.joint.J), float(p.joint.k_p), float(p.joint.b_p)
    f = 5.0
    inp = wj.make_inputs(p.n_muscles, M_e=wj.sinusoid(0.2, f))
    tr = wj.simulate(p, inp, duration=2.6, variant="no_muscle", save_every=5)
    m = T.tremor_metrics(tr.t, tr.theta, tr.omega, f, t_start=1.6)
    amp, ph = _analytic(0.2, f, k_p, b_p, J)
    assert abs(float(m.theta_amplitude) / amp - 1) < 1e-3
    assert abs(float(wj.signal.wrap_phase(m.theta_phase - ph))) < 2e-3


# ---------------------------------------------------------------------------------------
# batched attenuation map == individual simulations
# ---------------------------------------------------------------------------------------
_CURVE = dict(u_c0=np.array([0.0, 1.0]), e_af=np.array([0.05, 0.45]), e_ae=np.array([0.03, 0.30]),
              k_c=np.array([0.3, 2.0]), source="test curve")


def test_attenuation_map_equals_individual_simulations(params):
    u, fr = np.array([0.25, 0.9]), np.array([4.0, 9.0])
    kw = dict(duration=1.0, t_transient=0.5, save_every=10)
    amap = T.attenuation_map(params, u_c0=u, frequencies=fr, amplitude=0.2, variants=("simplified", "reduced"),
                             curve=_CURVE, **kw)
    assert amap.metrics["simplified"].theta_amplitude.shape == (2, 2)
    assert np.all(amap.ok["simplified"]) and np.all(amap.ok["reduced"])
    # the simplified muscles attenuate (force-velocity damping), more with more co-contraction
    assert np.all(amap.attenuation["simplified"] < 1.0)
    assert np.all(amap.attenuation["simplified"][1] < amap.attenuation["simplified"][0])
    # the reduced model is a pure spring: above the joint's resonance a small k_c brings the resonance
    # closer to the drive and AMPLIFIES the tremor (ratio > 1) at 4 Hz for k_c = 0.74 N·m/rad
    assert amap.attenuation["reduced"][0, 0] > 1.0
    # individual simulations at sampled points, through the plain public API
    e_af, e_ae, k_c = (np.interp(u, _CURVE["u_c0"], _CURVE[k]) for k in ("e_af", "e_ae", "k_c"))
    for i, j in ((0, 1), (1, 0)):
        inp = wj.make_inputs(params.n_muscles, e_af=float(e_af[i]), e_ae=float(e_ae[i]),
                             M_e=wj.sinusoid(0.2, float(fr[j])))
        for v in ("simplified", "reduced"):
            tr = wj.simulate(params, inp, duration=1.0, variant=v, save_every=10,
                             reduced_stiffness=float(k_c[i]) if v == "reduced" else None)
            m = T.tremor_metrics(tr.t, tr.theta, tr.omega, float(fr[j]), t_start=0.5)
            assert abs(float(m.theta_amplitude) - amap.metrics[v].theta_amplitude[i, j]) < 1e-10
            assert abs(float(m.omega_amplitude) - amap.metrics[v].omega_amplitude[i, j]) < 1e-9
        tr0 = wj.simulate(params, inp, duration=1.0, variant="no_muscle", save_every=10)
        m0 = T.tremor_metrics(tr0.t, tr0.theta, tr0.omega, float(fr[j]), t_start=0.5)
        assert abs(float(m0.theta_amplitude) - amap.reference.theta_amplitude[j]) < 1e-10
    cols = amap.to_columns()
    assert len(cols["u_c0"]) == 2 * 2 * 2


def test_bad_arguments_name_the_argument(params):
    with pytest.raises(ValueError, match="frequencies"):
        T.attenuation_map(params, u_c0=[0.5], frequencies=[-1.0], curve=_CURVE)
    with pytest.raises(ValueError, match="variants"):
        T.attenuation_map(params, u_c0=[0.5], frequencies=[5.0], variants=("nope",), curve=_CURVE)
    with pytest.raises(ValueError, match="u_c0"):
        T.attenuation_map(params, u_c0=[1.5], frequencies=[5.0], curve=_CURVE, variants=("reduced",))
    with pytest.raises(ValueError, match="variants"):
        T.fig5_comparison(params, e_af=0.2, e_ae=0.1, variants=("bogus",))
    with pytest.raises(ValueError, match="t_transient"):
        T.fig5_comparison(params, e_af=0.2, e_ae=0.1, duration=1.0, t_transient=2.0)


def test_study_config_errors_name_the_field(tmp_path):
    from wristjax.commands.tremor import load_config

    from pathlib import Path

    cfg = load_config(Path(__file__).resolve().parents[1] / "sweeps" / "tremor.toml")  # the shipped study file
    assert cfg["drive"]["frequency"] == 5.0 and cfg["maps"]["u_c0"]["num"] == 11
    quick = load_config(None, quick=True)
    assert quick["mechanisms"]["enabled"] is False
    bad = tmp_path / "bad.toml"
    bad.write_text("[maps]\nfrequncies = [1.0]\n")
    with pytest.raises(ValueError, match="maps.frequncies"):
        load_config(bad)
    bad.write_text("[nosuch]\nx = 1\n")
    with pytest.raises(ValueError, match="nosuch"):
        load_config(bad)
    bad.write_text("[fig5]\nduration = 'long'\n")
    with pytest.raises(ValueError, match="fig5.duration"):
        load_config(bad)


# ---------------------------------------------------------------------------------------
# heavier checks on the full model (compile ~1 min each)
# ---------------------------------------------------------------------------------------
@pytest.mark.slow
def test_zero_torque_point_balances_the_full_model(params):
    for e_af in (0.1, 0.4):
        e_ae, res, valid = wj.zero_torque_point(params, e_af)
        assert bool(valid) and float(res) < 1e-7
        e = wj.model.channel_to_muscles(params, jnp.asarray([e_af, float(e_ae)]))
        m = wj.net_moment_static(params, 0.0, e, jnp.zeros(3), 0.0, "full")
        assert abs(float(m)) < 1e-7


@pytest.mark.slow
def test_full_model_map_equals_individual_and_fig5_findings(params):
    u, fr = np.array([0.3]), np.array([5.0, 8.0])
    amap = T.attenuation_map(params, u_c0=u, frequencies=fr, variants=("full",), curve=_CURVE, duration=1.2,
                             t_transient=0.6)
    e_af, e_ae = (float(np.interp(0.3, _CURVE["u_c0"], _CURVE[k])) for k in ("e_af", "e_ae"))
    inp = wj.make_inputs(3, e_af=e_af, e_ae=e_ae, M_e=wj.sinusoid(0.2, 8.0))
    tr = wj.simulate(params, inp, duration=1.2, variant="full", save_every=10)
    m = T.tremor_metrics(tr.t, tr.theta, tr.omega, 8.0, t_start=0.6)
    assert abs(float(m.theta_amplitude) - amap.metrics["full"].theta_amplitude[0, 1]) < 1e-10
    r = T.fig5_comparison(params, e_af=0.2, duration=2.0, t_transient=1.0)
    a = {v: float(x.theta_amplitude) for v, x in r.metrics.items()}
    assert a["no_muscle"] > a["full"] and a["no_muscle"] > a["simplified"]  # finding (a)
    assert abs(r.theta_eq["full"]) < 1e-8  # on the zero-torque curve
