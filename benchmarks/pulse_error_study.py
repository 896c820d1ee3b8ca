"""Why the RK4 error with FES pulse trains jumps between dt = 0.1 and 0.2 ms (accuracy_cost.md).

Run: ``python -m benchmarks.pulse_error_study`` (about 2 min on the 2-core CPU); writes
``benchmarks/results/pulse_error.{json,md}``.

The accuracy–cost study's ``pulses`` case (the Fig. 3 protocol: 250 µs pulses at 40 Hz through the
recruitment model, 1.5 s, co-contraction from 0.75 s) gave max θ errors 1.1e-5 / 2.2e-5 / 3.0e-4 rad
at dt = 0.05 / 0.1 / 0.2 ms: first order up to 0.1 ms, then 14x.  The temporal recruitment e_at is
integrated exactly over each step and enters the muscle as its step average, held over the step
(:mod:`wristjax.physics.fes`).  This study changes one thing at a time, same protocol otherwise, and
reports max |θ - θ_ref| on a common 4 ms grid against the same case at dt = 0.025 ms:

* the pulses' place in the step: ``p = 200 µs`` (a pulse fills one 0.2 ms step exactly) and ``41 Hz``
  (the period is not a whole number of steps, so the pulse drifts through its step);
* the reflex: ``no reflex`` (k_rfs = k_rfd = 0) and the ``simplified`` variant (rigid tendon, no
  spindle);
* the two fast time scales of the excitation path: ``T_ea_rise = 5 ms`` (e_at's rise during a pulse,
  default 0.5 ms) and ``T_act = T_deact = 20 ms`` (one activation time constant, so the activation
  ODE is linear in the excitation: defaults 10 / 40 ms, switched at e_m = a).

Measured (2-core CPU, this file's table): the jump stays with the pulses' placement, without the
reflex and in the simplified variant, and it disappears with either of the last two changes
(5.6e-5 / 5.4e-5 rad at 0.2 ms, about 3x the 0.1 ms error).  So it comes from the activation's
switch between T_act and T_deact at e_m = a: within the pulse's step e_at rises in 0.5 ms from below
to above a, and the switch is decided on the step's average excitation, so for part of every pulse's
step the wrong time constant applies; that error repeats at every pulse and grows fast once dt is
comparable to the pulse width and T_ea_rise (0.25 and 0.5 ms).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import numpy as np  # noqa: E402

import wristjax as wj  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
DEFAULT = (2.5e-4, 40.0, {}, "full")
DT_REF = 2.5e-5
DTS = [5e-5, 1e-4, 2e-4, 4e-4]
GRID = 4e-3
CASES = {"default (p = 250 µs, 40 Hz)": DEFAULT,
         "p = 200 µs": (2.0e-4, 40.0, {}, "full"),
         "41 Hz": (2.5e-4, 41.0, {}, "full"),
         "no reflex": (2.5e-4, 40.0, {"k_rfs": 0.0, "k_rfd": 0.0}, "full"),
         "simplified": (2.5e-4, 40.0, {}, "simplified"),
         "T_ea_rise = 5 ms": (2.5e-4, 40.0, {"T_ea_rise": 5e-3}, "full"),
         "T_act = T_deact = 20 ms": (2.5e-4, 40.0, {"T_act": 0.02, "T_deact": 0.02}, "full")}


def _with_muscles(p, changes):
    import dataclasses  # noqa: PLC0415

    import jax.numpy as jnp  # noqa: PLC0415

    if not changes:
        return p
    m = dataclasses.replace(p.muscles, **{k: jnp.full_like(jnp.asarray(getattr(p.muscles, k)), v)
                                          for k, v in changes.items()})
    return dataclasses.replace(p, muscles=m)


def _inputs(width, freq):
    pr = wj.data.fig3_protocol(duration=1.5, t_cocontraction=0.75)
    stim = dict(pr.stim)
    for ch in ("flexor", "extensor"):
        stim[f"pulse_width_{ch}"] = np.full_like(stim[f"pulse_width_{ch}"], width)
        stim[f"frequency_{ch}"] = np.full_like(stim[f"frequency_{ch}"], freq)
    return wj.data.recording_inputs(3, stim, pr.t)


def main() -> None:
    p0 = wj.default_params()
    def run(p, inp, dt, variant):
        return np.asarray(jax.jit(lambda i: wj.simulate(p, i, duration=1.5, dt=dt, variant=variant,
                                                        save_every=int(round(GRID / dt))).theta)(inp))

    out = {}
    for name, (width, freq, changes, variant) in CASES.items():
        inp = _inputs(width, freq)
        p = _with_muscles(p0, changes)
        ref = run(p, inp, DT_REF, variant)
        errs = {}
        for dt in DTS:
            th = run(p, inp, dt, variant)
            errs[dt] = float(np.max(np.abs(th - ref)))
            print(name, f"dt {dt * 1e3:g} ms: max θ error {errs[dt]:.3e} rad", flush=True)
        out[name] = dict(width=width, frequency=freq, changes=changes, variant=variant, theta_ptp=float(np.ptp(ref)),
                         errors={f"{dt:g}": e for dt, e in errs.items()})
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "pulse_error.json").write_text(json.dumps(out, indent=1))
    lines = ["# RK4 error with FES pulse trains: what the jump between 0.1 and 0.2 ms comes from", "",
             "Produced by `python -m benchmarks.pulse_error_study` (protocol in its docstring). "
             f"Max θ error [rad] against dt = {DT_REF * 1e3:g} ms, same inputs.", "",
             "| case | " + " | ".join(f"dt = {dt * 1e3:g} ms" for dt in DTS) + " |",
             "|---|" + "---|" * len(DTS)]
    for name, r in out.items():
        lines.append(f"| {name} | " + " | ".join(f"{r['errors'][f'{dt:g}']:.2e}" for dt in DTS) + " |")
    (RESULTS / "pulse_error.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
