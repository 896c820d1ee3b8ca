"""FES co-contraction prescription (issue 14 item 6): the co-contraction on C0 that halves the tremor.

For an identified patient (:class:`~wristjax.params.Params`) and a stochastic tremor moment
(:class:`~wristjax.tremor.stochastic.TremorDrive`: peak f0 [Hz], half-width [Hz], rms [N·m]),
the small-signal angular-rate response along the zero-torque curve C0 comes from the exact
linearisation under that drive, the one the Whittle fit uses
(:func:`wristjax.inference.whittle.rate_response`: :func:`wristjax.linear.linearise`, and for the full
model the stretch reflex's threshold by statistical linearisation under the drive): the points
f0(u_c0) of C0 (:func:`wristjax.f0`) and the unstimulated reference in one vmapped call.  The
predicted tremor-band reduction of the angular-rate rms at co-contraction level u_c0 is

    reduction(u_c0) = 1 - sqrt( ∫_band |H_ω(f; u_c0)|² S(f) df / ∫_band |H_ω(f; 0)|² S(f) df ),

S the drive's one-sided PSD (:func:`wristjax.drive_psd`), H_ω the response from the moment to
the rate (:func:`wristjax.frequency_response`); the reference ("0") is the unstimulated wrist
(e_af = e_ae = 0: the patient's tremor today), not the start of C0 (for the default parameters
C0 starts at e_af ≈ 0.016, e_ae = 0: the relaxed wrist is not at θ = 0).  The rms of
the drive cancels except through the reflex gain of a spindle near its threshold (full model):
the reduction depends on its peak and width, and on its rms only there.  The prescription is the
smallest u_c0 whose reduction reaches ``target_reduction`` (found on a grid, then on a fine
grid inside the bracketing step; the reported reduction is computed at the reported u_c0).

The pulse amplitude of each FES channel at a given pulse width and frequency inverts the
recruitment model the simulator uses (:func:`wristjax.fes.spatial_recruitment` times the
steady mean of the temporal recruitment, :func:`wristjax.fes.temporal_mean_steady`) by
bisection (:func:`pulse_amplitudes`).

Uncertainty (:func:`prescribe` with ``covariance``): parameter sets drawn from N(estimate, cov)
over the named handles (one vmapped linearisation of all draws), each evaluated at the
prescribed co-activations (the stimulation the patient would receive, not each draw's own
C0); the band is the central ``interval`` quantile range.  Names the covariance may hold:
model handles (:mod:`wristjax.handles`: ``J``, ``k_p``, ``F0`` (a scale factor, as in
:func:`wristjax.fit`), ``F0[FCR]`` ...) and the drive's ``f0``, ``half_width``, ``rms``
(optionally prefixed ``drive_`` or ``tremor_``); any other name (bias, sensor noise, a
sinusoid's amplitude) is ignored and listed in the assumptions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from .data.episodes import DEFAULTS as EPISODE_DEFAULTS
from .dynamics import simulate
from .handles import apply_handles, parse_handle, split_handle
from .impedance import impedance_at
from .inputs import make_inputs
from .inference.whittle import rate_response, stability_check
from .params import JOINT_FIELDS, MUSCLE_FIELDS, Params
from .physics.fes import spatial_recruitment, temporal_mean_steady
from .statics import f0 as c0_point
from .signal import bandpass, check_band
from .statics import zero_torque_curve
from .tremor.stochastic import TremorDrive, drive_psd, drive_signal

__all__ = ["Prescription", "prescribe", "reduction_curve", "pulse_amplitudes", "channel_excitation",
           "drive_from_episodes", "simulated_reduction", "DRIVE_NAMES"]

#: the drive handles a covariance may name (each also as ``drive_<name>`` / ``tremor_<name>``)
DRIVE_NAMES = ("f0", "half_width", "rms")
#: default tremor band [Hz]: the episode detector's (the band of ``Episode.rms_rad_s``)
BAND = tuple(EPISODE_DEFAULTS["band"])


@dataclass(frozen=True)
class Prescription:
    """Result of :func:`prescribe` (SI units).

    Attributes:
        target_reduction: the requested fraction of the tremor-band rate rms to remove.
        u_c0: prescribed co-contraction level on C0 (normalised arc length in [0, 1]).
        e_af, e_ae: the co-activation f0(u_c0) (FES excitations in [0, 1]).
        predicted_reduction: reduction computed at (e_af, e_ae) with the point estimate.
        predicted_reduction_interval: (lo, hi) central ``interval`` range over the parameter
            draws (None without a covariance).
        u_c0_interval: (lo, hi) of the smallest u_c0 reaching the target per draw (hi None
            where more than the upper quantile of draws never reach it; None without covariance).
        reachable: the point estimate reaches the target somewhere on C0.
        pulse_width [s], pulse_frequency [Hz]; pulse_amplitude: (flexor, extensor) channel
            amplitudes [A]; pulse_ok: each reaches its excitation within ``max_amplitude``.
        curve: ``u_c0`` (U,), ``e_af``, ``e_ae``, ``reduction`` (U,) of the point estimate and,
            with a covariance, ``lo``, ``hi`` (U,) the band; ``rate_rms_ratio`` (U,).
        drive: the :class:`TremorDrive`; band: (lo, hi) [Hz].
        warnings: human-readable warnings (target out of reach, predicted amplification,
            unreachable pulse amplitude, failed linearisations); assumptions: list of strings.
        n_samples: parameter draws used (0 without covariance).
        stability: ``[reference, prescribed]``: the unstimulated wrist's and the prescribed co-activation's
            ``{e_af, e_ae, abscissa_per_s, frequency_hz, checked, stable}``
            (:func:`wristjax.inference.whittle.stability_check`: the rightmost root of the linear response the
            prediction uses; an unstable one describes no stationary response and is warned about).
    """

    target_reduction: float
    u_c0: float
    e_af: float
    e_ae: float
    predicted_reduction: float
    predicted_reduction_interval: tuple | None
    u_c0_interval: tuple | None
    reachable: bool
    pulse_width: float
    pulse_frequency: float
    pulse_amplitude: tuple
    pulse_ok: tuple
    curve: dict
    drive: TremorDrive
    band: tuple
    warnings: list = field(default_factory=list)
    assumptions: list = field(default_factory=list)
    n_samples: int = 0
    stability: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-ready summary (the ``prescription`` entry of ``wristjax prescribe``'s summary.json)."""
        return dict(target_reduction=self.target_reduction, u_c0=self.u_c0, e_af=self.e_af, e_ae=self.e_ae,
                    predicted_reduction=self.predicted_reduction,
                    predicted_reduction_interval=None if self.predicted_reduction_interval is None
                    else list(self.predicted_reduction_interval),
                    u_c0_interval=None if self.u_c0_interval is None else list(self.u_c0_interval),
                    reachable=self.reachable, pulse_width_s=self.pulse_width, pulse_frequency_hz=self.pulse_frequency,
                    pulse_amplitude_a=dict(flexor=self.pulse_amplitude[0], extensor=self.pulse_amplitude[1]),
                    pulse_amplitude_ok=dict(flexor=self.pulse_ok[0], extensor=self.pulse_ok[1]),
                    drive=dict(f0_hz=float(self.drive.f0), half_width_hz=float(self.drive.half_width),
                               rms_n_m=float(self.drive.rms)),
                    band_hz=list(self.band), n_samples=self.n_samples, warnings=list(self.warnings),
                    stability=list(self.stability))


# --------------------------------------------------------------------------------------
# the reduction along C0
# --------------------------------------------------------------------------------------
def _band_grid(band, n_freq):
    """Frequencies (F,) [Hz] across the band and their trapezoid weights (F,) [Hz]."""
    f = np.linspace(band[0], band[1], int(n_freq))
    w = np.full(f.shape, f[1] - f[0])
    w[[0, -1]] *= 0.5
    return f, w


def _band_power(H_omega, S, w):
    """∫ |H_ω|² S df over the band: (..., F) complex, (..., F), (F,) -> (...)."""
    return jnp.sum(jnp.abs(H_omega) ** 2 * S * w, axis=-1)


def reduction_curve(params: Params, drive: TremorDrive, u_c0, *, band=BAND, n_freq: int = 121,
                    variant: str = "full", curve=None) -> dict:
    """Predicted tremor-band rate-rms reduction along C0 (module docstring) for the point estimate.

    The reference is the unstimulated wrist (e_af = e_ae = 0), evaluated in the same vmapped
    linearisation (:func:`wristjax.inference.whittle.rate_response`) as the points f0(u_c0) of C0
    (:func:`wristjax.f0`); C0 need not start at (0, 0) (it starts on an edge of the unit square
    where the relaxed wrist is not at θ = 0), so the reduction at u_c0 = 0 need not be 0.

    Args:
        params: unbatched :class:`~wristjax.params.Params`; drive: :class:`TremorDrive`.
        u_c0: (U,) levels in [0, 1].
        band: (lo, hi) [Hz]; n_freq: frequencies across it; variant: linearised model variant.
        curve: a precomputed :class:`~wristjax.ZeroTorqueCurve` (default: computed here).

    Returns:
        dict of numpy arrays: ``u_c0``, ``e_af``, ``e_ae``, ``reduction``, ``rate_rms_ratio``
        (= 1 - reduction), ``band_power`` (U,) [(rad/s)²], ``ok`` (U,); ``band_power_ref``
        [(rad/s)²] and ``ok_ref`` of the unstimulated wrist; ``frequency`` (F,) [Hz].
    """
    u = np.asarray(u_c0, float).ravel()
    if u.size < 1 or not np.all(np.isfinite(u)) or np.any(u < 0) or np.any(u > 1):
        raise ValueError("u_c0 must be a non-empty array of levels in [0, 1]")
    f, w = _band_grid(check_band(band), n_freq)
    curve = zero_torque_curve(params) if curve is None else curve
    ef, ee = (np.asarray(v) for v in c0_point(curve, jnp.asarray(u)))
    H_om, lin, _ = rate_response(params, drive, jnp.asarray(np.concatenate([[0.0], ef])),
                                 jnp.asarray(np.concatenate([[0.0], ee])), jnp.asarray(f), variant=variant)
    P = np.asarray(_band_power(np.asarray(H_om), np.asarray(drive_psd(drive, f)), w))
    ok = np.asarray(lin.ok)
    ratio = np.sqrt(P[1:] / P[0])
    return dict(u_c0=u, e_af=ef, e_ae=ee, reduction=1.0 - ratio, rate_rms_ratio=ratio, band_power=P[1:],
                ok=ok[1:], band_power_ref=float(P[0]), ok_ref=bool(ok[0]), frequency=f)


def _first_crossing(u, red, target):
    """Index k with red[k] < target <= red[k + 1] (first such), or None."""
    hit = np.flatnonzero(red >= target)
    if hit.size == 0:
        return None
    k = int(hit[0])
    return max(k - 1, 0)


# --------------------------------------------------------------------------------------
# the covariance: named handles -> relative factors of draws
# --------------------------------------------------------------------------------------
def _cov_parts(covariance):
    """(names, estimates or None, cov) from a result object or a dict."""
    get = covariance.get if isinstance(covariance, dict) else (lambda k: getattr(covariance, k, None))
    names, est = get("names"), get("estimates")
    cov = get("cov") if get("cov") is not None else get("covariance")
    if names is None or cov is None:
        raise ValueError("covariance: give an object or dict with 'names' and 'cov' (or 'covariance') and "
                         "'estimates'")
    names = [str(n) for n in names]
    cov = np.asarray(cov, float)
    if cov.shape != (len(names), len(names)):
        raise ValueError(f"covariance: 'cov' must be ({len(names)}, {len(names)}) for names {names}, got {cov.shape}")
    if not np.all(np.isfinite(cov)):
        raise ValueError("covariance: 'cov' has non-finite entries (a parameter the fit could not identify); "
                         "drop it or fix it before prescribing")
    if est is not None:
        est = np.asarray(est, float).ravel()
        if est.shape != (len(names),):
            raise ValueError(f"covariance: 'estimates' must have {len(names)} values, got {est.shape}")
    return names, est, cov


def _drive_base(name):
    for pre in ("drive_", "tremor_", "drive."):
        if name.startswith(pre) and name[len(pre):] in DRIVE_NAMES:
            return name[len(pre):]
    return name if name in DRIVE_NAMES else None


def _classify(names, est, params, drive):
    """Used names -> (index, kind, entry, nominal); ignored names."""
    used, ignored = [], []
    for i, nm in enumerate(names):
        db = _drive_base(nm)
        if db is not None:
            nominal = float(getattr(drive, db)) if est is None else float(est[i])
            used.append((i, "drive", db, nominal))
            continue
        try:
            base, mus, _ = split_handle(nm, "covariance")
        except ValueError:
            ignored.append(nm)
            continue
        if base in JOINT_FIELDS or (base in MUSCLE_FIELDS and mus is not None):
            entry = parse_handle(nm, params, "covariance")
            cur = np.asarray(getattr(params.joint if base in JOINT_FIELDS else params.muscles, base), float)
            nominal = float(cur if entry[1] < 0 else cur[entry[1]]) if est is None else float(est[i])
            used.append((i, "model", entry, nominal))
        elif base in MUSCLE_FIELDS:  # a scale factor of every muscle (as in fit): nominal = its estimate
            used.append((i, "model", (base, -1, -1), 1.0 if est is None else float(est[i])))
        else:
            ignored.append(nm)
    for _, _, _, nominal in used:
        if not (math.isfinite(nominal) and nominal != 0.0):
            raise ValueError(f"covariance: estimates must be finite and non-zero for relative draws, got {nominal}")
    return used, ignored


def _draw_factors(key, used, cov, n_samples, floor=0.05):
    """(S, P) relative factors x / nominal of draws x ~ N(nominal, cov); clipped at ``floor``."""
    idx = np.array([u[0] for u in used])
    C = cov[np.ix_(idx, idx)]
    nom = np.array([u[3] for u in used])
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    L = V * np.sqrt(np.clip(w, 0.0, None))
    z = np.asarray(jax.random.normal(key, (n_samples, len(used))))
    fac = 1.0 + (z @ L.T) / nom
    n_clip = int(np.sum(np.any(fac < floor, axis=1)))
    return np.maximum(fac, floor), n_clip


def _sampled_power(params, drive, entries, fac_model, fac_drive, e_af, e_ae, f, w, variant):
    """Band power (S, U) and ok (S, U) of every draw at the co-activations (U,): one vmapped call."""
    modes = ["scale"] * len(entries)

    @jax.jit
    def run(fm, fd):
        def one(fm_s, fd_s):
            p = apply_handles(params, entries, fm_s, modes) if entries else params
            d = TremorDrive(drive.f0 * fd_s[0], drive.half_width * fd_s[1], drive.rms * fd_s[2])
            H, lin, _ = rate_response(p, d, e_af, e_ae, f, variant=variant)
            return _band_power(H, drive_psd(d, f), w), lin.ok
        return jax.vmap(one)(fm, fd)

    P, ok = run(jnp.asarray(fac_model), jnp.asarray(fac_drive))
    return np.asarray(P), np.asarray(ok)


def _crossing_u(u, red, target):
    """Per row of red (S, U): the smallest u (linear interpolation) where red >= target, else inf."""
    out = np.full(red.shape[0], np.inf)
    for s in range(red.shape[0]):
        hit = np.flatnonzero(red[s] >= target)
        if hit.size:
            k = int(hit[0])
            if k == 0:
                out[s] = u[0]
            else:
                r0, r1 = red[s, k - 1], red[s, k]
                out[s] = u[k - 1] + (u[k] - u[k - 1]) * (target - r0) / max(r1 - r0, 1e-300)
    return out


# --------------------------------------------------------------------------------------
# recruitment inversion: excitation -> pulse amplitude
# --------------------------------------------------------------------------------------
def _channel_means(params, e_m):
    ch = np.asarray(params.muscles.channels)
    return jnp.stack([jnp.mean(e_m[..., ch == c], axis=-1) if np.any(ch == c) else jnp.zeros(e_m.shape[:-1])
                      for c in (0, 1)], axis=-1)


def channel_excitation(params: Params, amplitude, pulse_width, pulse_frequency):
    """Time-mean FES excitation of pulse trains, as the simulator's recruitment model gives it.

    Per muscle e = e_as(i, p) · mean e_at(f, p) (:func:`wristjax.fes.spatial_recruitment`,
    :func:`wristjax.fes.temporal_mean_steady`), i the amplitude of the muscle's channel.

    Args:
        params: :class:`~wristjax.params.Params`.
        amplitude: (..., 2) pulse amplitudes (flexor, extensor channel) [A].
        pulse_width: [s]; pulse_frequency: [Hz] (scalars or broadcastable).

    Returns:
        (per-muscle excitation (..., M), per-channel mean excitation (..., 2)), in [0, 1].
    """
    mp = params.muscles
    ch = np.asarray(mp.channels, dtype=np.int32)
    amp_m = jnp.take(jnp.asarray(amplitude), ch, axis=-1)
    e_as = spatial_recruitment(amp_m, pulse_width, mp.i_rh, mp.p_ch, mp.x_mid, mp.x_slope)
    e_at = temporal_mean_steady(pulse_frequency, pulse_width, mp.k_ea_rise, mp.T_ea_rise, mp.T_ea_fall)
    e = e_as * e_at
    return e, _channel_means(params, e)


def pulse_amplitudes(params: Params, e_af, e_ae, *, pulse_width: float = 250e-6, pulse_frequency: float = 40.0,
                     max_amplitude: float = 0.1, n_iter: int = 80) -> dict:
    """Pulse amplitude per channel whose time-mean excitation is (e_af, e_ae): the recruitment inverted.

    Bisection on [0, ``max_amplitude``] of :func:`channel_excitation` (monotone in the amplitude);
    where a channel drives several muscles with different recruitment parameters, its mean
    excitation over them is matched (each muscle's own value is returned too).

    Args:
        params: :class:`~wristjax.params.Params`; e_af, e_ae: target excitations in [0, 1].
        pulse_width [s], pulse_frequency [Hz]: of both channels; max_amplitude: [A].
        n_iter: bisection steps (the bracket shrinks 2^n_iter-fold).

    Returns:
        dict: ``amplitude`` (2,) [A], ``ok`` (2,) bools (target reached within max_amplitude;
        else the amplitude is max_amplitude), ``excitation`` (2,) achieved channel means and
        ``muscle_excitation`` (M,).
    """
    for name, v in (("pulse_width", pulse_width), ("pulse_frequency", pulse_frequency),
                    ("max_amplitude", max_amplitude)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number (SI), got {v!r}")
    target = np.array([e_af, e_ae], float)
    if not np.all(np.isfinite(target)) or np.any(target < 0) or np.any(target > 1):
        raise ValueError(f"e_af, e_ae must lie in [0, 1], got {target.tolist()}")
    tgt = jnp.asarray(target)

    def body(_, lohi):
        lo, hi = lohi
        mid = 0.5 * (lo + hi)
        _, e = channel_excitation(params, mid, pulse_width, pulse_frequency)
        below = e < tgt
        return jnp.where(below, mid, lo), jnp.where(below, hi, mid)

    lo0 = jnp.zeros(2, tgt.dtype)
    hi0 = jnp.full(2, max_amplitude, tgt.dtype)
    _, hi = jax.lax.fori_loop(0, int(n_iter), body, (lo0, hi0))
    _, e_max = channel_excitation(params, hi0, pulse_width, pulse_frequency)
    ok = np.asarray(e_max) >= target - 1e-12
    amp = np.where(target > 0, np.asarray(hi), 0.0)
    e_m, e_c = channel_excitation(params, jnp.asarray(amp), pulse_width, pulse_frequency)
    return dict(amplitude=amp, ok=ok, excitation=np.asarray(e_c), muscle_excitation=np.asarray(e_m))


# --------------------------------------------------------------------------------------
# the prescription
# --------------------------------------------------------------------------------------
def _check_prescribe(params, drive, target_reduction, n_u, n_freq, n_samples, interval, pulse_width,
                      pulse_frequency, max_amplitude, covariance):
    if not isinstance(params, Params):
        raise ValueError(f"params must be a wristjax Params, got {type(params).__name__}")
    if not isinstance(drive, TremorDrive):
        raise ValueError(f"drive must be a TremorDrive (f0 [Hz], half_width [Hz], rms [N·m]), got "
                         f"{type(drive).__name__}")
    for k in ("f0", "half_width", "rms"):
        v = float(np.asarray(getattr(drive, k)))
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"drive.{k} must be a positive finite number, got {v!r}")
    if not (isinstance(target_reduction, (int, float)) and 0 < target_reduction < 1):
        raise ValueError(f"target_reduction must lie in (0, 1) (a fraction of the rate rms), got {target_reduction!r}")
    for name, v, lo in (("n_u", n_u, 3), ("n_freq", n_freq, 8), ("n_samples", n_samples, 2)):
        if not (isinstance(v, int) and v >= lo):
            raise ValueError(f"{name} must be an int >= {lo}, got {v!r}")
    if not (isinstance(interval, float) and 0 < interval < 1):
        raise ValueError(f"interval must be a fraction in (0, 1), got {interval!r}")
    for name, v in (("pulse_width", pulse_width), ("pulse_frequency", pulse_frequency),
                    ("max_amplitude", max_amplitude)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number (SI), got {v!r}")
    if covariance is not None:
        _cov_parts(covariance)


def _choose(params, drive, rc, target, band, n_freq, variant, curve, warn):
    """(u*, e_af*, e_ae*, reduction at u*, reachable) from the coarse curve, refined inside its bracket."""
    u, red = rc["u_c0"], np.where(rc["ok"], rc["reduction"], np.nan)
    if not rc["ok_ref"]:
        raise ValueError("params: the linearisation of the unstimulated wrist failed (its equilibrium did not "
                         "converge); no reference for the reduction")
    if not np.all(rc["ok"]):
        warn.append(f"the linearisation failed (equilibrium not converged) at u_c0 = "
                    f"{np.round(u[~rc['ok']], 3).tolist()}; those points are left out")
    neg = np.flatnonzero(red < -1e-9)
    if neg.size:
        warn.append(f"the model predicts amplification (reduction < 0, down to {np.nanmin(red):+.3f}) for u_c0 in "
                    f"[{u[neg[0]]:.3g}, {u[neg[-1]]:.3g}]")
    k = _first_crossing(u, np.nan_to_num(red, nan=-np.inf), target)
    if k is None:
        j = int(np.nanargmax(red))
        warn.append(f"target reduction {target:.0%} is out of reach on C0: the largest predicted reduction is "
                    f"{red[j]:.3f} at u_c0 = {u[j]:.3g} (prescribed there instead)")
        return float(u[j]), float(rc["e_af"][j]), float(rc["e_ae"][j]), float(red[j]), False
    if k == 0 and red[0] >= target:  # C0's start already reaches it
        return float(u[0]), float(rc["e_af"][0]), float(rc["e_ae"][0]), float(red[0]), True
    fine = np.linspace(u[k], u[k + 1], len(u))  # same shape: no new compile
    rf = reduction_curve(params, drive, fine, band=band, n_freq=n_freq, variant=variant, curve=curve)
    redf = np.where(rf["ok"], rf["reduction"], -np.inf)
    hit = np.flatnonzero(redf >= target)
    j = int(hit[0]) if hit.size else len(fine) - 1
    return float(fine[j]), float(rf["e_af"][j]), float(rf["e_ae"][j]), float(rf["reduction"][j]), True


def _uncertainty(params, drive, covariance, rc, u_star, curve, target, f, w, variant, n_samples, interval, key,
                 warn, notes):
    """Band (lo, hi) along the grid, the interval at u*, the u_c0 interval, draws used."""
    names, est, cov = _cov_parts(covariance)
    used, ignored = _classify(names, est, params, drive)
    if ignored:
        notes.append(f"covariance names not used by the prescription (not model or drive handles): {ignored}")
    if not used:
        warn.append("the covariance names no model or drive parameter: no uncertainty band")
        return None
    fac, n_clip = _draw_factors(key, used, cov, n_samples)
    model = [(j, u[2]) for j, u in enumerate(used) if u[1] == "model"]
    fm = fac[:, [j for j, _ in model]] if model else np.zeros((n_samples, 0))
    fd = np.ones((n_samples, 3))
    for j, u in enumerate(used):
        if u[1] == "drive":
            fd[:, DRIVE_NAMES.index(u[2])] = fac[:, j]
    uc_ = rc["u_c0"]
    k = int(np.clip(np.searchsorted(uc_, u_star) - 1, 0, len(uc_) - 2))
    # the coarse grid, a fine grid inside the bracket of u* (the draws' crossings lie mostly there) and u*
    ug = np.sort(np.concatenate([uc_, np.linspace(uc_[k], uc_[k + 1], len(uc_))[1:-1], [u_star]]))
    js = int(np.flatnonzero(ug == u_star)[0])
    ef, ee = (np.concatenate([[0.0], np.asarray(v)]) for v in c0_point(curve, jnp.asarray(ug)))  # 0: no FES
    P, ok = _sampled_power(params, drive, [e for _, e in model], fm, fd, ef, ee, f, w, variant)
    good = np.all(ok, axis=1) & np.all(np.isfinite(P), axis=1) & (P[:, 0] > 0)
    if good.sum() < 2:
        warn.append("fewer than two parameter draws gave a converged linearisation: no uncertainty band")
        return None
    red = 1.0 - np.sqrt(P[good, 1:] / P[good, :1])
    q = ((1 - interval) / 2, (1 + interval) / 2)
    lo, hi = np.quantile(red, q, axis=0)
    uc = np.quantile(_crossing_u(ug, red, target), q)
    notes.append(f"uncertainty: {int(good.sum())} of {n_samples} draws from N(estimate, cov) over "
                 f"{[names[u[0]] for u in used]} (draws with a failed linearisation dropped: "
                 f"{int((~good).sum())}; draws with a factor clipped at 0.05 of the estimate: {n_clip}); each draw "
                 f"is evaluated at the prescribed co-activations, not on its own C0; band = central "
                 f"{interval:.0%} of the draws")
    return dict(u=ug, lo=lo, hi=hi, at=(float(lo[js]), float(hi[js])),
                u_interval=tuple(None if not math.isfinite(v) else float(v) for v in uc), n=int(good.sum()))


def prescribe(params: Params, drive: TremorDrive, *, covariance=None, target_reduction: float = 0.5,
              pulse_width: float = 250e-6, pulse_frequency: float = 40.0, band=BAND, n_u: int = 41,
              n_freq: int = 121, n_samples: int = 64, interval: float = 0.9, key=None, variant: str = "full",
              max_amplitude: float = 0.1, curve=None) -> Prescription:
    """The co-contraction on C0 predicted to reduce the tremor-band rate rms by ``target_reduction``.

    Args:
        params: the identified patient (:class:`~wristjax.params.Params`, unbatched).
        drive: the tremor moment (:class:`TremorDrive`: f0 [Hz], half_width [Hz], rms [N·m]).
        covariance: None, or an object / dict with ``names``, ``cov`` (or ``covariance``) (P, P)
            and ``estimates`` (P,) over named handles (module docstring), e.g. a
            :class:`~wristjax.FitResult` (then ``prescribe(res.params, drive, covariance=res)``).
        target_reduction: fraction of the tremor-band angular-rate rms to remove, in (0, 1).
        pulse_width [s], pulse_frequency [Hz]: of the FES pulse trains (both channels).
        band: (lo, hi) [Hz] of the tremor band (default: the episode detector's band).
        n_u: points along C0 (the coarse grid; the same number again inside the bracket).
        n_freq: frequencies across the band; n_samples: parameter draws (with a covariance).
        interval: central probability of the reported intervals; key: ``jax.random`` key.
        variant: linearised model variant ("full", "simplified"); max_amplitude: [A] cap of the
            pulse-amplitude inversion; curve: a precomputed :class:`~wristjax.ZeroTorqueCurve`.

    Returns:
        :class:`Prescription` (its ``warnings`` name an unreachable target or amplification).

    Raises:
        ValueError: a bad argument (named), no zero-torque curve, a malformed covariance.
    """
    _check_prescribe(params, drive, target_reduction, n_u, n_freq, n_samples, interval, pulse_width, pulse_frequency,
                     max_amplitude, covariance)
    band = check_band(band)
    curve = zero_torque_curve(params) if curve is None else curve
    if not bool(np.asarray(curve.exists)):
        raise ValueError("params: the zero-torque curve C0 does not cross the unit square; nothing to prescribe")
    warn, notes = [], []
    u = np.linspace(0.0, 1.0, n_u)
    rc = reduction_curve(params, drive, u, band=band, n_freq=n_freq, variant=variant, curve=curve)
    u_s, ef, ee, red_s, reachable = _choose(params, drive, rc, target_reduction, band, n_freq, variant, curve, warn)
    pa = pulse_amplitudes(params, ef, ee, pulse_width=pulse_width, pulse_frequency=pulse_frequency,
                          max_amplitude=max_amplitude)
    for c, name in enumerate(("flexor", "extensor")):
        if not pa["ok"][c]:
            warn.append(f"{name} channel: excitation {(ef, ee)[c]:.3f} needs more than max_amplitude = "
                        f"{max_amplitude:g} A at {pulse_width * 1e6:g} µs, {pulse_frequency:g} Hz")
    stab = stability_check(params, drive, [[0.0, 0.0], [ef, ee]], variant=variant)
    for st, what in zip(stab, ("the unstimulated wrist (the reference of the reduction)",
                               "the prescribed co-activation"), strict=True):
        if not st["checked"]:
            warn.append(f"{what}: the stability of its linear response could not be checked (roots or equilibrium "
                        "not converged); check the reduction by simulation (simulated_reduction)")
        elif not st["stable"]:
            warn.append(f"{what}: the linear response is unstable (root {st['abscissa_per_s']:+.1f} /s at "
                        f"{st['frequency_hz']:.1f} Hz): the nonlinear model leaves that equilibrium for a reflex "
                        "limit cycle and the linear prediction there describes no stationary response; check the "
                        "reduction by simulation (simulated_reduction, `wristjax prescribe --simulate-check`)")
    curve_out = dict(u_c0=rc["u_c0"], e_af=rc["e_af"], e_ae=rc["e_ae"], reduction=rc["reduction"],
                     rate_rms_ratio=rc["rate_rms_ratio"], ok=rc["ok"])
    interval_at = u_interval = None
    n_used = 0
    if covariance is not None:
        f, w = _band_grid(band, n_freq)
        unc = _uncertainty(params, drive, covariance, rc, u_s, curve, target_reduction, f, w, variant, n_samples,
                           interval, jax.random.PRNGKey(0) if key is None else key, warn, notes)
        if unc is not None:
            curve_out.update(band_u_c0=unc["u"], lo=unc["lo"], hi=unc["hi"])
            interval_at, u_interval, n_used = unc["at"], unc["u_interval"], unc["n"]
    else:
        notes.append("no parameter covariance given: no uncertainty band")
    assumptions = [
        f"prediction from the exact small-signal linearisation of the {variant} model about each co-activation's "
        "equilibrium (wristjax.linear): valid for small tremor amplitudes; large tremor is not linear",
        f"reduction = 1 - (tremor-band angular-rate rms with stimulation) / (without), over {band[0]:g}-{band[1]:g} Hz, "
        f"for a stationary narrow-band drive (f0 {float(drive.f0):.3g} Hz, half-width {float(drive.half_width):.3g} Hz); "
        "the drive's rms cancels",
        "co-contraction on the zero-torque curve C0 (no steady wrist deflection) as constant excitations; the pulse "
        "amplitudes give the same time-mean excitation through the recruitment model (the e_at ripple at the pulse "
        "frequency, fatigue and electrode placement are not modelled)",
    ] + notes
    return Prescription(target_reduction=float(target_reduction), u_c0=u_s, e_af=ef, e_ae=ee,
                        predicted_reduction=red_s, predicted_reduction_interval=interval_at,
                        u_c0_interval=u_interval, reachable=reachable, pulse_width=float(pulse_width),
                        pulse_frequency=float(pulse_frequency),
                        pulse_amplitude=tuple(float(a) for a in pa["amplitude"]),
                        pulse_ok=tuple(bool(o) for o in pa["ok"]), curve=curve_out, drive=drive, band=band,
                        warnings=warn, assumptions=assumptions, n_samples=n_used, stability=stab)


def simulated_reduction(params: Params, drive: TremorDrive, e_af: float, e_ae: float, *, band=BAND,
                        duration: float = 30.0, key=None, variant: str = "full", skip: float = 3.0) -> dict:
    """The tremor-band rate-rms reduction simulated under one drive realisation: a check of the linear prediction.

    The nonlinear model (:func:`wristjax.simulate`, default step) runs ``duration`` seconds with and
    without the co-activation under the same realisation of the drive (:func:`wristjax.drive_signal`,
    1 ms samples), so the ratio's sampling error is far below either rms's; the rate (1 kHz samples) is
    band-passed (:func:`wristjax.signal.bandpass`) and its rms taken after ``skip`` seconds (the start
    transient) and before the last second (the filter's edge).  Where the model is not linear at the
    tremor's amplitude (e.g. a spindle at its threshold at rest, full model) this differs from the
    :func:`prescribe` figure.

    Args:
        params: :class:`~wristjax.params.Params`; drive: :class:`TremorDrive`; e_af, e_ae: the
            co-activation (FES excitations in [0, 1]); band: (lo, hi) [Hz]; duration [s] (> skip + 2);
            key: ``jax.random`` key of the realisation (default PRNGKey(0)); variant: "full" or
            "simplified"; skip [s].

    Returns:
        dict: ``reduction`` 1 - rms_on / rms_off, ``rms_off``, ``rms_on`` [rad/s], ``duration_s``.
    """
    lo, hi = check_band(band)
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > skip + 2.0):
        raise ValueError(f"duration must exceed skip + 2 s = {skip + 2.0:g} s, got {duration!r}")
    key = jax.random.PRNGKey(0) if key is None else key
    m_e = drive_signal(key, drive, duration=float(duration) + 0.01)
    rms = []
    for ef, ee in ((0.0, 0.0), (float(e_af), float(e_ae))):
        inp = make_inputs(params.n_muscles, e_af=ef, e_ae=ee, M_e=m_e)
        tr = simulate(params, inp, duration=float(duration), variant=variant, save_every=5)  # 1 ms samples
        om = np.asarray(tr.omega)
        if not np.all(np.isfinite(om)):
            raise ValueError(f"simulated_reduction: the simulation at e_af={ef:g}, e_ae={ee:g} produced NaN")
        w = np.asarray(bandpass(om, 1000.0, lo, hi))
        rms.append(float(np.sqrt(np.mean(w[int(skip * 1000):-1000] ** 2))))
    return dict(reduction=1.0 - rms[1] / rms[0], rms_off=rms[0], rms_on=rms[1], duration_s=float(duration))


def drive_from_episodes(params: Params, episodes, *, band=BAND, n_freq: int = 121, variant: str = "full"):
    """Spectral-moment estimate of the tremor drive from detected episodes (a stand-in for a likelihood fit).

    f0 = the duration-weighted mean of the episodes' rate peak frequencies [Hz]; half_width = the
    duration-weighted mean of half their half-power bandwidths [Hz] (the rate's, not the moment's:
    the wrist's |H_ω|² is taken as flat across the peak); rms [N·m] such that the linear
    response of the unstimulated wrist (:func:`wristjax.impedance_at` at e = 0) gives the
    episodes' tremor-band rate rms: rms_M = rms_ω / sqrt(∫_band |H_ω|² S₁ df), S₁ the PSD of the
    same drive with unit rms.

    Args:
        params: :class:`~wristjax.params.Params`; episodes: a
            :class:`~wristjax.data.TremorEpisodes` or a sequence of
            :class:`~wristjax.data.Episode`; band: (lo, hi) [Hz] of the episodes' rms.
        n_freq: frequencies across the band; variant: linearised variant.

    Returns:
        (:class:`TremorDrive`, dict of the inputs: ``rate_rms_rad_s``, ``peak_frequency_hz``,
        ``half_width_hz``, ``gain_rad_s_per_n_m`` (the rms gain sqrt(∫|H_ω|² S₁ df))).

    Raises:
        ValueError: no episodes, or none with a finite peak and rms.
    """
    eps = list(getattr(episodes, "episodes", episodes))
    rows = [e for e in eps if math.isfinite(e.peak_frequency_hz) and math.isfinite(e.rms_rad_s) and e.rms_rad_s > 0]
    if not rows:
        raise ValueError("episodes: no tremor episode with a finite peak frequency and rms; nothing to estimate "
                         "the drive from (lower the detector's ratio_threshold / min_duration?)")
    wts = np.array([max(e.duration_s, 1e-9) for e in rows])
    f_pk = float(np.average([e.peak_frequency_hz for e in rows], weights=wts))
    hw_vals = np.array([0.5 * e.bandwidth_hz for e in rows])
    fin = np.isfinite(hw_vals) & (hw_vals > 0)
    res = min(e.resolution_hz for e in rows)
    hw = float(np.average(hw_vals[fin], weights=wts[fin])) if fin.any() else 0.5 * res
    hw = max(hw, 0.5 * res)
    rms_w = float(np.sqrt(np.average([e.rms_rad_s ** 2 for e in rows], weights=wts)))
    f, w = _band_grid(check_band(band), n_freq)
    H = 2j * np.pi * f * np.asarray(impedance_at(params, 0.0, 0.0, f, variant=variant)["H_theta"])
    gain = float(np.sqrt(np.asarray(_band_power(H, drive_psd(TremorDrive(f_pk, hw, 1.0), f), w))))
    drive = TremorDrive(f0=f_pk, half_width=hw, rms=rms_w / gain)
    return drive, dict(rate_rms_rad_s=rms_w, peak_frequency_hz=f_pk, half_width_hz=hw, gain_rad_s_per_n_m=gain)
