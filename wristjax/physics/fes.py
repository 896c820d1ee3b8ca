"""FES excitation: spatial recruitment e_as(i, p) and temporal recruitment e_at, eq. (11).

Spatial recruitment (MODEL.md §3; the paper's Mohammed et al. 2006 function was
not obtainable): a strength-duration threshold i_th(p) = i_rh (1 + p_ch / p)
(Weiss-Lapicque) and a sigmoid of x = i / i_th(p), rescaled so that e_as = 0 for
x <= 1 and e_as -> 1 at saturation.

Temporal recruitment, eq. (11): ė_at = (k_ea u_a - e_at) / T_ea with u_a the unit
pulse train (width p, frequency f).  While a pulse is on (u_a = 1 > e_at) the
"rise" pair (k_ea_rise, T_ea_rise) applies; between pulses (u_a = 0 < e_at) the
"fall" pair, so e_at decays as exp(-t / T_ea_fall).  Pulses are much shorter than
a sensible time step, so :func:`temporal_step` integrates the (piecewise linear)
ODE exactly over the part of the step each pulse covers, and returns both the
end value and the exact step average; results do not depend on dt.

Defaults make the mean of e_at 1.00 at 40 Hz and 0.35 at 10 Hz (p = 250 µs); see
:func:`temporal_mean_steady` for the frequency response in closed form.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

__all__ = ["threshold_current", "spatial_recruitment", "temporal_step", "temporal_mean_steady"]


def threshold_current(p, i_rh, p_ch):
    """Strength-duration threshold i_th(p) = i_rh (1 + p_ch / p) [A] for pulse width p [s]."""
    return i_rh * (1.0 + p_ch / jnp.maximum(p, 1e-12))


def spatial_recruitment(i, p, i_rh, p_ch, x_mid, x_slope):
    """Fraction of motor units recruited, e_as(i, p) in [0, 1].

    Args:
        i: pulse amplitude [A]; p: pulse width [s]; recruitment parameters (SI).

    e_as = (S(x) - S(1)) / (1 - S(1)) for x = i / i_th(p) > 1, else 0, with the
    logistic S(x) = 1 / (1 + exp(-(x - x_mid) / x_slope)).
    """
    x = i / threshold_current(p, i_rh, p_ch)

    def S(z):
        return 1.0 / (1.0 + jnp.exp(-(z - x_mid) / x_slope))

    s1 = S(1.0)
    return jnp.clip((S(jnp.maximum(x, 1.0)) - s1) / (1.0 - s1), 0.0, 1.0)


def _on(e, tau, k, T):
    """Exact solution of ė = (k - e)/T over time tau, and its integral."""
    q = jnp.exp(-tau / T)
    return k + (e - k) * q, k * tau + (e - k) * T * (1.0 - q)


def _off(e, tau, T):
    """Exact solution of ė = -e/T over time tau, and its integral."""
    q = jnp.exp(-tau / T)
    return e * q, e * T * (1.0 - q)


def temporal_step(e_at, phase, dt, frequency, pulse_width, active, k_rise, T_rise, T_fall, n_pulses: int):
    """Advance e_at and the pulse phase exactly over one step of length dt.

    Pulses start when the phase (in cycles) crosses an integer; each lasts
    ``pulse_width`` seconds.  The inputs are held constant over the step.

    Args:
        e_at: temporal recruitment at the step start (per muscle).
        phase: pulse-train phase in cycles, in [0, 1), at the step start.
        dt: step [s]; frequency [Hz]; pulse_width [s]; active: bool, stimulation on.
        k_rise, T_rise, T_fall: eq. (11) constants.
        n_pulses: static bound on pulses overlapping one step (ceil(dt f_max) + 1).

    Returns:
        (e_at at step end, exact mean of e_at over the step, phase at step end).
    """
    f = jnp.maximum(frequency, 1e-9)
    on = active & (frequency > 0.0)
    period = 1.0 / f

    def body(n, carry):
        e, integ, t = carry
        start = (n - phase) * period  # onset of pulse n (n = 0: the latest onset at or before t=0)
        s = jnp.clip(start, 0.0, dt)
        end = jnp.clip(start + pulse_width, 0.0, dt)
        # off segment [t, s], then on segment [max(s, t), end]
        tau_off = jnp.maximum(s - t, 0.0)
        e, i1 = _off(e, tau_off, T_fall)
        t = jnp.maximum(t, s)
        tau_on = jnp.where(on, jnp.maximum(end - t, 0.0), 0.0)
        e, i2 = _on(e, tau_on, k_rise, T_rise)
        t = t + tau_on
        return e, integ + i1 + i2, t

    e, integ, t = lax.fori_loop(0, n_pulses, body, (e_at, jnp.zeros_like(e_at), jnp.zeros_like(e_at)))
    e, i3 = _off(e, jnp.maximum(dt - t, 0.0), T_fall)
    new_phase = jnp.mod(phase + f * dt, 1.0)
    new_phase = jnp.where(frequency > 0.0, new_phase, phase)
    return e, (integ + i3) / dt, new_phase


def temporal_mean_steady(frequency, pulse_width, k_rise, T_rise, T_fall):
    """Mean of e_at over one period of the periodic steady state (closed form).

    With q = exp(-p/T_rise) and d = exp(-(1/f - p)/T_fall): peak
    e_p = k_rise (1 - q) / (1 - q d), trough d e_p, and the mean follows from the
    exact integrals of both segments.
    """
    T = 1.0 / frequency
    q = jnp.exp(-pulse_width / T_rise)
    d = jnp.exp(-(T - pulse_width) / T_fall)
    ep = k_rise * (1.0 - q) / (1.0 - q * d)
    et = d * ep
    on = k_rise * pulse_width + (et - k_rise) * T_rise * (1.0 - q)
    off = ep * T_fall * (1.0 - d)
    return (on + off) / T
