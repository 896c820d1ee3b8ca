"""The Whittle likelihood with the model spectrum simulated from the nonlinear model (issue 14, item 4).

``wristjax.fit_whittle(..., spectrum="simulated")`` (:mod:`wristjax.inference.whittle_sim`) replaces the
linearised spectrum by the pooled autocovariance of R drive realisations of the nonlinear model (common
random numbers, differentiable by forward mode).  Two questions, two parts:

* ``sensitivity``: are the simulated spectrum's derivatives usable?  Per model and condition (rest, FES on
  at u_c0 = 0.5 of C0; coverage seed 0's truth and drive) the forward-mode ∂log Ī/∂(k_p, b_p, F0) against
  central differences at relative steps 1e-2..1e-5, and the growth of the pathwise tangent dω(t)/dk_p of
  4 realisations over 14 s (with the divergence of a 1e-9 relative perturbation of k_p as its check).
* ``dt``: the simulation step's effect on the rate and its band powers (dt = 0.5, 1 ms against 0.2 ms).
* ``coverage``: does it remove the simplified model's F0 bias (linear spectrum: F0 80 %, mean rel. error
  −10 %)?  The 20 seeds of ``benchmarks/whittle_coverage.py`` (simplified), fitted with the simulated
  spectrum (R = 32, dt = 1 ms), side by side with the linear fits of ``whittle_coverage_rows.json``.

Run: ``python benchmarks/simulated_spectrum_study.py [sensitivity|dt|coverage|report] [n_seeds]`` (every part
and the report by default; coverage ≈ 15 min, sensitivity ≈ 6 min on the 2-core CPU).  Writes
``benchmarks/results/simulated_spectrum.{json,md}``.
"""

from __future__ import annotations

import json
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import whittle_coverage as wc  # noqa: E402  (sets x64 and prepares the CPU backend)

import jax  # noqa: E402
import numpy as np  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.inference.whittle_fit import make_whittle_problem  # noqa: E402
from wristjax.inference.whittle_sim import _n_buffer, simulated_rates  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
JSON = OUT / "simulated_spectrum.json"
SIM = dict(n_realisations=32, dt=1e-3)
STEPS = (1e-2, 1e-3, 1e-4, 1e-5)


def _c0_point(p0):
    return tuple(float(v) for v in wj.f0(wj.zero_torque_curve(p0), wc.U_C0))


def _load():
    return json.loads(JSON.read_text()) if JSON.exists() else {}


def _save(key, value):
    d = _load()
    d[key] = value
    OUT.mkdir(parents=True, exist_ok=True)
    tmp = JSON.with_suffix(".tmp")
    tmp.write_text(json.dumps(d, indent=1))
    tmp.replace(JSON)


def sensitivity():
    p0 = wj.default_params()
    ea, ee = _c0_point(p0)
    rows, tang = [], []
    for variant in ("full", "simplified"):
        rec, truth = wc.make_case(0, p0, ea, ee, variant)
        prob = make_whittle_problem(rec, p0, free=wc.FREE, variant=variant, spectrum="simulated",
                                    sim_options=dict(n_realisations=8, dt=1e-3))
        x0 = np.array([fp.start for fp in prob.spec])
        L = np.asarray(prob.evaluate(x0)[1])
        for j, name in enumerate(prob.names[:3]):
            for s in np.unique(prob.seg_index):
                m = prob.seg_index == s
                row = dict(variant=variant, segment=prob.segments[s].label or str(s), name=name,
                           ad_max=float(np.abs(L[m, j]).max()), fd_max={}, fd_rel_err={})
                rows.append(row)
            for h_rel in STEPS:
                h = h_rel * x0[j]
                xp, xm = x0.copy(), x0.copy()
                xp[j] += h
                xm[j] -= h
                fd = (np.log(np.asarray(prob.expected(xp))) - np.log(np.asarray(prob.expected(xm)))) / (2 * h)
                for r, s in zip(rows[-len(np.unique(prob.seg_index)):], np.unique(prob.seg_index), strict=True):
                    m = prob.seg_index == s
                    r["fd_max"][f"{h_rel:g}"] = float(np.abs(fd[m]).max())
                    r["fd_rel_err"][f"{h_rel:g}"] = float(np.abs(fd[m] - L[m, j]).max() / np.abs(L[m, j]).max())
            print(json.dumps(rows[-1]), flush=True)
        # pathwise tangent growth
        drv = wj.TremorDrive(truth["drive_f0"], truth["drive_half_width"], truth["drive_rms"])
        keys = jax.random.split(jax.random.PRNGKey(3), 4)
        nb = _n_buffer(p0, 1e-3)
        kp = float(p0.joint.k_p)
        for cond, (a, b) in (("rest", (0.0, 0.0)), ("FES on", (ea, ee))):
            def w(k, a=a, b=b):
                return simulated_rates(p0.replace(k_p=k), drv, a, b, keys, n=1400, fs=100.0, dt=1e-3, burn=0.0,
                                       variant=variant, n_buffer=nb)
            y, dy = (np.asarray(v) for v in jax.jit(lambda k, w=w: jax.jvp(w, (k,), (1.0,)))(kp))
            y2 = np.asarray(jax.jit(w)(kp * (1 + 1e-9)))
            sep = np.abs(y2 - y) / (1e-9 * kp)
            win = [slice(i, i + 100) for i in range(0, 1400, 200)]
            tang.append(dict(variant=variant, condition=cond, t_s=[i * 2.0 for i in range(len(win))],
                             max_tangent=[float(np.abs(dy[:, sl]).max()) for sl in win],
                             max_divergence_1e9=[float(sep[:, sl].max()) for sl in win],
                             max_rate=[float(np.abs(y[:, sl]).max()) for sl in win]))
            print(json.dumps(tang[-1]), flush=True)
    _save("sensitivity", dict(rows=rows, tangent=tang, setup="coverage seed 0 truth and drive; R = 8, dt 1 ms; "
                                                            "x at the fit's start (defaults)"))


def dt_check():
    """The simulated spectrum's step: 16 realisations of 8 s (2 s burn-in, 6 s kept) at dt = 0.5 and 1 ms
    against 0.2 ms with the same drive samples (defaults, drive 5 Hz / 0.3 Hz / 0.02 N·m), per model and
    condition: the rms trajectory difference relative to the rate's rms, and Hann-window band powers."""
    p0 = wj.default_params()
    ea, ee = _c0_point(p0)
    drv = wj.TremorDrive(5.0, 0.3, 0.02)
    keys = jax.random.split(jax.random.PRNGKey(1), 16)
    nb = _n_buffer(p0, 2e-4)
    bands = [(1, 3), (3, 6), (6, 10), (10, 15)]
    rows = []
    for variant in ("full", "simplified"):
        for cond, (a, b) in (("rest", (0.0, 0.0)), ("FES on", (ea, ee))):
            def rates(dt, a=a, b=b, variant=variant):
                return np.asarray(jax.jit(lambda k: simulated_rates(p0, drv, a, b, k, n=600, fs=100.0, dt=dt, burn=2.0,
                                                                    variant=variant, n_buffer=nb))(keys))
            ref = rates(2e-4)
            ff = np.fft.rfftfreq(600, 0.01)
            Pr = np.mean(np.abs(np.fft.rfft(ref * np.hanning(600), axis=1)) ** 2, 0)
            for dt in (5e-4, 1e-3):
                w = rates(dt)
                P = np.mean(np.abs(np.fft.rfft(w * np.hanning(600), axis=1)) ** 2, 0)
                rows.append(dict(variant=variant, condition=cond, dt_ms=dt * 1e3,
                                 rel_traj=float(np.sqrt(np.mean((w - ref) ** 2) / np.mean(ref ** 2))),
                                 band_ratio=[float(P[(ff >= lo) & (ff < hi)].sum() / Pr[(ff >= lo) & (ff < hi)].sum())
                                             for lo, hi in bands]))
                print(json.dumps(rows[-1]), flush=True)
    _save("dt_check", rows)


def coverage(n_seeds=20):
    p0 = wj.default_params()
    ea, ee = _c0_point(p0)
    rows = []
    t_all = time.time()
    for seed in range(n_seeds):
        rec, truth = wc.make_case(seed, p0, ea, ee, "simplified")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            row = wc.whittle_case(rec, truth, p0, variant="simplified", hessian=False, spectrum="simulated",
                                  sim_options=SIM)
        row["seed"] = seed
        rows.append(row)
        print(json.dumps({"seed": seed, "status": row["status"], "steps": row["n_steps"],
                          "wall_s": round(row["wall_s"], 1), **{n: round(row[n]["z"], 2) for n in wc.REPORT}}),
              flush=True)
        _save("coverage_rows", rows)
    _save("coverage_meta", dict(n_seeds=n_seeds, wall_s=time.time() - t_all, sim_options=SIM))


def report():
    d = _load()
    lines = ["# The Whittle likelihood with a simulated model spectrum (`spectrum=\"simulated\"`)", "",
             "`python benchmarks/simulated_spectrum_study.py` (module docstring).  All on the 2-core CPU.", ""]
    if "sensitivity" in d:
        s = d["sensitivity"]
        lines += ["## Are its derivatives usable?", "", s["setup"] + ".  max over a segment's bins of "
                  "|∂log Ī/∂x| by forward mode and by central differences at relative step h:", "",
                  "| model | segment | x | forward mode | " + " | ".join(f"FD h={h:g}" for h in STEPS) + " |",
                  "|---|---|---|---|" + "---|" * len(STEPS)]
        for r in s["rows"]:
            lines.append(f"| {r['variant']} | {r['segment']} | {r['name']} | {r['ad_max']:.3g} | "
                         + " | ".join(f"{r['fd_max'][f'{h:g}']:.3g}" for h in STEPS) + " |")
        dev = max(abs(d_ / a_ - 1) for r in s["tangent"]
                  for a_, d_ in zip(r["max_tangent"], r["max_divergence_1e9"], strict=True))
        lines += ["", "Pathwise tangent max |dω/dk_p| [rad/s per N·m/rad] in 1 s windows starting at t (4 drive "
                  "realisations from the release equilibrium, no burn-in, every 2 s); the divergence of a 1e-9 "
                  "relative perturbation of k_p, per unit k_p, is within "
                  f"{100 * dev:.1f}"
                  " % of it in every window:", "",
                  "| model | condition | " + " | ".join(f"t = {t:g} s" for t in s["tangent"][0]["t_s"]) + " |",
                  "|---|---|" + "---|" * len(s["tangent"][0]["t_s"])]
        for r in s["tangent"]:
            lines.append(f"| {r['variant']} | {r['condition']} | " + " | ".join(f"{v:.3g}" for v in r["max_tangent"])
                         + " |")
        lines.append("")
    if "dt_check" in d:
        lines += ["## Its step (dt)", "", "16 realisations of 8 s (6 s kept) at dt against 0.2 ms, same drive "
                  "samples (defaults; drive 5 Hz / 0.3 Hz / 0.02 N·m): rms trajectory difference over the rate's rms, "
                  "and the band powers' ratio (1-3 / 3-6 / 6-10 / 10-15 Hz):", "",
                  "| model | condition | dt [ms] | trajectory | band power ratios |", "|---|---|---|---|---|"]
        for r in d["dt_check"]:
            lines.append(f"| {r['variant']} | {r['condition']} | {r['dt_ms']:g} | {r['rel_traj']:.2e} | "
                         + " / ".join(f"{v:.4f}" for v in r["band_ratio"]) + " |")
        lines.append("")
    if "coverage_rows" in d:
        rows = d["coverage_rows"]
        sim = wc.summarise(rows, wc.REPORT)
        lin_path = OUT / "whittle_coverage_rows.json"
        lin_rows = json.loads(lin_path.read_text())[: len(rows)] if lin_path.exists() else []
        lin = wc.summarise(lin_rows, wc.REPORT) if lin_rows else {}
        meta = d.get("coverage_meta", {})
        w = [r["wall_s"] for r in rows]
        lines += ["## Simplified-model coverage, simulated against linear spectrum", "",
                  f"{len(rows)} seeds of `benchmarks/whittle_coverage.py` (simplified model), sandwich errors; "
                  f"simulated: R = {SIM['n_realisations']}, dt = {SIM['dt'] * 1e3:g} ms, exact Hessian not "
                  f"computed; median fit {np.median(w):.1f} s, first {w[0]:.1f} s (compile)"
                  + (f", total {meta['wall_s']:.0f} s" if "wall_s" in meta else "") + ".  "
                  "Inside 2 s.e. / mean error in s.e. / mean rel. error:", "",
                  "| parameter | simulated spectrum | linear spectrum (whittle_coverage_rows.json) |", "|---|---|---|"]
        for n in wc.REPORT:
            a = sim[n]
            cell = lambda s: (f"{100 * s['coverage_2se']:.0f} % / {s['mean_error_se']:+.2f} / "  # noqa: E731
                              f"{100 * s['mean_rel_error']:+.1f} %")
            lines.append(f"| `{n}` | {cell(a)} | {cell(lin[n]) if n in lin else '–'} |")
        lines.append("")
    (OUT / "simulated_spectrum.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "all"
    if what in ("sensitivity", "all"):
        sensitivity()
    if what in ("dt", "all"):
        dt_check()
    if what in ("coverage", "all"):
        coverage(int(sys.argv[2]) if len(sys.argv) > 2 else 20)
    report()
