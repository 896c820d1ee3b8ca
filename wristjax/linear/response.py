"""Responses of a :class:`~wristjax.linear.system.LinearSystem`.

Δ(s), H(f), the statistical reflex and the joint impedance (package docstring).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax.scipy.special import ndtr

from .system import LinearSystem

# ---------------------------------------------------------------------------------------
# frequency response and impedance
# ---------------------------------------------------------------------------------------
def characteristic_matrix(lin: LinearSystem, s):
    """Δ(s) = s I - A0 - B_d diag(e^{-s τ}) G for one (unbatched) system; s complex [1/s]."""
    n = lin.A0.shape[-1]
    E = jnp.exp(-s * lin.tau)
    return s * jnp.eye(n, dtype=E.dtype) - lin.A0 - (lin.B_d * E[None, :]) @ lin.G


def _response_one(lin, s):
    x = jnp.linalg.solve(characteristic_matrix(lin, s), lin.b.astype(s.dtype))
    return x[0], x[1]


def frequency_response(lin: LinearSystem, frequencies):
    """Frequency response from the tremor moment M_e to θ and ω on any frequency grid.

    Args:
        lin: :class:`LinearSystem` of any batch shape ``B``.
        frequencies: (F,) [Hz] (f = 0 gives the static response).

    Returns:
        dict with complex arrays of shape ``B + (F,)``: ``theta`` H_θ(j2πf) [rad/(N·m)] and
        ``omega`` H_ω = j2πf H_θ [rad/(s·N·m)] (|H| amplitude, angle = phase of the response
        relative to the drive: M_e = A sin(2πft) gives θ = A |H_θ| sin(2πft + arg H_θ)).
    """
    f = jnp.asarray(frequencies)
    s = 2j * jnp.pi * f.astype(jnp.result_type(f.dtype, jnp.complex64))
    batch = lin.theta.shape
    flat = jax.tree.map(lambda v: v.reshape((-1,) + v.shape[len(batch):]), lin)
    th, om = jax.vmap(lambda L: jax.vmap(lambda ss: _response_one(L, ss))(s))(flat)
    return dict(theta=th.reshape(batch + f.shape), omega=om.reshape(batch + f.shape))


def _statistical_reflex_one(lin, s, wS, n_iter):
    Gl = lin.G_lin
    b = lin.b.astype(s.dtype)
    tiny = jnp.asarray(1e-30, lin.z_rf.dtype)

    def sigma(G):
        L = dataclasses.replace(lin, G=G)
        # (F, n) in chunks: under a vmap over many systems (prescribe's draws) a full (F, n, n) batch is GBs
        X = jax.lax.map(lambda ss: jnp.linalg.solve(characteristic_matrix(L, ss), b), s, batch_size=128)
        Hz = X @ Gl.T.astype(s.dtype)  # (F, M): the reflex argument's response per unit M_e
        return jnp.sqrt(jnp.sum(wS[:, None] * jnp.abs(Hz) ** 2, axis=0) + tiny)

    G = 0.5 * Gl
    w = jnp.full(lin.z_rf.shape, 0.5, lin.z_rf.dtype)
    sz = jnp.ones_like(w)
    for _ in range(int(n_iter)):
        sz = sigma(G)
        w = ndtr(lin.z_rf / sz)
        G = w[:, None] * Gl
    return G, w, sz


def statistical_reflex(lin: LinearSystem, frequencies, drive_psd_values, *, n_iter: int = 2):
    """The stretch reflex's threshold linearised for a Gaussian random drive (random-input describing function).

    At rest a spindle sits near its threshold (a passive spindle turns taut at l_m = 1, MODEL.md §8), and
    the reflex u = max(z, 0) of its argument z = k_rfs ε_if + k_rfd ε̇_if (0 while slack) switches on and
    off with the tremor.  :func:`linearise` takes the one-sided slopes at the rest point, so its gain
    jumps (0, ½ or 1 × ∂z/∂x) as a parameter moves the rest state across the threshold, and a likelihood
    built on it is discontinuous there.  For a Gaussian z with mean z* and standard deviation σ_z the
    best linear gain (Booton's statistical linearisation) is E[∂u/∂z] = Φ(z*/σ_z): this replaces G by
    Φ(z*/σ_z) ∂z/∂x, muscle by muscle, with σ_z² = ∫ |∂z/∂x · X(f)|² S(f) df the variance of z under
    the drive (X the state response per unit M_e), iterated ``n_iter`` times from the gain ½ (a fixed
    start, so the result is smooth in every parameter).  Approximations: the spindle's slack mask is
    taken as part of the clip (z < 0 for a slack spindle at rest); the mean shift of a rectified reflex
    and the other kinks' weights are not changed (A0 keeps :func:`linearise`'s averages).  Far above
    threshold Φ → 1 and far below Φ → 0: the same G as :func:`linearise`.

    Args:
        lin: :class:`LinearSystem` of any batch shape ``B`` (variants without spindles are returned
            with G = 0, as they are).
        frequencies: (F,) uniform grid [Hz] covering the drive's spectrum (e.g. 0 to 50 Hz).
        drive_psd_values: (F,) one-sided PSD of the tremor moment on that grid [(N·m)²/Hz].
        n_iter: fixed-point iterations (static int >= 1).

    Returns:
        (LinearSystem with the new ``G``, dict ``weight`` Φ(z*/σ_z) ``B + (M,)``, ``sigma_z`` ``B + (M,)``).
    """
    f = jnp.asarray(frequencies)
    Sf = jnp.asarray(drive_psd_values)
    if f.ndim != 1 or Sf.shape != f.shape:
        raise ValueError(f"frequencies and drive_psd_values must be one (F,) grid, got {f.shape} and {Sf.shape}")
    if not (isinstance(n_iter, int) and n_iter >= 1):
        raise ValueError(f"n_iter must be an int >= 1, got {n_iter!r}")
    df = (f[-1] - f[0]) / (f.shape[0] - 1)
    wS = Sf * df * jnp.ones_like(f).at[0].set(0.5).at[-1].set(0.5)  # trapezoid weights × S
    s = 2j * jnp.pi * f.astype(jnp.result_type(f.dtype, jnp.complex64))
    batch = lin.theta.shape
    flat = jax.tree.map(lambda v: v.reshape((-1,) + v.shape[len(batch):]), lin)
    G, w, sz = jax.vmap(lambda L: _statistical_reflex_one(L, s, wS, n_iter))(flat)
    out = dataclasses.replace(lin, G=G.reshape(lin.G.shape))
    return out, dict(weight=w.reshape(lin.z_rf.shape), sigma_z=sz.reshape(lin.z_rf.shape))


def joint_impedance(lin: LinearSystem, frequencies):
    """Joint impedance Z(f) = M_e/θ = 1/H_θ and its split into stiffness and damping.

    Args:
        lin: :class:`LinearSystem` (batch ``B``); frequencies: (F,) [Hz].

    Returns:
        dict of arrays ``B + (F,)``: ``Z`` (complex) [N·m/rad], ``stiffness`` K(f) = Re Z +
        J (2πf)² [N·m/rad] (inertia removed), ``damping`` B(f) = Im Z / (2πf) [N·m·s/rad]
        (NaN at f = 0), ``H_theta``, ``H_omega``; and ``J`` [kg m²] (shape ``B``).
    """
    f = jnp.asarray(frequencies)
    H = frequency_response(lin, f)
    Z = 1.0 / H["theta"]
    w = 2 * jnp.pi * f
    J = lin.J[..., None]
    K = jnp.real(Z) + J * w**2
    Bv = jnp.where(w > 0, jnp.imag(Z) / jnp.where(w > 0, w, 1.0), jnp.nan)
    return dict(Z=Z, stiffness=K, damping=Bv, H_theta=H["theta"], H_omega=H["omega"], J=lin.J)
