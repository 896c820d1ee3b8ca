"""Prototype: variable-projection start for the sinusoidal tremor drive of :func:`wristjax.inference.fit`.

Issue 14 item 5.  In the sinusoid fit the drive M_e = A sin(2π f t + φ) enters with
amplitude and phase that are *linear* once the frequency is fixed:
A sin(2π f t + φ) = a sin(2π f t) + b cos(2π f t), a = A cos φ, b = A sin φ.  So for a
given f and the starting muscle/joint parameters,

1. the model rate is linearised in (a, b) about (a0, b0) (start 0, 0): ω ≈ ω0 + Δa s + Δb c,
   with s = ∂ω/∂a and c = ∂ω/∂b from forward-mode derivatives of
   :func:`wristjax.simulate` (one jvp each);
2. (Δa, Δb, bias, drift) follow by linear least squares from
   ω_rec - ω0 ≈ Δa s + Δb c + bias (+ drift t with ``fit_drift``); steps 1-2 are repeated ``n_iter`` times
   (a Gauss-Newton iteration on the linear parameters only);
3. the frequency is the one, on a small grid around the refined spectral peak
   (:func:`wristjax.signal.dominant_frequency`) ± one spectral resolution 1/T, whose
   projected residual (after steps 1-2) is smallest, then refined ``n_refine`` times by
   the vertex of a parabola through (f - h, f, f + h) with h shrinking fourfold each
   time (a vertex is kept only when its residual is smaller).

The result is a ``drive0`` dict for :func:`wristjax.inference.fit` (``tremor_amplitude``,
``tremor_frequency``, ``tremor_phase``, ``bias``, ``drift``), one value per recording.
A prototype: one recording at a time (a Python loop over recordings and grid
frequencies, one compiled program reused).  :func:`wristjax.fit` uses it by default
(``drive_start="varpro"``, :func:`wristjax.inference.fitting.varpro_start`); the convergence
study is ``benchmarks/fit_convergence_study.py``.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from ..data.protocols import recording_inputs
from ..data.recordings import Recording
from ..inputs import Signal
from ..signal import dominant_frequency
from ..dynamics import simulate

__all__ = ["linear_drive_start"]


def _rate_and_tangents(params, recording: Recording, *, variant: str, dt: float):
    """A jitted (f, a, b) -> (ω (N,), ∂ω/∂a (N,), ∂ω/∂b (N,)) at the recording's samples."""
    t = np.asarray(recording.t - recording.t[0])
    n = t.shape[0]
    ts = 1.0 / recording.sampling_rate
    se = int(round(ts / dt))
    if se < 1 or abs(se * dt - ts) > 1e-9 * ts:
        raise ValueError(f"dt = {dt} s must divide the sampling interval {ts} s of {recording.label}")
    base = recording_inputs(params.n_muscles, recording.stim, t, pulses=recording.has_pulses)
    duration = float(t[-1])

    def rate(f, a, b):
        dtp = jnp.result_type(float)
        amp = jnp.stack([a, b]).reshape(2, 1).astype(dtp)
        M_e = Signal(jnp.zeros((1,), dtp), amp, jnp.full((2, 1), f, dtp), jnp.array([[0.0], [math.pi / 2]], dtp),
                     jnp.zeros((0, 1), dtp), jnp.zeros((), dtp), jnp.ones((), dtp))
        tr = simulate(params, dataclasses.replace(base, M_e=M_e), duration=duration, dt=dt, variant=variant,
                      save_every=se)
        return tr.omega[:n]

    @jax.jit
    def fn(f, a, b):
        w, s = jax.jvp(lambda a_: rate(f, a_, b), (a,), (jnp.ones_like(a),))
        _, c = jax.jvp(lambda b_: rate(f, a, b_), (b,), (jnp.ones_like(b),))
        return w, s, c

    return fn, t


def _project(w, s, c, t, y, a0, b0, fit_drift):
    """Linear least squares y - w ≈ Δa s + Δb c + bias [+ drift t] -> (a, b, bias, drift, mean sq. residual)."""
    cols = [s, c, np.ones_like(t)] + ([t] if fit_drift else [])
    V = np.stack(cols, 1)
    coef, *_ = np.linalg.lstsq(V, y - w, rcond=None)
    r = y - w - V @ coef
    return a0 + coef[0], b0 + coef[1], coef[2], coef[3] if fit_drift else 0.0, float(np.mean(r**2))


def _solve(fn, t, y, f, n_iter, fit_drift, a0):
    """``n_iter`` linearise-and-project passes at frequency f from (a, b) = (a0, 0) -> (f, a, b, bias, drift, ms).

    The first pass linearises about a non-zero moment a0: at a = b = 0 the full model rests exactly
    on its kinks (force-velocity at v = 0, the activation rate at e = a) and the forward-mode
    tangents there are meaningless (~1e35).  A pass whose tangents or solution are not finite
    stops the iteration at the previous solution.
    """
    a, b = a0, 0.0
    best = (f, a, b, 0.0, 0.0, math.inf)
    for _ in range(n_iter):
        w, s, c = (np.asarray(v) for v in fn(jnp.asarray(f), jnp.asarray(a), jnp.asarray(b)))
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(s)) and np.all(np.isfinite(c))):
            break
        a, b, bias, drift, ms = _project(w, s, c, t, y, a, b, fit_drift)
        if not all(math.isfinite(v) for v in (a, b, bias, drift, ms)):
            break
        best = (f, a, b, bias, drift, ms)
    return best


def _actual_ms(fn, t, y, f, a, b, bias, drift):
    """Mean-square rate residual of the model itself (not its linearisation) at a drive start."""
    w = np.asarray(fn(jnp.asarray(f), jnp.asarray(a), jnp.asarray(b))[0])
    ms = float(np.mean((y - w - bias - drift * t) ** 2))
    return ms if math.isfinite(ms) else math.inf


def linear_drive_start(recordings, params0, *, variant: str = "full", dt: float = 2e-4, n_grid: int = 5,
                       n_iter: int = 2, n_refine: int = 3, f_min: float = 1.0, f_max: float = 20.0,
                       fit_drift: bool = False, amplitude0: float = 0.05) -> dict:
    """Starting drive parameters for the sinusoid fit by variable projection (module docstring).

    Args:
        recordings: a :class:`~wristjax.data.Recording` or a list of them.
        params0: the fit's starting :class:`~wristjax.params.Params`.
        variant: model variant ("full" or "simplified").
        dt: integration step [s]; must divide each sampling interval.
        n_grid: frequencies tried around the spectral peak (odd; 1 = the peak only).
        n_iter: linearise-and-solve passes at each frequency (>= 1).
        n_refine: rounds of parabolic refinement of the frequency after the grid, each
            with the step a quarter of the previous one (first: the grid step).
        f_min, f_max: band of the spectral-peak search [Hz].
        fit_drift: include a linear bias drift in the projection (only when the fit
            frees ``drift`` too; otherwise the fit would hold a wrong drift fixed).
        amplitude0: the moment amplitude [N·m] the first pass linearises about (the fit's
            documented default start of ``tremor_amplitude``).

    Returns:
        dict with ``drive0`` (``{tremor_amplitude [N·m], tremor_frequency [Hz],
        tremor_phase [rad], bias [rad/s], drift [rad/s²]}``, lists of one value per
        recording, for ``fit(drive0=...)``), ``projected_ms`` (per recording: the
        projected mean-square residual [(rad/s)²] at each grid frequency),
        ``frequencies`` (the grids [Hz]), ``ms`` (per recording: the model's own mean-square
        rate residual at the returned start) and ``ms_default`` (the same at the documented
        default start: spectral peak, ``amplitude0``, phase 0, bias 0).
    """
    recs = [recordings] if isinstance(recordings, Recording) else list(recordings)
    if not recs or not all(isinstance(r, Recording) for r in recs):
        raise ValueError("recordings: give a Recording or a list of Recordings")
    if not (isinstance(n_grid, int) and n_grid >= 1 and n_grid % 2 == 1):
        raise ValueError(f"n_grid must be an odd int >= 1, got {n_grid!r}")
    if not (isinstance(n_iter, int) and n_iter >= 1):
        raise ValueError(f"n_iter must be an int >= 1, got {n_iter!r}")
    if not (isinstance(amplitude0, (int, float)) and math.isfinite(amplitude0) and amplitude0 > 0):
        raise ValueError(f"amplitude0 must be a positive moment in N·m, got {amplitude0!r}")
    out = {k: [] for k in ("tremor_amplitude", "tremor_frequency", "tremor_phase", "bias", "drift")}
    grids, scores, ms_out, ms_def = [], [], [], []
    for rec in recs:
        fn, t = _rate_and_tangents(params0, rec, variant=variant, dt=dt)
        y = np.asarray(rec.angular_rate, float)
        f_pk = float(dominant_frequency(y, sampling_rate=float(rec.sampling_rate), f_min=f_min, f_max=f_max, pad=8))
        half = (n_grid - 1) // 2
        grid = f_pk + np.arange(-half, half + 1) / max(rec.duration, 1e-9) / max(half, 1)
        sols = [_solve(fn, t, y, f, n_iter, fit_drift, amplitude0) for f in grid]
        ms_grid = [sl[-1] for sl in sols]
        k = int(np.argmin(ms_grid))
        best = sols[k]
        h = grid[1] - grid[0] if len(grid) > 1 else 0.5 / max(rec.duration, 1e-9)
        lo_s, hi_s = (sols[k - 1], sols[k + 1]) if 0 < k < len(grid) - 1 else (None, None)
        for _ in range(n_refine):  # parabola through (f - h, f, f + h) about the best so far, then h / 4
            fc = best[0]
            if lo_s is None:
                lo_s, hi_s = (_solve(fn, t, y, fc + d, n_iter, fit_drift, amplitude0) for d in (-h, h))
            m0, m1, m2 = lo_s[-1], best[-1], hi_s[-1]
            cands = [best, lo_s, hi_s]
            den = m0 - 2 * m1 + m2
            if den > 0:
                off = float(np.clip(0.5 * (m0 - m2) / den, -1.0, 1.0))
                cands.append(_solve(fn, t, y, fc + off * h, n_iter, fit_drift, amplitude0))
            best = min(cands, key=lambda sl: sl[-1])
            h, lo_s, hi_s = h / 4, None, None
        f, a, b, bias, drift, _ = best
        ms_out.append(_actual_ms(fn, t, y, f, a, b, bias, drift))
        ms_def.append(_actual_ms(fn, t, y, f_pk, amplitude0, 0.0, 0.0, 0.0))
        out["tremor_amplitude"].append(float(math.hypot(a, b)))
        out["tremor_frequency"].append(float(f))
        out["tremor_phase"].append(float(math.atan2(b, a)))
        out["bias"].append(float(bias))
        out["drift"].append(float(drift))
        grids.append(grid.tolist())
        scores.append(ms_grid)
    return dict(drive0=out, projected_ms=scores, frequencies=grids, ms=ms_out, ms_default=ms_def)
