"""Benchmark: the equilibrium + stiffness map (issues 3, 15) against its reference path and SciPy.

``python -m benchmarks.bench_maps [--quick] [--baseline DIR]`` prints the JSON of :func:`run`.

* the table map (``equilibrium_map(method="tables")``, the default) and the reference scan path
  (``method="scan"``: today's algorithm, one Newton polish of 3 steps per point) compiled and timed
  in the same process, interleaved (ABAB), with their answers compared (statuses, θ*, k_c);
* ``--baseline DIR``: the same map timed by another checkout (``PYTHONPATH=DIR``, e.g. the main
  before this change) and by this tree, each in fresh processes, with XLA's CPU pool at one thread
  and at the core count (``PJRT_NPROC``; two alternating rounds), and the baseline once more with its
  own settings: ratios at the same pool, and "as shipped" (this tree's guard sets a one-thread pool,
  ``wristjax.backend``; a baseline from before the guard ran with the full pool);
* flops of each compiled map (XLA ``cost_analysis`` and the HLO count with loop trip counts of
  :func:`benchmarks.bench_xla.hlo_flops`) against the CPU's float64 peak *measured* here with a
  large matmul (all threads);
* a NumPy/SciPy point-by-point baseline (benchmarks/reference_numpy.py) on a subset, per point.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

# the environment before prepare_cpu_backend() adds its XLA flags: the baseline subprocess starts
# from it, so an older checkout runs with its own backend settings, not this tree's
_ENV0 = dict(os.environ)

_BASE_SNIPPET = r"""
import json, sys, time, jax
jax.config.update("jax_enable_x64", True)
import wristjax as wj
getattr(wj, "prepare_cpu_backend", lambda: None)()  # older checkouts have none: their own defaults
n, reps = int(sys.argv[1]), int(sys.argv[2])
f = jax.jit(lambda p: wj.equilibrium_map(p, n))
p = wj.default_params()
t0 = time.perf_counter(); jax.block_until_ready(f(p)); first = time.perf_counter() - t0
runs = []
for _ in range(reps):
    t0 = time.perf_counter(); jax.block_until_ready(f(p)); runs.append(time.perf_counter() - t0)
print(json.dumps(dict(first_s=first, runs=runs)))
"""


def measured_peak_f64(n: int = 2048, repeats: int = 5) -> dict:
    """The CPU's float64 rate on a large matmul (2 n³ flops per product), best of ``repeats``."""
    import jax
    import jax.numpy as jnp

    a = jax.random.normal(jax.random.PRNGKey(0), (n, n), jnp.float64)
    f = jax.jit(lambda x: x @ x)
    jax.block_until_ready(f(a))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(a))
        best = min(best, time.perf_counter() - t0)
    return dict(peak_flops=2.0 * n ** 3 / best, n=n, best_s=best)


def _flops(compiled) -> dict:
    from .bench_xla import _xla_cost, hlo_flops

    xla = _xla_cost(compiled)
    mine = hlo_flops(compiled.as_text())
    return dict(xla_flops=float(xla.get("flops", float("nan"))), hlo_flops_with_trips=mine["flops"],
                hlo_transcendentals=mine["transcendentals"], unknown_trip_loops=mine["unknown_trip_loops"])


def _commit(tree: str) -> str:
    """The short commit of a checkout (the results name it, not the machine's path)."""
    r = subprocess.run(["git", "-C", tree, "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return r.stdout.strip() or "an unnamed tree"


def _subprocess_map(tree: str, n: int, reps: int, pool: str | None) -> dict:
    """The ``n``² map of checkout ``tree`` timed in a fresh process (``pool``: its PJRT_NPROC, None: unset)."""
    env = dict(_ENV0, PYTHONPATH=tree, WRISTJAX_CACHE_DIR="off")
    env.pop("PJRT_NPROC", None)
    if pool is not None:
        env["PJRT_NPROC"] = pool
    r = subprocess.run([sys.executable, "-c", _BASE_SNIPPET, str(n), str(reps)], env=env, capture_output=True,
                       text=True, check=True, cwd=tree)
    return json.loads(r.stdout.strip().splitlines()[-1])


def _pool_table(baseline: str, n: int, reps: int, f_tables, p, runs_tables: list, ratios: dict) -> dict:
    """The map of ``baseline`` and of this tree, each in fresh processes with a one-thread pool and with the
    full pool (PJRT_NPROC = the core count), two alternating rounds, plus this process's own table map
    timed again; fills ``ratios`` (same pool, and as shipped) and returns the timing rows."""
    import jax

    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    full = str(os.cpu_count() or 1)
    rows, med = {}, {}
    cells = [(who, tree, pool) for pool in ("1", full) for who, tree in (("baseline", baseline), ("this_tree", here))]
    got = {c[0] + "_pool" + c[2]: [] for c in cells}
    firsts = dict.fromkeys(got, 0.0)
    for _ in range(2):
        for who, tree, pool in cells:
            d = _subprocess_map(tree, n, reps, pool)
            got[f"{who}_pool{pool}"] += d["runs"]
            firsts[f"{who}_pool{pool}"] = d["first_s"]
    # the baseline with no PJRT_NPROC at all: what its users ran (its own backend settings)
    own = _subprocess_map(baseline, n, reps, None)
    got["baseline_as_shipped"], firsts["baseline_as_shipped"] = own["runs"], own["first_s"]
    after = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(f_tables(p))
        after.append(time.perf_counter() - t0)
    got["this_tree_in_process"] = runs_tables + after
    for k, v in got.items():
        med[k] = float(np.median(v))
        rows[f"map_{n}x{n}_{k}"] = dict(run_s=med[k], runs=v, n=n * n, per_item_s=med[k] / (n * n),
                                        first_call_s=firsts.get(k), note=(
                                            f"PYTHONPATH=<checkout of {_commit(baseline)}>" if "baseline" in k
                                            else "this tree") + ", fresh process" * ("in_process" not in k))
    ratios[f"map_{n}_vs_baseline_same_pool_1_thread"] = med["baseline_pool1"] / med["this_tree_pool1"]
    ratios[f"map_{n}_vs_baseline_same_pool_{full}_threads"] = med[f"baseline_pool{full}"] / med[f"this_tree_pool{full}"]
    ratios[f"map_{n}_vs_baseline_as_shipped"] = med["baseline_as_shipped"] / med["this_tree_in_process"]
    return rows


def run(quick: bool = True, baseline: str | None = None) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from wristjax.backend import prepare_cpu_backend  # noqa: PLC0415

    prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)
    import wristjax as wj

    from . import reference_numpy as ref

    p = wj.default_params()
    out = {"timings": {}, "ratios": {}, "checks": {}, "notes": []}
    n = 21 if quick else 101
    reps = 2 if quick else 5
    fns, comp = {}, {}
    for meth in ("tables", "scan"):
        f = jax.jit(lambda q, meth=meth: wj.equilibrium_map(q, n, method=meth))
        t0 = time.perf_counter()
        comp[meth] = f.lower(p).compile()
        out["timings"][f"map_{n}x{n}_{meth}_compile"] = dict(run_s=time.perf_counter() - t0, n=1, repeats=1,
                                                             note="lower + compile, cold in this process")
        fns[meth] = comp[meth]
    res = {m: jax.block_until_ready(f(p)) for m, f in fns.items()}
    runs = {m: [] for m in fns}
    for _ in range(reps):  # interleaved ABAB
        for m, f in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(p))
            runs[m].append(time.perf_counter() - t0)
    med = {m: float(np.median(v)) for m, v in runs.items()}
    for m in fns:
        out["timings"][f"map_{n}x{n}_full_with_stiffness_{m}"] = dict(
            run_s=med[m], runs=runs[m], repeats=reps, n=n * n, per_item_s=med[m] / (n * n),
            note=f"equilibrium_map(method='{m}'); device {jax.devices()[0].device_kind}")
    out["ratios"][f"map_{n}_tables_vs_scan_same_run"] = med["scan"] / med["tables"]
    a, b = res["scan"], res["tables"]
    out["checks"]["status_counts"] = b.status_counts()
    out["checks"]["statuses_equal_tables_vs_scan"] = bool(np.all(np.asarray(a.status) == np.asarray(b.status)))
    for fld in ("theta", "k_c", "k_total", "residual"):
        out["checks"][f"max_abs_{fld}_tables_minus_scan"] = float(np.max(np.abs(np.asarray(getattr(a, fld))
                                                                               - np.asarray(getattr(b, fld)))))
    # flops against the measured float64 peak
    peak = measured_peak_f64(1024 if quick else 2048)
    out["checks"]["cpu_peak_gflops_f64_measured_matmul"] = peak["peak_flops"] / 1e9
    for m in fns:
        fl = _flops(comp[m])
        fl["achieved_gflops"] = fl["hlo_flops_with_trips"] / med[m] / 1e9
        fl["fraction_of_measured_peak"] = fl["hlo_flops_with_trips"] / med[m] / peak["peak_flops"]
        out["checks"][f"flops_{m}"] = fl
    out["notes"].append(f"peak: jit(x @ x) float64 {peak['n']}² best of 5 = {peak['best_s']:.4f} s, all threads")
    if baseline:
        out["timings"].update(_pool_table(baseline, n, reps, fns["tables"], p, runs["tables"], out["ratios"]))
        out["notes"].append(
            "pool: PJRT_NPROC, the size of XLA's CPU thread pool. This tree's prepare_cpu_backend sets it to 1 "
            "(the LAPACK deadlock guard, wristjax.backend); the baseline may know no such guard and then runs "
            "with the full pool. 'as shipped' compares each tree with its own setting; 'same pool' sets both.")
    # SciPy baseline on a subset
    r = b
    Pn = ref.numpy_params(p)
    rng = np.random.default_rng(0)
    k_sub = 4 if quick else 12
    idx = [(0, 0), (n - 1, n - 1)] + [tuple(rng.integers(0, n, 2)) for _ in range(k_sub - 2)]
    dth, dk = 0.0, 0.0
    t0 = time.perf_counter()
    for i, k in idx:
        ef, ee = float(r.e_af[i, k]), float(r.e_ae[i, k])
        th, status = ref.equilibrium_np(ef, ee, Pn)
        kf = ref.stiffness_fd_np(th, ef, ee, Pn)
        dth = max(dth, abs(th - float(r.theta[i, k])))
        if status == "converged":
            dk = max(dk, abs(kf["k_c"] - float(r.k_c[i, k])))
    base_pp = (time.perf_counter() - t0) / len(idx)
    out["timings"]["scipy_point_by_point"] = dict(run_s=base_pp * len(idx), repeats=1, n=len(idx),
                                                  per_item_s=base_pp, note="reference_numpy.equilibrium_np + "
                                                  "stiffness_fd_np (brentq, central FD)")
    out["checks"]["max_abs_theta_diff_vs_scipy_rad"] = dth
    out["checks"]["max_abs_k_c_diff_vs_scipy_Nm_per_rad"] = dk
    out["ratios"][f"maps_{n}_vs_scipy_per_point"] = base_pp / (med["tables"] / (n * n))
    c = wj.zero_torque_curve(p, 201)
    kc = np.asarray(c.k_c)[np.asarray(c.valid)]
    out["checks"]["C0_k_c_min_max"] = [float(kc.min()), float(kc.max())]
    out["notes"].append(f"load average at end: {open('/proc/loadavg').read().split()[:3]}")
    return out


if __name__ == "__main__":
    base = sys.argv[sys.argv.index("--baseline") + 1] if "--baseline" in sys.argv else None
    print(json.dumps(run(quick="--quick" in sys.argv, baseline=base), indent=2, default=float))
