"""One muscle: velocity solve and steady states against SciPy, slack muscle, regularisation (MODEL.md §2/§8)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SIM, canonical_inputs
from scipy.optimize import brentq

import wristjax as wj
from wristjax import curves as C
from wristjax import muscle as Mu
from wristjax.model import muscle_steady_states

rng = np.random.default_rng(1)
_steady = jax.jit(Mu.steady_state, static_argnums=4)  # one compiled program for the per-muscle checks
_spindle = jax.jit(Mu.spindle_static_strain)
_mss = jax.jit(muscle_steady_states, static_argnums=4)


def _one(p, i):
    return jax.tree.map(lambda x: x[i], p.muscles)


def _np(m):
    return {k: np.asarray(v) for k, v in vars(m).items() if not isinstance(v, tuple)}


@pytest.fixture(scope="module")
def fcr(p3):
    return _one(p3, 0)


# ------------------------------------------------------------------ CE velocity solve vs SciPy
def test_ce_velocity_matches_brentq(fcr):
    q = _np(fcr)
    n = 40
    l_m = rng.uniform(0.6, 1.3, n)
    a = rng.uniform(0.0, 1.0, n)
    F_t = rng.uniform(0.0, 1.6, n)
    v = np.asarray(jax.jit(jax.vmap(Mu.ce_velocity, in_axes=(0, 0, 0, None)))(l_m, a, F_t, fcr))
    for i in range(n):
        A = a[i] * float(C.force_length(l_m[i], a[i], q["l_sh"], q["l_oo"], q["l_shft"]))
        R = F_t[i] - float(C.passive_force(l_m[i], q["pe_sh"], q["pe_xm"]))
        vmax = float(C.v_max(a[i], q["v_vm"], q["v_rat"]))

        def h(x, A=A, vmax=vmax, R=R):
            return A * float(C.force_velocity(x, vmax, q["v_sh"], q["v_shl"], q["v_ml"])) + q["d_ce"] * x - R

        ref = brentq(h, -1e5, 1e5, xtol=1e-14, rtol=1e-14, maxiter=500)
        assert v[i] == pytest.approx(ref, rel=1e-9, abs=1e-9), (i, l_m[i], a[i], F_t[i])


def test_closed_form_velocity_all_branches_and_derivative(fcr):
    """The closed-form velocity on every branch of eq. (6) (incl. a = 0 and v < -vmax) vs brentq, and
    its autodiff derivative vs central differences."""
    q = _np(fcr)
    n = 300
    r = np.random.default_rng(11)  # own stream: leaves the module's draws for the other tests unchanged
    l_m = r.uniform(0.5, 1.5, n)
    a = np.where(r.uniform(size=n) < 0.2, 0.0, r.uniform(0.0, 1.0, n) ** 3)
    F_t = r.uniform(0.0, 2.0, n) * np.where(r.uniform(size=n) < 0.2, 0.0, 1.0)
    f = jax.jit(jax.vmap(Mu.ce_velocity, in_axes=(0, 0, 0, None)))
    v = np.asarray(f(l_m, a, F_t, fcr))
    vmax = np.asarray(C.v_max(a, q["v_vm"], q["v_rat"]))
    branches = set()
    for i in range(n):
        A = a[i] * float(C.force_length(l_m[i], a[i], q["l_sh"], q["l_oo"], q["l_shft"]))
        R = F_t[i] - float(C.passive_force(l_m[i], q["pe_sh"], q["pe_xm"]))

        def h(x, A=A, i=i, R=R):
            return A * float(C.force_velocity(x, vmax[i], q["v_sh"], q["v_shl"], q["v_ml"])) + q["d_ce"] * x - R

        ref = brentq(h, -1e6, 1e6, xtol=1e-13, rtol=1e-14, maxiter=500)
        assert v[i] == pytest.approx(ref, rel=1e-9, abs=1e-9), (i, l_m[i], a[i], F_t[i])
        branches.add("below -vmax" if ref < -vmax[i] else ("concentric" if ref <= 0 else "eccentric"))
    assert branches == {"below -vmax", "concentric", "eccentric"}
    # derivative in F_t (and hence in every parameter through A and R) vs central differences
    g = jax.jit(jax.vmap(jax.grad(Mu.ce_velocity, argnums=2), in_axes=(0, 0, 0, None)))
    h = 1e-7
    ok = (a > 0.05) & (np.abs(v) > 1e-3)  # away from the kinks at v = 0 and v = -vmax
    fd = (np.asarray(f(l_m, a, F_t + h, fcr)) - np.asarray(f(l_m, a, F_t - h, fcr))) / (2 * h)
    np.testing.assert_allclose(np.asarray(g(l_m, a, F_t, fcr))[ok], fd[ok], rtol=1e-5)
    assert ok.sum() > 100


def test_ce_velocity_balances_forces(fcr):
    l_m, a, F_t = 0.9, 0.4, 0.3
    v = float(Mu.ce_velocity(l_m, a, F_t, fcr))
    A = a * C.force_length(l_m, a, fcr.l_sh, fcr.l_oo, fcr.l_shft)
    bal = A * C.force_velocity(v, C.v_max(a, fcr.v_vm, fcr.v_rat), fcr.v_sh, fcr.v_shl, fcr.v_ml) + fcr.d_ce * v
    assert float(bal + C.passive_force(l_m, fcr.pe_sh, fcr.pe_xm)) == pytest.approx(F_t, abs=1e-12)
    assert v < 0  # tendon force below isometric: the CE shortens


# ------------------------------------------------------------------ steady states
def _fl(l, a, q):
    return np.exp(-(((l - (q["l_oo"] + q["l_shft"] * (1 - a))) / q["l_sh"]) ** 2))


def _fpe(l, q):
    return np.expm1(q["pe_sh"] * max(l - 1.0, 0.0) / q["pe_xm"]) / np.expm1(q["pe_sh"])


def _fse(eps, eps0, q):
    if eps <= 0:
        return 0.0
    if eps <= eps0:
        return np.expm1(q["se_sh"] * eps / eps0) / np.expm1(q["se_sh"])
    return 1.0 + q["se_sh"] * np.exp(q["se_sh"]) / (eps0 * np.expm1(q["se_sh"])) * (eps - eps0)


def test_steady_state_residuals_and_balance_vs_brentq(p3):
    """Fibre length in static force balance (reflex included) vs an independent NumPy/SciPy solve."""
    n = 12
    th = rng.uniform(-1.1, 1.1, n)
    e = rng.uniform(0.0, 1.0, (n, 3))
    u = rng.uniform(0.0, 0.3, (n, 3))
    ss = jax.jit(jax.vmap(muscle_steady_states, in_axes=(None, 0, 0, 0)))(p3, jnp.asarray(th), jnp.asarray(e),
                                                                          jnp.asarray(u))
    assert np.max(np.abs(np.asarray(ss["residual"]))) < 1e-10
    n_checked = 0
    for j in range(3):
        q = _np(_one(p3, j))
        q = {k: (v if v.ndim else float(v)) for k, v in q.items()}
        phi = q["phi_if"]
        for i in range(n):
            L = np.polynomial.polynomial.polyval(th[i], q["lmt_coef"])
            a_if = min(max(u[i, j] + q["u_gamma"], 0.0), 1.0)

            def eps_if_of(lm, a_if=a_if, q=q, phi=phi):
                def g(eps):
                    l_if = (lm - phi * (1 + eps)) / (1 - phi)
                    return _fse(eps, q["eps0_if"], q) - a_if * _fl(l_if, a_if, q) - _fpe(l_if, q)

                return 0.0 if g(0.0) >= 0 else brentq(g, 0.0, 2.0, xtol=1e-15)

            def balance(lm, i=i, j=j, L=L, q=q, eps_if_of=eps_if_of):
                act = min(max(u[i, j] + q["k_rfs"] * eps_if_of(lm) + e[i, j], 0.0), 1.0)
                eps = (L - q["l0"] * lm - q["l_ts"]) / q["l_ts"]
                return _fse(eps, q["eps0_se"], q) - act * _fl(lm, act, q) - _fpe(lm, q)

            l_rigid = (L - q["l_ts"]) / q["l0"]
            if abs(balance(l_rigid)) < 1e-13:  # slack muscle: any shorter length balances (tested below)
                continue
            ref = brentq(balance, l_rigid - 1.0, l_rigid, xtol=1e-14)
            assert float(ss["l_m"][i, j]) == pytest.approx(ref, abs=1e-9), (i, j)
            n_checked += 1
    assert n_checked >= 30


def test_slack_muscle_takes_the_taut_tendon_length(p3):
    """a = 0 and a slack tendon: no unique l_m; force and moment are 0 and the tendon is just taut."""
    fcr = _one(p3, 0)
    th = 0.6  # flexed: FCR rigid fibre length 0.6 < 1, no passive force
    assert float(Mu.rigid_fibre_length(th, fcr)) < 1.0
    ss = _steady(jnp.asarray(th), 0.0, 0.0, fcr, "full")
    assert float(ss["F"]) == 0.0 and float(ss["moment"]) == 0.0
    assert float(ss["eps_t"]) == pytest.approx(0.0, abs=1e-12)
    assert float(ss["l_m"]) == pytest.approx(float(Mu.rigid_fibre_length(th, fcr)), abs=1e-9)
    # the same muscle stretched past l_m = 1 carries passive force even at a = 0
    ss2 = _steady(jnp.asarray(-0.9), 0.0, 0.0, fcr, "full")
    assert float(ss2["F"]) > 0.0 and float(ss2["eps_t"]) > 0.0 and abs(float(ss2["residual"])) < 1e-12


def test_static_reflex_and_activation(p3):
    """In steady state a = clip(u_h + k_rfs ε_if + e_a) and e_n = u_h + u_rf (MODEL.md §6)."""
    th = jnp.asarray(0.9)  # flexed: extensors stretched, their spindles taut
    ss = _mss(p3, th, jnp.array([0.0, 0.1, 0.1]), jnp.zeros(3), "full")
    assert float(ss["eps_if"][2]) > 0.0
    np.testing.assert_allclose(ss["u_rf"], np.asarray(p3.muscles.k_rfs) * np.asarray(ss["eps_if"]), rtol=1e-12)
    np.testing.assert_allclose(ss["a"], np.clip(np.asarray(ss["u_rf"]) + [0.0, 0.1, 0.1], 0, 1), rtol=1e-12)
    np.testing.assert_allclose(ss["e_n"], ss["u_rf"], rtol=1e-12)
    assert float(ss["eps_if"][0]) == 0.0  # the shortened FCR's spindle is slack and reports 0


def test_spindle_static_strain_solves_its_balance(fcr):
    for l_m, a_if in ((1.1, 0.0), (1.05, 0.3), (0.95, 0.5), (0.9, 0.0)):
        eps = float(_spindle(jnp.asarray(l_m), a_if, fcr))
        l_if = (l_m - 0.2 * (1 + eps)) / 0.8
        F_s = float(C.tendon_force(eps, fcr.se_sh, fcr.eps0_if))
        F_ce = a_if * float(C.force_length(l_if, a_if, fcr.l_sh, fcr.l_oo, fcr.l_shft)) + float(
            C.passive_force(l_if, fcr.pe_sh, fcr.pe_xm))
        assert eps >= 0.0
        if eps > 0:
            assert F_s == pytest.approx(F_ce, abs=1e-10)
    assert float(_spindle(jnp.asarray(0.9), 0.0, fcr)) == 0.0  # slack at u_h = 0, l_m <= 1
    assert float(_spindle(jnp.asarray(1.1), 0.0, fcr)) > 0.0  # reports stretch beyond


def test_steady_state_spindle_agrees_with_its_own_solve(p3):
    """The steady state parametrises the spindle by l_if (explicit); the nested solve at its l_m agrees."""
    th = jnp.asarray(rng.uniform(-1.2, 1.2, 64))
    e = jnp.asarray(rng.uniform(0.0, 1.0, 64) ** 2)
    for j, u_h in ((0, 0.0), (1, 0.0), (2, 0.0), (0, 0.3), (2, 0.6)):
        mp = _one(p3, j)
        ss = jax.vmap(lambda t, a, mp=mp, u_h=u_h: _steady(t, a, u_h, mp, "full"))(th, e)
        eps = jax.vmap(lambda lm, mp=mp, u_h=u_h: _spindle(lm, u_h, mp))(ss["l_m"])
        np.testing.assert_allclose(np.asarray(ss["eps_if"]), np.asarray(eps), atol=1e-10)
        if u_h == 0.0:
            slack = np.asarray(ss["l_m"]) <= 1.0
            assert np.all(np.asarray(ss["eps_if"])[slack] == 0.0)
        else:
            assert np.all(np.asarray(ss["eps_if"]) > 0.0)  # an active intrafusal fibre keeps it taut


# ------------------------------------------------------------------ regularisation
def test_regularisation_does_not_matter_for_active_muscles(fcr):
    """CE velocity with d_ce and d_ce/3 at a >= 0.05 (MODEL.md §2): the solve barely depends on d."""
    n = 200
    l_m = rng.uniform(0.6, 1.2, n)
    a = rng.uniform(0.05, 1.0, n)
    # tendon force = (0.5 .. 1.2) x the isometric active force, plus the passive force: the working range.
    # (Near f_v = 0, i.e. shortening at v_max, and near the eccentric asymptote v_ml the damping does
    # matter pointwise: those are the ill-posed ends it regularises.)
    ratio = rng.uniform(0.5, 1.2, n)
    F_t = (a * np.asarray(C.force_length(l_m, a, fcr.l_sh, fcr.l_oo, fcr.l_shft)) * ratio
           + np.asarray(C.passive_force(l_m, fcr.pe_sh, fcr.pe_xm)))
    f = jax.jit(jax.vmap(Mu.ce_velocity, in_axes=(0, 0, 0, None)))
    v1 = np.asarray(f(l_m, a, F_t, fcr))
    v3 = np.asarray(f(l_m, a, F_t, fcr.__class__(**{**vars(fcr), "d_ce": fcr.d_ce / 3})))
    vmax = np.asarray(C.v_max(a, fcr.v_vm, fcr.v_rat))
    assert np.max(np.abs(v1 - v3) / vmax) < 5e-3
    assert np.max(np.abs(v1)) > 0.2 * np.min(vmax)  # fast contractions (> 1 l0/s) are included


@pytest.mark.parametrize("e", [0.05, 0.2])
def test_regularisation_does_not_change_tremor_simulation(p3, theta_eq02, e):
    """Co-contraction e + tremor with d_ce and with d_ce / 3 (MODEL.md §2/§8): the tremor amplitude
    changes by < 1 % (measured 0.23 % at e = 0.05, 0.34 % at e = 0.2).

    The transient (this run starts at the e = 0.2 equilibrium) is another matter at e = 0.05: θ(t)
    differs by up to 6.6 % of the oscillation (0.28 % at e = 0.2).  The wrist then settles with every
    muscle at a = 0.05 and no reflex (slack spindles rest silent, MODEL.md §8), and the slow settling
    of the nearly passive fibres is set by their regularised velocity solve.  Before the slack-spindle
    rest state the reflex fired during this transient, added activation and kept it at 2.2 %.  The
    claim of MODEL.md §2 is about results (the amplitude), which hold.

    Note: the INTRAFUSAL damping d_if is not covered by this claim: with u_h = 0 the intrafusal CE is
    passive (a_if = 0), so a spindle stretched past its threshold yields at a rate set by d_if.  With
    slack spindles silent at rest, d_if / 3 changes the tremor amplitude by 0.00 % at e = 0.05 and 0.2
    (no spindle reaches its threshold) and by 8.9 % at e = 0, where ECRB is stretched past l_m = 1 on
    every cycle (``benchmarks/regularisation_study.py``).
    """
    inp = canonical_inputs(e_af=e, e_ae=e, amp=0.1, freq=5.0)
    a = wj.simulate(p3, inp, **SIM, theta0=theta_eq02)
    b = wj.simulate(p3.replace(d_ce=p3.muscles.d_ce / 3), inp, **SIM, theta0=theta_eq02)
    th_a, th_b = np.asarray(a.theta), np.asarray(b.theta)
    osc = np.ptp(th_a[500:])  # tremor amplitude (second half of the run)
    assert osc > 0.02
    assert abs(np.ptp(th_b[500:]) - osc) < 0.01 * osc
    assert np.max(np.abs(th_a - th_b)) < (0.08 if e < 0.1 else 0.01) * osc


def test_cold_steady_state_stops_when_converged():
    """A cold steady-state solve stops once its Newton step is below 100 eps (``_LIF_XTOL_EPS``): over a
    batch of angles and excitations of every muscle (the map's tables) it equals a 30-step solve to
    1e-14 in l_if."""
    p = wj.default_params()
    th = jnp.linspace(float(p.joint.theta_min), float(p.joint.theta_max), 41)
    e = jnp.linspace(0.0, 1.0, 11)

    def table(n_iter):
        def one(mp, u):
            return jax.vmap(lambda ee: jax.vmap(lambda t: Mu.steady_state(t, ee, u, mp, "full", None, n_iter)[
                "x_warm"])(th))(e)
        return jax.jit(lambda: jax.vmap(one)(p.muscles, jnp.zeros(3)))()

    np.testing.assert_allclose(np.asarray(table(None)), np.asarray(table(30)), atol=1e-14, rtol=0)
