"""Variable-projection start of the sinusoidal drive (issue 14 item 5, prototype)."""

from __future__ import annotations

import dataclasses

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.data import sinusoid_protocol, synthetic_recording  # noqa: E402
from wristjax.inference.varpro import linear_drive_start  # noqa: E402

TRUE = dict(tremor_amplitude=0.1, tremor_frequency=5.3, tremor_phase=0.7)
NOISE = 0.02


@pytest.fixture(scope="module")
def rec():
    proto = sinusoid_protocol(duration=1.0, steps=((0.0, 0.1, 0.1), (0.5, 0.3, 0.3)), **TRUE)
    return synthetic_recording(wj.default_params(), proto, jax.random.PRNGKey(0), variant="simplified",
                               noise_std=NOISE, bias=0.01, bias_walk=0.0)


def test_start_recovers_the_drive_at_the_true_parameters(rec):
    out = linear_drive_start(rec, wj.default_params(), variant="simplified")
    d = {k: v[0] for k, v in out["drive0"].items()}
    assert d["tremor_frequency"] == pytest.approx(TRUE["tremor_frequency"], abs=0.02)
    assert d["tremor_amplitude"] == pytest.approx(TRUE["tremor_amplitude"], rel=0.03)
    assert d["tremor_phase"] == pytest.approx(TRUE["tremor_phase"], abs=0.05)
    # the grid's best projected residual reaches the sensor-noise floor (about NOISE²)
    assert min(out["projected_ms"][0]) < 2.0 * NOISE**2
    with pytest.raises(ValueError, match="n_grid must be an odd int"):
        linear_drive_start(rec, wj.default_params(), n_grid=4)


def test_start_from_wrong_muscle_parameters_still_finds_the_frequency(rec):
    p = wj.default_params()
    off = dataclasses.replace(p, muscles=dataclasses.replace(p.muscles, F0=p.muscles.F0 * 0.8),
                              joint=dataclasses.replace(p.joint, b_p=p.joint.b_p * 1.3))
    out = linear_drive_start(rec, off, variant="simplified")
    d = {k: v[0] for k, v in out["drive0"].items()}
    assert d["tremor_frequency"] == pytest.approx(TRUE["tremor_frequency"], abs=0.05)
    # amplitude and phase absorb the parameter error, but stay of the right size and sign
    assert 0.5 * TRUE["tremor_amplitude"] < d["tremor_amplitude"] < 2.0 * TRUE["tremor_amplitude"]
    assert abs(np.angle(np.exp(1j * (d["tremor_phase"] - TRUE["tremor_phase"])))) < 0.5


def test_fit_takes_the_variable_projection_start(rec):
    """fit's default drive start: the free drive parameters start where variable projection puts them
    (near the truth at the true model parameters), except names the user gave; bad option named."""
    from wristjax.inference import make_problem
    from wristjax.inference.fitting import varpro_start

    free = ["tremor_amplitude", "tremor_frequency", "tremor_phase", "bias"]
    prob = make_problem(rec, wj.default_params(), free=free, variant="simplified")
    new = varpro_start(prob, keep={"bias"})
    start = {fp.name: fp.start for fp in new.spec}
    assert start["tremor_frequency"] == pytest.approx(TRUE["tremor_frequency"], abs=0.02)
    assert start["tremor_amplitude"] == pytest.approx(TRUE["tremor_amplitude"], rel=0.03)
    assert start["tremor_phase"] == pytest.approx(TRUE["tremor_phase"], abs=0.05)
    assert start["bias"] == 0.0  # kept: given by the user
    assert new.res_jac is prob.res_jac  # the compiled residuals are shared; only the start changed
    with pytest.raises(ValueError, match="drive_start"):
        wj.fit(rec, wj.default_params(), free=free, drive_start="spectral")
