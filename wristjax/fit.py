"""Gradient-based fitting of model parameters to tremor recordings, with uncertainty.

:func:`fit` adjusts chosen *free* parameters so that the simulated hand angular
rate (and the wrist angle, where recorded) matches one or several recordings
(:class:`wristjax.recording.Recording`), then reports a Gauss–Newton (Laplace)
covariance of the estimates.

Free parameter names
--------------------
* A per-muscle field of :data:`wristjax.params.PARAMETER_TABLE` alone, e.g. ``"F0"``:
  one *scale factor* multiplying that field of ``params0`` for every muscle (its
  value is the scale, 1 = ``params0``).  ``"F0[FCR]"``: that muscle's value itself
  (SI); ``"F0[*]"`` expands to one entry per muscle.
* A joint field, e.g. ``"J"``, ``"k_p"``, ``"b_p"``: its value (SI).
* A drive parameter (:data:`DRIVE_FIELDS`): ``tremor_amplitude`` [N·m],
  ``tremor_frequency`` [Hz], ``tremor_phase`` [rad] of the external tremor moment
  M_e = A sin(2π f t + φ), and the gyroscope ``bias`` [rad/s] and linear bias
  ``drift`` [rad/s²].  ``"bias"`` is shared by all recordings, ``"bias@1"`` belongs
  to recording 1 only, ``"bias@*"`` expands to one per recording.
* Not fittable: ``lmt_coef`` (a polynomial) and ``tau_d`` (the delay must be a whole
  number of steps).

Reparameterisation: positive quantities are fitted as log(x); a parameter given
``bounds=(lo, hi)`` as logit((x - lo)/(hi - lo)); quantities that may be negative
(phase, bias, drift, elevation, ...) as themselves.

Loss
----
Residuals per recording: (ω_model(t_k) + bias + drift·t_k − ω_rec(t_k)) / σ_rate and,
where an angle is recorded, (θ_model(t_k) − θ_rec(t_k)) / σ_angle, with the
simulation sampled at the recording's times (exactly when the sampling interval
is a multiple of ``dt``, else linear interpolation).  Time 0 of the simulation is
the recording's first sample; the wrist starts at the release equilibrium of the
initial inputs.  The loss is the mean squared residual (≈ 1 at the optimum when
σ matches the sensor noise).  All recordings are simulated in one batched
computation (vmap; shorter ones are padded and masked), restarts too.

Optimisers (``method``): ``"adam"`` (default; optax), ``"lbfgs"`` (optax, zoom line
search) and ``"lm"`` (Levenberg–Marquardt, usually 10–30 iterations for these
least-squares problems).  Each optimiser step (residuals, gradient or Jacobian,
update) is one jitted function, vmapped over the restarts.  The gradient is taken
in forward mode (a Jacobian–vector product per free parameter, batched) when few
parameters are free and in reverse mode otherwise (``grad_mode``); see
``benchmarks/bench_fit.py`` for their cost.

A step that produces NaN/inf (or a loss ``divergence_factor`` times the best) stops
that restart; the best parameters seen so far are kept, and when every restart has
stopped the fit ends with ``status="diverged"`` and a message saying so (a
``RuntimeWarning`` is also issued).  Nothing is lost: the result always holds the
best point found.

Uncertainty: at the best point, J = ∂r/∂x (x the free parameters in their natural
units), σ̂² = Σr²/(N − P), cov = σ̂² (JᵀJ)⁻¹, standard errors √diag(cov) and the
correlation matrix.  The singular values of J with unit-normalised columns reveal
combinations the data cannot identify; those below ``rcond`` times the largest are
named in ``FitResult.unidentifiable`` and in an :class:`IdentifiabilityWarning`.
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .params import _MAY_BE_NEGATIVE, _MAY_BE_ZERO, JOINT_FIELDS, MUSCLE_FIELDS, UNITS, Params
from .recording import Recording, dominant_frequency, load_recording, recording_inputs

__all__ = ["DRIVE_FIELDS", "FreeParam", "FitResult", "IdentifiabilityWarning", "fit", "parse_free",
           "FitProblem", "make_problem", "save_fit"]

#: drive parameter -> (unit, transform, default start)
DRIVE_FIELDS: dict[str, tuple[str, str, float]] = {
    "tremor_amplitude": ("N m", "log", 0.05),
    "tremor_frequency": ("Hz", "log", 5.0),
    "tremor_phase": ("rad", "identity", 0.0),
    "bias": ("rad/s", "identity", 0.0),
    "drift": ("rad/s^2", "identity", 0.0),
}
_NOT_FITTABLE = {"lmt_coef": "a polynomial (fit its effect through l_ts or F0 instead)",
                 "tau_d": "the reflex delay must be a whole number of time steps"}


class IdentifiabilityWarning(UserWarning):
    """The data cannot identify some combination of the free parameters."""


@dataclass(frozen=True)
class FreeParam:
    """One free parameter: how its name maps into (Params, drive) and how it is transformed.

    ``kind``: "scale" (per-muscle field × scale), "muscle" (one muscle's value),
    "joint" or "drive"; ``index``: muscle index ("muscle") or recording index
    ("drive"; None = all recordings); ``transform``: "log", "logit" or "identity";
    ``lo``, ``hi``: bounds for "logit"; ``start``: natural starting value; ``unit``.
    """

    name: str
    kind: str
    field: str
    index: int | None
    transform: str
    lo: float
    hi: float
    start: float
    unit: str

    def to_z(self, x):
        if self.transform == "log":
            return math.log(x)
        if self.transform == "logit":
            u = (x - self.lo) / (self.hi - self.lo)
            return math.log(u / (1 - u))
        return float(x)


def _natural(z, spec):
    """Unconstrained z (..., P) -> natural x (..., P) and dx/dz."""
    xs, ds = [], []
    for i, fp in enumerate(spec):
        zi = z[..., i]
        if fp.transform == "log":
            x = jnp.exp(zi)
            d = x
        elif fp.transform == "logit":
            s = jax.nn.sigmoid(zi)
            x = fp.lo + (fp.hi - fp.lo) * s
            d = (fp.hi - fp.lo) * s * (1 - s)
        else:
            x, d = zi, jnp.ones_like(zi)
        xs.append(x)
        ds.append(d)
    return jnp.stack(xs, -1), jnp.stack(ds, -1)


_NAME = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[([^\]]+)\])?(?:@(\*|\d+))?$")


def parse_free(free: Sequence[str], params0: Params, n_recordings: int, *, drive0: dict | None = None,
               bounds: dict | None = None, start: dict | None = None) -> list[FreeParam]:
    """Resolve free parameter names (module docstring) into :class:`FreeParam` entries.

    Args:
        free: names, e.g. ``["J", "F0", "k_rfs[FCR]", "tremor_amplitude", "bias@*"]``.
        params0: the starting parameter set.
        n_recordings: number of recordings (for ``@k`` drive names).
        drive0: starting drive values per name (scalar or one per recording).
        bounds: ``name -> (lo, hi)`` (natural units): logit transform.
        start: ``name -> value``: starting value overriding params0 / drive0.

    Raises:
        ValueError: unknown or non-fittable names, repeats, a start outside its
            bounds or a non-positive start of a log-transformed parameter.
    """
    if isinstance(free, str):
        free = [s.strip() for s in free.split(",") if s.strip()]
    if not free:
        raise ValueError("free: give at least one free parameter name")
    bounds = dict(bounds or {})
    start = dict(start or {})
    drive0 = dict(drive0 or {})
    names = params0.names
    expanded = []
    for nm in free:
        m = _NAME.match(nm.strip())
        if not m:
            raise ValueError(f"free: cannot parse parameter name {nm!r} (e.g. 'F0', 'F0[FCR]', 'J', 'bias@0')")
        base, mus, rec = m.group(1), m.group(2), m.group(3)
        if mus == "*":
            expanded += [f"{base}[{n}]" for n in names]
        elif rec == "*":
            expanded += [f"{base}@{k}" for k in range(n_recordings)]
        else:
            expanded.append(nm.strip())
    if len(set(expanded)) != len(expanded):
        dup = sorted({x for x in expanded if expanded.count(x) > 1})
        raise ValueError(f"free: repeated parameter(s) {dup}")
    for k in list(bounds) + list(start):
        if k not in expanded:
            raise ValueError(f"bounds/start name {k!r} is not among the free parameters {expanded}")
    spec = []
    for nm in expanded:
        base, mus, rec = _NAME.match(nm).groups()
        if base in _NOT_FITTABLE:
            raise ValueError(f"free: {base!r} cannot be fitted: {_NOT_FITTABLE[base]}")
        if base in MUSCLE_FIELDS:
            if rec is not None:
                raise ValueError(f"free: {nm!r}: model parameters are shared by all recordings (no '@')")
            if mus is None:
                kind, idx, x0, unit = "scale", None, 1.0, "× params0"
            else:
                if mus not in names:
                    raise ValueError(f"free: {nm!r}: muscle {mus!r} is not in this parameter set {names}")
                idx = names.index(mus)
                kind, x0, unit = "muscle", float(np.asarray(getattr(params0.muscles, base))[idx]), UNITS[base]
            may_neg = base in _MAY_BE_NEGATIVE
        elif base in JOINT_FIELDS:
            if mus is not None or rec is not None:
                raise ValueError(f"free: {nm!r}: joint parameters take no [muscle] or @recording")
            kind, idx, x0, unit = "joint", None, float(np.asarray(getattr(params0.joint, base))), UNITS[base]
            may_neg = base in _MAY_BE_NEGATIVE
        elif base in DRIVE_FIELDS:
            if mus is not None:
                raise ValueError(f"free: {nm!r}: drive parameters take @recording, not [muscle]")
            idx = None if rec is None else int(rec)
            if idx is not None and idx >= n_recordings:
                raise ValueError(f"free: {nm!r}: there are only {n_recordings} recording(s)")
            v = np.broadcast_to(np.asarray(drive0.get(base, DRIVE_FIELDS[base][2]), float), (n_recordings,))
            kind, x0, unit = "drive", float(v[0] if idx is None else v[idx]), DRIVE_FIELDS[base][0]
            if base == "tremor_amplitude" and x0 == 0.0:
                x0 = DRIVE_FIELDS[base][2]
            may_neg = DRIVE_FIELDS[base][1] == "identity"
        else:
            raise ValueError(f"free: unknown parameter {base!r}; model parameters: "
                             f"{MUSCLE_FIELDS + JOINT_FIELDS}, drive parameters: {tuple(DRIVE_FIELDS)}")
        if nm in start:
            x0 = float(start[nm])
        if nm in bounds:
            lo, hi = (float(b) for b in bounds[nm])
            if not lo < x0 < hi:
                raise ValueError(f"start value {x0} of {nm!r} is not strictly inside its bounds ({lo}, {hi})")
            tr = "logit"
        elif may_neg:
            tr, lo, hi = "identity", -math.inf, math.inf
        else:
            if not x0 > 0:
                hint = " (it may be zero: give bounds=(lo, hi) or a positive start)" if base in _MAY_BE_ZERO else ""
                raise ValueError(f"start value of {nm!r} must be > 0 for its log transform, got {x0}{hint}")
            tr, lo, hi = "log", 0.0, math.inf
        spec.append(FreeParam(nm, kind, base, idx, tr, lo, hi, x0, unit))
    scaled = {fp.field for fp in spec if fp.kind == "scale"}
    for fp in spec:
        if fp.kind == "muscle" and fp.field in scaled:
            raise ValueError(f"free: {fp.field!r} is free both as a scale and per muscle ({fp.name!r}); choose one")
    return spec


def _apply(x, spec, params0: Params, drive0: dict):
    """Natural free values x (P,) -> (Params, drive dict of (R,) arrays)."""
    mus, jnt = {}, {}
    drv = dict(drive0)
    for i, fp in enumerate(spec):
        if fp.kind == "scale":
            mus[fp.field] = mus.get(fp.field, getattr(params0.muscles, fp.field)) * x[i]
        elif fp.kind == "muscle":
            mus[fp.field] = jnp.asarray(mus.get(fp.field, getattr(params0.muscles, fp.field))).at[fp.index].set(x[i])
        elif fp.kind == "joint":
            jnt[fp.field] = x[i]
        else:
            cur = jnp.asarray(drv[fp.field], x.dtype)
            drv[fp.field] = jnp.full_like(cur, x[i]) if fp.index is None else cur.at[fp.index].set(x[i])
    p = Params(dataclasses.replace(params0.muscles, **mus), dataclasses.replace(params0.joint, **jnt))
    return p, drv


# --------------------------------------------------------------------------------------
# The problem: data stacked over recordings, residual function, jitted steps
# --------------------------------------------------------------------------------------
@dataclass
class FitProblem:
    """Everything :func:`fit` needs, stacked over recordings (see :func:`make_problem`).

    ``residuals(z)`` -> (K,) weighted residuals (K = R·2·N_max; masked entries 0);
    ``res_jac(z)`` -> (residuals, Jacobian (K, P)) by forward mode;
    ``loss(z)`` = Σ r² / n_eff.  ``z`` is the unconstrained vector (P,).
    """

    spec: list
    params0: Params
    drive0: dict
    recordings: list
    data: Any
    n_eff: int
    static: dict
    residuals: Callable = None
    res_jac: Callable = None
    loss: Callable = None
    _steps: dict = field(default_factory=dict, repr=False)

    def cached_step(self, key, build):
        """The jitted optimiser step for ``key`` (built once per problem, so repeated fits reuse it)."""
        key = key + (self.res_jac,)  # the function itself: identity, and kept alive (no id reuse)
        if key not in self._steps:
            self._steps[key] = build()
        return self._steps[key]

    @property
    def z0(self) -> np.ndarray:
        return np.array([fp.to_z(fp.start) for fp in self.spec])

    def natural(self, z):
        """Natural-unit values x and dx/dz for unconstrained z."""
        x, d = _natural(jnp.asarray(z), self.spec)
        return np.asarray(x), np.asarray(d)

    def unpack(self, z):
        """Unconstrained z -> (Params, drive dict of (R,) numpy arrays)."""
        x, _ = _natural(jnp.asarray(z), self.spec)
        p, d = _apply(x, self.spec, self.params0, self.drive0)
        return p, {k: np.asarray(v) for k, v in d.items()}

    def simulate(self, z):
        """Model angular rate (with bias/drift) and angle at each recording's times: (R, N_max) each."""
        return self.static["model_fn"](jnp.asarray(z))


def _pad(a, n):
    a = np.asarray(a, float)
    return np.concatenate([a, np.full(n - a.shape[0], a[-1])]) if a.shape[0] < n else a


def make_problem(recordings, params0: Params, *, free, drive0=None, bounds=None, start=None, variant="full",
                 dt=2e-4, sigma_rate=0.02, sigma_angle=0.005, max_frequency=200.0) -> FitProblem:
    """Build the fit problem (parsed free parameters, stacked data, jitted residuals).

    Arguments as for :func:`fit`.  Mostly useful to evaluate the loss / residuals /
    Jacobian of a fit problem directly (tests, benchmarks).
    """
    from .inputs import Inputs, Signal  # noqa: PLC0415
    from .simulate import delay_steps, simulate  # noqa: PLC0415

    if isinstance(recordings, (Recording, str, Path)):
        recordings = [recordings]
    recs = [load_recording(r) if isinstance(r, (str, Path)) else r for r in recordings]
    if not recs:
        raise ValueError("recordings: give at least one recording")
    for r in recs:
        if not isinstance(r, Recording):
            raise ValueError(f"recordings: expected Recording objects or file paths, got {type(r).__name__}")
    if not isinstance(params0, Params):
        raise ValueError("params0 must be a wristjax Params")
    if variant not in ("full", "simplified", "no_muscle"):
        raise ValueError(f"variant must be 'full', 'simplified' or 'no_muscle', got {variant!r}")
    if not (sigma_rate > 0 and sigma_angle > 0):
        raise ValueError("sigma_rate and sigma_angle must be > 0")
    R = len(recs)
    # drive starting values, one per recording
    d0 = {}
    for k, (_, _, dflt) in DRIVE_FIELDS.items():
        v = (drive0 or {}).get(k)
        if v is None and k == "tremor_frequency":
            v = [dominant_frequency(r.angular_rate, r.sampling_rate) for r in recs]
        if v is None:
            v = 0.0 if k == "tremor_amplitude" else dflt
        d0[k] = np.broadcast_to(np.asarray(v, float), (R,)).copy()
    unknown = set(drive0 or {}) - set(DRIVE_FIELDS)
    if unknown:
        raise ValueError(f"drive0: unknown drive parameter(s) {sorted(unknown)}; known: {tuple(DRIVE_FIELDS)}")
    spec = parse_free(free, params0, R, drive0=d0, bounds=bounds, start=start)
    nd = delay_steps(params0, dt)
    n_buf = int(nd.max())
    n_max = max(r.n for r in recs)
    ts = [1.0 / r.sampling_rate for r in recs]
    se_all = [int(round(t / dt)) for t in ts]
    aligned = (all(abs(s * dt - t) < 1e-9 * t and s >= 1 for s, t in zip(se_all, ts, strict=True))
               and len(set(se_all)) == 1)
    save_every = se_all[0] if aligned else 1
    duration = max((r.n - 1) / r.sampling_rate for r in recs)
    any_pulses = any(r.has_pulses for r in recs)
    rows = []
    for r in recs:
        stim = {k: _pad(v, n_max) for k, v in r.stim.items()}
        t_rel = np.asarray(r.t - r.t[0])
        t_pad = t_rel[0] + np.arange(n_max) / r.sampling_rate
        inp = recording_inputs(params0.n_muscles, stim, t_pad, pulses=any_pulses)
        mask = (np.arange(n_max) < r.n).astype(float)
        ang = np.zeros(n_max) if r.angle is None else _pad(r.angle, n_max)
        rows.append(dict(inputs=inp, t=t_pad, rate=_pad(r.angular_rate, n_max), angle=ang, mask_rate=mask,
                         mask_angle=mask * (r.angle is not None)))
    data = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *rows)
    n_eff = int(sum(r.n * (1 + (r.angle is not None)) for r in recs))
    d0j = {k: jnp.asarray(v) for k, v in d0.items()}

    def one(params, drv, row):
        inp = row["inputs"]
        dtp = drv["tremor_amplitude"].dtype
        M_e = Signal(jnp.zeros((1,), dtp), drv["tremor_amplitude"].reshape(1, 1),
                     drv["tremor_frequency"].reshape(1, 1), drv["tremor_phase"].reshape(1, 1),
                     jnp.zeros((0, 1), dtp), jnp.zeros((), dtp), jnp.ones((), dtp))
        inp = Inputs(u_h=inp.u_h, e_a=inp.e_a, M_e=M_e, pulses=inp.pulses)
        tr = simulate(params, inp, duration=duration, dt=dt, variant=variant, save_every=save_every,
                      n_buffer=n_buf, max_frequency=max_frequency)
        if aligned:
            om, th = tr.omega[:n_max], tr.theta[:n_max]
        else:
            om, th = jnp.interp(row["t"], tr.t, tr.omega), jnp.interp(row["t"], tr.t, tr.theta)
        rate = om + drv["bias"] + drv["drift"] * row["t"]
        return rate, th

    def model_fn(z):
        x, _ = _natural(z, spec)
        params, drv = _apply(x, spec, params0, d0j)
        return jax.vmap(one, in_axes=(None, 0, 0))(params, drv, data)

    def residuals(z):
        rate, th = model_fn(z)
        r1 = (rate - data["rate"]) * data["mask_rate"] / sigma_rate
        r2 = (th - data["angle"]) * data["mask_angle"] / sigma_angle
        r = jnp.concatenate([r1, r2], axis=-1).reshape(-1)
        return jnp.where(jnp.concatenate([data["mask_rate"], data["mask_angle"]], -1).reshape(-1) > 0, r, 0.0)

    def res_jac(z):
        P = z.shape[0]
        r, Jt = jax.vmap(lambda v: jax.jvp(residuals, (z,), (v,)), out_axes=(None, 0))(jnp.eye(P, dtype=z.dtype))
        return r, Jt.T

    def loss(z):
        r = residuals(z)
        return jnp.sum(r**2) / n_eff

    static = dict(model_fn=jax.jit(model_fn), variant=variant, dt=dt, duration=duration, save_every=save_every,
                  n_max=n_max, sigma_rate=sigma_rate, sigma_angle=sigma_angle, n_buffer=n_buf)
    return FitProblem(spec=spec, params0=params0, drive0=d0j, recordings=recs, data=data, n_eff=n_eff,
                      static=static, residuals=residuals, res_jac=res_jac, loss=loss)


# --------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------
@dataclass
class FitResult:
    """Outcome of :func:`fit`.

    Attributes:
        params: fitted :class:`~wristjax.params.Params` (write with :func:`wristjax.save_params`).
        drive: fitted drive values, name -> (R,) array, one per recording.
        names: free parameter names (P,); ``units`` their units.
        start: starting values (P,), natural units (best restart's start).
        estimates: fitted values (P,), natural units.
        stderr: standard errors (P,) (inf where not identifiable).
        cov: covariance (P, P); ``corr``: correlation matrix (P, P).
        singular_values: of the column-normalised Jacobian, descending (P,).
        unidentifiable: descriptions of poorly identified combinations ([] if none).
        loss: best loss (mean squared weighted residual); ``sigma2``: Σr²/(N − P).
        loss_history: (n_steps, n_restarts) loss at each step (NaN after a restart stopped).
        param_history: (n_steps, n_restarts, P) the point (natural units) whose loss is
            ``loss_history`` (for LM: the trial point of that step, accepted or not).
        gn_step_se: (n_steps, n_restarts) lm: length of the undamped Gauss-Newton step
            still to go from the current accepted point, in standard errors (the
            stopping rule ``se_tol``); NaN for adam / lbfgs.
        restart_losses: best loss of each restart; ``best_restart``: its index.
        residuals: per recording, the weighted angular-rate residuals at the best point
            (and ``residuals_angle`` where an angle was recorded, else None).
        model_rate, model_angle: per recording, the fitted model's rate [rad/s] (with
            bias/drift) and angle [rad] (None where no angle was recorded) at the
            recording's times.
        status: "converged", "max_steps", "diverged" or "stalled"; ``message``: why.
        n_steps: optimiser steps taken; ``method``; ``wall_time`` [s]; ``n_data``: N.
    """

    params: Params
    drive: dict
    names: list
    units: list
    start: np.ndarray
    estimates: np.ndarray
    stderr: np.ndarray
    cov: np.ndarray
    corr: np.ndarray
    singular_values: np.ndarray
    unidentifiable: list
    loss: float
    sigma2: float
    loss_history: np.ndarray
    param_history: np.ndarray
    gn_step_se: np.ndarray
    restart_losses: np.ndarray
    best_restart: int
    residuals: list
    residuals_angle: list
    model_rate: list
    model_angle: list
    status: str
    message: str
    n_steps: int
    method: str
    wall_time: float
    n_data: int
    recordings: list = field(default_factory=list, repr=False)

    def table(self, truth: dict | None = None) -> str:
        """Markdown table: parameter, unit, start, estimate ± s.e., relative s.e. (and truth)."""
        head = "| parameter | unit | start | estimate ± s.e. | rel. s.e. |" + (" true |" if truth else "")
        sep = "|---|---|---|---|---|" + ("---|" if truth else "")
        out = [head, sep]
        for i, n in enumerate(self.names):
            est, se = self.estimates[i], self.stderr[i]
            rel = abs(se / est) if est != 0 else float("inf")
            row = f"| `{n}` | {self.units[i]} | {self.start[i]:.5g} | {est:.5g} ± {se:.2g} | {100 * rel:.2g} % |"
            if truth:
                tv = truth.get(n)
                row += f" {tv:.5g} |" if tv is not None else " - |"
            out.append(row)
        return "\n".join(out)

    def summary(self) -> str:
        """A few lines: status, loss, σ̂², N, and the identifiability warnings."""
        lines = [f"status: {self.status} ({self.message})",
                 f"method {self.method}, {self.n_steps} steps, {self.wall_time:.1f} s; best loss {self.loss:.6g} "
                 f"(restart {self.best_restart}), sigma^2 = {self.sigma2:.4g}, N = {self.n_data}, "
                 f"P = {len(self.names)}"]
        for u in self.unidentifiable:
            lines.append(f"not identifiable: {u}")
        return "\n".join(lines)


def _uncertainty(r, J_z, dxdz, x, names, n_data, rcond):
    """Gauss–Newton covariance in natural units and the identifiability analysis."""
    r = np.asarray(r)
    J = np.asarray(J_z) / np.asarray(dxdz)[None, :]  # dr/dx
    P = J.shape[1]
    rss = float(np.sum(r**2))
    sigma2 = rss / max(n_data - P, 1)
    colnorm = np.linalg.norm(J, axis=0)
    bad_col = colnorm == 0
    Js = J / np.where(bad_col, 1.0, colnorm)[None, :]
    U, S, Vt = np.linalg.svd(Js, full_matrices=False)
    smax = S[0] if S.size and S[0] > 0 else 1.0
    rel = S / smax
    weak = [k for k in range(P) if rel[k] < rcond]
    # covariance via the SVD of the scaled Jacobian: cov_s = σ² V S^-2 Vᵀ, then unscale
    with np.errstate(divide="ignore"):
        inv_s2 = np.where(rel > 1e-13, 1.0 / S**2, 0.0)
    cov_s = sigma2 * (Vt.T * inv_s2) @ Vt
    scale = np.where(bad_col, 1.0, colnorm)
    cov = cov_s / np.outer(scale, scale)
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    null = [k for k in range(P) if rel[k] <= 1e-13] + [None] * 0
    for k in null:
        se = np.where(np.abs(Vt[k]) > 1e-3, np.inf, se)
    se = np.where(bad_col, np.inf, se)
    d = np.where(np.isfinite(se) & (se > 0), se, np.nan)
    corr = cov / np.outer(d, d)
    messages = []
    for i in np.where(bad_col)[0]:
        messages.append(f"{names[i]} has no effect on the residuals (zero sensitivity)")
    for k in weak:
        v = Vt[k]
        terms = [(abs(v[i]), i) for i in range(P) if abs(v[i]) > 0.1 and not bad_col[i]]
        terms.sort(reverse=True)
        desc = " ".join(f"{'+' if v[i] >= 0 else '-'}{abs(v[i]):.2f}·{names[i]}" for _, i in terms)
        messages.append(f"direction ({desc.lstrip('+')}) in relative units has singular value "
                        f"{rel[k]:.2g} of the largest (below rcond = {rcond:g}): the data constrain only "
                        f"the complementary combination of {', '.join(names[i] for _, i in terms)}")
    return dict(sigma2=sigma2, cov=cov, se=se, corr=corr, singular_values=rel, messages=messages)


# --------------------------------------------------------------------------------------
# fit
# --------------------------------------------------------------------------------------
def fit(recordings, params0: Params, *, free, drive0: dict | None = None, bounds: dict | None = None,
        start: dict | None = None, variant: str = "full", dt: float = 2e-4, method: str = "adam",
        n_steps: int | None = None, learning_rate: float = 0.02, n_restarts: int = 1, restart_spread: float = 0.3,
        key=None, sigma_rate: float = 0.02, sigma_angle: float = 0.005, grad_mode: str = "auto",
        ftol: float = 1e-10, se_tol: float = 0.01, max_step: float = 0.5, rcond: float = 1e-3,
        divergence_factor: float = 1e6, max_frequency: float = 200.0,
        progress: Callable | bool | None = None, problem: FitProblem | None = None) -> FitResult:
    """Fit free model and drive parameters to one or several recordings.

    Args:
        recordings: a :class:`~wristjax.recording.Recording`, a file path, or a list of them.
        params0: starting :class:`~wristjax.params.Params` (the fixed parameters stay at their values).
        free: free parameter names (module docstring), list or comma-separated string.
        drive0: starting drive values (``tremor_amplitude`` [N·m], ``tremor_frequency``
            [Hz], ``tremor_phase`` [rad], ``bias`` [rad/s], ``drift`` [rad/s²]), scalars
            or one per recording.  Defaults: no tremor moment (amplitude 0; 0.05 N·m
            as start when free), frequency = the recording's spectral peak
            (:func:`~wristjax.recording.dominant_frequency`), phase, bias, drift 0.
        bounds: ``name -> (lo, hi)`` natural bounds (logit reparameterisation).
        start: ``name -> value`` starting values (override params0 / drive0).
        variant: model variant, "full" (default) or "simplified".
        dt: integration step [s] (must divide the reflex delays).
        method: "adam" (default), "lbfgs" or "lm" (Levenberg–Marquardt).
        n_steps: maximum optimiser steps (default 300 for adam, 100 for lbfgs, 50 for lm).
        learning_rate: Adam step size in the unconstrained coordinates (log units).
        n_restarts: number of starts, optimised together in one vmapped step; start 0
            is the given one, the others are perturbed by ``restart_spread`` (×N(0, 1)
            in log/logit units; phases by spread·π; other unbounded parameters by
            spread·|start|).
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
        progress: ``True`` (print a line every 10 steps) or a callable
            ``progress(step, n_steps, best_loss)``.
        problem: a prebuilt :class:`FitProblem` (reuses its compiled functions).

    Returns:
        :class:`FitResult`.  Warns :class:`IdentifiabilityWarning` for poorly
        identified combinations and ``RuntimeWarning`` when the fit diverged.

    Raises:
        ValueError: bad arguments (names, bounds, recordings, method).
    """
    import optax  # noqa: PLC0415

    t_start = time.time()
    if method not in ("adam", "lbfgs", "lm"):
        raise ValueError(f"method must be 'adam', 'lbfgs' or 'lm', got {method!r}")
    if grad_mode not in ("auto", "forward", "reverse"):
        raise ValueError(f"grad_mode must be 'auto', 'forward' or 'reverse', got {grad_mode!r}")
    if not (isinstance(n_restarts, int) and n_restarts >= 1):
        raise ValueError(f"n_restarts must be an int >= 1, got {n_restarts!r}")
    for name, val in (("max_step", max_step), ("se_tol", se_tol), ("learning_rate", learning_rate)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be a positive finite number, got {val!r}")
    if n_steps is None:
        n_steps = {"adam": 300, "lbfgs": 100, "lm": 50}[method]
    if not (isinstance(n_steps, int) and n_steps >= 1):
        raise ValueError(f"n_steps must be an int >= 1, got {n_steps!r}")
    prob = problem or make_problem(recordings, params0, free=free, drive0=drive0, bounds=bounds, start=start,
                                   variant=variant, dt=dt, sigma_rate=sigma_rate, sigma_angle=sigma_angle,
                                   max_frequency=max_frequency)
    spec = prob.spec
    P = len(spec)
    if grad_mode == "auto":
        grad_mode = "forward" if P <= 16 else "reverse"
    z0 = prob.z0
    key = jax.random.PRNGKey(0) if key is None else key
    Z = np.tile(z0, (n_restarts, 1))
    if n_restarts > 1:
        eps = np.asarray(jax.random.normal(key, (n_restarts - 1, P)))
        for i, fp in enumerate(spec):
            if fp.transform in ("log", "logit"):
                s = restart_spread
            elif fp.field == "tremor_phase":
                s = restart_spread * math.pi
            else:
                s = restart_spread * abs(fp.start)
            Z[1:, i] = z0[i] + s * eps[:, i]
    Z = jnp.asarray(Z)
    n_eff = prob.n_eff

    K = int(prob.data["rate"].size * 2)
    dtype = Z.dtype

    def value_grad(z):
        if grad_mode == "forward":
            r, J = prob.res_jac(z)
            return jnp.sum(r**2) / n_eff, 2.0 * (J.T @ r) / n_eff, r, J
        val, g = jax.value_and_grad(prob.loss)(z)
        return val, g, jnp.zeros((K,), dtype), jnp.zeros((K, P), dtype)

    def finite(*xs):
        return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in xs]))

    def where_tree(c, a, b):
        return jax.tree.map(lambda u, v: jnp.where(c, u, v), a, b)

    if method in ("adam", "lbfgs"):
        opt = optax.adam(learning_rate) if method == "adam" else optax.lbfgs()

        def step(z, state, active):
            val, g, r, J = value_grad(z)
            if method == "adam":
                upd, new_state = opt.update(g, state, z)
            else:
                upd, new_state = opt.update(g, state, z, value=val, grad=g, value_fn=prob.loss)
            ok = active & finite(val, g)
            z_new = jnp.where(ok, optax.apply_updates(z, upd), z)
            return z_new, where_tree(ok, new_state, state), val, ok, r, J

        step_b = prob.cached_step((method, grad_mode, float(learning_rate)), lambda: jax.jit(jax.vmap(step)))
        state = jax.vmap(opt.init)(Z)

        def evaluate(zs):  # residuals and Jacobian at a batch of points, same compiled step
            out = step_b(zs, state, jnp.zeros((n_restarts,), bool))
            return out[4], out[5]
    else:
        cap_w = jnp.asarray([1.0 if (fp.transform != "identity" or fp.field == "tremor_phase") else 0.0
                             for fp in spec], dtype)

        def step(carry, active):
            z_cur, r_cur, J_cur, f_cur, lam, z_try = carry
            r, J = prob.res_jac(z_try)
            f = jnp.sum(r**2) / n_eff
            ok = finite(f, J)
            acc = active & ok & (f <= f_cur)
            z_cur, r_cur, J_cur, f_new = where_tree(acc, (z_try, r, J, f), (z_cur, r_cur, J_cur, f_cur))
            lam = jnp.where(acc, jnp.maximum(lam / 3.0, 1e-12), lam * 4.0)
            A = J_cur.T @ J_cur
            g = J_cur.T @ r_cur
            D = jnp.diag(A) + 1e-12 * jnp.max(jnp.diag(A)) + 1e-300
            delta = -jnp.linalg.solve(A + lam * jnp.diag(D), g)
            # Gauss-Newton decrement at the current point: the undamped step still to go,
            # in standard errors (Mahalanobis norm under cov = s2 (J^T J)^-1)
            d_gn = -jnp.linalg.solve(A + 1e-10 * jnp.diag(D), g)
            s2 = jnp.sum(r_cur**2) / max(n_eff - P, 1)
            dec = jnp.sqrt(jnp.maximum(-(g @ d_gn), 0.0) / jnp.maximum(s2, 1e-300))
            # step bound in the unconstrained coordinates (log / logit units, phase in rad):
            # a Gauss-Newton step far from the optimum can otherwise send a weakly
            # sensitive log-parameter towards 0 (z -> -inf), where its column vanishes
            big = jnp.max(jnp.abs(delta) * cap_w)
            delta = delta * jnp.minimum(1.0, max_step / jnp.maximum(big, 1e-300))
            z_next = jnp.where(active, z_cur + delta, z_cur)
            return (z_cur, r_cur, J_cur, f_new, lam, z_next), f, acc, ok, r, J, dec

        step_b = prob.cached_step(("lm", grad_mode, float(max_step)), lambda: jax.jit(jax.vmap(step)))
        state = (Z, jnp.zeros((n_restarts, K), dtype), jnp.zeros((n_restarts, K, P), dtype),
                 jnp.full((n_restarts,), jnp.inf, dtype), jnp.full((n_restarts,), 1e-3, dtype), Z)

        def evaluate(zs):
            st = state[:5] + (zs,)
            out = step_b(st, jnp.zeros((n_restarts,), bool))
            return out[4], out[5]

    active = np.ones(n_restarts, bool)
    best_loss = np.full(n_restarts, np.inf)
    best_z = np.asarray(Z).copy()
    hist, zhist, dec_hist = [], [], []
    stop_msgs = [""] * n_restarts
    status = "max_steps"
    steps_done = 0
    z = Z
    lm_last_acc = np.full(n_restarts, np.inf)
    for k in range(n_steps):
        if method == "lm":
            z_before = np.asarray(state[5])
            state, f, acc, ok, _, _, dec = step_b(state, jnp.asarray(active))
            f, acc, ok, dec = np.asarray(f), np.asarray(acc), np.asarray(ok), np.asarray(dec)
            dec_hist.append(np.where(active, dec, np.nan))
            loss_k = np.where(ok, f, np.nan)
            zs_eval = z_before
        else:
            z_before = np.asarray(z)
            z, state, f, ok, _, _ = step_b(z, state, jnp.asarray(active))
            f, ok = np.asarray(f), np.asarray(ok)
            loss_k = np.where(ok, f, np.nan)
            zs_eval = z_before
        steps_done = k + 1
        hist.append(np.where(active, loss_k, np.nan))
        zhist.append(np.where(active[:, None], zs_eval, np.nan))
        for i in range(n_restarts):
            if not active[i]:
                continue
            if not ok[i]:
                active[i] = False
                if method != "lm" or not np.isfinite(best_loss[i]):
                    stop_msgs[i] = (f"restart {i}: loss or gradient became NaN/inf at step {k}; kept the best "
                                    f"parameters (loss {best_loss[i]:.6g})")
                    continue
                active[i] = True  # LM: a NaN trial is just rejected (λ grows)
            if loss_k[i] < best_loss[i]:
                improv = (best_loss[i] - loss_k[i]) / max(abs(loss_k[i]), 1e-300)
                best_loss[i] = loss_k[i]
                best_z[i] = zs_eval[i]
                if method == "lm" and np.isfinite(improv):
                    lm_last_acc[i] = improv
            elif np.isfinite(best_loss[i]) and loss_k[i] > divergence_factor * best_loss[i] and method != "lm":
                active[i] = False
                stop_msgs[i] = (f"restart {i}: diverged at step {k} (loss {loss_k[i]:.3g} > {divergence_factor:g}"
                                f" x best {best_loss[i]:.3g}); kept the best parameters")
            if method == "lm":
                lam_i = float(np.asarray(state[4])[i])
                if acc[i] and dec[i] < se_tol:
                    active[i] = False
                    stop_msgs[i] = (f"restart {i}: converged (remaining Gauss-Newton step {dec[i]:.2g} standard "
                                    f"errors < se_tol)")
                elif acc[i] and lm_last_acc[i] < ftol and dec[i] < 1.0:
                    active[i] = False
                    stop_msgs[i] = (f"restart {i}: converged (relative loss decrease {lm_last_acc[i]:.2g} < ftol; "
                                    f"remaining Gauss-Newton step {dec[i]:.2g} standard errors)")
                elif lam_i > 1e12:
                    active[i] = False
                    stop_msgs[i] = f"restart {i}: stalled (no downhill step, lambda = {lam_i:.2g}); at a minimum"
            elif k >= 20:
                past = np.array(hist[-21])[i]
                if np.isfinite(past) and (past - best_loss[i]) / max(abs(best_loss[i]), 1e-300) < ftol * 20:
                    active[i] = False
                    stop_msgs[i] = f"restart {i}: converged (relative loss decrease over 20 steps below tol)"
        if callable(progress):
            progress(k + 1, n_steps, float(np.nanmin(best_loss)))
        elif progress:
            if (k + 1) % 10 == 0 or k == 0:
                print(f"[wristjax fit] step {k + 1}/{n_steps}  best loss {np.nanmin(best_loss):.6g}", flush=True)
        if not active.any():
            break
    hist = np.array(hist)
    param_hist = prob.natural(np.array(zhist))[0]
    # Adam / L-BFGS evaluate before updating: evaluate the last iterate too
    if method != "lm":
        r_last, _ = evaluate(z)
        f_last = np.asarray(jnp.sum(r_last**2, -1) / n_eff)
        for i in range(n_restarts):
            if np.isfinite(f_last[i]) and f_last[i] < best_loss[i]:
                best_loss[i], best_z[i] = f_last[i], np.asarray(z)[i]
    diverged = [i for i in range(n_restarts) if "NaN" in stop_msgs[i] or "diverged" in stop_msgs[i]]
    conv = [i for i in range(n_restarts) if "converged" in stop_msgs[i] or "stalled" in stop_msgs[i]]
    if not np.isfinite(best_loss).any():
        raise ValueError("fit: the loss is NaN/inf at every starting point (check params0, drive0 and the "
                         "recordings); nothing to optimise")
    b = int(np.nanargmin(np.where(np.isfinite(best_loss), best_loss, np.nan)))
    if len(diverged) == n_restarts:
        status, message = "diverged", "; ".join(stop_msgs[i] for i in diverged)
    elif b in conv:
        status = "stalled" if "stalled" in stop_msgs[b] else "converged"
        message = stop_msgs[b]
    else:
        status = "max_steps"
        message = f"reached n_steps = {n_steps} (best restart {b})"
        if diverged:
            message += "; " + "; ".join(stop_msgs[i] for i in diverged)
    if status == "diverged" or diverged:
        warnings.warn(f"wristjax.fit: {message}", RuntimeWarning, stacklevel=2)
    # final evaluation at the best point: residuals, Jacobian, model traces
    zb = jnp.asarray(best_z[b])
    if grad_mode == "forward":
        r_all, J_all = evaluate(jnp.asarray(best_z))
        r_b, J_b = r_all[b], J_all[b]
    else:
        r_b, J_b = jax.jit(prob.res_jac)(zb)
    x_b, dxdz = prob.natural(zb)
    names = [fp.name for fp in spec]
    unc = _uncertainty(r_b, J_b, dxdz, x_b, names, n_eff, rcond)
    if unc["messages"]:
        warnings.warn("wristjax.fit: poorly identified parameters: " + " | ".join(unc["messages"]),
                      IdentifiabilityWarning, stacklevel=2)
    r_np = np.asarray(r_b).reshape(len(prob.recordings), 2, -1)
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
    params_b, drive_b = prob.unpack(zb)
    x_start, _ = prob.natural(jnp.asarray(np.asarray(Z)[b]))
    return FitResult(params=params_b, drive=drive_b, names=names, units=[fp.unit for fp in spec],
                     start=np.asarray(x_start), estimates=np.asarray(x_b), stderr=unc["se"], cov=unc["cov"],
                     corr=unc["corr"], singular_values=unc["singular_values"], unidentifiable=unc["messages"],
                     loss=float(best_loss[b]), sigma2=unc["sigma2"], loss_history=hist,
                     param_history=param_hist,
                     gn_step_se=np.array(dec_hist) if dec_hist else np.full(hist.shape, np.nan),
                     restart_losses=best_loss.copy(), best_restart=b, residuals=res, residuals_angle=res_a,
                     model_rate=mr, model_angle=ma, status=status, message=message, n_steps=steps_done,
                     method=method, wall_time=time.time() - t_start, n_data=n_eff, recordings=prob.recordings)


def save_fit(result: FitResult, out_dir, *, truth: dict | None = None) -> dict:
    """Write a fit's outputs into ``out_dir``: ``params.toml`` (:func:`wristjax.save_params`
    format), ``report.md`` (estimates ± s.e., correlations, warnings), ``fit.json``
    (all numbers), ``residuals.npz`` (per recording: t, recorded and model rate,
    residuals, loss history).  Returns {kind: path}."""
    from .io import atomic_path, write_json, write_npz  # noqa: PLC0415
    from .params import save_params  # noqa: PLC0415

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    save_params(result.params, out / "params.toml")
    paths["params"] = out / "params.toml"
    lines = ["# wristjax fit report", "", result.summary().replace("\n", "\n\n"), "",
             "## Estimates (Gauss–Newton standard errors)", "", result.table(truth), "",
             "Drive values per recording: " + ", ".join(
                 f"{k} = {np.array2string(np.asarray(v), precision=5)}" for k, v in result.drive.items()), ""]
    if len(result.names) > 1:
        lines += ["## Correlation matrix", "", "| | " + " | ".join(f"`{n}`" for n in result.names) + " |",
                  "|---|" + "---|" * len(result.names)]
        for i, n in enumerate(result.names):
            lines.append(f"| `{n}` | " + " | ".join(f"{c:+.3f}" for c in result.corr[i]) + " |")
        lines.append("")
    lines += ["Relative singular values of the column-normalised Jacobian: "
              + ", ".join(f"{s:.3g}" for s in result.singular_values), ""]
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    paths["report"] = out / "report.md"
    write_json(out / "fit.json", dict(
        names=result.names, units=result.units, start=result.start.tolist(), estimates=result.estimates.tolist(),
        stderr=[float(s) for s in result.stderr], corr=np.nan_to_num(result.corr, nan=0.0).tolist(),
        cov=result.cov.tolist(), singular_values=result.singular_values.tolist(),
        unidentifiable=result.unidentifiable, loss=result.loss, sigma2=result.sigma2, status=result.status,
        message=result.message, n_steps=result.n_steps, method=result.method, wall_time=result.wall_time,
        drive={k: np.asarray(v).tolist() for k, v in result.drive.items()},
        recordings=[r.source or r.label for r in result.recordings], truth=truth))
    paths["json"] = out / "fit.json"
    arrs = {"loss_history": result.loss_history}
    for i, rec in enumerate(result.recordings):
        arrs[f"t_{i}"] = rec.t
        arrs[f"rate_recorded_{i}"] = rec.angular_rate
        arrs[f"rate_model_{i}"] = result.model_rate[i]
        if result.model_angle[i] is not None:
            arrs[f"angle_model_{i}"] = result.model_angle[i]
        arrs[f"residual_{i}"] = result.residuals[i]
    write_npz(out / "residuals.npz", **arrs)
    paths["residuals"] = out / "residuals.npz"
    return paths
