"""Figures of the static maps and of tremor episodes in IMU traces (kept apart from the numerics).

matplotlib is imported through :func:`pyplot` (Agg unless a notebook's inline backend is active): it is
heavy to import and only figure-writing callers need it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .io import save_figure
from .tremor.study import FIG5_COLORS

__all__ = ["plot_maps", "plot_episodes", "plot_whittle_spectrum", "VARIANT_STYLES", "VARIANT_MARKERS"]

#: line style of each model variant in every figure: the paper's colours (black / red / green, reduced
#: blue) and a distinct dash pattern, so the curves stay apart in grey scale and for red-green colour blindness
VARIANT_STYLES = {v: dict(color=FIG5_COLORS[v], ls=ls) for v, ls in
                  (("no_muscle", "-"), ("full", "--"), ("simplified", ":"), ("reduced", "-."))}
#: marker of each variant where the line style already encodes something else (attenuation figures)
VARIANT_MARKERS = {"no_muscle": "x", "full": "o", "simplified": "s", "reduced": "^"}


def pyplot():
    """matplotlib.pyplot, switched to the file-only Agg backend unless a notebook's inline backend
    (or Agg) is active: figures are written to files, and shown where a notebook can show them."""
    import matplotlib  # noqa: PLC0415  (optional heavy dependency, loaded for figures only)

    backend = matplotlib.get_backend().lower()
    if backend != "agg" and "inline" not in backend:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt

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
    ax.plot(cv["e_af"][valid], cv["e_ae"][valid], np.full(valid.sum(), np.nanmin(Z)), color="0.3", ls=":", lw=1.5,
            label="C0 projected on the floor")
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
    plt = pyplot()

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


def plot_episodes(result, t=None, rate=None, *, f_max: float = 15.0, title: str = "", path=None):
    """Spectrogram with the detected tremor episodes marked, the detector trace and the frequency histogram.

    Args:
        result: :class:`wristjax.data.episodes.TremorEpisodes`.
        t, rate: optionally the trace itself (times [s], rate [rad/s]) for a top panel.
        f_max: highest frequency shown [Hz].
        title: figure title.
        path: if given, save there (atomically, :func:`wristjax.io.save_figure`) and close.

    Returns:
        the matplotlib Figure (closed when saved).
    """
    plt = pyplot()

    s = result.settings
    lo, hi = s["band"]
    rows = 4 if t is not None else 3
    fig = plt.figure(figsize=(11, 2.4 * rows))
    gs = fig.add_gridspec(rows, 2, width_ratios=(4, 1), hspace=0.35, wspace=0.15)
    axes = []
    r0 = 0
    if t is not None:
        ax = fig.add_subplot(gs[0, 0])
        ax.plot(t, np.degrees(rate), lw=0.4, color="k")
        ax.set_ylabel("rate [deg/s]")
        axes.append(ax)
        r0 = 1
    sp = result.spectrogram
    keep = sp["f"] <= f_max
    ax_s = fig.add_subplot(gs[r0, 0], sharex=axes[0] if axes else None)
    ax_s.pcolormesh(sp["t"], sp["f"][keep], np.log10(np.asarray(sp["psd"])[:, keep].T + 1e-12), shading="nearest",
                    cmap="magma")
    ax_s.axhline(lo, color="c", lw=0.6, ls="--")
    ax_s.axhline(hi, color="c", lw=0.6, ls="--")
    ax_s.set_ylabel("f [Hz]")
    ax_s.set_title(f"log10 PSD [(rad/s)²/Hz], {s['window']:g} s Hann frames every {s['hop']:g} s; "
                   f"episodes marked", fontsize=9)
    fr = result.frames
    ax_r = fig.add_subplot(gs[r0 + 1, 0], sharex=ax_s)
    ax_r.plot(fr["t"], fr["ratio"], lw=0.7, color="tab:blue", label=f"P({lo:g}-{hi:g} Hz) / P(ref band)")
    ax_r.axhline(s["ratio_threshold"], color="tab:blue", ls=":", lw=0.8, label="ratio threshold")
    ax_r.set_ylim(0, 1)
    ax_r.set_ylabel("band-power ratio")
    ax_q = ax_r.twinx()
    ax_q.semilogy(fr["t"], np.degrees(fr["rms"]), lw=0.7, color="tab:orange", ls="--", label="tremor-band rms")
    ax_q.axhline(np.degrees(s["min_rms"]), color="tab:orange", ls="-.", lw=0.8, label="rms threshold")
    ax_q.set_ylabel("rms [deg/s]")
    h1, l1 = ax_r.get_legend_handles_labels()
    h2, l2 = ax_q.get_legend_handles_labels()
    ax_q.legend(h1 + h2, l1 + l2, loc="upper right", fontsize=7)  # one legend: solid/dotted vs dashed/dash-dot
    ax_p = fig.add_subplot(gs[r0 + 2, 0], sharex=ax_s)
    ax_p.plot(fr["t"], fr["peak_hz"], ".", ms=2, color="k")
    ax_p.set_ylim(lo, hi)
    ax_p.set_ylabel("frame peak [Hz]")
    ax_p.set_xlabel("t [s]")
    for e in result.episodes:
        for ax in axes + [ax_s, ax_r, ax_p]:
            ax.axvspan(e.t_start_s, e.t_end_s, color="lime", alpha=0.15 if ax is not ax_s else 0.0, lw=0)
        ax_s.plot([e.t_start_s, e.t_end_s], [e.peak_frequency_hz] * 2, color="lime", lw=2)
        ax_s.axvline(e.t_start_s, color="lime", lw=0.8)
        ax_s.axvline(e.t_end_s, color="lime", lw=0.8, ls="--")
    d = result.distribution
    ax_h = fig.add_subplot(gs[r0 + 2, 1])
    edges = np.asarray(d["histogram"]["edges_hz"])
    ax_h.barh(edges[:-1], d["histogram"]["counts"], height=np.diff(edges), align="edge", color="0.4")
    ax_h.set_ylim(lo, hi)
    ax_h.set_xlabel("tremor frames")
    ax_h.set_title(f"median {d['median_hz']:.2f} Hz\nIQR {d['p25_hz']:.2f}-{d['p75_hz']:.2f} Hz", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_whittle_spectrum(check: dict, *, title: str = "", f_max: float = 15.0, path=None):
    """The fitted model's angular-rate spectrum against the measured one (``wristjax.spectrum_check``).

    Args:
        check: the dict of :func:`wristjax.inference.whittle_result.spectrum_check` (``f`` [Hz],
            ``measured``, ``model`` [(rad/s)²/Hz], peaks [Hz], band powers).
        title: figure title; f_max: highest frequency shown [Hz];
        path: if given, save there (:func:`wristjax.io.save_figure`) and close.

    Returns:
        the matplotlib Figure.
    """
    plt = pyplot()

    f = np.asarray(check["f"])
    keep = (f > 0) & (f <= f_max)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(f[keep], np.asarray(check["measured"])[keep], "k-", lw=1.2,
                label=f"measured Welch ({check['n_frames']} frames of {check['segment_s']:g} s)")
    ax.semilogy(f[keep], np.asarray(check["model"])[keep], "r--", lw=1.5, label="fitted model (expected Welch)")
    ax.axvline(check["peak_measured_hz"], color="k", lw=0.6, ls=":")
    ax.axvline(check["peak_model_hz"], color="r", lw=0.6, ls=":")
    ax.set_xlabel("f [Hz]")
    ax.set_ylabel("angular-rate PSD [(rad/s)²/Hz]")
    ax.set_title((title + "\n" if title else "") + f"peak {check['peak_measured_hz']:.2f} Hz measured, "
                 f"{check['peak_model_hz']:.2f} Hz model; 3-8 Hz power ratio {check['band_power_ratio']:.3f}",
                 fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    if path is not None:
        save_figure(fig, path)
    return fig
