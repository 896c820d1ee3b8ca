"""Curves of eqs. (3)-(9) and the geometry against their closed forms and physical properties."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wristjax import curves as C
from wristjax import geometry as G
from wristjax.params import MUSCLES

# MODEL.md §8 curve shapes
LSH, LOO, LSHFT = 0.45, 1.0, 0.15
VSH, VSHL, VML, VVM, VRAT = 0.25, 0.16, 1.4, 10.0, 0.5
PESH, PEXM = 5.0, 0.6
SESH, EPS0 = 3.0, 0.033

rng = np.random.default_rng(0)


# ----------------------------------------------------------------------------- f_l, eqs. (4)-(5)
def test_force_length_closed_form_and_peak():
    l = rng.uniform(0.3, 1.8, 200)
    a = rng.uniform(0, 1, 200)
    lmax = LOO + LSHFT * (1 - a)
    want = np.exp(-(((l - lmax) / LSH) ** 2))
    np.testing.assert_allclose(C.force_length(l, a, LSH, LOO, LSHFT), want, rtol=1e-13)
    # peak value 1 at l_max(a) and zero slope there; l_max shifts to longer lengths at low a
    for aa in (0.0, 0.3, 1.0):
        lm = float(C.l_max(aa, LOO, LSHFT))
        assert lm == pytest.approx(LOO + LSHFT * (1 - aa), abs=1e-15)
        assert float(C.force_length(lm, aa, LSH, LOO, LSHFT)) == pytest.approx(1.0, abs=1e-15)
        assert abs(float(jax.grad(C.force_length)(lm, aa, LSH, LOO, LSHFT))) < 1e-12
        grid = np.linspace(0.2, 2.0, 2001)
        assert grid[np.argmax(C.force_length(grid, aa, LSH, LOO, LSHFT))] == pytest.approx(lm, abs=1e-3)
    assert float(C.l_max(0.0, LOO, LSHFT)) > float(C.l_max(1.0, LOO, LSHFT))


# ----------------------------------------------------------------------------- f_v, eqs. (6)-(7)
def test_vmax_eq7():
    a = np.linspace(0, 1, 11)
    np.testing.assert_allclose(C.v_max(a, VVM, VRAT), VVM * (VRAT + a * (1 - VRAT)), rtol=1e-14)


def _fv_np(v, vmax):
    if v < -vmax:
        return 0.0
    if v <= 0:
        return VSH * (vmax + v) / (VSH * vmax - v)
    return (VSH * VSHL * vmax + VML * v) / (VSH * VSHL * vmax + v)


def test_force_velocity_closed_form_continuity_and_limits():
    for vmax in (5.0, 7.5, 10.0):
        v = rng.uniform(-1.5 * vmax, 3 * vmax, 300)
        want = np.array([_fv_np(x, vmax) for x in v])
        np.testing.assert_allclose(C.force_velocity(v, vmax, VSH, VSHL, VML), want, rtol=1e-13, atol=1e-15)
        fv = lambda x, vmax=vmax: C.force_velocity(x, vmax, VSH, VSHL, VML)  # noqa: E731
        assert float(fv(0.0)) == 1.0
        h = 1e-9
        assert float(fv(-h)) == pytest.approx(1.0, abs=1e-8) and float(fv(h)) == pytest.approx(1.0, abs=1e-8)
        # one-sided slopes at 0 as stated in the docstring (dossier §5.2 implementation note)
        s_conc = (1 + VSH) / (VSH * vmax)
        s_ecc = (VML - 1) / (VSH * VSHL * vmax)
        assert float(jax.grad(fv)(-1e-12)) == pytest.approx(s_conc, rel=1e-9)
        assert float(jax.grad(fv)(1e-12)) == pytest.approx(s_ecc, rel=1e-9)
        assert s_ecc == pytest.approx(2 * s_conc, rel=1e-2)  # v_shl chosen for a 2:1 slope ratio
        assert float(fv(-vmax)) == pytest.approx(0.0, abs=1e-15)
        assert float(fv(-2 * vmax)) == 0.0
        assert float(fv(1e9)) == pytest.approx(VML, rel=1e-6)
        grid = np.linspace(-vmax, 5 * vmax, 4001)
        assert np.all(np.diff(np.asarray(fv(grid))) > 0)  # strictly increasing on its range


def test_force_velocity_inverse_roundtrip():
    vmax = 7.0
    v = np.concatenate([rng.uniform(-vmax * 0.999, 0, 100), rng.uniform(0, 50, 100)])
    f = C.force_velocity(v, vmax, VSH, VSHL, VML)
    np.testing.assert_allclose(C.force_velocity_inverse(f, vmax, VSH, VSHL, VML), v, rtol=1e-10, atol=1e-10)


# ----------------------------------------------------------------------------- F_pe, eq. (8) with sign fixed
def test_passive_force():
    l = rng.uniform(0.5, 1.9, 200)
    want = np.where(l > 1, np.expm1(PESH * (l - 1) / PEXM) / np.expm1(PESH), 0.0)
    np.testing.assert_allclose(C.passive_force(l, PESH, PEXM), want, rtol=1e-13, atol=0)
    assert float(C.passive_force(1 + PEXM, PESH, PEXM)) == pytest.approx(1.0, rel=1e-14)
    assert float(C.passive_force(1.0, PESH, PEXM)) == 0.0
    assert np.all(np.asarray(C.passive_force(np.linspace(0.3, 1.0, 50), PESH, PEXM)) == 0.0)
    stretched = np.asarray(C.passive_force(np.linspace(1.01, 1.8, 50), PESH, PEXM))
    assert np.all(stretched > 0) and np.all(np.diff(stretched) > 0)  # pulls under stretch (typo fixed)


# ----------------------------------------------------------------------------- F_se, eq. (9)
def test_tendon_force_continuous_value_and_slope():
    k_se = float(C.tendon_stiffness_linear(SESH, EPS0))
    assert k_se == pytest.approx(SESH * np.exp(SESH) / (EPS0 * np.expm1(SESH)), rel=1e-14)
    assert k_se == pytest.approx(95.7, abs=0.05)  # dossier §3.2 number
    F = lambda e: C.tendon_force(e, SESH, EPS0)  # noqa: E731
    assert float(F(EPS0)) == pytest.approx(1.0, rel=1e-14)  # sigma0 = 1
    h = 1e-10
    assert float(F(EPS0 - h)) == pytest.approx(float(F(EPS0 + h)), abs=1e-7)
    s_left = float(jax.grad(F)(EPS0 * (1 - 1e-12)))
    s_right = float(jax.grad(F)(EPS0 * (1 + 1e-12)))
    assert s_left == pytest.approx(k_se, rel=1e-9) and s_right == pytest.approx(k_se, rel=1e-12)
    eps = rng.uniform(-0.02, 0.08, 300)
    want = np.where(eps <= 0, 0.0, np.where(eps <= EPS0, np.expm1(SESH * eps / EPS0) / np.expm1(SESH),
                                            1 + k_se * (eps - EPS0)))
    np.testing.assert_allclose(F(eps), want, rtol=1e-13, atol=1e-16)
    assert np.all(np.asarray(F(np.linspace(-0.05, 0.0, 20))) == 0.0)  # slack tendon pushes nothing
    assert float(jax.grad(F)(0.0 + 1e-14)) > 0


def test_tendon_force_inverse_roundtrip():
    eps = rng.uniform(1e-4, 0.07, 200)
    f = C.tendon_force(eps, SESH, EPS0)
    np.testing.assert_allclose(C.tendon_force_inverse(f, SESH, EPS0), eps, rtol=1e-10)
    assert float(C.tendon_force_inverse(-0.3, SESH, EPS0)) == 0.0


# ----------------------------------------------------------------------------- geometry
@pytest.mark.parametrize("name", list(MUSCLES))
def test_moment_arm_is_minus_dLdtheta(name):
    coef = jnp.asarray(MUSCLES[name]["lmt_coef"])
    th = jnp.linspace(-1.22, 1.22, 49)
    L = np.polynomial.polynomial.polyval(np.asarray(th), np.asarray(coef))
    np.testing.assert_allclose(G.mt_length(th, coef), L, rtol=1e-14)
    dL = jax.vmap(jax.grad(G.mt_length), in_axes=(0, None))(th, coef)
    np.testing.assert_allclose(G.moment_arm(th, coef), -dL, rtol=1e-12, atol=1e-16)
    h = 1e-5
    # (interior points: at ±1.22 rad L_MT is only C¹, the FD straddles the start of its linear continuation)
    ti = th[1:-1]
    fd = -(G.mt_length(ti + h, coef) - G.mt_length(ti - h, coef)) / (2 * h)
    np.testing.assert_allclose(G.moment_arm(ti, coef), fd, atol=1e-10)
    dr = jax.vmap(jax.grad(G.moment_arm), in_axes=(0, None))(th, coef)
    np.testing.assert_allclose(G.moment_arm_slope(th, coef), dr, rtol=1e-12, atol=1e-15)


# dossier Appendix A (MoBL-ARMS 4.1, OpenSim 4.6): signed r [mm] and L_MT [mm] at -70, 0, +70 deg
APPENDIX_A = {
    "ECRL": ((-14.6, -9.7, -7.6), (294.4, 309.0, 319.6)),
    "ECRB": ((-15.8, -13.3, -10.3), (264.8, 282.6, 297.0)),
    "FCR": ((11.0, 14.9, 14.4), (310.8, 294.8, 275.7)),
    "FCU": ((10.8, 14.9, 18.2), (313.9, 298.1, 277.9)),
}


@pytest.mark.parametrize("name", list(APPENDIX_A))
def test_geometry_matches_dossier_samples(name):
    coef = jnp.asarray(MUSCLES[name]["lmt_coef"])
    th = jnp.deg2rad(jnp.array([-70.0, 0.0, 70.0]))
    r_mm, L_mm = APPENDIX_A[name]
    # L_MT fit residuals are sub-mm; r is the derivative of a fit, so allow 1.5 mm
    np.testing.assert_allclose(np.asarray(G.mt_length(th, coef)) * 1e3, L_mm, atol=0.6)
    np.testing.assert_allclose(np.asarray(G.moment_arm(th, coef)) * 1e3, r_mm, atol=1.5)
    assert np.sign(float(G.moment_arm(0.0, coef))) == (1 if MUSCLES[name]["role"] == "flexor" else -1)


# ------------------------------------------------ geometry beyond the fit's range (MODEL.md §5)
@pytest.mark.parametrize("name", list(MUSCLES))
def test_geometry_continues_linearly_beyond_the_fit_range(name):
    """Outside ±1.22 rad L_MT is the tangent line at the range end: r constant, dr/dθ = 0, C¹ at the ends."""
    coef = jnp.asarray(MUSCLES[name]["lmt_coef"])
    lo, hi = G.FIT_RANGE
    for end, side in ((hi, 1.0), (lo, -1.0)):
        th = end + side * jnp.linspace(1e-6, 3.0, 25)
        r_end = float(G.moment_arm(end, coef))
        np.testing.assert_allclose(G.moment_arm(th, coef), r_end, rtol=1e-15)
        np.testing.assert_array_equal(G.moment_arm_slope(th, coef), 0.0)
        L_end = float(G.mt_length(end, coef))
        np.testing.assert_allclose(G.mt_length(th, coef), L_end - r_end * (th - end), rtol=1e-13)
        # the autodiff moment arm agrees outside and on both sides of the end (C¹ continuity)
        dL = jax.vmap(jax.grad(G.mt_length), in_axes=(0, None))(th, coef)
        np.testing.assert_allclose(-dL, r_end, rtol=1e-13)
        eps = 1e-9
        inside, outside = end - side * eps, end + side * eps
        # across the end (2e-9 rad apart) L_MT moves by 2e-9 |r| and r by ~1e-9 |dr/dθ|: no jump in either
        dL_jump = abs(float(G.mt_length(outside, coef)) - float(G.mt_length(inside, coef)))
        assert dL_jump <= 2 * eps * abs(r_end) * (1 + 1e-3) + 1e-16
        dr_jump = abs(float(G.moment_arm(outside, coef)) - float(G.moment_arm(inside, coef)))
        assert dr_jump <= 2 * eps * abs(float(G.moment_arm_slope(end, coef))) + 1e-15
        # at the end itself the derivatives are the polynomial's (as before the continuation)
        assert float(jax.grad(G.moment_arm)(end, coef)) == pytest.approx(float(G.moment_arm_slope(end, coef)),
                                                                          rel=1e-12)
