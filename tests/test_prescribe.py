"""FES co-contraction prescription (issue 14 item 6): the linear prediction against a simulation under a
stochastic drive, an independent recomputation of the chosen point, the recruitment inversion, the
uncertainty band, warnings and bad inputs.  The simplified variant keeps compile times short; the
full model's prescription runs in the CLI test on a real trace and in benchmarks/results."""

from __future__ import annotations

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.prescription import (  # noqa: E402
    channel_excitation,
    drive_from_episodes,
    prescribe,
    pulse_amplitudes,
    simulated_reduction,
)
from wristjax.signal import bandpass  # noqa: E402

P = wj.default_params()
DRIVE = wj.TremorDrive(f0=5.0, half_width=0.5, rms=0.005)  # small: the linear regime
VARIANT = "simplified"
KW = dict(variant=VARIANT, n_u=11, n_freq=61)


@pytest.fixture(scope="module")
def pres():
    return prescribe(P, DRIVE, **KW)


def test_prediction_matches_a_simulated_stochastic_drive(pres):
    """Linear prediction vs the simulated tremor-band rate rms under one drive realisation.

    Both conditions (no FES, the prescribed co-activation) see the same realisation (30 s, 1 ms
    samples), so the ratio's sampling error is far below that of either rms; tolerance 0.03 in the
    reduction: the linearisation's documented 2 % small-signal error plus the finite record."""
    T = 30.0
    m_e = wj.drive_signal(jax.random.PRNGKey(3), DRIVE, duration=T + 0.01)
    rms = []
    for ef, ee in ((0.0, 0.0), (pres.e_af, pres.e_ae)):
        inp = wj.make_inputs(P.n_muscles, e_af=ef, e_ae=ee, M_e=m_e)
        tr = wj.simulate(P, inp, duration=T, variant=VARIANT, save_every=5)  # 1 ms samples
        w = np.asarray(bandpass(np.asarray(tr.omega), 1000.0, *pres.band))
        rms.append(np.sqrt(np.mean(w[3000:-1000] ** 2)))  # drop the start transient and the FFT's edge
    simulated = 1.0 - rms[1] / rms[0]
    assert pres.reachable and pres.predicted_reduction >= pres.target_reduction
    assert simulated == pytest.approx(pres.predicted_reduction, abs=0.03)
    # the library's check (``wristjax prescribe --simulate-check``) is this computation
    sim = simulated_reduction(P, DRIVE, pres.e_af, pres.e_ae, band=pres.band, duration=T,
                              key=jax.random.PRNGKey(3), variant=VARIANT)
    assert sim["reduction"] == pytest.approx(simulated, abs=1e-12)
    assert sim["rms_off"] == pytest.approx(rms[0], rel=1e-12)
    with pytest.raises(ValueError, match="duration"):
        simulated_reduction(P, DRIVE, pres.e_af, pres.e_ae, duration=4.0)


def test_chosen_point_recomputed_independently(pres):
    """The reported reduction, recomputed from impedance_at at (e_af, e_ae) and the drive PSD by numpy."""
    f = np.linspace(*pres.band, 401)
    H0, H1 = (2j * np.pi * f * wj.impedance_at(P, a, b, f, variant=VARIANT)["H_theta"]
              for a, b in ((0.0, 0.0), (pres.e_af, pres.e_ae)))
    S = np.asarray(wj.drive_psd(DRIVE, f))
    red = 1.0 - np.sqrt(np.trapezoid(np.abs(H1) ** 2 * S, f) / np.trapezoid(np.abs(H0) ** 2 * S, f))
    assert red == pytest.approx(pres.predicted_reduction, abs=2e-4)
    # the reference is the unstimulated wrist, not C0's start (e_af > 0 there for the defaults)
    c = pres.curve
    assert c["e_af"][0] > 0 and c["reduction"][0] > 0
    # the chosen u_c0 is the first to reach the target
    below = c["u_c0"][c["reduction"] < pres.target_reduction]
    assert pres.u_c0 >= below.max() - 1e-12
    ef, ee = (float(v) for v in wj.f0(wj.zero_torque_curve(P), pres.u_c0))
    assert (pres.e_af, pres.e_ae) == pytest.approx((ef, ee), abs=1e-9)


def test_recruitment_inversion_round_trip_and_simulator():
    rng = np.random.default_rng(0)
    for ef, ee in rng.uniform(0.02, 0.9, (5, 2)):
        out = pulse_amplitudes(P, ef, ee, pulse_width=300e-6, pulse_frequency=35.0)
        assert out["ok"].all()
        _, e = channel_excitation(P, out["amplitude"], 300e-6, 35.0)
        np.testing.assert_allclose(np.asarray(e), [ef, ee], atol=1e-9)
    # against the simulator's own pulse path: the time-mean FES excitation over whole pulse periods
    out = pulse_amplitudes(P, 0.3, 0.2, pulse_width=250e-6, pulse_frequency=40.0)
    amp = out["amplitude"]
    inp = wj.make_inputs(P.n_muscles, pulses=dict(amplitude=amp, pulse_width=250e-6, frequency=40.0))
    tr = wj.simulate(P, inp, duration=1.0, variant=VARIANT)
    e = np.asarray(tr.e_a)[-2500:]  # the last 0.5 s = 20 pulse periods, e_at at its periodic steady state
    np.testing.assert_allclose(e.mean(0), out["muscle_excitation"], rtol=2e-3)
    # an excitation the channel cannot reach within max_amplitude is flagged
    far = pulse_amplitudes(P, 0.999, 0.1, max_amplitude=0.02)
    assert not far["ok"][0] and far["ok"][1]


def test_uncertainty_band_from_a_covariance(pres):
    cov = dict(names=["F0", "k_p", "b_p", "f0", "bias"],
               estimates=[1.0, float(P.joint.k_p), float(P.joint.b_p), 5.0, 0.0],
               cov=np.diag([0.1**2, (0.2 * float(P.joint.k_p))**2, (0.2 * float(P.joint.b_p))**2, 0.2**2, 1e-4]))
    pr = prescribe(P, DRIVE, covariance=cov, n_samples=16, **KW)
    lo, hi = pr.predicted_reduction_interval
    assert lo <= pr.predicted_reduction <= hi and hi > lo
    assert pr.u_c0 == pres.u_c0  # the point estimate does not depend on the covariance
    assert any("bias" in a for a in pr.assumptions)  # the unused name is reported
    # a zero covariance collapses the band onto the point estimate (each draw is the estimate)
    z = dict(cov, cov=np.zeros((5, 5)))
    pz = prescribe(P, DRIVE, covariance=z, n_samples=4, **KW)
    assert pz.predicted_reduction_interval == pytest.approx((pz.predicted_reduction,) * 2, abs=1e-9)


def test_stability_of_the_reference_and_the_prescribed_point(pres):
    """Both linear responses the prediction uses are checked: the simplified model has no delayed loop, so its
    rightmost root is the rightmost eigenvalue of A0 among the modes that move the joint (an independent
    numpy eigen-decomposition of the same linearisation); both are stable with the defaults."""
    from wristjax.inference.whittle import rate_response
    ref, at = pres.stability
    assert (ref["e_af"], ref["e_ae"]) == (0.0, 0.0)
    assert (at["e_af"], at["e_ae"]) == pytest.approx((pres.e_af, pres.e_ae))
    _, lin, _ = rate_response(P, DRIVE, np.array([0.0, pres.e_af]), np.array([0.0, pres.e_ae]), np.array([5.0]),
                              variant=VARIANT)
    for i, st in enumerate((ref, at)):
        ev, V = np.linalg.eig(np.asarray(lin.A0)[i])
        moves = np.abs(V[:2, :]).max(axis=0) > 1e-9  # θ, ω are the first two states
        top = ev[moves][np.argmax(ev[moves].real)]
        assert st["checked"] and st["stable"] and st["abscissa_per_s"] == pytest.approx(top.real, rel=1e-8, abs=1e-10)
    assert not any("unstable" in w for w in pres.warnings)
    assert pres.to_dict()["stability"] == pres.stability


def test_out_of_reach_target_warns(pres):
    top = float(np.max(pres.curve["reduction"]))
    pr = prescribe(P, DRIVE, target_reduction=min(0.999, top + 0.05), **KW)
    assert not pr.reachable and any("out of reach" in w for w in pr.warnings)
    assert pr.predicted_reduction == pytest.approx(top)


def test_drive_from_episodes_matches_the_measured_rms():
    ep = [wj.Episode(t_start_s=0.0, t_end_s=10.0, peak_frequency_hz=5.0, f_lo_hz=4.7, f_hi_hz=5.3, bandwidth_hz=0.6,
                     resolution_hz=0.18, rms_rad_s=0.05, mean_ratio=0.8, median_frame_peak_hz=5.0, fit_f0_hz=5.0,
                     fit_half_width_hz=0.3)]
    d, info = drive_from_episodes(P, ep, variant=VARIANT)
    assert (float(d.f0), float(d.half_width)) == pytest.approx((5.0, 0.3))
    f = np.linspace(3.0, 8.0, 801)
    H = 2j * np.pi * f * wj.impedance_at(P, 0.0, 0.0, f, variant=VARIANT)["H_theta"]
    pred = np.sqrt(np.trapezoid(np.abs(H) ** 2 * np.asarray(wj.drive_psd(d, f)), f))
    assert pred == pytest.approx(0.05, rel=1e-3)
    with pytest.raises(ValueError, match="episodes"):
        drive_from_episodes(P, [])


@pytest.mark.parametrize("kw, match", [
    (dict(target_reduction=1.5), "target_reduction"),
    (dict(target_reduction=0.0), "target_reduction"),
    (dict(pulse_width=-1.0), "pulse_width"),
    (dict(pulse_frequency=float("nan")), "pulse_frequency"),
    (dict(band=(8.0, 3.0)), "band"),
    (dict(n_u=2), "n_u"),
    (dict(covariance=dict(names=["F0"], cov=np.eye(2))), "covariance"),
    (dict(covariance=dict(names=["F0"], estimates=[1.0], cov=[[np.inf]])), "covariance"),
])
def test_bad_inputs_name_the_argument(kw, match):
    with pytest.raises(ValueError, match=match):
        prescribe(P, DRIVE, **{**KW, **kw})


def test_bad_drive_and_params():
    with pytest.raises(ValueError, match="drive"):
        prescribe(P, (5.0, 0.3, 0.1), **KW)
    with pytest.raises(ValueError, match="drive.half_width"):
        prescribe(P, wj.TremorDrive(5.0, -0.3, 0.1), **KW)
    with pytest.raises(ValueError, match="params"):
        prescribe({"J": 1}, DRIVE, **KW)
