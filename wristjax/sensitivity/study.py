"""The whole sensitivity study (the ``wristjax run`` stage): tables, figures and a JSON summary."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..handles import EXCLUDED_FIELDS, parameter_spec
from ..io import save_figure, write_csv, write_json
from ..params import JOINT_FIELDS, MUSCLE_FIELDS, Params
from ..progress import Progress, reporter
from .attenuation import ATTENUATION_SKIP, attenuation_sensitivity
from .fisher import FIM_FIELDS, IMPEDANCE_FIELDS, compare_protocols, fisher_information, tremor_protocols
from .plots import plot_fisher, plot_sensitivity_heatmap, plot_sobol
from .sobol import STATIC_GLOBAL_NAMES, global_sensitivity
from .static import local_sensitivity, ranked_table, ranked_table_markdown, zero_torque_sensitivity

__all__ = ["run_study"]


def run_study(params: Params, out_dir, *, quick: bool = False, parts=("local", "global", "attenuation", "fisher"),
              progress: Progress | None = None) -> list[str]:
    """Run the sensitivity studies and write tables, figures and a JSON summary to ``out_dir``.

    Full size: local sensitivities of k_c along C0 (11 points, every parameter of every
    muscle incl. geometry) and on a 7 x 7 co-activation grid, Sobol indices
    (N = 256 over :data:`STATIC_GLOBAL_NAMES`), attenuation sensitivities at
    u_c0 = 0.25, 0.5, 0.75 and the Fisher-information protocol comparison.
    ``quick=True`` shrinks every study to smoke-test size.

    ``progress``: callable(message) (default: :func:`wristjax.progress.report`).  Over 80 lines on
    purpose: four independent stages in sequence, each a few calls and its writers, read top to bottom.

    Returns:
        summary lines (top five parameters for k_c, protocol ranking).
    """
    log = reporter(progress)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary, js = [], {}

    def rows_json(rows):
        return [dict(r) for r in rows]

    if "local" in parts:
        t0 = time.time()
        u = np.linspace(0.0, 1.0, 3 if quick else 11)
        spec = parameter_spec(params, ["F0", "l_ts", "eps0_se", "k_p"]) if quick else parameter_spec(params)
        loc = zero_torque_sensitivity(params, u, spec=spec)
        rows = ranked_table(loc, "k_c", top=10)
        (out / "local_kc_c0.md").write_text(ranked_table_markdown(rows) + "\n")
        save_figure(plot_sensitivity_heatmap(loc, "k_c", top=12), out / "local_kc_c0.png")
        write_csv(out / "local_kc_c0.csv", {"u_c0": np.repeat(u, len(spec)),
                                             "param_index": np.tile(np.arange(len(spec)), len(u)),
                                             "S": loc.S[:, 1, :], "p_dy_dp": loc.dy_dlogp[:, 1, :]},
                  header_comment="normalised sensitivity of k_c along C0; parameter labels in local_labels.json")
        write_json(out / "local_labels.json", list(spec.labels))
        js["local_kc_c0"] = rows_json(rows)
        js["kc_c0"] = dict(u_c0=u.tolist(), k_c=loc.values[:, 1].tolist(), e_af=loc.points[:, 0].tolist(),
                           e_ae=loc.points[:, 1].tolist())
        summary.append("local k_c along C0, top five: " + ", ".join(
            f"{r['parameter']} (RMS S = {r['rms']:.2f})" for r in rows[:5]))
        # shared-field view: one handle per field (all muscles together), no geometry
        sspec = parameter_spec(params, ["F0", "l_ts", "eps0_se"], per_muscle=False) if quick else \
            parameter_spec(params, per_muscle=False, geometry=False)
        sloc = zero_torque_sensitivity(params, u, spec=sspec)
        srows = ranked_table(sloc, "k_c", top=10)
        (out / "local_kc_c0_shared.md").write_text(ranked_table_markdown(srows) + "\n")
        js["local_kc_c0_shared"] = rows_json(srows)
        summary.append("local k_c along C0 (fields shared by all muscles), top five: " + ", ".join(
            f"{r['parameter']} ({r['rms']:.2f})" for r in srows[:5]))
        n = 3 if quick else 7
        e = np.linspace(0.05, 0.95, n)
        grid = np.stack(np.meshgrid(e, e, indexing="ij"), -1).reshape(-1, 2)
        g = local_sensitivity(params, grid, spec=sspec)
        grows = ranked_table(g, "k_c", top=8)
        (out / "local_kc_grid.md").write_text(ranked_table_markdown(grows) + "\n")
        save_figure(plot_sensitivity_heatmap(g, "k_c", top=8, grid_shape=(n, n)), out / "local_kc_grid.png")
        save_figure(plot_sensitivity_heatmap(g, "theta", top=8, grid_shape=(n, n), normalised=False),
                    out / "local_theta_grid.png")
        js["local_kc_grid"] = rows_json(grows)
        js["local_theta_grid"] = rows_json(ranked_table(g, "theta", top=8, normalised=False))
        log(f"local sensitivity done in {time.time() - t0:.1f} s")

    if "global" in parts:
        t0 = time.time()
        names = ("F0", "l_ts", "eps0_se", "se_sh") if quick else STATIC_GLOBAL_NAMES
        sob = global_sensitivity(params, names=names, n_base=8 if quick else 1024, n_boot=50 if quick else 500)
        for q, o in enumerate(sob.outputs):
            save_figure(plot_sobol(sob, q), out / f"sobol_{q}.png")
        js["sobol"] = {o: sob.ranking(o) for o in sob.outputs}
        js["sobol_meta"] = dict(n_base=sob.n_base, n_eval=sob.n_eval, n_dropped=np.asarray(sob.n_dropped).tolist(),
                                mean=sob.mean.tolist(), var=sob.var.tolist())
        top = sob.ranking("k_c mean")[:5]
        summary.append(f"global (Sobol, N = {sob.n_base}, {sob.n_eval} evaluations) k_c mean along C0, top five by "
                       "ST: " + ", ".join(f"{r['parameter']} (ST = {r['ST']:.2f} [{r['ST_ci'][0]:.2f}, "
                                          f"{r['ST_ci'][1]:.2f}], S1 = {r['S1']:.2f})" for r in top))
        log(f"global sensitivity done in {time.time() - t0:.1f} s")

    if "attenuation" in parts:
        t0 = time.time()
        fields = ["F0", "l_ts", "J", "b_p"] if quick else [
            f for f in MUSCLE_FIELDS + JOINT_FIELDS
            if f not in EXCLUDED_FIELDS and f not in ATTENUATION_SKIP and f != "lmt_coef"]
        aspec = parameter_spec(params, fields, per_muscle=False)
        att = attenuation_sensitivity(params, (0.5,) if quick else (0.25, 0.5, 0.75), spec=aspec,
                                      duration=0.6 if quick else 1.5, t_transient=0.3 if quick else 0.9)
        arows = ranked_table(att, "attenuation", top=10)
        (out / "attenuation.md").write_text(ranked_table_markdown(arows) + "\n")
        save_figure(plot_sensitivity_heatmap(att, "attenuation", top=10), out / "attenuation.png")
        js["attenuation"] = dict(values=att.values[:, 0].tolist(), u_c0=list(att.u_c0), top=rows_json(arows))
        summary.append("attenuation ratio along C0: " + ", ".join(f"{v:.3f}" for v in att.values[:, 0])
                       + "; top five: " + ", ".join(f"{r['parameter']} ({r['rms']:.2f})" for r in arows[:5]))
        log(f"attenuation sensitivity done in {time.time() - t0:.1f} s")

    if "fisher" in parts:
        t0 = time.time()
        fields = IMPEDANCE_FIELDS + ("k_rfs",) if quick else FIM_FIELDS
        fim = fisher_information(params, tremor_protocols(params), fields=fields, window=0.1 if quick else 0.3)
        ranking = compare_protocols(fim)
        save_figure(plot_fisher(fim), out / "fisher.png")
        js["fisher"] = ranking
        js["fisher_eigen"] = {r.name: dict(eigvals=r.eigvals.tolist(), rel_std=dict(zip(r.labels, r.rel_std.tolist())),
                                           top_direction=dict(zip(r.labels, r.eigvecs[:, 0].tolist())))
                              for r in fim}
        summary.append("protocols, best first (log det of the impedance parameters' covariance): " + "; ".join(
            f"{r['protocol']} ({r['log_det']:.1f}, {r['n_identifiable']} identifiable directions)" for r in ranking))
        log(f"Fisher information done in {time.time() - t0:.1f} s")

    js["summary"] = summary
    write_json(out / "summary.json", js)
    return summary
