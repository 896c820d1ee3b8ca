"""Which RK4 step the tremor study needs (issue 15 item 1): tremor metrics against dt.

Run: ``python -m benchmarks.tremor_dt_study`` (a few minutes on the 2-core CPU); writes
``benchmarks/results/tremor_dt.{json,md}``.

What the tremor study reports are the metrics of :func:`wristjax.tremor.tremor_point`: the amplitude
and phase of the fundamental of θ and ω over whole periods after the transient, and the attenuation
(amplitude with muscles / without).  This study computes them with the library's own batched tremor
call (:func:`wristjax.tremor.points.batched_points`) at several steps dt, always sampled every 2 ms
(``save_every = 2 ms / dt``: only the integration changes), against the same points at dt = 0.05 ms:

* ``maps``: the default attenuation map (u_c0 = 0, 0.1, ..., 1 on the zero-torque curve × 3, 4, ...,
  12 Hz, 0.2 N·m, 2 s, metrics after 1 s), full and simplified model, and the no-muscle reference;
* ``batch``: the throughput benchmark's workload (``bench_tremor``: 64 random points, e_af in
  [0.1, 0.4], e_ae = 0.68 e_af, 3-12 Hz, 0.2 N·m);
* ``mechanisms``: the mechanism study's 15 cases (stiff tendons, doubled reflex gains, delays),
  :func:`wristjax.tremor.mechanism_study` at dt and at the reference.

Errors: the relative error of the θ amplitude (and of the attenuation), the absolute error of the
θ phase [rad], maximum over the points.  The accuracy asked of the tremor study is a relative
amplitude error of at most 1e-4 (the study resolves attenuations to 0.1 %; 1e-4 is ten times below
that); the report gives, per part, the largest step that meets it at every point.
Cost: wall time of the compiled batch call of the map (full model, 110 points), same process.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import numpy as np  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.tremor import mechanism_study  # noqa: E402
from wristjax.tremor.points import batched_points, co_contraction_curve, curve_at  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
DT_REF = 5e-5
DTS = [1e-4, 2e-4, 5e-4, 1e-3, 2e-3]
SAVE = 2e-3  # sample interval of the metrics [s] (every dt above divides it)
TOL = 1e-4  # the stated accuracy: relative θ-amplitude error
AMP = 0.2


def _points():
    p = wj.default_params()
    curve = co_contraction_curve(p)
    u = np.linspace(0.0, 1.0, 11)
    f = np.linspace(3.0, 12.0, 10)
    uu, ff = (x.ravel() for x in np.meshgrid(np.arange(11), np.arange(10), indexing="ij"))
    e_af, e_ae, k_c = curve_at(curve, u)
    maps = dict(e_af=e_af[uu], e_ae=e_ae[uu], freq=f[ff], k_c=k_c[uu], u_c0=u[uu])
    rng = np.random.default_rng(0)
    b_ef = rng.uniform(0.1, 0.4, 64)
    batch = dict(e_af=b_ef, e_ae=0.68 * b_ef, freq=rng.uniform(3.0, 12.0, 64), k_c=np.zeros(64))
    return p, maps, batch


def _batch(p, variant, pts, dt, timed=False):
    n = len(pts["freq"])
    kw = dict(duration=2.0, dt=dt, save_every=int(round(SAVE / dt)))
    args = (p, variant, pts["e_af"], pts["e_ae"], np.full(n, AMP), pts["freq"], pts["k_c"], 1.0)
    t0 = time.perf_counter()
    m, ok, st = jax.block_until_ready(batched_points(*args, **kw))
    first = time.perf_counter() - t0
    runs = []
    if timed:
        for _ in range(3):
            t0 = time.perf_counter()
            jax.block_until_ready(batched_points(*args, **kw))
            runs.append(time.perf_counter() - t0)
    m = jax.tree.map(np.asarray, m)
    return m, np.asarray(ok) & (np.asarray(st) == 0), first, (statistics.median(runs) if runs else None)


def _errors(m, ref, ok, ok_ref, ref_nm=None, m_nm=None):
    good = ok & ok_ref
    rel = np.abs(m.theta_amplitude / ref.theta_amplitude - 1.0)
    ph = np.abs(np.angle(np.exp(1j * (m.theta_phase - ref.theta_phase))))
    out = dict(n=int(good.size), n_ok=int(good.sum()), ok_differs=int(np.sum(ok != ok_ref)),
               max_rel_amplitude=float(np.max(rel[good])) if good.any() else None,
               median_rel_amplitude=float(np.median(rel[good])) if good.any() else None,
               max_phase_rad=float(np.max(ph[good])) if good.any() else None,
               worst_index=int(np.argmax(np.where(good, rel, -1.0))))
    if rel.size == 110:  # the default map: the worst error per co-contraction level (11 u_c0 x 10 f)
        out["max_rel_amplitude_by_u_c0"] = [float(x) for x in np.max(np.where(good, rel, 0.0).reshape(11, 10), 1)]
    if ref_nm is not None:
        att = m.theta_amplitude / m_nm.theta_amplitude
        att_ref = ref.theta_amplitude / ref_nm.theta_amplitude
        out["max_abs_attenuation"] = float(np.max(np.abs(att - att_ref)[good]))
    return out


def part_batches() -> dict:
    p, maps, batch = _points()
    refmap = dict(maps, e_af=np.zeros_like(maps["e_af"]), e_ae=np.zeros_like(maps["e_ae"]))  # no-muscle reference
    parts = (("maps/no_muscle", "no_muscle", refmap), ("maps/full", "full", maps),
             ("maps/simplified", "simplified", maps), ("batch/full", "full", batch))
    res, ref = {}, {}
    for dt in [DT_REF] + DTS:
        got, row = {}, {}
        for key, v, pts in parts:
            timed = key == "maps/full" and dt != DT_REF
            m, ok, first, run = _batch(p, v, pts, dt, timed=timed)
            got[key] = (m, ok)
            if dt == DT_REF:
                continue
            att = key.startswith("maps/") and v != "no_muscle"  # attenuation against the same dt's reference
            e = _errors(m, ref[key][0], ok, ref[key][1], ref["maps/no_muscle"][0] if att else None,
                        got["maps/no_muscle"][0] if att else None)
            if timed:
                e.update(first_call_s=first, run_s=run)
            row[key] = e
            print(f"dt {dt * 1e3:g} ms {key}: {e}", flush=True)
        if dt == DT_REF:
            ref = got
        else:
            res[f"{dt:g}"] = row
    return res


def part_mechanisms() -> dict:
    p = wj.default_params()
    out = {}
    ref = mechanism_study(p, dt=DT_REF, save_every=int(round(SAVE / DT_REF)))
    for dt in DTS:
        r = mechanism_study(p, dt=dt, save_every=int(round(SAVE / dt)))
        good = np.asarray(r["ok"]) & np.asarray(ref["ok"])
        row = {}
        for v in ("full", "simplified"):
            rel = np.abs(np.asarray(r[f"amp_{v}"]) / np.asarray(ref[f"amp_{v}"]) - 1.0)
            i = int(np.argmax(np.where(good, rel, -1.0)))
            row[v] = dict(max_rel_amplitude=float(np.max(rel[good])), worst_case=ref["label"][i],
                          max_abs_attenuation=float(np.max(np.abs(np.asarray(r[f"att_{v}"])
                                                                  - np.asarray(ref[f"att_{v}"]))[good])))
        row["ok_differs"] = int(np.sum(np.asarray(r["ok"]) != np.asarray(ref["ok"])))
        out[f"{dt:g}"] = row
        print(f"dt {dt * 1e3:g} ms mechanisms: {row}", flush=True)
    return out


def report(res: dict) -> str:
    lines = ["# Tremor metrics against the RK4 step (issue 15 item 1)", "",
             "Produced by `python -m benchmarks.tremor_dt_study` (protocol in its docstring). Reference dt = "
             f"{DT_REF * 1e3:g} ms; metrics sampled every {SAVE * 1e3:g} ms at every dt. Stated accuracy: relative "
             f"θ-amplitude error <= {TOL:g} at every point.", ""]
    b = res.get("batches", {})
    if b:
        lines += ["## Batched tremor points (library call `batched_points`)", "",
                  "| dt [ms] | part | points ok | max rel. θ amplitude | median | max θ phase [rad] "
                  "| max abs. attenuation | ok flags differing |", "|---|---|---|---|---|---|---|---|"]
        for dt, row in b.items():
            for key, e in row.items():
                att = e.get("max_abs_attenuation")
                lines.append(f"| {float(dt) * 1e3:g} | {key} | {e['n_ok']}/{e['n']} | {e['max_rel_amplitude']:.2e} "
                             f"| {e['median_rel_amplitude']:.2e} | {e['max_phase_rad']:.2e} | "
                             f"{'' if att is None else f'{att:.2e}'} | {e['ok_differs']} |")
        lines += ["", "Cost of the default map's full-model batch (110 points × 2 s, compiled, median of 3; "
                  "2 shared cores):", "", "| dt [ms] | run [s] | first call [s] | speed-up vs 0.2 ms |",
                  "|---|---|---|---|"]
        base = b.get("0.0002", {}).get("maps/full", {}).get("run_s")
        for dt, row in b.items():
            e = row["maps/full"]
            sp = f"{base / e['run_s']:.2f}" if base else ""
            lines.append(f"| {float(dt) * 1e3:g} | {e['run_s']:.3f} | {e['first_call_s']:.1f} | {sp} |")
        rows = [(dt, row["maps/full"].get("max_rel_amplitude_by_u_c0")) for dt, row in b.items()]
        if all(r is not None for _, r in rows):
            lines += ["", "Worst relative θ-amplitude error of the full model's map per co-contraction level "
                      "(over the 10 frequencies):", "",
                      "| dt [ms] | " + " | ".join(f"u_c0 {u:.1f}" for u in np.linspace(0, 1, 11)) + " |",
                      "|---|" + "---|" * 11]
            for dt, r in rows:
                lines.append(f"| {float(dt) * 1e3:g} | " + " | ".join(f"{x:.1e}" for x in r) + " |")
    mech = res.get("mechanisms", {})
    if mech:
        lines += ["", "## Mechanism study (15 cases, `mechanism_study`)", "",
                  "| dt [ms] | variant | max rel. θ amplitude | worst case | max abs. attenuation |",
                  "|---|---|---|---|---|"]
        for dt, row in mech.items():
            for v in ("full", "simplified"):
                e = row[v]
                lines.append(f"| {float(dt) * 1e3:g} | {v} | {e['max_rel_amplitude']:.2e} | {e['worst_case']} "
                             f"| {e['max_abs_attenuation']:.2e} |")
    lines += ["", f"Largest step meeting the relative θ-amplitude error <= {TOL:g} at every point, per part:", ""]
    parts = sorted({k for row in b.values() for k in row}) + (["mechanisms/full"] if mech else [])
    for part in parts:
        good = []
        for dt in b:
            e = mech.get(dt, {}).get("full") if part == "mechanisms/full" else b[dt].get(part)
            if e is not None and e["max_rel_amplitude"] <= TOL and not e.get("ok_differs", 0):
                good.append(float(dt))
        lines.append(f"- {part}: " + (f"{max(good) * 1e3:g} ms" if good else f"none of the steps tested (>= "
                                      f"{min(float(d) for d in b) * 1e3:g} ms)"))
    return "\n".join(lines) + "\n"


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / "tremor_dt.json"
    res = json.loads(path.read_text()) if path.exists() and "report" in argv else {}
    if "report" not in argv:
        if not argv or "batches" in argv:
            res["batches"] = part_batches()
        if not argv or "mechanisms" in argv:
            res["mechanisms"] = part_mechanisms()
        old = json.loads(path.read_text()) if path.exists() else {}
        res = {**old, **res}
        path.write_text(json.dumps(res, indent=1))
    md = report(res)
    (RESULTS / "tremor_dt.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
