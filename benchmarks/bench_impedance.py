"""Small-signal attenuation and impedance maps by linearisation vs the simulated attenuation map (issue 13).

Workloads (default 3-muscle parameters, float64, CPU):

* baseline: :func:`wristjax.tremor.attenuation_map` on 11 u_c0 × 10 frequencies (3..12 Hz),
  variants full, simplified and reduced (340 simulations of 2 s at dt = 0.2 ms, one vmapped call
  per variant), small tremor A = 0.01 N·m so both sides describe the same small-signal regime;
* the same 11 × 10 map for the same three variants from the linearisation
  (:func:`wristjax.linearise` + :func:`wristjax.frequency_response`, one jitted call);
* the same map from the harmonic-balance small-signal response at the kinks
  (:func:`wristjax.describing_response`);
* a 101 × 50 (u_c0 × f) impedance map of the full model (wall and compile time).

Compile time is reported apart from run time (median of repeats); the ratios are run-time ratios
measured in this process, and the largest attenuation difference between the linear and the
simulated map is reported as a check.

    python -m benchmarks.bench_impedance [--quick]
"""

from __future__ import annotations

import argparse
import json
import time

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks._timing import time_jax  # noqa: E402

VARIANTS = ("full", "simplified", "reduced")
AMP = 0.01


def _small_signal_fn(hb: bool):
    from wristjax import linear as L

    def one(p, ef, ee, kc, f, v):
        z = jnp.zeros((), ef.dtype)
        ref = L.frequency_response(L.linearise(p, z, z, variant="no_muscle"), f)["theta"]
        lin = L.linearise(p, ef, ee, variant=v, k_c=kc if v == "reduced" else None)
        H = (L.describing_response(p, lin, f, variant=v) if hb else L.frequency_response(lin, f))["theta"]
        return jnp.abs(H / ref[None, :])

    if not hb:
        return jax.jit(lambda p, ef, ee, kc, f: {v: one(p, ef, ee, kc, f, v) for v in VARIANTS})
    # the harmonic balance one variant per compiled call, the reference response in its own call:
    # two batched LAPACK calls running at once in one program (zgesdd of the harmonic balance and
    # zgetrf of another variant or of the reference) deadlocked the 2-thread XLA CPU pool twice
    # (jaxlib 0.10.2, before the pool guard of wristjax.backend; README "A jaxlib 0.10.x deadlock on
    # 2 cores"), so each program is a chain

    def ref_fn(p, f):
        z = jnp.zeros((), f.dtype)
        return L.frequency_response(L.linearise(p, z, z, variant="no_muscle"), f)["theta"]

    def hb_fn(p, ef, ee, kc, f, v):
        lin = L.linearise(p, ef, ee, variant=v, k_c=kc if v == "reduced" else None)
        return L.describing_response(p, lin, f, variant=v)["theta"]

    ref_c = jax.jit(ref_fn)
    per = {v: jax.jit(lambda p, ef, ee, kc, f, v=v: hb_fn(p, ef, ee, kc, f, v)) for v in VARIANTS}

    def fn(p, ef, ee, kc, f):
        ref = jax.block_until_ready(ref_c(p, f))
        return {v: jnp.abs(jax.block_until_ready(per[v](p, ef, ee, kc, f)) / ref[None, :]) for v in VARIANTS}

    return fn


def _impedance_fn():
    from wristjax import linear as L

    def fn(p, ef, ee, f):
        return L.joint_impedance(L.linearise(p, ef, ee, variant="full"), f)["Z"]

    return jax.jit(fn)


def run(quick: bool = False) -> dict:
    import wristjax as wj
    from wristjax import tremor as T

    p = wj.default_params()
    U, F = (4, 3) if quick else (11, 10)
    u = np.linspace(0.0, 1.0, U)
    fr = np.linspace(3.0, 12.0, F)
    curve = T.co_contraction_curve(p)
    zt = curve["curve"]
    ef, ee = (np.asarray(x) for x in wj.f0(zt, jnp.asarray(u)))
    kc = np.asarray(wj.k_c_at(zt, jnp.asarray(u)))
    dur = 1.0 if quick else 2.0
    # baseline: simulated attenuation map (first call compiles, second is timed)
    t0 = time.perf_counter()
    T.attenuation_map(p, u_c0=u, frequencies=fr, amplitude=AMP, variants=VARIANTS, duration=dur,
                      t_transient=dur / 2, curve=curve)
    sim_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    sim = T.attenuation_map(p, u_c0=u, frequencies=fr, amplitude=AMP, variants=VARIANTS, duration=dur,
                            t_transient=dur / 2, curve=curve)
    sim_run = time.perf_counter() - t0
    args = (p, jnp.asarray(ef), jnp.asarray(ee), jnp.asarray(kc), jnp.asarray(fr))
    lin = time_jax(_small_signal_fn(False), *args, repeats=5)
    hb = time_jax(_small_signal_fn(True), *args, repeats=3)
    diff = {v: float(np.max(np.abs(np.asarray(lin["out"][v]) / sim.attenuation[v] - 1.0))) for v in VARIANTS}
    diff_hb = {v: float(np.max(np.abs(np.asarray(hb["out"][v]) / sim.attenuation[v] - 1.0))) for v in VARIANTS}
    n = U * F * len(VARIANTS)
    timings = {
        f"simulated_attenuation_map_{U}x{F}": dict(compile_s=sim_first - sim_run, run_s=sim_run, repeats=1,
                                                   n=n + F, per_item_s=sim_run / (n + F),
                                                   note=f"tremor.attenuation_map, {dur} s per simulation"),
        f"linear_attenuation_map_{U}x{F}": dict(compile_s=lin["compile_s"], run_s=lin["run_s"], repeats=5, n=n,
                                                per_item_s=lin["run_s"] / n, note="linearise + frequency_response"),
        f"harmonic_balance_map_{U}x{F}": dict(compile_s=hb["compile_s"], run_s=hb["run_s"], repeats=3, n=n,
                                              per_item_s=hb["run_s"] / n, note="linearise + describing_response"),
    }
    Ub, Fb = (11, 10) if quick else (101, 50)
    ub = np.linspace(0.0, 1.0, Ub)
    efb, eeb = (jnp.asarray(x) for x in wj.f0(zt, jnp.asarray(ub)))
    big = time_jax(_impedance_fn(), p, efb, eeb, jnp.linspace(0.4, 20.0, Fb), repeats=3)
    timings[f"impedance_map_{Ub}x{Fb}"] = dict(compile_s=big["compile_s"], run_s=big["run_s"], repeats=3,
                                               n=Ub * Fb, per_item_s=big["run_s"] / (Ub * Fb),
                                               note="full: linearise (incl. equilibrium solves) + joint_impedance")
    return dict(
        timings=timings,
        ratios={"simulated_vs_linear_map_run": sim_run / lin["run_s"],
                "simulated_vs_linear_map_incl_compile": sim_first / (lin["compile_s"] + lin["run_s"]),
                "simulated_vs_harmonic_balance_map_run": sim_run / hb["run_s"]},
        checks={**{f"max_rel_att_diff_linear_{v}": d for v, d in diff.items()},
                **{f"max_rel_att_diff_hb_{v}": d for v, d in diff_hb.items()}},
        notes=[f"tremor amplitude {AMP} N·m on the simulated side; device {jax.devices()[0].device_kind}"],
    )


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    print(json.dumps(run(ap.parse_args().quick), indent=1))
