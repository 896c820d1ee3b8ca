"""Fitting the model and an unknown stochastic tremor drive by the Whittle likelihood (issue 14, item 4).

:func:`fit_whittle` (also ``wristjax.fit_whittle``) fits free model parameters (the names of
:func:`wristjax.fit`: ``k_p``, ``b_p``, ``F0`` (a scale), ``F0[FCR]``, ``l_ts``, ``k_rfs`` ...) together
with the drive's statistics and the gyroscope noise (:data:`WHITTLE_FIELDS`) to the periodograms of an
angular-rate trace cut into segments of constant condition (:mod:`.whittle` gives the likelihood).

Identifiability (stated in every result's ``assumptions``):

* From kinematics alone J, the F0 scales, k_p, b_p and the drive's rms scale together exactly (the
  equation of motion divided by a common factor; only gravity and the range-of-motion terms break it):
  J is held at ``params0``'s value unless freed, and a fit freeing all of them is refused
  (``ValueError`` naming them).
* A gyroscope bias (and drift) changes only f ≈ 0: not identified by Whittle (refused as a free name).
* A recording with **no FES condition** sees the wrist at one operating point only: the data give the
  product |H_ω(f)|² G(f) there, so the muscle parameters (F0, tendon, reflex) and the passive stiffness
  k_p trade off with the drive's spectral shape and rms; hold them and read the estimates as conditional
  on them.  The default free set is then the drive's f0, half_width, rms, the gyroscope noise and the
  passive joint damping b_p: with J held, b_p sets the width of the rest posture's own resonance, which
  the drive's resonator cannot imitate (on the shipped watch trace freeing b_p lowers the NLL by 10.6,
  freeing k_p as well by 0.9 more, with k_p running to 0.01 N·m/rad: ``benchmarks/whittle_real_trace.py``).

Model spectrum (``spectrum=``): the linearisation at each condition's equilibrium (default), or simulations
of the nonlinear model (:mod:`.whittle_sim`; measured: in the simplified model it changes no coverage, and
the full model at rest is too sensitive to its parameters for pathwise derivatives,
``benchmarks/results/simulated_spectrum.md``).  Errors (``covariance=``): :mod:`.whittle_result`, and the
parametric bootstrap :mod:`.whittle_bootstrap`.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from ..data.recordings import Recording
from ..params import Params, default_params
from ..progress import reporter
from ..signal import check_band
from ..tremor.stochastic import TremorDrive, drive_psd, fit_resonator_psd
from . import lm
from .problem import FreeParam, FreeSpace, apply_free, natural, parse_free
from .whittle_result import BLOCK_HZ, COVARIANCE_METHODS, WhittleResult, build_result
from .whittle import (WHITTLE_BAND, WhittleSegment, rate_response, autocovariance_from_psd, deviance_slope,
                      expected_periodogram, periodogram, whittle_nll)
from .whittle_bootstrap import parametric_bootstrap
from .whittle_sim import SPECTRA, _n_buffer, check_sim_options, simulated_autocovariance, simulated_rates

__all__ = ["WHITTLE_FIELDS", "SCALE_SYMMETRY", "WhittleProblem", "WhittleResult", "make_whittle_problem",
           "fit_whittle", "recording_segments", "episode_segments", "dominant_episodes", "check_scale_symmetry",
           "DEFAULT_FREE_NO_FES", "DOMINANT_OFFSET_HZ", "lm_options", "lm_solve"]

#: Whittle-only free names: (unit, default start)
WHITTLE_FIELDS = {"drive_f0": ("Hz", 5.0), "drive_half_width": ("Hz", 0.3), "drive_rms": ("N m", 0.1),
                  "gyro_noise": ("rad/s", 0.02)}
#: the exact scale symmetry of kinematics-only data (module docstring)
SCALE_SYMMETRY = ("J", "F0", "k_p", "b_p", "drive_rms")
_NOT_WHITTLE = {"bias": "a gyroscope bias changes only f = 0, which the Whittle likelihood does not see",
                "drift": "a bias drift lives below the band (f < 1 Hz) the Whittle likelihood uses",
                "tremor_amplitude": "the sinusoidal drive belongs to wristjax.fit; use drive_rms",
                "tremor_frequency": "the sinusoidal drive belongs to wristjax.fit; use drive_f0",
                "tremor_phase": "a stochastic drive has no phase"}
DEFAULT_FREE_FES = ("k_p", "b_p", "F0", "drive_f0", "drive_half_width", "drive_rms", "gyro_noise")
#: no FES condition: the drive, the gyroscope noise and the rest joint damping (module docstring)
DEFAULT_FREE_NO_FES = ("b_p", "drive_f0", "drive_half_width", "drive_rms", "gyro_noise")


# --------------------------------------------------------------------------------------
# segments
# --------------------------------------------------------------------------------------
#: seconds dropped after each condition change (and at t[0]).  Measured (benchmarks/whittle_coverage.py,
#: simplified model, no drive, no noise): after an FES switch to the C0 point u_c0 = 0.5 the settling
#: transient still puts 6.8e-6 (rad/s)²/Hz into 1-3 Hz of a segment starting 1 s after the switch (the
#: gyroscope floor at 0.02 rad/s, 100 Hz is 8e-6) and 2.2e-7 when it starts 2 s after; with 1 s the
#: coverage study overestimated the gyroscope noise by 7 % (+0.85 s.e.), with 2 s by -2.5 % (-0.19 s.e.).
SKIP_S = 2.0


def recording_segments(recording: Recording, *, skip: float = SKIP_S, min_duration: float = 2.0) -> list:
    """Constant-condition segments of a recording from its excitation columns.

    A new segment starts at t[0] and wherever ``excitation_flexor`` / ``excitation_extensor``
    change; its first ``skip`` seconds are dropped (the transient of the switch, and at t[0] the
    wrist starting at rest while the drive is already stationary).  Segments shorter than
    ``min_duration`` [s] after that are dropped.  Default ``skip`` :data:`SKIP_S` (2 s: why, there).

    Raises:
        ValueError: pulse-train columns (the Whittle fit needs the excitation at each condition:
            give ``excitation_*`` columns), bad ``skip``/``min_duration``, no segment left.
    """
    if not (skip >= 0 and min_duration > 0):
        raise ValueError(f"skip must be >= 0 s and min_duration > 0 s, got {skip!r}, {min_duration!r}")
    pulse = [k for k in recording.stim if k.startswith("amplitude_")]
    if pulse:
        raise ValueError(f"recording: column {pulse[0]!r} is a pulse train; the Whittle fit needs constant FES "
                         f"excitations per segment (excitation_flexor / excitation_extensor columns)")
    t = np.asarray(recording.t, float)
    ef = np.asarray(recording.stim.get("excitation_flexor", np.zeros_like(t)), float)
    ee = np.asarray(recording.stim.get("excitation_extensor", np.zeros_like(t)), float)
    change = np.flatnonzero((np.diff(ef) != 0) | (np.diff(ee) != 0)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [t.size]])
    dt = 1.0 / recording.sampling_rate
    segs = []
    for a, b in zip(starts, ends, strict=True):
        t0, t1 = t[a] + skip, t[b - 1] + dt
        if t1 - t0 >= min_duration - 1e-9:
            on = ef[a] > 0 or ee[a] > 0
            segs.append(WhittleSegment(float(t0), float(t1), float(ef[a]), float(ee[a]),
                                       f"FES {'on' if on else 'off'} (e_af={ef[a]:.3g}, e_ae={ee[a]:.3g})"))
    if not segs:
        raise ValueError(f"recording: no constant-condition segment of >= {min_duration} s after skipping {skip} s")
    return segs


def episode_segments(episodes, *, e_af: float = 0.0, e_ae: float = 0.0, skip: float = 0.0,
                     min_duration: float = 2.0) -> list:
    """Segments from tremor episodes (:func:`wristjax.detect_episodes` or its ``.episodes``).

    Args:
        episodes: :class:`~wristjax.data.TremorEpisodes` or a sequence of
            :class:`~wristjax.data.Episode`; e_af, e_ae: the (constant) FES of all of them (no FES: 0);
        skip: seconds dropped at each start; min_duration: shorter segments are dropped [s].
    """
    eps = getattr(episodes, "episodes", episodes)
    segs = [WhittleSegment(e.t_start_s + skip, e.t_end_s, float(e_af), float(e_ae), f"episode {i}")
            for i, e in enumerate(eps) if e.t_end_s - e.t_start_s - skip >= min_duration - 1e-9]
    if not segs:
        raise ValueError(f"episodes: no tremor episode of >= {min_duration} s")
    return segs


#: default largest distance [Hz] of an episode's peak from the median frame peak for :func:`dominant_episodes`
DOMINANT_OFFSET_HZ = 0.75


def dominant_episodes(episodes, *, max_offset_hz: float = DOMINANT_OFFSET_HZ):
    """The episodes of the patient's dominant tremor state, for one stationary drive.

    A stationary drive has one peak; a patient's tremor peak can move between episodes (3.1-6.4 Hz on
    the shipped watch trace), and pooling them all would fit one broad or misplaced drive.  Kept: the
    episodes whose ``peak_frequency_hz`` lies within ``max_offset_hz`` of the median of the frame peaks
    (``episodes.distribution["median_hz"]``, each tremor frame counted once, so the state the patient
    spends most time in); the others are returned with the reason.

    Args:
        episodes: :class:`~wristjax.data.TremorEpisodes`; max_offset_hz: [Hz] (> 0).

    Returns:
        (kept list of :class:`~wristjax.data.Episode`, info dict: ``median_frame_peak_hz``,
        ``max_offset_hz``, ``used`` / ``excluded`` lists of ``{index, t_start_s, t_end_s,
        peak_frequency_hz, reason}``).

    Raises:
        ValueError: bad ``max_offset_hz``, no episode kept.
    """
    if not (np.isfinite(max_offset_hz) and max_offset_hz > 0):
        raise ValueError(f"max_offset_hz must be > 0 Hz, got {max_offset_hz!r}")
    eps = list(episodes.episodes)
    med = float(episodes.distribution["median_hz"])
    used, excluded, kept = [], [], []
    for i, e in enumerate(eps):
        d = e.peak_frequency_hz - med
        row = dict(index=i, t_start_s=e.t_start_s, t_end_s=e.t_end_s, peak_frequency_hz=e.peak_frequency_hz)
        if np.isfinite(d) and abs(d) <= max_offset_hz:
            kept.append(e)
            used.append(dict(row, reason=f"peak {e.peak_frequency_hz:.2f} Hz within {max_offset_hz:g} Hz of the "
                                         f"median frame peak {med:.2f} Hz"))
        else:
            excluded.append(dict(row, reason=f"peak {e.peak_frequency_hz:.2f} Hz is {abs(d):.2f} Hz from the median "
                                             f"frame peak {med:.2f} Hz (another tremor state; one stationary drive "
                                             f"cannot have both peaks)"))
    if not kept:
        raise ValueError(f"episodes: none has its peak within {max_offset_hz:g} Hz of the median frame peak "
                         f"{med:.2f} Hz")
    return kept, dict(median_frame_peak_hz=med, max_offset_hz=float(max_offset_hz), used=used, excluded=excluded)


# --------------------------------------------------------------------------------------
# free parameters
# --------------------------------------------------------------------------------------
def check_scale_symmetry(names: Sequence[str], params0: Params) -> None:
    """Refuse a free set holding the whole exact symmetry J, F0 (every muscle), k_p, b_p, drive_rms.

    Raises:
        ValueError: naming the parameters, when all of them are free.
    """
    s = set(names)
    f0_all = "F0" in s or all(f"F0[{m}]" in s for m in params0.names)
    if {"J", "k_p", "b_p", "drive_rms"} <= s and f0_all:
        raise ValueError("free: J, F0, k_p, b_p and drive_rms are all free, but from kinematics alone they scale "
                         "together exactly (the motion is unchanged when all are multiplied by one factor; only "
                         "gravity and the range-of-motion terms break it): hold J at a measured or anthropometric "
                         "value (leave 'J' out of free)")


def _whittle_spec(free, params0, start, bounds, drive_start):
    """FreeParam entries: model names through :func:`parse_free`, Whittle fields here."""
    if isinstance(free, str):
        free = [s.strip() for s in free.split(",") if s.strip()]
    free = list(free)
    for nm in free:
        base = nm.split("[")[0].split("@")[0].strip()
        if base in _NOT_WHITTLE:
            raise ValueError(f"free: {nm!r} cannot be fitted by the Whittle likelihood: {_NOT_WHITTLE[base]}")
    check_scale_symmetry(free, params0)
    start, bounds = dict(start or {}), dict(bounds or {})
    model = [n for n in free if n not in WHITTLE_FIELDS]
    ms = {k: v for k, v in start.items() if k not in WHITTLE_FIELDS}
    mb = {k: v for k, v in bounds.items() if k not in WHITTLE_FIELDS}
    spec = parse_free(model, params0, 1, start=ms, bounds=mb) if model else []
    for k in list(start) + list(bounds):
        if k in WHITTLE_FIELDS and k not in free:
            raise ValueError(f"bounds/start name {k!r} is not among the free parameters {free}")
    for nm in free:
        if nm in WHITTLE_FIELDS:
            x0 = float(start.get(nm, drive_start[nm]))
            if nm in bounds:
                lo, hi = (float(b) for b in bounds[nm])
                if not lo < x0 < hi:
                    raise ValueError(f"start value {x0} of {nm!r} is not strictly inside its bounds ({lo}, {hi})")
                spec.append(FreeParam(nm, "drive", nm, None, "logit", lo, hi, x0, WHITTLE_FIELDS[nm][0]))
            else:
                if not x0 > 0:
                    raise ValueError(f"start value of {nm!r} must be > 0, got {x0}")
                spec.append(FreeParam(nm, "drive", nm, None, "log", 0.0, np.inf, x0, WHITTLE_FIELDS[nm][0]))
    order = {n: i for i, n in enumerate(free)}
    spec.sort(key=lambda fp: order.get(fp.name, order.get(fp.name.split("[")[0], 0)))
    return spec


# --------------------------------------------------------------------------------------
# the problem
# --------------------------------------------------------------------------------------
def _trace(data):
    """(t, rate, fs, source) of a Recording, an ImuRecording or a (t, rate) pair."""
    if isinstance(data, Recording):
        return np.asarray(data.t, float), np.asarray(data.angular_rate, float), float(data.sampling_rate), data
    if hasattr(data, "rate") and hasattr(data, "fs") and hasattr(data, "t"):
        return np.asarray(data.t, float), np.asarray(data.rate, float), float(data.fs), data
    if isinstance(data, (tuple, list)) and len(data) == 2:
        t, x = (np.asarray(v, float) for v in data)
        if t.ndim != 1 or x.shape != t.shape or t.size < 8:
            raise ValueError(f"data: t and rate must be 1-D of one length >= 8, got {t.shape} and {x.shape}")
        d = np.diff(t)
        if not (np.all(d > 0) and np.ptp(d) <= 1e-6 * np.mean(d)):
            raise ValueError("data: t must be uniformly sampled and strictly increasing")
        return t, x, 1.0 / float(np.mean(d)), None
    raise ValueError(f"data: expected a Recording, an ImuRecording or a (t, rate) pair, got {type(data).__name__}")


@dataclass
class WhittleProblem(FreeSpace):
    """Everything :func:`fit_whittle` needs (see :func:`make_whittle_problem`).

    Functions of the natural free values x (P,): ``expected(x)`` -> (K,) the model's expected
    periodogram Ī at every bin of every segment (NaN where an equilibrium failed), ``nll(x)`` the Whittle
    negative log-likelihood; of the unconstrained z (P,): ``residuals(z)`` the deviance residuals (K,) and
    ``res_jac(z)`` with their Jacobian (K, P).  ``I`` (K,) the periodogram ordinates, ``freq`` (K,) [Hz],
    ``seg_index`` (K,) the segment of each bin.  The compiled functions take the data and ``params0`` as
    arguments and are shared by every problem of the same structure (free names, conditions, segment
    lengths and bins, grid, variant), so a study of many recordings compiles once.
    """

    spec: list
    params0: Params
    drive0: dict
    segments: list
    conditions: np.ndarray
    seg_condition: list
    fs: float
    band: tuple
    n_grid: int
    variant: str
    u_h: object
    I: np.ndarray
    freq: np.ndarray
    seg_index: np.ndarray
    seg_n: list
    compiled: dict = field(default_factory=dict, repr=False)
    spectrum: str = "linear"
    sim_options: dict | None = None

    @property
    def names(self) -> list:
        return [fp.name for fp in self.spec]

    def unpack(self, x):
        """Natural x (P,) -> (Params, TremorDrive, gyro_noise [rad/s])."""
        p, d = apply_free(jnp.asarray(x), self.spec, self.params0, self.drive0)
        drv = TremorDrive(float(d["drive_f0"]), float(d["drive_half_width"]), float(d["drive_rms"]))
        return p, drv, float(d["gyro_noise"])

    def _args(self):
        return (jnp.asarray(self.I), self.params0, {k: jnp.asarray(v) for k, v in self.drive0.items()})

    def evaluate(self, x):
        """(Ī (K,), ∂log Ī/∂x (K, P), c (C, n_max), gyro noise, reflex weight (C, M)) at natural x: one
        compiled call (the model's linearisation is traced once per structure and serves the fit, its
        errors and its spectra; the weight is :func:`~wristjax.inference.whittle.rate_response`'s)."""
        return self.compiled["evaluate"](jnp.asarray(x), *self._args())

    def expected(self, x):
        return self.evaluate(x)[0]

    def nll(self, x):
        return whittle_nll(jnp.asarray(self.I), self.expected(x))

    def value_and_grad(self, x):
        """(NLL, ∂NLL/∂x) by reverse mode (a separate compile: the benchmark's figure; the fit uses
        :meth:`evaluate`, whose ∂ℓ/∂x = Σ_k (1 - I_k/Ī_k) ∂log Ī_k/∂x is the same)."""
        return self.compiled["value_and_grad"](jnp.asarray(x), *self._args())

    def hessian(self, x):
        return self.compiled["hessian"](jnp.asarray(x), *self._args())

    def autocov(self, x):
        """(c (C, n_max) autocovariance of each condition's noiseless rate [(rad/s)²], gyro noise)."""
        _, _, c, noise, _ = self.evaluate(x)
        return c, noise

    def log_jacobian(self, x):
        """∂ log Ī / ∂x (K, P): the Fisher information is its Gram matrix."""
        return self.evaluate(x)[1]

    def res_jac(self, z):
        """Deviance residuals r (K,) and their Jacobian ∂r/∂z (K, P) from :meth:`evaluate` (chain rule:
        ∂r/∂z = (∂r/∂log Ī) ∂log Ī/∂x dx/dz)."""
        x, dxdz = natural(jnp.asarray(z), self.spec)
        E, L = self.evaluate(x)[:2]
        r, slope = deviance_slope(jnp.asarray(self.I), E)
        return r, slope[:, None] * L * dxdz[None, :]

    def residuals(self, z):
        return self.res_jac(z)[0]

    def lm_step(self, state, opts):
        """One Levenberg-Marquardt iteration on the deviance residuals: the residuals and Jacobian at the
        trial point from :meth:`evaluate`, the LM algebra compiled once per (structure, options)."""
        key = ("lm", opts)
        if key not in self.compiled:
            self.compiled[key] = jax.jit(lambda st, r, J: lm.lm_update(lambda z: (r, J), st, opts))
        r, J = self.res_jac(state.z_try)
        return self.compiled[key](state, r, J)


_COMPILED: dict = {}


def _compiled(spec, C, seg_cond, seg_shapes, fs, n_grid, n_max, variant, u_h, spectrum="linear", sim=None,
              n_buffer=None):
    """The jitted functions of one problem structure (cached by :data:`_COMPILED`)."""
    key = (tuple((fp.name, fp.kind, fp.field, fp.index, fp.transform, fp.lo, fp.hi) for fp in spec),
           tuple(map(tuple, C)), tuple(seg_cond), tuple((n, tuple(k)) for n, k in seg_shapes), fs, n_grid,
           variant, None if u_h is None else tuple(np.ravel(u_h)), spectrum,
           None if sim is None else tuple(sorted(sim.items())), n_buffer)
    if key in _COMPILED:
        return _COMPILED[key]
    fgrid = np.linspace(0.0, fs / 2, n_grid + 1)

    def autocov_linear(p, drv):
        H, lin, weight = rate_response(p, drv, C[:, 0], C[:, 1], jnp.asarray(fgrid), variant=variant, u_h=u_h)
        S = jnp.abs(H) ** 2 * drive_psd(drv, jnp.asarray(fgrid))
        return autocovariance_from_psd(S, fs, n_max), jnp.all(lin.ok), weight

    def autocov_simulated(p, drv):
        """Per condition (one vmap): :func:`~.whittle_sim.simulated_rates` of R common-random-number keys
        (n_max samples after the burn-in), pooled into :func:`~.whittle_sim.simulated_autocovariance`."""
        R = sim["n_realisations"]
        keys = jax.random.split(jax.random.PRNGKey(sim["seed"]), len(C) * R).reshape((len(C), R) + (-1,))

        def one(a, b, k):
            w = simulated_rates(p, drv, a, b, k, n=n_max, fs=fs, dt=sim["dt"], burn=sim["burn"], variant=variant,
                                u_h=u_h, n_buffer=n_buffer)
            return simulated_autocovariance(jnp.where(jnp.isfinite(w), w, 0.0), n_max), jnp.all(jnp.isfinite(w))

        c, ok = jax.vmap(one)(jnp.asarray(C[:, 0]), jnp.asarray(C[:, 1]), keys)
        weight = jnp.full((len(C), p.n_muscles), jnp.nan)  # no linearised reflex gain: the model is simulated
        return c, jnp.all(ok), weight

    def autocov(xv, I, p0, d0):
        """(autocovariance (C, n_max) of each condition's rate without noise, gyro noise, all ok, reflex weight)."""
        p, d = apply_free(xv, spec, p0, d0)
        drv = TremorDrive(d["drive_f0"], d["drive_half_width"], d["drive_rms"])
        c, ok, weight = autocov_simulated(p, drv) if spectrum == "simulated" else autocov_linear(p, drv)
        return c, d["gyro_noise"], ok, weight

    def periodograms(c, noise, ok):
        E = jnp.concatenate([expected_periodogram(c[ci], n, k, fs, noise ** 2)
                             for ci, (n, k) in zip(seg_cond, seg_shapes, strict=True)])
        return jnp.where(ok, E, jnp.nan)

    def expected(xv, I, p0, d0):
        return periodograms(*autocov(xv, I, p0, d0)[:3])

    def nll(xv, I, p0, d0):
        return whittle_nll(I, expected(xv, I, p0, d0))

    def evaluate(xv, I, p0, d0):
        def log_e(xv):
            c, noise, ok, weight = autocov(xv, I, p0, d0)
            E = periodograms(c, noise, ok)
            return jnp.log(E), (E, c, noise, weight)

        L, (E, c, noise, weight) = jax.jacfwd(log_e, has_aux=True)(xv)
        return E, L, c, noise, weight

    fns = dict(evaluate=jax.jit(evaluate), value_and_grad=jax.jit(jax.value_and_grad(nll)),
               hessian=jax.jit(jax.hessian(nll)))
    _COMPILED[key] = fns
    return fns


def _segment_data(t, x, fs, segments, band):
    """Per segment: N, in-band bin indices, periodogram ordinates (numpy)."""
    lo, hi = check_band(band, fs)
    out = []
    for s in segments:
        if not isinstance(s, WhittleSegment):
            raise ValueError(f"segments: expected WhittleSegment entries, got {type(s).__name__}")
        if not (0 <= s.e_af <= 1 and 0 <= s.e_ae <= 1):
            raise ValueError(f"segments: {s.label or s}: excitations must lie in [0, 1]")
        sel = (t >= s.t_start - 1e-9 / fs) & (t < s.t_end - 1e-9 / fs)
        n = int(sel.sum())
        if n < 16:
            raise ValueError(f"segments: {s.label or s} holds {n} samples of the trace (need >= 16)")
        xs = x[sel]
        if not np.all(np.isfinite(xs)):
            raise ValueError(f"segments: {s.label or s}: the rate has NaN/inf samples")
        f, I = periodogram(xs, fs)
        k = np.flatnonzero((f >= lo) & (f <= hi) & (np.arange(f.size) > 0) & (np.arange(f.size) < n / 2))
        if k.size < 4:
            raise ValueError(f"segments: {s.label or s}: fewer than 4 periodogram bins in band {band} Hz")
        out.append((n, k, f[k], I[k], xs))
    return out


def _drive_start(t, x, fs, segdata, band, peak_band):
    """Data-driven starts: drive f0 / half-width from the resonator-shape fit of the pooled periodogram
    (0.25 Hz smoothing) around its largest value in ``peak_band``, gyroscope noise from the bins above
    the band (or the band's lowest decile)."""
    f_all = np.concatenate([d[2] for d in segdata])
    I_all = np.concatenate([d[3] for d in segdata])
    edges = np.arange(band[0], band[1] + 0.25, 0.25)
    idx = np.digitize(f_all, edges)
    fc = np.array([f_all[idx == i].mean() for i in np.unique(idx)])
    Pc = np.array([I_all[idx == i].mean() for i in np.unique(idx)])
    inb = (fc >= peak_band[0]) & (fc <= peak_band[1])
    pk = fc[inb][np.argmax(Pc[inb])] if inb.any() else fc[np.argmax(Pc)]
    fitd = fit_resonator_psd(fc, Pc, (max(pk - 2.0, band[0]), min(pk + 2.0, band[1])))
    f0 = fitd.f0 if np.isfinite(fitd.f0) and abs(fitd.f0 - pk) < 1.0 else pk
    hw = fitd.half_width if np.isfinite(fitd.half_width) and 0.02 < fitd.half_width < 3.0 else 0.3
    hi_bins = []
    for n, _, _, _, xs in segdata:
        ff, II = periodogram(xs, fs)
        hi_bins.append(II[(ff > band[1]) & (ff < 0.8 * fs / 2)])
    hb = np.concatenate(hi_bins)
    psd_noise = float(np.median(hb) / np.log(2)) if hb.size >= 8 else float(np.percentile(I_all, 10))
    return dict(drive_f0=float(f0), drive_half_width=float(hw), drive_rms=0.1,
                gyro_noise=float(np.sqrt(max(psd_noise, 1e-30) * fs / 2))), psd_noise


def make_whittle_problem(data, params0: Params | None = None, *, segments=None, free=None, start=None, bounds=None,
                         band=WHITTLE_BAND, skip: float = SKIP_S, variant: str = "full", u_h=None,
                         n_grid: int = 4096, peak_band=(3.0, 8.0), spectrum: str = "linear",
                         sim_options: dict | None = None) -> WhittleProblem:
    """Build the Whittle fit problem (arguments as for :func:`fit_whittle`)."""
    t, x, fs, src = _trace(data)
    params0 = default_params() if params0 is None else params0
    if not isinstance(params0, Params):
        raise ValueError("params0 must be a wristjax Params")
    if variant not in ("full", "simplified", "no_muscle"):
        raise ValueError(f"variant must be 'full', 'simplified' or 'no_muscle', got {variant!r}")
    if not (isinstance(n_grid, int) and n_grid >= 256):
        raise ValueError(f"n_grid must be an int >= 256, got {n_grid!r}")
    if spectrum not in SPECTRA:
        raise ValueError(f"spectrum must be one of {SPECTRA}, got {spectrum!r}")
    if sim_options is not None and spectrum != "simulated":
        raise ValueError("sim_options is used only with spectrum='simulated'")
    if segments is None:
        if not isinstance(src, Recording):
            raise ValueError("segments: give the segments (e.g. episode_segments(...)) for a trace that is not a "
                             "Recording")
        segments = recording_segments(src, skip=skip)
    segments = list(segments)
    segdata = _segment_data(t, x, fs, segments, band)
    any_fes = any(s.e_af > 0 or s.e_ae > 0 for s in segments)
    if free is None:
        free = DEFAULT_FREE_FES if any_fes else DEFAULT_FREE_NO_FES
    dstart, _ = _drive_start(t, x, fs, segdata, band, peak_band)
    spec = _whittle_spec(free, params0, start, bounds, dstart)
    conds = sorted({(s.e_af, s.e_ae) for s in segments})
    seg_cond = [conds.index((s.e_af, s.e_ae)) for s in segments]
    C = np.asarray(conds, float)
    # drive values not free are held at the data-driven starts (or the given start values)
    drive0 = {k: float(v) for k, v in dstart.items()}
    drive0.update({k: float(v) for k, v in (start or {}).items() if k in WHITTLE_FIELDS})
    shapes = [(d[0], d[1]) for d in segdata]
    sim = check_sim_options(sim_options, fs) if spectrum == "simulated" else None
    nbuf = _n_buffer(params0, sim["dt"]) if sim else None
    fns = _compiled(spec, C, seg_cond, shapes, fs, n_grid, max(d[0] for d in segdata), variant, u_h, spectrum, sim,
                    nbuf)
    prob = WhittleProblem(spec=spec, params0=params0, drive0=drive0, segments=segments, conditions=C,
                          seg_condition=seg_cond, fs=fs, band=tuple(float(b) for b in band), n_grid=n_grid,
                          variant=variant, u_h=u_h, I=np.concatenate([d[3] for d in segdata]),
                          freq=np.concatenate([d[2] for d in segdata]),
                          seg_index=np.concatenate([np.full(d[1].size, i) for i, d in enumerate(segdata)]),
                          seg_n=[d[0] for d in segdata], compiled=fns, spectrum=spectrum, sim_options=sim)
    if "drive_rms" in prob.names and "drive_rms" not in (start or {}):
        _start_rms(prob)
    return prob


def _start_rms(prob: WhittleProblem):
    """drive_rms start by matching the in-band power above the noise.  The linear spectrum scales with rms²
    exactly (one evaluation at rms = 1 N·m); the simulated one does not (1 N·m would drive the nonlinear
    wrist to its range of motion), so it is matched from the default start by 3 fixed-point iterations of
    rms <- rms · √(measured / model)."""
    i = prob.names.index("drive_rms")
    x = np.array([fp.start for fp in prob.spec])
    sg = x[prob.names.index("gyro_noise")] if "gyro_noise" in prob.names else prob.drive0["gyro_noise"]
    noise = 2.0 * sg**2 / prob.fs
    sig = np.sum(np.maximum(prob.I - noise, 0.0))
    if prob.spectrum != "simulated":
        x[i] = 1.0
    r = None
    for _ in range(1 if prob.spectrum != "simulated" else 3):
        den = np.sum(np.asarray(prob.expected(x)) - noise)
        if not (np.isfinite(den) and den > 0 and sig > 0):
            break
        r = x[i] * float(np.sqrt(sig / den))
        x[i] = r
    if r is not None:
        fp = prob.spec[i]
        prob.spec[i] = FreeParam(fp.name, fp.kind, fp.field, fp.index, fp.transform, fp.lo, fp.hi, r, fp.unit)


# --------------------------------------------------------------------------------------
# the fit
# --------------------------------------------------------------------------------------
def fit_whittle(data, params0: Params | None = None, *, segments=None, free=None, start=None, bounds=None,
                band=WHITTLE_BAND, skip: float = SKIP_S, variant: str = "full", u_h=None, n_grid: int = 4096,
                peak_band=(3.0, 8.0), n_steps: int = 60, max_step: float = 0.5, se_tol: float = 0.01,
                ftol: float = 1e-10,
                rcond: float = 1e-6, covariance: str = "sandwich", hessian: bool = False, block_hz: float = BLOCK_HZ,
                progress=None, problem: WhittleProblem | None = None, check_stability: bool = True,
                spectrum: str = "linear", sim_options: dict | None = None, n_boot: int = 100, boot_seed: int = 0):
    """Fit model parameters and an unknown stochastic tremor drive by the Whittle likelihood.

    (Over 80 lines only because this docstring documents every argument; the body is short.)

    Args:
        data: a :class:`~wristjax.data.Recording` (segments from its excitation columns by
            :func:`recording_segments` unless given), an :class:`~wristjax.data.ImuRecording` or a
            ``(t [s], rate [rad/s])`` pair (then ``segments`` is required).
        params0: starting / held model parameters (default :func:`wristjax.default_params`).
        segments: list of :class:`~wristjax.inference.whittle.WhittleSegment` (e.g.
            :func:`episode_segments` of :func:`wristjax.detect_episodes`).
        free: free names: model parameters as in :func:`wristjax.fit` (``k_p``, ``b_p``, ``F0`` scale,
            ``F0[FCR]``, ``l_ts``, ``k_rfs`` ...; J is held unless named) and :data:`WHITTLE_FIELDS`
            (``drive_f0`` [Hz], ``drive_half_width`` [Hz], ``drive_rms`` [N·m], ``gyro_noise`` [rad/s]).
            Default: k_p, b_p, F0 and the four drive/noise names when a segment has FES, else only the
            four drive/noise names (module docstring: what no FES cannot identify).
        start, bounds: ``name -> value`` / ``name -> (lo, hi)`` (natural units).  The drive starts are
            data-driven (resonator-shape fit of the pooled periodogram; rms by matching the band power;
            noise from the bins above the band); model parameters start at ``params0``.
        band: (low, high) [Hz] of the likelihood; skip: seconds dropped after each condition change
            (only when the segments are derived from a Recording; default :data:`SKIP_S` = 2 s, measured).
        variant: linearisation variant ("full", "simplified", "no_muscle"); u_h: descending drive.
        n_grid: frequency grid of the autocovariance (points on [0, fs/2]).
        peak_band: (low, high) [Hz] searched for the spectral peak that starts ``drive_f0`` (the tremor
            band; movement power below it is not a tremor peak).
        n_steps, max_step, se_tol, ftol: Levenberg-Marquardt options (:mod:`wristjax.inference.lm`).
        rcond: relative eigenvalue of the scaled Hessian below which a direction counts as unidentified.
        covariance: the standard errors' method (:data:`~wristjax.inference.whittle_result.COVARIANCE_METHODS`):
            "sandwich" (default: F⁻¹ M F⁻¹ with M the score's variance under the fitted model with the exact
            covariance of the periodogram bins, which the Whittle likelihood treats as independent),
            "block_sandwich" (empirical meat over ``block_hz``-wide blocks of bins), "fisher" (F⁻¹), "hessian"
            (Laplace, the exact Hessian: an expensive compile for the full model).  Chosen by the measured
            coverage (benchmarks/results/whittle_coverage.md); every method is in ``extra["stderr_by_method"]``.
            "bootstrap": the parametric bootstrap (:mod:`wristjax.inference.whittle_bootstrap`: ``n_boot`` Gaussian
            recordings with the fitted spectrum, each refitted from the estimate; ``boot_seed`` seeds them):
            the spread of the estimator itself, heavy tails along a ridge included; ``n_boot`` refits.
        hessian: also compute the exact Hessian (``result.hessian``, the "hessian" method).
        block_hz: block width [Hz] of the block sandwich.
        progress: callable(message) or False; problem: a prebuilt :class:`WhittleProblem`.
        check_stability: at the best point, the rightmost characteristic root of each condition's linear
            response (``extra["stability"]``; a ``RuntimeWarning`` and an assumption line where one is unstable:
            the likelihood then describes no stationary response).  One compile per process (≈ 28 s for
            the full model on the 2-core CPU, a few s for the others).  Only with ``spectrum="linear"``.
        spectrum: the model spectrum (:data:`~wristjax.inference.whittle_sim.SPECTRA`): "linear" (default: the
            linearisation at each condition's equilibrium) or "simulated" (the nonlinear model's own rate,
            R common-random-number realisations per condition: :mod:`wristjax.inference.whittle_sim`; needed
            where the response is not linear, e.g. the full model at rest; R·(burn + segment) simulated
            seconds per condition and step, times the free parameters, and every covariance × (1 + 1/ρ)).
        sim_options: for "simulated": ``n_realisations`` (32), ``dt`` [s] (1e-3), ``burn`` [s] (2.0),
            ``seed`` (0) (:data:`~wristjax.inference.whittle_sim.SIM_DEFAULTS`).

    Returns:
        :class:`~wristjax.inference.whittle_result.WhittleResult` (the best point seen, also when the fit
        diverged: then ``status == "diverged"`` and a ``RuntimeWarning``).

    Raises:
        ValueError: bad data / segments / names (e.g. freeing J, F0, k_p, b_p and drive_rms together, or
            a gyroscope bias).
    """
    if not (isinstance(n_steps, int) and n_steps >= 1):
        raise ValueError(f"n_steps must be an int >= 1, got {n_steps!r}")
    if covariance not in COVARIANCE_METHODS:
        raise ValueError(f"covariance must be one of {COVARIANCE_METHODS}, got {covariance!r}")
    if not block_hz > 0:
        raise ValueError(f"block_hz must be > 0 Hz, got {block_hz!r}")
    if covariance == "bootstrap" and not (isinstance(n_boot, (int, np.integer)) and n_boot >= 10):
        raise ValueError(f"n_boot must be an int >= 10 for covariance='bootstrap', got {n_boot!r}")
    t0 = time.time()
    log = reporter(progress)
    prob = problem or make_whittle_problem(data, params0, segments=segments, free=free, start=start,
                                           bounds=bounds, band=band, skip=skip, variant=variant, u_h=u_h,
                                           n_grid=n_grid, peak_band=peak_band, spectrum=spectrum,
                                           sim_options=sim_options)
    opts = lm_options(prob, max_step=max_step, se_tol=se_tol, ftol=ftol)
    state, hist, t_first = lm_solve(prob, prob.z0, opts, n_steps, log=log)
    t_first = (t_first - t0) if t_first is not None else None
    code = int(state.code)
    if not np.isfinite(float(state.best_f)):
        raise ValueError("fit_whittle: the likelihood is NaN/inf at the start (an equilibrium failed or the "
                         "starting drive is degenerate); check params0, start and the segments")
    status = {lm.NONFINITE: "diverged", lm.STALLED: "stalled", lm.RUNNING: "max_steps"}.get(code, "converged")
    message = lm.RESULT_NAMES[code] + f" after {len(hist)} steps"
    if status == "diverged":
        warnings.warn(f"fit_whittle: {message}; kept the best point", RuntimeWarning, stacklevel=2)
    boot = None
    if covariance == "bootstrap":
        log(f"parametric bootstrap: {n_boot} refits")
        boot = parametric_bootstrap(prob, np.asarray(state.best_z), opts, n_boot=n_boot, seed=boot_seed,
                                    n_steps=n_steps)
    return build_result(prob, np.asarray(state.best_z), status=status, message=message, history=np.array(hist),
                        t_start=t0, t_first_step=t_first, rcond=rcond, covariance=covariance, hessian=hessian,
                        block_hz=block_hz, check_stability=check_stability, bootstrap=boot)


def lm_options(prob: WhittleProblem, *, max_step: float = 0.5, se_tol: float = 0.01, ftol: float = 1e-10):
    """The Levenberg-Marquardt options of a Whittle problem (capped log/logit coordinates)."""
    capped = tuple(fp.transform != "identity" for fp in prob.spec)
    return lm.LMOptions(n_data=int(prob.I.size), max_step=float(max_step), capped=capped, se_tol=float(se_tol),
                        ftol=float(ftol))


def lm_solve(prob: WhittleProblem, z0, opts, n_steps: int, *, log=None):
    """Levenberg-Marquardt from unconstrained z0 (P,) on ``prob``'s deviance residuals: the loop of
    :func:`fit_whittle` (and of every bootstrap refit).  Returns (final LMState, loss history (list),
    wall-clock time at the end of the first step or None)."""
    state = lm.lm_init(jnp.asarray(z0), int(prob.I.size), opts)
    hist, t_first = [], None
    for k in range(n_steps):
        state, info = prob.lm_step(state, opts)
        if t_first is None:
            jax.block_until_ready(state.best_f)
            t_first = time.time()
        hist.append(float(info["f"]))
        if log is not None and ((k + 1) % 10 == 0 or k == 0):
            log(f"whittle fit step {k + 1}/{n_steps}  best mean deviance {float(state.best_f):.6g}")
        if int(state.code) != lm.RUNNING:
            break
    return state, hist, t_first
