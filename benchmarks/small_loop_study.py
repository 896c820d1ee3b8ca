"""XLA's CPU "small while loop" kernels: which loop-byte threshold to run the library at (issue 15 item 2).

XLA's CPU compiler (jaxlib 0.10) runs each fusion of a ``while`` body as a separate kernel ("thunk").
One RK4 step of the full model is about 150 of them (README "Speed of a trajectory"), so one trajectory
is dispatch-bound.  XLA's ``SmallWhileLoopHoistingPass`` compiles a whole loop whose HLO cost analysis
says it touches fewer than ``xla_cpu_small_while_loop_byte_threshold`` bytes (XLA's default: 1,024) into
ONE function with no kernel dispatch inside.  The option is read from ``XLA_FLAGS`` when the backend
starts (``--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=N``; JAX's per-call
``compiler_options`` cannot set that map field), so each threshold runs in a fresh subprocess.

Workloads (full model, dt = 0.2 ms, the library's defaults otherwise):

* ``traj``: one trajectory, 4 s (e_af = e_ae = 0.2, 0.1 N·m tremor at 5 Hz), simulated s per wall s;
* ``batch{B}``: B = 4, 16, 64, 256 random tremor points (``benchmarks._shared.random_tremor_inputs``), 1 s;
* ``fit``: the 10 s Fig. 3-type recording of ``bench_sim_speed``: the loss, the forward-mode residual
  Jacobian ``res_jac`` (what Levenberg-Marquardt evaluates each step) and reverse-mode ``value_and_grad``;
* ``map``: the default 101² equilibrium + stiffness map.

Each run also reports a checksum of its result, so a threshold that changes an answer shows.

Run: ``python -m benchmarks.small_loop_study [--thresholds 1024,65536,...] [--rounds 1]``; writes
``benchmarks/results/small_loop.{json,md}`` (``--tag T``: ``small_loop_T.*``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
THRESHOLDS = (1024, 16384, 65536, 262144, 1048576)
BATCHES = (4, 16, 64, 256)
WORKLOADS = ("traj",) + tuple(f"batch{b}" for b in BATCHES) + ("fit", "map")


def _timed(fn, *args, repeats=3):
    """(compile of the first call, best of ``repeats`` timed calls, output): ``time_jax`` without warm-up."""
    from benchmarks._timing import time_jax

    r = time_jax(fn, *args, repeats=repeats, warmup=0)
    return r["compile_s"], min(r["runs"]), r["out"]


def worker(name: str) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from wristjax.backend import prepare_cpu_backend

    prepare_cpu_backend()
    import jax.numpy as jnp
    import numpy as np

    import wristjax as wj

    p = wj.default_params()
    if name == "traj":
        inp = wj.make_inputs(3, e_af=0.2, e_ae=0.2, M_e=wj.sinusoid(0.1, 5.0))
        f = jax.jit(lambda i: wj.simulate(p, i, duration=4.0, dt=2e-4, save_every=50).theta)
        c, r, th = _timed(f, inp)
        return dict(compile_s=c, run_s=r, sim_s_per_wall_s=4.0 / r, checksum=float(np.sum(np.asarray(th))))
    if name.startswith("batch"):
        from benchmarks._shared import random_tremor_inputs

        B = int(name[5:])
        inputs = random_tremor_inputs(3, B)
        f = jax.jit(jax.vmap(lambda i: wj.simulate(p, i, duration=1.0, dt=2e-4, theta0=0.0, save_every=10).theta))
        c, r, th = _timed(f, inputs, repeats=2)
        return dict(B=B, compile_s=c, run_s=r, sim_s_per_wall_s=B / r, checksum=float(np.sum(np.asarray(th)[:, -1])))
    if name == "fit":
        from benchmarks import bench_sim_speed as S
        from wristjax.data import load_recording
        from wristjax.inference import make_problem

        if not S.REC.exists():
            S.make_recording()
        rec = load_recording(S.REC)
        meta = json.loads(Path(str(S.REC) + ".json").read_text())
        prob = make_problem(rec, p, free=S.FREE, drive0=meta["drive"])
        z = jnp.asarray(prob.z0)
        cl, rl, lv = _timed(jax.jit(prob.loss), z, repeats=2)
        cj, rj, (_, J) = _timed(jax.jit(prob.res_jac), z, repeats=2)
        cg, rg, (_, g) = _timed(jax.jit(jax.value_and_grad(prob.loss)), z, repeats=2)
        return dict(compile_loss_s=cl, loss_s=rl, loss=float(lv), compile_jac_s=cj, jac_s=rj,
                    jac_checksum=float(jnp.sum(J)), compile_grad_s=cg, grad_s=rg, grad=np.asarray(g).tolist())
    if name == "map":
        f = jax.jit(lambda q: wj.equilibrium_map(q, 101))
        c, r, m = _timed(f, p)
        return dict(compile_s=c, run_s=r, checksum=float(np.nansum(np.asarray(m.theta))))
    raise ValueError(f"unknown workload {name!r}; one of {WORKLOADS}")


def flags_for(threshold: int) -> str:
    """XLA_FLAGS of a run at this threshold (the library's other CPU flag included, as prepare_cpu_backend sets)."""
    from wristjax.backend import CPU_FLAG

    return f"{CPU_FLAG} --xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold={int(threshold)}"


def spawn(name: str, threshold: int) -> dict:
    env = dict(os.environ, XLA_FLAGS=flags_for(threshold), PYTHONPATH=str(ROOT),
               WRISTJAX_CACHE_DIR="off")
    out = subprocess.run([sys.executable, "-m", "benchmarks.small_loop_study", "--worker", name], env=env,
                         cwd=ROOT, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"worker {name} at threshold {threshold} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def report(res: dict, thresholds) -> str:
    base = str(thresholds[0])
    L = ["# XLA CPU small-loop threshold study (issue 15 item 2)", "",
         "Produced by `python -m benchmarks.small_loop_study` (protocol in its docstring); every cell is the best of",
         "the timed calls in a fresh subprocess, the thresholds run in turn within each round, on the 2 shared CPU",
         f"cores: only ratios within one table mean anything.  Baseline column: {base} bytes (XLA's default).", ""]

    def med(t, w, key):
        vals = [r[key] for r in res[str(t)].get(w, [])]
        return statistics.median(vals) if vals else float("nan")

    hdr = "| workload | " + " | ".join(f"{t} B" for t in thresholds) + " |"
    sep = "|---|" + "---|" * len(thresholds)
    L += ["## Run time relative to the default threshold (speed-up; > 1 is faster)", "", hdr, sep]
    rows = [("traj", "run_s", "one trajectory, 4 s"), *[(f"batch{b}", "run_s", f"batch {b} x 1 s") for b in BATCHES],
            ("fit", "loss_s", "fit loss, 10 s"), ("fit", "jac_s", "fit residual Jacobian (forward, LM)"),
            ("fit", "grad_s", "fit loss + reverse gradient"), ("map", "run_s", "101² map")]
    rows = [r for r in rows if r[0] in res[base]]
    for w, key, label in rows:
        b = med(thresholds[0], w, key)
        L.append(f"| {label} | " + " | ".join(f"{b / med(t, w, key):.2f}x" for t in thresholds) + " |")
    L += ["", "## Absolute times [s] (best of the timed calls; compile of the first call in brackets)", "", hdr, sep]
    for w, key, label in rows:
        ck = "compile_s" if key == "run_s" else {"loss_s": "compile_loss_s", "jac_s": "compile_jac_s",
                                                  "grad_s": "compile_grad_s"}[key]
        L.append(f"| {label} | " + " | ".join(f"{med(t, w, key):.4g} ({med(t, w, ck):.3g})" for t in thresholds)
                 + " |")
    L += ["", "## Same answers?", "",
          "Largest relative difference of each run's checksum from the default threshold's:", ""]
    for w, key in [("traj", "checksum"), *[(f"batch{b}", "checksum") for b in BATCHES], ("fit", "loss"),
                   ("fit", "jac_checksum"), ("map", "checksum")]:
        if w not in res[base]:
            continue
        b = med(thresholds[0], w, key)
        d = max(abs(med(t, w, key) - b) / max(abs(b), 1e-300) for t in thresholds)
        L.append(f"- {w} {key}: {d:.2e}")
    if "fit" in res[base]:
        g0 = res[base]["fit"][0]["grad"]
        dg = max(max(abs(a - b) / max(abs(b), 1e-300) for a, b in zip(r["grad"], g0))
                 for t in thresholds for r in res[str(t)]["fit"])
        L += [f"- fit reverse gradient, per component: {dg:.2e}"]
    L.append("")
    return "\n".join(L)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--worker")
    ap.add_argument("--thresholds", default=",".join(map(str, THRESHOLDS)))
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--only", default=",".join(WORKLOADS))
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--tag", default="", help="results go to small_loop_TAG.{json,md}")
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(worker(a.worker)))
        return
    thresholds = [int(x) for x in a.thresholds.split(",")]
    RESULTS.mkdir(exist_ok=True)
    stem = "small_loop" + (f"_{a.tag}" if a.tag else "")
    path = RESULTS / f"{stem}.json"
    if a.report_only:
        res = json.loads(path.read_text())
    else:
        res = {str(t): {} for t in thresholds}
        for rnd in range(a.rounds):
            for w in a.only.split(","):
                for t in thresholds:
                    r = spawn(w, t)
                    res[str(t)].setdefault(w, []).append(r)
                    print(f"round {rnd + 1} {w} threshold {t}: "
                          + ", ".join(f"{k}={v:.4g}" for k, v in r.items() if isinstance(v, float)), flush=True)
                    tmp = path.with_suffix(".json.tmp")
                    tmp.write_text(json.dumps(res, indent=1))
                    tmp.replace(path)
    md = report(res, thresholds)
    (RESULTS / f"{stem}.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
