"""Benchmark: float32 against float64 for throughput studies (issue 15 item 5).

``python -m benchmarks.bench_float32 [--quick]`` writes benchmarks/results/float32.{json,md}.

Same process, same CPU, interleaved timings (ABAB): the 101² equilibrium + stiffness map
(:func:`wristjax.equilibrium_map`, default table method) and a tremor batch (256 points × 2 s on the
zero-torque curve C0 at 3-9 Hz, 0.2 N·m, via :func:`wristjax.tremor.points.batched_points`, the
attenuation map's building block), each with the parameters cast by ``default_params(dtype=...)``
and, for float32, x64 switched off around every call (``jax.enable_x64(False)``: what the CLI's
``--float32`` does; with x64 on, a float64 constant in the simulator's RK4 step leaks into the float32
loop carry and the trace fails).  Errors of float32 against float64: θ*, k_c (converged points),
statuses, C0 (θ and k_c along it), tremor amplitude and attenuation (against the no-muscle joint).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def _x32(f):
    """``f`` run with x64 off (what the CLI's ``--float32`` does: no float64 anywhere, so no dtype leak
    from a float64 constant into a float32 loop carry)."""
    import jax

    def g(*a):
        with jax.enable_x64(False):
            return f(*a)

    return g


def _time(fns, args, reps):
    import jax

    runs = {k: [] for k in fns}
    for _ in range(reps):
        for k, f in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(*args[k]))
            runs[k].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in runs.items()}, runs


def run(quick: bool = False) -> dict:
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    from wristjax.backend import prepare_cpu_backend  # noqa: PLC0415

    prepare_cpu_backend()
    import wristjax as wj
    from wristjax.dynamics import DEFAULT_DT
    from wristjax.tremor.points import batched_points, co_contraction_curve, curve_at

    P = {"f64": wj.default_params(dtype=jnp.float64), "f32": _x32(lambda: wj.default_params(dtype=jnp.float32))()}
    out = {"timings": {}, "ratios": {}, "checks": {}, "notes": []}
    n = 41 if quick else 101
    reps = 2 if quick else 4
    # ---- map ----
    fmap = {k: jax.jit(lambda p: wj.equilibrium_map(p, n)) for k in P}
    fmap["f32"] = _x32(fmap["f32"])
    first = {}
    res = {}
    for k, f in fmap.items():
        t0 = time.perf_counter()
        res[k] = jax.block_until_ready(f(P[k]))
        first[k] = time.perf_counter() - t0
    med, runs = _time(fmap, {k: (P[k],) for k in P}, reps)
    for k in P:
        out["timings"][f"map_{n}x{n}_{k}"] = dict(run_s=med[k], runs=runs[k], first_call_s=first[k], n=n * n,
                                                  per_item_s=med[k] / n ** 2, repeats=reps)
    out["ratios"][f"map_{n}_f64_over_f32_time"] = med["f64"] / med["f32"]
    a, b = res["f64"], res["f32"]
    sa, sb = np.asarray(a.status), np.asarray(b.status)
    conv = (sa == 0) & (sb == 0)
    out["checks"]["map_dtype_f32"] = str(b.theta.dtype)
    out["checks"]["map_status_counts_f64"] = a.status_counts()
    out["checks"]["map_status_counts_f32"] = b.status_counts()
    out["checks"]["map_statuses_differ"] = int(np.sum(sa != sb))
    th64, th32 = np.asarray(a.theta), np.asarray(b.theta, np.float64)
    out["checks"]["map_max_abs_theta_err_rad"] = float(np.max(np.abs(th32 - th64)))
    kc64, kc32 = np.asarray(a.k_c), np.asarray(b.k_c, np.float64)
    out["checks"]["map_max_abs_k_c_err_converged_Nm_per_rad"] = float(np.max(np.abs(kc32 - kc64)[conv]))
    out["checks"]["map_max_rel_k_c_err_converged"] = float(np.max((np.abs(kc32 - kc64) / np.abs(kc64))[conv]))
    out["checks"]["map_max_residual_f32_Nm"] = float(np.max(np.asarray(b.residual)[sb == 0]))
    # ---- C0 ----
    c = {"f64": wj.zero_torque_curve(P["f64"], 101), "f32": _x32(lambda: wj.zero_torque_curve(P["f32"], 101))()}
    v = np.asarray(c["f64"].valid) & np.asarray(c["f32"].valid)
    out["checks"]["C0_valid_points_differ"] = int(np.sum(np.asarray(c["f64"].valid) != np.asarray(c["f32"].valid)))
    for fld in ("e_ae", "theta", "k_c"):
        d = np.abs(np.asarray(getattr(c["f32"], fld), np.float64) - np.asarray(getattr(c["f64"], fld)))[v]
        out["checks"][f"C0_max_abs_{fld}_err"] = float(d.max())
    # ---- tremor batch ----
    B = 64 if quick else 256
    curve = co_contraction_curve(P["f64"], 101)
    u = np.linspace(0.0, 1.0, B // 8).repeat(8)
    freq = np.tile(np.linspace(3.0, 9.0, 8), B // 8)
    ef, ee, kc = curve_at(curve, u)
    amp = np.full(B, 0.2)
    kw = dict(duration=2.0, dt=DEFAULT_DT, save_every=10)

    def batch(variant):
        fns = {k: (lambda k=k: batched_points(P[k], variant, ef, ee, amp, freq, kc, 1.0, **kw)) for k in P}
        return dict(fns, f32=_x32(fns["f32"]))

    tb = {}
    trem = {}
    for variant in ("full", "no_muscle"):
        fns = batch(variant)
        for k, f in fns.items():
            t0 = time.perf_counter()
            trem[(variant, k)] = jax.block_until_ready(f())
            tb[(variant, k)] = time.perf_counter() - t0
        if variant == "full":
            medt, runst = _time(fns, {k: () for k in fns}, max(2, reps // 2))
            for k in P:
                out["timings"][f"tremor_{B}x2s_full_{k}"] = dict(run_s=medt[k], runs=runst[k], n=B,
                                                                 first_call_s=tb[(variant, k)],
                                                                 per_item_s=medt[k] / B, repeats=len(runst[k]))
            out["ratios"][f"tremor_{B}x2s_f64_over_f32_time"] = medt["f64"] / medt["f32"]
    A = {k: np.asarray(trem[("full", k)][0].theta_amplitude, np.float64) for k in P}
    R = {k: np.asarray(trem[("no_muscle", k)][0].theta_amplitude, np.float64) for k in P}
    ok = np.asarray(trem[("full", "f64")][1]) & np.asarray(trem[("full", "f32")][1])
    out["checks"]["tremor_ok_differ"] = int(np.sum(np.asarray(trem[("full", "f64")][1])
                                                   != np.asarray(trem[("full", "f32")][1])))
    out["checks"]["tremor_status_differ"] = int(np.sum(np.asarray(trem[("full", "f64")][2])
                                                       != np.asarray(trem[("full", "f32")][2])))
    out["checks"]["tremor_max_rel_amplitude_err"] = float(np.max((np.abs(A["f32"] - A["f64"]) / A["f64"])[ok]))
    att = {k: A[k] / R[k] for k in P}
    out["checks"]["tremor_max_abs_attenuation_err"] = float(np.max(np.abs(att["f32"] - att["f64"])[ok]))
    out["checks"]["tremor_attenuation_range_f64"] = [float(att["f64"][ok].min()), float(att["f64"][ok].max())]
    out["notes"].append(f"device {jax.devices()[0].device_kind}; load average at end: "
                        f"{open('/proc/loadavg').read().split()[:3]}")
    return out


def _markdown(r: dict) -> str:
    t, q, c = r["timings"], r["ratios"], r["checks"]
    lines = ["# float32 vs float64 (benchmarks/bench_float32.py, same process, interleaved)", "",
             "| workload | float64 [s] | float32 [s] | f64/f32 time |", "|---|---|---|---|"]
    for key in q:
        base = key.replace("_f64_over_f32_time", "")
        k64 = next(k for k in t if k.startswith(base.replace("map_", "map_").split("_f64")[0]) and k.endswith("f64"))
        k32 = k64[:-3] + "f32"
        lines.append(f"| {k64[:-4]} | {t[k64]['run_s']:.4g} | {t[k32]['run_s']:.4g} | {q[key]:.2f} |")
    lines += ["", "| error of float32 | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in c.items()]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    r = run(quick="--quick" in sys.argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "float32.json").write_text(json.dumps(r, indent=2, default=float))
    (RESULTS / "float32.md").write_text(_markdown(r))
    print(json.dumps(r, indent=2, default=float))
