"""A stochastic tremor drive: a stationary narrow-band random moment M_e(t) [N·m].

Real tremor is not a sinusoid: its amplitude and phase wander from cycle to cycle,
a narrow-band random process with a spectral peak a few tenths of a hertz wide.  Here
it is the *velocity* of a damped resonator driven by white noise (a band-pass
second-order process), in state-space form so that it can be appended to the wrist
model's state in a Kalman filter::

    dz = A z dt + B dW,   M_e = C z,   z = (z1, z2) [N·m·s, N·m],

    A = [[0, 1], [-ω0², -2γ]],   B = [[0], [σ]],   C = [[0, 1]],

with ω0 = 2π f0, γ = 2π w and σ = 2 rms √γ, W a standard Wiener process.  Its
one-sided power spectral density (:func:`drive_psd`) is

    G(f) = 2 σ² ω² / ((ω0² - ω²)² + 4 γ² ω²),   ω = 2π f   [(N·m)²/Hz],

which has, exactly, its maximum at f0, half-power (-3 dB) points f± with
f+ - f- = 2 w and f+ f- = f0² (so ``half_width`` w is half the full width at half
power, the ``bandwidth_hz / 2`` of :mod:`wristjax.data.episodes`), and ∫ G df = rms².
Physical parameters (:class:`TremorDrive`): ``f0`` [Hz], ``half_width`` [Hz], ``rms`` [N·m].
The correlation time of the amplitude and phase is 1/γ = 1/(2π w) (0.5 s for w = 0.3 Hz).

Exact discretisation at a step h (:func:`discretize`): z_{k+1} = Ad z_k + q_k with
Ad = exp(A h) and q_k ~ N(0, Qd), Qd = ∫₀ʰ e^{As} B Bᵀ e^{Aᵀs} ds (= P∞ - Ad P∞ Adᵀ,
the stationary identity), P∞ = diag(rms²/ω0², rms²) the
stationary covariance; computed by Van Loan's block exponential.  :func:`sample_drive`
starts from z0 ~ N(0, P∞), so each
realisation is stationary from t = 0; it is a ``lax.scan`` (jit-able, vmap-able over
keys and over the parameters, differentiable in them by reparameterisation).
:func:`drive_signal` wraps a realisation as a sampled :class:`~wristjax.inputs.Signal`
for :func:`wristjax.inputs.make_inputs` / :func:`wristjax.simulate` (linear
interpolation; default 1 ms samples).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..inputs import Signal

__all__ = [
    "TremorDrive",
    "drive_matrices",
    "stationary_covariance",
    "discretize",
    "drive_psd",
    "fit_resonator_psd",
    "drive_autocovariance",
    "sample_drive",
    "drive_signal",
    "drive_subkey",
]


@dataclass(frozen=True)
class TremorDrive:
    """Physical parameters of the stochastic tremor moment (a pytree; any leaf may be traced/batched).

    Attributes:
        f0: peak frequency of the moment's PSD [Hz] (> 0).
        half_width: half of the full width at half power of the PSD [Hz] (> 0); the
            amplitude/phase correlation time is 1 / (2π half_width).
        rms: root-mean-square moment [N·m] (>= 0).
    """

    f0: Any = 5.0
    half_width: Any = 0.3
    rms: Any = 0.1


TremorDrive = jax.tree_util.register_dataclass(TremorDrive, data_fields=["f0", "half_width", "rms"], meta_fields=[])


def _concrete(*xs):
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


def _check(drive: TremorDrive):
    if not isinstance(drive, TremorDrive):
        raise ValueError(f"drive must be a TremorDrive, got {type(drive).__name__}")
    if _concrete(drive.f0, drive.half_width, drive.rms):
        f0, w, r = (np.asarray(v, float) for v in (drive.f0, drive.half_width, drive.rms))
        if not np.all(np.isfinite(f0) & (f0 > 0)):
            raise ValueError(f"drive.f0 must be > 0 Hz, got {drive.f0!r}")
        if not np.all(np.isfinite(w) & (w > 0)):
            raise ValueError(f"drive.half_width must be > 0 Hz, got {drive.half_width!r}")
        if not np.all(np.isfinite(r) & (r >= 0)):
            raise ValueError(f"drive.rms must be >= 0 N·m, got {drive.rms!r}")


def _f(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


def drive_matrices(drive: TremorDrive):
    """Continuous-time state space of the drive (module docstring).

    Returns:
        (A, B, C): A (2, 2) [1/s, 1/s²], B (2, 1) [N·m/√s], C (1, 2); dz = A z dt + B dW,
        M_e = C z.  Scalar parameters only (vmap for batches).
    """
    _check(drive)
    w0 = 2 * jnp.pi * _f(drive.f0)
    g = 2 * jnp.pi * _f(drive.half_width)
    sig = 2 * _f(drive.rms) * jnp.sqrt(g)
    zero = jnp.zeros_like(w0)
    A = jnp.stack([jnp.stack([zero, zero + 1]), jnp.stack([-(w0**2), -2 * g])])
    B = jnp.stack([zero, sig]).reshape(2, 1)
    C = jnp.stack([zero, zero + 1]).reshape(1, 2)
    return A, B, C


def stationary_covariance(drive: TremorDrive):
    """P∞ (2, 2): solution of A P + P Aᵀ + B Bᵀ = 0, = diag(rms²/ω0², rms²) [(N·m·s)², (N·m)²]."""
    _check(drive)
    w0 = 2 * jnp.pi * _f(drive.f0)
    r2 = _f(drive.rms) ** 2
    return jnp.diag(jnp.stack([r2 / w0**2, r2]))


def discretize(drive: TremorDrive, dt):
    """Exact discretisation at step ``dt`` [s]: (Ad, Qd), z_{k+1} = Ad z_k + N(0, Qd).

    Van Loan: expm([[-A, B Bᵀ], [0, Aᵀ]] dt) = [[., F12], [0, F22]], Ad = F22ᵀ,
    Qd = Ad F12 (symmetrised); equal to P∞ - Ad P∞ Adᵀ, without its cancellation at
    small steps.  Differentiable in the parameters and in ``dt``.
    """
    A, B, _ = drive_matrices(drive)
    h = _f(dt)
    M = jnp.block([[-A, B @ B.T], [jnp.zeros_like(A), A.T]]) * h
    F = jax.scipy.linalg.expm(M)
    Ad = F[2:, 2:].T
    Q = Ad @ F[:2, 2:]
    return Ad, 0.5 * (Q + Q.T)


def _chol2(Q):
    """Cholesky factor of a 2 x 2 covariance, clamped at 0 (no NaN for a near-singular Q)."""
    l11 = jnp.sqrt(jnp.maximum(Q[0, 0], 0.0))
    l21 = jnp.where(l11 > 0, Q[1, 0] / jnp.where(l11 > 0, l11, 1.0), 0.0)
    l22 = jnp.sqrt(jnp.maximum(Q[1, 1] - l21**2, 0.0))
    z = jnp.zeros_like(l11)
    return jnp.stack([jnp.stack([l11, z]), jnp.stack([l21, l22])])


def drive_psd(drive: TremorDrive, f, dt=None):
    """One-sided PSD of M_e [(N·m)²/Hz] at frequencies ``f`` [Hz] (any shape).

    Args:
        drive: :class:`TremorDrive`.
        f: frequencies [Hz].
        dt: None for the continuous process, G(f) of the module docstring (∫₀^∞ G df =
            rms²); or a sample step [s] for the exact PSD of the sampled sequence
            M_e(k dt) (aliasing included: what a Welch estimate of samples converges to),
            (2 dt) C (e^{iθ} - Ad)⁻¹ Qd (e^{-iθ} - Adᵀ)⁻¹ Cᵀ with θ = 2π f dt, for |f| <= 1/(2 dt).

    Returns:
        PSD, same shape as ``f``.
    """
    _check(drive)
    fa = jnp.asarray(f, dtype=jnp.result_type(float))
    if dt is None:
        w = 2 * jnp.pi * fa
        w0 = 2 * jnp.pi * _f(drive.f0)
        g = 2 * jnp.pi * _f(drive.half_width)
        sig2 = 4 * _f(drive.rms) ** 2 * g
        return 2 * sig2 * w**2 / ((w0**2 - w**2) ** 2 + 4 * g**2 * w**2)
    Ad, Qd = discretize(drive, dt)
    _, _, C = drive_matrices(drive)
    zi = jnp.exp(1j * 2 * jnp.pi * fa.reshape(-1) * _f(dt))
    eye = jnp.eye(2, dtype=zi.dtype)

    def one(z):
        h = jnp.linalg.solve((z * eye - Ad).T, C[0].astype(z.dtype))  # C (zI - Ad)^-1, as a vector
        return jnp.real(h @ Qd @ jnp.conj(h))

    return (2 * _f(dt) * jax.vmap(one)(zi)).reshape(fa.shape)


def fit_resonator_psd(f, psd, band) -> TremorDrive:
    """Drive parameters from a measured PSD: least-squares fit of the resonator's spectral shape.

    For G of the module docstring, ω²/G(f) = c2 ω⁴ + c1 ω² + c0 exactly, with c2 = 1/(2σ²),
    c1 = c2 (4γ² - 2ω0²), c0 = c2 ω0⁴; the fit is linear in (c2, c1, c0), weighted for
    relative errors (a PSD estimate's scatter is proportional to its value), over
    ``band``.  Unlike reading off the maximum and its half-power points, it does not
    inherit the upward bias of the largest of many noisy bins.

    Args:
        f: frequencies [Hz] (F,); psd: one-sided PSD [(N·m)²/Hz or (unit)²/Hz] (F,).
        band: (low, high) [Hz] to fit over (e.g. the peak ± 3 half-widths).

    Returns:
        :class:`TremorDrive` (f0 [Hz], half_width [Hz], rms [unit] of the fitted shape,
        its integral over all frequencies); NaN fields if the shape is not a resonance.
    """
    f, psd = np.asarray(f, float), np.asarray(psd, float)
    sel = (f >= band[0]) & (f <= band[1]) & (psd > 0)
    if sel.sum() < 4:
        raise ValueError(f"fit_resonator_psd: fewer than 4 positive PSD bins in band {band} Hz")
    w2 = (2 * np.pi * f[sel]) ** 2
    y = w2 / psd[sel]
    V = np.stack([w2**2, w2, np.ones_like(w2)], 1) / y[:, None]
    c2, c1, c0 = np.linalg.lstsq(V, np.ones_like(y), rcond=None)[0]
    nan = TremorDrive(float("nan"), float("nan"), float("nan"))
    if not (c2 > 0 and c0 > 0):
        return nan
    w0sq = np.sqrt(c0 / c2)
    g2 = (c1 / c2 + 2 * w0sq) / 4
    if not g2 > 0:
        return nan
    g = np.sqrt(g2)
    sig2 = 1 / (2 * c2)
    return TremorDrive(f0=float(np.sqrt(w0sq) / (2 * np.pi)), half_width=float(g / (2 * np.pi)),
                       rms=float(np.sqrt(sig2 / (4 * g))))


def drive_autocovariance(drive: TremorDrive, dt, n: int):
    """R(k) = E[M_e(t) M_e(t + k dt)] for k = 0..n-1 [(N·m)²], shape (n,) (``n`` static)."""
    Ad, _ = discretize(drive, dt)
    P = stationary_covariance(drive)
    _, _, C = drive_matrices(drive)

    def step(S, _):  # S = Ad^k P
        return Ad @ S, (C @ S @ C.T)[0, 0]

    return jax.lax.scan(step, P, None, length=int(n))[1]


def sample_drive(key, drive: TremorDrive, n: int, dt):
    """One stationary realisation of M_e at t_k = k dt, k = 0..n-1 [N·m], shape (n,).

    Args:
        key: ``jax.random`` key (vmap over keys for a batch).
        drive: :class:`TremorDrive` (scalar leaves; may be traced).
        n: number of samples (static int >= 1).
        dt: sample step [s] (> 0; may be traced).

    Returns:
        (n,) samples; z0 ~ N(0, P∞), then the exact recursion of :func:`discretize`.
    """
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an int >= 1, got {n!r}")
    if _concrete(dt) and not (float(dt) > 0):
        raise ValueError(f"dt must be > 0 s, got {dt!r}")
    Ad, Qd = discretize(drive, dt)
    P = stationary_covariance(drive)
    L = _chol2(Qd)
    k0, k1 = jax.random.split(key)
    z0 = jnp.sqrt(jnp.diag(P)) * jax.random.normal(k0, (2,), P.dtype)
    eps = jax.random.normal(k1, (int(n) - 1, 2), P.dtype)

    def step(z, e):
        z1 = Ad @ z + L @ e
        return z1, z1[1]

    _, ys = jax.lax.scan(step, z0, eps)
    return jnp.concatenate([z0[1:], ys])


def drive_signal(key, drive: TremorDrive, *, duration: float, dt_s: float = 1e-3, base: Signal | None = None) -> Signal:
    """A realisation as an external-moment :class:`~wristjax.inputs.Signal` (dim 1) for ``make_inputs``.

    Args:
        key: ``jax.random`` key (jit/vmap-able over keys: a batch of keys gives a batched Signal).
        drive: :class:`TremorDrive`.
        duration: span covered [s] (static); samples every ``dt_s`` from t = 0 (linear
            interpolation between them; the last value is held after).
        dt_s: sample step [s] (static).
        base: optional Signal of dim 1 without samples (e.g. a sinusoidal M_e) to add the
            realisation to; its offset and sinusoids are kept.

    Returns:
        Signal: ``base`` (or 0) + the sampled realisation.
    """
    if not (isinstance(duration, (int, float)) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    if not (isinstance(dt_s, (int, float)) and dt_s > 0):
        raise ValueError(f"dt_s must be a positive number of seconds, got {dt_s!r}")
    n = int(np.ceil(duration / dt_s - 1e-9)) + 1
    v = sample_drive(key, drive, n, dt_s)[:, None]
    if base is None:
        z = jnp.zeros((0, 1), v.dtype)
        return Signal(jnp.zeros((1,), v.dtype), z, z, z, v, jnp.zeros((), v.dtype), jnp.asarray(dt_s, v.dtype),
                      hold=False, extend=True)
    if not isinstance(base, Signal) or base.dim != 1 or base.samples.shape[0] != 0:
        raise ValueError("base must be a Signal of dimension 1 without samples (a constant or sinusoids)")
    return dataclasses.replace(base, samples=v.astype(base.offset.dtype), t0=jnp.zeros((), base.offset.dtype),
                               dt_s=jnp.asarray(dt_s, base.offset.dtype), hold=False, extend=True)


def drive_subkey(key):
    """The key :func:`wristjax.data.protocols.synthetic_recording` draws its drive with (its noise keeps ``key``)."""
    return jax.random.fold_in(key, 7919)
