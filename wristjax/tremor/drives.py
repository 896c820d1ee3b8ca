"""Tremor drives: sinusoidal, multi-sinusoidal and band-limited random tremor moments, FES bursts.

Tremor is an external moment M_e(t) [N·m] on the joint (eq. (1)), or tremor induced by bursts of
FES on one channel (the paper's Fig. 3 protocol); MODEL.md §7.  The moments are
:class:`~wristjax.inputs.Signal` objects, the bursts a ``pulses`` dict, for
:func:`~wristjax.inputs.make_inputs`.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ..inputs import Signal, sampled, sinusoid, sum_of_sinusoids

__all__ = ["sinusoidal_tremor", "multi_tremor", "random_tremor", "random_tremor_components", "fes_tremor_pulses"]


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
    return Signal(offset=jnp.zeros((1,), dtype), amp=z, freq=z, phase=z, samples=v, t0=jnp.zeros((), dtype),
                  dt_s=jnp.asarray(dt_s, dtype), hold=False, extend=True)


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
