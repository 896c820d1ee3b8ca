"""The kink-exact small-signal response: harmonic balance of the piecewise-linear limit.

:func:`describing_response` (package docstring: why the kinks need it).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..model import channel_to_muscles, check_variant, state_rates
from ..params import Params
from .response import characteristic_matrix, frequency_response
from .system import LINEAR_VARIANTS, LinearSystem, _dtype, _pack, _rest_state, _unpack, linearise

# ---------------------------------------------------------------------------------------
# the small-signal limit at the kinks: harmonic balance of the piecewise-linear model
# ---------------------------------------------------------------------------------------
HB_STEP = 1e-6  # h: the model is evaluated at x* + h δx (δx for a 1 N·m drive)
HB_TOL = 1e-6  # describing_response: converged when the fixed-point residual |G(X) - X| / |X| is below


def _hb_one(params, lin, e_a, u_h, f, core, n_harm, n_iter):
    """Fundamental of the periodic small-signal response at one frequency (see describing_response)."""
    n = lin.A0.shape[-1]
    M = params.n_muscles
    base, x0, u0 = _rest_state(params, lin.theta, e_a, u_h, core)
    K, Nt = n_harm, 4 * n_harm
    w = 2 * jnp.pi * f
    k = jnp.arange(K + 1)
    s = 1j * w * k
    Hk = jax.vmap(lambda z: jnp.linalg.inv(characteristic_matrix(lin, z)))(s[1:])  # (K, n, n)
    # k = 0: neutral modes (e.g. a slack passive spindle's intrafusal length) leave the mean of an
    # unobservable state undetermined; the minimum-norm mean is taken.  (Batched, this SVD and the
    # LUs above deadlocked jaxlib 0.10.2's 2-thread CPU pool; wristjax.backend.prepare_cpu_backend
    # prevents that with a one-thread pool, README "A jaxlib 0.10.x deadlock on 2 cores".)
    H0 = jnp.linalg.pinv(characteristic_matrix(lin, s[0]), rtol=1e-9)
    Hk = jnp.concatenate([H0[None], Hk], axis=0)
    Ek = jnp.exp(-s[:, None] * lin.tau[None, :])  # (K+1, M)
    U = jnp.zeros((K + 1,), Hk.dtype).at[1].set(-1j)  # sin(wt) = Re(-j e^{jwt})
    me0 = jnp.zeros((), x0.dtype)

    def rhs(xx):
        y = _unpack(xx, base, core, M)
        dy, aux = state_rates(params, y, u_h, e_a, me0, u0, core)
        return _pack(dy, core), aux["u_rf"]

    f0_, g0 = rhs(x0)

    def to_time(X):
        c = jnp.concatenate([X[:1] * Nt, X[1:] * (Nt / 2)], axis=0)
        return jnp.fft.irfft(c, n=Nt, axis=0)  # (Nt, n)

    def to_freq(xt):
        C = jnp.fft.rfft(xt, axis=0)[:K + 1] / Nt
        return jnp.concatenate([C[:1], 2 * C[1:]], axis=0)

    def remainder(X):
        xt = to_time(X)
        ft, gt = jax.vmap(rhs)(x0[None, :] + HB_STEP * xt)
        Nx = (ft - f0_[None, :]) / HB_STEP - xt @ lin.A0.T
        Nu = (gt - g0[None, :]) / HB_STEP - xt @ lin.G.T
        return to_freq(Nx), to_freq(Nu)

    def solve(Nx, Nu, forced=True):
        rhs_k = Nx + (Ek * Nu) @ lin.B_d.T
        if forced:
            rhs_k = rhs_k + lin.b[None, :] * U[:, None]
        return jnp.einsum("kij,kj->ki", Hk, rhs_k)

    shape = (K + 1, n)

    def pack(X):
        return jnp.concatenate([jnp.real(X).ravel(), jnp.imag(X).ravel()])

    def unpack(z):
        return (z[:z.size // 2] + 1j * z[z.size // 2:]).reshape(shape)

    def fixed_point_residual(X):
        """G(X) - X and its relative size max |G(X) - X| / max |X|."""
        d = solve(*remainder(X)) - X
        return d, jnp.max(jnp.abs(d)) / jnp.max(jnp.abs(X))

    def newton(X, _):
        # Newton on X = G(X) := solve(remainder(X)).  N is piecewise linear in X (h -> 0), so its
        # derivative is the model's Jacobian at each time sample: (I - G') δ = G(X) - X with
        # G' δ = solve(to_freq(J(t) δx(t) - A0 δx(t)), ...), assembled column by column (vmap).
        xt = to_time(X)
        Jf, Jg = jax.vmap(jax.jacfwd(rhs))(x0[None, :] + HB_STEP * xt)  # (Nt, n, n), (Nt, M, n)

        def dG(z):
            dxt = to_time(unpack(z))
            dNx = to_freq(jnp.einsum("tij,tj->ti", Jf, dxt) - dxt @ lin.A0.T)
            dNu = to_freq(jnp.einsum("tij,tj->ti", Jg, dxt) - dxt @ lin.G.T)
            return pack(solve(dNx, dNu, forced=False))

        eye = jnp.eye(2 * (K + 1) * n, dtype=x0.dtype)
        Jm = eye - jax.vmap(dG, out_axes=1)(eye)
        d, rel = fixed_point_residual(X)
        Xn = X + unpack(jnp.linalg.solve(Jm, pack(d)))
        return Xn, (X, rel, jnp.max(jnp.abs(Xn - X)) / jnp.max(jnp.abs(Xn)))

    X = solve(jnp.zeros((K + 1, n), Hk.dtype), jnp.zeros((K + 1, M), Hk.dtype))
    X_last, (Xs, res, change) = jax.lax.scan(newton, X, None, length=n_iter)
    # N is piecewise linear, so Newton's iterates can cycle between switching patterns instead of
    # settling: keep the iterate with the smallest fixed-point residual |G(X) - X| / |X| (the last
    # one included), not simply the last
    Xs = jnp.concatenate([Xs, X_last[None]], axis=0)
    res = jnp.concatenate([res, fixed_point_residual(X_last)[1][None]])
    res = jnp.where(jnp.isfinite(res), res, jnp.inf)
    i = jnp.argmin(res)
    Xb = Xs[i]
    return 1j * Xb[1, 0], 1j * Xb[1, 1], res[i], change[-1]


def describing_response(params: Params, lin: LinearSystem, frequencies, *, variant: str = "full", u_h=None,
                        n_harmonics: int = 8, n_iter: int = 12, paired: bool = False) -> dict:
    """Small-signal fundamental response M_e -> θ, ω including the kinks (harmonic balance).

    At rest the model sits on kinks (module docstring), so its small-signal response is
    positively homogeneous but not linear: the periodic response to A sin(2πft) scales with A,
    yet its fundamental differs from any single linearisation.  This computes that fundamental
    exactly in the limit A -> 0: the periodic solution of the piecewise-linear limit
    F(δx) = (f(x* + h δx) - f(x*))/h (the model's own right-hand side, h = ``HB_STEP``; the
    reflex likewise, with its delays exact in the frequency domain) by harmonic balance with
    ``n_harmonics`` harmonics on 4 × ``n_harmonics`` samples per period: the fixed point
    X_k = Δ(jkω)^{-1}(b U_k + N_k(X)) (N the remainder F - A0 δx) solved by Newton's method, the
    Jacobian of N from the model's Jacobian at each time sample.  (The plain fixed-point iteration
    diverges where the rest state has an active, delayed stretch reflex: u_c0 < 0.08 with the
    defaults.)

    Args:
        params: unbatched :class:`~wristjax.params.Params`; lin: from :func:`linearise`
            (batch ``B``) with the same ``variant`` and ``u_h``; frequencies: (F,) [Hz] (> 0).
        n_harmonics, n_iter: static ints (harmonics, Newton steps).
        paired: if True, ``frequencies`` has the batch's shape ``B`` and point i is solved at
            frequency i only (``B`` results instead of ``B + (F,)``; what a table of random
            (co-activation, frequency) points needs).

    Returns:
        dict with ``theta``, ``omega`` (complex ``B + (F,)``, as in :func:`frequency_response`;
        ``B`` when ``paired``), ``residual`` (same shape: the relative fixed-point residual
        max |G(X) - X| / max |X| of the returned iterate, the one with the smallest residual among
        the ``n_iter`` + 1 Newton iterates: on this piecewise-linear problem Newton's steps can cycle
        between switching patterns), ``change`` (relative size of the last Newton step) and
        ``converged`` (bool: ``residual`` < :data:`HB_TOL` and finite).  A response that did not
        converge is not a small-signal response and is flagged, never to be used as one.
    """
    check_variant(variant, LINEAR_VARIANTS)
    if not isinstance(frequencies, jax.core.Tracer):
        fc = np.asarray(frequencies, float).ravel()
        if fc.size == 0 or np.any(~np.isfinite(fc)) or np.any(fc <= 0):
            raise ValueError("frequencies must be a non-empty array of finite values > 0 Hz")
    batch = lin.theta.shape
    if paired and tuple(jnp.shape(frequencies)) != tuple(batch):
        raise ValueError(f"paired=True: frequencies must have the linearisation's batch shape {batch}, "
                         f"got {tuple(jnp.shape(frequencies))}")
    f = jnp.ravel(jnp.asarray(frequencies))
    if variant == "reduced":  # smooth: the linearisation is exact
        H = frequency_response(lin, f)
        th, om = H["theta"], H["omega"]
        if paired:
            th, om = (x.reshape(-1, f.size)[jnp.arange(f.size), jnp.arange(f.size)].reshape(batch) for x in (th, om))
        return dict(theta=th, omega=om, residual=jnp.zeros(th.shape), change=jnp.zeros(th.shape),
                    converged=jnp.ones(th.shape, bool))
    dt = _dtype(params)
    M = params.n_muscles
    uh = jnp.broadcast_to(jnp.asarray(0.0 if u_h is None else u_h, dt), (M,))
    flat = jax.tree.map(lambda v: v.reshape((-1,) + v.shape[len(batch):]), lin)
    th, om, res, ch = _hb_flat(params, flat, uh, f.astype(dt), variant, int(n_harmonics), int(n_iter), bool(paired))
    shp = batch if paired else batch + f.shape
    res, ch = res.reshape(shp), ch.reshape(shp)
    return dict(theta=th.reshape(shp), omega=om.reshape(shp), residual=res, change=ch,
                converged=jnp.isfinite(res) & (res < HB_TOL))


@partial(jax.jit, static_argnums=(4, 5, 6, 7))
def _hb_flat(params, flat, u_h, f, variant, n_harm, n_iter, paired):
    def at(L, ff):
        e_a = channel_to_muscles(params, jnp.stack([L.e_af, L.e_ae]))
        return _hb_one(params, L, e_a, u_h, ff, variant, n_harm, n_iter)

    if paired:
        return jax.vmap(at)(flat, f)
    return jax.vmap(lambda L: jax.vmap(lambda ff: at(L, ff))(f))(flat)
