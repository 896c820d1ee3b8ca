"""Tremor episodes in an angular-rate trace: detection, per-episode spectra, frequency distribution.

Detector (windowed band-power ratio)
------------------------------------
The rate is cut into Hann-windowed frames of ``window`` seconds (default 2 s, a
0.5 Hz bin) every ``hop`` seconds (default 0.5 s).  For each frame the one-sided
PSD (:func:`frame_spectra`) gives the power in the tremor band ``band`` (default
3-8 Hz) and in the reference band ``ref_band`` (default 0.5-20 Hz).  A frame is
*tremor* when

* ratio = P(band) / P(ref_band) >= ``ratio_threshold`` (default 0.5: most of the
  movement power lies in the tremor band; voluntary movement puts its power below
  2 Hz), and
* the tremor-band rms √P(band) >= ``min_rms`` (default 0.005 rad/s ≈ 0.3 deg/s:
  ten times a MEMS gyroscope's noise in a 5 Hz band, below mild rest tremor,
  ≈ 0.5-3 deg/s), so sensor noise alone is never tremor.

Tremor frames that overlap or touch are joined into intervals (a frame covers its
whole window), intervals closer than ``merge_gap`` (default 1 s) are merged, and
intervals shorter than ``min_duration`` (default 3 s, i.e. at least three
consecutive tremor frames) are dropped.  The thresholds are stated choices, not fitted
to any recording.

Per episode (:class:`Episode`): the peak frequency (refined spectral peak of the
episode's Welch spectrum, :func:`wristjax.signal.dominant_frequency` with
``segment=psd_segment``, searched in ``band``), the half-power band (f_lo, f_hi) and
bandwidth f_hi - f_lo of the episode's Welch PSD
(``psd_segment`` = 8 s Hann segments, 50 % overlap; the Hann kernel's own -3 dB width,
1.44 / segment = 0.18 Hz, is reported as ``resolution_hz``: a bandwidth near it is
resolution-limited), and the rms of the band-passed rate
(:func:`wristjax.signal.bandpass` to ``band``) over the episode [rad/s].

The patient's tremor-frequency distribution (:func:`frequency_distribution`) pools
the refined peak frequency of every tremor frame inside an episode.

Numerics here (:func:`frame_spectra`, :func:`welch_psd`) take NumPy or JAX arrays and
return the same kind (jit-able with static window sizes); the episode bookkeeping is
NumPy.  The figure lives in :mod:`wristjax.plotting`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..signal import bandpass, dominant_frequency, frame_spectra, half_power_band, welch_psd
from ..tremor.stochastic import TremorDrive, fit_resonator_psd

__all__ = [
    "Episode",
    "TremorEpisodes",
    "detect_episodes",
    "frequency_distribution",
]

DEFAULTS = dict(window=2.0, hop=0.5, band=(3.0, 8.0), ref_band=(0.5, 20.0), ratio_threshold=0.5, min_rms=0.005,
                merge_gap=1.0, min_duration=3.0, psd_segment=8.0)


# --------------------------------------------------------------------------------------
# episodes
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Episode:
    """One tremor episode (SI units).

    Attributes:
        t_start_s, t_end_s: [s] on the trace's time axis.
        peak_frequency_hz: refined spectral peak in the tremor band [Hz].
        f_lo_hz, f_hi_hz: half-power crossings of the episode's Welch PSD [Hz].
        bandwidth_hz: f_hi - f_lo [Hz] (full width at half power; the drive's
            ``half_width`` of :mod:`wristjax.tremor.stochastic` is half of it).
        resolution_hz: -3 dB width of the Welch segment's Hann kernel [Hz].
        rms_rad_s: rms of the tremor-band-passed rate over the episode [rad/s].
        mean_ratio: mean band-power ratio of the episode's frames.
        median_frame_peak_hz: median of the episode's frame peaks [Hz] (each frame
            counts once; ``peak_frequency_hz`` weights frames by their power).
        fit_f0_hz, fit_half_width_hz: resonator-shape fit of the episode's Welch PSD
            (:func:`wristjax.tremor.stochastic.fit_resonator_psd`) over [f_lo - bandwidth,
            f_hi + bandwidth]: the f0 and half-width of the narrow-band process of
            :mod:`wristjax.tremor.stochastic` closest to the rate's spectral peak (NaN if the peak is
            not resonance-shaped).  Of the *rate*: the drive moment's own spectrum
            differs by the wrist's frequency response.
    """

    t_start_s: float
    t_end_s: float
    peak_frequency_hz: float
    f_lo_hz: float
    f_hi_hz: float
    bandwidth_hz: float
    resolution_hz: float
    rms_rad_s: float
    mean_ratio: float
    median_frame_peak_hz: float
    fit_f0_hz: float
    fit_half_width_hz: float

    @property
    def duration_s(self) -> float:
        return self.t_end_s - self.t_start_s


@dataclass(frozen=True)
class TremorEpisodes:
    """Result of :func:`detect_episodes`.

    Attributes:
        episodes: tuple of :class:`Episode`, in time order.
        frames: per frame (F,): ``t`` (frame centre [s]), ``ratio``, ``rms`` [rad/s]
            (√ of the tremor-band power), ``tremor`` (bool), ``peak_hz`` (refined peak of
            tremor frames inside episodes, NaN elsewhere).
        spectrogram: ``t`` [s] (F,), ``f`` [Hz], ``psd`` [(rad/s)²/Hz] (F, bins).
        distribution: :func:`frequency_distribution` of the frame peaks.
        settings: the detector's parameters (window, hop, bands, thresholds ...).
    """

    episodes: tuple
    frames: dict
    spectrogram: dict
    distribution: dict
    settings: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready summary (episodes, distribution, settings)."""
        eps = [dict(asdict(e), duration_s=e.duration_s) for e in self.episodes]
        return {"episodes": eps, "distribution": self.distribution,
                "settings": {k: list(v) if isinstance(v, tuple) else v for k, v in self.settings.items()}}


def _intervals(starts, ends, gap):
    out = []
    for a, b in zip(starts, ends, strict=True):
        if out and a <= out[-1][1] + gap + 1e-9:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return out


def detect_episodes(t, rate, **settings) -> TremorEpisodes:
    """Tremor episodes of an angular-rate trace (the detector of the module docstring).

    Args:
        t: sample times [s], (N,), uniform.
        rate: angular rate [rad/s], (N,) (e.g. :attr:`wristjax.data.imu.ImuRecording.rate`).
        **settings: any of ``window`` [s], ``hop`` [s], ``band`` (low, high) [Hz],
            ``ref_band`` (low, high) [Hz], ``ratio_threshold`` [1], ``min_rms`` [rad/s],
            ``merge_gap`` [s], ``min_duration`` [s], ``psd_segment`` [s] (defaults: ``DEFAULTS``).

    Returns:
        :class:`TremorEpisodes`.
    """
    unknown = sorted(set(settings) - set(DEFAULTS))
    if unknown:
        raise ValueError(f"unknown detector setting(s) {unknown}; known: {list(DEFAULTS)}")
    s = dict(DEFAULTS, **settings)
    t = np.asarray(t, float)
    x = np.asarray(rate, float)
    if t.ndim != 1 or x.shape != t.shape or t.size < 4:
        raise ValueError(f"t and rate must be 1-D of the same length >= 4, got {t.shape} and {x.shape}")
    fs = 1.0 / float(np.median(np.diff(t)))
    (lo, hi), (rlo, rhi) = s["band"], s["ref_band"]
    if not (0 < rlo <= lo < hi <= rhi < fs / 2):
        raise ValueError(f"bands must satisfy 0 < ref_band[0] <= band[0] < band[1] <= ref_band[1] < fs/2 = "
                         f"{fs / 2:g} Hz, got band={s['band']}, ref_band={s['ref_band']}")
    for k in ("ratio_threshold", "min_rms", "merge_gap", "min_duration"):
        if not (s[k] >= 0 and math.isfinite(s[k])):
            raise ValueError(f"{k} must be a finite number >= 0, got {s[k]!r}")
    t_off, f, P = frame_spectra(x, fs, s["window"], s["hop"])
    df = f[1] - f[0]
    pb = P[:, (f >= lo) & (f <= hi)].sum(1) * df
    pr = P[:, (f >= rlo) & (f <= rhi)].sum(1) * df
    ratio = pb / np.maximum(pr, 1e-300)
    frms = np.sqrt(pb)
    trem = (ratio >= s["ratio_threshold"]) & (frms >= s["min_rms"])
    W = int(round(s["window"] * fs))
    t_start = t[0] + t_off
    t_end = t_start + (W - 1) / fs
    spans = [iv for iv in _intervals(t_start[trem], t_end[trem], s["merge_gap"])
             if iv[1] - iv[0] >= s["min_duration"] - 1e-9]
    xb = bandpass(x, fs, lo, hi)
    peaks = np.full(t_off.shape, np.nan)
    episodes = []
    seg = s["psd_segment"]
    for a, b in spans:
        sel = (t >= a - 1e-9) & (t <= b + 1e-9)
        xs = x[sel]
        fk, P_e = welch_psd(xs, fs, seg)
        _, f_lo, f_hi = half_power_band(fk, P_e, lo, hi)
        seg_e = min(seg, xs.size / fs)
        bw = f_hi - f_lo if np.isfinite(f_hi - f_lo) else 1.0
        try:
            fit = fit_resonator_psd(fk, P_e, (max(f_lo - bw, rlo) if np.isfinite(f_lo) else lo,
                                              min(f_hi + bw, rhi) if np.isfinite(f_hi) else hi))
        except ValueError:  # too few bins in a short episode
            fit = TremorDrive(float("nan"), float("nan"), float("nan"))
        inside = trem & (t_start >= a - 1e-9) & (t_end <= b + 1e-9)
        for i in np.where(inside)[0]:
            i0 = int(round(t_off[i] * fs))
            peaks[i] = float(dominant_frequency(x[i0: i0 + W], sampling_rate=fs, f_min=lo, f_max=hi, pad=8))
        episodes.append(Episode(
            t_start_s=float(a), t_end_s=float(b),
            peak_frequency_hz=float(dominant_frequency(xs, sampling_rate=fs, f_min=lo, f_max=hi, pad=8,
                                                         segment=seg)),
            f_lo_hz=f_lo, f_hi_hz=f_hi, bandwidth_hz=f_hi - f_lo, resolution_hz=1.44 / seg_e,
            rms_rad_s=float(np.sqrt(np.mean(xb[sel] ** 2))), mean_ratio=float(ratio[inside].mean()),
            median_frame_peak_hz=float(np.median(peaks[inside])),
            fit_f0_hz=fit.f0, fit_half_width_hz=fit.half_width))
    frames = dict(t=t_start + 0.5 * (W - 1) / fs, ratio=ratio, rms=frms, tremor=trem, peak_hz=peaks)
    return TremorEpisodes(episodes=tuple(episodes), frames=frames,
                          spectrogram=dict(t=frames["t"], f=f, psd=P),
                          distribution=frequency_distribution(peaks, band=(lo, hi)), settings=s)


def frequency_distribution(peaks, *, band=(3.0, 8.0), bin_width: float = 0.25) -> dict:
    """Summary of a set of tremor peak frequencies (NaNs ignored).

    Args:
        peaks: peak frequencies [Hz], any shape (e.g. one per tremor frame of 2 s).
        band: histogram range [Hz].
        bin_width: histogram bin [Hz].

    Returns:
        dict: ``n`` (frames), ``mean_hz``, ``std_hz``, ``median_hz``, ``p10_hz``,
        ``p25_hz``, ``p75_hz``, ``p90_hz``, ``n_at_band_edge`` (peaks within one
        ``bin_width`` of a band edge: often the skirt of movement outside the band, not a
        tremor peak) and ``histogram`` (``edges_hz``, ``counts``); statistics are NaN
        when there are no peaks.
    """
    v = np.asarray(peaks, float).reshape(-1)
    v = v[np.isfinite(v)]
    edges = np.arange(band[0], band[1] + 0.5 * bin_width, bin_width)
    counts = np.histogram(v, edges)[0] if v.size else np.zeros(edges.size - 1, int)
    q = (lambda p: float(np.percentile(v, p))) if v.size else (lambda p: float("nan"))
    return dict(n=int(v.size), mean_hz=float(v.mean()) if v.size else float("nan"),
                std_hz=float(v.std(ddof=1)) if v.size > 1 else float("nan"), median_hz=q(50), p10_hz=q(10),
                p25_hz=q(25), p75_hz=q(75), p90_hz=q(90),
                n_at_band_edge=int(np.sum((v < band[0] + bin_width) | (v > band[1] - bin_width))),
                histogram=dict(edges_hz=edges.tolist(), counts=[int(c) for c in counts]))
