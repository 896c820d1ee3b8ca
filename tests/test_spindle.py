"""The spindle's rest state (MODEL.md §8): a slack passive spindle rests with its intrafusal CE at
the optimum, l_if = 1, and stays silent until the fibre is stretched past l_m = 1."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SIM, canonical_inputs

import wristjax as wj
from wristjax import muscle as Mu
from wristjax.model import state_rates
from wristjax.simulate import initial_state

rng = np.random.default_rng(11)
_steady = jax.jit(jax.vmap(Mu.steady_state, in_axes=(0, 0, None, None, None)), static_argnums=4)


def _one(p, i):
    return jax.tree.map(lambda x: x[i], p.muscles)


def _rest(p, j, th, e, u_h=0.0):
    return {k: np.asarray(v) for k, v in _steady(jnp.asarray(th), jnp.asarray(e), u_h, _one(p, j), "full").items()}


def test_slack_passive_spindle_rests_at_its_optimum_and_is_silent(p3):
    """l_m <= 1, u_h = u_gamma = 0: l_if = 1, ε_if = 0, u_rf = 0; the raw strain is (l_m - 1)/φ <= 0."""
    th = rng.uniform(-1.2, 1.2, 64)
    e = rng.uniform(0.0, 1.0, 64) ** 2
    n_slack = 0
    for j in range(3):
        ss = _rest(p3, j, th, e)
        slack = ss["l_m"] <= 1.0
        n_slack += int(slack.sum())
        np.testing.assert_array_equal(ss["l_if"][slack], 1.0)
        np.testing.assert_array_equal(ss["eps_if"][slack], 0.0)
        np.testing.assert_array_equal(ss["u_rf"][slack], 0.0)
        mp = _one(p3, j)
        raw = np.asarray(Mu.spindle_strain(ss["l_m"], ss["l_if"], mp))
        np.testing.assert_allclose(raw[slack], (ss["l_m"][slack] - 1.0) / float(mp.phi_if), atol=1e-14)
        # the solve's own coordinate (warm start) is the just-taut length, not the rest length
        assert np.all(ss["x_warm"][slack] <= 1.0)
    assert n_slack > 64  # FCR rests at l_m ≈ 0.7: most points are slack


def test_stretch_below_the_threshold_leaves_the_reflex_at_zero(p3):
    """From a slack rest, any fibre stretch δ < 1 - l_m keeps ε_if < 0: no reflex, no intrafusal motion."""
    mp = _one(p3, 0)  # FCR, l_m ≈ 0.76 at θ = 0
    ss = _rest(p3, 0, np.zeros(1), np.full(1, 0.2))
    l_m, l_if = float(ss["l_m"][0]), float(ss["l_if"][0])
    assert l_m < 0.9 and l_if == 1.0
    for frac in (0.1, 0.5, 0.9, 0.999):
        lm2 = l_m + frac * (1.0 - l_m)
        eps = Mu.spindle_strain(lm2, l_if, mp)
        assert float(eps) < 0.0
        for rate in (-5.0, 0.0, 5.0):  # whatever the stretch velocity: the sensory region is slack
            assert float(Mu.reflex_output(eps, rate, mp)) == 0.0
        assert float(Mu.intrafusal_velocity(l_if, 0.0, eps, mp)) == 0.0
    # past the threshold the spindle reports stretch
    eps = Mu.spindle_strain(1.0 + 0.01, l_if, mp)
    assert float(eps) > 0.0 and float(Mu.reflex_output(eps, 0.0, mp)) > 0.0


def test_rest_state_is_a_fixed_point_and_a_tremor_below_threshold_fires_no_reflex(p3, theta_eq02):
    """simulate from rest: every rate is 0 at t = 0 (no tremor), FCR (l_m ≈ 0.7) never fires under a tremor."""
    inp0 = canonical_inputs(e_af=0.2, e_ae=0.2, amp=0.0)
    st, u_rf0, _, _ = initial_state(p3, inp0, theta0=theta_eq02)
    y = {n: getattr(st, n) for n in ("theta", "omega", "e_n", "a", "l_m", "l_if", "a_if")}
    k, _ = state_rates(p3, y, jnp.zeros(3), jnp.full(3, 0.2), 0.0, u_rf0, "full")
    for n, v in k.items():
        np.testing.assert_allclose(np.asarray(v), 0.0, atol=1e-9, err_msg=n)
    np.testing.assert_array_equal(np.asarray(st.l_if)[:2], 1.0)  # FCR and ECRL slack at rest
    tr = wj.simulate(p3, canonical_inputs(e_af=0.2, e_ae=0.2, amp=0.1), **SIM, theta0=theta_eq02)
    assert np.ptp(np.asarray(tr.theta)) > 0.02  # the tremor moves the wrist
    lm = np.asarray(tr.l_m)[:, 0]
    assert lm.max() < 1.0  # FCR never reaches its spindle threshold ...
    np.testing.assert_array_equal(np.asarray(tr.u_rf)[:, 0], 0.0)  # ... so its reflex stays exactly silent
    np.testing.assert_array_equal(np.asarray(tr.l_if)[:, 0], 1.0)


def test_taut_spindle_rest_state_is_unique_and_unchanged(p3):
    """l_m > 1 (ECRB in flexion): l_if is the solve's own length, ε_if > 0 and u_rf = k_rfs ε_if."""
    th = rng.uniform(0.6, 1.2, 32)
    e = rng.uniform(0.0, 0.3, 32)
    ss = _rest(p3, 2, th, e)
    taut = ss["l_m"] > 1.0
    assert taut.sum() > 16
    np.testing.assert_array_equal(ss["l_if"][taut], ss["x_warm"][taut])
    assert np.all(ss["l_if"][taut] > 1.0) and np.all(ss["eps_if"][taut] > 0.0)
    np.testing.assert_allclose(ss["u_rf"][taut], float(p3.muscles.k_rfs[2]) * ss["eps_if"][taut], rtol=1e-14)
    mp = _one(p3, 2)
    np.testing.assert_allclose(np.asarray(Mu.spindle_strain(ss["l_m"], ss["l_if"], mp))[taut],
                               ss["eps_if"][taut], atol=1e-12)


@pytest.mark.parametrize("u_gamma", [0.05, 0.3])
def test_fusimotor_background_makes_the_spindle_taut_at_rest(p3, u_gamma):
    """u_gamma > 0 gives the intrafusal fibre a tension: taut at every rest length, static reflex > 0."""
    p = p3.replace(u_gamma=u_gamma)
    th = rng.uniform(-1.2, 1.2, 32)
    ss = _rest(p, 0, th, np.full(32, 0.1))
    assert np.all(ss["l_m"] < 1.0)  # FCR's fibre is short everywhere ...
    assert np.all(ss["eps_if"] > 0.0) and np.all(ss["u_rf"] > 0.0)  # ... yet its spindle is taut
    np.testing.assert_array_equal(ss["l_if"], ss["x_warm"])
    raw = np.asarray(Mu.spindle_strain(ss["l_m"], ss["l_if"], _one(p, 0)))
    np.testing.assert_allclose(raw, ss["eps_if"], atol=1e-12)
