"""The model beyond its valid range (MODEL.md §5): the joint stays physical and every excursion is flagged."""

import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import wristjax as wj

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.range_stress import stress  # noqa: E402


def test_full_extensor_fes_is_stopped_by_the_passive_moment_and_flagged(p3):
    """Full extensor FES drives the wrist past -1.22 rad: flagged, finite, stopped well short of -2 rad."""
    tr = wj.simulate(p3, wj.make_inputs(3, e_af=0.0, e_ae=1.0), duration=0.5, theta0=0.0, save_every=50)
    ext = np.asarray(tr.theta_extent[-1])
    assert bool(tr.finite) and bool(tr.left_range(p3))
    assert ext[0] < float(p3.joint.theta_min) and ext[0] > -2.0
    assert np.asarray(tr.theta)[-1] > -2.0
    # the running extent covers every saved sample and never shrinks
    th = np.asarray(tr.theta)
    e = np.asarray(tr.theta_extent)
    assert np.all(e[:, 0] <= th + 1e-15) and np.all(e[:, 1] >= th - 1e-15)
    assert np.all(np.diff(e[:, 0]) <= 0) and np.all(np.diff(e[:, 1]) >= 0)
    # the equilibrium solver still reports no equilibrium in range there
    eq = wj.solve_equilibrium(p3, 0.0, 1.0)
    assert int(eq.status) != 0


def test_a_run_inside_the_range_is_not_flagged(p3, theta_eq02):
    from conftest import SIM, canonical_inputs  # noqa: PLC0415

    tr = wj.simulate(p3, canonical_inputs(e_af=0.2, e_ae=0.2, amp=0.1), **SIM, theta0=theta_eq02)
    assert bool(tr.finite) and not bool(tr.left_range(p3))


def test_finite_flag_sees_nan():
    p = wj.default_params()
    tr = wj.simulate(p, wj.make_inputs(3, e_af=0.0, e_ae=1.0), duration=0.5, theta0=0.0, save_every=50)
    bad = tr.__class__(**{**{k: getattr(tr, k) for k in tr.__dataclass_fields__},
                          "theta": tr.theta.at[3].set(jnp.nan)})
    assert not bool(bad.finite)


@pytest.mark.slow  # ~1-2 min: 4,096 runs of 0.5 s in one vmapped call
def test_random_parameter_random_coactivation_stress_stays_physical():
    """4,096 runs over GLOBAL_RANGES with random co-activation: all finite, |θ| < 2 rad, excursions flagged."""
    r = stress(4096)
    assert r["finite"] == r["n"]
    assert r["min_theta"] > -2.0 and r["max_theta"] < 2.0
    ext = r["extent"]
    np.testing.assert_array_equal(r["flags"], (ext[:, 0] < -1.22) | (ext[:, 1] > 1.22))
    assert r["left_range"] > 0  # the stress does reach beyond the range, so the flags are exercised
