"""Small-signal impedance vs simulation (issue 13): the agreement table and the linearity limit.

At random (u_c0, f) points (u_c0 ∈ [0, 1] along C0, f ∈ [3, 12] Hz, seed 13) the wrist is
simulated under M_e = A sin(2πft) with the existing tremor point simulation and metrics
(:func:`wristjax.tremor.simulate_point`: harmonic fit at f after the transient) and compared
with (a) the linearisation (:func:`wristjax.linear.frequency_response`) and (b) the
harmonic-balance small-signal response at the kinks (:func:`wristjax.linear.describing_response`),
as attenuation (ratio to the no-muscle response) and phase.  Then the amplitude is swept at a
few points to see where linearity breaks.

    python -m benchmarks.impedance_agreement [--points 20] [--amplitudes 0.01,0.001] [--no-sweep] [--quick]

Writes ``benchmarks/results/impedance_agreement.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import numpy as np  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.impedance import compare_with_simulation  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
AMPLITUDES = (0.001, 0.01, 0.03, 0.1, 0.3)


def table(params, n_points, amplitude, seed=13, **kw):
    rng = np.random.default_rng(seed)
    u = rng.uniform(0.0, 1.0, n_points)
    f = rng.uniform(3.0, 12.0, n_points)
    return compare_with_simulation(params, u, f, amplitude=amplitude, **kw)


def _summary(r, v):
    out = {}
    for tag in ("", "_hb"):
        e = np.abs(r[f"{v}_att_err{tag}"]) * 100
        p = np.abs(r[f"{v}_phase_err{tag}"])
        out[f"max_att_err_pct{tag}"] = float(np.max(e))
        out[f"max_phase_err_deg{tag}"] = float(np.max(p))
    out["n_ok"] = int(np.sum(r[f"{v}_ok"]))
    out["n_hb_converged"] = int(np.sum(r[f"{v}_hb_converged"]))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=20)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--amplitudes", default="0.01,0.001",
                    help="comma-separated tremor amplitudes [N·m] of the random-point tables (default 0.01,0.001)")
    ap.add_argument("--no-sweep", action="store_true", help="skip the amplitude sweep at 4 fixed points")
    args = ap.parse_args(argv)
    table_amplitudes = tuple(float(a) for a in args.amplitudes.split(","))
    p = wj.default_params()
    t0 = time.time()
    kw = dict(duration=2.0, t_transient=1.0) if args.quick else {}
    res = {"points": args.points, "tables": {}, "sweep": {}}
    lines = ["# Small-signal impedance vs simulation (issue 13)", ""]
    for A in table_amplitudes:
        r = table(p, args.points, A, **kw)
        res["tables"][str(A)] = {k: np.asarray(v).tolist() for k, v in r.items()}
        lines += [f"## A = {A} N·m, {args.points} random points", "",
                  "| u_c0 | f [Hz] | variant | att sim | att lin | err lin % | dphase lin ° | att hb | err hb % |"
                  " dphase hb ° |", "|---|---|---|---|---|---|---|---|---|---|"]
        for i in range(len(r["u_c0"])):
            for v in ("full", "simplified"):
                lines.append(f"| {r['u_c0'][i]:.3f} | {r['frequency'][i]:.2f} | {v} | {r[v + '_att_sim'][i]:.4f} | "
                             f"{r[v + '_att_lin'][i]:.4f} | {100 * r[v + '_att_err'][i]:+.2f} | "
                             f"{r[v + '_phase_err'][i]:+.2f} | {r[v + '_att_hb'][i]:.4f} | "
                             f"{100 * r[v + '_att_err_hb'][i]:+.2f} | {r[v + '_phase_err_hb'][i]:+.2f} |")
        for v in ("full", "simplified"):
            s = _summary(r, v)
            res["tables"][str(A)][f"summary_{v}"] = s
            lines.append(f"\n{v}: max |att err| lin {s['max_att_err_pct']:.2f} %, hb {s['max_att_err_pct_hb']:.2f} %; "
                         f"max |phase err| lin {s['max_phase_err_deg']:.2f}°, hb {s['max_phase_err_deg_hb']:.2f}°; "
                         f"{s['n_ok']}/{len(r['u_c0'])} ok; harmonic balance converged at {s['n_hb_converged']}/{len(r['u_c0'])}")
        lines.append("")
        print("\n".join(lines), flush=True)
    if args.no_sweep:
        lines.append(f"\n(total {time.time() - t0:.0f} s)")
        OUT.mkdir(parents=True, exist_ok=True)
        (OUT / "impedance_agreement_tables.json").write_text(json.dumps(res, indent=1))
        (OUT / "impedance_agreement_tables.md").write_text("\n".join(lines) + "\n")
        return
    # amplitude sweep at 4 fixed points, all amplitudes in one call (paired points)
    us, fs = np.array([0.1, 0.1, 0.5, 0.9]), np.array([3.0, 8.0, 6.0, 12.0])
    AA = np.repeat(AMPLITUDES, len(us))
    parts = [compare_with_simulation(p, us, fs, amplitude=A, **kw) for A in AMPLITUDES]
    r = {k: np.concatenate([np.atleast_1d(q[k]) if k != "amplitude" else np.full(len(us), q[k]) for q in parts])
         for k in parts[0]}
    res["sweep"] = {k: np.asarray(v).tolist() for k, v in r.items()}
    lines += ["## Error vs amplitude (against the small-signal limit hb and the linearisation lin)", "",
              "| A [N·m] | u_c0 | f [Hz] | full hb % | full hb ° | full lin % | simplified hb % | simplified hb ° |"
              " simplified lin % |", "|---|---|---|---|---|---|---|---|---|"]
    for i in range(len(AA)):
        lines.append(f"| {AA[i]} | {r['u_c0'][i]} | {r['frequency'][i]} | {100 * r['full_att_err_hb'][i]:+.2f} | "
                     f"{r['full_phase_err_hb'][i]:+.2f} | {100 * r['full_att_err'][i]:+.2f} | "
                     f"{100 * r['simplified_att_err_hb'][i]:+.2f} | {r['simplified_phase_err_hb'][i]:+.2f} | "
                     f"{100 * r['simplified_att_err'][i]:+.2f} |")
    lines.append(f"\n(total {time.time() - t0:.0f} s)")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "impedance_agreement.json").write_text(json.dumps(res, indent=1))
    (OUT / "impedance_agreement.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
