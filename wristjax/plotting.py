"""Figures of the static maps (kept apart from the numerics).

matplotlib is imported inside :func:`plot_maps` (with the Agg backend): it is heavy to import and
only figure-writing callers need it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .io import save_figure

__all__ = ["plot_maps"]

_MAPS = (("equilibrium", "theta", "θ* [rad] (+ flexion)", "equilibrium angle (paper Fig. 6)"),
         ("stiffness", "k_c", "k_c [N·m/rad]", "co-contraction stiffness (paper Fig. 7)"))


def _heat_map(plt, EF, EE, Z, cv, valid, zlabel, title):
    fig, ax = plt.subplots(figsize=(6.2, 5.0))
    im = ax.pcolormesh(EF, EE, Z, cmap="viridis", shading="nearest")
    fig.colorbar(im, ax=ax, label=zlabel)
    ax.plot(cv["e_af"][valid], cv["e_ae"][valid], "r-", lw=2.0, label="C0 (θ* = 0)")
    ax.set_xlabel("e_af (flexor FES)")
    ax.set_ylabel("e_ae (extensor FES)")
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.legend(loc="upper left")
    return fig


def _surface(plt, EF, EE, Z, cv, valid, key, zlabel, title):
    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(111, projection="3d")
    ax.plot_surface(EF, EE, Z, cmap="viridis", linewidth=0, antialiased=True, alpha=0.85)
    zc = np.zeros_like(cv["e_af"]) if key == "theta" else cv["k_c"]
    ax.plot(cv["e_af"][valid], cv["e_ae"][valid], zc[valid], "r-", lw=2.5, label="C0 (θ* = 0)")
    ax.plot(cv["e_af"][valid], cv["e_ae"][valid], np.full(valid.sum(), np.nanmin(Z)), "r--", lw=1.5,
            label="projection")
    ax.set_xlabel("e_af (flexor FES)")
    ax.set_ylabel("e_ae (extensor FES)")
    ax.set_zlabel(zlabel)
    ax.set_title(title)
    ax.legend(loc="upper left")
    return fig


def plot_maps(out, EF, EE, full, cv, title="", surfaces: bool = False) -> list:
    """The paper's Fig. 6 (θ*) and Fig. 7 (k_c) over (e_af, e_ae) with C0 drawn on them, and k_c along u_c0.

    Args:
        out: folder for the PNG files; EF, EE: (n, n) grids of e_af, e_ae; full: dict of (n, n)
            map fields (``theta``, ``k_c``, ``status``); cv: zero-torque curve columns (``u_c0``,
            ``e_af``, ``e_ae``, ``k_c``, ``valid``); title: figure title prefix.
        surfaces: also write the 3-D surfaces (``*_surface.png``) beside the 2-D heat maps
            (``*_map.png``; failed points blank).

    Returns:
        list of written paths.
    """
    import matplotlib  # noqa: PLC0415  (deferred heavy import)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    out = Path(out)
    files = []
    valid = cv["valid"].astype(bool)
    for stem, key, zlabel, ctitle in _MAPS:
        Z = np.where(full["status"] == 3, np.nan, full[key])
        files.append(save_figure(_heat_map(plt, EF, EE, Z, cv, valid, zlabel, f"{title}: {ctitle}"),
                                 out / f"{stem}_map.png"))
        if surfaces:
            files.append(save_figure(_surface(plt, EF, EE, Z, cv, valid, key, zlabel, f"{title}: {ctitle}"),
                                     out / f"{stem}_surface.png"))
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(cv["u_c0"][valid], cv["k_c"][valid], "r-")
    ax.set_xlabel("u_c0 (normalised arc length along C0)")
    ax.set_ylabel("k_c(f0(u_c0)) [N·m/rad]")
    ax.set_title(f"{title}: stiffness along the zero-torque curve")
    ax.grid(True, alpha=0.3)
    files.append(save_figure(fig, out / "k_c_along_C0.png"))
    return files
