"""Sensitivity studies: which parameters drive equilibrium, stiffness and tremor attenuation.

Three tools, all written in JAX and batched (one compiled call per study):

* **Local sensitivity** (:func:`local_sensitivity`, :func:`zero_torque_sensitivity`):
  normalised sensitivities ``S = (p / y) ∂y/∂p`` of the equilibrium angle θ*, the
  muscles' low-frequency stiffness k_c (MODEL.md §6) and the total joint stiffness,
  with respect to every parameter, over a co-activation grid or along the
  zero-torque curve C0.  Derivatives are exact: θ* comes from the implicitly
  differentiated release-equilibrium solve (:func:`wristjax.statics.release_equilibrium`),
  k_c = -d(Σ_i M_i)/dθ is itself a derivative of the nested steady-state solves, so
  ∂k_c/∂p is a second derivative through the implicit-function rule of
  :mod:`wristjax.solvers`.  The Jacobian is taken with respect to log-parameters
  (p = p₀ e^z, so ∂y/∂z = p ∂y/∂p) with ``jax.jacrev`` when there are more parameters
  than outputs and ``jax.jacfwd`` otherwise.  :func:`attenuation_sensitivity` does
  the same for the tremor attenuation ratio through a (short) simulation.
* **Global sensitivity** (:func:`sobol_indices`, :func:`global_sensitivity`):
  variance-based Sobol indices over the parameter ranges of :data:`GLOBAL_RANGES`
  (from the dossier), with Saltelli's sampling scheme (matrices A, B and the N·k
  "radial" matrices A_B^(i)), the first-order estimator of Saltelli et al. (2010,
  Comput. Phys. Commun. 181:259, Table 2 (b)) and the total-order estimator of
  Jansen (1999, Comput. Phys. Commun. 117:35; Saltelli 2010 Table 2 (f)), and
  percentile bootstrap confidence intervals (Archer, Saltelli & Sobol 1997).  The
  N (k + 2) model evaluations run as one ``vmap``.  Samples are plain Monte Carlo
  from ``jax.random`` (no quasi-random sequence; the bootstrap CIs show the
  resulting sampling error).  We wrote these few lines instead of using SALib so
  that the model evaluations stay one compiled JAX call and the package gains no
  dependency.
* **Identifiability** (:func:`fisher_information`, :func:`compare_protocols`):
  the Fisher information matrix F = Σ_k J_kᵀ J_k / σ² of an angular-rate recording
  (the paper's Fig. 3 sensor) with respect to log-parameters, for three recording
  protocols (:func:`tremor_protocols`), its eigen-directions (identifiable parameter
  combinations) and Cramér-Rao bounds with a weak log-normal prior.

Parameters are addressed by a :class:`ParamSpec` (static, hashable): a list of
(field, muscle, coefficient) handles with labels such as ``"F0[FCR]"``,
``"lmt_coef[ECRL,1]"`` or ``"k_p"``; ``per_muscle=False`` makes one handle per field
that scales the field of every muscle together.  ``tau_d`` (a delay in whole time
steps) and ``theta_min``/``theta_max`` (the validity range) are never differentiated.

Conventions: S is dimensionless; where |y| is tiny (θ* on C0 is 0 by construction)
S is NaN and the semi-normalised ``p ∂y/∂p`` (unit of y) is the meaningful number.
Parameters whose default is 0 (``u_gamma``, ``elevation``) have S = 0 by definition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .model import channel_to_muscles, muscle_steady_states, net_moment_static
from .params import JOINT_FIELDS, MUSCLE_FIELDS, Params
from .solvers import root_scalar_with_info
from .statics import CONVERGED, release_equilibrium

__all__ = [
    "ParamSpec",
    "parameter_spec",
    "scale_params",
    "STATIC_QUANTITIES",
    "static_quantities",
    "zero_torque_point",
    "zero_torque_points",
    "zero_torque_stiffness",
    "LocalSensitivity",
    "local_sensitivity",
    "zero_torque_sensitivity",
    "ranked_table",
    "ranked_table_markdown",
    "plot_sensitivity_heatmap",
    "GLOBAL_RANGES",
    "STATIC_GLOBAL_NAMES",
    "saltelli_sample",
    "sobol_estimates",
    "sobol_indices",
    "SobolResult",
    "global_sensitivity",
    "plot_sobol",
    "params_from_unit",
    "nominal_values",
    "attenuation_sensitivity",
    "FIM_FIELDS",
    "IMPEDANCE_FIELDS",
    "FisherProtocol",
    "tremor_protocols",
    "FisherResult",
    "fisher_information",
    "compare_protocols",
    "plot_fisher",
    "run_study",
]

EXCLUDED_FIELDS = ("tau_d", "theta_min", "theta_max")
STATIC_VARIANTS = ("full", "simplified")
STATIC_QUANTITIES = ("theta", "k_c", "k_joint")


# ---------------------------------------------------------------------------------------
# parameter handles
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParamSpec:
    """Static list of scalar parameter handles (hashable: usable as a jit static argument).

    Attributes:
        entries: tuple of ``(field, muscle, coef)``; ``muscle`` is a muscle index or -1
            (every muscle together, or a joint scalar); ``coef`` is the ``lmt_coef``
            index (0..5) or -1.
        labels: one readable label per entry, e.g. ``"F0[FCR]"``, ``"k_p"``.
    """

    entries: tuple
    labels: tuple

    def __len__(self) -> int:
        return len(self.entries)

    def index(self, label: str) -> int:
        """Position of ``label`` in the spec (ValueError if absent)."""
        try:
            return self.labels.index(label)
        except ValueError:
            raise ValueError(f"label {label!r} is not in this ParamSpec") from None


def parameter_spec(params: Params, fields: Sequence[str] | None = None, *, per_muscle: bool = True,
                   geometry: bool = True) -> ParamSpec:
    """Build the parameter handles to differentiate with respect to.

    Args:
        params: the (unbatched) parameter set; gives the muscle names.
        fields: field names of :data:`wristjax.params.PARAMETER_TABLE` (default: every
            muscle and joint field except ``tau_d``, ``theta_min``, ``theta_max``).
        per_muscle: one handle per muscle for muscle fields (``"F0[FCR]"``), or one
            handle per field scaling all muscles together (``"F0"``).
        geometry: include the six ``lmt_coef`` coefficients (per muscle when
            ``per_muscle``; with ``per_muscle=False`` one handle per coefficient).

    Returns:
        :class:`ParamSpec`.

    Raises:
        ValueError: unknown or excluded field names.
    """
    names = params.muscles.names
    if fields is None:
        fields = [f for f in MUSCLE_FIELDS + JOINT_FIELDS if f not in EXCLUDED_FIELDS]
        if not geometry:
            fields = [f for f in fields if f != "lmt_coef"]
    entries, labels = [], []
    for f in fields:
        if f in EXCLUDED_FIELDS:
            raise ValueError(f"fields: {f!r} cannot be differentiated (excluded: {EXCLUDED_FIELDS})")
        if f in MUSCLE_FIELDS:
            if f == "lmt_coef":
                for m in (range(len(names)) if per_muscle else [-1]):
                    for k in range(6):
                        entries.append((f, m, k))
                        labels.append(f"lmt_coef[{names[m]},{k}]" if m >= 0 else f"lmt_coef[{k}]")
            elif per_muscle:
                for m, n in enumerate(names):
                    entries.append((f, m, -1))
                    labels.append(f"{f}[{n}]")
            else:
                entries.append((f, -1, -1))
                labels.append(f)
        elif f in JOINT_FIELDS:
            entries.append((f, -1, -1))
            labels.append(f)
        else:
            raise ValueError(f"fields: unknown parameter name {f!r}")
    if not entries:
        raise ValueError("fields: the parameter spec is empty")
    return ParamSpec(tuple(entries), tuple(labels))


def scale_params(params: Params, spec: ParamSpec, z) -> Params:
    """Parameters with every handle of ``spec`` multiplied by ``exp(z_i)``.

    Args:
        params: unbatched parameters; spec: handles; z: (P,) log-scale factors
            (z = 0 gives ``params`` back).  Differentiable in z: ∂y/∂z_i = p_i ∂y/∂p_i.

    Returns:
        :class:`Params`.
    """
    z = jnp.asarray(z)
    if z.shape != (len(spec),):
        raise ValueError(f"z: expected shape ({len(spec)},), got {z.shape}")
    fac: dict[str, Any] = {}
    for i, (f, m, k) in enumerate(spec.entries):
        ref = getattr(params.muscles, f) if f in MUSCLE_FIELDS else getattr(params.joint, f)
        cur = fac.get(f)
        if cur is None:
            cur = jnp.ones(jnp.shape(ref), dtype=jnp.result_type(ref, z))
        e = jnp.exp(z[i])
        if f == "lmt_coef":
            cur = cur.at[(m, k) if m >= 0 else (slice(None), k)].multiply(e)
        elif f in MUSCLE_FIELDS:
            cur = cur.at[m if m >= 0 else slice(None)].multiply(e)
        else:
            cur = cur * e
        fac[f] = cur
    new = {}
    for f, c in fac.items():
        ref = getattr(params.muscles, f) if f in MUSCLE_FIELDS else getattr(params.joint, f)
        new[f] = ref * c
    return params.replace(**new)


def nominal_values(params: Params, spec: ParamSpec) -> np.ndarray:
    """Nominal value of each handle (numpy (P,)); for ``muscle = -1`` muscle fields, the mean."""
    out = []
    for f, m, k in spec.entries:
        v = np.asarray(getattr(params.muscles, f) if f in MUSCLE_FIELDS else getattr(params.joint, f))
        if f == "lmt_coef":
            v = v[:, k] if m < 0 else v[m, k]
        elif f in MUSCLE_FIELDS and m >= 0:
            v = v[m]
        out.append(float(np.mean(v)))
    return np.array(out)


# ---------------------------------------------------------------------------------------
# static quantities: θ*, k_c, total joint stiffness, zero-torque points
# ---------------------------------------------------------------------------------------
def _check_static_variant(variant):
    if variant not in STATIC_VARIANTS:
        raise ValueError(f"variant must be one of {STATIC_VARIANTS}, got {variant!r}")
    return variant


def _moments(theta, params, e_a, u_h, M_e, variant="full"):
    M_mus = jnp.sum(muscle_steady_states(params, theta, e_a, u_h, variant)["moment"])
    net = net_moment_static(params, theta, e_a, u_h, M_e, variant)
    return jnp.stack([M_mus, net])


def static_quantities(params: Params, coactivation, u_h=None, M_e=0.0, variant: str = "full"):
    """θ*, k_c and total joint stiffness at one co-activation (full model, MODEL.md §6).

    Args:
        params: unbatched :class:`Params`.
        coactivation: (2,) FES excitations (e_af, e_ae) in [0, 1].
        u_h: (M,) descending drive (default 0).
        M_e: external moment [N·m].
        variant: "full" (default) or "simplified" (rigid tendon, no reflex).

    Returns:
        (values (3,) = [θ* [rad], k_c [N·m/rad], k_joint [N·m/rad]], status int).
        k_c = -d(Σ_i F_i r_i)/dθ with every muscle at steady state (reflex included);
        k_joint = -d(net static moment)/dθ (adds the passive joint and gravity terms).
        Status codes of :mod:`wristjax.statics`.  Differentiable in ``params``.
    """
    c = jnp.asarray(coactivation)
    e_a = channel_to_muscles(params, c)
    if u_h is None:
        u_h = jnp.zeros_like(e_a)
    theta, _, status = release_equilibrium(params, e_a, u_h, M_e, _check_static_variant(variant))
    _, dm = jax.jvp(lambda th: _moments(th, params, e_a, u_h, M_e, variant), (theta,), (jnp.ones_like(theta),))
    return jnp.stack([theta, -dm[0], -dm[1]]), status


def _zt_residual_full(e_ae, args):
    params, e_af, u_h = args
    e_a = channel_to_muscles(params, jnp.stack([e_af, e_ae]))
    return net_moment_static(params, jnp.zeros_like(e_ae), e_a, u_h, 0.0, "full")


def _zt_residual_simplified(e_ae, args):
    params, e_af, u_h = args
    e_a = channel_to_muscles(params, jnp.stack([e_af, e_ae]))
    return net_moment_static(params, jnp.zeros_like(e_ae), e_a, u_h, 0.0, "simplified")


_ZT = {"full": _zt_residual_full, "simplified": _zt_residual_simplified}


def zero_torque_point(params: Params, e_af, u_h=None, n_iter: int = 30, tol: float = 1e-9, variant: str = "full"):
    """The extensor excitation that zeroes the net static moment at θ = 0 (a point of C0).

    Solves Σ_i M_i(θ = 0; e_af, e_ae) + M_g(0) = 0 for e_ae ∈ [0, 1] with the implicitly
    differentiated bracketing solver (MODEL.md §6: computed directly, not contoured).

    Args:
        params: unbatched :class:`Params`; e_af: flexor excitation (scalar);
        u_h: (M,) descending drive (default 0); variant: "full" or "simplified".

    Returns:
        (e_ae, ok): ``ok`` is False when no e_ae in [0, 1] balances the moment (the
        curve has left the unit square) or the residual exceeds ``tol`` [N·m].
    """
    e_af = jnp.asarray(e_af, dtype=jnp.result_type(params.joint.J))
    if u_h is None:
        u_h = jnp.zeros((params.n_muscles,), e_af.dtype)
    args = (params, e_af, u_h)
    f = _ZT[_check_static_variant(variant)]
    lo, hi = jnp.zeros_like(e_af), jnp.ones_like(e_af)
    f_lo, f_hi = f(lo, args), f(hi, args)
    bracket = f_lo * f_hi <= 0.0
    e_ae, res = root_scalar_with_info(f, args, lo, hi, jnp.clip(e_af, 0.02, 0.98), n_iter,
                                      "chandrupatla", f_ends=(f_lo, f_hi))
    ok = bracket & (res <= tol) & jnp.isfinite(e_ae)
    return e_ae, ok


def _kc_on_c0(params, e_af, u_h, variant="full"):
    e_ae, ok = zero_torque_point(params, e_af, u_h, variant=variant)
    e_a = channel_to_muscles(params, jnp.stack([e_af, e_ae]))
    th = jnp.zeros_like(e_ae)
    _, dm = jax.jvp(lambda t: _moments(t, params, e_a, u_h, 0.0, variant), (th,), (jnp.ones_like(th),))
    return jnp.stack([e_ae, -dm[0], -dm[1]]), ok


@partial(jax.jit, static_argnames=("n", "variant"))
def _c0_dense(params, n, variant):
    e_af = jnp.linspace(0.0, 1.0, n, dtype=jnp.result_type(params.joint.J))
    u_h = jnp.zeros((params.n_muscles,), e_af.dtype)
    return e_af, jax.vmap(lambda e: zero_torque_point(params, e, u_h, variant=variant))(e_af)


def zero_torque_points(params: Params, u_c0, n_dense: int = 41, variant: str = "full"):
    """Points of the zero-torque curve C0 at normalised arc lengths ``u_c0`` (the map f0).

    C0 is computed on a dense e_af grid (one batched solve), its arc length inside the
    unit square is accumulated from its first valid point, and ``u_c0`` ∈ [0, 1] is
    mapped to (e_af, e_ae) by linear interpolation (MODEL.md §6).

    Args:
        params: unbatched :class:`Params`; u_c0: (K,) values in [0, 1];
        n_dense: size of the e_af grid; variant: "full" or "simplified".

    Returns:
        numpy (K, 2) array of (e_af, e_ae).

    Raises:
        ValueError: ``u_c0`` outside [0, 1], or fewer than two valid points on C0.
    """
    u = np.atleast_1d(np.asarray(u_c0, dtype=float))
    if np.any(~np.isfinite(u)) or np.any(u < 0) or np.any(u > 1):
        raise ValueError(f"u_c0 must lie in [0, 1], got {u}")
    e_af, (e_ae, ok) = _c0_dense(params, int(n_dense), _check_static_variant(variant))
    e_af, e_ae, ok = np.asarray(e_af), np.asarray(e_ae), np.asarray(ok)
    if ok.sum() < 2:
        raise ValueError("zero_torque_points: the zero-torque curve has fewer than two points in the unit square")
    idx = np.flatnonzero(ok)
    idx = idx[: np.argmax(np.diff(np.r_[idx, idx[-1] + 2]) > 1) + 1]  # first contiguous run
    pts = np.stack([e_af[idx], e_ae[idx]], 1)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    s = s / s[-1]
    return np.stack([np.interp(u, s, pts[:, 0]), np.interp(u, s, pts[:, 1])], 1)


@partial(jax.jit, static_argnames=("variant",))
def _c0_stiffness(params, e_af, variant):
    uh = jnp.zeros((params.n_muscles,), e_af.dtype)
    return jax.vmap(lambda e: _kc_on_c0(params, e, uh, variant))(e_af)


def zero_torque_stiffness(params: Params, u_c0, n_dense: int = 41, variant: str = "full") -> dict:
    """k_c and the total joint stiffness along the zero-torque curve, in one batched call.

    Args:
        params: unbatched :class:`Params`; u_c0: (K,) arc lengths in [0, 1];
        n_dense: e_af grid used to build C0 (:func:`zero_torque_points`);
        variant: "full" or "simplified" (C0 and k_c of that variant).

    Returns:
        dict of numpy (K,) arrays: ``u_c0``, ``e_af``, ``e_ae`` (f0(u_c0)), ``k_c`` and
        ``k_joint`` [N·m/rad] at θ = 0 with the muscles at steady state, ``valid``.
    """
    u = np.atleast_1d(np.asarray(u_c0, dtype=float))
    pts = zero_torque_points(params, u, n_dense, variant)
    vals, ok = _c0_stiffness(params, jnp.asarray(pts[:, 0], jnp.result_type(params.joint.J)), variant)
    vals = np.asarray(vals)
    return dict(u_c0=u, e_af=pts[:, 0], e_ae=vals[:, 0], k_c=vals[:, 1], k_joint=vals[:, 2], valid=np.asarray(ok))


# ---------------------------------------------------------------------------------------
# local sensitivity
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LocalSensitivity:
    """Result of a local sensitivity study (numpy arrays).

    Attributes:
        points: (N, 2) co-activations (e_af, e_ae).
        quantities: names of the outputs y (Q of them).
        values: (N, Q) nominal outputs.
        dy_dlogp: (N, Q, P) p ∂y/∂p (unit of y).
        S: (N, Q, P) normalised sensitivities (p/y) ∂y/∂p; NaN where |y| is tiny or
            the point did not converge.
        labels: (P,) parameter labels; nominal: (P,) parameter values.
        status: (N,) int status (0 = converged).
        u_c0: (N,) arc-length coordinate for points on C0, else None.
    """

    points: np.ndarray
    quantities: tuple
    values: np.ndarray
    dy_dlogp: np.ndarray
    S: np.ndarray
    labels: tuple
    nominal: np.ndarray
    status: np.ndarray
    u_c0: Any = None


def _jac(fun, n_in, n_out, mode):
    if mode == "auto":
        mode = "rev" if n_in > n_out else "fwd"
    if mode not in ("fwd", "rev"):
        raise ValueError(f"mode must be 'auto', 'fwd' or 'rev', got {mode!r}")
    return (jax.jacrev if mode == "rev" else jax.jacfwd)(fun, has_aux=True)


@partial(jax.jit, static_argnames=("spec", "mode", "variant"))
def _local_grid(params, points, u_h, spec, mode, variant):
    def one(c):
        def f(z):
            y, status = static_quantities(scale_params(params, spec, z), c, u_h, 0.0, variant)
            return y, (y, status)
        jac, (val, status) = _jac(f, len(spec), 3, mode)(jnp.zeros(len(spec), points.dtype))
        return val, jac, status
    return jax.vmap(one)(points)


@partial(jax.jit, static_argnames=("spec", "mode", "variant"))
def _local_c0(params, e_af, u_h, spec, mode, variant):
    def one(e):
        def f(z):
            y, ok = _kc_on_c0(scale_params(params, spec, z), e, u_h, variant)
            return y, (y, ok)
        jac, (val, ok) = _jac(f, len(spec), 3, mode)(jnp.zeros(len(spec), e_af.dtype))
        return val, jac, ok
    return jax.vmap(one)(e_af)


def _normalise(values, jac, good):
    tiny = 1e-9 + 1e-6 * np.nanmax(np.abs(values), axis=0, keepdims=True)
    ok = (np.abs(values) > tiny) & good[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        S = np.where(ok[..., None], jac / np.where(ok, values, 1.0)[..., None], np.nan)
    return S


def local_sensitivity(params: Params, coactivations, *, spec: ParamSpec | None = None, u_h=None,
                      mode: str = "auto", variant: str = "full") -> LocalSensitivity:
    """Normalised sensitivities of θ*, k_c and k_joint at many co-activations, in one call.

    Args:
        params: unbatched :class:`Params`.
        coactivations: (N, 2) array of (e_af, e_ae) in [0, 1] (e.g. a flattened grid).
        spec: parameter handles (default: :func:`parameter_spec` ``(params)``, every
            parameter of every muscle, geometry included).
        u_h: (M,) descending drive (default 0).
        mode: "auto" (reverse mode when there are more parameters than the 3 outputs),
            "fwd" or "rev".
        variant: "full" (default) or "simplified".

    Returns:
        :class:`LocalSensitivity` with quantities ("theta", "k_c", "k_joint").
        θ* [rad] is often near 0, so use ``dy_dlogp`` for it (S is NaN near 0).

    Raises:
        ValueError: co-activations not of shape (N, 2) or outside [0, 1].
    """
    c = np.asarray(coactivations, dtype=float)
    if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] < 1:
        raise ValueError(f"coactivations must have shape (N, 2), got {c.shape}")
    if np.any(~np.isfinite(c)) or np.any(c < 0) or np.any(c > 1):
        raise ValueError("coactivations must lie in [0, 1]")
    spec = spec or parameter_spec(params)
    dtype = jnp.result_type(params.joint.J)
    uh = jnp.zeros((params.n_muscles,), dtype) if u_h is None else jnp.asarray(u_h, dtype)
    val, jac, status = _local_grid(params, jnp.asarray(c, dtype), uh, spec, mode, _check_static_variant(variant))
    val, jac, status = np.asarray(val), np.asarray(jac), np.asarray(status)
    good = status == CONVERGED
    return LocalSensitivity(c, STATIC_QUANTITIES, val, jac, _normalise(val, jac, good), spec.labels,
                            nominal_values(params, spec), status)


def zero_torque_sensitivity(params: Params, u_c0=None, *, spec: ParamSpec | None = None,
                            mode: str = "auto", n_dense: int = 41, variant: str = "full") -> LocalSensitivity:
    """Normalised sensitivities of k_c and k_joint along the zero-torque curve C0.

    Each point of C0 is held at its flexor excitation e_af (taken from the nominal
    curve at arc length ``u_c0``); when a parameter changes, e_ae re-solves the
    zero-torque condition, so the derivative includes the motion of the curve.  θ* = 0
    on C0 by construction; the first output is therefore e_ae (how the curve moves).

    Args:
        params: unbatched :class:`Params`; u_c0: (K,) arc lengths in [0, 1]
            (default 11 points 0, 0.1, ..., 1); spec, mode: as :func:`local_sensitivity`;
        n_dense: e_af grid used to build C0; variant: "full" (default) or "simplified".

    Returns:
        :class:`LocalSensitivity` with quantities ("e_ae", "k_c", "k_joint") and ``u_c0``;
        status 0 where the zero-torque point exists, 3 otherwise.
    """
    u = np.linspace(0.0, 1.0, 11) if u_c0 is None else np.atleast_1d(np.asarray(u_c0, dtype=float))
    pts = zero_torque_points(params, u, n_dense, variant)
    spec = spec or parameter_spec(params)
    dtype = jnp.result_type(params.joint.J)
    uh = jnp.zeros((params.n_muscles,), dtype)
    val, jac, ok = _local_c0(params, jnp.asarray(pts[:, 0], dtype), uh, spec, mode, _check_static_variant(variant))
    val, jac, ok = np.asarray(val), np.asarray(jac), np.asarray(ok)
    pts = np.stack([pts[:, 0], val[:, 0]], 1)
    status = np.where(ok, 0, 3)
    return LocalSensitivity(pts, ("e_ae", "k_c", "k_joint"), val, jac, _normalise(val, jac, ok), spec.labels,
                            nominal_values(params, spec), status, u_c0=u)


def ranked_table(result: LocalSensitivity, quantity: str = "k_c", top: int = 10, normalised: bool = True):
    """Parameters ranked by the RMS (over the converged points) of their sensitivity.

    Args:
        result: a :class:`LocalSensitivity`; quantity: one of ``result.quantities``;
        top: number of rows; normalised: rank S (True) or p ∂y/∂p (False).

    Returns:
        list of dicts: ``rank``, ``parameter``, ``nominal``, ``rms``, ``max_abs``,
        ``signed_mean``, and ``where`` (the point (e_af, e_ae) - and u_c0 on C0 - of the
        largest |S|).
    """
    if quantity not in result.quantities:
        raise ValueError(f"quantity must be one of {result.quantities}, got {quantity!r}")
    q = result.quantities.index(quantity)
    X = (result.S if normalised else result.dy_dlogp)[:, q, :]
    good = np.all(np.isfinite(X), axis=1) & (result.status == CONVERGED)
    if not np.any(good):
        raise ValueError(f"no converged point with a finite sensitivity of {quantity!r}")
    X = X[good]
    pts = result.points[good]
    uu = None if result.u_c0 is None else np.asarray(result.u_c0)[good]
    rms = np.sqrt(np.mean(X ** 2, axis=0))
    order = np.argsort(-rms)[:top]
    rows = []
    for r, j in enumerate(order, 1):
        k = int(np.argmax(np.abs(X[:, j])))
        where = {"e_af": float(pts[k, 0]), "e_ae": float(pts[k, 1])}
        if uu is not None:
            where["u_c0"] = float(uu[k])
        rows.append(dict(rank=r, parameter=result.labels[j], nominal=float(result.nominal[j]), rms=float(rms[j]),
                         max_abs=float(np.abs(X[k, j])), signed_mean=float(np.mean(X[:, j])), where=where))
    return rows


def ranked_table_markdown(rows) -> str:
    """Markdown rendering of :func:`ranked_table` rows."""
    out = ["| rank | parameter | nominal | RMS S | max abs S | mean S | where max |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        w = ", ".join(f"{k}={v:.2f}" for k, v in r["where"].items())
        out.append(f"| {r['rank']} | `{r['parameter']}` | {r['nominal']:.4g} | {r['rms']:.3g} | {r['max_abs']:.3g} | "
                   f"{r['signed_mean']:+.3g} | {w} |")
    return "\n".join(out)


def plot_sensitivity_heatmap(result: LocalSensitivity, quantity: str = "k_c", top: int = 8, grid_shape=None,
                             normalised: bool = True):
    """Heat maps of the sensitivities of the ``top`` parameters.

    For a grid study (``grid_shape=(n_af, n_ae)`` with points ordered as
    ``meshgrid(e_af, e_ae, indexing="ij")``) one small map over (e_af, e_ae) per
    parameter; for a C0 study one map of parameter × u_c0.

    Returns:
        matplotlib Figure.
    """
    import matplotlib.pyplot as plt  # noqa: PLC0415

    rows = ranked_table(result, quantity, top, normalised)
    q = result.quantities.index(quantity)
    X = (result.S if normalised else result.dy_dlogp)[:, q, :]
    idx = [result.labels.index(r["parameter"]) for r in rows]
    lab = "S = (p/y) ∂y/∂p" if normalised else "p ∂y/∂p"
    if result.u_c0 is not None or grid_shape is None:
        fig, ax = plt.subplots(figsize=(7, 0.4 * len(idx) + 1.6))
        x = result.u_c0 if result.u_c0 is not None else np.arange(X.shape[0])
        v = np.nanmax(np.abs(X[:, idx])) or 1.0
        im = ax.pcolormesh(x, np.arange(len(idx)), X[:, idx].T, cmap="RdBu_r", vmin=-v, vmax=v, shading="nearest")
        ax.set_yticks(np.arange(len(idx)), [result.labels[j] for j in idx])
        ax.invert_yaxis()
        ax.set_xlabel("u_c0 (arc length along the zero-torque curve)" if result.u_c0 is not None else "point")
        ax.set_title(f"sensitivity of {quantity}")
        fig.colorbar(im, ax=ax, label=lab)
        fig.tight_layout()
        return fig
    na, ne = grid_shape
    ncol = min(4, len(idx))
    nrow = math.ceil(len(idx) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.0 * ncol, 2.7 * nrow), squeeze=False)
    ea = result.points[:, 0].reshape(na, ne)
    ee = result.points[:, 1].reshape(na, ne)
    for a, j in zip(axes.flat, idx):
        Z = X[:, j].reshape(na, ne)
        v = np.nanmax(np.abs(Z)) or 1.0
        im = a.pcolormesh(ea, ee, Z, cmap="RdBu_r", vmin=-v, vmax=v, shading="nearest")
        a.set_title(result.labels[j], fontsize=9)
        a.set_xlabel("e_af")
        a.set_ylabel("e_ae")
        fig.colorbar(im, ax=a)
    for a in list(axes.flat)[len(idx):]:
        a.axis("off")
    fig.suptitle(f"{lab} of {quantity}")
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------
# global sensitivity: Sobol indices with Saltelli sampling
# ---------------------------------------------------------------------------------------
# name, low, high, kind ("value": the field of every muscle is set to the value;
# "scale": the nominal field is multiplied by the factor), unit, source.
GLOBAL_RANGES: tuple = (
    ("l_sh", 0.35, 0.67, "value", "-", "dossier §5.1 range"),
    ("l_oo", 0.95, 1.05, "value", "-", "dossier §5.1 range"),
    ("l_shft", 0.0, 0.3, "value", "-", "dossier §5.1 range"),
    ("v_sh", 0.1, 0.5, "value", "-", "dossier §5.2 range"),
    ("v_shl", 0.1, 0.35, "value", "-", "dossier §5.2 range"),
    ("v_ml", 1.2, 1.8, "value", "-", "dossier §5.2 range"),
    ("v_vm", 5.0, 15.0, "value", "l0/s", "dossier §5.2 range"),
    ("v_rat", 0.4, 1.0, "value", "-", "dossier §5.2 range"),
    ("pe_sh", 4.0, 10.0, "value", "-", "dossier §5.3 range"),
    ("pe_xm", 0.5, 0.7, "value", "-", "dossier §5.3 range"),
    ("se_sh", 2.0, 4.0, "value", "-", "dossier §5.4 range"),
    ("eps0_se", 0.02, 0.05, "value", "-", "dossier §3.2 / §5.4 range"),
    ("T_en", 0.02, 0.05, "value", "s", "dossier §7 range"),
    ("T_act", 0.005, 0.020, "value", "s", "dossier §7 range"),
    ("T_deact", 0.030, 0.060, "value", "s", "dossier §7 range"),
    ("eps0_if", 0.05, 0.15, "value", "-", "dossier §9 (IF sensory-region strain 0.05-0.15)"),
    ("v_vm_if", 3.0, 5.0, "value", "l_if0/s", "dossier §9 (0.3-0.5 x v_vm)"),
    ("k_rfs", 9.0, 36.0, "value", "1/strain", "ASSUMED: x0.5-2 around MODEL.md §8 (Winters criterion)"),
    ("k_rfd", 0.45, 1.8, "value", "s", "ASSUMED: x0.5-2 around MODEL.md §8"),
    ("J", 0.0015, 0.0045, "value", "kg m^2", "dossier §1.1 range"),
    ("k_p", 0.2, 0.5, "value", "N m/rad", "dossier §1.3 (non-muscular tissue)"),
    ("b_p", 0.01, 0.03, "value", "N m s/rad", "dossier §1.3"),
    ("F0", 0.7, 1.3, "scale", "x nominal", "ASSUMED: ±30 % ~ SD of max moments, Delp 1996 (dossier §10)"),
    ("l_ts", 0.98, 1.02, "scale", "x nominal", "ASSUMED: ±2 % subject scaling of the MoBL tendon lengths"),
)
_GR = {r[0]: r for r in GLOBAL_RANGES}
# the parameters that can change a static (v = 0) quantity such as θ*, k_c on C0
STATIC_GLOBAL_NAMES = ("l_sh", "l_oo", "l_shft", "pe_sh", "pe_xm", "se_sh", "eps0_se", "eps0_if", "k_rfs", "k_p",
                       "F0", "l_ts")


def saltelli_sample(key, n: int, k: int, dtype=None):
    """Saltelli's sampling matrices on the unit cube.

    Args:
        key: ``jax.random`` key; n: base sample size N; k: number of parameters.

    Returns:
        (N (k + 2), k) array: rows [A; B; A_B^(1); ...; A_B^(k)], where A_B^(i) is A
        with column i taken from B (Saltelli 2002, Comput. Phys. Commun. 145:280).
    """
    if n < 2 or k < 1:
        raise ValueError(f"need n >= 2 and k >= 1, got n={n}, k={k}")
    dtype = dtype or jnp.result_type(float)
    ka, kb = jax.random.split(key)
    A = jax.random.uniform(ka, (n, k), dtype)
    B = jax.random.uniform(kb, (n, k), dtype)
    eye = jnp.eye(k, dtype=bool)
    AB = jnp.where(eye[:, None, :], B[None], A[None])  # (k, N, k)
    return jnp.concatenate([A, B, AB.reshape(k * n, k)], 0)


def sobol_estimates(fA, fB, fAB):
    """First- and total-order Sobol indices from Saltelli-scheme outputs.

    Args:
        fA, fB: (N,) outputs on A and B; fAB: (k, N) outputs on A_B^(i).

    Returns:
        (S1 (k,), ST (k,)): S1_i = mean(f_B (f_AB^(i) - f_A)) / V (Saltelli 2010),
        ST_i = mean((f_A - f_AB^(i))²) / (2 V) (Jansen 1999), V = var([f_A; f_B]), with every
        output centred on the mean of [f_A; f_B] first.
    """
    # centre the outputs first (as SALib does): it leaves both estimators' expectations unchanged
    # (E[f_AB - f_A] = 0) but removes the mean's contribution to the variance of the S1 estimator,
    # which dominated it for outputs like k_c whose mean is large against their spread
    mu = jnp.mean(jnp.concatenate([fA, fB]))
    fA, fB, fAB = fA - mu, fB - mu, fAB - mu
    V = jnp.var(jnp.concatenate([fA, fB]))
    Vs = jnp.where(V > 0, V, 1.0)
    S1 = jnp.mean(fB[None] * (fAB - fA[None]), axis=1) / Vs
    ST = 0.5 * jnp.mean((fA[None] - fAB) ** 2, axis=1) / Vs
    return S1, ST


@dataclass(frozen=True)
class SobolResult:
    """Sobol indices (numpy).  ``S1``, ``ST``: (Q, k); ``S1_ci``, ``ST_ci``: (Q, k, 2)
    95 % percentile-bootstrap intervals; ``names`` (k,), ``outputs`` (Q,) labels,
    ``n_base`` N, ``n_eval`` model evaluations, ``n_dropped`` base rows dropped for a
    non-finite output, ``mean``/``var`` (Q,) of the output."""

    names: tuple
    outputs: tuple
    S1: np.ndarray
    ST: np.ndarray
    S1_ci: np.ndarray
    ST_ci: np.ndarray
    n_base: int
    n_eval: int
    n_dropped: int
    mean: np.ndarray
    var: np.ndarray

    def ranking(self, output: int | str = 0, by: str = "ST"):
        """Rows (name, S1, S1 CI, ST, ST CI) sorted by ``by`` ("ST" or "S1"), descending."""
        q = self.outputs.index(output) if isinstance(output, str) else output
        key = self.ST[q] if by == "ST" else self.S1[q]
        return [dict(parameter=self.names[i], S1=float(self.S1[q, i]), S1_ci=tuple(self.S1_ci[q, i]),
                     ST=float(self.ST[q, i]), ST_ci=tuple(self.ST_ci[q, i])) for i in np.argsort(-key)]


_sobol_all = jax.jit(jax.vmap(sobol_estimates, in_axes=(1, 1, 2)))  # over outputs


@jax.jit
def _sobol_boot(fA, fB, fAB, idx):
    return jax.vmap(lambda i: _sobol_all(fA[i], fB[i], fAB[:, i]))(idx)


def sobol_indices(Y, n: int, k: int, *, key=None, n_boot: int = 200, names=None, outputs=None) -> SobolResult:
    """Sobol indices and bootstrap CIs from outputs on a :func:`saltelli_sample` design.

    Args:
        Y: (N (k + 2),) or (N (k + 2), Q) model outputs in the order of :func:`saltelli_sample`.
        n, k: base sample size and number of parameters.
        key: ``jax.random`` key for the bootstrap (default PRNGKey(1)).
        n_boot: bootstrap resamples of the N base rows.
        names, outputs: labels.

    Returns:
        :class:`SobolResult`.  Base rows with a non-finite output in any matrix are dropped
        (counted in ``n_dropped``).
    """
    Y = np.asarray(Y, dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None]
    if Y.shape[0] != n * (k + 2):
        raise ValueError(f"Y must have N (k + 2) = {n * (k + 2)} rows, got {Y.shape[0]}")
    Q = Y.shape[1]
    fA, fB = Y[:n], Y[n:2 * n]
    fAB = Y[2 * n:].reshape(k, n, Q)
    good = np.all(np.isfinite(fA), 1) & np.all(np.isfinite(fB), 1) & np.all(np.isfinite(fAB), (0, 2))
    fA, fB, fAB = jnp.asarray(fA[good]), jnp.asarray(fB[good]), jnp.asarray(fAB[:, good])
    ng = int(good.sum())
    if ng < 2:
        raise ValueError("sobol_indices: fewer than two base rows with finite outputs")
    S1, ST = _sobol_all(fA, fB, fAB)
    key = jax.random.PRNGKey(1) if key is None else key
    idx = jax.random.randint(key, (n_boot, ng), 0, ng)
    bS1, bST = _sobol_boot(fA, fB, fAB, idx)  # (n_boot, Q, k)
    ci = lambda b: np.moveaxis(np.percentile(np.asarray(b), [2.5, 97.5], axis=0), 0, -1)  # noqa: E731
    allY = np.concatenate([np.asarray(fA), np.asarray(fB)])
    return SobolResult(tuple(names or [f"x{i}" for i in range(k)]), tuple(outputs or [f"y{i}" for i in range(Q)]),
                       np.asarray(S1), np.asarray(ST), ci(bS1), ci(bST), n, n * (k + 2), n - ng,
                       allY.mean(0), allY.var(0))


def params_from_unit(params: Params, names: Sequence[str], x):
    """Parameters with the :data:`GLOBAL_RANGES` entries ``names`` set from unit-cube ``x`` (k,).

    ``value`` entries set the field (all muscles) to lo + x (hi - lo); ``scale`` entries
    multiply the nominal field by lo + x (hi - lo).
    """
    ch = {}
    for i, n in enumerate(names):
        _, lo, hi, kind, _, _ = _GR[n]
        v = lo + x[i] * (hi - lo)
        ref = getattr(params.muscles, n) if n in MUSCLE_FIELDS else getattr(params.joint, n)
        ch[n] = ref * v if kind == "scale" else jnp.broadcast_to(v, jnp.shape(ref))
    return params.replace(**ch)


@partial(jax.jit, static_argnames=("names", "variant"))
def _global_eval(params, X, e_af, names, variant):
    uh = jnp.zeros((params.n_muscles,), X.dtype)

    def one(x):
        p = params_from_unit(params, names, x)
        vals, ok = jax.vmap(lambda e: _kc_on_c0(p, e, uh, variant))(e_af)
        kc = jnp.where(ok, vals[:, 1], jnp.nan)
        th, st = static_quantities(p, jnp.stack([e_af[0], e_af[0]]), uh, 0.0, variant)
        return jnp.concatenate([kc, jnp.mean(kc)[None], jnp.where(st == CONVERGED, th[0], jnp.nan)[None]])

    return jax.vmap(one)(X)


def global_sensitivity(params: Params, *, names: Sequence[str] = STATIC_GLOBAL_NAMES, u_c0=(0.25, 0.5, 0.75),
                       n_base: int = 256, n_boot: int = 200, seed: int = 0, variant: str = "full") -> SobolResult:
    """Sobol indices of k_c along the zero-torque curve over the dossier ranges.

    Outputs: k_c [N·m/rad] at the C0 points of the nominal curve at arc lengths
    ``u_c0`` (held at their e_af; e_ae re-solved for each sample), their mean, and the
    equilibrium angle θ* [rad] at the symmetric co-activation (e_af, e_af) of the
    first point.  All N (k + 2) samples are evaluated in one vmapped, jitted call.

    Args:
        params: nominal :class:`Params` (fields not in ``names`` stay nominal).
        names: entries of :data:`GLOBAL_RANGES` to vary (default: the parameters that
            can affect static quantities).
        u_c0: arc lengths of the C0 points; n_base: N; n_boot: bootstrap resamples;
        seed: random seed; variant: "full" (default) or "simplified".

    Returns:
        :class:`SobolResult` with outputs ``k_c(u=...)``..., ``k_c mean``, ``theta*``.
    """
    names = tuple(names)
    for n in names:
        if n not in _GR:
            raise ValueError(f"names: {n!r} has no range in GLOBAL_RANGES")
    pts = zero_torque_points(params, u_c0, variant=_check_static_variant(variant))
    k = len(names)
    dtype = jnp.result_type(params.joint.J)
    X = saltelli_sample(jax.random.PRNGKey(seed), int(n_base), k, dtype)
    Y = _global_eval(params, X, jnp.asarray(pts[:, 0], dtype), names, variant)
    outs = [f"k_c(u_c0={u:g})" for u in np.atleast_1d(u_c0)] + ["k_c mean", "theta*"]
    return sobol_indices(np.asarray(Y), int(n_base), k, key=jax.random.PRNGKey(seed + 1), n_boot=n_boot,
                         names=names, outputs=outs)


def plot_sobol(res: SobolResult, output: int | str = 0):
    """Bar chart of first- and total-order indices with bootstrap CIs.  Returns a Figure."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    q = res.outputs.index(output) if isinstance(output, str) else output
    order = np.argsort(-res.ST[q])
    x = np.arange(len(order))
    fig, ax = plt.subplots(figsize=(max(5, 0.5 * len(order) + 2), 3.2))
    for off, S, ci, lab in ((-0.2, res.S1, res.S1_ci, "first order S1"), (0.2, res.ST, res.ST_ci, "total order ST")):
        v = S[q, order]
        err = np.abs(np.stack([v - ci[q, order, 0], ci[q, order, 1] - v]))
        ax.bar(x + off, v, 0.4, yerr=err, capsize=2, label=lab)
    ax.set_xticks(x, [res.names[i] for i in order], rotation=45, ha="right")
    ax.set_ylabel("Sobol index")
    ax.set_title(f"{res.outputs[q]}  (N = {res.n_base}, {res.n_eval} evaluations, 95 % bootstrap CI)")
    ax.axhline(0, color="k", lw=0.5)
    ax.legend()
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------
# tremor attenuation: sensitivity through simulations
# ---------------------------------------------------------------------------------------
def _no_muscle_amplitude(params, amplitude, frequency):
    """Steady amplitude [rad] of the linear passive joint J θ̈ + b_p θ̇ + k_p θ = A sin(ωt)."""
    jp = params.joint
    w = 2 * jnp.pi * frequency
    return amplitude / jnp.sqrt((jp.k_p - jp.J * w ** 2) ** 2 + (jp.b_p * w) ** 2)


def _harmonic_amplitude(x, t, frequency, t_start):
    w = (t >= t_start - 1e-12).astype(x.dtype)
    wt = 2 * jnp.pi * frequency * t
    Phi = jnp.stack([jnp.ones_like(t), jnp.sin(wt), jnp.cos(wt)], axis=1)
    G = (Phi * w[:, None]).T @ Phi
    c, a, b = jnp.linalg.solve(G, (Phi * w[:, None]).T @ x)
    return jnp.sqrt(a ** 2 + b ** 2)


@partial(jax.jit, static_argnames=("duration", "dt", "save_every", "n_buffer"))
def _attenuation_batch(pbatch, e_af, e_ae, amplitude, frequency, t_start, *, duration, dt, save_every, n_buffer):
    from .inputs import constant, make_inputs, sinusoid  # noqa: PLC0415
    from .simulate import simulate  # noqa: PLC0415

    def one(p, ef, ee):
        inp = make_inputs(p.n_muscles, e_af=constant(ef), e_ae=constant(ee), M_e=sinusoid(amplitude, frequency))
        tr = simulate(p, inp, duration=duration, dt=dt, save_every=save_every, n_buffer=n_buffer)
        A = _harmonic_amplitude(tr.theta, tr.t, frequency, t_start)
        return A / _no_muscle_amplitude(p, amplitude, frequency)

    return jax.vmap(one)(pbatch, e_af, e_ae)


def attenuation_sensitivity(params: Params, u_c0=(0.25, 0.5, 0.75), *, spec: ParamSpec | None = None,
                            rel_step: float = 0.01, amplitude: float = 0.2, frequency: float = 5.0,
                            duration: float = 1.5, t_transient: float = 0.9, dt: float = 2e-4,
                            save_every: int = 10) -> LocalSensitivity:
    """Normalised sensitivities of the tremor attenuation ratio at points of C0.

    The attenuation ratio is the steady amplitude of θ at the tremor frequency (least
    squares over t >= ``t_transient``) of the full model under M_e = A sin(2π f t) at
    constant co-activation f0(u_c0), divided by the steady amplitude of the passive joint
    without muscles (eq. (1) with M_mt = 0, linear: A / |k_p - J ω² + i b_p ω|; the
    exponential range-of-motion terms are negligible at these amplitudes).

    The derivative is a central difference in log-parameters (p e^{±h}), all 2 P + 1
    simulations of every point in ONE vmapped call.  Why not autodiff: the delayed
    stretch reflex switches on and off as the spindles cross their slack threshold
    every tremor cycle, and forward-mode trajectory sensitivities of the full model
    then grow without bound after ~0.3 s (checked against finite differences; without
    the reflex AD and FD agree), so a 1 % difference is the meaningful, smoothed
    sensitivity of a tremor amplitude.

    Args:
        params: unbatched :class:`Params`; u_c0: (K,) points on C0;
        spec: parameter handles (default: one per field, all muscles together, no
            geometry: ``parameter_spec(params, per_muscle=False, geometry=False)``
            minus the FES pulse fields, which direct excitation does not use).
        rel_step: h in log-parameters; amplitude [N·m], frequency [Hz]: tremor drive;
        duration, t_transient, dt [s]; save_every: output decimation.

    Returns:
        :class:`LocalSensitivity` with quantities ("attenuation",) (dimensionless
        ratio, < 1 = attenuated); ``dy_dlogp`` = p ∂(ratio)/∂p.
    """
    from .simulate import delay_steps  # noqa: PLC0415

    if spec is None:
        skip = {"i_rh", "p_ch", "x_mid", "x_slope", "k_ea_rise", "T_ea_rise", "k_ea_fall", "T_ea_fall"}
        fields = [f for f in MUSCLE_FIELDS + JOINT_FIELDS if f not in EXCLUDED_FIELDS and f not in skip
                  and f != "lmt_coef"]
        spec = parameter_spec(params, fields, per_muscle=False)
    if not (0 < rel_step < 0.5):
        raise ValueError(f"rel_step must lie in (0, 0.5), got {rel_step}")
    if not (0 <= t_transient < duration - 1.0 / frequency):
        raise ValueError("t_transient must leave at least one tremor period before the end of the simulation")
    u = np.atleast_1d(np.asarray(u_c0, dtype=float))
    pts = zero_torque_points(params, u)
    P, K = len(spec), len(u)
    dtype = jnp.result_type(params.joint.J)
    Z = np.concatenate([np.zeros((1, P)), rel_step * np.eye(P), -rel_step * np.eye(P)])  # (2P+1, P)
    pb = jax.vmap(lambda z: scale_params(params, spec, z))(jnp.asarray(Z, dtype))
    pb = jax.tree.map(lambda x: jnp.tile(x, (K,) + (1,) * (x.ndim - 1)), pb)  # (K (2P+1), ...)
    ef = jnp.asarray(np.repeat(pts[:, 0], 2 * P + 1), dtype)
    ee = jnp.asarray(np.repeat(pts[:, 1], 2 * P + 1), dtype)
    nb = int(delay_steps(params, dt).max())
    r = _attenuation_batch(pb, ef, ee, jnp.asarray(amplitude, dtype), jnp.asarray(frequency, dtype),
                           jnp.asarray(t_transient, dtype), duration=float(duration), dt=float(dt),
                           save_every=int(save_every), n_buffer=nb)
    r = np.asarray(r).reshape(K, 2 * P + 1)
    val = r[:, :1]
    jac = ((r[:, 1:P + 1] - r[:, P + 1:]) / (2 * rel_step))[:, None, :]
    good = np.all(np.isfinite(r), axis=1)
    return LocalSensitivity(pts, ("attenuation",), val, jac, _normalise(val, jac, good), spec.labels,
                            nominal_values(params, spec), np.where(good, 0, 3), u_c0=u)


# ---------------------------------------------------------------------------------------
# identifiability: Fisher information of tremor recording protocols
# ---------------------------------------------------------------------------------------
FIM_FIELDS = ("F0", "l_ts", "l_sh", "l_shft", "pe_xm", "se_sh", "eps0_se", "v_sh", "v_vm", "k_rfs", "k_rfd",
              "eps0_if", "T_act", "T_deact", "J", "k_p", "b_p")
# parameters that shape the low-frequency impedance (the k_c ranking of the local and
# global studies plus the joint's own terms); the protocol comparison is judged on these
IMPEDANCE_FIELDS = ("F0", "l_ts", "eps0_se", "se_sh", "l_sh", "k_p", "b_p", "J")


@dataclass(frozen=True)
class FisherProtocol:
    """A tremor recording protocol made of ``W`` windows of equal length.

    Each window starts at rest at the release equilibrium of its start co-activation
    and steps (20 ms linear ramp at ``t_step``) to its end co-activation while the
    sinusoidal tremor moment acts; the angular rate is recorded.  Arrays (W, 2):
    ``start``, ``end`` co-activations (e_af, e_ae).
    """

    name: str
    start: np.ndarray
    end: np.ndarray


def tremor_protocols(params: Params, *, levels=(0.25, 0.5, 0.75), step_level: float = 0.5, variant: str = "full"):
    """The protocols compared by :func:`compare_protocols` (3 windows each).

    * ``tremor only``: no co-contraction (three windows at rest);
    * ``tremor + co-contraction step``: the paper's Fig. 3 experiment, tremor then a
      co-contraction step to f0(``step_level``) (three such windows);
    * ``several co-contraction levels``: constant co-contraction at f0(u) for u in ``levels``;
    * ``co-contraction staircase``: steps 0 -> f0(levels[0]) -> f0(levels[1]) -> f0(levels[2]).

    Levels are arc lengths on the zero-torque curve of ``variant`` (so the wrist stays near θ = 0).
    """
    L = zero_torque_points(params, list(levels) + [step_level], variant=variant)
    z = np.zeros((3, 2))
    s = np.repeat(L[3:4], 3, 0)
    return [FisherProtocol("tremor only", z, z), FisherProtocol("tremor + co-contraction step", z, s),
            FisherProtocol("several co-contraction levels", L[:3], L[:3]),
            FisherProtocol("co-contraction staircase", np.concatenate([z[:1], L[:2]]), L[:3])]


@partial(jax.jit, static_argnames=("spec", "window", "dt", "save_every", "n_buffer", "mode", "variant"))
def _rate_jacobian(params, start, end, t_step, amplitude, frequency, spec, window, dt, save_every, n_buffer, mode,
                   variant="full"):
    from .inputs import make_inputs, sinusoid  # noqa: PLC0415
    from .simulate import simulate  # noqa: PLC0415

    def rate(z, s, e):
        p = scale_params(params, spec, z)
        ef = _step_signal(window, s[0], e[0], t_step)
        ee = _step_signal(window, s[1], e[1], t_step)
        inp = make_inputs(p.n_muscles, e_af=ef, e_ae=ee, M_e=sinusoid(amplitude, frequency))
        return simulate(p, inp, duration=window, dt=dt, save_every=save_every, n_buffer=n_buffer,
                        variant=variant).omega

    z0 = jnp.zeros(len(spec), start.dtype)
    jac = jax.jacfwd if mode == "fwd" else jax.jacrev
    return jax.vmap(lambda s, e: (rate(z0, s, e), jac(rate)(z0, s, e)))(start, end)


_RAMP = 0.02  # s, duration of the co-contraction step ramp


def _step_signal(window, start, end, t_step):
    """1-D Signal: ``start`` until ``t_step``, a linear ramp over 20 ms, then ``end`` (traceable)."""
    from .inputs import Signal  # noqa: PLC0415

    n = int(math.ceil(window / _RAMP)) + 2
    tg = jnp.arange(n, dtype=jnp.result_type(start)) * _RAMP
    v = jnp.where(tg <= t_step + 1e-12, start, end)[:, None]
    z = jnp.zeros((0, 1), v.dtype)
    # t0 and dt_s stay concrete (numpy): make_inputs compares the two channels' grids in Python
    return Signal(jnp.zeros((1,), v.dtype), z, z, z, v, np.asarray(0.0), np.asarray(_RAMP))


@dataclass(frozen=True)
class FisherResult:
    """Fisher information of one protocol (numpy).

    ``F``: (P, P) information in log-parameters (z = log p) from angular-rate samples
    with white noise ``noise_std`` [rad/s]; ``labels`` (P,); ``eigvals`` (P,)
    descending and ``eigvecs`` (P, P) (columns: parameter combinations, the
    identifiable ones have large eigenvalues); ``rel_std`` (P,): Cramér-Rao bound of
    each log-parameter's standard deviation (≈ relative std) with a weak log-normal
    prior of std ``prior_std`` (so unidentifiable parameters come out at ≈ prior_std
    instead of infinity); ``n_identifiable``: eigen-directions whose bound is below
    ``threshold`` (eigenvalue > 1/threshold²); ``n_samples``: recorded samples.
    """

    name: str
    labels: tuple
    F: np.ndarray
    eigvals: np.ndarray
    eigvecs: np.ndarray
    rel_std: np.ndarray
    n_identifiable: int
    n_samples: int
    noise_std: float
    prior_std: float

    def subset_score(self, names) -> dict:
        """Bounds for a subset of parameters: their rel. std and the D-optimality criterion.

        Returns dict: ``rel_std`` {name: value}, ``mean_log10_std`` (mean of log10 rel.
        std; lower is better), ``log_det`` (log det of the subset's posterior covariance;
        lower is better).
        """
        idx = [self.labels.index(n) for n in names]
        C = np.linalg.inv(self.F + np.eye(len(self.labels)) / self.prior_std ** 2)
        Cs = C[np.ix_(idx, idx)]
        return dict(rel_std={n: float(self.rel_std[i]) for n, i in zip(names, idx)},
                    mean_log10_std=float(np.mean(np.log10(self.rel_std[idx]))),
                    log_det=float(np.linalg.slogdet(Cs)[1]))


def fisher_information(params: Params, protocols, *, fields=FIM_FIELDS, window: float = 0.3,
                       t_step: float = 0.1, amplitude: float = 0.2, frequency: float = 5.0,
                       sampling_rate: float = 200.0, noise_std: float = 0.02, prior_std: float = 1.0,
                       threshold: float = 0.1, dt: float = 2e-4, mode: str = "fwd", variant: str = "full"):
    """Fisher information of angular-rate recordings under each protocol, in one call.

    The measurement is ω(t) (the paper's angular-rate sensor) sampled at
    ``sampling_rate`` with white Gaussian noise of std ``noise_std`` [rad/s] (the value
    used by :func:`wristjax.synthetic_recording`); F = Σ_windows Σ_k J_kᵀ J_k / σ²
    with J_k = ∂ω(t_k)/∂ log p by forward-mode autodiff through the simulation
    (every window of every protocol vmapped in one compiled call).  Windows are short
    (default 0.3 s, 1.5 tremor cycles) because trajectory derivatives of the full model
    with its reflex thresholds are reliable only over a few tremor cycles (see
    :func:`attenuation_sensitivity`); each window starts at the release equilibrium.

    Args:
        params: unbatched :class:`Params`; protocols: list of :class:`FisherProtocol`
            (e.g. :func:`tremor_protocols`), all with the same number of windows;
        fields: parameter fields (one handle per field, every muscle together);
        window, t_step [s]; amplitude [N·m], frequency [Hz] of the tremor moment;
        sampling_rate [Hz] (must divide 1/dt); noise_std [rad/s]; prior_std: std of the
        weak log-normal prior used for the bounds; threshold: rel. std below which an
        eigen-direction counts as identifiable; dt [s]; mode: "fwd" or "rev";
        variant: model variant simulated ("full" or "simplified").

    Returns:
        list of :class:`FisherResult`, one per protocol.
    """
    from .simulate import delay_steps  # noqa: PLC0415

    se = 1.0 / (sampling_rate * dt)
    if abs(se - round(se)) > 1e-6 or round(se) < 1:
        raise ValueError(f"sampling_rate = {sampling_rate} Hz must divide 1/dt = {1 / dt} Hz")
    if noise_std <= 0 or prior_std <= 0:
        raise ValueError("noise_std and prior_std must be > 0")
    if not protocols:
        raise ValueError("protocols must be a non-empty list")
    if mode not in ("fwd", "rev"):
        raise ValueError(f"mode must be 'fwd' or 'rev', got {mode!r}")
    W = len(protocols[0].start)
    if any(len(p.start) != W or len(p.end) != W for p in protocols):
        raise ValueError("protocols: every protocol must have the same number of windows")
    spec = parameter_spec(params, list(fields), per_muscle=False)
    dtype = jnp.result_type(params.joint.J)
    start = jnp.asarray(np.concatenate([p.start for p in protocols]), dtype)
    end = jnp.asarray(np.concatenate([p.end for p in protocols]), dtype)
    nb = int(delay_steps(params, dt).max())
    _, J = _rate_jacobian(params, start, end, jnp.asarray(t_step, dtype), jnp.asarray(amplitude, dtype),
                          jnp.asarray(frequency, dtype), spec, float(window), float(dt), int(round(se)), nb, mode,
                          _check_static_variant(variant))
    J = np.asarray(J)[:, 1:, :]  # (n_windows, T, P); drop t = 0 (no information: ω(0) = 0)
    if not np.all(np.isfinite(J)):
        raise FloatingPointError("fisher_information: non-finite trajectory sensitivities")
    out = []
    for i, pr in enumerate(protocols):
        Jp = J[i * W:(i + 1) * W].reshape(-1, len(spec))
        F = Jp.T @ Jp / noise_std ** 2
        w, V = np.linalg.eigh(F)
        w, V = w[::-1], V[:, ::-1]
        C = np.linalg.inv(F + np.eye(len(spec)) / prior_std ** 2)
        out.append(FisherResult(pr.name, spec.labels, F, w, V, np.sqrt(np.diag(C)),
                                int(np.sum(w > 1.0 / threshold ** 2)), Jp.shape[0], float(noise_std),
                                float(prior_std)))
    return out


def compare_protocols(results, impedance=IMPEDANCE_FIELDS):
    """Rank protocols by how well they identify the impedance-relevant parameters.

    Args:
        results: list of :class:`FisherResult` (from :func:`fisher_information`);
        impedance: parameter labels the comparison is judged on.

    Returns:
        list of dicts sorted best first: ``protocol``, ``mean_log10_std``, ``log_det``,
        ``n_identifiable`` and ``rel_std`` per impedance parameter.
    """
    rows = []
    for r in results:
        s = r.subset_score(impedance)
        rows.append(dict(protocol=r.name, n_identifiable=r.n_identifiable, **s))
    return sorted(rows, key=lambda d: d["log_det"])


def plot_fisher(results, impedance=IMPEDANCE_FIELDS):
    """Two panels: eigenvalue spectra of F per protocol, and the CRLB (rel. std) of
    every parameter per protocol (impedance parameters in bold).  Returns a Figure."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 3.8))
    for r in results:
        a1.semilogy(np.arange(1, len(r.eigvals) + 1), np.maximum(r.eigvals, 1e-12), "o-", ms=3, label=r.name)
    a1.axhline(1.0 / 0.1 ** 2, color="k", ls=":", lw=0.8)
    a1.set_xlabel("eigen-direction")
    a1.set_ylabel("Fisher eigenvalue (log-parameters)")
    a1.set_title("identifiable combinations: above the dotted line (rel. std < 10 %)", fontsize=9)
    a1.legend(fontsize=7)
    labels = results[0].labels
    x = np.arange(len(labels))
    wdt = 0.8 / len(results)
    for i, r in enumerate(results):
        a2.bar(x + (i - (len(results) - 1) / 2) * wdt, r.rel_std, wdt, label=r.name)
    a2.set_yscale("log")
    a2.set_xticks(x, labels, rotation=60, ha="right")
    for t in a2.get_xticklabels():
        if t.get_text() in impedance:
            t.set_fontweight("bold")
    a2.set_ylabel("Cramér-Rao bound of std(log p)")
    a2.axhline(results[0].prior_std, color="k", ls=":", lw=0.8)
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------
# the whole study (the `wristjax run` stage and the numbers)
# ---------------------------------------------------------------------------------------
def run_study(params: Params, out_dir, *, quick: bool = False, parts=("local", "global", "attenuation", "fisher"),
              log=print) -> list[str]:
    """Run the sensitivity studies and write tables, figures and a JSON summary to ``out_dir``.

    Full size: local sensitivities of k_c along C0 (11 points, every parameter of every
    muscle incl. geometry) and on a 7 x 7 co-activation grid, Sobol indices
    (N = 256 over :data:`STATIC_GLOBAL_NAMES`), attenuation sensitivities at
    u_c0 = 0.25, 0.5, 0.75 and the Fisher-information protocol comparison.
    ``quick=True`` shrinks every study to smoke-test size.

    Returns:
        summary lines (top five parameters for k_c, protocol ranking).
    """
    import time  # noqa: PLC0415
    from pathlib import Path  # noqa: PLC0415

    from .io import save_figure, write_csv, write_json  # noqa: PLC0415

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary, js = [], {}

    def rows_json(rows):
        return [dict(r) for r in rows]

    if "local" in parts:
        t0 = time.time()
        u = np.linspace(0.0, 1.0, 3 if quick else 11)
        spec = parameter_spec(params, ["F0", "l_ts", "eps0_se", "k_p"]) if quick else parameter_spec(params)
        loc = zero_torque_sensitivity(params, u, spec=spec)
        rows = ranked_table(loc, "k_c", top=10)
        (out / "local_kc_c0.md").write_text(ranked_table_markdown(rows) + "\n")
        save_figure(plot_sensitivity_heatmap(loc, "k_c", top=12), out / "local_kc_c0.png")
        write_csv(out / "local_kc_c0.csv", {"u_c0": np.repeat(u, len(spec)),
                                             "param_index": np.tile(np.arange(len(spec)), len(u)),
                                             "S": loc.S[:, 1, :], "p_dy_dp": loc.dy_dlogp[:, 1, :]},
                  header_comment="normalised sensitivity of k_c along C0; parameter labels in local_labels.json")
        write_json(out / "local_labels.json", list(spec.labels))
        js["local_kc_c0"] = rows_json(rows)
        js["kc_c0"] = dict(u_c0=u.tolist(), k_c=loc.values[:, 1].tolist(), e_af=loc.points[:, 0].tolist(),
                           e_ae=loc.points[:, 1].tolist())
        summary.append("local k_c along C0, top five: " + ", ".join(
            f"{r['parameter']} (RMS S = {r['rms']:.2f})" for r in rows[:5]))
        # shared-field view: one handle per field (all muscles together), no geometry
        sspec = parameter_spec(params, ["F0", "l_ts", "eps0_se"], per_muscle=False) if quick else \
            parameter_spec(params, per_muscle=False, geometry=False)
        sloc = zero_torque_sensitivity(params, u, spec=sspec)
        srows = ranked_table(sloc, "k_c", top=10)
        (out / "local_kc_c0_shared.md").write_text(ranked_table_markdown(srows) + "\n")
        js["local_kc_c0_shared"] = rows_json(srows)
        summary.append("local k_c along C0 (fields shared by all muscles), top five: " + ", ".join(
            f"{r['parameter']} ({r['rms']:.2f})" for r in srows[:5]))
        n = 3 if quick else 7
        e = np.linspace(0.05, 0.95, n)
        grid = np.stack(np.meshgrid(e, e, indexing="ij"), -1).reshape(-1, 2)
        g = local_sensitivity(params, grid, spec=sspec)
        grows = ranked_table(g, "k_c", top=8)
        (out / "local_kc_grid.md").write_text(ranked_table_markdown(grows) + "\n")
        save_figure(plot_sensitivity_heatmap(g, "k_c", top=8, grid_shape=(n, n)), out / "local_kc_grid.png")
        save_figure(plot_sensitivity_heatmap(g, "theta", top=8, grid_shape=(n, n), normalised=False),
                    out / "local_theta_grid.png")
        js["local_kc_grid"] = rows_json(grows)
        js["local_theta_grid"] = rows_json(ranked_table(g, "theta", top=8, normalised=False))
        log(f"local sensitivity done in {time.time() - t0:.1f} s")

    if "global" in parts:
        t0 = time.time()
        names = ("F0", "l_ts", "eps0_se", "se_sh") if quick else STATIC_GLOBAL_NAMES
        sob = global_sensitivity(params, names=names, n_base=8 if quick else 1024, n_boot=50 if quick else 500)
        for q, o in enumerate(sob.outputs):
            save_figure(plot_sobol(sob, q), out / f"sobol_{q}.png")
        js["sobol"] = {o: sob.ranking(o) for o in sob.outputs}
        js["sobol_meta"] = dict(n_base=sob.n_base, n_eval=sob.n_eval, n_dropped=sob.n_dropped,
                                mean=sob.mean.tolist(), var=sob.var.tolist())
        top = sob.ranking("k_c mean")[:5]
        summary.append(f"global (Sobol, N = {sob.n_base}, {sob.n_eval} evaluations) k_c mean along C0, top five by "
                       "ST: " + ", ".join(f"{r['parameter']} (ST = {r['ST']:.2f} [{r['ST_ci'][0]:.2f}, "
                                          f"{r['ST_ci'][1]:.2f}], S1 = {r['S1']:.2f})" for r in top))
        log(f"global sensitivity done in {time.time() - t0:.1f} s")

    if "attenuation" in parts:
        t0 = time.time()
        skip = {"i_rh", "p_ch", "x_mid", "x_slope", "k_ea_rise", "T_ea_rise", "k_ea_fall", "T_ea_fall"}
        fields = ["F0", "l_ts", "J", "b_p"] if quick else [
            f for f in MUSCLE_FIELDS + JOINT_FIELDS if f not in EXCLUDED_FIELDS and f not in skip and f != "lmt_coef"]
        aspec = parameter_spec(params, fields, per_muscle=False)
        att = attenuation_sensitivity(params, (0.5,) if quick else (0.25, 0.5, 0.75), spec=aspec,
                                      duration=0.6 if quick else 1.5, t_transient=0.3 if quick else 0.9)
        arows = ranked_table(att, "attenuation", top=10)
        (out / "attenuation.md").write_text(ranked_table_markdown(arows) + "\n")
        save_figure(plot_sensitivity_heatmap(att, "attenuation", top=10), out / "attenuation.png")
        js["attenuation"] = dict(values=att.values[:, 0].tolist(), u_c0=list(att.u_c0), top=rows_json(arows))
        summary.append("attenuation ratio along C0: " + ", ".join(f"{v:.3f}" for v in att.values[:, 0])
                       + "; top five: " + ", ".join(f"{r['parameter']} ({r['rms']:.2f})" for r in arows[:5]))
        log(f"attenuation sensitivity done in {time.time() - t0:.1f} s")

    if "fisher" in parts:
        t0 = time.time()
        fields = IMPEDANCE_FIELDS + ("k_rfs",) if quick else FIM_FIELDS
        fim = fisher_information(params, tremor_protocols(params), fields=fields, window=0.1 if quick else 0.3)
        ranking = compare_protocols(fim)
        save_figure(plot_fisher(fim), out / "fisher.png")
        js["fisher"] = ranking
        js["fisher_eigen"] = {r.name: dict(eigvals=r.eigvals.tolist(), rel_std=dict(zip(r.labels, r.rel_std.tolist())),
                                           top_direction=dict(zip(r.labels, r.eigvecs[:, 0].tolist())))
                              for r in fim}
        summary.append("protocols, best first (log det of the impedance parameters' covariance): " + "; ".join(
            f"{r['protocol']} ({r['log_det']:.1f}, {r['n_identifiable']} identifiable directions)" for r in ranking))
        log(f"Fisher information done in {time.time() - t0:.1f} s")

    js["summary"] = summary
    write_json(out / "summary.json", js)
    return summary
