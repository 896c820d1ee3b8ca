"""Benchmark: the equilibrium + stiffness map (issue 3) against a NumPy/SciPy point-by-point baseline.

``python -m benchmarks.bench_maps [--quick]`` prints the JSON of :func:`run`.
Compile time and run time are reported separately; the baseline (benchmarks/reference_numpy.py:
brentq equilibrium on release from 0 and central-difference stiffness, point by point) is timed
on a subset of the same grid points, checked to give the same numbers, and reported per point.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np


def run(quick: bool = True) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from wristjax.backend import use_exact_cpu_fusions  # noqa: PLC0415

    use_exact_cpu_fusions()  # before JAX starts its backend (wristjax.backend)
    import wristjax as wj

    from . import reference_numpy as ref
    from ._shared import map_fn
    from ._timing import time_jax

    p = wj.default_params()
    out = {"timings": {}, "ratios": {}, "checks": {}, "notes": []}
    n = 21 if quick else 101
    fn = map_fn(n, "full")
    t = time_jax(fn, p, repeats=2 if quick else 3, warmup=0)
    r = t["out"]
    out["timings"][f"map_{n}x{n}_full_with_stiffness"] = dict(
        compile_s=t["compile_s"] - t["run_s"], run_s=t["run_s"], repeats=len(t["runs"]), n=n * n,
        per_item_s=t["run_s"] / (n * n), note=f"device {jax.devices()[0].device_kind}; compile_s = first call - run_s")
    counts = r.status_counts()
    out["checks"]["status_counts"] = counts
    # baseline on a subset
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
    base = (time.perf_counter() - t0) / len(idx)
    out["timings"]["scipy_point_by_point"] = dict(compile_s=0.0, run_s=base * len(idx), repeats=1, n=len(idx),
                                                  per_item_s=base, note="reference_numpy.equilibrium_np + "
                                                  "stiffness_fd_np (brentq, central FD)")
    out["checks"]["max_abs_theta_diff_rad"] = dth
    out["checks"]["max_abs_k_c_diff_Nm_per_rad"] = dk
    out["ratios"][f"maps_{n}_vs_scipy_per_point"] = base / (t["run_s"] / (n * n))
    # implicit vs FD stiffness on the map
    ki = wj.stiffness(p, r.theta, r.e_af, r.e_ae, method="implicit")
    kf = wj.stiffness(p, r.theta, r.e_af, r.e_ae, method="fd", fd_step=1e-4)
    conv = np.asarray(r.converged)
    out["checks"]["max_abs_k_c_implicit_minus_fd"] = float(np.max(np.abs(np.asarray(ki["k_c"] - kf["k_c"]))[conv]))
    rel = np.abs(np.asarray(ki["k_geom"]))[conv] / np.abs(np.asarray(ki["k_c"]))[conv]
    out["checks"]["max_rel_F_drdtheta_term"] = float(rel.max())
    c = wj.zero_torque_curve(p, 201)
    kc = np.asarray(c.k_c)[np.asarray(c.valid)]
    out["checks"]["C0_k_c_min_max"] = [float(kc.min()), float(kc.max())]
    out["notes"].append(f"load average at end: {open('/proc/loadavg').read().split()[:3]}")
    return out


if __name__ == "__main__":
    print(json.dumps(run(quick="--quick" in sys.argv), indent=2, default=float))
