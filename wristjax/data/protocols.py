"""Experiments and synthetic recordings: stimulation protocols, model inputs, sensor noise.

:func:`fig3_protocol` (FES-induced extensor tremor, then ECR + FCR co-contraction),
:func:`sinusoid_protocol` (sinusoidal tremor moment plus co-contraction steps),
:func:`recording_inputs` (a stimulation schedule as model inputs) and
:func:`synthetic_recording` (simulate the model, add gyroscope white noise and a random-walk
bias drift, sample at the chosen rate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ..inputs import Inputs, PulseTrain, Signal, constant
from ..simulate import simulate
from ..trajectory import DEFAULT_DT
from .recordings import CHANNELS, FORMAT, Recording, save_recording

__all__ = ["Protocol", "fig3_protocol", "sinusoid_protocol", "recording_inputs", "sensor_noise",
           "synthetic_recording"]


# --------------------------------------------------------------------------------------
# Protocols and model inputs
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Protocol:
    """An experiment: stimulation schedule on a uniform grid plus the tremor drive.

    Attributes:
        duration: [s]; the recording covers t in [0, duration].
        sampling_rate: [Hz] of the recording and of the stimulation schedule.
        stim: stimulation columns (see :data:`COLUMNS`), each an array of
            round(duration * sampling_rate) + 1 values in SI units, held between samples.
        tremor_amplitude: amplitude A [N·m] of the external tremor moment
            M_e = A sin(2π f t + φ) (0 = none; the paper's §III-A tremor model).
        tremor_frequency: f [Hz].
        tremor_phase: φ [rad].
        u_h: descending drive of every muscle, in [0, 1].
        name: label (written as the recording's ``session``).
    """

    duration: float
    sampling_rate: float
    stim: dict
    tremor_amplitude: float = 0.0
    tremor_frequency: float = 5.0
    tremor_phase: float = 0.0
    u_h: float = 0.0
    name: str = "protocol"

    @property
    def t(self) -> np.ndarray:
        n = int(round(self.duration * self.sampling_rate)) + 1
        return np.arange(n) / self.sampling_rate

    @property
    def drive(self) -> dict:
        """The drive parameters of :mod:`wristjax.fit` (sensor bias and drift are 0)."""
        return dict(tremor_amplitude=self.tremor_amplitude, tremor_frequency=self.tremor_frequency,
                    tremor_phase=self.tremor_phase, bias=0.0, drift=0.0)


def _grid(duration, sampling_rate):
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration must be > 0 s, got {duration!r}")
    if not (sampling_rate > 0 and math.isfinite(sampling_rate)):
        raise ValueError(f"sampling_rate must be > 0 Hz, got {sampling_rate!r}")
    n = int(round(duration * sampling_rate)) + 1
    return np.arange(n) / sampling_rate


def fig3_protocol(*, duration: float = 4.0, t_cocontraction: float = 2.0, burst_frequency: float = 5.0,
                  burst_duty: float = 0.5, burst_amplitude: float = 0.017,
                  cocontraction_amplitude=(0.020, 0.019), pulse_width: float = 250e-6,
                  pulse_frequency: float = 40.0, sampling_rate: float = 100.0) -> Protocol:
    """The paper's Fig. 3 experiment as a stimulation schedule.

    Tremor is induced by bursts of FES on the extensor channel at ``burst_frequency``
    (on for ``burst_duty`` of each period at ``burst_amplitude``); from
    ``t_cocontraction`` on, both channels also carry a constant co-contraction
    stimulation (``cocontraction_amplitude`` = (flexor, extensor) [A]); the extensor
    bursts continue on top (the tremor source keeps going, as in the experiment
    where EDC kept being stimulated).  All pulses: ``pulse_width`` [s] at
    ``pulse_frequency`` [Hz].  With the default recruitment (threshold 12 mA at
    250 µs) the defaults give e_as ≈ 0.13 during bursts and ≈ 0.38 / 0.28
    (flexor / extensor) for the co-contraction; with the default 3-muscle
    parameters the wrist then oscillates ≈ 0.36 rad peak to peak during the bursts
    alone and ≈ 0.14 rad with co-contraction.

    Returns:
        :class:`Protocol` with pulse-train columns for both channels.
    """
    t = _grid(duration, sampling_rate)
    if not (0 < burst_duty < 1):
        raise ValueError(f"burst_duty must lie in (0, 1), got {burst_duty}")
    if not (0 <= t_cocontraction <= duration):
        raise ValueError(f"t_cocontraction must lie in [0, duration], got {t_cocontraction}")
    cf, ce = (float(v) for v in np.broadcast_to(np.asarray(cocontraction_amplitude, float), (2,)))
    burst_on = np.mod(t * burst_frequency + 1e-9, 1.0) < burst_duty
    cc = t >= t_cocontraction - 1e-12
    amp_e = np.where(burst_on, burst_amplitude, np.where(cc, ce, 0.0))
    amp_f = np.where(cc, cf, 0.0)
    stim = {"amplitude_flexor": amp_f, "pulse_width_flexor": np.full_like(t, pulse_width),
            "frequency_flexor": np.full_like(t, pulse_frequency),
            "amplitude_extensor": amp_e, "pulse_width_extensor": np.full_like(t, pulse_width),
            "frequency_extensor": np.full_like(t, pulse_frequency)}
    return Protocol(duration=float(duration), sampling_rate=float(sampling_rate), stim=stim, name="fig3")


def sinusoid_protocol(*, duration: float = 2.0, tremor_amplitude: float = 0.1, tremor_frequency: float = 5.0,
                      tremor_phase: float = 0.0, steps=((0.0, 0.05, 0.05), (1.0, 0.3, 0.3)),
                      sampling_rate: float = 100.0, u_h: float = 0.0) -> Protocol:
    """Sinusoidal tremor moment plus co-contraction steps of the direct FES excitation.

    Args:
        duration: [s].
        tremor_amplitude: A [N·m] of M_e = A sin(2π f t + φ).
        tremor_frequency: f [Hz].
        tremor_phase: φ [rad].
        steps: ``(t_start [s], e_af, e_ae)`` triples: from ``t_start`` on, the flexor /
            extensor FES excitations (in [0, 1]) are held at these values.
        sampling_rate: [Hz].
        u_h: descending drive in [0, 1].

    Returns:
        :class:`Protocol` with ``excitation_flexor`` / ``excitation_extensor`` columns.
    """
    t = _grid(duration, sampling_rate)
    ef, ee = np.zeros_like(t), np.zeros_like(t)
    for ts, a, b in sorted(steps):
        if not (0 <= a <= 1 and 0 <= b <= 1):
            raise ValueError(f"steps: excitations must lie in [0, 1], got {(a, b)}")
        sel = t >= ts - 1e-12
        ef[sel], ee[sel] = a, b
    return Protocol(duration=float(duration), sampling_rate=float(sampling_rate),
                    stim={"excitation_flexor": ef, "excitation_extensor": ee}, tremor_amplitude=float(tremor_amplitude),
                    tremor_frequency=float(tremor_frequency), tremor_phase=float(tremor_phase), u_h=float(u_h),
                    name="sinusoid")


def _stim_signals(stim: dict, t0: float, ts: float, n: int, pulses: bool):
    """Stimulation columns -> (e_a Signal dim 2, PulseTrain Signals or None) on a hold grid."""
    def sig(cols):
        v = np.stack([np.asarray(c, float) for c in cols], 1)
        z = jnp.zeros((0, 2))
        return Signal(offset=jnp.zeros((2,)), amp=z, freq=z, phase=z, samples=jnp.asarray(v),
                      t0=jnp.asarray(float(t0)), dt_s=jnp.asarray(float(ts)), hold=True, extend=True)

    zero = np.zeros(n)
    e_a = sig([stim.get(f"excitation_{ch}", zero) for ch in CHANNELS])
    pt = None
    if pulses:
        pt = PulseTrain(amplitude=sig([stim.get(f"amplitude_{ch}", zero) for ch in CHANNELS]),
                        pulse_width=sig([stim.get(f"pulse_width_{ch}", zero) for ch in CHANNELS]),
                        frequency=sig([stim.get(f"frequency_{ch}", zero) for ch in CHANNELS]),
                        on=sig([stim.get(f"on_{ch}", np.ones(n)) for ch in CHANNELS]))
    return e_a, pt


def recording_inputs(n_muscles: int, stim: dict, t, *, tremor_amplitude=0.0, tremor_frequency=5.0,
                     tremor_phase=0.0, u_h=0.0, pulses: bool | None = None):
    """Model inputs (:class:`wristjax.inputs.Inputs`) for a stimulation schedule.

    Simulation time 0 is the first sample ``t[0]``.  Stimulation columns are held
    between samples; the external moment is the tremor sinusoid (its arguments may
    be JAX tracers, so the fit can differentiate with respect to them).

    Args:
        n_muscles: M.
        stim: stimulation columns (SI), each (N,).
        t: sample times [s], (N,), uniform.
        tremor_amplitude, tremor_frequency, tremor_phase: M_e = A sin(2π f t + φ) [N·m, Hz, rad].
        u_h: descending drive in [0, 1] (scalar).
        pulses: include pulse-train inputs (default: when ``stim`` has amplitude columns).
    """
    t = np.asarray(t, float)
    n = t.shape[0]
    ts = float(np.mean(np.diff(t)))
    if pulses is None:
        pulses = any(k.startswith("amplitude_") for k in stim)
    e_a, pt = _stim_signals(stim, 0.0, ts, n, pulses)
    if any(np.any((np.asarray(stim[k]) < 0) | (np.asarray(stim[k]) > 1)) for k in stim if k.startswith("excitation")):
        raise ValueError("stim: excitation columns must lie in [0, 1]")
    A = jnp.asarray(tremor_amplitude, dtype=jnp.result_type(float)).reshape(1, 1)
    f = jnp.asarray(tremor_frequency, dtype=A.dtype).reshape(1, 1)
    ph = jnp.asarray(tremor_phase, dtype=A.dtype).reshape(1, 1)
    M_e = Signal(offset=jnp.zeros((1,), A.dtype), amp=A, freq=f, phase=ph, samples=jnp.zeros((0, 1), A.dtype),
                 t0=jnp.zeros((), A.dtype), dt_s=jnp.ones((), A.dtype))
    u = constant(jnp.full((n_muscles,), u_h, dtype=A.dtype), n_muscles)
    return Inputs(u_h=u, e_a=e_a, M_e=M_e, pulses=pt)


# --------------------------------------------------------------------------------------
# Synthetic recordings
# --------------------------------------------------------------------------------------
def sensor_noise(key, n: int, sampling_rate: float, *, noise_std: float = 0.02, bias: float = 0.01,
                 bias_walk: float = 0.002, angle_noise_std: float | None = None) -> dict:
    """The gyroscope (and angle sensor) errors that :func:`synthetic_recording` adds.

    Deterministic in ``key``: the same key gives exactly the errors of the recording
    made with it, so the realised sensor bias of a synthetic recording can be
    reconstructed (e.g. its time average, the value a constant ``bias`` fit estimates).

    Args:
        key: ``jax.random`` key.
        n: number of samples.
        sampling_rate: [Hz].
        noise_std: white rate noise [rad/s]; bias: initial bias [rad/s];
        bias_walk: bias random-walk intensity [rad/s/√s];
        angle_noise_std: white angle noise [rad] (None: no angle).

    Returns:
        dict with ``white`` (n,) [rad/s], ``bias`` (n,) [rad/s] (the walking bias at
        each sample) and ``angle`` (n,) [rad] or None.
    """
    k1, k2, k3 = jax.random.split(key, 3)
    ts = 1.0 / sampling_rate
    white = noise_std * np.asarray(jax.random.normal(k1, (n,)))
    steps = bias_walk * math.sqrt(ts) * np.asarray(jax.random.normal(k2, (n - 1,)))
    walk = bias + np.concatenate([[0.0], np.cumsum(steps)])
    angle = None if angle_noise_std is None else angle_noise_std * np.asarray(jax.random.normal(k3, (n,)))
    return dict(white=white, bias=walk, angle=angle)


def synthetic_recording(params, protocol: Protocol, key, *, noise_std: float = 0.02, bias: float = 0.01,
                        bias_walk: float = 0.002, angle_noise_std: float | None = None, variant: str = "full",
                        dt: float = DEFAULT_DT, subject: str = "synthetic", path=None, units: dict | None = None
                        ) -> Recording:
    """A realistic gyroscope recording generated by the model.

    The model is simulated under the protocol (starting at the release equilibrium
    of the t = 0 inputs), the hand's angular rate is sampled at
    ``protocol.sampling_rate`` and the sensor adds white noise (``noise_std``
    [rad/s] per sample; MEMS gyroscopes at 100 Hz: ≈ 0.01–0.05 rad/s) and a bias
    that starts at ``bias`` [rad/s] and drifts as a random walk with intensity
    ``bias_walk`` [rad/s/√s].

    Args:
        params: :class:`~wristjax.params.Params` (the "true" parameters).
        protocol: :class:`Protocol` (:func:`fig3_protocol`, :func:`sinusoid_protocol`).
        key: ``jax.random`` key (the noise is reproducible from it).
        noise_std: gyroscope white noise [rad/s].
        bias: initial sensor bias [rad/s].
        bias_walk: bias random-walk intensity [rad/s/√s] (0 = constant bias).
        angle_noise_std: if given, also record the wrist angle with this white noise [rad].
        variant: model variant ("full" or "simplified").
        dt: integration step [s]; 1/sampling_rate must be a multiple of it.
        subject: label written to the metadata.
        path: if given, also write the recording there (.csv or .npz).
        units: units to write (see :func:`save_recording`).

    Returns:
        :class:`Recording` (SI).  The noise-free rate is not stored: re-simulate
        with the true parameters for it.
    """
    if noise_std < 0 or bias_walk < 0 or (angle_noise_std is not None and angle_noise_std < 0):
        raise ValueError("noise_std, bias_walk and angle_noise_std must be >= 0")
    t = protocol.t
    ts = 1.0 / protocol.sampling_rate
    se = int(round(ts / dt))
    if se < 1 or abs(se * dt - ts) > 1e-9 * ts:
        raise ValueError(f"dt = {dt} s must divide the sampling interval 1/sampling_rate = {ts} s")
    inputs = recording_inputs(params.n_muscles, protocol.stim, t, tremor_amplitude=protocol.tremor_amplitude,
                              tremor_frequency=protocol.tremor_frequency, tremor_phase=protocol.tremor_phase,
                              u_h=protocol.u_h)
    tr = simulate(params, inputs, duration=float(t[-1]), dt=dt, variant=variant, save_every=se)
    omega = np.asarray(tr.omega)[: t.shape[0]]
    theta = np.asarray(tr.theta)[: t.shape[0]]
    if not np.all(np.isfinite(omega)):
        raise ValueError("synthetic_recording: the simulation produced NaN (check the parameters / protocol)")
    noise = sensor_noise(key, t.shape[0], protocol.sampling_rate, noise_std=noise_std, bias=bias,
                         bias_walk=bias_walk, angle_noise_std=angle_noise_std)
    white, walk = noise["white"], noise["bias"]
    angle = None if angle_noise_std is None else theta + noise["angle"]
    meta = {"format": FORMAT, "sampling_rate_hz": f"{protocol.sampling_rate:g}", "subject": subject,
            "session": protocol.name, "sensor_axis": "flexion",
            "generator": f"wristjax.synthetic_recording(variant={variant}, noise_std={noise_std}, bias={bias}, "
                         f"bias_walk={bias_walk}, angle_noise_std={angle_noise_std}, dt={dt})"}
    rec = Recording(t=t, angular_rate=omega + white + walk, angle=angle,
                    stim={k: np.asarray(v, float) for k, v in protocol.stim.items()},
                    sampling_rate=float(protocol.sampling_rate), metadata=meta)
    if path is not None:
        save_recording(rec, path, units=units)
        rec = rec.replace(source=str(path))
    return rec
