"""The fit problem: free-parameter names, recordings stacked into one batched residual function.

Free parameter names, the loss and the reparameterisation are described in
:mod:`wristjax.inference` (the package docstring).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..data.protocols import recording_inputs
from ..data.recordings import Recording, load_recording
from ..handles import apply_handles, parse_handle, split_handle
from ..inputs import Inputs, Signal
from ..model import VARIANTS, check_variant
from ..params import JOINT_FIELDS, MAY_BE_NEGATIVE, MAY_BE_ZERO, MUSCLE_FIELDS, UNITS, Params
from ..signal import dominant_frequency
from ..dynamics import delay_steps, simulate
from ..trajectory import DEFAULT_DT

__all__ = ["DRIVE_FIELDS", "NOT_FITTABLE", "FreeParam", "natural", "parse_free", "apply_free", "FitProblem",
           "make_problem"]

DRIVE_FIELDS: dict[str, tuple[str, str, float]] = {
    "tremor_amplitude": ("N m", "log", 0.05),
    "tremor_frequency": ("Hz", "log", 5.0),
    "tremor_phase": ("rad", "identity", 0.0),
    "bias": ("rad/s", "identity", 0.0),
    "drift": ("rad/s^2", "identity", 0.0),
}
NOT_FITTABLE = {"lmt_coef": "a polynomial (fit its effect through l_ts or F0 instead)",
                 "tau_d": "the fit sizes the reflex delay line from the starting delays (hold tau_d; simulate is differentiable in it)"}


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


def natural(z, spec):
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


def parse_free(free: Sequence[str], params0: Params, n_recordings: int, *, drive0: dict | None = None,
               bounds: dict | None = None, start: dict | None = None) -> list[FreeParam]:
    """Resolve free parameter names (module docstring) into :class:`FreeParam` entries.

    (Long because each kind of name (joint field, per-muscle scale or value, drive, per-recording
    drive) has its own few validation lines; they read best in one place.)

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
        base, mus, rec = split_handle(nm, "free")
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
        base, mus, rec = split_handle(nm, "free")
        if base in NOT_FITTABLE:
            raise ValueError(f"free: {base!r} cannot be fitted: {NOT_FITTABLE[base]}")
        if base in MUSCLE_FIELDS:
            if rec is not None:
                raise ValueError(f"free: {nm!r}: model parameters are shared by all recordings (no '@')")
            if mus is None:
                kind, idx, x0, unit = "scale", None, 1.0, "× params0"
            else:
                _, idx, _ = parse_handle(nm, params0, "free")
                kind, x0, unit = "muscle", float(np.asarray(getattr(params0.muscles, base))[idx]), UNITS[base]
            may_neg = base in MAY_BE_NEGATIVE
        elif base in JOINT_FIELDS:
            if mus is not None or rec is not None:
                raise ValueError(f"free: {nm!r}: joint parameters take no [muscle] or @recording")
            kind, idx, x0, unit = "joint", None, float(np.asarray(getattr(params0.joint, base))), UNITS[base]
            may_neg = base in MAY_BE_NEGATIVE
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
                hint = " (it may be zero: give bounds=(lo, hi) or a positive start)" if base in MAY_BE_ZERO else ""
                raise ValueError(f"start value of {nm!r} must be > 0 for its log transform, got {x0}{hint}")
            tr, lo, hi = "log", 0.0, math.inf
        spec.append(FreeParam(nm, kind, base, idx, tr, lo, hi, x0, unit))
    scaled = {fp.field for fp in spec if fp.kind == "scale"}
    for fp in spec:
        if fp.kind == "muscle" and fp.field in scaled:
            raise ValueError(f"free: {fp.field!r} is free both as a scale and per muscle ({fp.name!r}); choose one")
    return spec


def apply_free(x, spec, params0: Params, drive0: dict):
    """Natural free values x (P,) -> (Params, drive dict of (R,) arrays).

    Model parameters go through :func:`wristjax.handles.apply_handles` ("scale": a field of every
    muscle times x; "muscle" / "joint": the value set to x); drive parameters are set per recording.
    """
    model = [(i, fp) for i, fp in enumerate(spec) if fp.kind != "drive"]
    entries = [(fp.field, -1 if fp.index is None else fp.index, -1) for _, fp in model]
    modes = ["scale" if fp.kind == "scale" else "set" for _, fp in model]
    p = params0
    if model:
        p = apply_handles(params0, entries, x[jnp.asarray([i for i, _ in model])], modes)
    drv = dict(drive0)
    for i, fp in enumerate(spec):
        if fp.kind == "drive":
            cur = jnp.asarray(drv[fp.field], x.dtype)
            drv[fp.field] = jnp.full_like(cur, x[i]) if fp.index is None else cur.at[fp.index].set(x[i])
    return p, drv


# --------------------------------------------------------------------------------------
# The problem: data stacked over recordings, residual function, jitted steps
# --------------------------------------------------------------------------------------
class FreeSpace:
    """The unconstrained coordinates z of a problem's free parameters (``self.spec``: FreeParams)."""

    @property
    def z0(self) -> np.ndarray:
        """The start in unconstrained coordinates (P,)."""
        return np.array([fp.to_z(fp.start) for fp in self.spec])

    def natural(self, z):
        """Natural-unit values x and dx/dz for unconstrained z."""
        x, d = natural(jnp.asarray(z), self.spec)
        return np.asarray(x), np.asarray(d)


@dataclass
class FitProblem(FreeSpace):
    """Everything :func:`fit` needs, stacked over recordings (see :func:`make_problem`).

    ``residuals(z)`` -> (K,) weighted residuals (K = R·2·N_max; masked entries 0);
    ``res_jac(z)`` -> (residuals, Jacobian (K, P)) by forward mode;
    ``loss(z)`` = Σ r² / n_eff; :meth:`forward_value_and_grad` gives the loss and its gradient from the
    forward-mode Jacobian.  ``z`` is the unconstrained vector (P,).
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

    def forward_value_and_grad(self, z):
        """(loss, gradient (P,), residuals (K,), Jacobian (K, P)) at z: the gradient 2 Jᵀr / n_eff from
        :attr:`res_jac` (forward mode, P JVPs), what Levenberg-Marquardt and ``grad_mode="forward"`` use."""
        r, J = self.res_jac(z)
        return jnp.sum(r**2) / self.n_eff, 2.0 * (J.T @ r) / self.n_eff, r, J

    def unpack(self, z):
        """Unconstrained z -> (Params, drive dict of (R,) numpy arrays)."""
        x, _ = natural(jnp.asarray(z), self.spec)
        p, d = apply_free(x, self.spec, self.params0, self.drive0)
        return p, {k: np.asarray(v) for k, v in d.items()}

    def simulate(self, z):
        """Model angular rate (with bias/drift) and angle at each recording's times: (R, N_max) each."""
        return self.static["model_fn"](jnp.asarray(z))


def _pad(a, n):
    a = np.asarray(a, float)
    return np.concatenate([a, np.full(n - a.shape[0], a[-1])]) if a.shape[0] < n else a


def make_problem(recordings, params0: Params, *, free, drive0=None, bounds=None, start=None, variant="full",
                 dt=DEFAULT_DT, sigma_rate=0.02, sigma_angle=0.005, max_frequency=200.0) -> FitProblem:
    """Build the fit problem (parsed free parameters, stacked data, jitted residuals).

    Arguments as for :func:`fit`.  Mostly useful to evaluate the loss / residuals /
    Jacobian of a fit problem directly (tests, benchmarks).  Over 80 lines on purpose: the nested
    residual functions close over the stacked data built just above them.
    """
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
    check_variant(variant, VARIANTS)
    if not (sigma_rate > 0 and sigma_angle > 0):
        raise ValueError("sigma_rate and sigma_angle must be > 0")
    R = len(recs)
    # drive starting values, one per recording
    d0 = {}
    for k, (_, _, dflt) in DRIVE_FIELDS.items():
        v = (drive0 or {}).get(k)
        if v is None and k == "tremor_frequency":
            v = [float(dominant_frequency(r.angular_rate, sampling_rate=float(r.sampling_rate), f_max=20.0, pad=8))
                 for r in recs]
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
        M_e = Signal(offset=jnp.zeros((1,), dtp), amp=drv["tremor_amplitude"].reshape(1, 1),
                     freq=drv["tremor_frequency"].reshape(1, 1), phase=drv["tremor_phase"].reshape(1, 1),
                     samples=jnp.zeros((0, 1), dtp), t0=jnp.zeros((), dtp), dt_s=jnp.ones((), dtp))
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
        x, _ = natural(z, spec)
        params, drv = apply_free(x, spec, params0, d0j)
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
