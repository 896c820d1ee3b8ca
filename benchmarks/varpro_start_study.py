"""Variable-projection start vs the documented default start of the sinusoid fit (issue 14 item 5, prototype).

Run:  ``python benchmarks/varpro_start_study.py [first_seed] [last_seed_exclusive]``  (default 0 12;
about 90 s per seed on the 2-core CPU).  Prints one JSON line per seed.

Per seed: a 3 s simplified-model recording at 100 Hz (sinusoidal tremor moment 0.1 N·m, frequency
uniform in [4.5, 6.5] Hz, phase uniform in (-π, π]; co-contraction e_af = e_ae = 0.05, then 0.3 from
1.5 s; gyroscope noise 0.02 rad/s, bias 0.01 rad/s) from the default parameters; the fit starts from
F0, b_p and k_p each 10-30 % off (random sign; J known) and frees F0 (scale), b_p, k_p, the
tremor amplitude, frequency and phase and the bias.  LM (50-step limit) from (a) the default drive
start (frequency at the spectral peak, amplitude 0.05 N·m, phase 0) and (b)
:func:`wristjax.inference.varpro.linear_drive_start`.  Reported: loss at the truth, final loss, status, steps.
Not the issue's Fig. 3-type full-model 6 s protocol (too slow for this machine).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import numpy as np  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.data import sinusoid_protocol, synthetic_recording  # noqa: E402
from wristjax.inference import make_problem  # noqa: E402
from wristjax.inference.varpro import linear_drive_start  # noqa: E402

FREE = ["F0", "b_p", "k_p", "tremor_amplitude", "tremor_frequency", "tremor_phase", "bias"]


def one(seed: int) -> dict:
    truth = wj.default_params()
    rng = np.random.default_rng(seed)
    ph, f = float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(4.5, 6.5))
    proto = sinusoid_protocol(duration=3.0, tremor_amplitude=0.1, tremor_frequency=f, tremor_phase=ph,
                              steps=((0.0, 0.05, 0.05), (1.5, 0.3, 0.3)))
    rec = synthetic_recording(truth, proto, jax.random.PRNGKey(seed), variant="simplified", noise_std=0.02,
                              bias=0.01, bias_walk=0.0)
    fac = 1 + rng.choice([-1, 1], 3) * rng.uniform(0.1, 0.3, 3)
    p0 = dataclasses.replace(truth, muscles=dataclasses.replace(truth.muscles, F0=truth.muscles.F0 * fac[0]),
                             joint=dataclasses.replace(truth.joint, b_p=truth.joint.b_p * fac[1],
                                                       k_p=truth.joint.k_p * fac[2]))
    tdrv = dict(tremor_amplitude=0.1, tremor_frequency=f, tremor_phase=ph, bias=0.01, drift=0.0)
    prob = make_problem(rec, truth, free=FREE, drive0=tdrv, variant="simplified")
    loss_truth = float(prob.loss(jax.numpy.asarray(prob.z0)))
    t0 = time.perf_counter()
    d0 = {k: v[0] for k, v in linear_drive_start(rec, p0, variant="simplified")["drive0"].items()}
    t_vp = time.perf_counter() - t0
    row = dict(seed=seed, f=f, phase=ph, factors=fac.tolist(), loss_truth=loss_truth, varpro_start=d0,
               varpro_time_s=t_vp)
    for name, drive0 in (("default", None), ("varpro", d0)):
        t0 = time.perf_counter()
        r = wj.fit(rec, p0, free=FREE, drive0=drive0, method="lm", variant="simplified")
        row[name] = dict(loss=float(r.loss), status=r.status, n_steps=int(r.n_steps),
                         wall_s=time.perf_counter() - t0, at_noise_floor=bool(r.loss <= 1.05 * loss_truth))
    return row


if __name__ == "__main__":
    a, b = (int(v) for v in (sys.argv[1:3] if len(sys.argv) >= 3 else (0, 12)))
    for s in range(a, b):
        print(json.dumps(one(s)), flush=True)
