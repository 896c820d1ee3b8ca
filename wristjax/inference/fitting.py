"""The fit driver: optimise the free parameters of a :class:`FitProblem`, then report uncertainty."""

from __future__ import annotations

import dataclasses
import math
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..params import Params
from ..progress import Progress, reporter
from ..trajectory import DEFAULT_DT
from . import lm
from .problem import FitProblem, make_problem
from .result import FitResult
from .uncertainty import IdentifiabilityWarning, uncertainty
from .varpro import linear_drive_start

__all__ = ["fit", "varpro_start", "DEFAULT_RESTARTS"]


#: default number of batched starts per method (``fit(n_restarts=None)``; see its docstring)
DEFAULT_RESTARTS = {"lm": 4, "adam": 1, "lbfgs": 1}


def fit(recordings, params0: Params, *, free, drive0: dict | None = None, bounds: dict | None = None,
        start: dict | None = None, variant: str = "full", dt: float = DEFAULT_DT, method: str = "adam",
        n_steps: int | None = None, learning_rate: float = 0.02, n_restarts: int | None = None,
        restart_spread: float = 0.3,
        key=None, sigma_rate: float = 0.02, sigma_angle: float = 0.005, grad_mode: str = "auto",
        ftol: float = 1e-10, se_tol: float = 0.01, max_step: float = 0.5, rcond: float = 1e-3,
        divergence_factor: float = 1e6, max_frequency: float = 200.0,
        drive_start: str = "varpro", progress: Progress | bool | None = None,
        problem: FitProblem | None = None) -> FitResult:
    """Fit free model and drive parameters to one or several recordings.

    Args:
        recordings: a :class:`~wristjax.data.Recording`, a file path, or a list of them.
        params0: starting :class:`~wristjax.params.Params` (the fixed parameters stay at their values).
        free: free parameter names (module docstring), list or comma-separated string.
        drive0: starting drive values (``tremor_amplitude`` [N·m], ``tremor_frequency``
            [Hz], ``tremor_phase`` [rad], ``bias`` [rad/s], ``drift`` [rad/s²]), scalars
            or one per recording.  Defaults: no tremor moment (amplitude 0; 0.05 N·m
            as start when free), frequency = the recording's spectral peak
            (:func:`~wristjax.signal.dominant_frequency`), phase, bias, drift 0.
        bounds: ``name -> (lo, hi)`` natural bounds (logit reparameterisation).
        start: ``name -> value`` starting values (override params0 / drive0).
        variant: model variant, "full" (default) or "simplified".
        dt: integration step [s] (at most the shortest reflex delay; it must divide the sampling interval).
        method: "adam" (default), "lbfgs" or "lm" (Levenberg–Marquardt).
        n_steps: maximum optimiser steps (default 300 for adam, 100 for lbfgs, 50 for lm).
        learning_rate: Adam step size in the unconstrained coordinates (log units).
        n_restarts: number of starts, optimised together in one vmapped step (default 4 for "lm":
            measured, 19 of 20 full-model Fig. 3-type recordings reach the noise floor with 4 and the
            batch costs no more wall time than one start, ``benchmarks/fit_convergence_study.py``;
            1 for "adam" and "lbfgs", whose convergence was not studied); start 0
            is the given one (with ``drive_start="varpro"``: the variable-projection start,
            and start 1 the given one), the others are perturbed by ``restart_spread`` (×N(0, 1)
            in log/logit units; the tremor frequency by spread / T, T the recording's
            duration (its basin is about one spectral resolution wide); phases by spread·π;
            other unbounded parameters by spread·|start|).  The best restart is reported.
        key: ``jax.random`` key for the restarts (default PRNGKey(0)).
        sigma_rate: angular-rate noise scale [rad/s] weighting the rate residuals.
        sigma_angle: angle noise scale [rad] weighting the angle residuals.
        grad_mode: "forward" (Jacobian by P batched JVPs), "reverse" or "auto"
            (forward for P <= 16; L-BFGS's line search always uses reverse mode).
        ftol: stop when the relative loss decrease of a step falls below this
            (lm: for an accepted step, and only once the remaining Gauss-Newton step is
            under 1 standard error; adam: over the last 20 steps).
        se_tol: lm: stop at an accepted point where the undamped Gauss-Newton step still
            to go is shorter than this many standard errors (its Mahalanobis length
            under the Gauss-Newton covariance; invariant to the parameterisation).
        max_step: lm only: bound on one step's largest change of a log / logit coordinate
            (a factor e^max_step in a positive parameter) or of a phase [rad]; a longer
            Gauss-Newton step is shortened along its direction.  Bias and drift are not
            bounded (the residuals are linear in them).
        rcond: relative singular value below which a combination counts as not identifiable.
        divergence_factor: a loss this many times the best so far counts as divergence.
        max_frequency: bound on FES pulse frequencies [Hz] (see :func:`wristjax.simulate`).
        drive_start: how the free sinusoidal drive starts when ``tremor_amplitude`` is free:
            "varpro" (default): frequency, amplitude, phase (and bias / drift, where free)
            from :func:`~wristjax.inference.varpro.linear_drive_start` at the starting model
            parameters (a linear harmonic fit at the refined spectral peak; names given in
            ``drive0`` or ``start`` keep their values); "given": ``drive0`` / ``start`` and the
            documented defaults as they are.  Where variable projection cannot run (a sampling
            interval ``dt`` does not divide) the given start is used with a ``RuntimeWarning``.
        progress: callable(message) receiving a line at the first, every 10th and the last step
            (default :func:`wristjax.progress.report`; ``False``: silent).
        problem: a prebuilt :class:`FitProblem` (reuses its compiled functions).

    Returns:
        :class:`FitResult`.  Warns :class:`IdentifiabilityWarning` for poorly
        identified combinations and ``RuntimeWarning`` when the fit diverged.

    Raises:
        ValueError: bad arguments (names, bounds, recordings, method).
    """
    t_start = time.time()
    log = reporter(progress)
    if n_restarts is None:
        n_restarts = DEFAULT_RESTARTS.get(method, 1)
    _check_options(method, grad_mode, n_restarts, max_step, se_tol, learning_rate)
    if drive_start not in ("varpro", "given"):
        raise ValueError(f"drive_start must be 'varpro' or 'given', got {drive_start!r}")
    n_steps = {"adam": 300, "lbfgs": 100, "lm": 50}[method] if n_steps is None else n_steps
    if not (isinstance(n_steps, int) and n_steps >= 1):
        raise ValueError(f"n_steps must be an int >= 1, got {n_steps!r}")
    prob = problem or make_problem(recordings, params0, free=free, drive0=drive0, bounds=bounds, start=start,
                                   variant=variant, dt=dt, sigma_rate=sigma_rate, sigma_angle=sigma_angle,
                                   max_frequency=max_frequency)
    if grad_mode == "auto":
        grad_mode = "forward" if len(prob.spec) <= 16 else "reverse"
    z_given = prob.z0
    if drive_start == "varpro":
        keep = set(drive0 or {}) | set(start or {}) if problem is None else set()
        prob = varpro_start(prob, keep=keep, log=log)
    Z = _starts(prob, n_restarts, restart_spread, jax.random.PRNGKey(0) if key is None else key)
    if n_restarts >= 2 and not np.array_equal(z_given, prob.z0):
        Z = Z.at[1].set(jnp.asarray(z_given))  # restart 1: the given start itself (the best is kept)
    if method == "lm":
        run = _run_lm(prob, Z, n_steps, max_step=max_step, se_tol=se_tol, ftol=ftol, log=log)
    else:
        run = _run_optax(prob, Z, n_steps, method=method, grad_mode=grad_mode, learning_rate=learning_rate,
                         ftol=ftol, divergence_factor=divergence_factor, log=log)
    return _result(prob, Z, run, method=method, grad_mode=grad_mode, rcond=rcond, n_steps=n_steps,
                   t_start=t_start)


#: drive fields that :func:`linear_drive_start` provides a start for
_VARPRO_FIELDS = ("tremor_amplitude", "tremor_frequency", "tremor_phase", "bias", "drift")


def varpro_start(prob: FitProblem, *, keep=(), log=None) -> FitProblem:
    """``prob`` with the starts of its free drive parameters from variable projection.

    Applies when ``tremor_amplitude`` (or a per-recording ``tremor_amplitude@k``) is free: the
    starting model parameters (``prob.z0``) go to
    :func:`~wristjax.inference.varpro.linear_drive_start`, whose per-recording frequency [Hz],
    amplitude [N·m], phase [rad], bias [rad/s] (and drift [rad/s²] where ``drift`` is free)
    replace the starts of the free drive parameters, except names (or their base field) in
    ``keep``.  A shared drive name (no ``@k``) takes recording 0's value.  It is kept only where it
    fits every recording's rate better than the documented default drive start (the model's own
    mean-square residual, not its linearisation); otherwise ``prob`` is returned.  The residual
    functions (and their compiled steps) are shared with ``prob``; only the start changes.

    Returns:
        a :class:`FitProblem` (``prob`` itself when nothing applies).
    """
    spec = prob.spec
    if not any(fp.kind == "drive" and fp.field == "tremor_amplitude" for fp in spec):
        return prob
    todo = [i for i, fp in enumerate(spec) if fp.kind == "drive" and fp.field in _VARPRO_FIELDS
            and fp.name not in keep and fp.field not in keep]
    if not todo:
        return prob
    params_start, _ = prob.unpack(prob.z0)
    fit_drift = any(fp.kind == "drive" and fp.field == "drift" for fp in spec)
    try:
        vp = linear_drive_start(prob.recordings, params_start, variant=prob.static["variant"], dt=prob.static["dt"],
                                fit_drift=fit_drift)
    except ValueError as e:
        warnings.warn(f"wristjax.fit: no variable-projection drive start ({e}); using the given start",
                      RuntimeWarning, stacklevel=3)
        return prob
    if not all(m < m0 for m, m0 in zip(vp["ms"], vp["ms_default"], strict=True)):
        if log is not None:
            log(f"drive start: variable projection's start fits the rate worse than the given start (mean-square "
                f"residual {vp['ms']} vs {vp['ms_default']} (rad/s)^2); keeping the given start")
        return prob
    d = vp["drive0"]
    new = list(spec)
    for i in todo:
        fp = spec[i]
        v = float(d[fp.field][0 if fp.index is None else fp.index])
        if fp.transform == "log" and not v > 0:
            continue
        if fp.transform == "logit" and not fp.lo < v < fp.hi:
            continue
        new[i] = dataclasses.replace(fp, start=v)
    if log is not None:
        log("drive start (variable projection): " + ", ".join(f"{new[i].name} = {new[i].start:.5g}" for i in todo))
    return dataclasses.replace(prob, spec=new)


def _check_options(method, grad_mode, n_restarts, max_step, se_tol, learning_rate):
    if method not in ("adam", "lbfgs", "lm"):
        raise ValueError(f"method must be 'adam', 'lbfgs' or 'lm', got {method!r}")
    if grad_mode not in ("auto", "forward", "reverse"):
        raise ValueError(f"grad_mode must be 'auto', 'forward' or 'reverse', got {grad_mode!r}")
    if not (isinstance(n_restarts, int) and n_restarts >= 1):
        raise ValueError(f"n_restarts must be an int >= 1, got {n_restarts!r}")
    for name, val in (("max_step", max_step), ("se_tol", se_tol), ("learning_rate", learning_rate)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be a positive finite number, got {val!r}")


def _starts(prob: FitProblem, n_restarts, spread, key):
    """(n_restarts, P) unconstrained starting points: the given start, then perturbed copies."""
    z0 = prob.z0
    Z = np.tile(z0, (n_restarts, 1))
    if n_restarts > 1:
        eps = np.asarray(jax.random.normal(key, (n_restarts - 1, len(z0))))
        for i, fp in enumerate(prob.spec):
            if fp.field == "tremor_frequency" and fp.transform == "log":
                # a sinusoid's basin in frequency is about one spectral resolution 1/T wide
                s = spread / max(prob.static["duration"] * fp.start, 1e-9)
            elif fp.transform in ("log", "logit"):
                s = spread
            elif fp.field == "tremor_phase":
                s = spread * math.pi
            else:
                s = spread * abs(fp.start)
            Z[1:, i] = z0[i] + s * eps[:, i]
    return jnp.asarray(Z)


_LM_MESSAGES = {
    lm.CONVERGED: "converged (remaining Gauss-Newton step {dec:.2g} standard errors < se_tol)",
    lm.CONVERGED_FTOL: "converged (relative loss decrease {imp:.2g} < ftol; remaining Gauss-Newton step {dec:.2g} "
                       "standard errors)",
    lm.STALLED: "stalled (no downhill step, lambda = {lam:.2g}); at a minimum",
    lm.NONFINITE: "loss or gradient became NaN/inf at step {k}; kept the best parameters (loss {best:.6g})",
}


def _run_lm(prob: FitProblem, Z, n_steps, *, max_step, se_tol, ftol, log) -> dict:
    """Levenberg-Marquardt (:mod:`wristjax.inference.lm`) on every restart at once (one vmapped step)."""
    capped = tuple(fp.transform != "identity" or fp.field == "tremor_phase" for fp in prob.spec)
    opts = lm.LMOptions(n_data=prob.n_eff, max_step=float(max_step), capped=capped, se_tol=float(se_tol),
                        ftol=float(ftol))
    K = int(prob.data["rate"].size * 2)
    step = prob.cached_step(("lm", opts), lambda: jax.jit(jax.vmap(lambda st: lm.lm_update(prob.res_jac, st, opts))))
    state = jax.vmap(lambda z: lm.lm_init(z, K, opts))(Z)
    hist, zhist, dec_hist = [], [], []
    msgs = [""] * Z.shape[0]
    for k in range(n_steps):
        running = np.asarray(state.code) == lm.RUNNING
        state, info = step(state)
        hist.append(np.where(running, np.asarray(info["f"]), np.nan))
        zhist.append(np.where(running[:, None], np.asarray(info["z"]), np.nan))
        dec_hist.append(np.where(running, np.asarray(state.decrement), np.nan))
        code = np.asarray(state.code)
        for i in np.flatnonzero(running & (code != lm.RUNNING)):
            msgs[i] = f"restart {i}: " + _LM_MESSAGES[int(code[i])].format(
                dec=float(state.decrement[i]), imp=float(state.improvement[i]), lam=float(state.lam[i]), k=k,
                best=float(state.best_f[i]))
        if (k + 1) % 10 == 0 or k == 0 or k + 1 == n_steps:
            log(f"fit step {k + 1}/{n_steps}  best loss {np.nanmin(np.asarray(state.best_f)):.6g}")
        if not np.any(code == lm.RUNNING):
            break
    code = np.asarray(state.code)
    status = ["diverged" if c == lm.NONFINITE else "stalled" if c == lm.STALLED else
              "converged" if c != lm.RUNNING else "max_steps" for c in code]

    def evaluate(zs):  # residuals and Jacobian at a batch of points, by the same compiled step (a fresh
        new, _ = step(jax.vmap(lambda z: lm.lm_init(z, K, opts))(zs))  # state accepts any finite point)
        return new.r, new.J

    return dict(best_loss=np.asarray(state.best_f).copy(), best_z=np.asarray(state.best_z).copy(), hist=hist,
                zhist=zhist, dec_hist=dec_hist, msgs=msgs, status=status, steps=len(hist), evaluate=evaluate)


def _run_optax(prob: FitProblem, Z, n_steps, *, method, grad_mode, learning_rate, ftol, divergence_factor, log):
    """Adam or L-BFGS (optax) on every restart at once; divergence and NaN stop a restart."""
    n_eff, P = prob.n_eff, len(prob.spec)
    K = int(prob.data["rate"].size * 2)
    dtype = Z.dtype
    opt = optax.adam(learning_rate) if method == "adam" else optax.lbfgs()

    def step(z, state, active):
        if grad_mode == "forward":
            val, g, r, J = prob.forward_value_and_grad(z)
        else:
            (val, g), r, J = jax.value_and_grad(prob.loss)(z), jnp.zeros((K,), dtype), jnp.zeros((K, P), dtype)
        if method == "adam":
            upd, new_state = opt.update(g, state, z)
        else:
            upd, new_state = opt.update(g, state, z, value=val, grad=g, value_fn=prob.loss)
        ok = active & jnp.isfinite(val) & jnp.all(jnp.isfinite(g))
        z_new = jnp.where(ok, optax.apply_updates(z, upd), z)
        return z_new, jax.tree.map(lambda u, v: jnp.where(ok, u, v), new_state, state), val, ok, r, J

    step_b = prob.cached_step((method, grad_mode, float(learning_rate)), lambda: jax.jit(jax.vmap(step)))
    state = jax.vmap(opt.init)(Z)
    R = Z.shape[0]
    active, best_loss, best_z = np.ones(R, bool), np.full(R, np.inf), np.asarray(Z).copy()
    hist, zhist, msgs, z = [], [], [""] * R, Z
    for k in range(n_steps):
        z_before = np.asarray(z)
        z, state, f, ok, _, _ = step_b(z, state, jnp.asarray(active))
        loss_k = np.where(np.asarray(ok), np.asarray(f), np.nan)
        hist.append(np.where(active, loss_k, np.nan))
        zhist.append(np.where(active[:, None], z_before, np.nan))
        for i in np.flatnonzero(active):
            msg = _optax_stop(i, k, loss_k[i], best_loss, best_z, z_before[i], hist, ftol, divergence_factor)
            if msg:
                active[i], msgs[i] = False, msg
        if (k + 1) % 10 == 0 or k == 0 or k + 1 == n_steps:
            log(f"fit step {k + 1}/{n_steps}  best loss {np.nanmin(best_loss):.6g}")
        if not active.any():
            break
    # Adam / L-BFGS evaluate before updating: evaluate the last iterate too
    r_last, _ = step_b(z, state, jnp.zeros((R,), bool))[4:6] if grad_mode == "forward" else (
        jax.vmap(prob.residuals)(z), None)
    f_last = np.asarray(jnp.sum(r_last**2, -1) / n_eff)
    for i in range(R):
        if np.isfinite(f_last[i]) and f_last[i] < best_loss[i]:
            best_loss[i], best_z[i] = f_last[i], np.asarray(z)[i]
    status = ["diverged" if ("NaN" in m or "diverged" in m) else "converged" if m else "max_steps" for m in msgs]
    return dict(best_loss=best_loss, best_z=best_z, hist=hist, zhist=zhist, dec_hist=[], msgs=msgs, status=status,
                steps=len(hist), evaluate=lambda zs: step_b(zs, state, jnp.zeros((R,), bool))[4:6])


def _optax_stop(i, k, loss, best_loss, best_z, z_i, hist, ftol, divergence_factor) -> str:
    """Update restart i's best point; the reason it stops ("" to go on)."""
    if not np.isfinite(loss):
        return (f"restart {i}: loss or gradient became NaN/inf at step {k}; kept the best parameters "
                f"(loss {best_loss[i]:.6g})")
    if loss < best_loss[i]:
        best_loss[i], best_z[i] = loss, z_i
    elif np.isfinite(best_loss[i]) and loss > divergence_factor * best_loss[i]:
        return (f"restart {i}: diverged at step {k} (loss {loss:.3g} > {divergence_factor:g} x best "
                f"{best_loss[i]:.3g}); kept the best parameters")
    if k >= 20:
        past = np.array(hist[-21])[i]
        if np.isfinite(past) and (past - best_loss[i]) / max(abs(best_loss[i]), 1e-300) < ftol * 20:
            return f"restart {i}: converged (relative loss decrease over 20 steps below tol)"
    return ""


def _result(prob: FitProblem, Z, run: dict, *, method, grad_mode, rcond, n_steps, t_start) -> FitResult:
    """The fit's outcome at the best point of the best restart: uncertainty, residuals, status."""
    best_loss, best_z, msgs, status = run["best_loss"], run["best_z"], run["msgs"], run["status"]
    if not np.isfinite(best_loss).any():
        raise ValueError("fit: the loss is NaN/inf at every starting point (check params0, drive0 and the "
                         "recordings); nothing to optimise")
    R = len(best_loss)
    b = int(np.nanargmin(np.where(np.isfinite(best_loss), best_loss, np.nan)))
    diverged = [i for i in range(R) if status[i] == "diverged"]
    if len(diverged) == R:
        st, message = "diverged", "; ".join(msgs[i] for i in diverged)
    elif status[b] in ("converged", "stalled"):
        st, message = status[b], msgs[b]
    else:
        st, message = "max_steps", f"reached n_steps = {n_steps} (best restart {b})"
        if diverged:
            message += "; " + "; ".join(msgs[i] for i in diverged)
    if st == "diverged" or diverged:
        warnings.warn(f"wristjax.fit: {message}", RuntimeWarning, stacklevel=3)
    zb = jnp.asarray(best_z[b])
    if grad_mode == "forward" or method == "lm":
        r_all, J_all = run["evaluate"](jnp.asarray(best_z))
        r_b, J_b = r_all[b], J_all[b]
    else:
        r_b, J_b = jax.jit(prob.res_jac)(zb)
    x_b, dxdz = prob.natural(zb)
    names = [fp.name for fp in prob.spec]
    unc = uncertainty(r_b, J_b, dxdz, x_b, names, prob.n_eff, rcond)
    if unc["messages"]:
        warnings.warn("wristjax.fit: poorly identified parameters: " + " | ".join(unc["messages"]),
                      IdentifiabilityWarning, stacklevel=3)
    res, res_a, mr, ma = _per_recording(prob, np.asarray(r_b))
    params_b, drive_b = prob.unpack(zb)
    hist = np.array(run["hist"])
    x_start, _ = prob.natural(jnp.asarray(np.asarray(Z)[b]))
    return FitResult(params=params_b, drive=drive_b, names=names, units=[fp.unit for fp in prob.spec],
                     start=np.asarray(x_start), estimates=np.asarray(x_b), stderr=unc["se"], cov=unc["cov"],
                     corr=unc["corr"], singular_values=unc["singular_values"], unidentifiable=unc["messages"],
                     loss=float(best_loss[b]), sigma2=unc["sigma2"], loss_history=hist,
                     param_history=prob.natural(np.array(run["zhist"]))[0],
                     gn_step_se=np.array(run["dec_hist"]) if run["dec_hist"] else np.full(hist.shape, np.nan),
                     restart_losses=best_loss.copy(), best_restart=b, residuals=res, residuals_angle=res_a,
                     model_rate=mr, model_angle=ma, status=st, message=message, n_steps=run["steps"],
                     method=method, wall_time=time.time() - t_start, n_data=prob.n_eff, recordings=prob.recordings)


def _per_recording(prob: FitProblem, r_b):
    """Weighted residuals and model traces per recording from the stacked residual vector."""
    r_np = r_b.reshape(len(prob.recordings), 2, -1)
    res, res_a, mr, ma = [], [], [], []
    for i, rec in enumerate(prob.recordings):
        res.append(r_np[i, 0, : rec.n].copy())
        mr.append(rec.angular_rate + res[-1] * prob.static["sigma_rate"])
        if rec.angle is not None:
            res_a.append(r_np[i, 1, : rec.n].copy())
            ma.append(rec.angle + res_a[-1] * prob.static["sigma_angle"])
        else:
            res_a.append(None)
            ma.append(None)
    return res, res_a, mr, ma
