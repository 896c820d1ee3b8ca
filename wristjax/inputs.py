"""Input signals over time: descending drive, FES, external moment.

A :class:`Signal` is a jit/vmap-friendly description of a vector-valued function of
time, value(t) = offset + Σ_k amp_k sin(2π freq_k t + phase_k) + sampled(t), where
``sampled`` is a uniformly sampled series (linear interpolation, or zero-order hold
when ``hold=True``; 0 outside its span unless ``extend``).  It covers constants,
sinusoids, sums of sinusoids and arbitrary recorded signals, and can be batched
(vmapped) like any pytree.

:class:`Inputs` bundles what drives the wrist model:

* ``u_h``: descending drive per muscle (shape (M,), in [0, 1]);
* ``e_a``: FES excitation per channel given directly (shape (2,): flexor channel
  e_af, extensor channel e_ae; in [0, 1]) - the form used by the paper's maps;
* ``pulses``: optionally, a :class:`PulseTrain` per channel (amplitude [A], pulse
  width [s], frequency [Hz]); its excitation e_as(i, p)·e_at adds to ``e_a``;
* ``M_e``: external moment [N·m] (shape (1,)).

Build them with :func:`make_inputs`; it validates ranges and names the argument.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["Signal", "PulseTrain", "Inputs", "constant", "sinusoid", "sum_of_sinusoids", "sampled",
           "make_inputs", "as_signal"]


@dataclass(frozen=True)
class Signal:
    """Vector signal of time (see module docstring).  Shapes: offset (D,), amp/freq/phase
    (K, D), samples (N, D), t0 and dt_s scalars [s]; ``hold`` and ``extend`` static."""

    offset: Any
    amp: Any
    freq: Any
    phase: Any
    samples: Any
    t0: Any
    dt_s: Any
    hold: bool = False
    extend: bool = True

    def __call__(self, t):
        """Value at time t [s] (scalar) -> (D,)."""
        v = self.offset + jnp.sum(self.amp * jnp.sin(2 * jnp.pi * self.freq * t + self.phase), axis=0)
        n = self.samples.shape[0]
        if n == 0:
            return v
        x = (t - self.t0) / self.dt_s
        if self.hold:
            i = jnp.clip(jnp.floor(x + 1e-9).astype(jnp.int32), 0, n - 1)
            s = self.samples[i]
        else:
            i = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, max(n - 2, 0))
            w = jnp.clip(x - i, 0.0, 1.0)
            s = self.samples[i] * (1 - w) + self.samples[jnp.minimum(i + 1, n - 1)] * w
        if not self.extend:
            s = jnp.where((x >= 0) & (x <= n - 1), s, 0.0)
        return v + s

    @property
    def dim(self) -> int:
        return int(np.shape(self.offset)[-1])

    def bounds(self):
        """Concrete (lower, upper) bounds of the signal over all time (numpy, per dim)."""
        off = np.asarray(self.offset)
        amp = np.abs(np.asarray(self.amp)).sum(axis=0)
        lo, hi = off - amp, off + amp
        s = np.asarray(self.samples)
        if s.shape[0]:
            smin, smax = s.min(axis=0), s.max(axis=0)
            if not self.extend:
                smin, smax = np.minimum(smin, 0.0), np.maximum(smax, 0.0)
            lo, hi = lo + smin, hi + smax
        return lo, hi


Signal = jax.tree_util.register_dataclass(
    Signal, data_fields=["offset", "amp", "freq", "phase", "samples", "t0", "dt_s"], meta_fields=["hold", "extend"])


def _arr(x, dim=None):
    a = jnp.asarray(x, dtype=jnp.result_type(float))
    if dim is not None:
        a = jnp.broadcast_to(a, (dim,)) if a.ndim <= 1 else a
    return a


def constant(value, dim: int = 1) -> Signal:
    """Constant signal; ``value`` scalar or shape (dim,)."""
    off = _arr(value, dim)
    z = jnp.zeros((0, off.shape[-1]), off.dtype)
    return Signal(offset=off, amp=z, freq=z, phase=z, samples=z, t0=jnp.zeros((), off.dtype),
                  dt_s=jnp.ones((), off.dtype))


def sinusoid(amplitude, frequency, phase=0.0, offset=0.0, dim: int = 1) -> Signal:
    """offset + amplitude sin(2π frequency t + phase); frequency [Hz], phase [rad]."""
    return sum_of_sinusoids([amplitude], [frequency], [phase], offset, dim)


def sum_of_sinusoids(amplitudes, frequencies, phases=None, offset=0.0, dim: int = 1) -> Signal:
    """offset + Σ_k a_k sin(2π f_k t + φ_k); each argument shape (K,) or (K, dim)."""
    amps = jnp.asarray(amplitudes, dtype=jnp.result_type(float))
    K = amps.shape[0]
    amps = jnp.broadcast_to(amps.reshape(K, -1), (K, dim))
    freqs = jnp.broadcast_to(jnp.asarray(frequencies, amps.dtype).reshape(K, -1), (K, dim))
    ph = jnp.zeros_like(amps) if phases is None else jnp.broadcast_to(jnp.asarray(phases, amps.dtype).reshape(K, -1), (K, dim))
    off = _arr(offset, dim)
    z = jnp.zeros((0, dim), amps.dtype)
    return Signal(offset=off, amp=amps, freq=freqs, phase=ph, samples=z, t0=jnp.zeros((), amps.dtype),
                  dt_s=jnp.ones((), amps.dtype))


def sampled(t, values, *, hold: bool = False, extend: bool = True) -> Signal:
    """Signal from samples ``values`` (N,) or (N, D) at uniformly spaced times ``t`` (N,) [s].

    Non-uniform ``t`` raises ``ValueError`` (resample first).  Linear interpolation, or
    zero-order hold with ``hold=True``; outside the span the end values are held when
    ``extend`` (default), else the sampled part is 0.
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float)
    if v.ndim == 1:
        v = v[:, None]
    if t.ndim != 1 or t.shape[0] != v.shape[0] or t.shape[0] < 2:
        raise ValueError(f"sampled: t must be 1-D with one entry per row of values (>= 2), got {t.shape}, {v.shape}")
    if not np.all(np.isfinite(v)) or not np.all(np.isfinite(t)):
        raise ValueError("sampled: t and values must be finite (no NaN)")
    d = np.diff(t)
    if np.any(d <= 0) or np.ptp(d) > 1e-6 * max(np.mean(d), 1e-12):
        raise ValueError("sampled: t must be strictly increasing and uniformly spaced")
    D = v.shape[1]
    z = jnp.zeros((0, D))
    return Signal(offset=jnp.zeros((D,)), amp=z, freq=z, phase=z, samples=jnp.asarray(v), t0=jnp.asarray(t[0]),
                  dt_s=jnp.asarray(float(np.mean(d))), hold=hold, extend=extend)


def as_signal(x, dim: int, name: str) -> Signal:
    """Coerce a scalar/array/Signal to a Signal of dimension ``dim``; errors name ``name``."""
    if isinstance(x, Signal):
        if x.dim != dim:
            raise ValueError(f"{name}: signal has dimension {x.dim}, expected {dim}")
        return x
    a = np.asarray(x, dtype=float)
    if a.ndim > 1 or (a.ndim == 1 and a.shape[0] not in (1, dim)):
        raise ValueError(f"{name}: expected a scalar, shape ({dim},) or a Signal, got shape {a.shape}")
    return constant(jnp.asarray(x, dtype=jnp.result_type(float)), dim)


@dataclass(frozen=True)
class PulseTrain:
    """FES stimulation per channel (2 channels: 0 = flexor, 1 = extensor).

    ``amplitude`` [A], ``pulse_width`` [s], ``frequency`` [Hz], ``on`` (gate, 1 = on,
    0 = off): Signals of dimension 2, held constant over each time step.  No pulses
    are delivered where amplitude <= 0 or on < 0.5.
    """

    amplitude: Signal
    pulse_width: Signal
    frequency: Signal
    on: Signal


PulseTrain = jax.tree_util.register_dataclass(
    PulseTrain, data_fields=["amplitude", "pulse_width", "frequency", "on"], meta_fields=[])


@dataclass(frozen=True)
class Inputs:
    """Everything that drives the model over time (see module docstring)."""

    u_h: Signal
    e_a: Signal
    M_e: Signal
    pulses: Any = None  # PulseTrain or None


Inputs = jax.tree_util.register_dataclass(Inputs, data_fields=["u_h", "e_a", "M_e", "pulses"], meta_fields=[])


def _check_range(sig: Signal, name: str, lo: float, hi: float):
    if any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(sig)):
        return
    if not all(np.all(np.isfinite(np.asarray(leaf))) for leaf in jax.tree.leaves(sig)):
        raise ValueError(f"{name} contains NaN or infinite values")
    b_lo, b_hi = sig.bounds()
    if np.any(b_lo < lo - 1e-12) or np.any(b_hi > hi + 1e-12):
        raise ValueError(f"{name} must stay within [{lo}, {hi}]; its range is [{b_lo.min():.4g}, {b_hi.max():.4g}]")


def make_inputs(n_muscles: int, *, u_h=0.0, e_af=0.0, e_ae=0.0, M_e=0.0, pulses: dict | None = None) -> Inputs:
    """Build and validate the model inputs.

    Args:
        n_muscles: number of muscles M of the parameter set.
        u_h: descending drive, scalar, (M,) or a Signal of dim M; in [0, 1].
        e_af, e_ae: FES excitation of the flexor / extensor channel given directly
            (scalar or Signal of dim 1), in [0, 1].
        M_e: external moment [N·m], scalar or Signal of dim 1 (e.g. :func:`sinusoid`).
        pulses: optional dict with keys ``amplitude`` [A], ``pulse_width`` [s] and
            ``frequency`` [Hz] and optionally ``on`` (gate in {0, 1}, default 1), each a
            scalar, (2,) (flexor, extensor) or a Signal of dim 2 (e.g. bursts:
            ``sampled(t, gate, hold=True)``).

    Raises:
        ValueError: naming the argument for NaN, out-of-range excitations, negative
            pulse parameters, wrong shapes.
    """
    if not isinstance(n_muscles, int) or n_muscles < 1:
        raise ValueError(f"n_muscles must be a positive int, got {n_muscles!r}")
    uh = as_signal(u_h, n_muscles, "u_h")
    _check_range(uh, "u_h", 0.0, 1.0)
    sig_f = as_signal(e_af, 1, "e_af")
    sig_e = as_signal(e_ae, 1, "e_ae")
    _check_range(sig_f, "e_af", 0.0, 1.0)
    _check_range(sig_e, "e_ae", 0.0, 1.0)
    ea = _concat(sig_f, sig_e)
    me = as_signal(M_e, 1, "M_e")
    _check_range(me, "M_e", -np.inf, np.inf)
    pt = None
    if pulses is not None:
        if not isinstance(pulses, dict) or set(pulses) - {"amplitude", "pulse_width", "frequency", "on"}:
            raise ValueError("pulses must be a dict with keys 'amplitude', 'pulse_width', 'frequency' (and 'on')")
        pulses = {"on": 1.0, **pulses}
        sigs = {}
        for k, lim in (("amplitude", (0.0, 1.0)), ("pulse_width", (0.0, 0.01)), ("frequency", (0.0, 1000.0)),
                       ("on", (0.0, 1.0))):
            if k not in pulses:
                raise ValueError(f"pulses is missing '{k}'")
            sigs[k] = as_signal(pulses[k], 2, f"pulses['{k}']")
            _check_range(sigs[k], f"pulses['{k}']", *lim)
        pt = PulseTrain(**sigs)
    return Inputs(uh, ea, me, pt)


def _concat(a: Signal, b: Signal) -> Signal:
    """Stack two 1-D signals into a 2-D one (padding their harmonic/sample lists)."""
    if a.samples.shape[0] and b.samples.shape[0]:
        if a.samples.shape[0] != b.samples.shape[0] or float(a.dt_s) != float(b.dt_s) or float(a.t0) != float(b.t0):
            raise ValueError("e_af and e_ae sampled signals must share their time grid")
    if a.hold != b.hold and a.samples.shape[0] and b.samples.shape[0]:
        raise ValueError("e_af and e_ae sampled signals must use the same interpolation")
    K = max(a.amp.shape[0], b.amp.shape[0])
    N = max(a.samples.shape[0], b.samples.shape[0])

    def pad(x, n):
        return jnp.concatenate([x, jnp.zeros((n - x.shape[0],) + x.shape[1:], x.dtype)], 0)

    def padS(sig, n):
        if sig.samples.shape[0] == n:
            return sig.samples
        return jnp.zeros((n, 1), sig.samples.dtype)

    src = a if a.samples.shape[0] else b
    return Signal(
        offset=jnp.concatenate([a.offset, b.offset]),
        amp=jnp.concatenate([pad(a.amp, K), pad(b.amp, K)], 1),
        freq=jnp.concatenate([pad(a.freq, K), pad(b.freq, K)], 1),
        phase=jnp.concatenate([pad(a.phase, K), pad(b.phase, K)], 1),
        samples=jnp.concatenate([padS(a, N), padS(b, N)], 1),
        t0=src.t0, dt_s=src.dt_s, hold=src.hold, extend=src.extend)
