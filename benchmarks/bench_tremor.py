"""Throughput of batched tremor simulations vs SciPy ``solve_ivp`` one at a time (issue 4).

Workload: the full wrist model (compliant tendons, spindles) at a constant co-activation
under a sinusoidal tremor moment M_e = 0.2 sin(2π f t), each simulation with its own
tremor frequency and co-activation, integrated with wristjax's fixed-step RK4
(dt = 0.2 ms) as one jitted ``vmap`` over the batch, at batch sizes 1, 64, 1,024 and 16,384 (2 s each; quick: 1 and 64, 0.2 s).
Compile time is reported apart from run time.

Baseline (same process): ``benchmarks/reference_numpy.py`` (an independent NumPy/SciPy
implementation of the same model) integrated with ``scipy.integrate.solve_ivp`` (LSODA,
rtol 1e-6, atol 1e-9), one simulation at a time.  That right-hand side is delay-free,
so both sides run with the reflex off (k_rfs = k_rfd = 0; the spindle states are still
integrated on both sides).  The JAX side also reports the default model (delayed
reflex on), which costs the same per step.  The tremor amplitude of the two
implementations is compared on the baseline's simulations.

Metrics: simulated seconds per wall second (batch × duration / run time) and
muscle-steps per second (batch × steps × M / run time; for SciPy, steps = the RHS
evaluations it needed, reported separately, with the fixed-step equivalent too).

    python -m benchmarks.bench_tremor [--quick]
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

DT = 2e-4
AMP = 0.2


def _batch_inputs(B, seed=0):
    rng = np.random.default_rng(seed)
    e_af = rng.uniform(0.1, 0.4, B)
    e_ae = 0.68 * e_af  # close to the zero-torque curve of the defaults
    f = rng.uniform(3.0, 12.0, B)
    return e_af, e_ae, f


def _make_fn(params, duration, variant="full"):
    import wristjax as wj
    from wristjax import tremor as T
    from wristjax.dynamics import delay_steps

    nb = int(delay_steps(params, DT).max())

    def one(p, a, b, f):
        inp = wj.make_inputs(p.n_muscles, e_af=wj.constant(a), e_ae=wj.constant(b), M_e=wj.sinusoid(AMP, f))
        tr = wj.simulate(p, inp, duration=duration, dt=DT, variant=variant, save_every=10, n_buffer=nb,
                         theta0=0.0)
        m = T.tremor_metrics(tr.t, tr.theta, tr.omega, f, t_start=0.5 * duration)
        return m.theta_amplitude, tr.theta

    return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0)))


def _scipy_one(P, e_af, e_ae, f, duration):
    from benchmarks.reference_numpy import InputsNP, simulate_np

    inp = InputsNP(u_h=0.0, e_af=e_af, e_ae=e_ae, M_e=lambda t: AMP * np.sin(2 * np.pi * f * t))
    t_eval = np.arange(0.0, duration + 1e-12, 10 * DT)
    sol = simulate_np(P, inp, duration, theta0=0.0, variant="full", reflex="off", method="LSODA", rtol=1e-6,
                      atol=1e-9, t_eval=t_eval)
    return sol


def run(quick: bool = False) -> dict:
    import wristjax as wj
    from benchmarks.reference_numpy import numpy_params
    from wristjax import tremor as T

    params = wj.default_params()
    p_off = params.replace(k_rfs=0.0, k_rfd=0.0)
    M = params.n_muscles
    duration = 0.2 if quick else 2.0
    n_steps = int(round(duration / DT))
    batches = (1, 64) if quick else (1, 64, 1024, 16384)
    out = {"timings": {}, "ratios": {}, "checks": {}, "scaling": {}, "notes": []}
    fn = _make_fn(params, duration)
    xs_seconds = []
    for B in batches:
        a, b, f = _batch_inputs(B)
        args = (p_off, jnp.asarray(a), jnp.asarray(b), jnp.asarray(f))
        r = time_jax(fn, *args, repeats=3 if B < 1024 else 1, warmup=0)
        out["timings"][f"jax_full_reflex_off_batch{B}"] = dict(
            compile_s=r["compile_s"] - r["run_s"], run_s=r["run_s"], repeats=len(r["runs"]), n=B,
            per_item_s=r["run_s"] / B,
            note=f"{duration} s simulated each, dt = {DT} s, {n_steps} RK4 steps, M = {M}; "
                 f"sim-s/wall-s = {B * duration / r['run_s']:.3g}, muscle-steps/s = {B * n_steps * M / r['run_s']:.3g}")
        out["ratios"][f"jax_batch{B}_sim_seconds_per_wall_second"] = B * duration / r["run_s"]
        out["ratios"][f"jax_batch{B}_muscle_steps_per_second"] = B * n_steps * M / r["run_s"]
        xs_seconds.append(r["run_s"])
        if B == batches[-1]:
            jax_amp_last = np.asarray(r["out"][0])
            jax_theta_last = np.asarray(r["out"][1])
            jax_inputs_last = (a, b, f)
    out["scaling"]["tremor_full_model_batch"] = dict(x=list(batches), seconds=xs_seconds, xlabel="batch size")
    # the default model (delayed reflex on) at batch 1,024 (the target's size; the largest batch in quick mode)
    B = 1024 if 1024 in batches else batches[-1]
    a, b, f = _batch_inputs(B)
    r = time_jax(fn, params, jnp.asarray(a), jnp.asarray(b), jnp.asarray(f), repeats=1, warmup=0)
    out["timings"][f"jax_full_default_batch{B}"] = dict(
        compile_s=0.0, run_s=r["run_s"], repeats=1, n=B, per_item_s=r["run_s"] / B,
        note="default parameters (delayed stretch reflex on); same compiled function (parameters are an argument)")
    out["ratios"][f"jax_default_batch{B}_sim_seconds_per_wall_second"] = B * duration / r["run_s"]
    # SciPy baseline, one at a time, on the first few points of the largest batch
    P = numpy_params(p_off)
    n_ref = 1 if quick else 2
    sp_times, sp_amp, nfev, dth = [], [], [], []
    for i in range(n_ref):
        t0 = time.perf_counter()
        sol = _scipy_one(P, jax_inputs_last[0][i], jax_inputs_last[1][i], jax_inputs_last[2][i], duration)
        sp_times.append(time.perf_counter() - t0)
        nfev.append(int(sol.nfev))
        m = T.tremor_metrics(jnp.asarray(sol.t), jnp.asarray(sol.y[0]), jnp.asarray(sol.y[1]),
                             float(jax_inputs_last[2][i]), t_start=0.5 * duration)
        sp_amp.append(float(m.theta_amplitude))
        n = min(sol.y.shape[1], jax_theta_last.shape[1])
        dth.append(float(np.max(np.abs(sol.y[0][:n] - jax_theta_last[i][:n]))))
    sp = float(np.median(sp_times))
    out["timings"]["scipy_solve_ivp_one_at_a_time"] = dict(
        compile_s=0.0, run_s=sp, repeats=n_ref, n=1, per_item_s=sp,
        note=f"reference_numpy.rhs_np, LSODA rtol 1e-6, reflex off; {np.mean(nfev):.0f} RHS evaluations per run")
    sp_rate = duration / sp
    out["ratios"]["scipy_sim_seconds_per_wall_second"] = sp_rate
    out["ratios"]["scipy_muscle_steps_per_second_fixed_step_equivalent"] = n_steps * M / sp
    for B in batches:
        out["ratios"][f"jax_batch{B}_vs_scipy_throughput"] = out["ratios"][f"jax_batch{B}_sim_seconds_per_wall_second"] / sp_rate
    rel = [abs(sp_amp[i] - float(jax_amp_last[i])) / sp_amp[i] for i in range(n_ref)]
    if np.all(np.isfinite(rel)):  # NaN when the analysis window holds less than one period (short runs)
        out["checks"]["tremor_amplitude_rel_diff_jax_vs_scipy"] = float(max(rel))
    out["checks"]["max_abs_theta_diff_jax_vs_scipy_rad"] = float(max(dth))
    out["notes"].append(f"device: {jax.devices()[0].device_kind}; target >= 100x SciPy throughput at batch 1024")
    if quick:
        out["notes"].append("quick mode: batches 1 and 64, 0.2 s simulations; run without --quick for batch 1024")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    print(json.dumps(run(a.quick), indent=2, default=float))
