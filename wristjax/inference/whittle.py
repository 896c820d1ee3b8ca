"""Frequency-domain (Whittle) likelihood of an angular-rate trace under a stochastic tremor drive.

The drive's sample path is unknown; only its statistics (:class:`~wristjax.tremor.stochastic.TremorDrive`:
peak f0 [Hz], half-width [Hz], rms [N·m]) are parameters.  At each *condition* (a constant FES
co-activation (e_af, e_ae), e.g. FES off, or FES on at a point of C0) the wrist is linearised about its
solved equilibrium (:func:`wristjax.linear.linearise`, the delayed reflex exact) and the model's
**one-sided** angular-rate PSD is

    S_ω(f) = |H_ω(j2πf)|² G(f) + 2 σ_g² / fs        [(rad/s)²/Hz],

with H_ω the frequency response M_e -> ω (:func:`wristjax.linear.frequency_response`), G the drive's
one-sided PSD (:func:`wristjax.tremor.stochastic.drive_psd`, continuous process) and σ_g the gyroscope's
white noise [rad/s per sample] at the sampling rate fs (its one-sided PSD is 2σ_g²/fs).  ∫₀^{fs/2} S df
is the rate's variance.  Aliasing of the rate above fs/2 is neglected (the rate's PSD falls as f⁻⁴ there).

**Debiased Whittle** (Sykulski et al., Biometrika 106 (2019) 251).  A segment of N samples has the
periodogram I_k = (2 / (fs N)) |Σ_n (x_n - x̄) e^{-2πikn/N}|² at f_k = k fs / N.  Its expectation is not
S(f_k) but S blurred by the Fejér kernel; for a resonance of half-width w seen with bins df = fs/N the
leakage into the peak's flanks is ≈ df / (π w) of the true value (13 % for w = 0.3 Hz, N = 8 s), which
biases the half-width.  So the likelihood uses the exact expectation

    Ī_k = (2/fs) [2 Re Σ_{τ=0}^{N-1} (1 - τ/N) c(τ) e^{-2πikτ/N} - c(0)] + 2σ_g²/fs,

with c(τ) = ∫₀^{fs/2} |H_ω|² G cos(2πfτ/fs) df (trapezoid on ``n_grid`` + 1 points of [0, fs/2], one
inverse FFT; lags beyond ``n_grid`` are dropped: the drive's correlation time 1/(2πw) is well below
``n_grid``/fs).  The negative log-likelihood, summed over the segments' bins in ``band`` (default
1-15 Hz: below 1 Hz the gyroscope's bias drift and the segment-mean removal are not modelled, above
15 Hz there is only noise; at f = 0 only the bias, which Whittle therefore cannot identify), is

    ℓ = Σ_segments Σ_k [log Ī_k + I_k / Ī_k].

**Optimiser.**  ℓ is not a least-squares loss, but with the *deviance residuals*
r_k = sign(u_k - 1) √(2 (u_k - log u_k - 1)), u_k = I_k / Ī_k, it is Σ r_k² / 2 + const exactly, and
Jᵀr (J = ∂r/∂z) is its exact gradient; the Gauss-Newton matrix JᵀJ is the Fisher information
Σ ∂log Ī ∂log Īᵀ reweighted per bin.  So the existing Levenberg-Marquardt (:mod:`.lm`: QR steps, step
bound, best point kept) minimises ℓ with Fisher-scoring steps.  The residuals' Jacobian is
slope · ∂log Ī/∂x · dx/dz (:func:`deviance_slope`), ∂log Ī/∂x by forward mode in one compiled call that
also serves the errors and the spectra (the model is traced and compiled once per problem structure).

**Errors.**  The periodogram ordinates are not independent (:func:`periodogram_covariance` gives their exact
covariance for a Gaussian series: each pair only weakly, ~1 % on 6 s segments, but summed over all pairs
along the rms / F0 directions the score's variance exceeds the Fisher information), so the default standard
errors are the sandwich F⁻¹ M F⁻¹ with M = Var(score) from that covariance (natural SI units); the
Laplace (exact Hessian), Fisher and an empirical block sandwich are alternatives
(:func:`wristjax.inference.whittle_result.covariances`; the coverage study chose).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ..linear import characteristic_roots, frequency_response, linearise, statistical_reflex
from ..tremor.stochastic import TremorDrive, drive_psd

__all__ = ["WHITTLE_BAND", "EQ_OPTIONS", "REFLEX_GRID", "WhittleSegment", "periodogram", "rate_response",
           "condition_stability", "stability_check", "STABILITY_TOL",
           "model_rate_psd", "autocovariance_from_psd", "expected_periodogram", "expected_welch", "deviance_residuals",
           "deviance_slope", "whittle_nll", "periodogram_covariance", "score_blocks"]

#: default frequency band of the likelihood [Hz]
WHITTLE_BAND = (1.0, 15.0)
#: equilibrium options of every linearisation of the Whittle fit (:func:`wristjax.solve_equilibrium`).
#: 8 Newton polish steps, not its default 3: measured (full model, FES off, seed 0 of
#: benchmarks/whittle_coverage.py), with k_p <= 0.047 N·m/rad and F0 x1.5 three steps leave a net moment of
#: 7e-11 to 4e-10 N·m (status still "converged", tol 1.5e-8), i.e. a rest-state rate residual of 2e-8 to
#: 1.3e-7 rad/s², above the 1e-8 that :func:`wristjax.linear.linearise` accepts as ``ok``: the likelihood
#: was NaN there, every LM step towards the optimum was rejected and the fit ran to its step limit.  Eight
#: steps reach 1e-15 N·m at every point tried (the polish is a ``fori_loop``: no extra compile).
EQ_OPTIONS = {"n_polish": 8}
#: (f_max [Hz], points) of the grid on which :func:`rate_response` integrates the reflex argument's variance
#: (f_k = k f_max / points, k = 1..points; the drive's PSD falls as f⁻² and the response with it)
REFLEX_GRID = (50.0, 2048)


@dataclass(frozen=True)
class WhittleSegment:
    """A stretch of a trace at one constant condition (SI units).

    Attributes:
        t_start, t_end: [s] on the trace's time axis (samples with t_start <= t < t_end).
        e_af, e_ae: FES excitations of the flexor / extensor channel in [0, 1] (0, 0: no FES).
        label: description (e.g. "FES off", "episode 3").
    """

    t_start: float
    t_end: float
    e_af: float = 0.0
    e_ae: float = 0.0
    label: str = ""

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


def periodogram(x, fs: float):
    """One-sided periodogram of a segment, mean removed: I_k = 2 |X_k|² / (fs N) at f_k = k fs / N.

    Args:
        x: samples (N,) [U]; fs: sampling rate [Hz].

    Returns:
        (f, I): frequencies (N//2 + 1,) [Hz] and I [U²/Hz] (interior bins; E[I_k] = 2σ²/fs for
        white noise of variance σ²).
    """
    x = np.asarray(x, float)
    X = np.fft.rfft(x - x.mean())
    return np.fft.rfftfreq(x.shape[0], 1.0 / fs), 2.0 * np.abs(X) ** 2 / (fs * x.shape[0])


def rate_response(params, drive: TremorDrive, e_af, e_ae, frequencies, *, variant: str = "full", u_h=None):
    """The linear response M_e -> ω under a stochastic drive: the one the Whittle likelihood uses.

    :func:`wristjax.linear.linearise` at each condition's equilibrium (:data:`EQ_OPTIONS`), then, for the
    "full" variant, the stretch reflex's threshold by statistical linearisation under this drive
    (:func:`wristjax.linear.statistical_reflex` on :data:`REFLEX_GRID`): the spindle of a muscle whose
    rest state lies near its threshold is taut for part of the tremor, and its gain is Φ(z*/σ_z) of the
    taut one (smooth in every parameter, where the kink-averaged gain jumps).

    Args:
        params, drive, e_af, e_ae, variant, u_h: as :func:`model_rate_psd`; frequencies (F,) [Hz].

    Returns:
        (H_omega ``B + (F,)`` complex [rad/(s·N·m)], LinearSystem, reflex weight Φ(z*/σ_z) ``B + (M,)``
        (1 where the variant has no reflex)).
    """
    lin = linearise(params, e_af, e_ae, variant=variant, u_h=u_h, eq_options=EQ_OPTIONS)
    if variant == "full":
        fmax, n = REFLEX_GRID
        fr = jnp.arange(1, n + 1) * (fmax / n)
        lin, info = statistical_reflex(lin, fr, drive_psd(drive, fr))
        weight = info["weight"]
    else:
        weight = jnp.ones(lin.theta.shape + (params.n_muscles,), lin.theta.dtype)
    return frequency_response(lin, frequencies)["omega"], lin, weight


#: abscissa [1/s] below which a condition counts as stable: an e-folding time of 100 s, longer than any
#: recording segment (a near-neutral slow mode, e.g. -7e-5 /s at some co-activations, must not flip the verdict)
STABILITY_TOL = 1e-2


def condition_stability(params, drive: TremorDrive, e_af, e_ae, *, variant: str = "full", u_h=None,
                        n_roots: int = 8):
    """Is the linear response the Whittle likelihood uses a stable one?  Rightmost root at each condition.

    The likelihood reads the periodogram as the drive filtered by :func:`rate_response`'s H_ω(f); that is
    the spectrum of a stationary process only when the linear system (with the statistically linearised
    reflex) is stable.  An unstable one (a positive real part of a root of det Δ(s) = 0,
    :func:`wristjax.linear.characteristic_roots`) has no stationary response: the nonlinear model then
    leaves its equilibrium and settles on whatever the reflex's clip and the spindle's slack mask allow
    (with the defaults at rest a 16 Hz limit cycle, ω rms ≈ 5e-3 rad/s: benchmarks/rest_limit_cycle.py),
    and |H_ω| on the imaginary axis describes no simulated response.

    Args:
        params, drive, e_af, e_ae, variant, u_h: as :func:`rate_response` (e_af, e_ae scalars or one shape
            ``B``); n_roots: roots tracked (static int).

    Returns:
        dict: ``abscissa`` ``B`` [1/s] (largest real part of a converged root; > 0 unstable),
        ``frequency_hz`` ``B`` (Im s / 2π of that root), ``checked`` ``B`` (the equilibrium is ok and at
        least one root converged), ``stable`` ``B`` (checked and abscissa < :data:`STABILITY_TOL`: a failed
        check is never reported stable), ``reflex_weight`` ``B + (M,)``.
    """
    _, lin, weight = rate_response(params, drive, e_af, e_ae, jnp.zeros((1,)), variant=variant, u_h=u_h)
    r = characteristic_roots(lin, n_roots=n_roots)
    roots = r["roots"]
    k = jnp.argmax(jnp.where(r["converged"], jnp.real(roots), -jnp.inf), axis=-1)
    top = jnp.take_along_axis(roots, k[..., None], axis=-1)[..., 0]
    checked = lin.ok & jnp.any(r["converged"], axis=-1)
    return dict(abscissa=r["abscissa"], frequency_hz=jnp.abs(jnp.imag(top)) / (2 * jnp.pi), checked=checked,
                stable=checked & (r["abscissa"] < STABILITY_TOL), reflex_weight=weight)


_stability = jax.jit(condition_stability, static_argnames=("variant", "n_roots"))


def stability_check(params, drive: TremorDrive, conditions, *, variant: str = "full", u_h=None) -> list:
    """:func:`condition_stability` at each co-activation of ``conditions`` (C, 2) [e_af, e_ae], as a list of
    ``{e_af, e_ae, abscissa_per_s, frequency_hz, checked, stable}``.

    One jitted call per condition, each of shape (1,): a fit's handful of conditions and the prescription's
    two points then share one compile per process and variant (≈ 28 s for the full model on the 2-core CPU),
    where a batched call would compile again for every number of conditions."""
    C = np.asarray(conditions, float).reshape(-1, 2)
    uh = None if u_h is None else jnp.asarray(u_h)
    out = []
    for c in C:
        r = {k: np.asarray(v)[0] for k, v in _stability(params, drive, jnp.asarray(c[:1]), jnp.asarray(c[1:]),
                                                         variant=variant, u_h=uh).items() if k != "reflex_weight"}
        out.append(dict(e_af=float(c[0]), e_ae=float(c[1]), abscissa_per_s=float(r["abscissa"]),
                        frequency_hz=float(r["frequency_hz"]), checked=bool(r["checked"]), stable=bool(r["stable"])))
    return out


def model_rate_psd(params, drive: TremorDrive, e_af, e_ae, frequencies, *, gyro_noise=0.0, fs=None,
                   variant: str = "full", u_h=None):
    """The model's one-sided angular-rate PSD at given co-activations (module docstring).

    Args:
        params: unbatched :class:`~wristjax.params.Params` (may be traced).
        drive: :class:`~wristjax.tremor.stochastic.TremorDrive` (scalar leaves).
        e_af, e_ae: FES excitations, scalars or arrays of one shape ``B``.
        frequencies: (F,) [Hz].
        gyro_noise: gyroscope white noise σ_g [rad/s per sample]; needs ``fs``.
        fs: sampling rate [Hz] of the noise term (None: no noise term).
        variant: linearisation variant (:data:`wristjax.linear.LINEAR_VARIANTS`, not "reduced").
        u_h: descending drive (scalar or (M,)).

    Returns:
        dict: ``psd`` ``B + (F,)`` [(rad/s)²/Hz] (with the noise term when ``fs`` is given),
        ``H_omega`` complex ``B + (F,)`` [rad/(s·N·m)] (:func:`rate_response`), ``drive_psd`` (F,)
        [(N·m)²/Hz], ``ok`` ``B`` (the equilibrium converged and the linearisation is at rest),
        ``reflex_weight`` ``B + (M,)`` (:func:`rate_response`).
    """
    f = jnp.asarray(frequencies)
    H, lin, weight = rate_response(params, drive, e_af, e_ae, f, variant=variant, u_h=u_h)
    G = drive_psd(drive, f)
    S = jnp.abs(H) ** 2 * G
    if fs is not None:
        S = S + 2.0 * jnp.asarray(gyro_noise) ** 2 / fs
    return dict(psd=S, H_omega=H, drive_psd=G, ok=lin.ok, reflex_weight=weight)


def autocovariance_from_psd(S_grid, fs: float, n_lags: int):
    """c(τ) = ∫₀^{fs/2} S(f) cos(2π f τ / fs) df for τ = 0..n_lags-1 (trapezoid; one inverse FFT).

    Args:
        S_grid: one-sided PSD on the uniform grid f_m = m fs / (2 M), m = 0..M (..., M + 1).
        fs: sampling rate [Hz]; n_lags: static int (lags beyond M are returned as 0).

    Returns:
        (..., n_lags) autocovariance at lags τ / fs [U²].
    """
    M = S_grid.shape[-1] - 1
    df = fs / (2 * M)
    c = df * M * jnp.fft.irfft(S_grid, n=2 * M, axis=-1)
    L = min(int(n_lags), M)
    c = c[..., :L]
    if n_lags > L:
        c = jnp.concatenate([c, jnp.zeros(c.shape[:-1] + (n_lags - L,), c.dtype)], axis=-1)
    return c


def expected_periodogram(c, n: int, bins, fs: float, noise_var=0.0):
    """E[I_k] of an N-sample segment (mean not removed) from its autocovariance (module docstring).

    Args:
        c: autocovariance c(τ), τ = 0..n-1 (n,) (of the rate without the white noise).
        n: segment length N (static); bins: integer bin indices k (K,) (static); fs [Hz].
        noise_var: white-noise variance σ_g² [U²] (adds 2σ_g²/fs).

    Returns:
        (K,) expected periodogram [U²/Hz].
    """
    tau = jnp.arange(n)
    a = (1.0 - tau / n) * c[:n]
    A = jnp.fft.fft(a)[np.asarray(bins)]
    return (2.0 / fs) * (2.0 * jnp.real(A) - a[0]) + 2.0 * noise_var / fs


def expected_welch(c, n_segment: int, fs: float, noise_var=0.0):
    """E of a Hann-windowed periodogram of ``n_segment`` samples (the Welch frames of
    :func:`wristjax.signal.frame_spectra`), from the autocovariance c (>= n_segment lags).

    Returns:
        (f, P): (n_segment//2 + 1,) [Hz] and the expected one-sided PSD estimate [U²/Hz]
        (the white noise adds 2σ²/fs exactly).
    """
    L = int(n_segment)
    w = np.hanning(L + 2)[1:-1]  # the strictly positive Hann of frame_spectra
    rw = np.correlate(w, w, mode="full")[L - 1:]  # Σ_t w_t w_{t+τ}, τ = 0..L-1
    a = jnp.asarray(rw) * c[:L]
    P = 2.0 * jnp.real(jnp.fft.rfft(a)) - a[0]
    scale = np.full(L // 2 + 1, 2.0 / (fs * np.sum(w**2)))
    scale[0] /= 2
    if L % 2 == 0:
        scale[-1] /= 2
    return np.fft.rfftfreq(L, 1.0 / fs), P * jnp.asarray(scale) + 2.0 * noise_var / fs


def deviance_residuals(I, E):
    """r = sign(u - 1) √(2 (u - log u - 1)), u = I / E: Σ r² / 2 = Σ [log E + I/E] - Σ [log I + 1].

    Smooth at u = 1 (series r ≈ (u - 1) √(1 - 2(u-1)/3 + (u-1)²/2)); NaN where E <= 0.
    """
    u = I / E
    e = u - 1.0
    small = jnp.abs(e) < 1e-3
    e_safe = jnp.where(small, 1.0, e)
    u_safe = jnp.where(small, 2.0, u)
    d = u_safe - jnp.log(u_safe) - 1.0
    big = jnp.sign(e_safe) * jnp.sqrt(2.0 * jnp.maximum(d, 0.0))
    ser = e * jnp.sqrt(1.0 - 2.0 * e / 3.0 + 0.5 * e**2)
    return jnp.where(E > 0, jnp.where(small, ser, big), jnp.nan)


def deviance_slope(I, E):
    """Deviance residuals r (:func:`deviance_residuals`) and their slope ∂r/∂log Ī (both (K,)), exact
    (forward mode through the guarded formula): the Jacobian of r is slope · ∂log Ī/∂x."""
    I = jnp.asarray(I)
    E = jnp.asarray(E)
    return jax.jvp(lambda e: deviance_residuals(I, e), (E,), (E,))


def whittle_nll(I, E):
    """Σ [log E + I / E] (the Whittle negative log-likelihood up to a constant)."""
    return jnp.sum(jnp.log(E) + I / E)



def periodogram_covariance(c, n: int, bins, fs: float, noise_var=0.0):
    """Exact covariance of the periodogram ordinates I_k, I_l of one N-sample Gaussian segment.

    For a zero-mean stationary Gaussian series with autocovariance c(τ) (+ white noise σ²) the DFT
    J_k = Σ_n x_n e^{-2πikn/N} is complex Gaussian with E[J_k J_l*] = A_kl = f_kᵀ Γ f_l* and
    E[J_k J_l] = B_kl = f_kᵀ Γ f_l (Γ the N×N Toeplitz covariance, f_k = e^{-2πikn/N}), so (Isserlis)

        Cov(I_k, I_l) = (2 / (fs N))² (|A_kl|² + |B_kl|²).

    Its diagonal is Ī_k² (+|B_kk|², which vanishes away from f = 0 and fs/2); off the diagonal it is
    the correlation of neighbouring bins that the Whittle likelihood ignores (largest across a narrow
    peak seen by a short segment).  Γ f_k by a circulant embedding (FFT of length 2N): O(K N log N)
    time and (K, N) memory, never N×N.  numpy (not differentiated: used at the optimum only).

    Args:
        c: autocovariance c(τ), τ = 0..n-1 (>= n,) [U²] of the rate without the white noise.
        n: segment length N; bins: integer bin indices k (K,); fs: sampling rate [Hz];
        noise_var: white-noise variance σ² [U²].

    Returns:
        (K, K) covariance [(U²/Hz)²].
    """
    c = np.asarray(c, float)[:n].copy()
    c[0] += float(noise_var)
    k = np.asarray(bins)
    m = np.arange(n)
    F = np.exp(-2j * np.pi * np.outer(m, k) / n)  # (N, K): the vectors f_k
    col = np.concatenate([c, [0.0], c[:0:-1]])  # first column of the 2N circulant embedding of Γ
    G = np.fft.ifft(np.fft.fft(col)[:, None] * np.fft.fft(F, n=2 * n, axis=0), axis=0)[:n]  # Γ f_k (N, K)
    A = G.T @ F.conj()  # A_kl = (Γ f_k)ᵀ f_l*   (Γ real symmetric)
    B = G.T @ F
    return (2.0 / (fs * n)) ** 2 * (np.abs(A) ** 2 + np.abs(B) ** 2)


def score_blocks(I, E, log_jac, seg_index, freq, block_hz):
    """Per-block contributions to the Whittle score: g_b = Σ_{k in b} (I_k/Ī_k - 1) ∂log Ī_k/∂x (B, P).

    The blocks are runs of adjacent bins of one segment ``block_hz`` wide (the segments are
    independent; bins further apart than a peak width nearly so); the sum over blocks is minus the
    gradient of the NLL (zero at the optimum).  Σ_b g_b g_bᵀ is the empirical "meat" of a sandwich
    covariance.

    Args:
        I, E: measured and expected periodogram (K,); log_jac: ∂log Ī/∂x (K, P); seg_index: the segment
        of each bin (K,); freq: bin frequencies (K,) [Hz]; block_hz: block width [Hz] (> 0; inf: one
        block per segment).

    Returns:
        (B, P) array.
    """
    I, E, L = np.asarray(I, float), np.asarray(E, float), np.asarray(log_jac, float)
    seg, f = np.asarray(seg_index), np.asarray(freq, float)
    w = (I / E - 1.0)[:, None] * L
    out = []
    for s in np.unique(seg):
        m = seg == s
        fb = f[m]
        blk = np.zeros(fb.size, int) if not np.isfinite(block_hz) else np.floor((fb - fb.min()) / block_hz).astype(int)
        ws = w[m]
        for b in np.unique(blk):
            out.append(ws[blk == b].sum(axis=0))
    return np.asarray(out)
