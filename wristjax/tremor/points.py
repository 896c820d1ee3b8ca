"""Tremor simulations at constant co-activation on the zero-torque curve: one point, one batch.

The co-contraction is a constant pair of FES excitations (e_af, e_ae), by default on the
zero-torque curve C0 (MODEL.md §6), so the wrist trembles about θ = 0.  Every tremor batch in the
library (attenuation maps, the mechanism study, the attenuation sensitivity) runs
:func:`tremor_point` under ``vmap``.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..inputs import constant, make_inputs, sinusoid
from ..model import channel_to_muscles
from ..params import Params
from ..dynamics import delay_steps, simulate
from ..statics.release import release_equilibrium
from ..statics.zero_torque import zero_torque_curve
from ..trajectory import DEFAULT_DT
from .metrics import tremor_metrics

__all__ = ["co_contraction_curve", "curve_at", "n_buffer", "tremor_point", "simulate_point", "batched_points"]


def co_contraction_curve(params: Params, n: int = 101, *, u_h=None) -> dict:
    """The zero-torque curve C0, f0(u_c0) by normalised arc length, and k_c along it.

    The valid points of :func:`wristjax.statics.zero_torque_curve` as numpy arrays.

    Returns:
        dict of numpy arrays: ``u_c0``, ``e_af``, ``e_ae``, ``k_c`` [N·m/rad]; ``source`` (the
        implementation, for the records) and ``curve`` (the :class:`ZeroTorqueCurve`).

    Raises:
        ValueError: fewer than two valid points of C0 in the unit square.
    """
    c = zero_torque_curve(params, n=n, u_h=u_h)
    valid = np.asarray(c.valid, bool)
    if valid.sum() < 2:
        raise ValueError("the zero-torque curve has fewer than 2 points inside the unit square for these params")
    out = {k: np.asarray(getattr(c, k))[valid] for k in ("u_c0", "e_af", "e_ae", "k_c")}
    return dict(out, source="wristjax.statics.zero_torque_curve", curve=c)


def curve_at(curve, u):
    """(e_af, e_ae, k_c) at u_c0 by linear interpolation along the curve (numpy)."""
    u = np.asarray(u, float)
    if np.any(u < 0) or np.any(u > 1):
        raise ValueError(f"u_c0 must be in [0, 1], got range [{u.min()}, {u.max()}]")
    return (np.interp(u, curve["u_c0"], curve["e_af"]), np.interp(u, curve["u_c0"], curve["e_ae"]),
            np.interp(u, curve["u_c0"], curve["k_c"]))


def n_buffer(params, dt):
    """Ring-buffer length [steps] for the longest reflex delay of ``params`` at step ``dt``."""
    return int(delay_steps(params, dt).max())


@partial(jax.jit, static_argnames=("variant", "duration", "dt", "save_every", "n_buffer", "vectorize"))
def tremor_point(params, e_af, e_ae, amplitude, frequency, k_c, t_start, *, variant, duration, dt, save_every,
                 n_buffer, vectorize="muscles"):
    """One tremor simulation at constant co-activation and its metrics (the building block of every
    tremor batch: the maps, the mechanism study, the attenuation sensitivity).

    Args:
        params: (possibly traced) :class:`~wristjax.params.Params`; e_af, e_ae, amplitude [N·m],
        frequency [Hz], k_c [N·m/rad] (used by "reduced"), t_start [s]: scalars.
        variant, duration [s], dt [s], save_every, n_buffer: static.
        vectorize: static, passed to :func:`wristjax.simulate`; every batch of points in the
            library (under ``vmap``) uses ``"batch"``.

    Returns:
        (:class:`TremorMetrics`, ok (finite and inside the range of motion), release-equilibrium
        status of the co-activation (0 = converged; 0 for "reduced")).
    """
    M = params.n_muscles
    inp = make_inputs(M, e_af=constant(e_af), e_ae=constant(e_ae), M_e=sinusoid(amplitude, frequency))
    if variant == "reduced":
        tr = simulate(params, inp, duration=duration, dt=dt, variant="reduced", reduced_stiffness=k_c,
                      save_every=save_every)
        status = jnp.zeros((), jnp.int32)
    else:
        tr = simulate(params, inp, duration=duration, dt=dt, variant=variant, save_every=save_every,
                      n_buffer=n_buffer, vectorize=vectorize)
        e = channel_to_muscles(params, jnp.stack([e_af, e_ae]))
        _, _, status = release_equilibrium(params, e, jnp.zeros((M,), e.dtype), 0.0, variant)
    m = tremor_metrics(tr.t, tr.theta, tr.omega, frequency, t_start=t_start)
    ok = tr.finite & ~tr.left_range(params) & jnp.isfinite(m.theta_amplitude)
    return m, ok, status


def simulate_point(params: Params, *, e_af, e_ae, amplitude, frequency, variant: str = "full", k_c=0.0,
                   duration: float = 2.0, t_transient: float = 1.0, dt: float = DEFAULT_DT,
                   save_every: int = 10):
    """One tremor simulation and its metrics (the building block of :func:`attenuation_map`).

    Args:
        params; e_af, e_ae: constant co-activation; amplitude [N·m], frequency [Hz] of the
        sinusoidal tremor; variant: "full", "simplified", "no_muscle" or "reduced" (uses
        ``k_c`` [N·m/rad]); duration [s]; t_transient [s]; dt [s]; save_every.

    Returns:
        (:class:`TremorMetrics`, ok flag (finite and inside the range of motion),
        release-equilibrium status of the co-activation (0 = converged)).
    """
    dtype = jnp.result_type(params.joint.J)
    a = [jnp.asarray(v, dtype) for v in (e_af, e_ae, amplitude, frequency, k_c, t_transient)]
    return tremor_point(params, *a, variant=variant, duration=float(duration), dt=float(dt), save_every=int(save_every),
                  n_buffer=n_buffer(params, dt))


@partial(jax.jit, static_argnames=("variant", "duration", "dt", "save_every", "n_buffer", "batch_size"))
def _run_batch(params, xs, t_start, *, variant, duration, dt, save_every, n_buffer, batch_size):
    def g(x):
        return tremor_point(params, *x, t_start, variant=variant, duration=duration, dt=dt, save_every=save_every,
                            n_buffer=n_buffer, vectorize="batch")

    if batch_size is None or batch_size >= xs[0].shape[0]:
        return jax.vmap(g)(xs)
    return jax.lax.map(g, xs, batch_size=int(batch_size))


def batched_points(params, variant, e_af, e_ae, amp, freq, k_c, t_start, *, duration, dt, save_every,
                   batch_size=None):
    """All points of a flat batch in one compiled call (lax.map over vmapped chunks of ``batch_size``).

    Args:
        params; variant; e_af, e_ae, amp [N·m], freq [Hz], k_c [N·m/rad]: (B,) arrays; t_start [s];
        duration, dt [s], save_every, batch_size: static.

    Returns:
        (TremorMetrics of (B,) arrays, ok (B,), status (B,)) - see :func:`tremor_point`.  The compiled
        call is cached: a second batch of the same size and options does not compile again.
    """
    dtype = jnp.result_type(params.joint.J)
    xs = tuple(jnp.asarray(np.asarray(v, float), dtype) for v in (e_af, e_ae, amp, freq, k_c))
    return _run_batch(params, xs, jnp.asarray(t_start, dtype), variant=variant, duration=float(duration),
                      dt=float(dt), save_every=int(save_every), n_buffer=n_buffer(params, dt),
                      batch_size=None if batch_size is None else int(batch_size))
