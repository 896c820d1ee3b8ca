"""Coverage of the Whittle fit's Laplace intervals on synthetic recordings with a stochastic drive (issue 14 item 4).

Run:  ``python benchmarks/whittle_coverage.py [n_seeds]``  (default 20) from the repository root; writes
``benchmarks/results/whittle_coverage.json`` and ``.md`` (one JSON line per seed on stdout as it goes).
``python benchmarks/whittle_coverage.py sinusoid [n_seeds]`` (default 2) fits the first seeds' recordings
with today's sinusoid fit into ``whittle_coverage_sinusoid.json``, which the ``.md`` then includes (rerun
the first command, or ``python benchmarks/whittle_coverage.py report``, to rewrite it).

Per seed (``numpy`` generator seeded with the seed): true parameters = defaults with k_p, b_p and the F0
scale each 10-30 % off (random sign), a stochastic drive (:class:`wristjax.TremorDrive`) with f0, half-width
and rms each 10-30 % off the nominal (5 Hz, 0.3 Hz, 0.02 N·m); a 16 s recording at 100 Hz of the
``VARIANT`` model (dt = 0.2 ms; "simplified": see VARIANT for why not "full"), FES off for 8 s, then on
at the point u_c0 = 0.5 of the default parameters' zero-torque curve
(:func:`wristjax.zero_torque_curve`, :func:`wristjax.f0`), gyroscope noise 0.02 rad/s, bias 0.01 rad/s with
the default random-walk drift 0.002 rad/s/√s (:func:`wristjax.synthetic_recording`).  Whittle fit
(:func:`wristjax.fit_whittle`, the same variant linearised, 1-15 Hz, first 2 s after each switch dropped) from
the default parameters and the data-driven drive start, J held at its true (= default) value.  Per free
parameter: the fraction of seeds whose truth lies inside estimate ± 2 s.e. and the mean and rms of the error
in s.e.  The same recordings are also fitted (first ``n_sinusoid_seeds``) with today's sinusoid fit
(:func:`wristjax.fit`, LM, free J-held k_p, b_p, F0, tremor amplitude / frequency / phase and bias; frequency
start at the spectral peak; dt = 0.2 ms as the recordings; 20 LM steps at most: each step is 8 forward-mode
simulations of 16 s).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import numpy as np  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.data import sinusoid_protocol, synthetic_recording  # noqa: E402
from wristjax.inference.whittle_fit import make_whittle_problem  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
NOMINAL_DRIVE = dict(f0=5.0, half_width=0.3, rms=0.02)
FREE = ["k_p", "b_p", "F0", "drive_f0", "drive_half_width", "drive_rms", "gyro_noise"]
REPORT = ["k_p", "b_p", "F0", "drive_f0", "drive_half_width", "drive_rms"]
SIN_FREE = ["k_p", "b_p", "F0", "tremor_amplitude", "tremor_frequency", "tremor_phase", "bias"]
DURATION, FS, T_SWITCH, U_C0 = 16.0, 100.0, 8.0, 0.5
#: model variant of the recordings and of the fits.  "simplified", not "full": on the shared 2-core machine
#: (load ~10 while this ran) the full model's Hessian alone took 256 s to compile and 4 s per call, and a
#: 20-seed full-model study did not finish its first seed in 13 minutes; the full model works the same way
#: (tests/test_whittle.py, benchmarks/bench_whittle.py) but its study is left for a quiet machine.
VARIANT = "simplified"
NOISE, BIAS = 0.02, 0.01


def factors(rng, n):
    return 1.0 + rng.choice([-1.0, 1.0], n) * rng.uniform(0.1, 0.3, n)


def gaussian_rate(S_fn, n, fs, rng, factor=8):
    """A stationary Gaussian series (n,) with one-sided PSD S_fn(f): circulant embedding of factor*n samples."""
    m = factor * n
    f = np.fft.rfftfreq(m, 1.0 / fs)
    S = np.array(S_fn(f), float)
    S[0] = 0.0
    X = np.sqrt(S * fs * m / 4.0) * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
    X[-1] = X[-1].real * np.sqrt(2.0)
    return np.fft.irfft(X, n=m)[:n]


def make_case(seed, p0, e_af, e_ae, variant=VARIANT, kind="simulate", scale=1.0):
    """The seed's recording: ``kind`` "simulate" (the nonlinear model, :func:`wristjax.synthetic_recording`)
    or "gaussian" (diagnostic: a Gaussian series with the linearised model's own spectrum per condition,
    plus the same white noise and constant bias); ``scale`` multiplies the drive rms and the gyro noise."""
    rng = np.random.default_rng(seed)
    fk, fb, fF, f1, f2, f3 = factors(rng, 6)
    p_true = p0.replace(k_p=p0.joint.k_p * fk, b_p=p0.joint.b_p * fb, F0=p0.muscles.F0 * fF)
    drive = wj.TremorDrive(NOMINAL_DRIVE["f0"] * f1, NOMINAL_DRIVE["half_width"] * f2,
                           NOMINAL_DRIVE["rms"] * f3 * scale)
    prot = sinusoid_protocol(duration=DURATION, tremor_amplitude=0.0, steps=((0.0, 0.0, 0.0), (T_SWITCH, e_af, e_ae)),
                             sampling_rate=FS)
    if kind == "simulate":
        rec = synthetic_recording(p_true, prot, jax.random.PRNGKey(seed), noise_std=NOISE * scale, bias=BIAS,
                                  tremor_drive=drive, variant=variant)
    else:
        t = prot.t
        on = t >= T_SWITCH - 1e-9
        x = np.zeros_like(t)
        for mask, (a, b) in ((~on, (0.0, 0.0)), (on, (e_af, e_ae))):
            S_fn = lambda f, a=a, b=b: np.asarray(  # noqa: E731
                wj.model_rate_psd(p_true, drive, a, b, np.asarray(f), variant=variant)["psd"])
            x[mask] = gaussian_rate(S_fn, int(mask.sum()), FS, rng)
        x = x + NOISE * scale * rng.standard_normal(t.size) + BIAS
        rec = wj.Recording(t=t, angular_rate=x, stim={k: np.asarray(v, float) for k, v in prot.stim.items()},
                           sampling_rate=FS)
    truth = dict(k_p=float(p_true.joint.k_p), b_p=float(p_true.joint.b_p), F0=float(fF), drive_f0=float(drive.f0),
                 drive_half_width=float(drive.half_width), drive_rms=float(drive.rms), gyro_noise=NOISE * scale)
    return rec, truth


def whittle_case(rec, truth, p0, skip=2.0, variant=VARIANT, hessian=True, spectrum="linear", sim_options=None,
                 covariance="sandwich"):
    """One Whittle fit; per free name the estimate, truth and the error in s.e. of every covariance method
    (``z`` of the default, ``z_by_method``); ``hessian``: also the exact Hessian's (its compile is long);
    ``spectrum``, ``sim_options``: as :func:`wristjax.fit_whittle`."""
    t0 = time.time()
    prob = make_whittle_problem(rec, p0, free=FREE, variant=variant, skip=skip, spectrum=spectrum,
                                sim_options=sim_options)  # compiled once per structure
    res = wj.fit_whittle(rec, p0, problem=prob, progress=False, hessian=hessian, covariance=covariance)
    row = dict(status=res.status, n_steps=res.n_steps, wall_s=time.time() - t0, first_step_s=res.first_step_time,
               nll=res.nll, covariance=res.extra["covariance_method"], n_blocks=res.extra["n_blocks"])
    for n in FREE:
        e, s = res.estimate(n)
        i = res.names.index(n)
        se_m = {k: float(v[i]) for k, v in res.extra["stderr_by_method"].items()}
        row[n] = dict(estimate=e, stderr=s, stderr_by_method=se_m, truth=truth[n],
                      z=(e - truth[n]) / s if s > 0 else float("nan"),
                      z_by_method={k: (e - truth[n]) / v if v > 0 else float("nan") for k, v in se_m.items()})
    return row


def sinusoid_case(rec, truth, p0):
    t0 = time.time()
    res = wj.fit(rec, p0, free=SIN_FREE, method="lm", progress=False, n_steps=20, variant=VARIANT)
    row = dict(status=res.status, n_steps=res.n_steps, wall_s=time.time() - t0, loss=res.loss)
    for n in ("k_p", "b_p", "F0"):
        i = res.names.index(n)
        e, s = float(res.estimates[i]), float(res.stderr[i])
        row[n] = dict(estimate=e, stderr=s, truth=truth[n], z=(e - truth[n]) / s if s > 0 else float("nan"))
    return row


def summarise(rows, names, method=None):
    """Per name: coverage of the 2-s.e. interval, mean / rms error in s.e. (of ``method``; None: the fit's
    default ``z``), relative errors."""
    out = {}
    for n in names:
        z = np.array([r[n]["z"] if method is None else r[n]["z_by_method"].get(method, np.nan) for r in rows], float)
        rel = np.array([(r[n]["estimate"] - r[n]["truth"]) / r[n]["truth"] for r in rows])
        out[n] = dict(coverage_2se=float(np.mean(np.abs(z) <= 2.0)), mean_error_se=float(np.nanmean(z)),
                      rms_error_se=float(np.sqrt(np.nanmean(z**2))), mean_rel_error=float(np.mean(rel)),
                      rms_rel_error=float(np.sqrt(np.mean(rel**2))), n=int(z.size))
    return out


def markdown(summary, sin_summary, meta):
    lines = ["# Whittle fit: coverage of its 2-s.e. intervals (issue 14 item 4; default covariance first, every method below)", "",
             f"{meta['n_seeds']} seeds; {meta['setup']}", "",
             "| parameter | inside 2 s.e. | mean error [s.e.] | rms error [s.e.] | mean rel. error | rms rel. error |",
             "|---|---|---|---|---|---|"]
    for n, s in summary.items():
        lines.append(f"| `{n}` | {100 * s['coverage_2se']:.0f} % | {s['mean_error_se']:+.2f} | "
                     f"{s['rms_error_se']:.2f} | "
                     f"{100 * s['mean_rel_error']:+.2f} % | {100 * s['rms_rel_error']:.2f} % |")
    if sin_summary:
        lines += ["", f"Today's sinusoid fit (`wristjax.fit`, LM) on the first {meta['n_sin']} of the same recordings:",
                  "", "| parameter | inside 2 s.e. | mean error [s.e.] | rms error [s.e.] | mean rel. error | "
                      "rms rel. error |", "|---|---|---|---|---|---|"]
        for n, s in sin_summary.items():
            lines.append(f"| `{n}` | {100 * s['coverage_2se']:.0f} % | {s['mean_error_se']:+.2f} | "
                         f"{s['rms_error_se']:.2f} | {100 * s['mean_rel_error']:+.2f} % | "
                         f"{100 * s['rms_rel_error']:.2f} % |")
    by = meta.get("summary_by_method") or {}
    if by:
        lines += ["", "Every covariance method on the same fits (inside 2 s.e. / mean error in s.e.); `sandwich` (the "
                  "default): F⁻¹ M F⁻¹ with the exact Gaussian covariance of the periodogram bins; `block_sandwich`: "
                  "F⁻¹ (Σ_b g_b g_bᵀ) F⁻¹ over blocks of adjacent bins 1 Hz wide; `fisher`: F⁻¹; `hessian`: H⁻¹ "
                  "(Laplace):", "",
                  "| parameter | " + " | ".join(by) + " |", "|---|" + "---|" * len(by)]
        for n in summary:
            cells = [f"{100 * by[m][n]['coverage_2se']:.0f} % / {by[m][n]['mean_error_se']:+.2f}" for m in by]
            lines.append(f"| `{n}` | " + " | ".join(cells) + " |")
    if meta.get("first_20"):
        lines += ["", "The first 20 seeds alone (the default method; a 20-seed coverage of a true 90 % has a binomial "
                  "standard error of 7 points):", "", "| parameter | " + " | ".join(f"`{n}`" for n in meta["first_20"])
                  + " |", "|---|" + "---|" * len(meta["first_20"]),
                  "| inside 2 s.e. | " + " | ".join(f"{100 * v['coverage_2se']:.0f} %" for v in meta["first_20"].values())
                  + " |"]
    lines += ["", f"Timing: {meta['timing']}", ""]
    return "\n".join(lines)


def main(n_seeds=20, variant=VARIANT, hessian=True, covariance="sandwich"):
    p0 = wj.default_params()
    cv = wj.zero_torque_curve(p0)
    e_af, e_ae = (float(v) for v in wj.f0(cv, U_C0))
    rows = []
    t_all = time.time()
    for seed in range(n_seeds):
        t0 = time.time()
        rec, truth = make_case(seed, p0, e_af, e_ae, variant)
        t_sim = time.time() - t0
        row = whittle_case(rec, truth, p0, variant=variant, hessian=hessian, covariance=covariance)
        row["seed"], row["simulate_s"] = seed, t_sim
        rows.append(row)
        print(json.dumps({"seed": seed, **{n: {m: round(v, 3) for m, v in row[n]["z_by_method"].items()}
                                           for n in REPORT}, "status": row["status"],
                          "steps": row["n_steps"], "wall_s": round(row["wall_s"], 1), "sim_s": round(t_sim, 1)}),
              flush=True)
        OUT.mkdir(parents=True, exist_ok=True)  # the rows so far (a long study can be stopped and reported)
        (OUT / (f"whittle_coverage{'' if variant == VARIANT else '_' + variant}"
                f"{'' if covariance == 'sandwich' else '_' + covariance}_rows.json")).write_text(
            json.dumps(rows, indent=1))
    w = [r["wall_s"] for r in rows]
    meta = dict(n_seeds=n_seeds, C0_point=dict(u_c0=U_C0, e_af=e_af, e_ae=e_ae),
                setup=(f"16 s at 100 Hz, {variant} model (dt 0.2 ms; recordings and fits), FES off 0-8 s then "
                       f"on at u_c0 = {U_C0} of the default "
                       f"C0 (e_af = {e_af:.4f}, e_ae = {e_ae:.4f}); gyro noise {NOISE} rad/s + bias {BIAS} rad/s "
                       f"(random-walk drift 0.002 rad/s/sqrt(s)); k_p, b_p, F0 scale and drive f0, half-width, rms "
                       f"(nominal 5 Hz, 0.3 Hz, 0.02 N m) each 10-30 % off; J held at its true value; Whittle "
                       f"1-15 Hz, first 2 s after t = 0 and after the switch dropped; LM from the defaults."),
                timing=(f"Whittle fit wall time per seed median {np.median(w):.1f} s (first seed {w[0]:.1f} s incl. "
                        f"compile); total {time.time() - t_all:.0f} s"))
    OUT.mkdir(parents=True, exist_ok=True)
    summary = summarise(rows, REPORT + ["gyro_noise"])
    methods = list(rows[0]["k_p"]["z_by_method"])
    meta["summary_by_method"] = {m: summarise(rows, REPORT + ["gyro_noise"], m) for m in methods}
    meta["covariance_default"] = rows[0]["covariance"]
    sfx = ("" if variant == VARIANT else f"_{variant}") + ("" if covariance == "sandwich" else f"_{covariance}")
    if n_seeds > 20:  # the first 20 seeds alone (the study's earlier size): a 20-seed coverage is ±5-7 points
        meta["first_20"] = summarise(rows[:20], REPORT + ["gyro_noise"])
    (OUT / f"whittle_coverage{sfx}.json").write_text(json.dumps(dict(meta=meta, summary=summary, rows=rows), indent=1))
    report(sfx)


def partial(variant="full"):
    """Coverage tables of the seeds a stopped study wrote to ``whittle_coverage_<variant>_rows.json``
    (printed, and written to ``whittle_coverage_<variant>_partial.md``)."""
    sfx = "" if variant == VARIANT else f"_{variant}"
    rows = json.loads((OUT / f"whittle_coverage{sfx}_rows.json").read_text())
    names = REPORT + ["gyro_noise"]
    by = {m: summarise(rows, names, m) for m in rows[0]["k_p"]["z_by_method"]}
    w = [r["wall_s"] for r in rows]
    meta = dict(n_seeds=len(rows), summary_by_method=by,
                setup=f"{variant} model, the first {len(rows)} seeds of the study (stopped); as whittle_coverage.md",
                timing=f"fit wall time per seed median {np.median(w):.0f} s (first {w[0]:.0f} s incl. compile); "
                       f"statuses {sorted({r['status'] for r in rows})}, LM steps {[r['n_steps'] for r in rows]}")
    md = markdown(summarise(rows, names), {}, meta)
    (OUT / f"whittle_coverage{sfx}_partial.md").write_text(md)
    print(md)


def diagnose(kind, n_seeds=20, scale=1.0, skip=2.0):
    """Diagnostic variants (module docstring of :func:`make_case`): prints the coverage table, writes
    ``whittle_coverage_diag_<kind>_x<scale>_skip<skip>.json``."""
    p0 = wj.default_params()
    e_af, e_ae = (float(v) for v in wj.f0(wj.zero_torque_curve(p0), U_C0))
    rows = []
    for seed in range(n_seeds):
        rec, truth = make_case(seed, p0, e_af, e_ae, kind=kind, scale=scale)
        row = whittle_case(rec, truth, p0, skip=skip)
        row["seed"] = seed
        rows.append(row)
    summ = summarise(rows, REPORT + ["gyro_noise"])
    name = f"whittle_coverage_diag_{kind}_x{scale:g}_skip{skip:g}"
    (OUT / f"{name}.json").write_text(json.dumps(dict(summary=summ, rows=rows), indent=1))
    print(name)
    for n, v in summ.items():
        print(f"  {n:18s} inside 2 s.e. {100 * v['coverage_2se']:5.1f} %  mean {v['mean_error_se']:+.2f} s.e.  "
              f"rms {v['rms_error_se']:.2f} s.e.  mean rel {100 * v['mean_rel_error']:+.2f} %")


def sinusoid(n_seeds=2):
    p0 = wj.default_params()
    cv = wj.zero_torque_curve(p0)
    e_af, e_ae = (float(v) for v in wj.f0(cv, U_C0))
    rows = []
    for seed in range(n_seeds):
        rec, truth = make_case(seed, p0, e_af, e_ae)
        row = sinusoid_case(rec, truth, p0)
        row["seed"] = seed
        rows.append(row)
        print(json.dumps({"seed": seed, "sinusoid": {n: round(row[n]["z"], 3) for n in ("k_p", "b_p", "F0")},
                          "status": row["status"], "wall_s": round(row["wall_s"], 1)}), flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "whittle_coverage_sinusoid.json").write_text(json.dumps(dict(summary=summarise(rows, ["k_p", "b_p", "F0"]),
                                                                        rows=rows), indent=1))
    report()


def report(sfx=""):
    d = json.loads((OUT / f"whittle_coverage{sfx}.json").read_text())
    sp = OUT / "whittle_coverage_sinusoid.json"
    sin = json.loads(sp.read_text()) if sp.exists() and not sfx else dict(summary={}, rows=[])
    d["meta"]["n_sin"] = len(sin["rows"])
    if sin["rows"]:
        d["meta"]["timing"] += f"; sinusoid fit per seed median {np.median([r['wall_s'] for r in sin['rows']]):.0f} s"
    md = markdown(d["summary"], sin["summary"], d["meta"])
    (OUT / f"whittle_coverage{sfx}.md").write_text(md)
    print(md)


if __name__ == "__main__":
    if sys.argv[1:2] == ["sinusoid"]:
        sinusoid(*(int(a) for a in sys.argv[2:3]))
    elif sys.argv[1:2] == ["diagnose"]:
        a = sys.argv[2:]
        diagnose(a[0], int(a[1]) if len(a) > 1 else 20, float(a[2]) if len(a) > 2 else 1.0,
                 float(a[3]) if len(a) > 3 else 2.0)
    elif sys.argv[1:2] == ["report"]:
        report()
    elif sys.argv[1:2] == ["bootstrap"]:  # the parametric bootstrap's own coverage (n_boot = 100 refits per seed)
        main(int(sys.argv[2]) if len(sys.argv) > 2 else 20, VARIANT, hessian=False, covariance="bootstrap")
    elif sys.argv[1:2] == ["full"]:  # no exact Hessian: its compile alone took 256 s on this CPU
        main(int(sys.argv[2]) if len(sys.argv) > 2 else 20, "full", hessian=False)
    elif sys.argv[1:2] == ["partial"]:  # the seeds a stopped study finished (its _rows.json)
        partial(sys.argv[2] if len(sys.argv) > 2 else "full")
    else:
        main(*(int(a) for a in sys.argv[1:2]))
