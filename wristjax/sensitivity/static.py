"""Local sensitivities of the static quantities: θ*, k_c and the joint stiffness (exact derivatives).

Normalised sensitivities ``S = (p / y) ∂y/∂p`` of the equilibrium angle θ* (the implicitly
differentiated release equilibrium, :func:`wristjax.statics.release_equilibrium`), the muscles'
low-frequency stiffness k_c (MODEL.md §6; itself a derivative of the nested steady-state solves,
so ∂k_c/∂p is a second derivative through the implicit-function rule of :mod:`wristjax.solvers`)
and the total joint stiffness, over a co-activation grid or along the zero-torque curve C0.  The
Jacobian is taken with respect to log-parameters (p = p₀ e^z, so ∂y/∂z = p ∂y/∂p) with
``jax.jacrev`` when there are more parameters than outputs and ``jax.jacfwd`` otherwise.

Conventions: S is dimensionless; where |y| is tiny (θ* on C0 is 0 by construction) S is NaN and
the semi-normalised ``p ∂y/∂p`` (unit of y) is the meaningful number.  Parameters whose default
is 0 (``u_gamma``, ``elevation``) have S = 0 by definition.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..handles import ParamSpec, nominal_values, parameter_spec, scale_params
from ..model import MUSCLE_VARIANTS, channel_to_muscles, check_variant
from ..params import Params
from ..statics.release import CONVERGED, release_equilibrium
from ..statics.stiffness import point_stiffness
from ..statics.zero_torque import f0, stiffness_on_c0, zero_torque_curve

__all__ = ["STATIC_QUANTITIES", "static_quantities", "zero_torque_points", "zero_torque_stiffness",
           "LocalSensitivity", "local_sensitivity", "zero_torque_sensitivity", "ranked_table", "ranked_table_markdown",
           "normalise", "c0_values"]

STATIC_QUANTITIES = ("theta", "k_c", "k_joint")


def static_quantities(params: Params, coactivation, u_h=None, M_e=0.0, variant: str = "full"):
    """θ*, k_c and total joint stiffness at one co-activation (MODEL.md §6).

    Args:
        params: unbatched :class:`Params`.
        coactivation: (2,) FES excitations (e_af, e_ae) in [0, 1].
        u_h: (M,) descending drive (default 0).
        M_e: external moment [N·m].
        variant: "full" (default) or "simplified" (rigid tendon, no reflex).

    Returns:
        (values (3,) = [θ* [rad], k_c [N·m/rad], k_joint [N·m/rad]], status int).
        θ* from :func:`~wristjax.statics.release_equilibrium`, k_c and k_joint from
        :func:`~wristjax.statics.point_stiffness` at θ*.  Status codes of
        :mod:`wristjax.statics.release`.  Differentiable in ``params``.
    """
    c = jnp.asarray(coactivation)
    e_a = channel_to_muscles(params, c)
    if u_h is None:
        u_h = jnp.zeros_like(e_a)
    theta, _, status = release_equilibrium(params, e_a, u_h, M_e, check_variant(variant, MUSCLE_VARIANTS))
    k = point_stiffness(params, theta, e_a, u_h, M_e, variant)
    return jnp.stack([theta, k["k_c"], k["k_total"]]), status


def c0_values(params, e_af, u_h, variant):
    """[e_ae, k_c, k_joint] at the point of C0 with this e_af, and its validity."""
    k = stiffness_on_c0(params, e_af, u_h=u_h, variant=variant)
    return jnp.stack([k["e_ae"], k["k_c"], k["k_total"]]), k["valid"]


def zero_torque_points(params: Params, u_c0, n_dense: int = 41, variant: str = "full"):
    """Points f0(u_c0) of the zero-torque curve C0 (:func:`wristjax.statics.zero_torque_curve`).

    Args:
        params: unbatched :class:`Params`; u_c0: (K,) values in [0, 1];
        n_dense: points on the curve; variant: "full" or "simplified".

    Returns:
        numpy (K, 2) array of (e_af, e_ae).

    Raises:
        ValueError: ``u_c0`` outside [0, 1], or C0 does not cross the unit square.
    """
    u = np.atleast_1d(np.asarray(u_c0, dtype=float))
    if np.any(~np.isfinite(u)) or np.any(u < 0) or np.any(u > 1):
        raise ValueError(f"u_c0 must lie in [0, 1], got {u}")
    curve = zero_torque_curve(params, int(n_dense), variant=check_variant(variant, MUSCLE_VARIANTS))
    if not bool(curve.exists):
        raise ValueError("zero_torque_points: the zero-torque curve does not cross the unit square")
    e_af, e_ae = f0(curve, jnp.asarray(u))
    return np.stack([np.asarray(e_af), np.asarray(e_ae)], 1)


@partial(jax.jit, static_argnames=("variant",))
def _c0_stiffness(params, e_af, variant):
    uh = jnp.zeros((params.n_muscles,), e_af.dtype)
    return jax.vmap(lambda e: c0_values(params, e, uh, variant))(e_af)


def zero_torque_stiffness(params: Params, u_c0, n_dense: int = 41, variant: str = "full") -> dict:
    """k_c and the total joint stiffness along the zero-torque curve, in one batched call.

    Args:
        params: unbatched :class:`Params`; u_c0: (K,) arc lengths in [0, 1];
        n_dense: points of C0 (:func:`zero_torque_points`);
        variant: "full" or "simplified" (C0 and k_c of that variant).

    Returns:
        dict of numpy (K,) arrays: ``u_c0``, ``e_af``, ``e_ae`` (f0(u_c0), e_ae re-solved at e_af),
        ``k_c`` and ``k_joint`` [N·m/rad] at θ = 0 with the muscles at steady state, ``valid``.
    """
    u = np.atleast_1d(np.asarray(u_c0, dtype=float))
    pts = zero_torque_points(params, u, n_dense, variant)
    vals, ok = _c0_stiffness(params, jnp.asarray(pts[:, 0], jnp.result_type(params.joint.J)), variant)
    vals = np.asarray(vals)
    return dict(u_c0=u, e_af=pts[:, 0], e_ae=vals[:, 0], k_c=vals[:, 1], k_joint=vals[:, 2], valid=np.asarray(ok))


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
            y, ok = c0_values(scale_params(params, spec, z), e, u_h, variant)
            return y, (y, ok)
        jac, (val, ok) = _jac(f, len(spec), 3, mode)(jnp.zeros(len(spec), e_af.dtype))
        return val, jac, ok
    return jax.vmap(one)(e_af)


def normalise(values, jac, good):
    """S = jac / values where |values| is not tiny and the point is good, else NaN."""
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
    variant = check_variant(variant, MUSCLE_VARIANTS)
    val, jac, status = _local_grid(params, jnp.asarray(c, dtype), uh, spec, mode, variant)
    val, jac, status = np.asarray(val), np.asarray(jac), np.asarray(status)
    good = status == CONVERGED
    return LocalSensitivity(c, STATIC_QUANTITIES, val, jac, normalise(val, jac, good), spec.labels,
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
        n_dense: points of C0; variant: "full" (default) or "simplified".

    Returns:
        :class:`LocalSensitivity` with quantities ("e_ae", "k_c", "k_joint") and ``u_c0``;
        status 0 where the zero-torque point exists, 3 otherwise.
    """
    u = np.linspace(0.0, 1.0, 11) if u_c0 is None else np.atleast_1d(np.asarray(u_c0, dtype=float))
    pts = zero_torque_points(params, u, n_dense, variant)
    spec = spec or parameter_spec(params)
    dtype = jnp.result_type(params.joint.J)
    uh = jnp.zeros((params.n_muscles,), dtype)
    variant = check_variant(variant, MUSCLE_VARIANTS)
    val, jac, ok = _local_c0(params, jnp.asarray(pts[:, 0], dtype), uh, spec, mode, variant)
    val, jac, ok = np.asarray(val), np.asarray(jac), np.asarray(ok)
    pts = np.stack([pts[:, 0], val[:, 0]], 1)
    status = np.where(ok, 0, 3)
    return LocalSensitivity(pts, ("e_ae", "k_c", "k_joint"), val, jac, normalise(val, jac, ok), spec.labels,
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
