"""Figures for raw IMU traces and tremor episodes (drawing only; numerics in :mod:`wristjax.episodes`)."""

from __future__ import annotations

import numpy as np

__all__ = ["plot_episodes"]


def plot_episodes(result, t=None, rate=None, *, f_max: float = 15.0, title: str = "", path=None):
    """Spectrogram with the detected tremor episodes marked, the detector trace and the frequency histogram.

    Args:
        result: :class:`wristjax.episodes.TremorEpisodes`.
        t, rate: optionally the trace itself (times [s], rate [rad/s]) for a top panel.
        f_max: highest frequency shown [Hz].
        title: figure title.
        path: if given, save there (atomically, :func:`wristjax.io.save_figure`) and close.

    Returns:
        the matplotlib Figure (closed when saved).
    """
    import matplotlib  # noqa: PLC0415  (optional heavy dependency, loaded for figures only)

    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from .io import save_figure  # noqa: PLC0415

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
    ax_r.axhline(s["ratio_threshold"], color="tab:blue", ls=":", lw=0.8)
    ax_r.set_ylim(0, 1)
    ax_r.set_ylabel("band-power ratio")
    ax_q = ax_r.twinx()
    ax_q.semilogy(fr["t"], np.degrees(fr["rms"]), lw=0.7, color="tab:orange", label="tremor-band rms")
    ax_q.axhline(np.degrees(s["min_rms"]), color="tab:orange", ls=":", lw=0.8)
    ax_q.set_ylabel("rms [deg/s]")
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
