"""Signal metrics shared by the tremor study, the recordings and the fit (pure functions).

* :func:`harmonic_fit` - amplitude, phase and mean of the component at a known frequency
  (least squares over whole periods after the transient);
* :func:`rms`, :func:`wrap_phase`;
* :func:`dominant_frequency` - Hann-windowed FFT peak with parabolic interpolation;
* :func:`detrend` (least-squares polynomial, O(N) memory) and :func:`bandpass`
  (zero-phase FFT band-pass with raised-cosine edges).

Each works on NumPy or JAX arrays, jit-able and differentiable where stated.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

__all__ = ["harmonic_fit", "rms", "wrap_phase", "dominant_frequency", "detrend", "bandpass"]


def wrap_phase(p):
    """Phase [rad] wrapped to (-π, π]."""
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


def dominant_frequency(x, t=None, *, sampling_rate=None, t_start=0.0, f_min=1.0, f_max=30.0, pad: int = 4):
    """Frequency of the largest spectral peak of x in [f_min, f_max] [Hz].

    Hann window over [t_start, t_end], its weighted mean removed, FFT zero-padded to ``pad`` ×
    the next power of two (static), peak bin refined by parabolic interpolation of the log
    magnitude (error well below the bin width 1/(T pad) for an isolated tone).  Differentiable
    in x where the peak bin does not change; jit-able (NumPy input is fine too).

    Args:
        x: uniformly sampled values (T,); t: sample times (T,) [s], or ``sampling_rate`` [Hz]
            (then t = k / sampling_rate); t_start [s]; f_min, f_max: search band [Hz];
        pad: zero-padding factor (static int).

    Returns:
        dominant frequency [Hz] (scalar).

    Raises:
        ValueError: neither or both of ``t`` and ``sampling_rate``; with a concrete
            ``sampling_rate``, a band holding fewer than three FFT bins.
    """
    x = jnp.asarray(x)
    T = x.shape[0]
    n_fft = int(pad) * (1 << int(math.ceil(math.log2(max(T, 2)))))
    if (t is None) == (sampling_rate is None):
        raise ValueError("dominant_frequency: give exactly one of t (sample times) and sampling_rate")
    if t is None:
        if isinstance(sampling_rate, (int, float)):
            if not sampling_rate > 0:
                raise ValueError(f"sampling_rate must be > 0 Hz, got {sampling_rate!r}")
            k = np.arange(n_fft // 2 + 1) * sampling_rate / n_fft
            if np.count_nonzero((k >= f_min) & (k <= f_max)) < 3:
                raise ValueError(f"no frequencies in [{f_min}, {f_max}] Hz at this sampling rate and length")
        t = jnp.arange(T, dtype=x.dtype) / sampling_rate
    t = jnp.asarray(t, x.dtype)
    dt = t[1] - t[0]
    span = jnp.maximum(t[-1] - t_start, dt)
    inside = t >= t_start
    u = jnp.clip((t - t_start) / span, 0.0, 1.0)
    w = jnp.where(inside, 0.5 - 0.5 * jnp.cos(2 * jnp.pi * u), 0.0)
    m = jnp.sum(w * x) / jnp.sum(w)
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


def _xp(x):
    return np if isinstance(x, np.ndarray) else jnp


def detrend(x, order: int = 1):
    """Remove a least-squares polynomial trend of degree ``order`` (0 = mean, 1 = line).

    Args:
        x: samples, shape (N,) (NumPy or JAX array; uniform sampling assumed).  Memory O(N·order).
        order: polynomial degree >= 0.

    Returns:
        x minus its fitted trend, same shape and array type.
    """
    if not isinstance(order, int) or order < 0:
        raise ValueError(f"order must be an int >= 0, got {order!r}")
    xp = _xp(x)
    n = x.shape[-1]
    s = np.linspace(-1.0, 1.0, n)
    V = np.stack([s**k for k in range(order + 1)], 1)  # (N, order + 1): O(N) memory, no N x N projector
    return x - xp.asarray(V) @ (xp.asarray(np.linalg.pinv(V)) @ x)


def bandpass(x, sampling_rate: float, low: float | None = None, high: float | None = None, *,
             transition: float = 0.5):
    """Zero-phase band-pass by FFT with raised-cosine band edges (no scipy needed).

    The gain is 1 in [low, high] Hz, 0 below ``low - transition`` and above
    ``high + transition``, with cosine ramps between; ``low=None`` keeps DC (a
    low-pass), ``high=None`` keeps up to Nyquist (a high-pass).  The series is
    linearly detrended before the FFT and its trend re-added only if ``low`` is None,
    so drift does not leak through the periodic extension.  Linear in ``x``: apply
    the same filter to simulated and recorded series and the fit stays unbiased.

    Args:
        x: samples (N,), NumPy or JAX array.
        sampling_rate: [Hz].
        low, high: band edges [Hz].
        transition: ramp width [Hz] (> 0).

    Returns:
        Filtered samples (N,), same array type.
    """
    if not (sampling_rate > 0):
        raise ValueError(f"sampling_rate must be > 0 Hz, got {sampling_rate!r}")
    if low is not None and high is not None and not (0 <= low < high):
        raise ValueError(f"band edges must satisfy 0 <= low < high, got low={low}, high={high}")
    if transition <= 0:
        raise ValueError(f"transition must be > 0 Hz, got {transition}")
    xp = _xp(x)
    n = x.shape[-1]
    trend = x - detrend(x, 1)
    y = x - trend
    f = np.fft.rfftfreq(n, 1.0 / sampling_rate)
    g = np.ones_like(f)

    def ramp(u):  # 0 -> 1 over u in [0, 1]
        u = np.clip(u, 0.0, 1.0)
        return 0.5 - 0.5 * np.cos(np.pi * u)

    if low is not None:
        g = g * ramp((f - (low - transition)) / transition)
    if high is not None:
        g = g * ramp(((high + transition) - f) / transition)
    out = xp.fft.irfft(xp.fft.rfft(y) * xp.asarray(g), n=n)
    if low is None:
        out = out + trend
    return out
