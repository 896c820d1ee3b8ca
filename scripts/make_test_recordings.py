#!/usr/bin/env python
"""Generate the small synthetic recordings shipped under tests/data/ (and their truth).

Run from the repository root:  .venv/bin/python scripts/make_test_recordings.py
It writes (deterministically, from fixed PRNG keys):

* ``true_params.toml``: the parameters that generated every recording (the library
  defaults with J = 0.0035 kg m², b_p = 0.03 N m s/rad);
* ``sinusoid_simplified.csv``: 1.5 s at 100 Hz, simplified model, sinusoidal tremor
  moment 0.1 N m at 5.3 Hz, FES co-contraction step (0.05, 0.05) -> (0.3, 0.3) at 0.75 s;
  rate in rad/s (used by the default recovery test);
* ``sinusoid_full.npz``: 2 s at 100 Hz, full model, same kind of protocol (step at
  1.0 s), rate in deg/s, wrist angle recorded (NPZ form of the format);
* ``fig3_full.csv``: 4 s at 100 Hz, full model, the paper's Fig. 3 protocol
  (extensor FES bursts at 5 Hz, co-contraction from 2 s), rate in deg/s, angle in deg;
* ``truth.json``: for each recording the variant, protocol, true drive values
  (tremor amplitude/frequency/phase, initial sensor bias) and noise settings.

Gyroscope: white noise 0.02 rad/s, initial bias 0.01 rad/s, bias random walk
0.002 rad/s/√s; angle noise 0.002 rad (0.11°).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import wristjax as wj  # noqa: E402
from wristjax.data import fig3_protocol, sinusoid_protocol, synthetic_recording  # noqa: E402

OUT = ROOT / "tests" / "data"
NOISE = dict(noise_std=0.02, bias=0.01, bias_walk=0.002)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    truth_params = wj.default_params().replace(J=0.0035, b_p=0.03)
    wj.save_params(truth_params, OUT / "true_params.toml")
    items = [
        ("sinusoid_simplified.csv", "simplified", 1,
         dict(kind="sinusoid", duration=1.5, tremor_amplitude=0.1, tremor_frequency=5.3, tremor_phase=0.0,
              steps=[[0.0, 0.05, 0.05], [0.75, 0.3, 0.3]]), None, None),
        ("sinusoid_full.npz", "full", 2,
         dict(kind="sinusoid", duration=2.0, tremor_amplitude=0.1, tremor_frequency=5.3, tremor_phase=0.0,
              steps=[[0.0, 0.05, 0.05], [1.0, 0.3, 0.3]]), 0.002, {"angular_rate": "deg/s"}),
        ("fig3_full.csv", "full", 3,
         dict(kind="fig3", duration=4.0, t_cocontraction=2.0, burst_frequency=5.0, burst_amplitude=0.017,
              cocontraction_amplitude=[0.020, 0.019]), 0.002, {"angular_rate": "deg/s", "angle": "deg"}),
    ]
    truth = {"params": "true_params.toml", "recordings": {}}
    for fname, variant, seed, proto_kw, angle_noise, units in items:
        kw = {k: v for k, v in proto_kw.items() if k != "kind"}
        if proto_kw["kind"] == "sinusoid":
            proto = sinusoid_protocol(**{**kw, "steps": [tuple(s) for s in kw["steps"]]})
        else:
            proto = fig3_protocol(**{**kw, "cocontraction_amplitude": tuple(kw["cocontraction_amplitude"])})
        synthetic_recording(truth_params, proto, jax.random.PRNGKey(seed), variant=variant,
                            angle_noise_std=angle_noise, subject="synthetic", path=OUT / fname, units=units, **NOISE)
        truth["recordings"][fname] = dict(variant=variant, seed=seed, protocol=proto_kw,
                                          drive=dict(proto.drive, bias=NOISE["bias"]),
                                          noise=dict(NOISE, angle_noise_std=angle_noise), units=units)
        print(f"wrote {OUT / fname}")
    (OUT / "truth.json").write_text(json.dumps(truth, indent=2) + "\n")
    print(f"wrote {OUT / 'truth.json'}")


if __name__ == "__main__":
    main()
