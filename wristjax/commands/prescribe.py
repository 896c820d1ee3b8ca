"""``wristjax prescribe RECORDING --out DIR``: from a tremor trace to an FES co-contraction prescription.

RECORDING is a wristjax recording (``format: wristjax-recording-1`` CSV, or NPZ) or a raw IMU CSV
(read with :func:`wristjax.load_imu`; its options are flags, as for ``wristjax imu``).  Steps:
the flexion rate -> tremor episodes (:func:`wristjax.detect_episodes`) -> the patient's model
and tremor drive (:func:`identify`) -> :func:`wristjax.prescription.prescribe`.  Writes into
``--out``: ``summary.json`` (``episodes``, ``fit``, ``prescription``, ``assumptions``, ...),
``prescription.png`` (predicted reduction vs u_c0 with its band and the chosen point),
``spectrum.png`` (measured rate PSD in the episodes vs the model's prediction) and
``episodes.png`` (spectrogram with the episodes marked).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import numpy as np

from ..data import load_recording
from ..data.recordings import FORMAT
from ..impedance import impedance_at
from ..inference import fit
from ..inference.whittle import WhittleSegment
from ..inference.whittle_fit import DEFAULT_FREE_NO_FES, DOMINANT_OFFSET_HZ, dominant_episodes, fit_whittle
from ..inference.whittle_result import COVARIANCE_METHODS, spectrum_check, unstable_message
from ..io import save_figure, write_json
from ..plotting import plot_episodes, plot_whittle_spectrum, pyplot
from ..prescription import drive_from_episodes, prescribe, simulated_reduction
from ..signal import welch_psd
from ..tremor.stochastic import drive_psd
from ._common import add_shared_options, load_params_from_args, progress, start_output
from .imu import add_imu_options, axis_summary, episodes_from_args, load_imu_from_args

#: |simulated - predicted| reduction above which ``--simulate-check`` warns (the linearisation's documented
#: small-signal error is 0.03; tests/test_prescribe.py)
SIMULATION_TOLERANCE = 0.1
#: model handles given a relative prior standard error when nothing was fitted (``--prior-se``)
PRIOR_HANDLES = ("F0", "k_p", "b_p")
#: band [Hz] of the Whittle drive fit on a trace's episodes: the episodes keep voluntary-movement power below
#: 3 Hz (the detector asks only that half the power be in 3-8 Hz), which a tremor drive does not model; above
#: 12 Hz there is only the gyroscope floor (benchmarks/whittle_real_trace.py)
WHITTLE_BAND_HZ = (3.0, 12.0)
#: shortest episode [s] used as a Whittle segment (a few periodogram bins per Hz)
MIN_SEGMENT_S = 2.0


def register(sub) -> None:
    p = sub.add_parser(
        "prescribe",
        help="tremor trace (recording or raw IMU CSV) -> episodes, drive, FES co-contraction prescription",
        description="Predict the FES co-contraction on the zero-torque curve C0 (u_c0, e_af, e_ae and the pulse "
        "amplitude per channel) that reduces the tremor-band angular-rate rms by --target, from the exact "
        "linearised response of the patient's model to a narrow-band tremor drive, with an uncertainty band.",
    )
    p.add_argument("recording", type=Path, help="a wristjax recording (.csv/.npz) or a raw IMU trace (.csv)")
    add_shared_options(p, "results/prescribe")
    p.add_argument("--target", type=float, default=0.5, help="fraction of the tremor-band rate rms to remove "
                   "(default: %(default)s)")
    p.add_argument("--pulse-width", type=float, default=250e-6, help="FES pulse width [s] (default: %(default)s)")
    p.add_argument("--pulse-frequency", type=float, default=40.0, help="FES pulse frequency [Hz] (default: "
                   "%(default)s)")
    p.add_argument("--max-amplitude", type=float, default=0.1, help="largest pulse amplitude considered [A] "
                   "(default: %(default)s)")
    p.add_argument("--variant", default="full", choices=["full", "simplified"], help="model variant (default: "
                   "%(default)s)")
    p.add_argument("--free", default=None, help="recording format only: also fit these parameters (sinusoid fit, "
                   "LM), e.g. F0,b_p,k_p,tremor_amplitude,tremor_frequency,tremor_phase,bias; their covariance "
                   "gives the band")
    p.add_argument("--prior-se", type=float, default=0.2, help="raw trace: relative standard error "
                   f"assumed for those of {', '.join(PRIOR_HANDLES)} the Whittle fit holds (F0, k_p by default) "
                   "(0: none; default: %(default)s)")
    p.add_argument("--n-samples", type=int, default=32, help="parameter draws of the band (default: %(default)s)")
    p.add_argument("--n-u", type=int, default=31, help="points along C0 (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the parameter draws (default: %(default)s)")
    p.add_argument("--max-peak-offset", type=float, default=DOMINANT_OFFSET_HZ, help="episodes whose peak lies "
                   "further than this from the median frame peak [Hz] are another tremor state and not fitted "
                   "(default: %(default)s)")
    p.add_argument("--covariance", default="sandwich", choices=list(COVARIANCE_METHODS), help="standard errors of "
                   "the Whittle drive fit (default: %(default)s; 'bootstrap' refits 100 Gaussian replicates: minutes for the "
                   "full model; see wristjax.fit_whittle)")
    p.add_argument("--simulate-check", type=float, default=30.0, help="seconds of nonlinear simulation under one "
                   "drive realisation, with and without the prescribed co-activation, to check the linear "
                   "prediction (wristjax.prescription.simulated_reduction; 0: skip; default: %(default)s)")
    add_imu_options(p)
    p.set_defaults(func=run)


def is_recording(path: Path) -> bool:
    """True for a wristjax recording (NPZ, or a CSV whose comment block names its format)."""
    path = Path(path)
    if path.suffix.lower() == ".npz":
        return True
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if not line.startswith("#"):
                return False
            if "format" in line and FORMAT in line:
                return True
    return False


def read_trace(path: Path, args) -> dict:
    """t [s], flexion rate [rad/s], the recording (or None), axis information and what was assumed."""
    if is_recording(path):
        rec = load_recording(path)
        return dict(t=np.asarray(rec.t), rate=np.asarray(rec.angular_rate), recording=rec,
                    axis=dict(method="recording", label=rec.metadata.get("sensor_axis", "flexion")),
                    assumptions=[f"{path.name} is a wristjax recording: its angular_rate column is the flexion rate"])
    imu = load_imu_from_args(path, args)
    info = axis_summary(imu)
    return dict(t=imu.t, rate=imu.rate, recording=None, axis=info,
                assumptions=[f"flexion-extension rate from the {info['method']} axis ({info['label']}) of the "
                             f"gyroscope, keeping {info['tremor_power_fraction']:.1%} of the tremor-band power; its "
                             "sign is arbitrary (a watch cannot tell flexion from extension)"])


def _episode_condition(trace, e):
    """(e_af, e_ae) of an episode, or None where the FES changes inside it (a recording's excitation columns;
    a raw IMU trace has no FES)."""
    rec = trace["recording"]
    if rec is None:
        return 0.0, 0.0
    t = np.asarray(rec.t)
    m = (t >= e.t_start_s) & (t < e.t_end_s)
    if any(k.startswith("amplitude_") and np.any(np.asarray(v)[m] > 0) for k, v in rec.stim.items()):
        return None
    vals = []
    for k in ("excitation_flexor", "excitation_extensor"):
        v = np.asarray(rec.stim.get(k, np.zeros_like(t)), float)[m]
        if v.size and np.ptp(v) > 0:
            return None
        vals.append(float(v[0]) if v.size else 0.0)
    return tuple(vals)


def identify(params, trace: dict, episodes, args) -> dict:
    """The patient's model, tremor drive and covariance.

    Without ``--free``: the Whittle fit (:func:`wristjax.fit_whittle`) of the drive's f0, half-width, rms,
    the gyroscope noise and the passive joint damping b_p
    (:data:`~wristjax.inference.whittle_fit.DEFAULT_FREE_NO_FES`) on the episodes of the dominant tremor
    state (:func:`wristjax.inference.whittle_fit.dominant_episodes`: peak within ``--max-peak-offset`` of the
    median frame peak), each episode one segment, J, k_p and the muscles held (what a trace with no FES
    condition can identify), likelihood band :data:`WHITTLE_BAND_HZ`; its covariance (``--covariance``)
    feeds the prescription's band, with the ``--prior-se`` prior on those of F0, k_p, b_p that were not
    fitted (block-diagonal: they are not identified).  With ``--free`` on a recording: the sinusoid fit (LM)
    and its covariance.

    Returns dict: ``params``, ``drive``, ``covariance`` (names/estimates/cov or None), ``fit``
    ({name: {estimate, stderr, unit}}), ``assumptions`` (list of str), ``whittle`` (the
    :class:`~wristjax.inference.whittle_result.WhittleResult` or None), ``episodes_used`` (info of
    :func:`dominant_episodes`, or None), ``segments``.
    """
    notes, table, cov = [], {}, None
    if args.free and trace["recording"] is not None:
        res = fit(trace["recording"], params, free=args.free, method="lm", variant=args.variant, progress=progress)
        params = res.params
        cov = dict(names=list(res.names), estimates=np.asarray(res.estimates), cov=np.asarray(res.cov))
        table.update({n: dict(estimate=float(e), stderr=float(s), unit=u)
                      for n, e, s, u in zip(res.names, res.estimates, res.stderr, res.units, strict=True)})
        notes.append(f"model fitted to the recording (sinusoid fit, LM, {res.status}, loss {res.loss:.4g}); free: "
                     f"{', '.join(res.names)}; the other parameters are the given ones")
        drive, info = drive_from_episodes(params, episodes, band=_band_of(episodes), variant=args.variant)
        notes.append(f"tremor drive by a spectral-moment estimate from the episodes (wristjax.prescription."
                     f"drive_from_episodes): f0 {info['peak_frequency_hz']:.3f} Hz, half-width "
                     f"{info['half_width_hz']:.3f} Hz; not a likelihood fit")
        return dict(params=params, drive=drive, covariance=cov, fit=table, assumptions=notes, whittle=None,
                    episodes_used=None, segments=None)
    if args.free:
        raise ValueError("--free: a raw IMU trace has no FES condition; the model cannot be fitted from it "
                         "(only the drive is estimated)")
    kept, info = dominant_episodes(episodes, max_offset_hz=args.max_peak_offset)
    segs, skipped = [], []
    for e, row in zip(kept, info["used"], strict=True):
        cond = _episode_condition(trace, e)
        if cond is None:
            skipped.append(row["index"])
        elif e.t_end_s - e.t_start_s >= MIN_SEGMENT_S:
            segs.append(WhittleSegment(e.t_start_s, e.t_end_s, cond[0], cond[1], f"episode {row['index']}"))
    if not segs:
        raise ValueError(f"tremor episodes: no episode of the dominant state lasts >= {MIN_SEGMENT_S} s at a "
                         "constant condition (FES constant inside it); nothing to fit the drive to")
    res = fit_whittle((trace["t"], trace["rate"]), params, segments=segs, free=list(DEFAULT_FREE_NO_FES),
                      band=WHITTLE_BAND_HZ, variant=args.variant, covariance=args.covariance, progress=progress)
    if res.status not in ("converged", "stalled"):
        notes.append(f"WARNING: the Whittle fit ended '{res.status}' ({res.message}); the best point is used")
    table.update(res.to_dict()["fit"])
    notes.append(f"tremor drive by the Whittle likelihood (wristjax.fit_whittle, {res.status}) over "
                 f"{WHITTLE_BAND_HZ[0]:g}-{WHITTLE_BAND_HZ[1]:g} Hz on {len(segs)} episode(s) of the dominant tremor "
                 f"state (peak within {info['max_offset_hz']:g} Hz of the median frame peak "
                 f"{info['median_frame_peak_hz']:.2f} Hz); excluded: {len(info['excluded'])} episode(s) of other "
                 f"peaks" + (f" and {len(skipped)} with FES changing inside" if skipped else "")
                 + f"; free: {', '.join(res.names)}; standard errors: {res.extra['covariance_method']} covariance")
    held = [n for n in ("J", "F0", "k_p", "b_p") if n not in res.names]
    notes.append(f"no FES condition in the trace: {', '.join(held)}, tendon and reflex are the given (default) "
                 "ones (the data give only |H_w|^2 G at the rest operating point; J, the F0 scales, k_p, b_p and "
                 "the drive rms scale together); the estimates are conditional on them"
                 + ("; b_p (the passive joint damping) is fitted: with J held it sets the width of the rest "
                    "posture's own resonance" if "b_p" in res.names else ""))
    notes.append(f"likelihood band {WHITTLE_BAND_HZ[0]:g}-{WHITTLE_BAND_HZ[1]:g} Hz: the episodes keep "
                 "voluntary-movement power below 3 Hz, which a tremor drive does not model")
    cov = dict(names=list(res.names), estimates=np.asarray(res.estimates), cov=np.asarray(res.cov))
    prior = [n for n in PRIOR_HANDLES if n not in res.names]  # the fitted ones carry their own errors
    if args.prior_se > 0 and prior:
        value = {"F0": 1.0, "k_p": float(params.joint.k_p), "b_p": float(params.joint.b_p)}
        est = [value[n] for n in prior]
        names = prior + cov["names"]
        k = len(prior)
        full = np.zeros((len(names),) * 2)
        full[:k, :k] = np.diag(np.square([args.prior_se * abs(v) for v in est]))
        full[k:, k:] = cov["cov"]
        cov = dict(names=names, estimates=np.concatenate([est, cov["estimates"]]), cov=full)
        notes.append(f"uncertainty band: the Whittle covariance of {', '.join(res.names)} and a prior relative s.e. "
                     f"of {args.prior_se:g} on {', '.join(prior)} (population spread, assumed; not measured; "
                     "independent of the fitted errors)")
    else:
        notes.append(f"uncertainty band: the Whittle covariance of {', '.join(res.names)} only (the other "
                     "parameters held exactly)")
    return dict(params=res.params, drive=res.drive, covariance=cov, fit=table, assumptions=notes, whittle=res,
                episodes_used=info, segments=segs)


def _band_of(episodes):
    return tuple(episodes.settings["band"])


def plot_prescription(pres, path):
    """Predicted reduction vs u_c0 (point estimate, band, target, chosen point) -> ``path``."""
    plt = pyplot()

    c = pres.curve
    fig, ax = plt.subplots(figsize=(7, 4.2))
    if "lo" in c:
        ax.fill_between(c["band_u_c0"], c["lo"], c["hi"], color="tab:blue", alpha=0.25,
                        label=f"band over {pres.n_samples} parameter draws")
    ax.plot(c["u_c0"], c["reduction"], "tab:blue", lw=1.8, label="predicted reduction (point estimate)")
    ax.axhline(pres.target_reduction, color="k", ls="--", lw=0.8, label=f"target {pres.target_reduction:.0%}")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.plot([pres.u_c0], [pres.predicted_reduction], "ro", label=f"prescribed u_c0 = {pres.u_c0:.3f} "
            f"(e_af {pres.e_af:.3f}, e_ae {pres.e_ae:.3f})")
    ax.set_xlabel("co-contraction level u_c0 on C0")
    ax.set_ylabel("reduction of tremor-band rate rms")
    ax.set_title(f"drive f0 {float(pres.drive.f0):.2f} Hz, half-width {float(pres.drive.half_width):.2f} Hz; "
                 f"band {pres.band[0]:g}-{pres.band[1]:g} Hz", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    save_figure(fig, path)


def plot_spectrum(trace, episodes, params, drive, variant, path):
    """Measured flexion-rate PSD over the episodes vs the model's |H_ω|² S_drive (unstimulated) -> ``path``."""
    plt = pyplot()

    t, x = trace["t"], trace["rate"]
    fs = 1.0 / float(np.median(np.diff(t)))
    psds, fk = [], None
    for e in episodes.episodes:
        sel = (t >= e.t_start_s) & (t <= e.t_end_s)
        fk, P = welch_psd(x[sel] - np.mean(x[sel]), fs, min(episodes.settings["psd_segment"], sel.sum() / fs))
        psds.append(np.interp(np.linspace(0.5, 15, 300), fk, P))
    f = np.linspace(0.5, 15.0, 300)
    H = 2j * np.pi * f * np.asarray(impedance_at(params, 0.0, 0.0, f, variant=variant)["H_theta"])
    pred = np.abs(H) ** 2 * np.asarray(drive_psd(drive, f))
    fig, ax = plt.subplots(figsize=(7, 4))
    if psds:
        ax.semilogy(f, np.mean(psds, 0), "k", lw=1, label=f"measured, mean over {len(psds)} episode(s)")
    ax.semilogy(f, pred, "r", lw=1.2, label="model |H_ω|² S_drive (no FES)")
    ax.set_xlabel("f [Hz]")
    ax.set_ylabel("rate PSD [(rad/s)²/Hz]")
    ax.legend(fontsize=8)
    save_figure(fig, path)


def _check_args(args) -> None:
    if not 0 < args.target < 1:
        raise ValueError(f"--target must be a fraction in (0, 1) of the tremor-band rate rms, got {args.target}")
    for flag, v in (("--pulse-width", args.pulse_width), ("--pulse-frequency", args.pulse_frequency),
                    ("--max-amplitude", args.max_amplitude)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{flag} must be a positive number (SI), got {v}")
    if not args.prior_se >= 0:
        raise ValueError(f"--prior-se must be >= 0, got {args.prior_se}")
    if not (np.isfinite(args.max_peak_offset) and args.max_peak_offset > 0):
        raise ValueError(f"--max-peak-offset must be > 0 Hz, got {args.max_peak_offset}")
    if not (args.simulate_check == 0 or (np.isfinite(args.simulate_check) and args.simulate_check >= 6)):
        raise ValueError(f"--simulate-check must be 0 (skip) or at least 6 s, got {args.simulate_check}")
    if args.n_samples < 2 or args.n_u < 3:
        raise ValueError(f"--n-samples must be >= 2 and --n-u >= 3, got {args.n_samples} and {args.n_u}")


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    params = load_params_from_args(args)
    trace = read_trace(args.recording, args)
    progress(f"read {args.recording}: {trace['t'].size} samples; detecting tremor episodes")
    try:
        episodes = episodes_from_args(trace["t"], trace["rate"], args)
    except ValueError as e:
        raise ValueError(f"{args.recording}: tremor episodes: {e}") from None
    if not episodes.episodes:
        raise ValueError(f"{args.recording}: no tremor episode detected (band {args.band} Hz, ratio threshold "
                         f"{args.ratio_threshold}, min duration {args.min_duration} s); nothing to prescribe")
    progress(f"{len(episodes.episodes)} episode(s); identifying the tremor drive")
    ident = identify(params, trace, episodes, args)
    progress("prescription: linearised response along C0 (the first call compiles)")
    pres = prescribe(ident["params"], ident["drive"], covariance=ident["covariance"], target_reduction=args.target,
                     pulse_width=args.pulse_width, pulse_frequency=args.pulse_frequency, band=_band_of(episodes),
                     n_u=args.n_u, n_samples=args.n_samples, key=jax.random.PRNGKey(args.seed), variant=args.variant,
                     max_amplitude=args.max_amplitude)
    sim = None
    if args.simulate_check > 0:
        progress(f"checking the prediction: {args.simulate_check:g} s of the nonlinear model under one drive "
                 "realisation, with and without the co-activation")
        sim = simulated_reduction(ident["params"], ident["drive"], pres.e_af, pres.e_ae, band=pres.band,
                                  duration=args.simulate_check, key=jax.random.PRNGKey(args.seed),
                                  variant=args.variant)
        if abs(sim["reduction"] - pres.predicted_reduction) > SIMULATION_TOLERANCE:
            pres.warnings.append(
                f"the nonlinear model under one drive realisation gives a reduction of {sim['reduction']:.1%}, "
                f"{sim['reduction'] - pres.predicted_reduction:+.1%} from the linear prediction "
                f"{pres.predicted_reduction:.1%}: the tremor is not small-signal for this model (read the "
                "prediction with care)")
    if ident["whittle"] is not None:
        msg = unstable_message(ident["whittle"].extra.get("stability") or [])
        if msg:
            pres.warnings.append("fit: " + msg)
    out = start_output(args, args.out, params)
    plot_prescription(pres, out / "prescription.png")
    check = None
    if ident["whittle"] is not None:
        chk = spectrum_check(ident["whittle"], trace["t"], trace["rate"])
        plot_whittle_spectrum(chk, title=f"{args.recording.name}: {len(ident['segments'])} episode(s) of the dominant "
                              "tremor state, Whittle drive fit (no FES)", path=out / "spectrum.png")
        check = {k: chk[k] for k in ("peak_measured_hz", "peak_model_hz", "band_power_measured", "band_power_model",
                                     "band_power_ratio", "n_frames", "segment_s")}
        check.update(peak_difference_hz=chk["peak_model_hz"] - chk["peak_measured_hz"],
                     peak_within_0_25_hz=bool(abs(chk["peak_model_hz"] - chk["peak_measured_hz"]) <= 0.25),
                     band_power_within_20_percent=bool(abs(chk["band_power_ratio"] - 1.0) <= 0.2),
                     power_band_hz=[3.0, 8.0])
    else:
        plot_spectrum(trace, episodes, ident["params"], ident["drive"], args.variant, out / "spectrum.png")
    plot_episodes(episodes, trace["t"], trace["rate"], title=f"{args.recording.name}", path=out / "episodes.png")
    summary = dict(
        source=str(args.recording), axis=trace["axis"],
        episodes=[dict(t_start_s=e.t_start_s, t_end_s=e.t_end_s, peak_frequency_hz=e.peak_frequency_hz,
                       rms_rad_s=e.rms_rad_s, bandwidth_hz=e.bandwidth_hz) for e in episodes.episodes],
        episodes_used=ident["episodes_used"], spectrum_check=check,
        whittle=None if ident["whittle"] is None else dict(status=ident["whittle"].status,
                                                           message=ident["whittle"].message,
                                                           covariance=ident["whittle"].extra["covariance_method"],
                                                           band_hz=list(ident["whittle"].band),
                                                           wall_s=ident["whittle"].wall_time,
                                                           stability=ident["whittle"].extra.get("stability")),
        fit=ident["fit"], prescription=dict(pres.to_dict(), simulated_check=sim),
        assumptions=trace["assumptions"] + ident["assumptions"] + pres.assumptions, warnings=pres.warnings,
        curve={k: np.asarray(v).tolist() for k, v in pres.curve.items()},
        figures=["prescription.png", "spectrum.png", "episodes.png"])
    write_json(out / "summary.json", summary)
    lo_hi = pres.predicted_reduction_interval
    print(f"prescription: u_c0 = {pres.u_c0:.3f} (e_af {pres.e_af:.3f}, e_ae {pres.e_ae:.3f}); pulses "
          f"{pres.pulse_amplitude[0] * 1e3:.2f} mA (flexor), {pres.pulse_amplitude[1] * 1e3:.2f} mA (extensor) at "
          f"{pres.pulse_width * 1e6:g} µs, {pres.pulse_frequency:g} Hz; predicted reduction "
          f"{pres.predicted_reduction:.1%}" + (f" (interval {lo_hi[0]:.1%} - {lo_hi[1]:.1%})" if lo_hi else ""))
    if sim is not None:
        print(f"simulated check: {sim['duration_s']:g} s of the nonlinear model under one drive realisation: "
              f"reduction {sim['reduction']:.1%} (linear prediction {pres.predicted_reduction:.1%})")
    if check is not None:
        print(f"spectrum check on the fitted episodes: peak {check['peak_model_hz']:.2f} Hz model vs "
              f"{check['peak_measured_hz']:.2f} Hz measured; 3-8 Hz power model/measured "
              f"{check['band_power_ratio']:.3f}")
    for w in pres.warnings:
        print(f"warning: {w}")
    progress(f"wrote summary.json, prescription.png, spectrum.png, episodes.png to {out}/")
    return 0


__all__ = ["register", "run", "identify", "is_recording", "read_trace", "plot_prescription", "plot_spectrum"]
