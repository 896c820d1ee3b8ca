"""wristjax.inputs: signals evaluated against their formulas, sampled signals (interpolation, hold,
extension), bad input as ValueError naming the argument."""

from __future__ import annotations

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import wristjax as wj  # noqa: E402


def test_sinusoids_and_constants_match_their_formulas():
    t = np.linspace(0, 1, 37)
    s = wj.sinusoid(0.3, 5.0, 0.4, offset=0.1)
    np.testing.assert_allclose(np.asarray(jax.vmap(s)(jnp.asarray(t)))[:, 0],
                               0.1 + 0.3 * np.sin(2 * np.pi * 5 * t + 0.4), atol=1e-14)
    m = wj.sum_of_sinusoids([0.1, 0.2], [3.0, 7.0], [0.0, 1.0])
    np.testing.assert_allclose(np.asarray(jax.vmap(m)(jnp.asarray(t)))[:, 0],
                               0.1 * np.sin(2 * np.pi * 3 * t) + 0.2 * np.sin(2 * np.pi * 7 * t + 1.0), atol=1e-14)
    c = wj.constant([0.2, 0.4], 2)
    np.testing.assert_allclose(np.asarray(c(0.7)), [0.2, 0.4])


def test_sampled_interpolates_holds_and_extends():
    t = np.arange(5) * 0.1
    v = np.array([0.0, 1.0, 0.0, 2.0, 2.0])
    lin = wj.sampled(t, v)
    hold = wj.sampled(t, v, hold=True)
    assert float(lin(0.15)[0]) == pytest.approx(0.5)
    assert float(hold(0.15)[0]) == pytest.approx(1.0)
    assert float(lin(10.0)[0]) == pytest.approx(2.0)  # end value held after the span
    assert float(wj.sampled(t, v, extend=False)(10.0)[0]) == pytest.approx(0.0)


def test_make_inputs_and_errors_name_the_argument():
    inp = wj.make_inputs(3, e_af=0.2, e_ae=0.1, M_e=wj.sinusoid(0.1, 5.0))
    np.testing.assert_allclose(np.asarray(inp.e_a(0.0)), [0.2, 0.1])
    with pytest.raises(ValueError, match="e_af"):
        wj.make_inputs(3, e_af=1.5)
    with pytest.raises(ValueError, match="uniformly spaced"):
        wj.sampled([0.0, 0.1, 0.3], [1.0, 2.0, 3.0])
