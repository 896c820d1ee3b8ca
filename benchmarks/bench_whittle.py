"""Speed of the Whittle likelihood (issue 14 item 4): one likelihood + gradient vs one forward simulation.

Run:  ``python benchmarks/bench_whittle.py [--fit] [--full]``  from the repository root; prints JSON and
writes ``benchmarks/results/bench_whittle_<variant>.json`` (variant "simplified", or "full" with ``--full``).

The recording is the coverage study's seed 0 (``benchmarks/whittle_coverage.py``: 16 s at 100 Hz, full
FES off then on at u_c0 = 0.5, stochastic drive), simulated and fitted with the same variant.  Measured
in the same process, each after its
compilation (median of 3 warm calls): ``simulate`` of the 16 s (dt = 0.2 ms, the recording's inputs and
drive realisation, saved at 100 Hz), and the Whittle negative log-likelihood with its gradient in the 7 free
parameters (``value_and_grad``, two linearised conditions, 4,097-point frequency grid).  The ratio is the
figure (target <= 10).  With ``--fit``: a complete :func:`wristjax.fit_whittle` from the defaults, its
wall time with compilation (first fit of this structure in the process) and without (a second fit of the
same structure), the difference reported as compile time (the evaluate call, compiled inside the first fit
here, is already compiled by the timing above, so ``fit_compile_s`` is the rest: the LM algebra).
``evaluate_s``: one :meth:`WhittleProblem.evaluate` (Ī, ∂log Ī/∂x by forward mode, the autocovariances),
the model work of one LM step and of the errors.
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
from wristjax.data.protocols import recording_inputs  # noqa: E402
from wristjax.inference.whittle_fit import make_whittle_problem  # noqa: E402
from wristjax.tremor.stochastic import drive_signal, drive_subkey  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from whittle_coverage import DURATION, FREE, FS, U_C0, make_case  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"


def warm(fn, n=3):
    jax.block_until_ready(fn())
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main(with_fit=False, variant="simplified"):
    p0 = wj.default_params()
    e_af, e_ae = (float(v) for v in wj.f0(wj.zero_torque_curve(p0), U_C0))
    rec, truth = make_case(0, p0, e_af, e_ae, variant)
    # the same forward simulation synthetic_recording ran (true parameters, its drive realisation)
    p_true = p0.replace(k_p=truth["k_p"], b_p=truth["b_p"], F0=p0.muscles.F0 * truth["F0"])
    drive = wj.TremorDrive(truth["drive_f0"], truth["drive_half_width"], truth["drive_rms"])
    inp = recording_inputs(p0.n_muscles, rec.stim, rec.t)
    inp = dataclasses.replace(inp, M_e=drive_signal(drive_subkey(jax.random.PRNGKey(0)), drive,
                                                    duration=DURATION + 1 / FS, base=inp.M_e))
    t0 = time.perf_counter()
    every = int(round(1 / (FS * wj.DEFAULT_DT)))
    sim = lambda: wj.simulate(p_true, inp, duration=DURATION, save_every=every, variant=variant).omega  # noqa: E731
    jax.block_until_ready(sim())
    sim_compile = time.perf_counter() - t0
    t_sim = warm(sim)
    t0 = time.perf_counter()
    prob = make_whittle_problem(rec, p0, free=FREE, variant=variant)  # compiles evaluate (the rms start uses it)
    build = time.perf_counter() - t0
    x0 = np.array([fp.start for fp in prob.spec])
    t0 = time.perf_counter()
    jax.block_until_ready(prob.value_and_grad(x0))
    vg_compile = time.perf_counter() - t0
    t_vg = warm(lambda: prob.value_and_grad(x0))
    t_ev = warm(lambda: prob.evaluate(x0))
    out = dict(device=str(jax.devices()[0]), variant=variant, simulate_s=t_sim, simulate_compile_s=sim_compile,
               evaluate_s=t_ev, problem_build_s=build, ratio_evaluate_to_simulate=t_ev / t_sim,
               nll_and_grad_s=t_vg, nll_and_grad_compile_s=vg_compile, ratio_nll_and_grad_to_simulate=t_vg / t_sim,
               n_bins=int(prob.I.size), n_free=len(prob.spec), n_grid=prob.n_grid)
    if with_fit:
        t0 = time.perf_counter()
        r1 = wj.fit_whittle(rec, p0, free=FREE, variant=variant, progress=False)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        r2 = wj.fit_whittle(rec, p0, free=FREE, variant=variant, progress=False)
        second = time.perf_counter() - t0
        out.update(fit_first_s=first, fit_compiled_s=second, fit_compile_s=first - second, fit_steps=r2.n_steps,
                   fit_status=r2.status, fit_nll=r2.nll, fit_nll_first=r1.nll,
                   fit_estimates=dict(zip(r2.names, map(float, r2.estimates))), truth=truth)
    print(json.dumps(out, indent=1))
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"bench_whittle_{variant}.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main("--fit" in sys.argv[1:], "full" if "--full" in sys.argv[1:] else "simplified")
