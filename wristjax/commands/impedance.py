"""``wristjax impedance``: joint impedance by exact linearisation (issue 13) into ``--out``.

It writes:

* ``impedance_map.npz`` / ``impedance_map.csv``: stiffness, damping, the muscles' part,
  small-signal attenuation and phase over u_c0 (along C0) × f for each variant, the static
  k_c of the zero-torque curve and the rightmost characteristic roots;
* ``stiffness_damping.png``: the muscles' stiffness and damping over u_c0 × f (full model);
* ``damping_along_c0.png``: b_c(u_c0) in the tremor band (full, simplified);
* ``static_limit.png``: the muscles' Z(f → 0) against the static k_c (and their difference);
* ``attenuation.png``: small-signal attenuation over u_c0 × f (full, simplified);
* ``stability.png`` / ``stability.npz``: spectral abscissa over the co-activation grid;
* ``claim_search.png`` / ``.npz`` and ``claim_search_reflex.png`` / ``.npz``: full / simplified
  attenuation ratio in the tremor band over (eps0_se, u_gamma) and (k_rfs, u_gamma) at three
  co-contraction levels (where the paper's claim holds: < 1, unstable points marked);
* ``summary.txt``: the findings in numbers.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from ._common import add_shared_options, load_params_from_args, progress, start_output
from ..plotting import pyplot


def register(sub) -> None:
    p = sub.add_parser("impedance", help="joint impedance by exact linearisation: stiffness, damping, attenuation, "
                                         "stability, where the paper's claim would hold",
                       description=__doc__.split("\n\n")[0])
    add_shared_options(p, "results/impedance")
    p.add_argument("--n-u", type=int, default=101, help="u_c0 levels along C0 (default: %(default)s)")
    p.add_argument("--n-f", type=int, default=50, help="frequencies (default: %(default)s)")
    p.add_argument("--f-max", type=float, default=20.0, help="highest frequency [Hz] (default: %(default)s)")
    p.add_argument("--n-grid", type=int, default=21, help="co-activation grid per axis of the stability map")
    p.add_argument("--n-claim", type=int, default=9, help="points per axis of the claim search")
    p.add_argument("--quick", action="store_true", help="small grids (a smoke test)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    for name in ("n_u", "n_f", "n_grid", "n_claim"):
        if getattr(args, name) < 2:
            raise ValueError(f"--{name.replace('_', '-')} = {getattr(args, name)} must be an integer >= 2")
    if not (math.isfinite(args.f_max) and args.f_max > 0):
        raise ValueError(f"--f-max = {args.f_max} Hz must be > 0")
    params = load_params_from_args(args)
    start_output(args, args.out, params)
    sizes = dict(n_u=args.n_u, n_f=args.n_f, f_max=args.f_max, n_grid=args.n_grid, n_claim=args.n_claim)
    if args.quick:
        sizes = dict(n_u=6, n_f=8, f_max=args.f_max, n_grid=5, n_claim=3)
    print("\n".join(run_study(params, Path(args.out), **sizes)))
    return 0


def run_study(params, out: Path, *, n_u=101, n_f=50, f_max=20.0, n_grid=21, n_claim=9) -> list[str]:
    """Compute and write every product (see the module docstring); returns the summary lines."""
    pyplot()  # the one backend guard (Agg outside a notebook)
    import numpy as np  # noqa: PLC0415

    from wristjax import impedance as I  # noqa: PLC0415
    from wristjax.io import write_csv, write_npz  # noqa: PLC0415

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    u = np.linspace(0.0, 1.0, n_u)
    f = np.concatenate([[0.0], np.linspace(f_max / n_f, f_max, n_f)])
    progress(f"impedance: map {n_u} u_c0 x {n_f + 1} frequencies (full, simplified, reduced) ...")
    m = I.impedance_map(params, u_c0=u, frequencies=f)
    arrays = dict(u_c0=m.u_c0, frequency=m.frequency, e_af=m.e_af, e_ae=m.e_ae, k_c_curve=m.k_c_curve,
                  variants=np.asarray(list(m.variants)))
    for v, d in m.variants.items():
        for k, a in d.items():
            arrays[f"{v}_{k}"] = a
        for k, a in m.roots.get(v, {}).items():
            arrays[f"{v}_roots_{k}"] = a
    write_npz(out / "impedance_map.npz", **arrays)
    write_csv(out / "impedance_map.csv", m.to_columns(), header_comment=(
        "variants: " + ", ".join(f"{i}={v}" for i, v in enumerate(m.variants)) + "; stiffness N·m/rad, damping "
        "N·m·s/rad, attenuation = |H_theta| / |H_theta no muscle|, phase rad, frequency Hz; *_muscle = Z minus "
        "the passive joint at the same angle; k_c_curve = static k_c of the zero-torque curve"))
    lines = _figures_map(m, out, I, np)
    progress(f"impedance: stability map {n_grid} x {n_grid} ...")
    st = I.stability_map(params, n_grid)
    write_npz(out / "stability.npz", **st)
    lines += _figure_stability(st, m, out, np)
    for axes, name in ((("eps0_se", "u_gamma"), "claim_search"), (("k_rfs", "u_gamma"), "claim_search_reflex")):
        progress(f"impedance: claim search {n_claim} x {n_claim} ({axes[0]} x {axes[1]}) x 3 levels ...")
        cs = I.claim_search(params, axes=axes, n=n_claim)
        write_npz(out / f"{name}.npz", **{k: np.asarray(v) for k, v in cs.items() if k not in ("fixed", "axes")},
                  axes=np.asarray(cs["axes"]))
        lines += _figure_claim(cs, out / f"{name}.png", np)
    lines.append(f"impedance study written to {out}/ in {time.time() - t0:.0f} s")
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    return lines


def _figures_map(m, out, I, np):
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from wristjax.io import save_figure  # noqa: PLC0415

    full, simp = m.variants["full"], m.variants["simplified"]
    pos = m.frequency > 0
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for a, key, lab in ((ax[0], "stiffness_muscle", "muscles' stiffness [N·m/rad]"),
                        (ax[1], "damping_muscle", "muscles' damping [N·m·s/rad]")):
        im = a.pcolormesh(m.frequency[pos], m.u_c0, full[key][:, pos], shading="auto")
        fig.colorbar(im, ax=a, label=lab)
        a.set_xlabel("frequency [Hz]")
        a.set_ylabel("u_c0 (along C0)")
    fig.suptitle("full model: the muscles' part of the joint impedance (linearised)")
    save_figure(fig, out / "stiffness_damping.png")
    fig, ax = plt.subplots(figsize=(6, 4))
    lines = []
    for v, col in (("full", "r"), ("simplified", "g")):
        b = I.damping_along_c0(m, variant=v)
        ax.plot(m.u_c0, b["b_c"], col, label=f"{v}: mean over {I.TREMOR_BAND[0]:g}-{I.TREMOR_BAND[1]:g} Hz")
        ax.fill_between(m.u_c0, b["b_c_min"], b["b_c_max"], color=col, alpha=0.2)
        lines.append(f"{v}: muscles' damping b_c in the tremor band {I.TREMOR_BAND} Hz: {b['b_c'][0]:.4f} at u_c0=0 "
                     f"-> {b['b_c'][-1]:.4f} N·m·s/rad at u_c0=1 (band range at u_c0=1: {b['b_c_min'][-1]:.4f}.."
                     f"{b['b_c_max'][-1]:.4f}); mean attenuation in the band {b['attenuation_band'][0]:.3f} -> "
                     f"{b['attenuation_band'][-1]:.3f}")
    ax.set_xlabel("co-contraction level u_c0")
    ax.set_ylabel("muscles' damping b_c [N·m·s/rad]")
    ax.legend(fontsize=8)
    ax.set_title("co-contraction contribution to damping (shaded: range over the band)", fontsize=9)
    save_figure(fig, out / "damping_along_c0.png")
    # f -> 0 consistency
    z0 = full["stiffness_muscle"][:, 0]
    rel = np.abs(z0 - full["k_c_static"]) / np.abs(full["k_c_static"])
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ax[0].plot(m.u_c0, full["k_c_static"], "k-", label="static k_c (solve_equilibrium)")
    ax[0].plot(m.u_c0, m.k_c_curve, "b:", label="k_c_at (zero-torque curve)")
    ax[0].plot(m.u_c0, z0, "r.", label="Re Z_muscle(f = 0), linearised")
    ax[0].set_xlabel("u_c0")
    ax[0].set_ylabel("N·m/rad")
    ax[0].legend(fontsize=8)
    ax[1].semilogy(m.u_c0, np.maximum(rel, 1e-17), "r.")
    ax[1].set_xlabel("u_c0")
    ax[1].set_ylabel("relative difference")
    ax[1].axhline(1e-6, color="0.5", lw=0.8)
    fig.suptitle("f -> 0 limit of the linearised muscles' impedance vs the static k_c (full model)")
    save_figure(fig, out / "static_limit.png")
    ok = full["ok"]
    lines.append(f"f -> 0: |Z_muscle(0) - k_c| / k_c max {np.max(rel[ok]):.2e} over {int(ok.sum())} ok levels")
    fig, ax = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for a, (v, d) in zip(ax, (("full", full), ("simplified", simp)), strict=True):
        im = a.pcolormesh(m.frequency[pos], m.u_c0, d["attenuation"][:, pos], shading="auto", vmin=0, vmax=2,
                          cmap="RdBu_r")
        a.contour(m.frequency[pos], m.u_c0, d["attenuation"][:, pos], [1.0], colors="k", linewidths=0.8)
        a.set_title(f"{v}: small-signal attenuation (black: 1)")
        a.set_xlabel("frequency [Hz]")
    ax[0].set_ylabel("u_c0")
    fig.colorbar(im, ax=ax, label="|H| / |H no muscle|")
    save_figure(fig, out / "attenuation.png")
    amp = full["attenuation"][:, pos] > 1.0
    if amp.any():
        fa = m.frequency[pos][np.any(amp, axis=0)]
        ua = m.u_c0[np.any(amp, axis=1)]
        lines.append(f"full model amplifies tremor (attenuation > 1) at f in [{fa.min():.2f}, {fa.max():.2f}] Hz for "
                     f"u_c0 in [{ua.min():.2f}, {ua.max():.2f}]; max {full['attenuation'][:, pos].max():.2f}")
    r = m.roots.get("full")
    if r:
        lines.append(f"full model along C0: spectral abscissa max {np.max(r['abscissa']):.3f} 1/s "
                     f"({'UNSTABLE somewhere' if np.max(r['abscissa']) > 0 else 'stable at every level'}); "
                     f"least-damped oscillatory root damping ratio min "
                     f"{np.min(np.where(r['frequency'] > 0.5, r['damping_ratio'], np.inf)):.3f}")
    return lines


def _figure_stability(st, m, out, np):
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from wristjax.io import save_figure  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    lv = st["levels"]
    ab = np.where(st["ok"], st["abscissa"], np.nan)
    lim = np.nanmax(np.abs(ab)) if np.isfinite(ab).any() else 1.0
    im = ax.pcolormesh(lv, lv, ab.T, shading="auto", cmap="RdBu_r", vmin=-lim, vmax=lim)
    ax.contour(lv, lv, ab.T, [0.0], colors="k")
    ax.plot(m.e_af, m.e_ae, "w-", lw=1, label="C0")
    fig.colorbar(im, ax=ax, label="spectral abscissa [1/s] (> 0 unstable)")
    ax.set_xlabel("e_af")
    ax.set_ylabel("e_ae")
    ax.legend(fontsize=8)
    ax.set_title("rightmost characteristic root, full model", fontsize=9)
    save_figure(fig, out / "stability.png")
    n_un = int(np.sum(ab > 0))
    return [f"stability map {len(lv)}x{len(lv)}: {n_un} unstable co-activations, abscissa in "
            f"[{np.nanmin(ab):.3f}, {np.nanmax(ab):.3f}] 1/s"]


def _figure_claim(cs, path, np):
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from wristjax.io import save_figure  # noqa: PLC0415

    C = len(cs["u_c0"])
    fig, ax = plt.subplots(1, C, figsize=(4 * C, 3.6), squeeze=False)
    lines = [f"claim search over {cs['axes']} (others {cs['fixed']}), band {cs['band']} Hz; ratio = |H_full| / "
             "|H_simplified| averaged over the band (< 1: the paper's claim holds):"]
    for i in range(C):
        a = ax[0, i]
        r = np.where(cs["ok"][i], cs["ratio"][i], np.nan)
        im = a.pcolormesh(cs["x"], cs["y"], r.T, shading="auto", cmap="RdBu_r", vmin=0, vmax=2)
        if np.nanmin(r) < 1 < np.nanmax(r):
            a.contour(cs["x"], cs["y"], r.T, [1.0], colors="k")
        un = cs["abscissa"][i] > 0
        if un.any():
            X, Y = np.meshgrid(cs["x"], cs["y"], indexing="ij")
            a.plot(X[un], Y[un], "kx", ms=4, label="unstable")
            a.legend(fontsize=7)
        a.set_title(f"u_c0 = {cs['u_c0'][i]:.2f}", fontsize=9)
        a.set_xlabel(cs["axes"][0])
        a.set_ylabel(cs["axes"][1])
        held = (r < 1) & (cs["abscissa"][i] <= 0)
        lines.append(f"  u_c0={cs['u_c0'][i]:.2f}: ratio in [{np.nanmin(r):.2f}, {np.nanmax(r):.2f}]; claim holds "
                     f"(stable, ratio < 1) at {int(held.sum())}/{held.size} points; unstable at {int(un.sum())}")
    fig.colorbar(im, ax=ax, label="|H_full| / |H_simplified| in the band")
    save_figure(fig, path)
    return lines
