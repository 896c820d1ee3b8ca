"""Do the regularising dampings matter?  Tremor amplitude with d_ce and d_if divided by 3.

Run:  ``python benchmarks/regularisation_study.py``  (≈ 1 min on the 2-core CPU)

Protocol: the full model with the delayed reflex, FES co-contraction e_af = e_ae = e from the
release equilibrium, tremor moment 0.1 N·m at 5 Hz, 2.5 s at the default dt, θ amplitude at 5 Hz
by :func:`wristjax.harmonic_fit` from t = 1 s.  For each e, the relative change of the amplitude
when d_ce (the extrafusal CE's parallel damping) or d_if (the intrafusal one) is divided by 3,
and the largest spindle output seen (which spindles fire).  MODEL.md §8: results with a >= 0.05
should not depend on d_ce; d_if is the spindle's yielding rate under stretch when its intrafusal
fibre is passive, so it matters exactly where a spindle is stretched past its threshold.

Writes ``benchmarks/results/regularisation_study.md`` (and ``.json``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import wristjax as wj  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "regularisation_study"
LEVELS = (0.0, 0.05, 0.2)


def amplitude(params, e):
    """(θ amplitude at 5 Hz [rad], max spindle output per muscle) of the protocol above."""
    inp = wj.make_inputs(params.n_muscles, e_af=e, e_ae=e, M_e=wj.sinusoid(0.1, 5.0))
    tr = wj.simulate(params, inp, duration=2.5, save_every=5)
    return float(wj.harmonic_fit(tr.theta, tr.t, 5.0, t_start=1.0)[0]), np.asarray(tr.u_rf).max(0)


def main() -> dict:
    p = wj.default_params()
    rows = []
    for e in LEVELS:
        a0, u = amplitude(p, e)
        a_ce, _ = amplitude(p.replace(d_ce=p.muscles.d_ce / 3), e)
        a_if, _ = amplitude(p.replace(d_if=p.muscles.d_if / 3), e)
        rows.append(dict(e=e, amplitude_deg=np.degrees(a0), d_ce_change=a_ce / a0 - 1, d_if_change=a_if / a0 - 1,
                         max_u_rf=dict(zip(p.names, map(float, u)))))
        print(f"e = {e:4.2f}: amplitude {np.degrees(a0):.3f} deg; d_ce/3 {100 * (a_ce / a0 - 1):+.2f} %, "
              f"d_if/3 {100 * (a_if / a0 - 1):+.2f} %; max u_rf {dict(zip(p.names, np.round(u, 4)))}", flush=True)
    md = ["| e_af = e_ae | θ amplitude (°) | d_ce / 3 | d_if / 3 | max u_rf (FCR, ECRL, ECRB) |", "|---|---|---|---|---|"]
    for r in rows:
        u = ", ".join(f"{v:.3g}" for v in r["max_u_rf"].values())
        md.append(f"| {r['e']:.2f} | {r['amplitude_deg']:.3f} | {100 * r['d_ce_change']:+.2f} % | "
                  f"{100 * r['d_if_change']:+.2f} % | {u} |")
    OUT.with_suffix(".md").write_text("# Regularisation study (benchmarks/regularisation_study.py)\n\n"
                                      + "\n".join(md) + "\n")
    OUT.with_suffix(".json").write_text(json.dumps(rows, indent=1))
    return {"rows": rows}


if __name__ == "__main__":
    main()
