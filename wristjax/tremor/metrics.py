"""Tremor metrics of a trajectory: amplitude and phase at the drive frequency, RMS, dominant frequency.

Definitions used throughout the tremor study (MODEL.md §7):

* amplitude = amplitude of the fundamental at the drive frequency (rad, rad/s), by
  :func:`wristjax.signal.harmonic_fit` over whole periods after the transient;
* phase = phase of the response minus the phase of the drive, wrapped to (-π, π];
* attenuation ratio = amplitude with muscles / amplitude of the no-muscle response to the
  same drive (< 1: the muscles attenuate the tremor).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from ..signal import dominant_frequency, harmonic_fit, rms, wrap_phase

__all__ = ["TremorMetrics", "tremor_metrics", "attenuation_ratio"]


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
        theta_amplitude=A_th, theta_phase=wrap_phase(p_th - drive_phase),
        omega_amplitude=A_om, omega_phase=wrap_phase(p_om - drive_phase),
        theta_rms=rms(theta, t, t_start=t_start), omega_rms=rms(omega, t, t_start=t_start),
        theta_mean=c_th,
        dominant_frequency=dominant_frequency(omega, t, t_start=t_start, f_min=f_min, f_max=f_max))


def attenuation_ratio(amplitude, reference_amplitude):
    """Attenuation ratio = amplitude / amplitude of the no-muscle response to the same drive.

    < 1 means the muscles attenuate the tremor; 20 log10(ratio) is the attenuation in dB.
    """
    return jnp.asarray(amplitude) / jnp.asarray(reference_amplitude)
