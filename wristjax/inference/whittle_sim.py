"""The Whittle likelihood's model spectrum from simulations of the nonlinear model (issue 14, item 4).

:func:`wristjax.fit_whittle` reads each segment's periodogram against its expected value Ī_k, a linear
map of the rate's autocovariance c(τ) (:func:`~wristjax.inference.whittle.expected_periodogram`).  By
default c comes from the model linearised at the condition's equilibrium (``spectrum="linear"``).  That is
exact only where the response is linear; at rest the full model is not (its stretch reflex is switched on
and off by the tremor, and with the defaults its equilibrium is unstable, a 16 Hz reflex limit cycle:
``benchmarks/results/rest_limit_cycle.md``), and there the linear spectrum biases k_p and b_p
(``benchmarks/results/whittle_findings.md``).

``spectrum="simulated"`` takes c from the nonlinear model itself: per condition, R realisations of the
drive (common random numbers: the same keys at every parameter value, so the estimate is a smooth,
differentiable function of the parameters, drive statistics included by reparameterisation), each
simulated from the condition's release equilibrium for ``burn`` seconds and then ``n`` samples at the
recording's rate; c is the unbiased sample autocovariance pooled over the realisations,

    ĉ(τ) = Σ_r Σ_{t<n-τ} ω_r(t) ω_r(t+τ) / (R (n - τ)),   τ = 0..n_lags-1,

and Ī_k follows exactly as for the linear spectrum.  It is an estimate: the simulated moments' noise
adds to the data's, and every covariance of the fit is multiplied by 1 + 1/ρ, ρ the ratio of simulated to
measured samples of the least-simulated condition (the indirect-inference factor, Gouriéroux, Monfort &
Renault, J. Appl. Econometrics 8 (1993) S85).  Cost: R·(burn + n/fs) simulated seconds per condition and
likelihood, times the number of free parameters for the forward-mode Jacobian.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ..dynamics import delay_steps, simulate
from ..inputs import constant, make_inputs
from ..tremor.stochastic import TremorDrive, drive_signal

__all__ = ["SIM_DEFAULTS", "SPECTRA", "DERIVATIVE_TOL", "check_sim_options", "simulated_rates",
           "simulated_autocovariance", "inflation", "derivative_check"]

#: model spectra of :func:`wristjax.fit_whittle` (``spectrum=``)
SPECTRA = ("linear", "simulated")
#: defaults of ``sim_options``: realisations per condition, integration step [s], seconds simulated before
#: the recorded stretch (the data's own :data:`~wristjax.inference.whittle_fit.SKIP_S`), key seed.
#: dt = 1 ms measured (``python benchmarks/simulated_spectrum_study.py dt``: 16 realisations of 8 s, defaults,
#: drive 5 Hz / 0.3 Hz / 0.02 N·m, against 0.2 ms with the same drive samples): full model at rest 1.8 % of the
#: rate's rms trajectory difference, band powers 1-3 / 3-6 / 6-10 / 10-15 Hz within 1.8 / 0.1 / 0.2 / 0.3 %;
#: FES on and the simplified model within 1e-5.
SIM_DEFAULTS = {"n_realisations": 32, "dt": 1e-3, "burn": 2.0, "seed": 0}


def check_sim_options(opts, fs: float) -> dict:
    """``sim_options`` merged with :data:`SIM_DEFAULTS` and checked (ValueError naming the key)."""
    opts = dict(opts or {})
    bad = set(opts) - set(SIM_DEFAULTS)
    if bad:
        raise ValueError(f"sim_options: unknown key(s) {sorted(bad)}; known: {sorted(SIM_DEFAULTS)}")
    o = {**SIM_DEFAULTS, **opts}
    if not (isinstance(o["n_realisations"], (int, np.integer)) and o["n_realisations"] >= 2):
        raise ValueError(f"sim_options['n_realisations'] must be an int >= 2, got {o['n_realisations']!r}")
    if not (isinstance(o["seed"], (int, np.integer))):
        raise ValueError(f"sim_options['seed'] must be an int, got {o['seed']!r}")
    if not (float(o["burn"]) >= 0):
        raise ValueError(f"sim_options['burn'] must be >= 0 s, got {o['burn']!r}")
    dt = float(o["dt"])
    se = round(1.0 / (fs * dt)) if dt > 0 else 0
    if se < 1 or abs(se * dt * fs - 1.0) > 1e-9:
        raise ValueError(f"sim_options['dt'] = {o['dt']!r} s must divide the sampling interval 1/fs = {1 / fs} s")
    return dict(n_realisations=int(o["n_realisations"]), dt=dt, burn=float(o["burn"]), seed=int(o["seed"]))


def _n_buffer(params0, dt: float) -> int:
    """Delay-line size for traced parameters: the start's longest delay with 50 % margin (a free τ_d)."""
    return int(math.ceil(1.5 * int(delay_steps(params0, dt).max()))) + 1


def simulated_rates(params, drive: TremorDrive, e_af, e_ae, keys, *, n: int, fs: float, dt: float, burn: float,
                    variant: str = "full", u_h=None, n_buffer: int):
    """Angular rate [rad/s] of R realisations at one condition, sampled at ``fs``: (R, n).

    Each starts at the release equilibrium of (e_af, e_ae) and ``u_h`` with a stationary drive
    realisation (:func:`wristjax.tremor.stochastic.drive_signal` of its key, 1 ms samples), runs ``burn``
    seconds, and its next ``n`` samples are returned.  jit/vmap/grad-able in params and drive (the keys are
    the common random numbers).

    Args:
        params: :class:`~wristjax.params.Params` (may be traced); drive: :class:`TremorDrive`.
        e_af, e_ae: FES excitations (scalars, may be traced: vmap over conditions); keys: (R,) keys.
        n: samples kept (static); fs: sampling rate [Hz]; dt: integration step [s] dividing 1/fs;
        burn: seconds simulated before the kept samples; variant: "full" / "simplified" / "no_muscle";
        u_h: descending drive (None: 0); n_buffer: delay-line size (static, :func:`simulate`).
    """
    se = int(round(1.0 / (fs * dt)))
    k0 = int(round(burn * fs))
    T = (k0 + n) / fs
    uh = 0.0 if u_h is None else u_h

    def one(key):
        me = drive_signal(key, drive, duration=T + 2.0 / fs)
        inp = make_inputs(params.n_muscles, u_h=uh, e_af=constant(e_af), e_ae=constant(e_ae), M_e=me)
        tr = simulate(params, inp, duration=T, dt=dt, variant=variant, save_every=se, n_buffer=n_buffer)
        return tr.omega[k0:k0 + n]

    return jax.vmap(one)(keys)


def simulated_autocovariance(rates, n_lags: int):
    """Pooled unbiased sample autocovariance of R realisations (R, n): (n_lags,) [U²] (module docstring;
    lags at or beyond n are 0).  The realisations' own mean is not removed: the rate of a bounded angle
    has zero mean, and the data's periodogram at the likelihood's bins (f >= 1 Hz) does not see it."""
    R, n = rates.shape
    X = jnp.fft.rfft(rates, n=2 * n, axis=-1)
    acf = jnp.fft.irfft(jnp.abs(X) ** 2, n=2 * n, axis=-1)[:, :n]  # Σ_t x_t x_{t+τ}
    c = jnp.sum(acf, axis=0) / (R * (n - jnp.arange(n)))
    L = min(int(n_lags), n)
    c = c[:L]
    if n_lags > L:
        c = jnp.concatenate([c, jnp.zeros((n_lags - L,), c.dtype)])
    return c


def inflation(n_realisations: int, n_sim: int, seg_n, seg_condition, n_conditions: int) -> float:
    """1 + 1/ρ, ρ = min over conditions of (simulated samples) / (measured samples) (module docstring)."""
    meas = np.zeros(n_conditions)
    for n, c in zip(seg_n, seg_condition, strict=True):
        meas[c] += n
    rho = n_realisations * n_sim / np.max(meas)
    return float(1.0 + 1.0 / rho)


#: relative mismatch between the forward-mode and the central-difference directional derivative of log Ī
#: above which :func:`derivative_check` flags a segment (measured: 2.9e-5 where the model is smooth, the full
#: model with FES on; 60x off for the full model at rest, benchmarks/results/simulated_spectrum.md)
DERIVATIVE_TOL = 0.1


def derivative_check(prob, z, L, *, h: float = 1e-4, seed: int = 0) -> dict:
    """Is the simulated spectrum differentiable at z?  Forward mode against central differences along one
    random direction of the unconstrained coordinates, per segment.

    A model whose trajectories are too sensitive to its parameters (the full model at rest: a relative
    change of 1e-4 in k_p decorrelates the rate within seconds) gives a simulated spectrum that is rough at
    small scales; its forward-mode derivative is then the pathwise one, orders of magnitude off the
    spectrum's slope, and a gradient fit on it cannot move.

    Args:
        prob: a ``spectrum="simulated"`` WhittleProblem; z (P,) unconstrained; L (K, P) ∂log Ī/∂x at z;
        h: step in z (a relative change of h for log-transformed parameters); seed: of the direction.

    Returns:
        dict: ``rel_error`` per segment (‖FD - AD‖ / ‖AD‖ over its bins), ``ok`` (all below
        :data:`DERIVATIVE_TOL`), ``h``.
    """
    z = np.asarray(z, float)
    d = np.random.default_rng(seed).standard_normal(z.size)
    d /= np.linalg.norm(d)
    x, dxdz = prob.natural(z)
    ad = np.asarray(L) @ (np.asarray(dxdz) * d)
    lp = np.log(np.asarray(prob.expected(prob.natural(z + h * d)[0])))
    lm_ = np.log(np.asarray(prob.expected(prob.natural(z - h * d)[0])))
    fd = (lp - lm_) / (2 * h)
    rel = []
    for s in range(len(prob.segments)):
        m = prob.seg_index == s
        rel.append(float(np.linalg.norm(fd[m] - ad[m]) / max(np.linalg.norm(ad[m]), 1e-300)))
    return dict(rel_error=rel, ok=bool(np.all(np.asarray(rel) < DERIVATIVE_TOL)), h=float(h))
