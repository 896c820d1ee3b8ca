"""Rightmost characteristic roots of the linearised delay system (Chebyshev collocation + Newton; package docstring)."""

from __future__ import annotations

from dataclasses import fields
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .response import characteristic_matrix
from .system import LinearSystem

# ---------------------------------------------------------------------------------------
# characteristic roots: Chebyshev collocation of the infinitesimal generator + Newton
# ---------------------------------------------------------------------------------------
ROOT_TOL = 1e-8  # σ_min/σ_max of Δ(s) below which a polished root counts as converged

def _cheb(N):
    """Chebyshev points x_j = cos(jπ/N) (j = 0..N) and the differentiation matrix (Trefethen)."""
    x = np.cos(np.pi * np.arange(N + 1) / N)
    c = np.ones(N + 1)
    c[0] = c[-1] = 2.0
    c = c * (-1.0) ** np.arange(N + 1)
    X = np.tile(x, (N + 1, 1)).T
    dX = X - X.T
    D = np.outer(c, 1.0 / c) / (dX + np.eye(N + 1))
    D = D - np.diag(D.sum(axis=1))
    return x, D


def _lagrange_at(xn, z):
    """Values of the Lagrange basis on the Chebyshev points ``xn`` at the points z (K,) -> (K, N+1)."""
    N = xn.shape[0] - 1
    w = (-1.0) ** np.arange(N + 1)
    w[0] *= 0.5
    w[-1] *= 0.5
    diff = z[:, None] - xn[None, :]
    hit = jnp.abs(diff) < 1e-14
    t = w[None, :] / jnp.where(hit, 1.0, diff)
    L = t / jnp.sum(t, axis=1, keepdims=True)
    return jnp.where(jnp.any(hit, axis=1, keepdims=True), hit.astype(L.dtype), L)


def _generator(lin, N):
    """The n(N+1) collocation matrix of the infinitesimal generator on [-τ_max, 0]."""
    n = lin.A0.shape[-1]
    T = jnp.max(lin.tau)
    xn, D = _cheb(N)
    z = 2.0 * (-lin.tau) / T + 1.0  # -τ_k mapped to [-1, 1] (θ = T (x - 1)/2)
    L = _lagrange_at(xn, z)  # (M, N+1)
    top = jnp.einsum("im,mj,mk->jik", lin.B_d, L, lin.G)  # (N+1, n, n): Σ_k A_k ℓ_j(-τ_k)
    top = top.at[0].add(lin.A0)
    row0 = jnp.concatenate(list(top), axis=1)  # (n, n(N+1))
    rest = jnp.kron(jnp.asarray(2.0 / T * D[1:]), jnp.eye(n, dtype=lin.A0.dtype))
    return jnp.concatenate([row0, rest], axis=0)


def _newton_root(lin, s, n_newton):
    n = lin.A0.shape[-1]

    def step(s, _):
        Dm = characteristic_matrix(lin, s)
        E = jnp.exp(-s * lin.tau)
        dD = jnp.eye(n, dtype=E.dtype) + (lin.B_d * (lin.tau * E)[None, :]) @ lin.G
        tr = jnp.trace(jnp.linalg.solve(Dm, dD))
        s_new = s - 1.0 / tr
        return jnp.where(jnp.isfinite(s_new), s_new, s), None

    s, _ = jax.lax.scan(step, s, None, length=n_newton)
    sv = jnp.linalg.svd(characteristic_matrix(lin, s), compute_uv=False)
    return s, sv[-1] / sv[0]


def characteristic_roots(lin: LinearSystem, *, n_roots: int = 6, n_cheb: int = 24, n_newton: int = 6):
    """Rightmost characteristic roots of the linearised delay system (det Δ(s) = 0).

    Chebyshev collocation of the infinitesimal generator (Breda et al. 2005; ``n_cheb`` + 1
    nodes on [-max τ, 0]), then ``n_newton`` Newton steps on det Δ(s) from each of the
    ``n_roots`` rightmost eigenvalues with Im s >= 0 (module docstring).  Only the modes that can
    move the joint are returned: states that never feed back into θ and ω (such as the neutral
    intrafusal length of a slack passive spindle) are left out.  For systems without
    a delayed feedback (B_d G = 0) this reduces to the eigenvalues of A0.  Runs on CPU (general
    eigenvalues); jit/vmap-able.

    Args:
        lin: :class:`LinearSystem` of any batch shape ``B``.
        n_roots, n_cheb, n_newton: static ints.

    Returns:
        dict: ``roots`` complex ``B + (R,)`` [1/s] sorted by decreasing real part (R = ``n_roots``, or
        2 for the joint-only variants),
        ``residual`` ``B + (n_roots,)`` (σ_min/σ_max of Δ at the root: ~1e-12 for a converged
        root; roots above ``ROOT_TOL`` are ranked last and flagged in ``converged``), ``abscissa``
        ``B`` (largest real part of a converged root [1/s]: > 0 unstable), ``frequency``
        ``B + (n_roots,)`` (Im s / 2π [Hz]) and ``damping_ratio`` ``B + (n_roots,)``
        (-Re s / |s|).
    """
    batch = lin.theta.shape
    flat = jax.tree.map(lambda v: v.reshape((-1,) + v.shape[len(batch):]), lin)
    r, res = _roots_flat(flat, int(n_roots), int(n_cheb), int(n_newton))
    k = r.shape[-1]  # n_roots, or fewer for a joint-only system (2 states, no delay)
    r, res = r.reshape(batch + (k,)), res.reshape(batch + (k,))
    valid = res < ROOT_TOL
    return dict(roots=r, residual=res, abscissa=jnp.max(jnp.where(valid, jnp.real(r), -jnp.inf), axis=-1),
                converged=valid,
                frequency=jnp.imag(r) / (2 * jnp.pi), damping_ratio=-jnp.real(r) / jnp.abs(r))


def _joint_modes_only(L):
    """The system with the states that never feed back into θ, ω (directly or through other states)
    moved to s = -1e6 (rows zeroed): block-triangular, so every root of the modes that move θ is kept.
    Such states are e.g. the intrafusal length of a slack passive spindle, neutral (s = 0) by
    MODEL.md §8 (a continuum of rest states), and its activation."""
    n = L.A0.shape[-1]
    W = (jnp.abs(L.A0) + jnp.abs(L.B_d @ L.G)) > 0.0  # W[i, j]: state j enters rate i
    seen = jnp.zeros((n,), bool).at[:2].set(True)
    seen = jax.lax.fori_loop(0, n, lambda _, s: s | jnp.any(W & s[:, None], axis=0), seen)
    keep = seen[:, None]
    A0 = jnp.where(keep, L.A0, 0.0) - jnp.diag(jnp.where(seen, 0.0, 1e6))
    return LinearSystem(**{**{f.name: getattr(L, f.name) for f in fields(L)}, "A0": A0,
                           "B_d": jnp.where(keep, L.B_d, 0.0)})


@partial(jax.jit, static_argnums=(1, 2, 3))
def _roots_flat(flat, n_roots, n_cheb, n_newton):
    joint_only = flat.A0.shape[-1] == 2  # simplified / no_muscle / reduced: no delayed feedback

    def one(L):
        L = _joint_modes_only(L)
        ev = jnp.linalg.eigvals(L.A0 if joint_only else _generator(L, n_cheb))
        key = jnp.where(jnp.imag(ev) >= -1e-9, jnp.real(ev), -jnp.inf)
        idx = jnp.argsort(-key)[:min(n_roots, ev.shape[0])]
        s0 = ev[idx]
        s0 = jnp.real(s0) + 1j * jnp.abs(jnp.imag(s0))
        s, res = jax.vmap(lambda z: _newton_root(L, z, n_newton))(s0)
        # a Newton step that wandered off (spurious collocation eigenvalue) is ranked last
        order = jnp.argsort(-jnp.where(res < ROOT_TOL, jnp.real(s), -jnp.inf))
        return s[order], res[order]

    return jax.vmap(one)(flat)
