"""Characteristic roots of the linearised delay system vs simulated free responses (issue 13).

At a few co-activations the full model is released from θ* + δ (muscles at steady state at the
perturbed angle, :func:`wristjax.simulate` with ``theta0``) and the growth or decay rate of the
angular-rate oscillation (least-squares slope of log |ω| at its successive peaks, over a window
where the motion is still small) and its frequency (:func:`wristjax.dominant_frequency`) are
compared with the least-damped oscillatory root of :func:`wristjax.characteristic_roots`.  Each run lasts
8 s, and the rms of ω over its last 2 s is reported beside the early rate: an unstable equilibrium whose
growth saturates (the reflex clip) ends on a limit cycle that the early window may not show (session 8:
the (0, 0.1) case decays over 0.02–0.25 s from θ* + 1e-9 rad, then grows into a 17 Hz cycle;
``benchmarks/rest_limit_cycle.py``).

    python -m benchmarks.impedance_stability

Writes ``benchmarks/results/impedance_stability.json`` and ``.md``.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax import linear as L  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
# (label, parameter overrides, e_af, e_ae, window [s], perturbation [rad])
CASES = (
    ("defaults, e_af=0, e_ae=0.1 (stretched flexor, taut spindle)", {}, 0.0, 0.1, (0.02, 0.25), 1e-9),
    ("u_gamma=0.1, e_af=0.3, e_ae=0.2 (taut spindles)", {"u_gamma": 0.1}, 0.3, 0.2, (0.02, 0.25), 2e-4),
    ("u_gamma=0.1, e_af=0.3, e_ae=0.2, tiny perturbation", {"u_gamma": 0.1}, 0.3, 0.2, (0.02, 0.25), 1e-9),
    ("u_gamma=0.1, k_rfs=3, k_rfd=0.15 (dossier gains)", {"u_gamma": 0.1, "k_rfs": 3.0, "k_rfd": 0.15}, 0.3, 0.2,
     (0.1, 0.6), 1e-9),
)


def envelope_rate(t, x, window):
    """Slope [1/s] of log |x| at its local maxima of |x| inside ``window`` (an exponential envelope's rate)."""
    a = np.abs(x)
    pk = np.flatnonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:])) + 1
    pk = pk[(t[pk] >= window[0]) & (t[pk] <= window[1])]
    if len(pk) < 3:
        return float("nan")
    return float(np.polyfit(t[pk], np.log(a[pk]), 1)[0])


def main():
    rows, lines = [], ["# Characteristic roots vs simulated free responses (full model)", "",
                       "| case | root [1/s] | root f [Hz] | sim rate [1/s] | sim f [Hz] | ω rms 6–8 s [rad/s] |",
                       "|---|---|---|---|---|---|"]
    for label, ov, ef, ee, win, dth in CASES:
        p = wj.default_params()
        if ov:
            p = p.replace(**{k: jnp.full((3,), v) for k, v in ov.items()})
        lin = L.linearise(p, ef, ee)
        r = L.characteristic_roots(lin, n_roots=8)
        roots = np.asarray(r["roots"])[np.asarray(r["converged"])]
        osc = roots[np.imag(roots) > 2 * np.pi * 1.0]
        s = osc[np.argmax(np.real(osc))]
        th = float(lin.theta)
        inp = wj.make_inputs(3, e_af=ef, e_ae=ee)
        tr = wj.simulate(p, inp, duration=8.0, theta0=th + dth)
        t, om = np.asarray(tr.t), np.asarray(tr.omega)
        late = float(om[t >= 6.0].std())
        rate = envelope_rate(t, om, win)
        fd = float(wj.dominant_frequency(tr.omega, tr.t, t_start=win[0]))
        rows.append(dict(case=label, root=[float(np.real(s)), float(np.imag(s))], sim_rate=rate, sim_frequency=fd,
                         theta=th, status=int(lin.status), rms_late=late))
        lines.append(f"| {label} | {np.real(s):+.2f} {np.imag(s):+.1f}j | {np.imag(s) / (2 * np.pi):.2f} | "
                     f"{rate:+.2f} | {fd:.2f} | {late:.2e} |")
        print(lines[-1], flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "impedance_stability.json").write_text(json.dumps(rows, indent=1))
    (OUT / "impedance_stability.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
