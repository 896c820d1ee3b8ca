"""Signal metrics shared by the tremor study, the recordings and the fit (pure functions).

* :func:`harmonic_fit` - amplitude, phase and mean of the component at a known frequency
  (least squares over whole periods after the transient);
* :func:`rms`, :func:`wrap_phase`;
* :func:`dominant_frequency` - Hann-windowed FFT peak with parabolic interpolation;
* :func:`detrend` (least-squares polynomial, O(N) memory) and :func:`bandpass`
  (zero-phase FFT band-pass with raised-cosine edges);
* :func:`frame_spectra` (PSD of Hann frames), :func:`welch_psd` (their mean) and
  :func:`half_power_band` (peak and -3 dB crossings of a PSD).

Each works on NumPy or JAX arrays, jit-able and differentiable where stated.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["check_band", "harmonic_fit", "rms", "wrap_phase", "dominant_frequency", "detrend", "bandpass", "frame_spectra",
           "welch_psd", "half_power_band", "spectral_peak"]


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


def _segment_length(segment, sampling_rate, t, T: int) -> int:
    """Samples per Welch segment (static): ``segment`` [s] at the concrete sampling rate, at most T."""
    if not (isinstance(segment, (int, float)) and segment > 0):
        raise ValueError(f"segment must be a length > 0 s, got {segment!r}")
    if sampling_rate is None:
        try:
            sampling_rate = 1.0 / float(t[1] - t[0])
        except jax.errors.ConcretizationTypeError:
            raise ValueError("dominant_frequency: segment= needs a concrete sampling_rate (or concrete t) "
                             "under jit") from None
    return min(T, max(int(round(segment * float(sampling_rate))), 4))


def dominant_frequency(x, t=None, *, sampling_rate=None, t_start=0.0, f_min=1.0, f_max=30.0, pad: int = 4,
                       segment: float | None = None):
    """Frequency of the largest spectral peak of x in [f_min, f_max] [Hz].

    Hann window over [t_start, t_end], its weighted mean removed, FFT zero-padded to ``pad`` ×
    the next power of two (static), peak bin refined by parabolic interpolation of the log
    magnitude (error well below the bin width 1/(T pad) for an isolated tone).  Differentiable
    in x where the peak bin does not change; jit-able (NumPy input is fine too).

    With ``segment`` [s] the power spectra of Hann segments of that length (50 % overlap, Welch;
    those starting at or after ``t_start``) are averaged before the peak is refined: the
    consistent estimate for a random narrow-band signal, where the largest bin of one long
    periodogram falls anywhere in the band.  A segment as long as the series is the plain form.

    Args:
        x: uniformly sampled values (T,); t: sample times (T,) [s], or ``sampling_rate`` [Hz]
            (then t = k / sampling_rate); t_start [s]; f_min, f_max: search band [Hz];
        pad: zero-padding factor (static int).
        segment: Welch segment length [s] (static; None = one segment over the whole window).

    Returns:
        dominant frequency [Hz] (scalar); NaN when no segment starts at or after ``t_start``.

    Raises:
        ValueError: neither or both of ``t`` and ``sampling_rate``; with a concrete
            ``sampling_rate``, a band holding fewer than three FFT bins; a ``segment`` that is
            not > 0 s or whose length in samples is not static.
    """
    x = jnp.asarray(x)
    T = x.shape[0]
    if (t is None) == (sampling_rate is None):
        raise ValueError("dominant_frequency: give exactly one of t (sample times) and sampling_rate")
    L = T if segment is None else _segment_length(segment, sampling_rate, t, T)
    n_fft = int(pad) * (1 << int(math.ceil(math.log2(max(L, 2)))))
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
    if segment is None:  # one frame: the Hann window over [t_start, t_end] (t_start may be traced)
        span = jnp.maximum(t[-1] - t_start, dt)
        u = jnp.clip((t - t_start) / span, 0.0, 1.0)
        w = jnp.where(t >= t_start, 0.5 - 0.5 * jnp.cos(2 * jnp.pi * u), 0.0)
        m = jnp.sum(w * x) / jnp.sum(w)
        mag = jnp.abs(jnp.fft.rfft(w * (x - m), n=n_fft)) + jnp.finfo(x.dtype).tiny
        valid = jnp.ones((1,), bool)
    else:  # Welch: the frames of frame_spectra (L samples every L // 2), those from t_start on
        t_frame, _, P = frame_spectra(x, 1.0, float(L), float(max(L // 2, 1)), n_fft=n_fft)
        valid = t[0] + jnp.asarray(t_frame, x.dtype) * dt >= t_start - 1e-9 * dt
        power = jnp.sum(jnp.where(valid[:, None], P, 0.0), axis=0) / jnp.sum(valid)
        mag = jnp.sqrt(power) + jnp.finfo(x.dtype).tiny  # root of the mean power of the frames
    freqs = jnp.arange(mag.shape[0], dtype=x.dtype) / (n_fft * dt)
    f_peak = spectral_peak(freqs, mag, f_min, f_max)
    return jnp.where(jnp.any(valid), f_peak, jnp.nan)


def spectral_peak(f, spectrum, f_min, f_max):
    """Frequency of the largest value of a spectrum in [f_min, f_max], refined by a parabola through the
    logarithms of the peak bin and its neighbours (the refinement of :func:`dominant_frequency`).

    Args:
        f: uniform frequency grid [Hz] (F,); spectrum: magnitude or power on it (F,), > 0;
        f_min, f_max: search band [Hz].  (A parabola's vertex does not move when the logarithm is
            scaled, so a power spectrum and its magnitude give the same peak.)

    Returns:
        peak frequency [Hz] (scalar; jit-able, NumPy input is fine).
    """
    f = jnp.asarray(f)
    mag = jnp.asarray(spectrum)
    band = (f >= f_min) & (f <= f_max)
    k = jnp.argmax(jnp.where(band, mag, -jnp.inf))
    k = jnp.clip(k, 1, mag.shape[0] - 2)
    la, lb, lc = jnp.log(mag[k - 1]), jnp.log(mag[k]), jnp.log(mag[k + 1])
    den = la - 2 * lb + lc
    delta = jnp.where(jnp.abs(den) > 0, 0.5 * (la - lc) / jnp.where(den == 0, 1.0, den), 0.0)
    return f[k] + jnp.clip(delta, -0.5, 0.5) * (f[1] - f[0])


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


def frame_spectra(x, fs: float, window: float, hop: float, *, n_fft: int | None = None):
    """One-sided PSD of Hann-windowed frames (the periodograms of Welch's method).

    The one framing of the library: :func:`welch_psd`, the episode detector and the Welch
    form of :func:`dominant_frequency` all take their frames from here.

    Args:
        x: samples (..., N) (NumPy or JAX array; unit U).
        fs: sampling rate [Hz].
        window: frame length [s] (static; rounded to whole samples W).
        hop: frame step [s] (static; rounded to whole samples H).
        n_fft: FFT length ≥ W (static; zero-padding interpolates the spectrum, it does not
            sharpen it); None = W.

    Returns:
        (t_frame, f, P): frame start offsets [s] (F,) from the first sample, bin
        frequencies [Hz] (n_fft//2 + 1,), PSD [U²/Hz] (..., F, n_fft//2 + 1), mean removed
        per frame, normalised so that Σ P df is the frame's (windowed) variance.
    """
    xp = _xp(x)
    n = x.shape[-1]
    W, H = int(round(window * fs)), int(round(hop * fs))
    if W < 4 or H < 1 or W > n:
        raise ValueError(f"window = {window} s and hop = {hop} s need 4 <= window*fs <= N = {n} samples and "
                         f"hop*fs >= 1")
    N = W if n_fft is None else int(n_fft)
    if N < W:
        raise ValueError(f"n_fft = {n_fft} must be >= the frame length {W} samples")
    nf = 1 + (n - W) // H
    idx = np.arange(nf)[:, None] * H + np.arange(W)[None, :]
    fr = x[..., idx]
    fr = fr - fr.mean(axis=-1, keepdims=True)
    w = np.hanning(W + 2)[1:-1]  # strictly positive Hann
    X = xp.fft.rfft(fr * xp.asarray(w, dtype=fr.dtype), n=N, axis=-1)
    scale = np.full(N // 2 + 1, 2.0 / (fs * np.sum(w**2)))
    scale[0] /= 2
    if N % 2 == 0:
        scale[-1] /= 2
    P = (X.real**2 + X.imag**2) * xp.asarray(scale, dtype=fr.dtype)
    return np.arange(nf) * H / fs, np.fft.rfftfreq(N, 1.0 / fs), P


def welch_psd(x, fs: float, segment: float, overlap: float = 0.5):
    """Welch PSD estimate: the mean of Hann-windowed periodograms (:func:`frame_spectra`).

    Args:
        x: samples (N,), or (B, N) to average over B realisations too (unit U).
        fs: sampling rate [Hz].
        segment: segment length [s] (shortened to the series when longer).
        overlap: fraction of a segment shared by neighbours, in [0, 1).

    Returns:
        (f, psd): frequencies [Hz] and the one-sided PSD [U²/Hz], ∫ psd df ≈ variance.
    """
    if not (0.0 <= overlap < 1.0):
        raise ValueError(f"overlap must lie in [0, 1), got {overlap!r}")
    n = x.shape[-1]
    seg = min(float(segment), n / fs)
    hop = max(seg * (1.0 - overlap), 1.0 / fs)
    _, f, P = frame_spectra(x, fs, seg, hop)
    return f, P.reshape((-1, P.shape[-1])).mean(axis=0)


def check_band(band, fs: float | None = None, name: str = "band") -> tuple:
    """A frequency band (low, high) [Hz] as two floats, checked: 0 < low < high (<= fs/2 when fs is given).

    Raises:
        ValueError: naming ``name``, for anything else.
    """
    try:
        lo, hi = (float(v) for v in band)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (low, high) in Hz, got {band!r}") from None
    top = math.inf if fs is None else float(fs) / 2
    if not (0 < lo < hi <= top and math.isfinite(hi)):
        lim = "" if fs is None else f" <= fs/2 = {top:g}"
        raise ValueError(f"{name} must satisfy 0 < low < high{lim} [Hz], got {band!r}")
    return lo, hi


def half_power_band(f, psd, f_min: float, f_max: float):
    """Largest PSD peak in [f_min, f_max] and its half-power (-3 dB) crossings.

    Args:
        f: frequencies [Hz] (F,), increasing; psd: PSD values (F,).
        f_min, f_max: search band for the peak [Hz].

    Returns:
        (f_max_bin, f_lo, f_hi) [Hz]: the peak bin and the crossings of half the peak
        value on either side (linear interpolation); a crossing not reached inside the
        whole spectrum is NaN.  Bandwidth = f_hi - f_lo (full width at half power).
    """
    f, psd = np.asarray(f, float), np.asarray(psd, float)
    sel = np.where((f >= f_min) & (f <= f_max))[0]
    if sel.size == 0:
        raise ValueError(f"no frequency bins in [{f_min}, {f_max}] Hz")
    k = int(sel[np.argmax(psd[sel])])
    half = 0.5 * psd[k]

    def cross(step):
        j = k
        while 0 <= j + step < f.size and psd[j + step] > half:
            j += step
        if not (0 <= j + step < f.size):
            return float("nan")
        a, b = psd[j], psd[j + step]
        return float(f[j] + (f[j + step] - f[j]) * (a - half) / (a - b))

    return float(f[k]), cross(-1), cross(+1)
