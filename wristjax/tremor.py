"""Tremor suppression by co-contraction: drives, metrics, the Fig. 5 comparison, attenuation maps.

Paper §III-A and Fig. 5 (Bó et al. 2009); MODEL.md §7.  Tremor is an external moment
M_e(t) [N·m] on the joint (eq. (1)), or tremor induced by bursts of FES on one
channel (the paper's Fig. 3 protocol).  The co-contraction is a constant pair of FES
excitations (e_af, e_ae), by default on the zero-torque curve C0 (MODEL.md §6), so
the wrist trembles about θ = 0.

Drives (all return :class:`~wristjax.inputs.Signal` objects or ``pulses`` dicts for
:func:`~wristjax.inputs.make_inputs`):

* :func:`sinusoidal_tremor` - A sin(2π f t + φ);
* :func:`multi_tremor` - a sum of sinusoids;
* :func:`random_tremor` - band-limited random tremor from a PRNG key, with slowly
  drifting amplitude and frequency (pure JAX, jit/vmap-able over keys);
* :func:`fes_tremor_pulses` - FES bursts at the tremor frequency on one channel.

Metrics (pure JAX, jit-able and differentiable): :func:`harmonic_fit` (least-squares
projection on {1, sin, cos} at the known frequency over whole periods after the
transient: the spectral amplitude and phase), :func:`dominant_frequency` (Hann-windowed
FFT peak with parabolic interpolation), :func:`rms`, :func:`tremor_metrics` and
:func:`attenuation_ratio`.

Studies: :func:`fig5_comparison` (the three variants under the same drive and FES,
one call), :func:`attenuation_map` (attenuation over u_c0 × tremor frequency for
each variant and the reduced model, one vectorised call per variant) and
:func:`mechanism_study` (switch tendon compliance, reflex gains, delay, activation
and frequency one at a time).

Definitions used throughout:

* amplitude = amplitude of the fundamental at the drive frequency (rad, rad/s);
* phase = phase of the response minus the phase of the drive, wrapped to (-π, π];
* attenuation ratio = amplitude with muscles / amplitude of the no-muscle response to
  the same drive (< 1: the muscles attenuate the tremor; 1 - ratio is the fraction
  suppressed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .inputs import Signal, constant, make_inputs, sampled, sinusoid, sum_of_sinusoids
from .model import channel_to_muscles, muscle_steady_states, net_moment_static
from .params import Params, validate_params
from .simulate import DEFAULT_DT, delay_steps, simulate
from .solvers import root_scalar_with_info
from .statics import release_equilibrium

__all__ = [
    "FIG5_VARIANTS",
    "FIG5_COLORS",
    "sinusoidal_tremor",
    "multi_tremor",
    "random_tremor",
    "random_tremor_components",
    "fes_tremor_pulses",
    "harmonic_fit",
    "dominant_frequency",
    "rms",
    "TremorMetrics",
    "tremor_metrics",
    "attenuation_ratio",
    "zero_torque_point",
    "co_contraction_curve",
    "co_contraction_stiffness",
    "Fig5Result",
    "fig5_comparison",
    "AttenuationMap",
    "attenuation_map",
    "mechanism_study",
    "DEFAULT_MECHANISMS",
]

FIG5_VARIANTS = ("no_muscle", "full", "simplified")
#: colours of the paper's Fig. 5 (black: no muscle action, red: full model, green: simplified model)
FIG5_COLORS = {"no_muscle": "k", "full": "r", "simplified": "g", "reduced": "b"}
_MAP_VARIANTS = ("full", "simplified", "reduced")


def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


# ---------------------------------------------------------------------------------------
# drives
# ---------------------------------------------------------------------------------------
def sinusoidal_tremor(amplitude, frequency, phase=0.0) -> Signal:
    """Sinusoidal tremor moment M_e(t) = A sin(2π f t + φ) (MODEL.md §7).

    Args:
        amplitude: A [N·m] (scalar; may be traced).
        frequency: f [Hz] (scalar; may be traced).
        phase: φ [rad].

    Returns:
        :class:`~wristjax.inputs.Signal` of dimension 1 (pass as ``M_e`` to ``make_inputs``).
    """
    return sinusoid(amplitude, frequency, phase)


def multi_tremor(amplitudes, frequencies, phases=None) -> Signal:
    """Sum of sinusoids Σ_k A_k sin(2π f_k t + φ_k) [N·m]; each argument shape (K,)."""
    return sum_of_sinusoids(amplitudes, frequencies, phases)


def _smooth_noise(key, t, bandwidth, n_modes):
    """Zero-mean, unit-RMS random process band-limited to (0, bandwidth] Hz: a sum of
    ``n_modes`` sinusoids with random frequencies in (0, bandwidth] and random phases."""
    kf, kp, ka = jax.random.split(key, 3)
    fr = bandwidth * jax.random.uniform(kf, (n_modes,), minval=0.05, maxval=1.0)
    ph = 2 * jnp.pi * jax.random.uniform(kp, (n_modes,))
    am = jax.random.normal(ka, (n_modes,))
    am = am / jnp.sqrt(0.5 * jnp.sum(am**2) + 1e-30)
    return jnp.sum(am[:, None] * jnp.sin(2 * jnp.pi * fr[:, None] * t[None, :] + ph[:, None]), axis=0)


def random_tremor_components(key, *, duration: float, amplitude=0.2, frequency=5.0, amplitude_drift=0.3,
                             frequency_drift=0.5, drift_bandwidth=0.5, dt_s: float = 1e-3, n_modes: int = 6):
    """Band-limited random tremor and its slowly drifting amplitude and frequency.

    M_e(t) = A(t) sin(φ0 + 2π ∫ f(s) ds) with A(t) = A (1 + δ_A tanh z_A(t)) and
    f(t) = f (1 + (δ_f / f) tanh z_f(t)), where z_A, z_f are independent unit-RMS
    random processes with spectra inside (0, ``drift_bandwidth``] Hz.  So A(t) stays in
    A (1 ± δ_A), f(t) in f ± δ_f, and the spectrum of M_e is confined to about
    [f - δ_f - B, f + δ_f + B] (band-limited by construction).  Pure JAX: jit-able and
    vmap-able over ``key`` (and differentiable in the amplitudes and frequencies).

    Args:
        key: ``jax.random`` PRNG key; the same key always gives the same tremor.
        duration: length [s] (static).
        amplitude: mean amplitude A [N·m].
        frequency: mean frequency f [Hz].
        amplitude_drift: δ_A, relative (in [0, 1)).
        frequency_drift: δ_f [Hz] (< f).
        drift_bandwidth: B [Hz], the highest frequency of the drifts.
        dt_s: sampling step of the series [s] (static); the Signal interpolates linearly.
        n_modes: number of random modes of each drift process (static).

    Returns:
        dict of arrays (N,): ``t`` [s], ``M_e`` [N·m], ``amplitude`` A(t) [N·m],
        ``frequency`` f(t) [Hz].
    """
    n = int(round(float(duration) / float(dt_s))) + 1
    t = jnp.arange(n, dtype=jnp.result_type(float)) * dt_s
    k_a, k_f, k_0 = jax.random.split(key, 3)
    A = _f(amplitude) * (1.0 + _f(amplitude_drift) * jnp.tanh(_smooth_noise(k_a, t, drift_bandwidth, n_modes)))
    f = _f(frequency) + _f(frequency_drift) * jnp.tanh(_smooth_noise(k_f, t, drift_bandwidth, n_modes))
    phi0 = 2 * jnp.pi * jax.random.uniform(k_0, ())
    # trapezoidal phase integral
    dphi = jnp.concatenate([jnp.zeros((1,), t.dtype), 0.5 * (f[1:] + f[:-1]) * dt_s])
    phase = phi0 + 2 * jnp.pi * jnp.cumsum(dphi)
    return dict(t=t, M_e=A * jnp.sin(phase), amplitude=A, frequency=f)


def random_tremor(key, *, duration: float, amplitude=0.2, frequency=5.0, amplitude_drift=0.3,
                  frequency_drift=0.5, drift_bandwidth=0.5, dt_s: float = 1e-3, n_modes: int = 6) -> Signal:
    """Band-limited random tremor moment as a sampled :class:`~wristjax.inputs.Signal` (dim 1).

    See :func:`random_tremor_components` for the construction and the arguments.  The
    Signal is built directly from JAX arrays, so this function is jit/vmap-able over
    ``key``; a batch of keys gives a batched Signal usable under ``jax.vmap``.
    """
    if not (isinstance(duration, (int, float)) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    if not (isinstance(dt_s, (int, float)) and dt_s > 0):
        raise ValueError(f"dt_s must be a positive number of seconds, got {dt_s!r}")
    c = random_tremor_components(key, duration=duration, amplitude=amplitude, frequency=frequency,
                                 amplitude_drift=amplitude_drift, frequency_drift=frequency_drift,
                                 drift_bandwidth=drift_bandwidth, dt_s=dt_s, n_modes=n_modes)
    v = c["M_e"][:, None]
    dtype = v.dtype
    z = jnp.zeros((0, 1), dtype)
    return Signal(jnp.zeros((1,), dtype), z, z, z, v, jnp.zeros((), dtype), jnp.asarray(dt_s, dtype),
                  hold=False, extend=True)


def fes_tremor_pulses(tremor_frequency: float, *, duration: float, burst_amplitude: float = 0.025,
                      channel: int = 1, other_amplitude: float = 0.0, duty: float = 0.5,
                      pulse_width: float = 250e-6, pulse_frequency: float = 40.0, t_on: float = 0.0,
                      samples_per_period: int = 100) -> dict:
    """FES-induced tremor (the paper's Fig. 3 protocol): stimulation bursts at the tremor frequency.

    The stimulated channel receives pulses of ``burst_amplitude`` during the first
    ``duty`` fraction of every tremor period (a square-wave gate, zero-order hold);
    the other channel may receive continuous pulses of ``other_amplitude`` (0 = off).
    Co-contraction is added separately, e.g. with the direct excitations ``e_af``,
    ``e_ae`` of :func:`~wristjax.inputs.make_inputs` (they add to the pulse excitation).

    Args:
        tremor_frequency: burst frequency [Hz].
        duration: length of the gate series [s] (the gate is held after it ends).
        burst_amplitude: pulse amplitude during bursts [A] (threshold ≈ 12 mA at 250 µs).
        channel: 0 = flexor channel, 1 = extensor channel (default, as in Fig. 3).
        other_amplitude: continuous pulse amplitude on the other channel [A].
        duty: fraction of each period with stimulation, in (0, 1).
        pulse_width: [s]; pulse_frequency: carrier pulse rate [Hz].
        t_on: bursts start at this time [s] (gate off before).
        samples_per_period: resolution of the gate series.

    Returns:
        dict ``amplitude`` (2,), ``pulse_width``, ``frequency``, ``on`` (a Signal of dim 2)
        for ``make_inputs(..., pulses=...)``.

    Raises:
        ValueError: naming the argument for a non-positive frequency or duration, a duty
            outside (0, 1) or a channel not in {0, 1}.
    """
    if not (tremor_frequency > 0 and math.isfinite(tremor_frequency)):
        raise ValueError(f"tremor_frequency must be > 0 Hz, got {tremor_frequency!r}")
    if not (duration > 0):
        raise ValueError(f"duration must be > 0 s, got {duration!r}")
    if not (0.0 < duty < 1.0):
        raise ValueError(f"duty must be in (0, 1), got {duty!r}")
    if channel not in (0, 1):
        raise ValueError(f"channel must be 0 (flexor) or 1 (extensor), got {channel!r}")
    if burst_amplitude < 0 or other_amplitude < 0:
        raise ValueError("burst_amplitude and other_amplitude must be >= 0 A")
    dts = 1.0 / (tremor_frequency * samples_per_period)
    n = int(math.ceil(duration / dts)) + 2
    t = np.arange(n) * dts
    ph = np.mod(t - t_on, 1.0 / tremor_frequency) * tremor_frequency
    gate = ((ph < duty - 1e-9) & (t >= t_on - 1e-12)).astype(float)
    on = np.ones((n, 2))
    on[:, channel] = gate
    amp = [0.0, 0.0]
    amp[channel] = float(burst_amplitude)
    amp[1 - channel] = float(other_amplitude)
    if other_amplitude == 0.0:
        on[:, 1 - channel] = 0.0
    return dict(amplitude=amp, pulse_width=float(pulse_width), frequency=float(pulse_frequency),
                on=sampled(t, on, hold=True))


# ---------------------------------------------------------------------------------------
# metrics
# ---------------------------------------------------------------------------------------
def _wrap(p):
    return jnp.pi - jnp.mod(jnp.pi - p, 2 * jnp.pi)


def _window(t, frequency, t_start):
    """0/1 weights of the samples in [t_start, t_start + whole periods)."""
    t_last = t[-1]
    n_per = jnp.floor((t_last - t_start) * frequency + 1e-9)
    t_end = t_start + n_per / frequency
    dt = t[1] - t[0]
    # half-open window; include the end sample when the window is a single sample short of it
    w = (t >= t_start - 1e-9 * dt) & (t < t_end - 0.5 * dt)
    return w.astype(t.dtype), n_per


def harmonic_fit(x, t, frequency, *, t_start=0.0):
    """Amplitude and phase of the component of x(t) at a known frequency (spectral estimate).

    Least-squares fit x ≈ c + a sin(2π f t) + b cos(2π f t) = c + A sin(2π f t + φ) over the
    samples in [t_start, t_start + n/f), n the largest whole number of periods that fits
    (for uniform sampling over whole periods this is the DFT projection at f).  Exact for
    a pure sinusoid plus a constant; components at other frequencies leak only by the
    spectral resolution 1/(n/f).

    Args:
        x: samples (T,) (any unit); t: uniform sample times (T,) [s].
        frequency: f [Hz] (scalar; differentiable).
        t_start: start of the analysis window [s] (skip the transient).

    Returns:
        (A, φ, c): amplitude (unit of x), phase [rad] in (-π, π] relative to sin(2π f t),
        mean c.  NaN if the window holds less than one period.
    """
    x = jnp.asarray(x)
    t = jnp.asarray(t, x.dtype)
    w, n_per = _window(t, frequency, t_start)
    wt = 2 * jnp.pi * frequency * t
    Phi = jnp.stack([jnp.ones_like(t), jnp.sin(wt), jnp.cos(wt)], axis=1)
    G = (Phi * w[:, None]).T @ Phi
    rhs = (Phi * w[:, None]).T @ x
    c, a, b = jnp.linalg.solve(G + 1e-300 * jnp.eye(3, dtype=x.dtype), rhs)
    A = jnp.sqrt(a**2 + b**2 + jnp.finfo(x.dtype).tiny)
    phi = jnp.arctan2(b, a)
    bad = n_per < 1
    nan = jnp.asarray(jnp.nan, x.dtype)
    return jnp.where(bad, nan, A), jnp.where(bad, nan, phi), jnp.where(bad, nan, c)


def rms(x, t, *, t_start=0.0, detrend: bool = True):
    """Root-mean-square of x over t >= t_start (about its mean when ``detrend``).

    Args:
        x: samples (T,); t: sample times (T,) [s]; t_start [s].

    Returns:
        RMS (unit of x).  For a sinusoid of amplitude A over whole periods: A/√2.
    """
    x = jnp.asarray(x)
    w = (jnp.asarray(t, x.dtype) >= t_start).astype(x.dtype)
    n = jnp.sum(w)
    m = jnp.sum(w * x) / n if detrend else 0.0
    return jnp.sqrt(jnp.sum(w * (x - m) ** 2) / n + jnp.finfo(x.dtype).tiny)


def dominant_frequency(x, t, *, t_start=0.0, f_min=1.0, f_max=30.0, pad: int = 4):
    """Frequency of the largest spectral peak of x in [f_min, f_max] [Hz].

    Hann window over [t_start, t_end], mean removed, FFT zero-padded to ``pad`` × the
    next power of two (static), peak bin refined by parabolic interpolation of the log
    magnitude (error well below the bin width 1/(T pad) for an isolated tone).
    Differentiable in x where the peak bin does not change.

    Args:
        x: uniformly sampled values (T,); t: sample times (T,) [s]; t_start [s];
        f_min, f_max: search band [Hz]; pad: zero-padding factor (static int).

    Returns:
        dominant frequency [Hz] (scalar).
    """
    x = jnp.asarray(x)
    t = jnp.asarray(t, x.dtype)
    T = x.shape[0]
    dt = t[1] - t[0]
    span = jnp.maximum(t[-1] - t_start, dt)
    inside = t >= t_start
    u = jnp.clip((t - t_start) / span, 0.0, 1.0)
    w = jnp.where(inside, 0.5 - 0.5 * jnp.cos(2 * jnp.pi * u), 0.0)
    m = jnp.sum(w * x) / jnp.sum(w)
    n_fft = int(pad) * (1 << int(math.ceil(math.log2(max(T, 2)))))
    X = jnp.fft.rfft(w * (x - m), n=n_fft)
    mag = jnp.abs(X) + jnp.finfo(x.dtype).tiny
    freqs = jnp.arange(mag.shape[0], dtype=x.dtype) / (n_fft * dt)
    band = (freqs >= f_min) & (freqs <= f_max)
    k = jnp.argmax(jnp.where(band, mag, -jnp.inf))
    k = jnp.clip(k, 1, mag.shape[0] - 2)
    la, lb, lc = jnp.log(mag[k - 1]), jnp.log(mag[k]), jnp.log(mag[k + 1])
    den = la - 2 * lb + lc
    delta = jnp.where(jnp.abs(den) > 0, 0.5 * (la - lc) / jnp.where(den == 0, 1.0, den), 0.0)
    return (k + jnp.clip(delta, -0.5, 0.5)) / (n_fft * dt)


class TremorMetrics(NamedTuple):
    """Tremor metrics of one trajectory after the transient (scalars; batched under vmap).

    Fields: ``theta_amplitude`` [rad] and ``omega_amplitude`` [rad/s] (fundamental at the
    drive frequency), ``theta_phase``, ``omega_phase`` [rad] (relative to the drive, in
    (-π, π]), ``theta_rms`` [rad], ``omega_rms`` [rad/s] (about the mean), ``theta_mean``
    [rad], ``dominant_frequency`` [Hz] (of ω, FFT peak).
    """

    theta_amplitude: Any
    theta_phase: Any
    omega_amplitude: Any
    omega_phase: Any
    theta_rms: Any
    omega_rms: Any
    theta_mean: Any
    dominant_frequency: Any


def tremor_metrics(t, theta, omega, frequency, *, t_start=0.0, drive_phase=0.0, f_min=1.0, f_max=30.0):
    """Tremor metrics (:class:`TremorMetrics`) of a trajectory under a drive at ``frequency``.

    Args:
        t: sample times (T,) [s]; theta: angle (T,) [rad]; omega: angular rate (T,) [rad/s]
            (e.g. ``traj.t, traj.theta, traj.omega`` of :func:`wristjax.simulate`).
        frequency: drive (tremor) frequency [Hz]; drive_phase: its phase φ_d [rad]
            (M_e = A sin(2π f t + φ_d)).
        t_start: end of the transient [s]; f_min, f_max: band of the dominant-frequency search.

    Returns:
        :class:`TremorMetrics`; jit-able, vmap-able, differentiable.
    """
    A_th, p_th, c_th = harmonic_fit(theta, t, frequency, t_start=t_start)
    A_om, p_om, _ = harmonic_fit(omega, t, frequency, t_start=t_start)
    return TremorMetrics(
        theta_amplitude=A_th, theta_phase=_wrap(p_th - drive_phase),
        omega_amplitude=A_om, omega_phase=_wrap(p_om - drive_phase),
        theta_rms=rms(theta, t, t_start=t_start), omega_rms=rms(omega, t, t_start=t_start),
        theta_mean=c_th,
        dominant_frequency=dominant_frequency(omega, t, t_start=t_start, f_min=f_min, f_max=f_max))


def attenuation_ratio(amplitude, reference_amplitude):
    """Attenuation ratio = amplitude / amplitude of the no-muscle response to the same drive.

    < 1 means the muscles attenuate the tremor; 20 log10(ratio) is the attenuation in dB.
    """
    return jnp.asarray(amplitude) / jnp.asarray(reference_amplitude)


# ---------------------------------------------------------------------------------------
# co-contraction on the zero-torque curve
# ---------------------------------------------------------------------------------------
def _zt_residual(e_ae, args):
    params, e_af, u_h = args
    e = channel_to_muscles(params, jnp.stack([e_af, e_ae]))
    return net_moment_static(params, jnp.zeros_like(e_ae), e, u_h, 0.0, "full")


def zero_torque_point(params: Params, e_af, *, u_h=None, n_iter: int = 40):
    """e_ae that makes the full model's static net moment zero at θ = 0 for a given e_af.

    A point of the zero-torque set C0 (MODEL.md §6), by bracketed root finding on
    [0, 1] (implicitly differentiable in e_af and in the parameters).

    Args:
        params: unbatched :class:`~wristjax.params.Params`.
        e_af: flexor-channel FES excitation in [0, 1] (scalar).
        u_h: descending drive (M,) (default 0).

    Returns:
        (e_ae, |residual| [N·m], valid): ``valid`` is False where no e_ae in [0, 1] zeroes
        the moment (then e_ae is the end of the bracket nearest to balance).
    """
    dtype = jnp.result_type(params.joint.J)
    e_af = jnp.asarray(e_af, dtype)
    uh = jnp.zeros((params.n_muscles,), dtype) if u_h is None else jnp.broadcast_to(
        jnp.asarray(u_h, dtype), (params.n_muscles,))
    args = (params, e_af, uh)
    lo, hi = jnp.zeros((), dtype), jnp.ones((), dtype)
    f_lo, f_hi = _zt_residual(lo, args), _zt_residual(hi, args)
    e_ae, res = root_scalar_with_info(_zt_residual, args, lo, hi, 0.5, n_iter, "chandrupatla",
                                      f_ends=(f_lo, f_hi))
    valid = (f_lo * f_hi <= 0.0) & (res < 1e-7) & jnp.isfinite(e_ae)
    return e_ae, res, valid



def co_contraction_stiffness(params: Params, e_af, e_ae, *, theta=0.0, u_h=None, variant: str = "full"):
    """Muscles' low-frequency stiffness k_c = k_mtf + k_mte = -d(Σ F_i r_i)/dθ [N·m/rad].

    Total derivative with every internal state at steady state (fibre and spindle
    re-settled, static reflex included for ``variant="full"``), by differentiating
    through the steady-state solves (implicit function theorem; MODEL.md §6).

    Args:
        params; e_af, e_ae: channel excitations; theta [rad]; u_h (M,); variant
            "full" or "simplified".
    """
    dtype = jnp.result_type(params.joint.J)
    uh = jnp.zeros((params.n_muscles,), dtype) if u_h is None else jnp.broadcast_to(
        jnp.asarray(u_h, dtype), (params.n_muscles,))
    e = channel_to_muscles(params, jnp.stack([jnp.asarray(e_af, dtype), jnp.asarray(e_ae, dtype)]))

    def msum(th):
        return jnp.sum(muscle_steady_states(params, th, e, uh, variant)["moment"])

    return -jax.grad(msum)(jnp.asarray(theta, dtype))


_zero_torque_point_jit = jax.jit(zero_torque_point, static_argnames=("n_iter",))
_stiffness_jit = jax.jit(co_contraction_stiffness, static_argnames=("variant",))
_release_jit = jax.jit(release_equilibrium, static_argnums=(4,))


def co_contraction_curve(params: Params, n: int = 101, *, u_h=None) -> dict:
    """The zero-torque curve C0, f0(u_c0) by normalised arc length, and k_c along it.

    Uses :func:`wristjax.equilibrium.zero_torque_curve` (the issue-3 product) when it
    is available, else the local root finder :func:`zero_torque_point` on a dense e_af
    grid (same definition: MODEL.md §6).

    Returns:
        dict of numpy arrays (n,): ``u_c0``, ``e_af``, ``e_ae``, ``k_c`` [N·m/rad], and
        ``source`` (which implementation).
    """
    try:
        from . import equilibrium as eq  # noqa: PLC0415

        zt = getattr(eq, "zero_torque_curve", None)
    except ImportError:  # pragma: no cover - depends on the other module landing
        zt = None
    if zt is not None:
        c = zt(params, n=n, u_h=u_h)
        valid = np.asarray(c.valid, bool)
        if valid.sum() >= 2:
            out = {k: np.asarray(getattr(c, k))[valid] for k in ("u_c0", "e_af", "e_ae", "k_c")}
            out["source"] = "wristjax.equilibrium.zero_torque_curve"
            out["_curve"] = c
            return out
    return _local_curve(params, n, u_h)


def _local_curve(params, n, u_h):
    e_af = jnp.linspace(0.0, 1.0, int(n))
    e_ae, _, valid = jax.jit(jax.vmap(lambda a: zero_torque_point(params, a, u_h=u_h)))(e_af)
    e_af, e_ae, valid = np.asarray(e_af), np.asarray(e_ae), np.asarray(valid)
    if valid.sum() < 2:
        raise ValueError("the zero-torque curve has fewer than 2 points inside the unit square for these params")
    e_af, e_ae = e_af[valid], e_ae[valid]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(e_af), np.diff(e_ae)))])
    u = s / s[-1]
    k_c = np.asarray(jax.jit(jax.vmap(lambda a, b: co_contraction_stiffness(params, a, b, u_h=u_h)))(
        jnp.asarray(e_af), jnp.asarray(e_ae)))
    return dict(u_c0=u, e_af=e_af, e_ae=e_ae, k_c=k_c, source="wristjax.tremor.zero_torque_point (local)")


def _f0(curve, u):
    """(e_af, e_ae, k_c) at u_c0 by linear interpolation along the curve (numpy)."""
    u = np.asarray(u, float)
    if np.any(u < 0) or np.any(u > 1):
        raise ValueError(f"u_c0 must be in [0, 1], got range [{u.min()}, {u.max()}]")
    return (np.interp(u, curve["u_c0"], curve["e_af"]), np.interp(u, curve["u_c0"], curve["e_ae"]),
            np.interp(u, curve["u_c0"], curve["k_c"]))


# ---------------------------------------------------------------------------------------
# simulations under tremor
# ---------------------------------------------------------------------------------------
def _n_buffer(params, dt):
    return int(delay_steps(params, dt).max())


@partial(jax.jit, static_argnames=("variant", "duration", "dt", "save_every", "n_buffer"))
def _point(params, e_af, e_ae, amplitude, frequency, k_c, t_start, *, variant, duration, dt, save_every,
           n_buffer):
    """One tremor simulation at constant co-activation and its metrics (vmapped by the maps)."""
    M = params.n_muscles
    inp = make_inputs(M, e_af=constant(e_af), e_ae=constant(e_ae), M_e=sinusoid(amplitude, frequency))
    if variant == "reduced":
        tr = simulate(params, inp, duration=duration, dt=dt, variant="reduced", reduced_stiffness=k_c,
                      save_every=save_every)
        status = jnp.zeros((), jnp.int32)
    else:
        tr = simulate(params, inp, duration=duration, dt=dt, variant=variant, save_every=save_every,
                      n_buffer=n_buffer)
        e = channel_to_muscles(params, jnp.stack([e_af, e_ae]))
        _, _, status = release_equilibrium(params, e, jnp.zeros((M,), e.dtype), 0.0,
                                           "full" if variant == "full" else variant)
    m = tremor_metrics(tr.t, tr.theta, tr.omega, frequency, t_start=t_start)
    ok = tr.finite & ~tr.left_range(params) & jnp.isfinite(m.theta_amplitude)
    return m, ok, status


def simulate_point(params: Params, *, e_af, e_ae, amplitude, frequency, variant: str = "full", k_c=0.0,
                   duration: float = 2.0, t_transient: float = 1.0, dt: float = DEFAULT_DT,
                   save_every: int = 10):
    """One tremor simulation and its metrics (the building block of :func:`attenuation_map`).

    Args:
        params; e_af, e_ae: constant co-activation; amplitude [N·m], frequency [Hz] of the
        sinusoidal tremor; variant: "full", "simplified", "no_muscle" or "reduced" (uses
        ``k_c`` [N·m/rad]); duration [s]; t_transient [s]; dt [s]; save_every.

    Returns:
        (:class:`TremorMetrics`, ok flag (finite and inside the range of motion),
        release-equilibrium status of the co-activation (0 = converged)).
    """
    dtype = jnp.result_type(params.joint.J)
    a = [jnp.asarray(v, dtype) for v in (e_af, e_ae, amplitude, frequency, k_c, t_transient)]
    return _point(params, *a, variant=variant, duration=float(duration), dt=float(dt), save_every=int(save_every),
                  n_buffer=_n_buffer(params, dt))


def _batched_points(params, variant, e_af, e_ae, amp, freq, k_c, t_start, *, duration, dt, save_every,
                    batch_size=None):
    """All points of a flat batch in one compiled call (lax.map over vmapped chunks)."""
    dtype = jnp.result_type(params.joint.J)
    xs = tuple(jnp.asarray(np.asarray(v, float), dtype) for v in (e_af, e_ae, amp, freq, k_c))
    nb = _n_buffer(params, dt)
    fn = partial(_point, variant=variant, duration=float(duration), dt=float(dt), save_every=int(save_every),
                 n_buffer=nb)
    ts = jnp.asarray(t_start, dtype)

    @jax.jit
    def run(p, xs):
        g = lambda x: fn(p, *x, ts)  # noqa: E731
        if batch_size is None or batch_size >= xs[0].shape[0]:
            return jax.vmap(g)(xs)
        return jax.lax.map(g, xs, batch_size=int(batch_size))

    return run(params, xs)


# ---------------------------------------------------------------------------------------
# Fig. 5
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Fig5Result:
    """Result of :func:`fig5_comparison`.

    Attributes:
        trajectories: variant -> :class:`~wristjax.simulate.Trajectory`.
        metrics: variant -> :class:`TremorMetrics` (numpy scalars).
        attenuation: variant -> θ-amplitude attenuation ratio vs "no_muscle".
        e_af, e_ae: the co-activation used (same for every variant).
        k_c: muscles' static stiffness at θ = 0 for "full" and "simplified" [N·m/rad].
        theta_eq: variant -> release-equilibrium angle of the co-activation [rad].
        drive: dict(amplitude [N·m], frequency [Hz], phase [rad]).
        t_transient: start of the analysis window [s].
    """

    trajectories: dict
    metrics: dict
    attenuation: dict
    e_af: float
    e_ae: float
    k_c: dict
    theta_eq: dict
    drive: dict
    t_transient: float

    def summary_lines(self) -> list[str]:
        """Human-readable lines: amplitudes in degrees, ratios, phases."""
        out = [f"co-activation e_af = {self.e_af:.4f}, e_ae = {self.e_ae:.4f}; tremor "
               f"{self.drive['amplitude']} N·m at {self.drive['frequency']} Hz"]
        for v, m in self.metrics.items():
            out.append(f"{v:>10s}: theta amplitude {np.degrees(float(m.theta_amplitude)):.3f} deg, "
                       f"omega amplitude {float(m.omega_amplitude):.3f} rad/s, attenuation "
                       f"{float(self.attenuation[v]):.3f}, phase {np.degrees(float(m.theta_phase)):.1f} deg, "
                       f"mean {np.degrees(float(m.theta_mean)):.2f} deg")
        return out


def fig5_comparison(params: Params, *, e_af: float = 0.2, e_ae: float | None = None, u_c0: float | None = None,
                    amplitude: float = 0.2, frequency: float = 5.0, phase: float = 0.0, M_e: Signal | None = None,
                    pulses: dict | None = None, u_h=0.0, variants=FIG5_VARIANTS, duration: float = 2.5,
                    t_transient: float = 1.0, dt: float = DEFAULT_DT, save_every: int = 5,
                    theta0=None) -> Fig5Result:
    """The paper's Fig. 5 as one call: the variants under the same tremor drive and the same FES.

    The co-activation is (e_af, e_ae); with ``e_ae=None`` e_ae is chosen on the zero-torque
    curve of the full model for the given e_af (so the full model trembles about θ = 0),
    or, with ``u_c0``, both come from f0(u_c0).  The same co-activation (and ``pulses``,
    if given) drives every variant.  Variants: any of "no_muscle", "full",
    "simplified", "reduced" (eqs. (13)-(14) with k_c of the full model at this point).

    Args:
        params: :class:`~wristjax.params.Params`.
        e_af, e_ae, u_c0: co-activation (see above).
        amplitude [N·m], frequency [Hz], phase [rad]: the sinusoidal tremor, or ``M_e``:
            any Signal (then ``frequency``/``phase`` are used by the metrics only).
        pulses: optional FES pulse trains (``make_inputs`` format), e.g.
            :func:`fes_tremor_pulses`.
        u_h: descending drive; variants; duration [s]; t_transient: analysis start [s];
        dt [s]; save_every; theta0: initial angle (None = release equilibrium).

    Returns:
        :class:`Fig5Result`.
    """
    validate_params(params)
    for v in variants:
        if v not in ("no_muscle", "full", "simplified", "reduced"):
            raise ValueError(f"variants: unknown variant {v!r}")
    if not (0 <= t_transient < duration):
        raise ValueError(f"t_transient must be in [0, duration), got {t_transient!r}")
    if u_c0 is not None:
        curve = co_contraction_curve(params)
        e_af, e_ae, _ = (float(x) for x in _f0(curve, u_c0))
    elif e_ae is None:
        if not (0.0 <= e_af <= 1.0):
            raise ValueError(f"e_af must be in [0, 1], got {e_af!r}")
        ea, _, valid = _zero_torque_point_jit(params, jnp.asarray(e_af, jnp.result_type(params.joint.J)))
        if not bool(valid):
            raise ValueError(f"e_af = {e_af}: no e_ae in [0, 1] gives zero torque at θ = 0; pass e_ae explicitly")
        e_ae = float(ea)
    if M_e is None:
        M_e = sinusoidal_tremor(amplitude, frequency, phase)
    inp = make_inputs(params.n_muscles, u_h=u_h, e_af=float(e_af), e_ae=float(e_ae), M_e=M_e, pulses=pulses)
    k_c = {v: float(_stiffness_jit(params, e_af, e_ae, variant=v)) for v in ("full", "simplified")}
    trajs, mets, th_eq = {}, {}, {}
    e_m = channel_to_muscles(params, jnp.asarray([e_af, e_ae]))
    uh_m = inp.u_h(0.0)
    metric_fn = jax.jit(partial(tremor_metrics, t_start=t_transient, drive_phase=phase))
    for v in variants:
        if v == "reduced":
            tr = simulate(params, inp, duration=duration, dt=dt, variant="reduced", reduced_stiffness=k_c["full"],
                          save_every=save_every, theta0=theta0)
            th_eq[v] = 0.0
        else:
            tr = simulate(params, inp, duration=duration, dt=dt, variant=v, save_every=save_every, theta0=theta0)
            th, _, st = _release_jit(params, e_m, uh_m, 0.0, v)
            th_eq[v] = float(th) if int(st) == 0 else float("nan")
        trajs[v] = tr
        mets[v] = jax.tree.map(np.asarray, metric_fn(tr.t, tr.theta, tr.omega, frequency))
    ref = mets.get("no_muscle")
    if ref is None:
        tr = simulate(params, inp, duration=duration, dt=dt, variant="no_muscle", save_every=save_every,
                      theta0=theta0)
        ref = jax.tree.map(np.asarray, metric_fn(tr.t, tr.theta, tr.omega, frequency))
    att = {v: float(m.theta_amplitude / ref.theta_amplitude) for v, m in mets.items()}
    return Fig5Result(trajs, mets, att, float(e_af), float(e_ae), k_c, th_eq,
                      dict(amplitude=float(amplitude), frequency=float(frequency), phase=float(phase)),
                      float(t_transient))


# ---------------------------------------------------------------------------------------
# attenuation maps
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AttenuationMap:
    """Result of :func:`attenuation_map` (numpy arrays).

    Attributes:
        u_c0 (U,), frequency (F,) [Hz], amplitude [N·m]: the grid and the drive amplitude.
        e_af, e_ae, k_c (U,): the co-activation f0(u_c0) and the full model's k_c [N·m/rad].
        reference: :class:`TremorMetrics` of the no-muscle response, fields (F,).
        metrics: variant -> :class:`TremorMetrics` with fields (U, F).
        attenuation: variant -> θ-amplitude ratio vs the no-muscle response (U, F).
        ok: variant -> bool (U, F): finite, inside the range of motion, and the
            co-activation's static equilibrium converged (status 0) for muscle variants.
        status: variant -> int (U, F) release-equilibrium status of the co-activation.
        curve_source: which zero-torque implementation gave f0.
    """

    u_c0: Any
    frequency: Any
    amplitude: float
    e_af: Any
    e_ae: Any
    k_c: Any
    reference: Any
    metrics: dict
    attenuation: dict
    ok: dict
    status: dict
    curve_source: str

    def to_columns(self) -> dict:
        """Long-format columns (one row per variant × u_c0 × frequency) for CSV output."""
        cols = {k: [] for k in ("variant_index", "u_c0", "e_af", "e_ae", "k_c", "frequency", "theta_amplitude",
                                "omega_amplitude", "theta_phase", "theta_mean", "dominant_frequency",
                                "reference_theta_amplitude", "attenuation", "ok")}
        U, F = len(self.u_c0), len(self.frequency)
        uu, ff = np.meshgrid(np.arange(U), np.arange(F), indexing="ij")
        for vi, (v, m) in enumerate(self.metrics.items()):
            cols["variant_index"].append(np.full(U * F, vi))
            cols["u_c0"].append(np.asarray(self.u_c0)[uu].ravel())
            cols["e_af"].append(np.asarray(self.e_af)[uu].ravel())
            cols["e_ae"].append(np.asarray(self.e_ae)[uu].ravel())
            cols["k_c"].append(np.asarray(self.k_c)[uu].ravel())
            cols["frequency"].append(np.asarray(self.frequency)[ff].ravel())
            for k in ("theta_amplitude", "omega_amplitude", "theta_phase", "theta_mean", "dominant_frequency"):
                cols[k].append(np.asarray(getattr(m, k)).ravel())
            cols["reference_theta_amplitude"].append(np.asarray(self.reference.theta_amplitude)[ff].ravel())
            cols["attenuation"].append(np.asarray(self.attenuation[v]).ravel())
            cols["ok"].append(np.asarray(self.ok[v]).astype(float).ravel())
        return {k: np.concatenate(v) for k, v in cols.items()}


def attenuation_map(params: Params, *, u_c0=None, frequencies=None, amplitude: float = 0.2,
                    variants=_MAP_VARIANTS, duration: float = 2.0, t_transient: float = 1.0,
                    dt: float = DEFAULT_DT, save_every: int = 10, batch_size: int | None = None,
                    curve: dict | None = None) -> AttenuationMap:
    """Tremor attenuation over co-contraction level u_c0 (along C0) × tremor frequency.

    For each variant, every (u_c0, f) point is one simulation of the wrist at the constant
    co-activation f0(u_c0) under M_e = A sin(2π f t), and the whole grid is ONE compiled,
    vectorised call (``vmap``; ``lax.map`` over chunks of ``batch_size`` to bound memory).
    Only the metrics leave the compiled call (trajectories are reduced inside).  The
    reference is the no-muscle response at each frequency; "reduced" is eqs. (13)-(14)
    with the full model's k_c(f0(u_c0)) (no damping, no reflex dynamics).

    Args:
        params: :class:`~wristjax.params.Params`.
        u_c0: co-contraction levels in [0, 1] (U,) (default 11 levels 0..1).
        frequencies: tremor frequencies [Hz] (F,) (default 3..12 Hz, 10 values).
        amplitude: tremor moment amplitude [N·m].
        variants: subset of ("full", "simplified", "reduced").
        duration [s], t_transient [s] (analysis start), dt [s], save_every.
        batch_size: simulations per vmapped chunk (None = all at once).
        curve: precomputed :func:`co_contraction_curve` (default: computed here).

    Returns:
        :class:`AttenuationMap`.
    """
    validate_params(params)
    u = np.linspace(0.0, 1.0, 11) if u_c0 is None else np.asarray(u_c0, float).ravel()
    f = np.linspace(3.0, 12.0, 10) if frequencies is None else np.asarray(frequencies, float).ravel()
    if np.any(f <= 0) or not np.all(np.isfinite(f)):
        raise ValueError("frequencies must be positive and finite [Hz]")
    if np.any(f * (duration - t_transient) < 1.0 - 1e-9):
        raise ValueError("duration - t_transient must hold at least one period of the lowest frequency")
    for v in variants:
        if v not in _MAP_VARIANTS:
            raise ValueError(f"variants: unknown variant {v!r}; choose from {_MAP_VARIANTS}")
    curve = co_contraction_curve(params) if curve is None else curve
    e_af, e_ae, k_c = _f0(curve, u)
    U, F = len(u), len(f)
    kw = dict(duration=duration, dt=dt, save_every=save_every, batch_size=batch_size)
    ref, _, _ = _batched_points(params, "no_muscle", np.zeros(F), np.zeros(F), np.full(F, amplitude), f,
                                np.zeros(F), t_transient, **kw)
    ref = jax.tree.map(np.asarray, ref)
    uu, ff = np.meshgrid(np.arange(U), np.arange(F), indexing="ij")
    uu, ff = uu.ravel(), ff.ravel()
    mets, att, oks, sts = {}, {}, {}, {}
    for v in variants:
        m, ok, st = _batched_points(params, v, e_af[uu], e_ae[uu], np.full(U * F, amplitude), f[ff], k_c[uu],
                                    t_transient, **kw)
        m = jax.tree.map(lambda x: np.asarray(x).reshape(U, F), m)
        mets[v] = m
        att[v] = m.theta_amplitude / ref.theta_amplitude[None, :]
        sts[v] = np.asarray(st).reshape(U, F)
        oks[v] = np.asarray(ok).reshape(U, F) & (sts[v] == 0)
    return AttenuationMap(u, f, float(amplitude), e_af, e_ae, k_c, ref, mets, att, oks, sts, curve["source"])


# ---------------------------------------------------------------------------------------
# mechanism study: which ingredient decides full vs simplified
# ---------------------------------------------------------------------------------------
#: (label, parameter overrides for the full model, e_af or None (= study default), frequency or None)
DEFAULT_MECHANISMS = (
    ("baseline", {}, None, None),
    ("reflex off (k_rfs = k_rfd = 0)", dict(k_rfs=0.0, k_rfd=0.0), None, None),
    ("velocity reflex off (k_rfd = 0)", dict(k_rfd=0.0), None, None),
    ("reflex gains x2", "gains_x2", None, None),
    ("reflex delay 10 ms", dict(tau_d=0.010), None, None),
    ("reflex delay 50% longer", "delay_x1.5", None, None),
    ("stiff tendon (eps0_se / 4)", "eps0_div4", None, None),
    ("very stiff tendon (eps0_se / 20)", "eps0_div20", None, None),
    ("very stiff tendon + reflex off", "stiff_noreflex", None, None),
    ("compliant tendon (eps0_se x 2)", "eps0_x2", None, None),
    ("low activation (e_af = 0.05)", {}, 0.05, None),
    ("high activation (e_af = 0.5)", {}, 0.5, None),
    ("frequency 3 Hz", {}, None, 3.0),
    ("frequency 8 Hz", {}, None, 8.0),
    ("frequency 12 Hz", {}, None, 12.0),
)


def _resolve_overrides(params, ov, dt):
    mp = params.muscles
    if isinstance(ov, dict):
        return ov
    table = {
        "gains_x2": dict(k_rfs=2 * np.asarray(mp.k_rfs), k_rfd=2 * np.asarray(mp.k_rfd)),
        "delay_x1.5": dict(tau_d=np.round(1.5 * np.asarray(mp.tau_d) / dt) * dt),
        "eps0_div4": dict(eps0_se=np.asarray(mp.eps0_se) / 4),
        "eps0_div20": dict(eps0_se=np.asarray(mp.eps0_se) / 20),
        "stiff_noreflex": dict(eps0_se=np.asarray(mp.eps0_se) / 20, k_rfs=0.0, k_rfd=0.0),
        "eps0_x2": dict(eps0_se=np.asarray(mp.eps0_se) * 2),
    }
    return table[ov]


def mechanism_study(params: Params, *, e_af: float = 0.2, amplitude: float = 0.2, frequency: float = 5.0,
                    mechanisms=DEFAULT_MECHANISMS, duration: float = 2.0, t_transient: float = 1.0,
                    dt: float = 2e-4, save_every: int = 10) -> dict:
    """Switch one ingredient at a time and compare full vs simplified tremor attenuation.

    Each case changes the full model's parameters (tendon compliance eps0_se, reflex
    gains k_rfs/k_rfd, delay τ_d), the activation level e_af (e_ae on the zero-torque
    curve of the *modified* full model, so every case trembles about θ = 0) or the
    frequency.  The simplified model (rigid tendon, no reflex) runs at the same
    co-activation.  All cases of one variant run as one vmapped call over stacked
    parameter sets (delays are traced; the ring buffer is sized for the longest).

    Returns:
        dict of numpy arrays/lists, one entry per case: ``label``, ``e_af``, ``e_ae``,
        ``frequency``, ``amp_no_muscle``, ``amp_full``, ``amp_simplified`` [rad],
        ``att_full``, ``att_simplified`` (ratios vs no muscle), ``k_c_full``,
        ``k_c_simplified`` [N·m/rad] (static stiffness at θ = 0), ``phase_full``,
        ``phase_simplified`` [rad], ``ok``.
    """
    validate_params(params)
    plist, rows = [], []
    for label, ov, eaf, fr in mechanisms:
        p = params.replace(**_resolve_overrides(params, ov, dt)) if ov else params
        eaf = e_af if eaf is None else eaf
        fr = frequency if fr is None else fr
        ea, _, valid = _zero_torque_point_jit(p, jnp.asarray(eaf, jnp.result_type(p.joint.J)))
        plist.append(p)
        rows.append((label, float(eaf), float(ea), float(fr), bool(valid)))
    P = jax.tree.map(lambda *xs: jnp.stack(xs), *plist)
    nb = max(_n_buffer(p, dt) for p in plist)
    dtype = jnp.result_type(params.joint.J)
    eaf = jnp.asarray([r[1] for r in rows], dtype)
    eae = jnp.asarray([r[2] for r in rows], dtype)
    fr = jnp.asarray([r[3] for r in rows], dtype)
    out = {}
    for v in ("no_muscle", "full", "simplified"):
        fn = partial(_point, variant=v, duration=float(duration), dt=float(dt), save_every=int(save_every),
                     n_buffer=nb)
        ts = jnp.asarray(t_transient, dtype)
        m, ok, st = jax.jit(jax.vmap(lambda p, a, b, f: fn(p, a, b, jnp.asarray(amplitude, dtype), f,
                                                           jnp.zeros((), dtype), ts)))(P, eaf, eae, fr)
        out[v] = (jax.tree.map(np.asarray, m), np.asarray(ok) & (np.asarray(st) == 0))
    kc = {v: np.asarray(jax.jit(jax.vmap(lambda p, a, b: co_contraction_stiffness(p, a, b, variant=v)))(P, eaf, eae))
          for v in ("full", "simplified")}
    ref = out["no_muscle"][0].theta_amplitude
    return dict(
        label=[r[0] for r in rows], e_af=np.asarray(eaf), e_ae=np.asarray(eae), frequency=np.asarray(fr),
        amp_no_muscle=ref, amp_full=out["full"][0].theta_amplitude, amp_simplified=out["simplified"][0].theta_amplitude,
        att_full=out["full"][0].theta_amplitude / ref, att_simplified=out["simplified"][0].theta_amplitude / ref,
        phase_full=out["full"][0].theta_phase, phase_simplified=out["simplified"][0].theta_phase,
        k_c_full=kc["full"], k_c_simplified=kc["simplified"],
        ok=out["full"][1] & out["simplified"][1] & np.asarray([r[4] for r in rows]))
