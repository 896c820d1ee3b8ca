"""The outcome of a Whittle fit (:func:`wristjax.fit_whittle`): estimates, Laplace errors, spectra, assumptions."""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import jax.numpy as jnp
import numpy as np

from ..params import Params
from ..tremor.stochastic import TremorDrive
from .uncertainty import IdentifiabilityWarning, hessian_uncertainty
from .result import parameter_table
from ..signal import frame_spectra, spectral_peak
from .whittle_sim import derivative_check, inflation
from .whittle import (autocovariance_from_psd, expected_welch, model_rate_psd, periodogram_covariance,
                      score_blocks, stability_check)

__all__ = ["WhittleResult", "build_result", "covariances", "model_meat", "spectrum_check", "unstable_message",
           "COVARIANCE_METHODS", "BLOCK_HZ"]


@dataclass
class WhittleResult:
    """Outcome of :func:`wristjax.fit_whittle` (the interface the prescription consumes).

    Attributes:
        params: fitted :class:`~wristjax.params.Params` (held parameters from ``params0``).
        drive: fitted :class:`~wristjax.tremor.stochastic.TremorDrive` (f0 [Hz], half_width [Hz], rms [N·m]).
        gyro_noise: gyroscope white noise σ_g [rad/s per sample].
        names, units: free parameter names (P,) and their SI units.
        start, estimates: starting and fitted values (P,), natural (SI) units.
        stderr: standard errors (P,) of the fit's ``covariance`` method (default the sandwich F⁻¹ M F⁻¹,
            M the score's variance with the exact covariance of the periodogram bins;
            :func:`covariances` lists the methods; inf: not identified / no effect); ``cov`` (P, P),
            ``corr`` (P, P) of the same method.
        stderr_fisher: the same from the expected (Fisher) information F = Σ ∂log Ī ∂log Īᵀ alone (P,).
        hessian: the exact Hessian H (P, P) in natural units, or None (computed only with
            ``hessian=True`` or ``covariance="hessian"``); gradient: ∂ℓ/∂x at the optimum (P,).
        nll, nll_start: Whittle negative log-likelihood at the optimum and at the start.
        unidentifiable: identifiability messages ([] if none); assumptions: list of plain sentences.
        segments: the :class:`~wristjax.inference.whittle.WhittleSegment` list; band [Hz]; fs [Hz].
        freq, periodogram, expected, seg_index: per bin (K,): frequency [Hz], measured I, model Ī
            [(rad/s)²/Hz], and the segment of the bin.
        status ("converged", "stalled", "max_steps", "diverged"), message, n_steps, loss_history
            (mean deviance per LM step), wall_time [s] (total), first_step_time [s] (compile + first
            step), variant, u_h.
        extra: ``covariance_method``; ``stderr_by_method`` / ``cov_by_method`` (every method of
            :func:`covariances`); ``n_blocks``, ``block_hz`` (of the block sandwich); with the Hessian
            ``hessian_asymmetry`` max|H - Hᵀ| / max|H| (symmetrised; a large value means the likelihood is not
            twice differentiable there, e.g. an equilibrium on a kink); ``stability`` (per condition
            ``{e_af, e_ae, abscissa_per_s, frequency_hz, checked, stable}``, :func:`stability_check`; absent with
            ``check_stability=False``); ``unpack`` (used by :meth:`params_at`).
    """

    params: Params
    drive: TremorDrive
    gyro_noise: float
    names: list
    units: list
    start: np.ndarray
    estimates: np.ndarray
    stderr: np.ndarray
    cov: np.ndarray
    corr: np.ndarray
    stderr_fisher: np.ndarray
    hessian: np.ndarray
    gradient: np.ndarray
    nll: float
    nll_start: float
    unidentifiable: list
    assumptions: list
    segments: list
    band: tuple
    fs: float
    freq: np.ndarray
    periodogram: np.ndarray
    expected: np.ndarray
    seg_index: np.ndarray
    status: str
    message: str
    n_steps: int
    loss_history: np.ndarray
    wall_time: float
    first_step_time: float
    variant: str = "full"
    u_h: object = None
    extra: dict = field(default_factory=dict, repr=False)

    def estimate(self, name: str) -> tuple:
        """(estimate, stderr) of a free parameter by name (SI)."""
        if name not in self.names:
            raise ValueError(f"name {name!r} is not a free parameter of this fit ({self.names})")
        i = self.names.index(name)
        return float(self.estimates[i]), float(self.stderr[i])

    def params_at(self, x):
        """(Params, TremorDrive, gyro_noise [rad/s]) at other natural values x (P,) of the free parameters,
        e.g. draws from ``numpy.random.multivariate_normal(estimates, cov)`` for an uncertainty band."""
        x = np.asarray(x, float)
        if x.shape != (len(self.names),):
            raise ValueError(f"x: expected shape ({len(self.names)},) (the free parameters {self.names}), "
                             f"got {x.shape}")
        return self.extra["unpack"](x)

    def to_dict(self) -> dict:
        """JSON-ready: ``fit`` ``{name: {estimate, stderr, unit}}``, drive, noise, status, assumptions."""
        return dict(fit={n: dict(estimate=float(e), stderr=float(s), unit=u)
                         for n, e, s, u in zip(self.names, self.estimates, self.stderr, self.units, strict=True)},
                    drive=dict(f0_hz=float(self.drive.f0), half_width_hz=float(self.drive.half_width),
                               rms_n_m=float(self.drive.rms)),
                    gyro_noise_rad_s=self.gyro_noise, nll=self.nll, status=self.status, message=self.message,
                    band_hz=list(self.band), segments=[dict(t_start_s=s.t_start, t_end_s=s.t_end, e_af=s.e_af,
                                                            e_ae=s.e_ae, label=s.label) for s in self.segments],
                    unidentifiable=list(self.unidentifiable), assumptions=list(self.assumptions),
                    stability=self.extra.get("stability"))

    def predicted_psd(self, frequencies, e_af=0.0, e_ae=0.0, *, with_noise: bool = True) -> np.ndarray:
        """The fitted model's one-sided angular-rate PSD [(rad/s)²/Hz] at a co-activation, (…, F), from its
        linearisation (also after a ``spectrum="simulated"`` fit: the simulated spectrum exists only as the
        autocovariance of the fit's segments, ``WhittleProblem.autocov``).

        Args:
            frequencies: (F,) [Hz]; e_af, e_ae: FES excitations (scalars or one shape ``B``);
            with_noise: include the gyroscope noise 2σ_g²/fs.
        """
        out = model_rate_psd(self.params, self.drive, e_af, e_ae, jnp.asarray(frequencies),
                             gyro_noise=self.gyro_noise, fs=self.fs if with_noise else None, variant=self.variant,
                             u_h=self.u_h)
        return np.asarray(out["psd"])

    def table(self, truth: dict | None = None) -> str:
        """Markdown table: parameter, unit, start, estimate ± s.e. (the fit's method), Fisher s.e. (and truth)."""
        return parameter_table(self.names, self.units, self.start, self.estimates, self.stderr,
                               ("Fisher s.e.", [f"{v:.2g}" for v in self.stderr_fisher]), truth)

    def summary(self) -> str:
        """Status, likelihood, the identifiability messages and the assumptions."""
        lines = [f"status: {self.status} ({self.message})",
                 f"Whittle NLL {self.nll:.6g} (start {self.nll_start:.6g}), {self.freq.size} bins in "
                 f"{self.band[0]:g}-{self.band[1]:g} Hz over {len(self.segments)} segment(s); {self.wall_time:.1f} s"]
        lines += [f"not identifiable: {u}" for u in self.unidentifiable]
        lines += [f"assumption: {a}" for a in self.assumptions]
        return "\n".join(lines)


#: reflex weights Φ(z*/σ_z) strictly inside this range mark a spindle that the tremor switches on and off
SWITCHING_WEIGHT = (0.02, 0.98)


def _assumptions(prob, weight=None) -> list:
    names = set(prob.names)
    p0 = prob.params0
    fes = any(s.e_af > 0 or s.e_ae > 0 for s in prob.segments)
    out = []
    if "J" not in names:
        out.append(f"J held at {float(p0.joint.J):.6g} kg m^2 (params0): from kinematics alone J, the F0 scales, "
                   f"k_p, b_p and the drive rms scale together exactly, so J must come from elsewhere")
    held = [n for n in ("F0", "k_p", "b_p") if n not in names and not any(m.startswith(n + "[") for m in names)]
    if held:
        out.append("held at params0 (not fitted): " + ", ".join(held) + "; every other model parameter too")
    if not fes:
        tied = [n for n in ("F0", "k_p", "b_p") if n not in names] + ["tendon", "reflex"]
        out.append("no FES condition: the data give only |H_w(f)|^2 G(f) at one operating point; the muscle "
                   f"and joint parameters ({', '.join(tied)}) cannot be told apart from the drive's spectral "
                   "shape and rms, so they come from params0 and every estimate is conditional on them"
                   + ("; b_p is identified only through the width of the rest posture's own resonance, given "
                      "J and the muscles" if "b_p" in names else ""))
    names_m = list(p0.muscles.names)
    if getattr(prob, "spectrum", "linear") == "simulated":
        so = prob.sim_options
        out.append(f"model spectrum simulated (variant {prob.variant}, u_h={prob.u_h if prob.u_h is not None else 0}):"
                   f" {so['n_realisations']} drive realisations per condition (seed {so['seed']}, the same at every "
                   f"parameter value), each from the condition's release equilibrium, {so['burn']:g} s burn-in, "
                   f"dt {so['dt'] * 1e3:g} ms; the simulation's noise is in the errors (covariance x "
                   f"{sim_inflation(prob):.4f})")
    linear = getattr(prob, "spectrum", "linear") != "simulated"
    for ci, c in enumerate(prob.conditions if linear else []):
        out.append(f"condition e_af={c[0]:.4g}, e_ae={c[1]:.4g}: linearised about its solved equilibrium "
                   f"(variant {prob.variant}, u_h={prob.u_h if prob.u_h is not None else 0})")
        if weight is None or prob.variant != "full":
            continue
        w = np.asarray(weight)[ci]
        sw = [f"{names_m[m]} (taut {w[m]:.0%} of the time)" for m in range(w.size)
              if SWITCHING_WEIGHT[0] < w[m] < SWITCHING_WEIGHT[1]]
        if sw:
            out.append(f"condition e_af={c[0]:.4g}, e_ae={c[1]:.4g}: the tremor switches the stretch reflex of "
                       f"{', '.join(sw)} on and off (its spindle rests near its threshold); its gain is the "
                       "statistical linearisation Φ(z*/σ_z), and the response there is far from linear (measured on "
                       "simulations at rest, benchmarks/whittle_transfer_check.py: |H| 0.8-1.8x and up to 53 "
                       "degrees off the linearisation, coherence below 0.7 outside 3-6 Hz): read the estimates "
                       "that this condition carries with care")
    out.append(f"Whittle likelihood over {prob.band[0]:g}-{prob.band[1]:g} Hz (debiased: the exact expected "
               f"periodogram of each segment); gyroscope bias and drift are not identified (they live at f ~ 0)")
    out.append("the drive is a stationary resonator-filtered white noise (TremorDrive) within each segment")
    return out


#: covariance methods of :func:`wristjax.fit_whittle` (``covariance=``; :func:`build_result`)
COVARIANCE_METHODS = ("sandwich", "block_sandwich", "fisher", "hessian", "bootstrap")
#: width [Hz] of the blocks of adjacent bins whose score contributions the sandwich treats as independent
BLOCK_HZ = 1.0


def model_meat(prob, x, L, E):
    """Var(score) of the Whittle NLL under the fitted Gaussian model, bins correlated as they are:
    Σ_segments L_sᵀ W C_s W L_s, C_s the exact periodogram covariance
    (:func:`~wristjax.inference.whittle.periodogram_covariance`), W = diag(1/Ī) (P, P)."""
    c, noise = prob.autocov(jnp.asarray(x))
    c = np.asarray(c)
    M = np.zeros((L.shape[1],) * 2)
    for i, (n, ci) in enumerate(zip(prob.seg_n, prob.seg_condition, strict=True)):
        m = prob.seg_index == i
        bins = np.rint(prob.freq[m] * n / prob.fs).astype(int)
        Cs = periodogram_covariance(c[ci], n, bins, prob.fs, float(noise) ** 2)
        WL = L[m] / E[m][:, None]
        M += WL.T @ Cs @ WL
    return M


def covariances(prob, x, dxdz, grad, L, E, H=None, *, rcond, block_hz=BLOCK_HZ) -> dict:
    """Every covariance of the fit at x (natural units), each as :func:`hessian_uncertainty`'s dict.

    * ``sandwich`` (the default of :func:`wristjax.fit_whittle`): F⁻¹ M F⁻¹, M the score's variance under the
      fitted Gaussian model with the exact covariance of the periodogram bins (:func:`model_meat`).  The
      Whittle likelihood treats the bins as independent; they are not (each pair only weakly, ~1 % on
      6 s segments, but summed over every pair along the rms / F0 directions it matters).  Chosen by the
      coverage study (benchmarks/results/whittle_coverage.md), where it covers best of the four;
    * ``block_sandwich``: F⁻¹ (Σ_b g_b g_bᵀ) F⁻¹, g_b the score of block b of adjacent bins ``block_hz``
      wide of one segment (:func:`~wristjax.inference.whittle.score_blocks`): empirical (it would also see a
      misspecified model) but estimated from ~30 blocks, so low and noisy: it covers worst;
    * ``fisher``: F⁻¹, F = Σ_k ∂log Ī_k ∂log Ī_kᵀ (the expected Hessian; bins independent);
    * ``hessian`` (when H is given): H⁻¹ (Laplace, the exact Hessian of the NLL).
    """
    F = L.T @ L
    g = score_blocks(prob.I, E, L, prob.seg_index, prob.freq, block_hz)
    k = sim_inflation(prob)
    out = dict(sandwich=hessian_uncertainty(F, grad, dxdz, prob.names, rcond, meat=k * model_meat(prob, x, L, E)),
               block_sandwich=hessian_uncertainty(F, grad, dxdz, prob.names, rcond, meat=k * (g.T @ g)),
               fisher=hessian_uncertainty(F / k, grad, dxdz, prob.names, rcond))
    if H is not None:
        out["hessian"] = hessian_uncertainty(H / k, grad, dxdz, prob.names, rcond)
    out["n_blocks"] = int(g.shape[0])
    out["inflation"] = k
    return out


def sim_inflation(prob) -> float:
    """The covariance factor 1 + 1/ρ of a simulated model spectrum (:func:`~.whittle_sim.inflation`); 1 for
    the linear one."""
    if getattr(prob, "spectrum", "linear") != "simulated":
        return 1.0
    return inflation(prob.sim_options["n_realisations"], max(prob.seg_n), prob.seg_n, prob.seg_condition,
                     len(prob.conditions))


def unstable_message(stab: list) -> str | None:
    """One sentence naming the conditions whose linear response is unstable (None if none is)."""
    bad = [s for s in stab if not s["stable"]]
    if not bad:
        return None
    where = "; ".join(f"e_af={s['e_af']:.4g}, e_ae={s['e_ae']:.4g}: " + (
        f"root {s['abscissa_per_s']:+.1f} /s at {s['frequency_hz']:.1f} Hz" if s.get("checked", True)
        else "the roots or the equilibrium did not converge, so stability is unknown") for s in bad)
    return (f"the linearised response is UNSTABLE at {len(bad)} condition(s) ({where}): the Whittle likelihood "
            "there uses |H(f)| of a system with no stationary response, while the nonlinear model leaves that "
            "equilibrium for a small reflex limit cycle (with the defaults at rest: 16 Hz, rate rms ~5e-3 rad/s, "
            "benchmarks/results/rest_limit_cycle.md) and responds to the drive with an amplitude-dependent gain; "
            "the estimates this condition carries (k_p, b_p above all) are not reliable")


def build_result(prob, z_best, *, status, message, history, t_start, t_first_step, rcond,
                 covariance="sandwich", hessian=False, block_hz=BLOCK_HZ, check_stability=True,
                 bootstrap=None) -> WhittleResult:
    """Uncertainty (:func:`covariances`; ``covariance`` picks ``stderr``/``cov``), spectra and assumptions at
    the best point.  The exact Hessian is computed only for ``covariance="hessian"`` or ``hessian=True``
    (its compile is the most expensive piece of a full-model fit).  ``check_stability``: the rightmost
    characteristic root at each condition (:func:`stability_check`; ``extra["stability"]``), with a
    ``RuntimeWarning`` and an assumption line where one is unstable."""
    if covariance not in COVARIANCE_METHODS:
        raise ValueError(f"covariance must be one of {COVARIANCE_METHODS}, got {covariance!r}")
    x_best, dxdz = prob.natural(z_best)
    xj = jnp.asarray(x_best)
    E, L, _, _, weight = (np.asarray(v) for v in prob.evaluate(xj))
    nll = float(np.sum(np.log(E) + prob.I / E))
    g = np.sum((1.0 - prob.I / E)[:, None] * L, axis=0)  # ∂ℓ/∂x = Σ_k (1 - I_k/Ī_k) ∂log Ī_k/∂x
    H = np.asarray(prob.hessian(xj)) if (hessian or covariance == "hessian") else None
    covs = covariances(prob, x_best, dxdz, np.asarray(g), L, E, H, rcond=rcond, block_hz=block_hz)
    if bootstrap is not None:  # the replicates' spread; identifiability messages from the Fisher information
        cb = np.asarray(bootstrap["cov"]) * covs["inflation"]  # a simulated spectrum's own noise, as above
        sb = np.sqrt(np.diag(cb))
        covs["bootstrap"] = dict(se=sb, cov=cb, corr=cb / np.outer(sb, sb), messages=covs["fisher"]["messages"])
    elif covariance == "bootstrap":
        raise ValueError("covariance='bootstrap' needs the bootstrap's result (fit_whittle computes it)")
    unc = covs[covariance]
    if unc["messages"]:
        warnings.warn("wristjax.fit_whittle: poorly identified parameters: " + " | ".join(unc["messages"]),
                      IdentifiabilityWarning, stacklevel=3)
    x0 = np.array([fp.start for fp in prob.spec])
    nll0 = float(prob.nll(x0))
    params, drive, noise = prob.unpack(x_best)
    extra = dict(unpack=prob.unpack, covariance_method=covariance, block_hz=float(block_hz),
                 n_blocks=covs["n_blocks"],
                 stderr_by_method={k: v["se"] for k, v in covs.items() if isinstance(v, dict)},
                 cov_by_method={k: v["cov"] for k, v in covs.items() if isinstance(v, dict)},
                 reflex_weight=weight)
    notes = _assumptions(prob, weight)
    extra["spectrum"] = getattr(prob, "spectrum", "linear")
    extra["sim_options"] = getattr(prob, "sim_options", None)
    extra["covariance_inflation"] = covs["inflation"]
    if extra["spectrum"] == "simulated":  # the simulated spectrum's derivatives, checked at the best point
        dc = derivative_check(prob, z_best, L)
        extra["derivative_check"] = dc
        if not dc["ok"]:
            msg = ("the simulated spectrum is not differentiable at the estimate (forward mode against central "
                   "differences along a random direction: relative error " +
                   ", ".join(f"{s.label or i}: {e:.2g}" for i, (s, e) in enumerate(zip(prob.segments,
                                                                                      dc["rel_error"], strict=True)))
                   + "): the model's trajectories are too sensitive to its parameters there (the full model at "
                   "rest, benchmarks/results/simulated_spectrum.md); the fit could not follow its gradient and "
                   "the errors are not reliable")
            warnings.warn("wristjax.fit_whittle: " + msg, RuntimeWarning, stacklevel=3)
            notes.append("WARNING: " + msg)
    if check_stability and extra["spectrum"] == "linear":
        extra["stability"] = stability_check(params, drive, prob.conditions, variant=prob.variant, u_h=prob.u_h)
        msg = unstable_message(extra["stability"])
        if msg:
            warnings.warn("wristjax.fit_whittle: " + msg, RuntimeWarning, stacklevel=3)
            notes.append("WARNING: " + msg)
    if bootstrap is not None:
        extra["bootstrap"] = {k: v for k, v in bootstrap.items() if k not in ("cov", "se")}
    if H is not None:
        extra["hessian_asymmetry"] = float(np.max(np.abs(H - H.T)) / max(np.max(np.abs(H)), 1e-300))
    return WhittleResult(params=params, drive=drive, gyro_noise=noise, names=prob.names,
                         units=[fp.unit for fp in prob.spec], start=x0, estimates=np.asarray(x_best),
                         stderr=unc["se"], cov=unc["cov"], corr=unc["corr"], stderr_fisher=covs["fisher"]["se"],
                         hessian=H, gradient=np.asarray(g), nll=float(nll), nll_start=nll0,
                         unidentifiable=unc["messages"], assumptions=notes,
                         segments=list(prob.segments),
                         band=prob.band, fs=prob.fs, freq=prob.freq, periodogram=prob.I, expected=E,
                         seg_index=prob.seg_index, status=status, message=message, n_steps=int(len(history)),
                         loss_history=history, wall_time=time.time() - t_start,
                         first_step_time=float(t_first_step or 0.0), variant=prob.variant, u_h=prob.u_h, extra=extra)


def spectrum_check(result: WhittleResult, t, rate, *, segments=None, segment_s: float = 8.0,
                   power_band=(3.0, 8.0), peak_band=(3.0, 8.0), n_grid: int = 4096) -> dict:
    """The fitted model's angular-rate spectrum against the measured Welch spectrum of the segments.

    Measured: Hann frames of ``segment_s`` (50 % overlap, :func:`wristjax.signal.frame_spectra`) of every
    segment pooled into one mean PSD.  Model: the exact expectation of that same estimate (each frame's
    condition, the fitted parameters, the gyroscope noise; :func:`~wristjax.inference.whittle.expected_welch`).
    Both peaks by :func:`wristjax.signal.spectral_peak` on the same bins in ``peak_band``; band power
    Σ P df over ``power_band``.

    Args:
        result: :class:`WhittleResult`; t [s], rate [rad/s]: the trace (N,);
        segments: default ``result.segments``; segment_s: Welch frame [s] (shortened to the shortest
            segment); power_band, peak_band: [Hz]; n_grid: autocovariance grid (points on [0, fs/2]).

    Returns:
        dict: ``f`` [Hz], ``measured``, ``model`` [(rad/s)²/Hz], ``peak_measured_hz``, ``peak_model_hz``,
        ``band_power_measured``, ``band_power_model`` [(rad/s)²], ``band_power_ratio`` (model / measured),
        ``n_frames``.
    """
    t, x = np.asarray(t, float), np.asarray(rate, float)
    fs = result.fs
    segs = list(result.segments if segments is None else segments)
    sel = [(t >= s.t_start - 1e-9 / fs) & (t < s.t_end - 1e-9 / fs) for s in segs]
    seg = min(float(segment_s), min(m.sum() for m in sel) / fs)
    L = int(round(seg * fs))
    fgrid = np.linspace(0.0, fs / 2, n_grid + 1)
    frames, weights, conds = [], [], {}
    for s, m in zip(segs, sel, strict=True):
        _, f, P = frame_spectra(x[m], fs, seg, seg / 2)
        frames.append(P)
        key = (s.e_af, s.e_ae)
        conds[key] = conds.get(key, 0) + P.shape[0]
    measured = np.concatenate(frames).mean(axis=0)
    model = np.zeros_like(measured)
    for (ef, ee), nfr in conds.items():
        S = result.predicted_psd(fgrid, ef, ee, with_noise=False)
        c = autocovariance_from_psd(jnp.asarray(S), fs, L)
        _, P = expected_welch(c, L, fs, result.gyro_noise**2)
        model += np.asarray(P) * nfr
    model /= sum(conds.values())
    df = f[1] - f[0]
    pb = (f >= power_band[0]) & (f <= power_band[1])
    bp_m, bp_x = float(np.sum(measured[pb]) * df), float(np.sum(model[pb]) * df)
    return dict(f=f, measured=measured, model=model,
                peak_measured_hz=float(spectral_peak(f, measured, *peak_band)),
                peak_model_hz=float(spectral_peak(f, model, *peak_band)),
                band_power_measured=bp_m, band_power_model=bp_x, band_power_ratio=bp_x / bp_m,
                n_frames=int(sum(conds.values())), segment_s=seg)
