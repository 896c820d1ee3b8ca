"""Accuracy against cost of the fixed-step RK4 (issue 15 item 1): which dt for which use.

Run: ``python -m benchmarks.accuracy_cost_study`` (about 10 min on a loaded 2-core CPU); writes
``benchmarks/results/accuracy_cost.{json,md}``.

A. Trajectory error vs dt, full model (compliant tendon, spindles, delayed reflex; the reflex delays
   25.8 / 28.6 ms are read at a fractional position where dt does not divide them), 1 s from the
   release equilibrium, against the same model at dt = 0.025 ms:

   * ``low``: direct FES excitation e_af = e_ae = 0.05 and a tremor moment 0.1 N·m at 5 Hz;
   * ``high``: e_af = e_ae = 0.6 and the same tremor moment;
   * ``pulses``: the Fig. 3 protocol (:func:`wristjax.data.fig3_protocol`, 1.5 s, co-contraction from
     0.75 s): extensor bursts at 5 Hz and pulse trains (250 µs, 40 Hz) through the recruitment model.

   Errors are max |θ - θ_ref| [rad] and max |ω - ω_ref| [rad/s] on a common 4 ms grid.  A run whose
   error is not finite or above 1 rad is marked unstable (RK4's stability limit).
   Cost: wall time per simulated second of one trajectory (compiled, median of 3), same process.

B. Fit-loss error vs dt: the loss of :func:`wristjax.inference.make_problem` (sum of squared
   residuals over the noise, 0.02 rad/s) on the 6 s Fig. 3-type recording of
   ``benchmarks/fit_convergence_study.py`` (seed 0) at the true parameters, against the loss at
   dt = 0.05 ms.  A loss error of 0.01 is what matters (the loss itself is about the number of samples).

diffrax does not integrate delay equations; the delay-free comparison with its adaptive Kvaerno5 is
``benchmarks/integrator_study.py`` section A (fixed-step RK4 wins there at the accuracy needed).
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import numpy as np  # noqa: E402

import wristjax as wj  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
DT_REF = 2.5e-5
DTS = [5e-5, 1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 4e-3]
GRID = 4e-3  # every dt above divides it
LOSS_DTS = [5e-5, 1e-4, 2e-4, 5e-4, 1e-3, 2e-3]


def _cases():
    p = wj.default_params()
    tremor = wj.sinusoid(0.1, 5.0)
    out = {"low": (wj.make_inputs(3, e_af=0.05, e_ae=0.05, M_e=tremor), 1.0),
           "high": (wj.make_inputs(3, e_af=0.6, e_ae=0.6, M_e=tremor), 1.0)}
    pr = wj.data.fig3_protocol(duration=1.5, t_cocontraction=0.75)
    out["pulses"] = (wj.data.recording_inputs(3, pr.stim, pr.t), 1.5)
    return p, out


def _run(p, inp, duration, dt, repeats=3):
    every = int(round(GRID / dt))
    f = jax.jit(lambda i: wj.simulate(p, i, duration=duration, dt=dt, save_every=every))
    t0 = time.perf_counter()
    tr = jax.block_until_ready(f(inp))
    compile_s = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(inp))
        runs.append(time.perf_counter() - t0)
    run_s = statistics.median(runs)
    return np.asarray(tr.theta), np.asarray(tr.omega), compile_s, run_s


def section_a() -> dict:
    p, cases = _cases()
    res = {}
    for name, (inp, dur) in cases.items():
        th_r, om_r, c_r, r_r = _run(p, inp, dur, DT_REF, repeats=1)
        rows = []
        for dt in DTS:
            th, om, c, r = _run(p, inp, dur, dt)
            e_th = float(np.max(np.abs(th - th_r)))
            e_om = float(np.max(np.abs(om - om_r)))
            stable = bool(np.isfinite(e_th) and e_th < 1.0)
            rows.append(dict(dt=dt, theta_err=e_th if np.isfinite(e_th) else None,
                             omega_err=e_om if np.isfinite(e_om) else None, stable=stable,
                             wall_per_sim_s=r / dur, sim_s_per_wall_s=dur / r, compile_s=c))
            print(name, rows[-1], flush=True)
        res[name] = dict(duration=dur, ref=dict(dt=DT_REF, wall_per_sim_s=r_r / dur), rows=rows,
                         theta_ptp=float(np.ptp(th_r)), omega_max=float(np.max(np.abs(om_r))))
    return res


def section_b() -> dict:
    import sys  # noqa: PLC0415

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.fit_convergence_study import FREE, case  # noqa: PLC0415
    from wristjax.inference import make_problem  # noqa: PLC0415

    rec, _, truth, tdrv, _ = case(0)
    rows = []
    for dt in LOSS_DTS:
        prob = make_problem(rec, truth, free=FREE, drive0=tdrv, dt=dt)
        z = jax.numpy.asarray(prob.z0)
        f = jax.jit(prob.loss)
        t0 = time.perf_counter()
        loss = float(f(z))
        c = time.perf_counter() - t0
        t0 = time.perf_counter()
        float(f(z))
        r = time.perf_counter() - t0
        rows.append(dict(dt=dt, loss=loss, compile_s=c, eval_s=r))
        print("loss", rows[-1], flush=True)
    ref = rows[0]["loss"]
    for row in rows:
        row["loss_err"] = row["loss"] - ref
    return dict(recording=f"{rec.n} samples at {float(rec.sampling_rate)} Hz", ref_dt=LOSS_DTS[0], rows=rows)


def _fmt(x, f=".2e"):
    return "unstable" if x is None else format(x, f)


def write(res: dict) -> None:
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "accuracy_cost.json").write_text(json.dumps(res, indent=1))
    lines = ["# Accuracy against cost of RK4 (issue 15 item 1)", "",
             "Produced by `python -m benchmarks.accuracy_cost_study` (protocol in its docstring). "
             f"Reference: the same model at dt = {DT_REF * 1e3} ms. Cost: one trajectory, compiled, this machine "
             "(2 shared cores: compare within a column only).", ""]
    for name, r in res["trajectory"].items():
        lines += [f"## {name} (θ peak to peak {r['theta_ptp']:.3g} rad, max |ω| {r['omega_max']:.3g} rad/s, "
                  f"{r['duration']} s)", "",
                  "| dt [ms] | max θ error [rad] | max ω error [rad/s] | wall per simulated s [s] | sim-s / wall-s |",
                  "|---|---|---|---|---|"]
        for row in r["rows"]:
            lines.append(f"| {row['dt'] * 1e3:g} | {_fmt(row['theta_err'])} | {_fmt(row['omega_err'])} | "
                         f"{row['wall_per_sim_s']:.3g} | {row['sim_s_per_wall_s']:.3g} |")
        lines.append("")
    if "loss" in res:
        lb = res["loss"]
        lines += [f"## Fit loss ({lb['recording']}, truth; error against dt = {lb['ref_dt'] * 1e3} ms)", "",
                  "| dt [ms] | loss | loss error | eval wall [s] | compile [s] |", "|---|---|---|---|---|"]
        for row in lb["rows"]:
            lines.append(f"| {row['dt'] * 1e3:g} | {row['loss']:.6f} | {row['loss_err']:+.2e} | {row['eval_s']:.3g} | "
                         f"{row['compile_s']:.3g} |")
    (RESULTS / "accuracy_cost.md").write_text("\n".join(lines) + "\n")


def main() -> None:
    res = dict(trajectory=section_a())
    write(res)
    res["loss"] = section_b()
    write(res)


if __name__ == "__main__":
    main()
