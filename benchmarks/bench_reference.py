"""Same-model baseline: wristjax against the NumPy/SciPy point-by-point implementation (issue 7, item 3).

The baseline is :mod:`benchmarks.reference_numpy` (independent implementation of the
same equations).  Two workloads, each checked to agree before it is timed:

* **Maps**: equilibrium angle (march + brentq) and k_c (central FD with re-settled
  muscles) per co-activation, on a seeded random subset of the 101×101 grid, against
  ``equilibrium_map(params, 101)`` (one compiled call, full model with reflex; the
  reference includes the static reflex too).  Reported per point.
* **Cost versus grid size**: the map at 21², 51², 101² (quick) or 21², 101², 401² points,
  as a ``scaling`` series (seconds versus grid points) for the suite's log-log plot.

Tremor against ``solve_ivp`` is ``bench_tremor``'s (issue 4), fitting against
``least_squares`` is ``bench_fit``'s (issue 5); both use the same reference model.
"""

from __future__ import annotations

import time

import numpy as np


def run(quick: bool = True) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from wristjax.backend import prepare_cpu_backend  # noqa: PLC0415

    prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)
    import wristjax as wj

    from . import reference_numpy as R
    from ._shared import map_fn
    from ._timing import time_jax

    timings, ratios, checks, notes = {}, {}, {}, []
    params = wj.default_params()
    P = R.numpy_params(params)

    # ---------------- maps ----------------
    n = 101
    tj = time_jax(map_fn(n), params, repeats=3)
    eq = tj["out"]
    wj_pp = tj["run_s"] / n ** 2
    timings["wristjax_map_101"] = dict(compile_s=tj["compile_s"], run_s=tj["run_s"], n=n * n, per_item_s=wj_pp,
                                       repeats=3, note="equilibrium_map, full model, implicit stiffness")
    rng = np.random.default_rng(7)
    n_sub = 8 if quick else 40
    idx = rng.integers(0, n, size=(n_sub, 2))
    lv = np.linspace(0.0, 1.0, n)
    dth, dk = [], []
    names = {0: "converged", 1: "at_flexion_limit", 2: "at_extension_limit"}
    status_mismatch = 0
    t0 = time.perf_counter()
    for i, k in idx:
        th, st = R.equilibrium_np(lv[i], lv[k], P)
        kc = R.stiffness_fd_np(th, lv[i], lv[k], P)["k_c"]
        if names.get(int(eq.status[i, k])) != st:
            status_mismatch += 1
        dth.append(abs(th - float(eq.theta[i, k])))
        dk.append(abs(kc - float(eq.k_c[i, k])) / max(abs(float(eq.k_c[i, k])), 1e-3))
    sp_s = time.perf_counter() - t0
    sp_pp = sp_s / n_sub
    timings["scipy_map_points"] = dict(run_s=sp_s, n=n_sub, per_item_s=sp_pp, repeats=1,
                                       note="reference_numpy: equilibrium_np + stiffness_fd_np per point")
    ratios["maps_scipy_vs_wristjax_per_point"] = sp_pp / wj_pp
    checks["maps_max_abs_theta_diff_rad"] = float(max(dth))
    checks["maps_max_rel_k_c_diff"] = float(max(dk))
    checks["maps_status_mismatches"] = status_mismatch

    # ---------------- cost versus grid size (same compiled function per n, shared in the suite) ----------------
    sizes = (21, 51, 101) if quick else (21, 101, 401)
    secs = []
    for m in sizes:
        if m == n:
            secs.append(tj["run_s"])
            continue
        tm = time_jax(map_fn(m), params, repeats=3)
        secs.append(tm["run_s"])
        timings[f"wristjax_map_{m}"] = dict(compile_s=tm["compile_s"], run_s=tm["run_s"], n=m * m,
                                            per_item_s=tm["run_s"] / m ** 2, repeats=3, note="equilibrium_map")
    scaling = {"equilibrium_map_full": dict(x=[m * m for m in sizes], seconds=secs, xlabel="grid points")}
    notes.append("tremor against solve_ivp is benchmarked by bench_tremor (same reference_numpy baseline)")
    return dict(timings=timings, ratios=ratios, checks=checks, scaling=scaling, notes=notes)
