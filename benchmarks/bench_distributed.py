"""Two processes (jax.distributed, one CPU device each) against one: an equilibrium map and a tremor batch.

    python benchmarks/bench_distributed.py [--n 401] [--runs 4096] [--duration 0.5] [--out benchmarks/results]

Each configuration starts fresh worker processes on localhost (a free port, gloo CPU collectives).
Every worker times, after a barrier, the first call (compile + run) and a second call (run only) of
the sharded computation (:func:`wristjax.distributed.sharded_points` over the global mesh) followed
by :func:`wristjax.distributed.gather` (the whole result on every process).  Process 0 saves the
gathered arrays; the parent compares the 2-process result with the 1-process one (max |diff|,
identical statuses) and writes ``distributed.json`` and ``distributed.md``.  The speed-up is the
ratio of the run-only wall times measured in the same invocation; the load average is recorded
(a shared machine makes it small, or < 1).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def worker(a) -> None:
    from wristjax.backend import prepare_cpu_backend  # noqa: PLC0415  (XLA_FLAGS before JAX starts)

    prepare_cpu_backend()
    from wristjax import distributed as D  # noqa: PLC0415

    if a.nproc > 1:
        D.initialize(f"127.0.0.1:{a.port}", a.nproc, a.pid, timeout_s=300)
    import jax  # noqa: PLC0415

    jax.config.update("jax_enable_x64", True)
    import wristjax as wj  # noqa: PLC0415
    from wristjax.statics.arguments import static_options, u_h_vector  # noqa: PLC0415
    from wristjax.sweeps import _map_fn  # noqa: PLC0415  (the per-shard map kernel of the distributed sweep)

    p = wj.default_params()
    n = a.n
    levels = np.linspace(0.0, 1.0, n)
    I, K = np.repeat(np.arange(n), n), np.tile(np.arange(n), n)
    fn = _map_fn(static_options(variant="full", stiffness_method="implicit"))
    rep = (p, levels, np.asarray(u_h_vector(p, None)), np.asarray(0.0))
    rng = np.random.default_rng(0)
    B = a.runs
    x = (rng.uniform(0.05, 0.4, B), rng.uniform(0.05, 0.4, B), np.full(B, 0.05), rng.uniform(3, 10, B), np.zeros(B))
    kw = dict(duration=a.duration, dt=2e-4, save_every=10)
    jobs = {"map": lambda: D.gather(D.sharded_points(fn, (I, K), rep), n=n * n),
            "tremor": lambda: D.gather(D.sharded_tremor_points(p, "full", *x, 0.05, **kw), n=B)}
    times, results = {}, {}
    for name, job in jobs.items():
        t = []
        for _ in range(2):
            D.barrier(f"bench-{name}")
            t0 = time.perf_counter()
            results[name] = job()
            t.append(time.perf_counter() - t0)
        times[name] = dict(first_s=t[0], run_s=t[1])
    if a.pid == 0:
        m = results["map"]
        met, ok, st = results["tremor"]
        np.savez(a.save, **{f"map_{k}": v for k, v in m.items()}, tremor_ok=ok, tremor_status=st,
                 **{f"tremor_{k}": np.asarray(getattr(met, k)) for k in met._fields})
        print("TIMES", json.dumps(times), flush=True)


def launch(nproc, a, save) -> dict:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)
    cmd = [sys.executable, __file__, "--worker", "--n", str(a.n), "--runs", str(a.runs), "--duration",
           str(a.duration), "--nproc", str(nproc), "--port", str(port), "--save", save]
    t0 = time.perf_counter()
    procs = [subprocess.Popen(cmd + ["--pid", str(i)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for i in range(nproc)]
    outs = [pr.communicate(timeout=3600) for pr in procs]
    for pr, (_, se) in zip(procs, outs):
        if pr.returncode != 0:
            raise RuntimeError(f"{nproc}-process worker failed:\n{se[-3000:]}")
    line = [ln for ln in outs[0][0].splitlines() if ln.startswith("TIMES")][0]
    return dict(json.loads(line[len("TIMES "):]), total_wall_s=time.perf_counter() - t0)


def compare(f1, f2) -> dict:
    with np.load(f1) as a, np.load(f2) as b:
        out = {}
        for pre in ("map", "tremor"):
            keys = [k for k in a.files if k.startswith(pre + "_") and k not in (f"{pre}_status", f"{pre}_ok")]
            d, rel, per = 0.0, 0.0, {}
            nan_same = True
            for k in keys:
                x, y = a[k].astype(float), b[k].astype(float)
                nan_same &= bool(np.all(np.isnan(x) == np.isnan(y)))
                dk = float(np.nanmax(np.abs(x - y), initial=0.0))
                per[k] = dict(max_abs_diff=dk, max_abs_value=float(np.nanmax(np.abs(x), initial=0.0)))
                d = max(d, dk)
                rel = max(rel, dk / max(per[k]["max_abs_value"], 1e-300))  # scaled by the field's largest value
            out[pre] = dict(max_abs_diff=d, max_rel_diff=rel, per_field=per, nan_positions_same=nan_same,
                            status_same=bool(np.all(a[f"{pre}_status"] == b[f"{pre}_status"])))
        return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=401, help="grid points per axis of the map")
    ap.add_argument("--runs", type=int, default=4096, help="tremor runs in the batch")
    ap.add_argument("--duration", type=float, default=0.5, help="simulated time per tremor run [s]")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--nproc", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--pid", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--save", default="", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        worker(a)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        load0 = os.getloadavg()
        one = launch(1, a, str(Path(tmp) / "one.npz"))
        two = launch(2, a, str(Path(tmp) / "two.npz"))
        load1 = os.getloadavg()
        eq = compare(Path(tmp) / "one.npz", Path(tmp) / "two.npz")
    res = dict(n=a.n, runs=a.runs, duration_s=a.duration, cpu_count=os.cpu_count(), loadavg_before=load0,
               loadavg_after=load1, one_process=one, two_processes=two, equality=eq,
               speedup_run={k: one[k]["run_s"] / two[k]["run_s"] for k in ("map", "tremor")})
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "distributed.json").write_text(json.dumps(res, indent=1))
    lines = [f"# 2 processes vs 1 (jax.distributed, 1 CPU device each, localhost)", "",
             f"{a.n}x{a.n} equilibrium map (full variant); {a.runs} tremor runs of {a.duration} s (dt 2e-4 s). "
             f"{os.cpu_count()} CPU cores; load average before {load0[0]:.2f}, after {load1[0]:.2f} "
             "(the cores are shared with other work).", "",
             "| job | 1 process: first call [s] | run [s] | 2 processes: first call [s] | run [s] | speed-up (run) "
             "| max abs diff | max diff / field's max | statuses identical |", "|---|---|---|---|---|---|---|---|---|"]
    for k in ("map", "tremor"):
        lines.append(f"| {k} | {one[k]['first_s']:.2f} | {one[k]['run_s']:.2f} | {two[k]['first_s']:.2f} | "
                     f"{two[k]['run_s']:.2f} | {res['speedup_run'][k]:.2f} | {eq[k]['max_abs_diff']:.3g} | "
                     f"{eq[k]['max_rel_diff']:.3g} | "
                     f"{eq[k]['status_same']} |")
    lines += ["", "first call = compile + run + gather; run = second call (compiled) + gather; "
              "NaN positions identical: " + ", ".join(f"{k} {eq[k]['nan_positions_same']}" for k in eq)]
    (a.out / "distributed.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
