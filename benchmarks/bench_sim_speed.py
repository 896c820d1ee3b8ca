"""Speed of the forward simulation against today's main (issue 15 items 1-2), side by side in one run.

Run: ``python -m benchmarks.bench_sim_speed --old BASELINE_CHECKOUT [--rounds 2]``; writes
``benchmarks/results/sim_speed.{json,md}``.  Each workload runs in a fresh subprocess, the old code
(``PYTHONPATH=<old>``) and this checkout alternately (ABAB), so load on the machine hits both alike.

Workloads (full model: compliant tendon, spindles, delayed reflex):

* ``step1`` / ``step1024``: one RK4 step (``wristjax.dynamics._rk4_step``, same signature in both
  trees) in a ``lax.scan`` of 10,000 (one trajectory) or 2,000 steps (vmap batch of 1,024); flops and
  bytes from XLA's ``cost_analysis`` of one compiled step (the old step scans its four stages, and
  XLA counts a loop body once: its flops are those of ONE stage), and the CPU's float64 peak measured
  here as a 2,048² float64 matmul.
* ``traj``: one trajectory, e_af = e_ae = 0.2, tremor moment 0.1 N·m at 5 Hz, 4 s, sampled at
  100 Hz, at each tree's fit default step (``FIT_DT`` where a tree defines one, else ``DEFAULT_DT``);
  θ error against the same run at 0.2 ms.
* ``fit``: the loss of ``make_problem`` (default step) and its gradient on a 10 s Fig. 3-type
  recording (tremor moment, FES pulse co-contraction from 5 s, noise 0.02 rad/s), free F0, b_p, k_p
  and the drive; the gradient both by reverse mode (``jax.value_and_grad``) and as the fit computes it,
  forward mode (``res_jac``: residuals and their 7-column Jacobian, what Levenberg-Marquardt evaluates
  each step, and ``grad_mode="forward"`` of the optax methods); the recording is written once and read
  by both.
* ``fitfull`` (only with ``--only fitfull``): a complete default ``wristjax.fit(method="lm")`` of that
  recording from F0 -15 %, b_p +25 %, k_p -20 %, wall time including compilation.
* ``batch``: 1,024 trajectories × 2 s (e_af uniform in [0.05, 0.5], e_ae = 0.68 e_af, tremor moment
  0.2 N·m at 3-12 Hz), at the tremor study's default step (``DEFAULT_DT`` in both trees), sampled
  every 10 steps, ``jax.vmap`` of ``simulate`` with its defaults; ``batchstudy``: the same with
  ``vectorize="batch"`` where the tree has that option (the layout of the library's tremor batches).

Compile times (first call) are reported apart from run times (median of the timed calls).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
REC = RESULTS / "sim_speed_recording.npz"
#: the environment before this process set any XLA flag (make_recording calls prepare_cpu_backend): each
#: tree's worker starts from it, so the baseline gets only what its own code sets
_ENV0 = dict(os.environ)
FREE = ["F0", "b_p", "k_p", "tremor_amplitude", "tremor_frequency", "tremor_phase", "bias"]


def _setup():
    import jax

    jax.config.update("jax_enable_x64", True)
    from wristjax.backend import prepare_cpu_backend

    prepare_cpu_backend()
    return jax


def _timed(fn, *args, repeats=3):
    import jax

    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    c = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - t0)
    return c, statistics.median(runs), out


def w_step(B: int) -> dict:
    jax = _setup()
    import jax.numpy as jnp
    from jax import lax

    import wristjax as wj
    from wristjax import dynamics as D

    # the step as simulate runs it: a tree that pads the muscles to the SIMD width (_pad_muscles) steps the
    # padded model (the padding muscles have F0 = 0); flops per trajectory-step are then those of 4 muscles
    p = getattr(D, "_pad_muscles", lambda q: q)(wj.default_params())
    inp = wj.make_inputs(3, e_af=0.2, e_ae=0.2, M_e=wj.sinusoid(0.1, 5.0))
    st0, u_rf0, _, _ = D.initial_state(p, inp, theta0=0.0)
    y0 = {n: getattr(st0, n) for n in D._CONT}
    dt, N = 2e-4, (10_000 if B == 1 else 2_000)
    M = p.n_muscles

    def step(y, k):
        return D._rk4_step(p, inp, "full", y, k * dt, dt, jnp.zeros(M), u_rf0)[0], None

    if B > 1:
        y0 = jax.tree.map(lambda a: a * (1 + 1e-3 * jnp.arange(B).reshape((B,) + (1,) * a.ndim)), y0)
        one = jax.jit(jax.vmap(lambda y: step(y, 0)[0]))
        many = jax.jit(jax.vmap(lambda y: lax.scan(step, y, jnp.arange(N))[0]))
    else:
        one = jax.jit(lambda y: step(y, 0)[0])
        many = jax.jit(lambda y: lax.scan(step, y, jnp.arange(N))[0])
    t0 = time.perf_counter()
    ca = one.lower(y0).compile().cost_analysis()
    c_one = time.perf_counter() - t0
    ca = ca[0] if isinstance(ca, list) else ca
    c, r, _ = _timed(many, y0, repeats=3)
    return dict(B=B, M=M, flops=ca.get("flops"), bytes=ca.get("bytes accessed"), compile_one_step_s=c_one,
                compile_scan_s=c, s_per_step=r / N, s_per_traj_step=r / N / B)


def w_peak() -> dict:
    jax = _setup()
    import jax.numpy as jnp

    n = 2048
    a = jnp.ones((n, n)) * 1.0001
    f = jax.jit(lambda x: x @ x)
    _, r, _ = _timed(f, a, repeats=5)
    return dict(n=n, gflops=2 * n ** 3 / r / 1e9)


def w_traj() -> dict:
    jax = _setup()
    import numpy as np

    import wristjax as wj
    import wristjax.trajectory as T

    dt = getattr(T, "FIT_DT", T.DEFAULT_DT)  # the step make_problem uses by default
    p = wj.default_params()
    inp = wj.make_inputs(3, e_af=0.2, e_ae=0.2, M_e=wj.sinusoid(0.1, 5.0))
    D = 4.0

    def run(h):
        f = jax.jit(lambda i: wj.simulate(p, i, duration=D, dt=h, save_every=int(round(0.01 / h))).theta)
        return _timed(f, inp, repeats=3)

    c, r, th = run(dt)
    _, _, th_ref = run(2e-4)
    return dict(dt=dt, duration=D, compile_s=c, run_s=r, sim_s_per_wall_s=D / r,
                theta_err_vs_0p2ms=float(np.max(np.abs(np.asarray(th) - np.asarray(th_ref)))))


def w_fit() -> dict:
    jax = _setup()
    import jax.numpy as jnp

    from wristjax.data import load_recording
    from wristjax.inference import make_problem
    import wristjax as wj

    rec = load_recording(REC)
    meta = json.loads(Path(str(REC) + ".json").read_text())
    prob = make_problem(rec, wj.default_params(), free=FREE, drive0=meta["drive"])
    z = jnp.asarray(prob.z0)
    fl = jax.jit(prob.loss)
    fg = jax.jit(jax.value_and_grad(prob.loss))
    cl, rl, lv = _timed(fl, z, repeats=2)
    cg, rg, (_, g) = _timed(fg, z, repeats=2)

    # what Levenberg-Marquardt evaluates each step: residuals and their Jacobian, forward mode (res_jac, which
    # both trees have; the gradient 2 J^T r / n_eff from it is checked where the tree defines it)
    cj, rj, _ = _timed(jax.jit(prob.res_jac), z, repeats=2)
    fvg = getattr(prob, "forward_value_and_grad", None)
    gj = jax.jit(fvg)(z)[1] if fvg is not None else jnp.full_like(g, jnp.nan)
    return dict(dt=prob.static["dt"], loss=float(lv), grad_norm=float(jnp.linalg.norm(g)), compile_loss_s=cl,
                loss_s=rl, compile_grad_s=cg, grad_s=rg, compile_jac_s=cj, jac_s=rj,
                grad_fwd_vs_rev=float(jnp.max(jnp.abs(gj - g)) / jnp.max(jnp.abs(g))))


def w_fitfull() -> dict:
    """A complete default Levenberg-Marquardt fit (4 batched restarts, at most 50 steps, compile included)
    of the 10 s recording from F0 -15 %, b_p +25 %, k_p -20 %."""
    jax = _setup()
    import jax.numpy as jnp

    import wristjax as wj
    from wristjax.data import load_recording
    from wristjax.handles import ParamSpec, scale_params

    rec = load_recording(REC)
    p = wj.default_params()
    p0 = scale_params(p, ParamSpec.from_labels(p, ["F0", "b_p", "k_p"]), jnp.log(jnp.array([0.85, 1.25, 0.8])))
    t0 = time.perf_counter()
    r = wj.fit(rec, p0, free=FREE, method="lm", progress=False)
    return dict(wall_s=time.perf_counter() - t0, steps=int(r.n_steps), loss=float(r.loss), status=r.status,
                estimates=dict(zip(r.names, map(float, r.estimates))), stderr=dict(zip(r.names, map(float, r.stderr))))


def w_batch(layout: str = "default") -> dict:
    """``layout="default"``: ``jax.vmap`` of ``simulate`` with its defaults (what a user's own vmap gets);
    ``"study"``: with ``vectorize="batch"`` where the tree has it (the layout of the library's tremor
    batches, ``wristjax.tremor.points``); a tree without it runs its default."""
    jax = _setup()
    import inspect

    import numpy as np

    import wristjax as wj
    import wristjax.trajectory as T
    from benchmarks._shared import random_tremor_inputs

    B, D = 1024, 2.0
    p = wj.default_params()
    inputs = random_tremor_inputs(3, B)
    dt = T.DEFAULT_DT
    kw = {}
    if layout == "study" and "vectorize" in inspect.signature(wj.simulate).parameters:
        kw = dict(vectorize="batch")
    f = jax.jit(jax.vmap(lambda i: wj.simulate(p, i, duration=D, dt=dt, theta0=0.0, save_every=10, **kw).theta))
    c, r, th = _timed(f, inputs, repeats=1)
    return dict(B=B, duration=D, dt=dt, compile_s=c, run_s=r, sim_s_per_wall_s=B * D / r,
                theta_checksum=float(np.sum(np.asarray(th)[:, -1])), simulate_kwargs=kw)


WORKERS = dict(step1=lambda: w_step(1), step1024=lambda: w_step(1024), peak=w_peak, traj=w_traj, fit=w_fit,
               batch=w_batch, batchstudy=lambda: w_batch("study"), fitfull=w_fitfull)


def make_recording() -> None:
    _setup()
    import dataclasses

    import jax
    import numpy as np

    import wristjax as wj
    from wristjax.data import fig3_protocol, save_recording, synthetic_recording

    base = fig3_protocol(duration=10.0, t_cocontraction=5.0)
    stim = dict(base.stim)
    stim["amplitude_extensor"] = np.where(base.t >= 5.0 - 1e-12, 0.019, 0.0)
    pr = dataclasses.replace(base, stim=stim, tremor_amplitude=0.1, tremor_frequency=5.5, tremor_phase=0.3,
                             name="fig3_sinusoid_10s")
    rec = synthetic_recording(wj.default_params(), pr, jax.random.PRNGKey(7), noise_std=0.02, bias=0.01,
                              bias_walk=0.0)
    RESULTS.mkdir(exist_ok=True)
    save_recording(rec, REC)
    Path(str(REC) + ".json").write_text(json.dumps(dict(drive=dict(
        tremor_amplitude=0.1, tremor_frequency=5.5, tremor_phase=0.3, bias=0.01, drift=0.0))))


def _spawn(tree: str, name: str) -> dict:
    env = dict(_ENV0, PYTHONPATH=tree)
    code = (f"import importlib.util, json; import wristjax; "
            f"assert wristjax.__file__.startswith({tree!r}), wristjax.__file__; "
            f"s = importlib.util.spec_from_file_location('bench_sim_speed', {str(Path(__file__).resolve())!r}); "
            f"m = importlib.util.module_from_spec(s); s.loader.exec_module(m); "
            f"print('RESULT', json.dumps(m.WORKERS[{name!r}]()))")
    cmd = [sys.executable, "-c", code]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd="/tmp")
    line = [x for x in out.stdout.splitlines() if x.startswith("RESULT ")]
    if not line:
        raise RuntimeError(f"{name} in {tree} failed:\n{out.stderr[-3000:]}")
    return json.loads(line[0][7:])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--old", required=True,
                    help="checkout of the baseline commit, e.g. made by `git worktree add --detach ../base 2a8fef0`")
    ap.add_argument("--old-label", default="main 2a8fef0", help="what the baseline is, for the report")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--only", nargs="*", default=None)
    a = ap.parse_args()
    if not REC.exists():
        make_recording()
    names = list(a.only or ["peak", "step1", "step1024", "traj", "fit", "batch", "batchstudy"])
    res = {n: dict(old=[], new=[]) for n in names}
    res["_meta"] = dict(old_label=a.old_label)
    for n in names:
        rounds = 1 if n in ("peak", "fit", "batch", "batchstudy", "fitfull") else a.rounds
        for _ in range(rounds):
            for tag, tree in (("old", a.old), ("new", str(ROOT))):
                r = _spawn(tree, n)
                res[n][tag].append(r)
                print(n, tag, r, flush=True)
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / "sim_speed.json"
    if a.only and path.exists():  # a partial rerun replaces those workloads and keeps the others
        res = {**json.loads(path.read_text()), **res}
    path.write_text(json.dumps(res, indent=1))
    write_md(res)


def _med(rows, key):
    return statistics.median(r[key] for r in rows)


def write_md(res: dict) -> None:
    L = ["# Forward-simulation speed: this branch against today's main, same run (issue 15)", "",
         "Produced by `python -m benchmarks.bench_sim_speed` (protocol in its docstring); old = "
         f"`PYTHONPATH=<baseline checkout>` ({res.get('_meta', {}).get('old_label', 'main 2a8fef0')}), "
         "new = this checkout, alternated in fresh subprocesses. "
         "2 shared CPU cores under load: ratios are the result, absolute times are not.", ""]
    if "peak" in res:
        L.append(f"CPU float64 peak (2,048² matmul, measured here): {_med(res['peak']['new'], 'gflops'):.1f} GFLOP/s.")
        L.append("")
    peak = _med(res["peak"]["new"], "gflops") if "peak" in res else None
    for n in ("step1", "step1024"):
        if n not in res:
            continue
        o, w = res[n]["old"], res[n]["new"]
        fl = w[0]["flops"] / w[0]["B"]
        so, sn = _med(o, "s_per_traj_step"), _med(w, "s_per_traj_step")
        L += [f"## One RK4 step, batch {w[0]['B']}", "",
              "| | time per trajectory-step | flops/s (new step's flops) | of peak | compile (scan) [s] |",
              "|---|---|---|---|---|"]
        for tag, s, rows in (("old", so, o), ("new", sn, w)):
            g = fl / s / 1e9
            L.append(f"| {tag} | {s * 1e6:.3g} µs | {g:.3g} GFLOP/s | "
                     f"{(100 * g / peak) if peak else float('nan'):.2g} % | {_med(rows, 'compile_scan_s'):.3g} |")
        L += ["", f"Flops per trajectory-step as XLA's cost analysis counts them: new {fl:.0f} "
              f"({w[0].get('M', 3)} muscles as the tree steps them), old "
              f"{o[0]['flops'] / o[0]['B']:.0f} ({o[0].get('M', 3)} muscles) (a step whose four RK4 stages run "
              f"as a loop is counted as ONE stage: XLA counts a loop body once; an unrolled step of the same "
              f"3-muscle model counted 3,416). "
              f"Speed-up {so / sn:.2f}x.", ""]
    if "traj" in res:
        o, w = res["traj"]["old"], res["traj"]["new"]
        L += ["## One full-model trajectory (4 s) at the fit's default step", "",
              "| | dt [ms] | sim-s / wall-s | compile [s] | θ error vs 0.2 ms [rad] |", "|---|---|---|---|---|"]
        for tag, rows in (("old", o), ("new", w)):
            L.append(f"| {tag} | {rows[0]['dt'] * 1e3:g} | {_med(rows, 'sim_s_per_wall_s'):.3g} | "
                     f"{_med(rows, 'compile_s'):.3g} | {rows[0]['theta_err_vs_0p2ms']:.2e} |")
        L += ["", f"Ratio new/old: {_med(w, 'sim_s_per_wall_s') / _med(o, 'sim_s_per_wall_s'):.2f}x.", ""]
    if "fit" in res:
        o, w = res["fit"]["old"], res["fit"]["new"]
        L += ["## 10 s fit loss and gradient (make_problem defaults)", "",
              "| | dt [ms] | loss | loss [s] | loss + reverse gradient [s] | residuals + forward Jacobian "
              "(the fit's step) [s] | compile loss / reverse / forward [s] |", "|---|---|---|---|---|---|---|"]
        for tag, rows in (("old", o), ("new", w)):
            r = rows[0]
            L.append(f"| {tag} | {r['dt'] * 1e3:g} | {r['loss']:.5f} | {r['loss_s']:.3g} | {r['grad_s']:.3g} | "
                     f"{r.get('jac_s', float('nan')):.3g} | {r['compile_loss_s']:.3g} / {r['compile_grad_s']:.3g}"
                     f" / {r.get('compile_jac_s', float('nan')):.3g} |")
        jo, jn = o[0].get("jac_s", float("nan")), w[0].get("jac_s", float("nan"))
        L += ["", f"Speed-up new/old: loss {o[0]['loss_s'] / w[0]['loss_s']:.2f}x, loss + reverse gradient "
              f"{o[0]['grad_s'] / w[0]['grad_s']:.2f}x, forward Jacobian {jo / jn:.2f}x; the fit's step (forward) "
              f"new against the old loss + reverse gradient: {o[0]['grad_s'] / jn:.2f}x.  Forward and reverse "
              f"gradients agree to {w[0].get('grad_fwd_vs_rev', float('nan')):.1e} (max relative).", ""]
    if "fitfull" in res:
        o, w = res["fitfull"]["old"][0], res["fitfull"]["new"][0]
        dev = max(abs(w["estimates"][k] - v) / max(abs(v), 1e-300) for k, v in o["estimates"].items())
        L += ["## A complete default LM fit of the 10 s recording (`--only fitfull`)", "",
              "| | wall [s], compile included | steps | loss | status |", "|---|---|---|---|---|"]
        for tag, r in (("old", o), ("new", w)):
            L.append(f"| {tag} | {r['wall_s']:.4g} | {r['steps']} | {r['loss']:.6g} | {r['status']} |")
        L += ["", f"Speed-up {o['wall_s'] / w['wall_s']:.2f}x; estimates differ by at most {dev:.1e} (relative).", ""]
    for n, title in (("batch", "`jax.vmap(simulate)` with its defaults"),
                     ("batchstudy", "the tremor study's layout (`vectorize=\"batch\"` where the tree has it)")):
        if n not in res:
            continue
        o, w = res[n]["old"], res[n]["new"]
        L += [f"## Batch 1,024 × 2 s at the tremor study's default step: {title}", "",
              "| | dt [ms] | simulate options | sim-s / wall-s | compile [s] |", "|---|---|---|---|---|"]
        for tag, rows in (("old", o), ("new", w)):
            L.append(f"| {tag} | {rows[0]['dt'] * 1e3:g} | {rows[0].get('simulate_kwargs') or 'defaults'} | "
                     f"{_med(rows, 'sim_s_per_wall_s'):.4g} | {_med(rows, 'compile_s'):.3g} |")
        L += ["", f"Throughput ratio new/old: {_med(w, 'sim_s_per_wall_s') / _med(o, 'sim_s_per_wall_s'):.2f}x; "
              f"final-θ checksum old {o[0]['theta_checksum']:.12g}, new {w[0]['theta_checksum']:.12g}.", ""]
    (RESULTS / "sim_speed.md").write_text("\n".join(L) + "\n")


if __name__ == "__main__":
    main()
