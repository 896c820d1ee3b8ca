"""Integrator study: error vs dt, observed order, cost per simulated second, stability at low activation.

Run:  ``python benchmarks/integrator_study.py [--quick]``  (full: ~5-10 min on the 2-core CPU)

Prints the tables and writes ``benchmarks/results/integrator_study.md`` (and ``.json``).
Also usable through the suite protocol (``run(quick) -> dict``; ``benchmarks/bench_integrator.py``).

Sections
A. Delay-free full model (reflex gains k_rfs = k_rfd = 0; tau_d set to 40 ms so every dt
   divides it - it carries zeros), 1 s of co-contraction e_af = e_ae = 0.2 with a 5 Hz,
   0.1 N·m tremor moment, started at the static equilibrium.  Reference: diffrax Kvaerno5
   (implicit, adaptive, rtol 1e-10, atol 1e-12).  Error of classical RK4 for dt in
   {4, 2, 1, 0.5, 0.2, 0.1, 0.05} ms on a common 2 ms grid (4 ms for dt = 4 ms).
B. Smooth run (release 0.15 rad from the equilibrium, 40 ms, no tremor: no velocity changes
   sign, so the f_v kink at v = 0 is never crossed): observed order of RK4.
C. With the delayed reflex (default delays, 25.8 / 28.6 ms): no FES (e = 0, where ECRB's spindle is
   stretched past its threshold on every cycle), e = 0.05 (every spindle stays slack and silent) and
   e = 0.2 with taut spindles (u_gamma = 0.05): error vs RK4 at dt = 0.025 ms for dt in {0.2, 0.1, 0.05} ms.
D. Stability at low activation: e in {0, 0.01, 0.05, 0.2}, the section-A run, largest dt whose
   error against RK4 at 0.05 ms stays below 1e-3 rad (and finite).
"""

from __future__ import annotations

import json
import math
import platform
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import wristjax as wj  # noqa: E402
from wristjax.model import channel_to_muscles, state_rates  # noqa: E402
from wristjax.dynamics import initial_state  # noqa: E402

CONT = ("theta", "omega", "e_n", "a", "l_m", "l_if", "a_if")
GRID = 2e-3  # s, common comparison grid
OUT_MD = ROOT / "benchmarks" / "results" / "integrator_study.md"


def _device() -> str:
    d = jax.devices()[0]
    return f"{d.platform} ({d.device_kind}); {platform.processor() or platform.machine()}"


def _inputs(e, amp=0.1, freq=5.0):
    return wj.make_inputs(3, e_af=e, e_ae=e, M_e=wj.sinusoid(amp, freq))


_EQ = jax.jit(wj.release_equilibrium)


def _equilibrium(p, e):
    th, _, st = _EQ(p, jnp.full(3, e), jnp.zeros(3), 0.0)
    assert int(st) == 0, st
    return float(th)


def _run(p, inp, dt, theta0, duration=1.0, grid=GRID, variant="full"):
    """RK4 run saved on `grid` (or every step when dt > grid); returns (traj, compile_s, run_s)."""
    se = max(1, int(round(grid / dt)))

    def go():
        tr = wj.simulate(p, inp, duration=duration, dt=dt, variant=variant, theta0=theta0, save_every=se)
        return jax.block_until_ready(tr)

    t0 = time.perf_counter()
    tr = go()
    first = time.perf_counter() - t0
    runs = []
    for _ in range(2):
        t0 = time.perf_counter()
        tr = go()
        runs.append(time.perf_counter() - t0)
    run_s = float(np.median(runs))
    return tr, max(first - run_s, 0.0), run_s


def _diffrax_ref(p, inp, theta0, ts, duration=1.0, variant="full"):
    import diffrax as dfx  # noqa: PLC0415

    st0, _, _, _ = initial_state(p, inp, variant=variant, theta0=theta0)
    y0 = {k: getattr(st0, k) for k in CONT}

    def rhs(t, y, args):
        pp, ii = args
        dy, _ = state_rates(pp, y, ii.u_h(t), channel_to_muscles(pp, ii.e_a(t)), ii.M_e(t)[0],
                            jnp.zeros(pp.n_muscles), variant)
        return {k: dy[k] for k in CONT}

    solve = jax.jit(lambda y, a: dfx.diffeqsolve(
        dfx.ODETerm(rhs), dfx.Kvaerno5(), 0.0, duration, 1e-5, y, args=a, saveat=dfx.SaveAt(ts=ts),
        stepsize_controller=dfx.PIDController(rtol=1e-10, atol=1e-12), max_steps=200_000))
    t0 = time.perf_counter()
    sol = jax.block_until_ready(solve(y0, (p, inp)))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    sol = jax.block_until_ready(solve(y0, (p, inp)))
    run_s = time.perf_counter() - t0
    assert sol.result == dfx.RESULTS.successful
    return sol, first - run_s, run_s, int(sol.stats["num_steps"])


def _err(tr, ref_theta, ref_lm, stride):
    th = np.asarray(tr.theta)
    if not np.all(np.isfinite(th)):
        return math.inf, math.inf
    rt, rl = np.asarray(ref_theta)[::stride], np.asarray(ref_lm)[::stride]
    n = min(len(th), len(rt))
    return float(np.max(np.abs(th[:n] - rt[:n]))), float(np.max(np.abs(np.asarray(tr.l_m)[:n] - rl[:n])))


def _order(dts, errs):
    ok = [(d, e) for d, e in zip(dts, errs, strict=True) if np.isfinite(e) and e > 0]
    if len(ok) < 2:
        return float("nan")
    x, y = np.log([d for d, _ in ok]), np.log([e for _, e in ok])
    return float(np.polyfit(x, y, 1)[0])


def run(quick: bool = False) -> dict:
    p0 = wj.default_params()
    p_nd = p0.replace(k_rfs=0.0, k_rfd=0.0, tau_d=0.04)
    res = {"device": _device(), "timings": {}, "checks": {}, "notes": []}
    lines = ["# Integrator study (classical RK4, fixed step)", "",
             f"Generated by `python benchmarks/integrator_study.py{' --quick' if quick else ''}` on {_device()}, "
             f"JAX {jax.__version__}, float64.  Timings: compile separately, run = median of 2 calls.", ""]

    # ---------------------------------------------------------------- A: error vs dt, delay-free
    e = 0.2
    th_eq = _equilibrium(p_nd, e)
    inp = _inputs(e)
    n_grid = int(round(1.0 / GRID)) + 1
    ts = jnp.arange(n_grid) * GRID
    sol, c_ref, r_ref, nsteps = _diffrax_ref(p_nd, inp, th_eq, ts)
    ref_th, ref_lm = np.asarray(sol.ys["theta"]), np.asarray(sol.ys["l_m"])
    dts_a = [2e-3, 1e-3, 5e-4, 2e-4, 1e-4] if quick else [4e-3, 2e-3, 1e-3, 5e-4, 2e-4, 1e-4, 5e-5]
    rows_a, errs_a = [], []
    for dt in dts_a:
        tr, c, r = _run(p_nd, inp, dt, th_eq)
        stride = max(1, int(round(dt / GRID)))
        eth, elm = _err(tr, ref_th, ref_lm, stride)
        errs_a.append(eth)
        rows_a.append((dt, eth, elm, c, r))
        res["timings"][f"A_dt_{dt * 1e3:g}ms"] = dict(compile_s=c, run_s=r, n=1, per_item_s=r,
                                                       note=f"1 s simulated, {int(round(1 / dt))} steps")
        print(f"A dt={dt * 1e3:g} ms: max|dθ|={eth:.3e} rad, max|dl_m|={elm:.3e}, run {r:.3f} s/simulated s")
    ptp = float(np.ptp(ref_th))
    lines += ["## A. Error vs dt: delay-free full model, 1 s co-contraction 0.2 + 5 Hz tremor", "",
              f"Full model (compliant tendon, spindle dynamics), reflex gains 0 (diffrax cannot do the delay), "
              f"e_af = e_ae = 0.2, M_e = 0.1 sin(2π·5 t) N·m, start at the static equilibrium "
              f"θ* = {th_eq:.4f} rad; θ oscillates over {ptp:.4f} rad peak-to-peak.  Reference: diffrax Kvaerno5, "
              f"rtol 1e-10, atol 1e-12 ({nsteps} adaptive steps; compile {c_ref:.1f} s, run {r_ref:.2f} s).  "
              f"Errors are maxima over a {GRID * 1e3:g} ms grid.", "",
              "| dt (ms) | max abs θ error (rad) | max abs l_m error (l0) | run time per simulated s (s) "
              "| compile (s) |", "|---|---|---|---|---|"]
    for dt, eth, elm, c, r in rows_a:
        lines.append(f"| {dt * 1e3:g} | {eth:.2e} | {elm:.2e} | {r:.3f} | {c:.1f} |")
    slope_a = _order([d for d in dts_a if d <= 1e-3], [x for d, x in zip(dts_a, errs_a, strict=True) if d <= 1e-3])
    lines += ["", f"Observed log-log slope of the θ error for dt ≤ 1 ms: {slope_a:.2f} (the tremor run crosses the "
              "force-velocity kink at v = 0 twice per cycle, so the order drops below 4; see B for a smooth run).", ""]
    res["checks"]["A_theta_err_at_0.2ms_rad"] = dict(zip([f"{d * 1e3:g}" for d in dts_a], errs_a, strict=True))["0.2"]
    res["checks"]["A_slope"] = slope_a

    # ---------------------------------------------------------------- B: order on a smooth run
    dts_b = [4e-4, 2e-4, 1e-4, 5e-5, 2.5e-5]
    lines += ["## B. Order on a smooth run", "",
              "Release 0.15 rad into flexion from θ* (e = 0.2, no tremor), 40 ms: no velocity changes sign.  "
              "Error against RK4 at 12.5 µs on a 0.4 ms grid.", "",
              "| variant | " + " | ".join(f"dt {d * 1e3:g} ms" for d in dts_b) + " | slope |",
              "|---|" + "---|" * (len(dts_b) + 1)]
    inp0 = _inputs(e, amp=0.0)
    for variant in (("simplified",) if quick else ("full", "simplified")):
        outs = {}
        for dt in dts_b + [1.25e-5]:
            tr = wj.simulate(p_nd, inp0, duration=0.04, dt=dt, variant=variant, theta0=th_eq + 0.15,
                             save_every=int(round(4e-4 / dt)))
            outs[dt] = np.asarray(tr.theta)
        errs = [float(np.max(np.abs(outs[d] - outs[1.25e-5]))) for d in dts_b]
        sl = _order(dts_b, errs)
        res["checks"][f"B_slope_{variant}"] = sl
        lines.append(f"| {variant} | " + " | ".join(f"{x:.1e}" for x in errs) + f" | **{sl:.2f}** |")
        print(f"B {variant}: errors {errs}, slope {sl:.2f}")
    lines.append("")

    # ---------------------------------------------------------------- C: with the delayed reflex
    dts_c = [2e-4, 1e-4] if quick else [2e-4, 1e-4, 5e-5]
    lines += ["## C. With the delayed stretch reflex (default delays)", "",
              "Default parameters (reflex on, τ_d = 25.8 / 28.6 ms), co-contraction e, same tremor, start at the "
              "equilibrium θ*.  Reference: RK4 at 0.025 ms (dt must divide the delays, so no adaptive reference "
              "exists).", "",
              "| e | θ* (rad) | max u_rf | dt (ms) | max abs θ error (rad) | max abs l_m error (l0) "
              "| run time per simulated s (s) |", "|---|---|---|---|---|---|---|"]
    # Slack spindles rest silent at l_if = 1 (MODEL.md §8): with u_h = u_gamma = 0 only ECRB, which rests
    # near its threshold (l_m ≈ 0.98), is stretched past it, and only with little co-contraction (e = 0).
    # Taut spindles (u_gamma = 0.05) fire on every cycle at any co-contraction.
    cases_c = (("0", 0.0, p0), ("0.05", 0.05, p0), ("0.2, u_gamma 0.05", 0.2, p0.replace(u_gamma=0.05)))
    for tag, ec, pc in cases_c:
        th_c = _equilibrium(pc, ec)
        inp_c = _inputs(ec)
        ref_c, _, _ = _run(pc, inp_c, 2.5e-5, th_c)
        urf_max = float(np.max(np.asarray(ref_c.u_rf)))
        errs_c = []
        for dt in dts_c:
            tr, c, r = _run(pc, inp_c, dt, th_c)
            eth, elm = _err(tr, ref_c.theta, ref_c.l_m, 1)
            errs_c.append(eth)
            lines.append(f"| {tag} | {th_c:.4f} | {urf_max:.3f} | {dt * 1e3:g} | {eth:.2e} | {elm:.2e} | {r:.3f} |")
            print(f"C e={tag} dt={dt * 1e3:g} ms: max|dθ|={eth:.3e} (max u_rf {urf_max:.3f})")
        sl_c = _order(dts_c, errs_c)
        key = tag.replace(", u_gamma ", "_ug")
        res["checks"][f"C_slope_e{key}"] = sl_c
        res["checks"][f"C_theta_err_at_0.2ms_rad_e{key}"] = errs_c[0]
        lines.append(f"| {tag} | | | slope | **{sl_c:.2f}** | | |")
    lines += ["", "Where a spindle fires, order ≈ 2, not 4: the spindle's slack/taut switch (ε⁺ has a kink) and the clip of eq. (12) are "
              "crossed every tremor cycle, and the delay line holds one value per step.  The dynamic reflex term is "
              "averaged exactly over each step (Δε⁺/dt); before that fix (commit 'simulate: exact step average of the "
              "dynamic reflex term') the e = 0.05 error at 0.2 ms was 2.45e-3 rad with order ≈ 1.8.", ""]
    errs_c = [res["checks"]["C_theta_err_at_0.2ms_rad_e0.05"]]

    # ---------------------------------------------------------------- D: stability at low activation
    es = [0.0, 0.01, 0.05, 0.2]
    dts_d = [8e-3, 4e-3, 2e-3, 1e-3, 5e-4, 2e-4] if not quick else [2e-3, 1e-3, 5e-4, 2e-4]
    table = {}
    for ee in es:
        th_d = _equilibrium(p_nd, ee)
        inp_d = _inputs(ee)
        ref, _, _ = _run(p_nd, inp_d, 5e-5, th_d)
        table[ee] = {}
        for dt in dts_d:
            tr, _, _ = _run(p_nd, inp_d, dt, th_d)
            eth, _ = _err(tr, ref.theta, ref.l_m, max(1, int(round(dt / GRID))))
            finite = all(np.all(np.isfinite(np.asarray(getattr(tr, k)))) for k in ("l_m", "l_if", "e_n", "a"))
            table[ee][dt] = eth if finite else math.inf
        print(f"D e={ee}: " + ", ".join(f"{d * 1e3:g} ms: {table[ee][d]:.1e}" for d in dts_d))
    lines += ["## D. Stability and accuracy at low activation", "",
              "Section-A run (delay-free) at co-contraction e; max abs θ error (rad) against RK4 at 0.05 ms.  "
              "`inf` = the run blew up (θ or any muscle/spindle state non-finite).", "",
              "| e | " + " | ".join(f"dt {d * 1e3:g} ms" for d in dts_d) + " | largest dt with error < 1e-3 rad |",
              "|---|" + "---|" * (len(dts_d) + 1)]
    for ee in es:
        good = [d for d in dts_d if table[ee][d] < 1e-3]
        lim = f"{max(good) * 1e3:g} ms" if good else "< tested"
        res["checks"][f"D_stable_dt_ms_e{ee}"] = max(good) * 1e3 if good else 0.0
        lines.append(f"| {ee} | " + " | ".join(f"{table[ee][d]:.1e}" for d in dts_d) + f" | {lim} |")
    lines.append("")

    # ---------------------------------------------------------------- conclusion
    err02 = res["checks"]["A_theta_err_at_0.2ms_rad"]
    r02 = [r for d, _, _, _, r in rows_a if abs(d - 2e-4) < 1e-12][0]
    lines += ["## Default dt", "",
              f"`DEFAULT_DT = 0.2 ms`.  It is the largest step that makes both default reflex delays (25.8 and "
              f"28.6 ms) whole numbers of steps (their common divisor), and at it RK4 is within {err02:.1e} rad "
              f"of the adaptive reference on the delay-free run and within {errs_c[0]:.1e} rad of a 0.025 ms run "
              f"with the reflex on, at {r02:.2f} s of CPU per simulated second.  The 5-muscle set needs 0.1 ms "
              "(ECU's 28.3 ms).  Larger steps are accurate while the muscles are active, but see D for the "
              "low-activation limit.", ""]
    OUT_MD.parent.mkdir(parents=True, exist_ok=True)
    text = "\n".join(lines) + "\n"
    if not quick:
        tmp = OUT_MD.with_suffix(".md.tmp")
        tmp.write_text(text)
        tmp.replace(OUT_MD)
        OUT_MD.with_suffix(".json").write_text(json.dumps(res, indent=2, default=float))
    print("\n" + text)
    res["notes"].append(f"table written to {OUT_MD.relative_to(ROOT)}" if not quick else "quick mode: no file")
    return res


if __name__ == "__main__":
    run(quick="--quick" in sys.argv[1:])
