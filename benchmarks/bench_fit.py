"""Cost of fitting recordings (issue 5).

1. **Cheap gradient.**  For the fit loss over a 10 s recording (100 Hz, sinusoidal
   tremor moment with a co-contraction step, 5 free parameters J, b_p, F0 scale,
   tremor amplitude, bias), the time of one loss evaluation, of its gradient by forward
   mode (5 batched Jacobian-vector products, what :func:`wristjax.fit` uses for
   few parameters; it also yields the residual Jacobian that Levenberg–Marquardt and
   the covariance need) and by reverse mode (``jax.grad``).  Target: gradient ≤ 5×
   the loss.
2. **Complete fit, 5 free parameters, same model, same residuals, same start**
   (30 % off): ``wristjax.fit(method="lm")`` against SciPy ``least_squares`` (MINPACK
   Levenberg–Marquardt, ``method="lm"``, Jacobian by forward finite differences)
   whose model function is the same jitted JAX residual function.  Compile time is
   reported separately from run time (the fit is run twice on one problem; the
   second run reuses the compiled step).

Quick mode: simplified model, 2 s recording for item 1; full mode: full model
(compliant tendon, spindles, delayed reflex), 10 s for item 1 and 2 s for item 2.
"""

from __future__ import annotations

import time

import numpy as np

FREE = ["J", "b_p", "F0", "tremor_amplitude", "bias"]


def _recording(params, duration, variant, seed=0):
    import jax

    from wristjax.data import sinusoid_protocol, synthetic_recording

    proto = sinusoid_protocol(duration=duration, tremor_amplitude=0.1, tremor_frequency=5.3,
                              steps=((0.0, 0.05, 0.05), (duration / 2, 0.3, 0.3)))
    return synthetic_recording(params, proto, jax.random.PRNGKey(seed), variant=variant, noise_std=0.02, bias=0.01,
                               bias_walk=0.002)


def _start(p):
    return p.replace(J=float(p.joint.J) * 1.3, b_p=float(p.joint.b_p) * 0.7, F0=np.asarray(p.muscles.F0) * 1.3)


def gradient_cost(variant: str, duration: float, reverse: bool = True) -> dict:
    import jax
    import jax.numpy as jnp

    import wristjax as wj
    from benchmarks._timing import time_jax
    from wristjax.inference import make_problem

    truth = wj.default_params().replace(J=0.0035, b_p=0.03)
    rec = _recording(truth, duration, variant)
    prob = make_problem(rec, _start(truth), free=FREE, drive0=dict(tremor_amplitude=0.07, tremor_frequency=5.3),
                        variant=variant)
    z = jnp.asarray(prob.z0)
    loss = jax.jit(prob.loss)

    t_loss = time_jax(loss, z, repeats=3)
    t_fwd = time_jax(jax.jit(prob.forward_value_and_grad), z, repeats=3)
    out = {"timings": {
        f"loss_{variant}_{duration:g}s": dict(compile_s=t_loss["compile_s"], run_s=t_loss["run_s"], repeats=3, n=1,
                                              per_item_s=t_loss["run_s"], note="one loss evaluation"),
        f"grad_forward_{variant}_{duration:g}s": dict(compile_s=t_fwd["compile_s"], run_s=t_fwd["run_s"], repeats=3,
                                                      n=1, per_item_s=t_fwd["run_s"],
                                                      note="loss + gradient + residual Jacobian, 5 batched JVPs")},
        "ratios": {f"grad_forward_over_loss_{variant}_{duration:g}s": t_fwd["run_s"] / t_loss["run_s"]}}
    g_f = np.asarray(t_fwd["out"][1])
    if reverse:
        t_rev = time_jax(jax.jit(jax.value_and_grad(prob.loss)), z, repeats=3)
        out["timings"][f"grad_reverse_{variant}_{duration:g}s"] = dict(
            compile_s=t_rev["compile_s"], run_s=t_rev["run_s"], repeats=3, n=1, per_item_s=t_rev["run_s"],
            note="jax.value_and_grad")
        out["ratios"][f"grad_reverse_over_loss_{variant}_{duration:g}s"] = t_rev["run_s"] / t_loss["run_s"]
        out["checks"] = {f"grad_forward_vs_reverse_max_rel_{variant}": float(
            np.max(np.abs(np.asarray(t_rev["out"][1]) - g_f)) / np.max(np.abs(g_f)))}
    return out


def fit_vs_scipy(variant: str, duration: float) -> dict:
    import jax
    import jax.numpy as jnp
    from scipy.optimize import least_squares

    import wristjax as wj
    from wristjax.inference import fit, make_problem

    truth = wj.default_params().replace(J=0.0035, b_p=0.03)
    rec = _recording(truth, duration, variant, seed=1)
    p0 = _start(truth)
    kw = dict(free=FREE, drive0=dict(tremor_amplitude=0.07, tremor_frequency=5.3), variant=variant)
    prob = make_problem(rec, p0, **kw)
    t0 = time.perf_counter()
    res1 = fit(rec, p0, method="lm", n_steps=50, problem=prob, **kw)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = fit(rec, p0, method="lm", n_steps=50, problem=prob, **kw)
    ours = time.perf_counter() - t0
    assert abs(res.loss - res1.loss) <= 1e-12 * res.loss
    # SciPy: same residual function (jitted JAX), Jacobian by finite differences
    resid = jax.jit(prob.residuals)
    z0 = np.asarray(prob.z0)
    t0 = time.perf_counter()
    jax.block_until_ready(resid(jnp.asarray(z0)))
    compile_scipy = time.perf_counter() - t0
    t0 = time.perf_counter()
    sp = least_squares(lambda z: np.asarray(resid(jnp.asarray(z))), z0, method="lm", xtol=1e-10, ftol=1e-10)
    scipy_s = time.perf_counter() - t0
    loss_sp = float(np.sum(sp.fun**2) / prob.n_eff)
    x_sp, _ = prob.natural(sp.x)
    return {
        "timings": {
            f"fit_lm_{variant}_{duration:g}s": dict(compile_s=first - ours, run_s=ours, repeats=1, n=1, per_item_s=ours,
                                                    note=f"wristjax.fit(method='lm'), {res.n_steps} steps, "
                                                         f"each P={len(FREE)} JVPs"),
            f"scipy_least_squares_fd_{variant}_{duration:g}s": dict(
                compile_s=compile_scipy, run_s=scipy_s, repeats=1, n=1, per_item_s=scipy_s,
                note=f"scipy least_squares(method='lm', finite-difference Jacobian), nfev={sp.nfev}")},
        "ratios": {f"scipy_fd_over_wristjax_fit_{variant}": scipy_s / ours},
        "checks": {f"final_loss_wristjax_{variant}": res.loss, f"final_loss_scipy_{variant}": loss_sp,
                   f"max_rel_param_diff_wristjax_vs_scipy_{variant}": float(
                       np.max(np.abs(res.estimates - x_sp) / np.abs(res.estimates)))},
        "notes": [f"{variant}, {duration:g} s: wristjax fit {ours:.2f} s ({res.n_steps} LM steps, compile "
                  f"{first - ours:.1f} s) vs SciPy least_squares FD {scipy_s:.2f} s (nfev {sp.nfev}); "
                  f"losses {res.loss:.6g} / {loss_sp:.6g}",
                  "estimates ± s.e. (wristjax): " + ", ".join(
                      f"{n} {e:.5g} ± {s:.2g}" for n, e, s in zip(res.names, res.estimates, res.stderr, strict=True))],
    }


def recovery_table(cases=("sinusoid_simplified.csv", "sinusoid_full.npz", "fig3_full.csv")) -> dict:
    """Recovery from 30 % off on the shipped synthetic recordings (tests/data): true,
    start, fitted ± s.e. for each free parameter, as Markdown lines.  The true ``bias``
    is the time average of the recording's walking gyro bias (reconstructed from its seed)."""
    import json
    from pathlib import Path

    import jax

    import wristjax as wj
    from wristjax.inference import fit
    from wristjax.data import load_recording, sensor_noise

    data = Path(__file__).resolve().parents[1] / "tests" / "data"
    truth_all = json.loads((data / "truth.json").read_text())
    tp = wj.load_params(data / "true_params.toml")
    lines, checks, timings = [], {}, {}
    for fname in cases:
        info = truth_all["recordings"][fname]
        rec = load_recording(data / fname)
        drive = info["drive"]
        # the gyro bias walks from drive["bias"]; a constant-bias fit estimates its time average
        nz = info["noise"]
        bias_true = float(np.mean(sensor_noise(jax.random.PRNGKey(info["seed"]), rec.n, rec.sampling_rate,
                                               noise_std=nz["noise_std"], bias=nz["bias"],
                                               bias_walk=nz["bias_walk"])["bias"]))
        p0 = _start(tp)
        if info["protocol"]["kind"] == "fig3":
            # FES-driven tremor: no external moment; recruitment threshold (rheobase i_rh,
            # as a scale of params0's, which starts 30 % low) instead of the drive
            free = ["J", "b_p", "F0", "i_rh", "bias"]
            p0 = p0.replace(i_rh=np.asarray(tp.muscles.i_rh) * 0.7)
            truth = dict(J=float(tp.joint.J), b_p=float(tp.joint.b_p), F0=1 / 1.3, i_rh=1 / 0.7, bias=bias_true)
            drive0 = None
        else:
            free = ["J", "b_p", "F0", "tremor_amplitude", "tremor_frequency", "bias"]
            truth = dict(J=float(tp.joint.J), b_p=float(tp.joint.b_p), F0=1 / 1.3,
                         tremor_amplitude=drive["tremor_amplitude"], tremor_frequency=drive["tremor_frequency"],
                         bias=bias_true)
            drive0 = dict(tremor_amplitude=0.7 * drive["tremor_amplitude"])
        kw = dict(sigma_angle=0.002) if rec.angle is not None else {}
        t0 = time.perf_counter()
        res = fit(rec, p0, free=free, drive0=drive0, variant=info["variant"], method="lm", n_steps=40, **kw)
        wall = time.perf_counter() - t0
        timings[f"recovery_{fname}"] = dict(compile_s=0.0, run_s=wall, repeats=1, n=1, per_item_s=wall,
                                            note=f"{info['variant']} model, LM {res.n_steps} steps, incl. compile")
        lines += [f"**{fname}** ({info['variant']} model, {rec.duration:g} s at {rec.sampling_rate:g} Hz"
                  f"{', rate + angle' if rec.angle is not None else ''}; {res.status}, {res.n_steps} LM steps, "
                  f"{wall:.0f} s incl. compile; loss {res.loss:.4g}, σ̂² = {res.sigma2:.3g})", "",
                  "| parameter | unit | true | start | fitted ± s.e. | error / s.e. | rel. error |",
                  "|---|---|---|---|---|---|---|"]
        worst = 0.0
        for i, n in enumerate(res.names):
            tv, est, se = truth[n], res.estimates[i], res.stderr[i]
            z = (est - tv) / se
            worst = max(worst, abs(z))
            lines.append(f"| `{n}` | {res.units[i]} | {tv:.5g} | {res.start[i]:.5g} | {est:.5g} ± {se:.2g} | "
                         f"{z:+.2f} | {100 * (est - tv) / tv:+.2f} % |")
        lines.append("")
        for u in res.unidentifiable:
            lines.append(f"not identifiable: {u}")
        checks[f"recovery_max_abs_error_over_se_{fname}"] = worst
    return {"checks": checks, "timings": timings, "notes": lines}


def _merge(a, b):
    for k, v in b.items():
        if isinstance(v, dict):
            a.setdefault(k, {}).update(v)
        elif isinstance(v, list):
            a.setdefault(k, []).extend(v)
        else:
            a[k] = v
    return a


def run(quick: bool = True) -> dict:
    """Benchmark protocol entry point (benchmarks/README.md)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from wristjax.backend import prepare_cpu_backend  # noqa: PLC0415

    prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)
    out: dict = {}
    if quick:
        _merge(out, gradient_cost("simplified", 2.0))
        _merge(out, fit_vs_scipy("simplified", 1.5))
    else:
        _merge(out, gradient_cost("simplified", 10.0))
        _merge(out, gradient_cost("full", 10.0, reverse=True))
        _merge(out, fit_vs_scipy("simplified", 2.0))
        _merge(out, fit_vs_scipy("full", 2.0))
        _merge(out, recovery_table())
    return out


if __name__ == "__main__":
    import argparse
    import json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="full mode (full model, 10 s recording)")
    ap.add_argument("--recovery", action="store_true", help="only the recovery table on tests/data")
    a = ap.parse_args()
    if a.recovery:
        import jax

        jax.config.update("jax_enable_x64", True)
        r = recovery_table()
        print("\n".join(r["notes"]))
        print(json.dumps(r["checks"], indent=2))
    else:
        print(json.dumps(run(quick=not a.full), indent=2, default=float))
