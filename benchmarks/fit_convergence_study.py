"""Convergence of the sinusoid fit from a user's start (issue 14 item 5): old vs new drive start.

Run:  ``python benchmarks/fit_convergence_study.py [first_seed] [last_seed_exclusive]`` (default 0 20),
``python benchmarks/fit_convergence_study.py --restarts-all FIRST LAST [N]`` (the fit with N batched
restarts on every seed, resumable; rows in ``fit_convergence_restarts.jsonl``), then ``python benchmarks/fit_convergence_study.py --report`` to write
``benchmarks/results/fit_convergence.{json,md}`` from the finished seeds.  Each finished seed is
appended as one JSON line to ``benchmarks/results/fit_convergence.jsonl``; a rerun skips the seeds
already there (resume).

Per seed: a Fig. 3-type recording of the full model, 6 s at 100 Hz: a sinusoidal tremor moment
(amplitude 0.1 N·m, frequency uniform in [4.5, 6.5] Hz, phase uniform in (-π, π]) throughout, and
from 3 s on an FES co-contraction by pulse trains on both channels (0.020 / 0.019 A, 250 µs,
40 Hz, as :func:`wristjax.data.fig3_protocol`'s co-contraction, through the recruitment model;
no extensor bursts: the tremor is the external moment); gyroscope white noise 0.02 rad/s and a
constant bias 0.01 rad/s.  The fit starts from F0 (scale), b_p and k_p each 10-30 % off (random
sign), J known (held), and frees F0, b_p, k_p, the tremor amplitude, frequency and phase and the
bias; LM with its 50-step limit.  Two starts side by side on the same compiled problem:

* ``given`` (the old default): frequency at the recording's spectral peak, amplitude 0.05 N·m,
  phase 0, bias 0 (``fit(drive_start="given")``);
* ``varpro`` (the new default): the drive from variable projection at the starting model
  parameters (``fit(drive_start="varpro")``).

A fit reaches the noise floor when its final loss is within 5 % of the loss at the truth.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import numpy as np  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.data import Protocol, fig3_protocol, synthetic_recording  # noqa: E402
from wristjax.inference import make_problem  # noqa: E402

FREE = ["F0", "b_p", "k_p", "tremor_amplitude", "tremor_frequency", "tremor_phase", "bias"]
RESULTS = Path(__file__).resolve().parent / "results"
JSONL = RESULTS / "fit_convergence.jsonl"
DURATION, T_CC, NOISE, BIAS = 6.0, 3.0, 0.02, 0.01


def protocol(f: float, phase: float, amplitude: float = 0.1) -> Protocol:
    """Fig. 3-type schedule: sinusoidal tremor moment, pulse co-contraction on both channels from T_CC."""
    base = fig3_protocol(duration=DURATION, t_cocontraction=T_CC)
    t = base.t
    stim = dict(base.stim)
    stim["amplitude_extensor"] = np.where(t >= T_CC - 1e-12, 0.019, 0.0)
    return dataclasses.replace(base, stim=stim, tremor_amplitude=amplitude, tremor_frequency=f, tremor_phase=phase,
                               name="fig3_sinusoid")


def case(seed: int):
    """(recording, start params, truth params, true drive, start factors) of one seed."""
    truth = wj.default_params()
    rng = np.random.default_rng(seed)
    ph, f = float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(4.5, 6.5))
    rec = synthetic_recording(truth, protocol(f, ph), jax.random.PRNGKey(1000 + seed), noise_std=NOISE, bias=BIAS,
                              bias_walk=0.0)
    fac = 1 + rng.choice([-1, 1], 3) * rng.uniform(0.1, 0.3, 3)
    p0 = truth.replace(F0=np.asarray(truth.muscles.F0) * fac[0], b_p=float(truth.joint.b_p) * fac[1],
                       k_p=float(truth.joint.k_p) * fac[2])
    tdrv = dict(tremor_amplitude=0.1, tremor_frequency=f, tremor_phase=ph, bias=BIAS, drift=0.0)
    return rec, p0, truth, tdrv, fac


ARMS = ("varpro", "given")


def one(seed: int, prev: dict | None = None) -> dict:
    """Both arms of one seed (an arm already in ``prev``, a row of an earlier run, is kept)."""
    rec, p0, truth, tdrv, fac = case(seed)
    t0 = time.perf_counter()
    if prev is None:
        truth_prob = make_problem(rec, truth, free=FREE, drive0=tdrv)
        loss_truth = float(truth_prob.loss(jax.numpy.asarray(truth_prob.z0)))
        row = dict(seed=seed, f=tdrv["tremor_frequency"], phase=tdrv["tremor_phase"], factors=fac.tolist(),
                   loss_truth=loss_truth, truth_eval_s=time.perf_counter() - t0)
    else:
        row = dict(prev)
        loss_truth = row["loss_truth"]
    prob = make_problem(rec, p0, free=FREE)  # shared by both arms: one compile of the LM step
    for arm in [a for a in ARMS if a not in row]:
        t0 = time.perf_counter()
        r = wj.fit(rec, p0, free=FREE, method="lm", drive_start=arm, problem=prob, progress=False)
        est = dict(zip(r.names, (float(v) for v in r.estimates), strict=True))
        row[arm] = dict(loss=float(r.loss), status=r.status, n_steps=int(r.n_steps), wall_s=time.perf_counter() - t0,
                        at_noise_floor=bool(r.loss <= 1.05 * loss_truth),
                        start=dict(zip(r.names, (float(v) for v in r.start), strict=True)), estimates=est)
    return row


def rows_so_far() -> dict:
    """seed -> its last row in the JSONL (complete or not)."""
    if not JSONL.exists():
        return {}
    rows = (json.loads(line) for line in JSONL.read_text().splitlines() if line.strip())
    return {r["seed"]: r for r in rows}


def report() -> dict:
    rows = sorted((r for r in rows_so_far().values() if all(a in r for a in ARMS)), key=lambda r: r["seed"])
    arms = ["given", "varpro"]
    out = dict(protocol=__doc__.split("Per seed:")[1].split("A fit reaches")[0].strip(), n_seeds=len(rows),
               rows=rows, summary={})
    lines = ["# Fit convergence from a user's start (issue 14 item 5)", "",
             f"Seeds finished: {len(rows)} (of 20 planned). Full model, 6 s at 100 Hz; see "
             "`benchmarks/fit_convergence_study.py` for the protocol.", "",
             "| arm | at noise floor | median final loss / loss at truth | median steps | median wall [s] |",
             "|---|---|---|---|---|"]
    for a in arms:
        n_ok = sum(r[a]["at_noise_floor"] for r in rows)
        ratio = [r[a]["loss"] / r["loss_truth"] for r in rows]
        out["summary"][a] = dict(at_noise_floor=n_ok, n=len(rows), median_loss_ratio=float(np.median(ratio)),
                                 median_steps=float(np.median([r[a]["n_steps"] for r in rows])),
                                 median_wall_s=float(np.median([r[a]["wall_s"] for r in rows])))
        s = out["summary"][a]
        lines.append(f"| {a} | {n_ok}/{len(rows)} | {s['median_loss_ratio']:.4g} | {s['median_steps']:.0f} | "
                     f"{s['median_wall_s']:.0f} |")
    both = sum(min(r["given"]["loss"], r["varpro"]["loss"]) <= 1.05 * r["loss_truth"] for r in rows)
    out["summary"]["best_of_varpro_and_given"] = dict(at_noise_floor=both, n=len(rows))
    lines.append(f"| best of both (restarts 0 and 1 of a fit with n_restarts >= 2) | {both}/{len(rows)} | | | |")
    rpath = RESULTS / "fit_convergence_restarts.jsonl"
    rrows = [json.loads(x) for x in rpath.read_text().splitlines() if x.strip()] if rpath.exists() else []
    truth_loss = {r["seed"]: r["loss_truth"] for r in rows}
    if rrows:
        lines += ["", "Batched restarts (`fit(..., n_restarts=N)`, restart 0 varpro, 1 given, others perturbed):", "",
                  "| seed | N | loss at truth | best loss | restart losses | status | wall [s] |", "|---|---|---|---|---|---|---|"]
        for n_r in sorted({r["n_restarts"] for r in rrows}):
            rows_n = {r["seed"]: r for r in rrows if r["n_restarts"] == n_r}  # the last row of each seed
            n_ok = sum(r.get("loss_truth", truth_loss.get(s, math.nan)) * 1.05 >= r["loss"] for s, r in rows_n.items())
            out["summary"][f"restarts_{n_r}"] = dict(at_noise_floor=n_ok, n=len(rows_n),
                                                     median_wall_s=float(np.median([r["wall_s"] for r in
                                                                                    rows_n.values()])))
            lines.insert(lines.index("| arm | at noise floor | median final loss / loss at truth | median steps | "
                                     "median wall [s] |") + 2,
                         f"| fit(n_restarts={n_r}) (batched restarts) | {n_ok}/{len(rows_n)} | | | "
                         f"{out['summary'][f'restarts_{n_r}']['median_wall_s']:.0f} |")
        for r in rrows:
            lt = r.get("loss_truth", truth_loss.get(r["seed"], float("nan")))
            ok = " ✓" if r["loss"] <= 1.05 * lt else ""
            lines.append(f"| {r['seed']} | {r['n_restarts']} | {lt:.4g} | {r['loss']:.4g}{ok} | "
                         f"{', '.join(f'{v:.4g}' for v in r['restart_losses'])} | {r['status']} | {r['wall_s']:.0f} |")
        out["restarts"] = rrows
    lines += ["", "| seed | f [Hz] | start factors F0, b_p, k_p | loss at truth | " +
              " | ".join(f"{a}: loss (status, steps)" for a in arms) + " |",
              "|---|---|---|---|" + "---|" * len(arms)]
    for r in rows:
        cells = [f"{r[a]['loss']:.4g}{' ✓' if r[a]['at_noise_floor'] else ''} ({r[a]['status']}, {r[a]['n_steps']})"
                 for a in arms]
        lines.append(f"| {r['seed']} | {r['f']:.3f} | {', '.join(f'{v:.2f}' for v in r['factors'])} | "
                     f"{r['loss_truth']:.4g} | " + " | ".join(cells) + " |")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "fit_convergence.json").write_text(json.dumps(out, indent=1) + "\n")
    (RESULTS / "fit_convergence.md").write_text("\n".join(lines) + "\n")
    return out


def fig3_shipped(n_restarts: int = 4) -> dict:
    """The shipped ``tests/data/fig3_full.csv`` fit of benchmarks/bench_fit.py (free J, b_p, F0, i_rh, bias;
    30 % off; LM 40 steps), with ``n_restarts`` batched restarts (restart 0 is the single-start fit)."""
    from benchmarks.bench_fit import _start  # noqa: PLC0415  (the benchmark's own start point)

    data = Path(__file__).resolve().parents[1] / "tests" / "data"
    tp = wj.load_params(data / "true_params.toml")
    rec = wj.load_recording(data / "fig3_full.csv")
    p0 = _start(tp).replace(i_rh=np.asarray(tp.muscles.i_rh) * 0.7)
    free = ["J", "b_p", "F0", "i_rh", "bias"]
    t0 = time.perf_counter()
    r = wj.fit(rec, p0, free=free, variant="full", method="lm", n_steps=40, sigma_angle=0.002, n_restarts=n_restarts,
               progress=False)
    return dict(n_restarts=n_restarts, loss=float(r.loss), restart_losses=[float(v) for v in r.restart_losses],
                best_restart=int(r.best_restart), status=r.status, n_steps=int(r.n_steps),
                wall_s=time.perf_counter() - t0, estimates=dict(zip(r.names, map(float, r.estimates), strict=True)),
                stderr=dict(zip(r.names, map(float, r.stderr), strict=True)))


def restarts(seed: int, n_restarts: int = 4) -> dict:
    """One seed fitted with the default start and ``n_restarts`` batched restarts (restart 0: the
    variable-projection start, 1: the given start, the others perturbed; the best is kept).

    The row carries the loss at the truth on the same problem (same dt and weights as the fit),
    so a row stands on its own."""
    rec, p0, truth, tdrv, fac = case(seed)
    t0 = time.perf_counter()
    truth_prob = make_problem(rec, truth, free=FREE, drive0=tdrv)
    loss_truth = float(truth_prob.loss(jax.numpy.asarray(truth_prob.z0)))
    t1 = time.perf_counter()
    r = wj.fit(rec, p0, free=FREE, method="lm", n_restarts=n_restarts, progress=False)
    return dict(seed=seed, n_restarts=n_restarts, loss=float(r.loss), restart_losses=[float(v) for v in r.restart_losses],
                best_restart=int(r.best_restart), status=r.status, n_steps=int(r.n_steps), loss_truth=loss_truth,
                at_noise_floor=bool(float(r.loss) <= 1.05 * loss_truth), factors=fac.tolist(),
                f=tdrv["tremor_frequency"], wall_s=time.perf_counter() - t1, truth_eval_s=t1 - t0,
                estimates=dict(zip(r.names, map(float, r.estimates), strict=True)))


if __name__ == "__main__":
    if sys.argv[1:2] == ["--restarts"]:
        row = restarts(int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 4)
        with (RESULTS / "fit_convergence_restarts.jsonl").open("a") as fh:
            fh.write(json.dumps(row) + "\n")
        print(json.dumps(row))
        sys.exit(0)
    if sys.argv[1:2] == ["--restarts-all"]:
        # every seed in [first, last) with N batched restarts, resumable (rows with the same N are kept)
        first, last = int(sys.argv[2]), int(sys.argv[3])
        n_r = int(sys.argv[4]) if len(sys.argv) > 4 else 4
        rpath = RESULTS / "fit_convergence_restarts.jsonl"
        done = set()
        if rpath.exists():
            done = {(r["seed"], r["n_restarts"]) for r in map(json.loads, rpath.read_text().splitlines())
                    if "loss_truth" in r}
        for s in range(first, last):
            if (s, n_r) in done:
                continue
            row = restarts(s, n_r)
            with rpath.open("a") as fh:
                fh.write(json.dumps(row) + "\n")
            print(json.dumps({k: row[k] for k in ("seed", "loss", "loss_truth", "at_noise_floor", "wall_s")}),
                  flush=True)
        sys.exit(0)
    if sys.argv[1:2] == ["--fig3"]:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        row = fig3_shipped(int(sys.argv[2]) if len(sys.argv) > 2 else 4)
        (RESULTS / "fit_fig3_restarts.json").write_text(json.dumps(row, indent=1) + "\n")
        print(json.dumps(row))
        sys.exit(0)
    if sys.argv[1:2] == ["--report"]:
        print(json.dumps(report()["summary"]))
        sys.exit(0)
    a, b = (int(v) for v in (sys.argv[1:3] if len(sys.argv) >= 3 else (0, 20)))
    RESULTS.mkdir(parents=True, exist_ok=True)
    for s in range(a, b):
        prev = rows_so_far().get(s)
        if prev is not None and all(k in prev for k in ARMS):
            continue
        row = one(s, prev)
        with JSONL.open("a") as fh:
            fh.write(json.dumps(row) + "\n")
        print(json.dumps({k: row[k] for k in ("seed", "loss_truth")} |
                         {a: (row[a]["loss"], row[a]["status"], round(row[a]["wall_s"])) for a in ("varpro", "given")}),
              flush=True)
