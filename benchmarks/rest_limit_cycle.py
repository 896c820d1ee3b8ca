"""Does the full model rest at its equilibrium?  Undriven runs from the exact equilibrium, and the drive-scaling test.

Run:  ``python benchmarks/rest_limit_cycle.py`` from the repository root (169 s on the 2-core CPU); writes
``benchmarks/results/rest_limit_cycle.json`` and ``.md``.

Part 1: the full model is started at its static equilibrium (``simulate``'s initial state, no tremor moment)
at several co-activations and run for 8 s; then again from θ* + 1e-6 rad (muscles at steady state there,
``simulate``'s ``theta0``), since an exact floating-point fixed point cannot show an instability.  For each
case: the angular-rate rms in 0–0.5 s and 6–8 s, the
dominant frequency in 6–8 s, the envelope growth rate [1/s] (slope of log of the 0.25 s rms while it is between
1e-10 and 1e-4 rad/s), the largest taut-spindle strain and reflex output, and the rightmost characteristic
root of the linearisation (:func:`wristjax.characteristic_roots`).  A stable equilibrium stays at rest
(rms ≈ 1e-18); an unstable one grows to whatever level the reflex's clip and the spindle's slack mask allow.

Part 2: the FES-off condition of ``benchmarks/whittle_coverage.py`` seed 0 (its true parameters and drive) is
driven by the stochastic tremor moment at rms × ``scale``; a linear response has rate rms / scale independent of
the scale.  This is the condition whose transfer function misses the linear model (``whittle_transfer_check``).

Part 3: in those driven runs, ECRB's reflex (the only taut spindle): the fraction of time it is on
(u_rf > 0), its output's mean and rms, and the mean posture, against what the statistical linearisation
assumes (``statistical_reflex``: the static equilibrium, z*, σ_z and the gain Φ(z*/σ_z)).

Part 4: can any reflex gain explain the measured transfer misfit?  ECRB's gain set to w × its taut one
(w in [0, 1]) in the seed-0 linearisation at rest: |H_w / H| at 3 / 4.5 / 5 / 8 / 12 Hz (H the likelihood's,
weight Φ = 0.72) and the rightmost root, against the simulated |H_e / H| = 1.58 / 0.81 / 0.81 at 3 / 4.5 / 5 Hz.

Part 5: or the operating point?  The linearisation moved to part 3's simulated mean posture by a constant
extra moment (through the gravity term: ``pronation`` set so that m g d cos(pronation) is that moment, bisected
until θ* is the simulated mean; the stiffness it adds, m g d cos(pronation) sin θ*, is about 1e-3 N·m/rad):
|H_shift / H|.

Part 6: the velocity reflex alone (k_rfs = 0, defaults otherwise) at rest, 30 s from θ* + δ for δ = 1e-9,
1e-6 and 1e-4 rad: ω rms in successive 2 s windows (the equilibrium's linearisation is stable there).
"""

from __future__ import annotations

import dataclasses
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
from wristjax import linear as L  # noqa: E402
from wristjax.inference.whittle import EQ_OPTIONS, rate_response  # noqa: E402
from wristjax.tremor.stochastic import drive_psd  # noqa: E402
from wristjax.data import sinusoid_protocol, synthetic_recording  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import whittle_transfer_check as tc  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
T = 8.0


def free_run(p, e_af, e_ae, dtheta=0.0):
    inp = wj.make_inputs(3, e_af=e_af, e_ae=e_ae)
    lin = L.linearise(p, e_af, e_ae)
    theta0 = None if dtheta == 0.0 else float(lin.theta) + dtheta
    tr = wj.simulate(p, inp, duration=T, save_every=5, theta0=theta0)  # 1 kHz samples
    t, w = np.asarray(tr.t), np.asarray(tr.omega)
    late = t >= 6.0
    edges = np.arange(0.0, T, 0.25)
    env = np.array([w[(t >= a) & (t < a + 0.25)].std() for a in edges])
    grow = (env > 1e-10) & (env < 1e-4) & (edges >= 0.25)
    rate = float(np.polyfit(edges[grow], np.log(env[grow]), 1)[0]) if grow.sum() >= 3 else float("nan")
    f = np.fft.rfftfreq(late.sum(), 1e-3)
    P = np.abs(np.fft.rfft(w[late] - w[late].mean())) ** 2
    eps = np.asarray(tr.eps_if)[late]
    r = L.characteristic_roots(lin, n_roots=8)
    roots = np.asarray(r["roots"])[np.asarray(r["converged"])]
    s = roots[np.argmax(np.real(roots))] if roots.size else complex("nan")
    return dict(rms_early=float(w[t < 0.5].std()), rms_late=float(w[late].std()),
                theta_rms_late=float(np.asarray(tr.theta)[late].std()),
                peak_hz=float(f[1:][np.argmax(P[1:])]) if w[late].std() > 1e-12 else float("nan"),
                growth_per_s=rate, eps_if_max=[float(v) for v in eps.max(0)],
                u_rf_max=[float(v) for v in np.asarray(tr.u_rf)[late].max(0)],
                root=[float(np.real(s)), float(np.imag(s) / (2 * np.pi))])


def main():
    t0 = time.time()
    p0, p_true, drive = tc.truth(1.0)
    c0 = wj.statics.zero_torque_curve(p0, 201)
    cases = [("rest (e = 0), defaults", p0, 0.0, 0.0),
             ("rest, coverage seed-0 truth", p_true, 0.0, 0.0),
             ("rest, defaults, reflex off (k_rfs = k_rfd = 0)", p0.replace(k_rfs=0.0, k_rfd=0.0), 0.0, 0.0),
             ("rest, defaults, velocity reflex off (k_rfd = 0)", p0.replace(k_rfd=0.0), 0.0, 0.0),
             ("rest, defaults, position reflex off (k_rfs = 0)", p0.replace(k_rfs=0.0), 0.0, 0.0)]
    for u in (0.0, 0.05, 0.1, 0.2):
        ef, ee = (float(v) for v in wj.statics.f0(c0, u))
        cases.append((f"C0 u_c0 = {u}, defaults (e_af {ef:.3f}, e_ae {ee:.3f})", p0, ef, ee))
    cases.append(("e_af = 0, e_ae = 0.1, defaults", p0, 0.0, 0.1))
    rows = []
    lines = ["# Does the full model rest at its equilibrium? (`benchmarks/rest_limit_cycle.py`)", "",
             "Undriven, from the static equilibrium (or θ* + 1e-6 rad where marked), 8 s.  ω rms in rad/s; "
             "growth = envelope rate while 1e-10 < rms < 1e-4; root = rightmost characteristic root of the "
             "linearisation (real part 1/s, Hz).", "",
             "| case | ω rms 0–0.5 s | ω rms 6–8 s | θ rms 6–8 s [rad] | peak [Hz] | growth [1/s] | root | "
             "max ε_if (FCR, ECRL, ECRB) | max u_rf |", "|---|---|---|---|---|---|---|---|---|"]
    cases += [(label + ", θ0 = θ* + 1e-6 rad", p, ef, ee, 1e-6) for label, p, ef, ee in cases]
    for label, p, ef, ee, *d in cases:
        r = free_run(p, ef, ee, *d)
        rows.append(dict(case=label, e_af=ef, e_ae=ee, **r))
        lines.append(f"| {label} | {r['rms_early']:.1e} | {r['rms_late']:.2e} | {r['theta_rms_late']:.1e} | "
                     f"{r['peak_hz']:.2f} | {r['growth_per_s']:+.1f} | {r['root'][0]:+.1f} at {r['root'][1]:.1f} | "
                     + ", ".join(f"{v:.1e}" for v in r["eps_if_max"]) + " | "
                     + ", ".join(f"{v:.3f}" for v in r["u_rf_max"]) + " |")
        print(lines[-1], flush=True)
    lines += ["", "## Drive scaling at rest (coverage seed-0 truth, FES off; 32 s, first 4 s dropped, 2 realisations)",
              "", "| drive rms scale | ω rms [rad/s] | ω rms / scale | peak [Hz] |", "|---|---|---|---|"]
    prot = sinusoid_protocol(duration=32.0, tremor_amplitude=0.0, steps=((0.0, 0.0, 0.0),), sampling_rate=100.0)
    scaling = []
    for scale in (1.0, 0.25, 0.05, 0.01, 1e-3, 1e-6):
        _, p, drv = tc.truth(scale)
        rms, pk = [], []
        for s in range(2):
            rec = synthetic_recording(p, prot, jax.random.PRNGKey(100 + s), noise_std=0.0, bias=0.0, bias_walk=0.0,
                                      tremor_drive=drv, variant="full")
            w = np.asarray(rec.angular_rate)[400:]
            f = np.fft.rfftfreq(w.size, 0.01)
            P = np.abs(np.fft.rfft(w - w.mean())) ** 2
            rms.append(float(w.std()))
            pk.append(float(f[1:][np.argmax(P[1:])]))
        scaling.append(dict(scale=scale, rms=rms, peak_hz=pk))
        lines.append(f"| {scale:g} | {np.mean(rms):.3e} | {np.mean(rms) / scale:.3g} | "
                     + " / ".join(f"{v:.2f}" for v in pk) + " |")
        print(lines[-1], flush=True)
    lines += ["", "## ECRB's reflex under the drive (seed 0, FES off, 32 s from the equilibrium, first 4 s "
              "dropped)", "",
              "| scale | sim: time on | sim: mean / rms u_rf | sim: mean θ [rad] | equilibrium θ* | "
              "Booton z* / σ_z / Φ(z*/σ_z) |", "|---|---|---|---|---|---|"]
    reflex = []
    fr = np.arange(1, 2049) * (50.0 / 2048)
    for scale in (1.0, 0.25, 0.05):
        _, p, drv = tc.truth(scale)
        m_e = wj.drive_signal(jax.random.PRNGKey(100), drv, duration=32.01)
        tr = wj.simulate(p, wj.make_inputs(3, M_e=m_e), duration=32.0, save_every=5)
        k = np.asarray(tr.t) > 4.0
        u = np.asarray(tr.u_rf)[k][:, 2]
        lin = L.linearise(p, 0.0, 0.0, eq_options=EQ_OPTIONS)
        _, info = L.statistical_reflex(lin, fr, drive_psd(drv, fr))
        row = dict(scale=scale, time_on=float(np.mean(u > 1e-12)), u_rf_mean=float(u.mean()), u_rf_rms=float(u.std()),
                   theta_mean=float(np.asarray(tr.theta)[k].mean()), theta_eq=float(lin.theta),
                   z_star=float(np.asarray(lin.z_rf)[2]), sigma_z=float(np.asarray(info["sigma_z"])[2]),
                   weight=float(np.asarray(info["weight"])[2]))
        reflex.append(row)
        lines.append(f"| {scale:g} | {row['time_on']:.3f} | {row['u_rf_mean']:.4f} / {row['u_rf_rms']:.4f} | "
                     f"{row['theta_mean']:+.4f} | {row['theta_eq']:+.4f} | {row['z_star']:.4f} / "
                     f"{row['sigma_z']:.4f} / "
                     f"{row['weight']:.3f} |")
        print(lines[-1], flush=True)
    lines += ["", "## ECRB's reflex gain scanned in the linearisation at rest (seed 0; simulated |H_e/H|: "
              "1.58 / 0.81 / 0.81 at 3 / 4.5 / 5 Hz)", "",
              "| gain w | abs(H_w / H) at 3 / 4.5 / 5 / 8 / 12 Hz | phase at 3 Hz [deg] | "
              "rightmost root [1/s] |", "|---|---|---|---|"]
    _, p, drv = tc.truth(1.0)
    fq = np.array([3.0, 4.5, 5.0, 8.0, 12.0])
    lin = L.linearise(p, 0.0, 0.0, eq_options=EQ_OPTIONS)
    H0 = np.asarray(rate_response(p, drv, 0.0, 0.0, fq)[0])
    scan = []
    for w in (0.0, 0.2, 0.35, 0.5, 0.6, 0.72, 0.85, 1.0):
        G = np.zeros_like(np.asarray(lin.G_lin))
        G[2] = w * np.asarray(lin.G_lin)[2]
        lw = dataclasses.replace(lin, G=G)
        H = np.asarray(L.frequency_response(lw, fq)["omega"])
        a = float(L.characteristic_roots(lw, n_roots=8)["abscissa"])
        scan.append(dict(w=w, ratio=np.abs(H / H0).tolist(), phase_3hz_deg=float(np.degrees(np.angle(H[0] / H0[0]))),
                         abscissa=a))
        lines.append(f"| {w:.2f} | " + " / ".join(f"{v:.2f}" for v in np.abs(H / H0)) +
                     f" | {np.degrees(np.angle(H[0] / H0[0])):+.0f} | {a:+.1f} |")
        print(lines[-1], flush=True)
    lines += ["", "## The linearisation about the simulated mean posture (part 5)", "",
              "| scale | extra moment [N·m] | θ* [rad] | ECRB weight | abs(H_shift / H) at 3 / 4.5 / 5 / 8 Hz | "
              "phase at 3 Hz [deg] |", "|---|---|---|---|---|---|"]
    shift = []
    for row in reflex[:2]:
        _, p, drv = tc.truth(row["scale"])
        H0 = np.asarray(rate_response(p, drv, 0.0, 0.0, fq[:4])[0])
        mgd = float(p.joint.m_h * p.joint.g * p.joint.d_h)

        def moved(c, p=p, mgd=mgd):
            pp = p.replace(pronation=float(np.arccos(np.clip(c / mgd, -1.0, 1.0))))
            return float(L.linearise(pp, 0.0, 0.0, eq_options=EQ_OPTIONS).theta), pp

        lo, hi = -0.2 * mgd, 0.2 * mgd
        t_lo = moved(lo)[0]
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if (moved(mid)[0] - row["theta_mean"]) * (t_lo - row["theta_mean"]) > 0:
                lo, t_lo = mid, moved(mid)[0]
            else:
                hi = mid
        c = 0.5 * (lo + hi)
        th, pp = moved(c)
        H, _, wt = rate_response(pp, drv, 0.0, 0.0, fq[:4])
        ratio = np.abs(np.asarray(H) / H0)
        ph = float(np.degrees(np.angle(np.asarray(H)[0] / H0[0])))
        shift.append(dict(scale=row["scale"], moment=c, theta=th, weight=float(np.asarray(wt)[2]), ratio=ratio.tolist(),
                          phase_3hz_deg=ph))
        lines.append(f"| {row['scale']:g} | {c:+.4f} | {th:+.4f} | {float(np.asarray(wt)[2]):.3f} | "
                     + " / ".join(f"{v:.2f}" for v in ratio) + f" | {ph:+.0f} |")
        print(lines[-1], flush=True)
    lines += ["", "## The velocity reflex alone at rest (k_rfs = 0; part 6)", "",
              "| δ [rad] | ω rms in successive 2 s windows, 0–30 s [rad/s] | max ECRB u_rf after 20 s |",
              "|---|---|---|"]
    vel = []
    pv = p0.replace(k_rfs=0.0)
    th_v = float(L.linearise(pv, 0.0, 0.0).theta)
    for d in (1e-9, 1e-6, 1e-4):
        tr = wj.simulate(pv, wj.make_inputs(3), duration=30.0, save_every=10, theta0=th_v + d)
        t, w = np.asarray(tr.t), np.asarray(tr.omega)
        env = [float(w[(t >= a) & (t < a + 2)].std()) for a in range(0, 30, 2)]
        umax = float(np.asarray(tr.u_rf)[t > 20][:, 2].max())
        vel.append(dict(delta=d, rms_2s=env, u_rf_max_late=umax))
        lines.append(f"| {d:g} | " + " ".join(f"{v:.1e}" for v in env) + f" | {umax:.4f} |")
        print(lines[-1], flush=True)
    lines += ["", f"Wall time {time.time() - t0:.0f} s."]
    OUT.mkdir(parents=True, exist_ok=True)
    out = dict(free=rows, scaling=scaling, reflex=reflex, gain_scan=scan, mean_posture=shift, velocity_reflex=vel)
    (OUT / "rest_limit_cycle.json").write_text(json.dumps(out, indent=1))
    (OUT / "rest_limit_cycle.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
