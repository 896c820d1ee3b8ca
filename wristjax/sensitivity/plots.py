"""Figures of the sensitivity studies (kept apart from the numerics).

matplotlib is imported inside each function: it is heavy to import and only these figure
functions need it (numerics-only users never load it).
"""

from __future__ import annotations

import math

import numpy as np

from .fisher import IMPEDANCE_FIELDS
from .sobol import SobolResult
from .static import LocalSensitivity, ranked_table

__all__ = ["plot_sensitivity_heatmap", "plot_sobol", "plot_fisher"]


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
