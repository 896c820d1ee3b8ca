"""The hot path before and after its optimisation (issue 7, item 5), side by side in one process.

Profiling the map and tremor workloads showed the time in two places of ``wristjax/muscle.py``:

* the steady state of one muscle nested a spindle solve (12 Chandrupatla steps) inside the fibre
  solve (12 more): 13 µs per muscle evaluation, nearly all of the map's time (about 5 evaluations of
  3 muscles per grid point);
* the compliant-tendon CE velocity (and the intrafusal one) took 8 safeguarded Newton steps per RK4
  stage: about half of a tremor simulation.

Both were replaced by exact reformulations (explicit spindle balance in the intrafusal length: one
10-step Newton solve; the force balance as a quadratic on each force-velocity branch: closed form).
``benchmarks/legacy_muscle.py`` keeps the old code; this module times the same public calls with the
old code patched in ("before") and with the library as it is ("after"), and checks the answers agree.

Workloads: ``equilibrium_map`` (full model with implicit stiffness; quick 31², full 101²) and a batch
of full-model tremor simulations (quick 16 × 0.5 s, full 64 × 1 s; dt = 0.2 ms).
"""

from __future__ import annotations

import numpy as np


def run(quick: bool = True) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from wristjax.backend import prepare_cpu_backend  # noqa: PLC0415

    prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)
    import wristjax as wj

    from ._shared import random_tremor_inputs
    from ._timing import time_jax
    from .legacy_muscle import patched

    n = 31 if quick else 101
    B, T = (16, 0.5) if quick else (64, 1.0)
    reps = 3
    p = wj.default_params()
    inputs = random_tremor_inputs(3, B)

    def workloads():
        fmap = jax.jit(lambda q: wj.equilibrium_map(q, n))
        ftrem = jax.jit(jax.vmap(lambda i: wj.simulate(p, i, duration=T, theta0=0.0, save_every=10).theta))
        tm = time_jax(fmap, p, repeats=reps)
        tt = time_jax(ftrem, inputs, repeats=reps)
        return tm, tt

    with patched():
        before_map, before_trem = workloads()
    after_map, after_trem = workloads()

    timings, ratios, checks = {}, {}, {}
    for tag, tm, tt in (("before", before_map, before_trem), ("after", after_map, after_trem)):
        timings[f"hotpath_map_{n}x{n}_{tag}"] = dict(compile_s=tm["compile_s"], run_s=tm["run_s"], n=n * n,
                                                     per_item_s=tm["run_s"] / n ** 2, repeats=reps,
                                                     note=f"equilibrium_map, {tag} the muscle hot-path change")
        timings[f"hotpath_tremor_{B}x{T}s_{tag}"] = dict(compile_s=tt["compile_s"], run_s=tt["run_s"], n=B,
                                                        per_item_s=tt["run_s"] / B, repeats=reps,
                                                        note=f"vmap(simulate) full model, {tag} the change")
    ratios["hotpath_map_run_before_over_after"] = before_map["run_s"] / after_map["run_s"]
    ratios["hotpath_map_compile_before_over_after"] = before_map["compile_s"] / after_map["compile_s"]
    ratios["hotpath_tremor_run_before_over_after"] = before_trem["run_s"] / after_trem["run_s"]
    ratios["hotpath_tremor_compile_before_over_after"] = before_trem["compile_s"] / after_trem["compile_s"]
    mb, ma = before_map["out"], after_map["out"]
    ok = np.asarray(ma.status) == 0
    checks["hotpath_same_status"] = float(np.all(np.asarray(mb.status) == np.asarray(ma.status)))
    checks["hotpath_map_max_abs_theta_diff_rad"] = float(np.max(np.abs(np.asarray(mb.theta) - np.asarray(ma.theta))))
    checks["hotpath_map_max_abs_k_c_diff"] = float(np.max(np.abs(np.asarray(mb.k_c) - np.asarray(ma.k_c))[ok]))
    checks["hotpath_tremor_max_abs_theta_diff_rad"] = float(np.max(np.abs(
        np.asarray(before_trem["out"]) - np.asarray(after_trem["out"]))))
    notes = [f"before = benchmarks/legacy_muscle.py patched in (nested fibre/spindle solve, Newton CE velocity); "
             f"after = wristjax as it is. Map {n}x{n}: run {before_map['run_s']:.3g} s -> {after_map['run_s']:.3g} s, "
             f"compile {before_map['compile_s']:.3g} s -> {after_map['compile_s']:.3g} s; tremor {B} x {T} s: run "
             f"{before_trem['run_s']:.3g} s -> {after_trem['run_s']:.3g} s, compile {before_trem['compile_s']:.3g} s "
             f"-> {after_trem['compile_s']:.3g} s."]
    return dict(timings=timings, ratios=ratios, checks=checks, notes=notes)


if __name__ == "__main__":
    import argparse
    import json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    out = run(quick=ap.parse_args().quick)
    print(json.dumps({k: out[k] for k in ("ratios", "checks", "notes")}, indent=1))
