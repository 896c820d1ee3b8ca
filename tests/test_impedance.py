"""Joint impedance by exact linearisation (issue 13): statics, delay, simulation, gradients, errors.

Independent references: the static stiffness of :func:`wristjax.stiffness` (implicit derivative of
the settled moments), the existing tremor point simulations and harmonic-fit metrics
(:func:`wristjax.tremor.simulate_point`), central finite differences, and a refinement of the
collocation (more nodes) for the characteristic roots.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wristjax as wj
from wristjax import impedance as I
from wristjax import linear as L

U3 = np.array([0.15, 0.5, 0.85])


@pytest.fixture(scope="module")
def p3():
    return wj.default_params()


@pytest.fixture(scope="module")
def curve(p3):
    return wj.zero_torque_curve(p3)


@pytest.fixture(scope="module")
def coact(curve):
    ef, ee = wj.f0(curve, jnp.asarray(U3))
    return np.asarray(ef), np.asarray(ee)


@pytest.fixture(scope="module")
def lin_full(p3, coact):
    return L.linearise(p3, *coact, variant="full")


@pytest.fixture(scope="module")
def lin_simp(p3, coact):
    return L.linearise(p3, *coact, variant="simplified")


def test_linearised_rest_state_is_the_static_one(lin_full, lin_simp):
    """Every rate vanishes at the solved steady state, the delayed reflex equals its static value."""
    for lin in (lin_full, lin_simp):
        assert np.all(np.asarray(lin.status) == 0)
        assert np.all(np.asarray(lin.ok))
        assert np.max(np.asarray(lin.rate_residual)) < 1e-9


@pytest.mark.parametrize("variant", ["full", "simplified"])
def test_static_limit_equals_existing_stiffness(p3, coact, lin_full, lin_simp, variant):
    """Z(f -> 0) = k_total and the muscles' part = k_c of wristjax.stiffness, to 1e-6 relative."""
    lin = lin_full if variant == "full" else lin_simp
    z = L.joint_impedance(lin, jnp.array([0.0]))["Z"][:, 0]
    k = wj.stiffness(p3, lin.theta, *coact, variant=variant)
    np.testing.assert_allclose(np.real(z), k["k_total"], rtol=1e-6)
    assert np.max(np.abs(np.imag(z))) < 1e-9
    d = I.impedance_at(p3, *coact, [0.0, 1e-3], variant=variant)
    np.testing.assert_allclose(d["stiffness_muscle"][:, 0], k["k_c"], rtol=1e-6)
    np.testing.assert_allclose(d["stiffness_muscle"][:, 1], k["k_c"], rtol=1e-5)  # continuous at 0


@pytest.mark.slow  # ~70 s cold (its own linearisation, FD solve and 12-step harmonic balance programs); the
# static limit away from the kink is checked in the default run by test_static_limit_equals_existing_stiffness
def test_static_limit_at_the_taut_spindle_kink(p3, curve):
    """At u_c0 <= 0.05 the defaults put ECRB's spindle taut with its reflex firing while the other two
    rest exactly at the slack threshold l_if = 1 and the CE velocities at the force-velocity kink.
    The averaged Jacobian then misses the static stiffness (by ~1e-3 relative: its one-sided rows are
    not proportional), but the kink-exact small-signal response (harmonic balance) tends to k_total
    as f -> 0 (u_c0 = 0: to 3e-8 at 1 mHz), and the static moment itself is differentiable there
    (central FD = implicit).  Newton's iterates on the piecewise-linear problem can cycle: at u_c0 = 0
    and 0.1 mHz the best of 12 steps keeps a residual of 4.9e-5, so it is flagged."""
    u = jnp.array([0.0, 0.03, 0.1, 1.0])
    ef, ee = wj.f0(curve, u)
    lin = L.linearise(p3, ef, ee, variant="full")
    fd = wj.solve_equilibrium(p3, ef, ee, variant="full", stiffness_method="fd", fd_step=1e-5)
    np.testing.assert_allclose(np.asarray(fd.k_total), np.asarray(lin.k_static), rtol=1e-7)
    k = np.asarray(lin.k_static)
    # default: 12 Newton steps; at 1 mHz for u_c0 = 0 and 0.03, at 0.1 mHz for 0.03 and above (there
    # |Z(1 mHz)| is still 3e-6 above Z(0): a finite-frequency effect, 5e-8 at 0.1 mHz)
    hb = L.describing_response(p3, lin, jnp.array([1e-3, 1e-4]), variant="full")
    res, conv = np.asarray(hb["residual"]), np.asarray(hb["converged"])
    z_hb = 1.0 / np.abs(np.asarray(hb["theta"]))
    for j, idx in ((0, [0, 1]), (1, [1, 2, 3])):
        assert np.all(conv[idx, j]) and np.all(res[idx, j] < 1e-6)
        np.testing.assert_allclose(z_hb[idx, j], k[idx], rtol=1e-6)  # the 1e-6
    # at u_c0 = 0 and 0.1 mHz Newton's iterates cycle (best residual 4.9e-5): flagged, not a number to
    # trust (the old test once passed a 2e-5 check on such an unsettled response by chance)
    assert not conv[0, 1] and res[0, 1] > 1e-6
    z_lin = 1.0 / np.real(np.asarray(L.frequency_response(lin, jnp.array([0.0]))["theta"])[:2, 0])
    assert np.all(np.abs(z_lin / k[:2] - 1) > 1e-4)  # the averaged Jacobian's known miss below u_c0 = 0.08


def test_paired_describing_response_is_the_diagonal(p3, lin_simp):
    """paired=True solves point i at frequency i only: the diagonal of the full (point x frequency) grid."""
    f = jnp.array([4.0, 7.0, 11.0])
    grid = L.describing_response(p3, lin_simp, f, variant="simplified", n_harmonics=4, n_iter=3)
    pair = L.describing_response(p3, lin_simp, f, variant="simplified", n_harmonics=4, n_iter=3, paired=True)
    i = np.arange(3)
    np.testing.assert_allclose(np.asarray(pair["theta"]), np.asarray(grid["theta"])[i, i], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(pair["omega"]), np.asarray(grid["omega"])[i, i], rtol=1e-12)
    with pytest.raises(ValueError, match="paired=True"):
        L.describing_response(p3, lin_simp, f[:2], variant="simplified", paired=True)


def test_reduced_variant_is_the_spring_k_c(p3, coact):
    """The reduced model's impedance is J s² + b_p s + k_p' + k_c exactly (eqs. (13)-(14))."""
    kc = np.array([0.7, 1.1, 2.0])
    lin = L.linearise(p3, *coact, variant="reduced", k_c=kc)
    f = np.array([0.0, 5.0])
    z = np.asarray(L.joint_impedance(lin, f)["Z"])
    jp = p3.joint
    kp = float(jax.grad(lambda th: wj.physics.joint.passive_moment(th, 0.0, jp))(0.0))
    w = 2 * np.pi * f
    np.testing.assert_allclose(z, -float(jp.J) * w**2 + 1j * w * float(jp.b_p) + kp + kc[:, None], rtol=1e-9)


@pytest.mark.slow  # ~36 s cold (its own taut-spindle linearisation and root programs): the default run stays < 8 min
def test_delay_enters_as_exp_minus_s_tau(p3, coact):
    """With taut spindles (u_gamma > 0) the reflex loop is exact: Δ(s) uses e^{-sτ}; changing
    τ changes H as the exact formula says, and the roots are converged characteristic roots."""
    p = p3.replace(u_gamma=jnp.full((3,), 0.1))
    lin = L.linearise(p, coact[0][1], coact[1][1], variant="full")
    assert float(jnp.max(jnp.abs(lin.G))) > 0  # the reflex is live
    s = 2j * np.pi * 7.0
    D = np.asarray(lin.A0) + np.asarray(lin.B_d) @ np.diag(np.exp(-s * np.asarray(lin.tau))) @ np.asarray(lin.G)
    h_ref = np.linalg.solve(s * np.eye(D.shape[0]) - D, np.asarray(lin.b))[0]
    h = complex(L.frequency_response(lin, jnp.array([7.0]))["theta"][0])
    assert abs(h - h_ref) < 1e-10 * abs(h_ref)
    r16 = L.characteristic_roots(lin, n_cheb=16)
    r32 = L.characteristic_roots(lin, n_cheb=32)
    assert bool(jnp.all(r16["converged"][:2]))
    np.testing.assert_allclose(np.asarray(r16["roots"][:2]), np.asarray(r32["roots"][:2]), rtol=1e-8)
    # each root makes Δ singular
    for z in np.asarray(r16["roots"][:2]):
        sv = np.linalg.svd(np.asarray(L.characteristic_matrix(lin, jnp.asarray(z))), compute_uv=False)
        assert sv[-1] / sv[0] < 1e-10


def test_linearise_batch_buckets():
    """linearise runs n points at a bucketed batch size (padding dropped): powers of two to 64, then
    multiples of 64; the 3-point fixture (run at 4) equals single-point calls below."""
    from wristjax.linear.system import _batch_bucket
    assert [_batch_bucket(n) for n in (0, 1, 2, 3, 5, 64, 65, 130)] == [0, 1, 2, 4, 8, 64, 128, 192]


def test_vmapped_map_equals_single_points(p3, coact, lin_full):
    f = jnp.array([4.0, 9.0])
    H = L.frequency_response(lin_full, f)["theta"]
    one = L.linearise(p3, float(coact[0][2]), float(coact[1][2]), variant="full")
    np.testing.assert_allclose(np.asarray(L.frequency_response(one, f)["theta"]), np.asarray(H[2]), rtol=1e-10)


@pytest.mark.slow  # ~45 s of simulations: in the slow set so the default run stays under 8 minutes
def test_agreement_with_simulation_few_points(p3, curve):
    """Attenuation and phase vs the simulated steady-state harmonic (existing tremor metrics)."""
    r = I.compare_with_simulation(p3, [0.3, 0.8], [5.0, 10.0], amplitude=0.001, duration=2.0, t_transient=1.0,
                                  curve=curve)
    for v in ("full", "simplified"):
        assert np.all(r[f"{v}_ok"])
        assert np.max(np.abs(r[f"{v}_att_err"])) < 0.02, v
        assert np.max(np.abs(r[f"{v}_phase_err"])) < 2.0, v
        assert np.max(np.abs(r[f"{v}_att_err_hb"])) < 0.005, v
        assert np.max(np.abs(r[f"{v}_phase_err_hb"])) < 0.5, v


@pytest.mark.slow
def test_agreement_with_simulation_20_points(p3, curve):
    """The issue's table: 20 random (u_c0, f) points, 2 % and 2 degrees for the small-signal response.

    At A = 0.01 N·m the attenuation agrees within 2 %; the phase of one point at the lowest
    co-contraction (u_c0 = 0.077, 9.6 Hz) is 2.98° off, on the amplitude slope (the error grows
    linearly with A there: benchmarks/results/impedance_agreement.md), so the 2° check is made at
    A = 0.001 N·m, inside the linear range."""
    rng = np.random.default_rng(13)
    u, f = rng.uniform(0, 1, 20), rng.uniform(3, 12, 20)
    r = I.compare_with_simulation(p3, u, f, amplitude=0.01, curve=curve)
    small = I.compare_with_simulation(p3, u, f, amplitude=0.001, curve=curve)
    for v in ("full", "simplified"):
        assert np.all(r[f"{v}_ok"]) and np.all(small[f"{v}_ok"])
        assert np.max(np.abs(r[f"{v}_att_err_hb"])) < 0.02, v
        assert np.max(np.abs(small[f"{v}_att_err_hb"])) < 0.02, v
        assert np.max(np.abs(small[f"{v}_phase_err_hb"])) < 2.0, v


@pytest.mark.slow  # ~75 s cold (reverse mode through linearise): the full-model linearisation's FD check is slow-only
def test_impedance_gradient_matches_finite_differences(p3, coact):
    """d|Z(5 Hz)|/d eps0_se and d/d k_rfs (taut spindles, live reflex) vs central differences."""
    ef, ee = float(coact[0][1]), float(coact[1][1])

    def mag(scale_eps, scale_k):
        mp = p3.muscles
        p = p3.replace(eps0_se=mp.eps0_se * scale_eps, k_rfs=mp.k_rfs * scale_k, u_gamma=jnp.full((3,), 0.1))
        lin = L.linearise(p, ef, ee, variant="full")
        return jnp.abs(L.joint_impedance(lin, jnp.array([5.0]))["Z"][0])

    g = jax.jit(jax.grad(mag, argnums=(0, 1)))(1.0, 1.0)
    mag_c = jax.jit(mag)  # one compiled program for the four difference points (cold: 35 s instead of 44 s)
    h = 1e-5
    for i, gi in enumerate(g):
        e = np.eye(2)[i] * h
        fd = (mag_c(1.0 + e[0], 1.0 + e[1]) - mag_c(1.0 - e[0], 1.0 - e[1])) / (2 * h)
        assert abs(float(gi) - float(fd)) < 1e-5 * max(abs(float(fd)), 1e-3), (i, float(gi), float(fd))


def test_bad_input_raises(p3, curve):
    with pytest.raises(ValueError, match="variant"):
        L.linearise(p3, 0.1, 0.1, variant="rigid")
    with pytest.raises(ValueError, match="k_c"):
        L.linearise(p3, 0.1, 0.1, variant="reduced")
    with pytest.raises(ValueError, match="e_af"):
        L.linearise(p3, 1.5, 0.1)
    with pytest.raises(ValueError, match="frequencies"):
        I.impedance_at(p3, 0.1, 0.1, [-1.0])
    with pytest.raises(ValueError, match="u_c0"):
        I.impedance_map(p3, u_c0=[1.2], curve=curve)
    with pytest.raises(ValueError, match="axes"):
        I.claim_search(p3, axes=("eps0_se", "gain"))


@pytest.mark.slow  # ~56 s (40 linearisations bisecting the threshold): the default run stays < 8 min
def test_statistical_reflex_is_continuous_across_the_spindle_threshold(p3):
    """Near coverage seed 0's full-model Whittle optimum (FES off, b_p 0.0216, F0 x1.524), as k_p moves
    the rest state of ECRB's spindle crosses a point where ``linearise``'s kink average switches from
    half to the whole one-sided reflex gain: bisected to a k_p step of ~1e-14 N·m/rad, |H_ω(3.8 Hz)|
    still jumps by several per cent.  The statistical linearisation Φ(z*/σ_z) does not jump there; far
    from threshold it is the one-sided gain (weight 0 or 1)."""
    from wristjax.inference.whittle import EQ_OPTIONS, REFLEX_GRID
    from wristjax.tremor.stochastic import drive_psd
    drive = wj.TremorDrive(3.8934, 0.2262, 0.01583)
    fmax, n = REFLEX_GRID
    fr = np.arange(1, n + 1) * (fmax / n)
    S = drive_psd(drive, fr)
    f = np.array([3.8])
    p = p3.replace(b_p=0.0216, F0=p3.muscles.F0 * 1.524)

    def at(k):
        lin = L.linearise(p.replace(k_p=float(k)), 0.0, 0.0, variant="full", eq_options=EQ_OPTIONS)
        assert bool(lin.ok)
        ls, info = L.statistical_reflex(lin, fr, S)
        return (abs(complex(L.frequency_response(lin, f)["omega"][0])),
                abs(complex(L.frequency_response(ls, f)["omega"][0])), np.asarray(info["weight"]), ls)

    lo, hi = 0.04, 0.044
    a_lo, a_hi = at(lo)[0], at(hi)[0]
    assert abs(a_hi / a_lo - 1) > 0.03, (a_lo, a_hi)
    for _ in range(36):  # keep the half that holds the jump (0.004 / 2**36 = 5.8e-14)
        mid = 0.5 * (lo + hi)
        a_mid = at(mid)[0]
        if abs(a_mid - a_lo) > abs(a_hi - a_mid):
            hi, a_hi = mid, a_mid
        else:
            lo, a_lo = mid, a_mid
    assert hi - lo < 1e-13
    A_lo, S_lo, W_lo, ls = at(lo)
    A_hi, S_hi, _, _ = at(hi)
    assert abs(A_hi / A_lo - 1) > 0.03, (lo, hi, A_lo, A_hi)  # the kink average jumps
    assert abs(S_hi / S_lo - 1) < 1e-6, (S_lo, S_hi)  # the statistical gain does not
    W = [W_lo]
    w = W[0]
    assert 0.1 < w[2] < 0.9, w  # ECRB rests near its threshold: switched on and off by the tremor
    assert np.all(w[:2] < 1e-6), w  # FCR and ECRL are slack far below it: the one-sided gain 0
    np.testing.assert_allclose(np.asarray(ls.G)[:2], 0.0, atol=1e-12)
    # far above threshold (a fusimotor drive makes every spindle taut): weight 1, G = the one-sided gain
    lin = L.linearise(p3.replace(u_gamma=0.3), 0.0, 0.0, variant="full", eq_options=EQ_OPTIONS)
    ls, info = L.statistical_reflex(lin, fr, S)
    wt = np.asarray(info["weight"])
    taut = wt > 1 - 1e-9
    assert taut.any(), wt
    np.testing.assert_allclose(np.asarray(ls.G)[taut], np.asarray(lin.G)[taut], rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="drive_psd_values"):
        L.statistical_reflex(lin, fr, S[:-1])
