"""Is the Whittle likelihood's linear response the simulated one?  Transfer function M_e -> ω under a stochastic drive.

Run:  ``python benchmarks/whittle_transfer_check.py [variants] [scales] [n_rep]``  (defaults ``simplified,full``,
``1,0.25`` and 20 / 8 realisations for simplified / full) from the repository root; writes
``benchmarks/results/whittle_transfer_check.json`` and ``.md`` (``... report`` rewrites the ``.md``).

The Whittle fit (``wristjax.fit_whittle``) models the rate as the drive filtered by the linear response at
each condition's equilibrium (:func:`wristjax.inference.whittle.rate_response`).  Here the nonlinear model is
simulated under the same kind of drive (the true parameters and drive of coverage seed 0 of
``benchmarks/whittle_coverage.py``; 64 s per realisation, the first 4 s dropped; no sensor noise) at the two
conditions of that study (FES off; FES on at u_c0 = 0.5 of the default C0), and the empirical transfer
function H_e = S_xy / S_yy (Welch, 4 s Hann frames, 50 % overlap, x = ω, y = the drive M_e sampled at 100 Hz)
and the coherence |S_xy|² / (S_xx S_yy) are compared with the model's H_ω: |H_e| / |H_ω|, the phase
difference, and the coherence (1 for a linear system without noise, apart from leakage at frequencies where
the drive has almost no power: compare the two amplitudes, a nonlinearity's share scales with them).

``scale`` multiplies the drive's rms: a kink (piecewise linear) response is independent of it, a smooth
nonlinearity's error shrinks with it.  For the full model both linear responses are listed: ``linearise``
(kink-averaged reflex gain) and ``rate_response`` (the reflex threshold by statistical linearisation).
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
from wristjax.inference.whittle import EQ_OPTIONS, rate_response  # noqa: E402
from wristjax.linear import frequency_response, linearise  # noqa: E402
from wristjax.tremor.stochastic import drive_subkey, sample_drive  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import whittle_coverage as wc  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
FS, T, SKIP, NSEG = 100.0, 64.0, 4.0, 400
FREQS = (1.0, 2.0, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0, 7.0, 8.0, 10.0, 12.0)


def truth(scale):
    p0 = wj.default_params()
    rng = np.random.default_rng(0)
    fk, fb, fF, f1, f2, f3 = wc.factors(rng, 6)
    p = p0.replace(k_p=p0.joint.k_p * fk, b_p=p0.joint.b_p * fb, F0=p0.muscles.F0 * fF)
    drive = wj.TremorDrive(wc.NOMINAL_DRIVE["f0"] * f1, wc.NOMINAL_DRIVE["half_width"] * f2,
                           wc.NOMINAL_DRIVE["rms"] * f3 * scale)
    return p0, p, drive


def empirical(p, drive, a, b, variant, n_rep):
    prot = sinusoid_protocol(duration=T, tremor_amplitude=0.0, steps=((0.0, a, b),), sampling_rate=FS)
    w = np.hanning(NSEG + 2)[1:-1]
    Sxy = Syy = Sxx = 0.0
    for s in range(n_rep):
        key = jax.random.PRNGKey(100 + s)
        rec = synthetic_recording(p, prot, key, noise_std=0.0, bias=0.0, bias_walk=0.0, tremor_drive=drive,
                                  variant=variant)
        n = int(np.ceil((T + 1 / FS) / 1e-3 - 1e-9)) + 1  # drive_signal's 1 ms samples
        me = np.asarray(sample_drive(drive_subkey(key), drive, n, 1e-3))[::10][: rec.t.size]
        x, y = np.asarray(rec.angular_rate)[int(SKIP * FS):], me[int(SKIP * FS):]
        for i in range(0, x.size - NSEG + 1, NSEG // 2):
            X = np.fft.rfft(w * (x[i:i + NSEG] - x[i:i + NSEG].mean()))
            Y = np.fft.rfft(w * (y[i:i + NSEG] - y[i:i + NSEG].mean()))
            Sxy, Syy, Sxx = Sxy + X * np.conj(Y), Syy + np.abs(Y) ** 2, Sxx + np.abs(X) ** 2
    f = np.fft.rfftfreq(NSEG, 1 / FS)
    k = [int(round(fi * NSEG / FS)) for fi in FREQS]
    return f[k], (Sxy / Syy)[k], (np.abs(Sxy) ** 2 / (Sxx * Syy))[k]


def main(variants=("simplified", "full"), scales=(1.0, 0.25), n_rep=None):
    rows = []
    for variant in variants:
        for scale in scales:
            p0, p, drive = truth(scale)
            e_af, e_ae = (float(v) for v in wj.f0(wj.zero_torque_curve(p0), wc.U_C0))
            for a, b in ((0.0, 0.0), (e_af, e_ae)):
                t0 = time.time()
                f, He, coh = empirical(p, drive, a, b, variant, n_rep or (20 if variant == "simplified" else 8))
                models = {"rate_response": np.asarray(rate_response(p, drive, a, b, f, variant=variant)[0])}
                if variant == "full":
                    lin = linearise(p, a, b, variant=variant, eq_options=EQ_OPTIONS)
                    models["linearise"] = np.asarray(frequency_response(lin, f)["omega"])
                row = dict(variant=variant, scale=scale, e_af=a, e_ae=b, f=f.tolist(), coherence=coh.tolist(),
                           wall_s=time.time() - t0,
                           ratio={k: (np.abs(He) / np.abs(H)).tolist() for k, H in models.items()},
                           dphase_deg={k: np.degrees(np.angle(He / H)).tolist() for k, H in models.items()})
                rows.append(row)
                print(json.dumps(dict(variant=variant, scale=scale, e_af=round(a, 4), wall_s=round(row["wall_s"]),
                                      ratio={k: np.round(v, 3).tolist() for k, v in row["ratio"].items()},
                                      coherence=np.round(coh, 3).tolist())), flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "whittle_transfer_check.json").write_text(json.dumps(dict(freqs_hz=list(FREQS), rows=rows), indent=1))
    write_md(rows)


def write_md(rows):
    lines = ["# The Whittle likelihood's linear response against simulations under a stochastic drive",
             "", "Produced by `python benchmarks/whittle_transfer_check.py` (protocol in its docstring): coverage "
             "seed 0's true parameters and drive (f0 3.89 Hz, half-width 0.23 Hz, rms 0.0158 N·m × scale); "
             "per frequency the magnitude ratio abs(H_e / H_model), the phase difference arg(H_e / H_model) [deg] and "
             "the coherence.", ""]
    for r in rows:
        cond = "FES off" if r["e_af"] == 0 and r["e_ae"] == 0 else f"FES on (e_af {r['e_af']:.3f}, e_ae {r['e_ae']:.3f})"
        lines += [f"## {r['variant']}, drive rms × {r['scale']:g}, {cond}", "",
                  "| f [Hz] | " + " | ".join(f"{k}: ratio, Δφ" for k in r["ratio"]) + " | coherence |",
                  "|---|" + "---|" * (len(r["ratio"]) + 1)]
        for i, fi in enumerate(r["f"]):
            cells = [f"{r['ratio'][k][i]:.3f}, {r['dphase_deg'][k][i]:+.1f}°" for k in r["ratio"]]
            lines.append(f"| {fi:g} | " + " | ".join(cells) + f" | {r['coherence'][i]:.3f} |")
        lines.append("")
    (OUT / "whittle_transfer_check.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    a = sys.argv[1:]
    if a[:1] == ["report"]:  # rewrite the .md from the .json
        write_md(json.loads((OUT / "whittle_transfer_check.json").read_text())["rows"])
        sys.exit(0)
    main(tuple(a[0].split(",")) if a else ("simplified", "full"),
         tuple(float(v) for v in a[1].split(",")) if len(a) > 1 else (1.0, 0.25),
         int(a[2]) if len(a) > 2 else None)
