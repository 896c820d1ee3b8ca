"""The Levenberg–Marquardt solver of wristjax.inference.lm on small problems with known answers.

Rosenbrock-type residuals against SciPy's least_squares, a rank-deficient linear problem against
NumPy's lstsq, a NaN region crossed by the path (the trial is rejected, the best point kept), a
NaN start (result code NONFINITE), and the damped step against an independent lstsq solve.
"""

from __future__ import annotations

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

from wristjax.inference import lm  # noqa: E402

NOISE = jnp.asarray([0.1, -0.05, 0.07])  # residuals no parameter can remove (a nonzero minimum, as with data)


def _rosenbrock(z):
    return jnp.concatenate([jnp.stack([10.0 * (z[1] - z[0] ** 2), 1.0 - z[0]]), NOISE])


def _solve(fun, z0, opts, n_steps=200):
    rj = jax.jit(lambda z: (fun(z), jax.jacfwd(fun)(z)))
    step = jax.jit(lambda st: lm.lm_update(rj, st, opts))
    st = lm.lm_init(jnp.asarray(z0, float), fun(jnp.asarray(z0, float)).shape[0], opts)
    infos = []
    for _ in range(n_steps):
        st, info = step(st)
        infos.append(info)
        if int(st.code) != lm.RUNNING:
            break
    return st, infos


def test_rosenbrock_matches_scipy_least_squares():
    opts = lm.LMOptions(n_data=5, max_step=10.0, capped=(True, True), se_tol=1e-6, ftol=1e-15)
    st, infos = _solve(_rosenbrock, [-1.2, 1.0], opts)
    ref = least_squares(lambda z: np.asarray(_rosenbrock(jnp.asarray(z))), [-1.2, 1.0], xtol=1e-15, ftol=1e-15,
                        gtol=1e-15)
    assert int(st.code) == lm.CONVERGED, lm.RESULT_NAMES[int(st.code)]
    np.testing.assert_allclose(np.asarray(st.best_z), ref.x, atol=1e-8)
    np.testing.assert_allclose(np.asarray(st.best_z), [1.0, 1.0], atol=1e-8)
    # the best point is the lowest trial loss seen
    assert float(st.best_f) == pytest.approx(np.nanmin([float(i["f"]) for i in infos]), rel=1e-14)


def test_rank_deficient_linear_problem_reaches_the_least_squares_minimum():
    A = jnp.asarray([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [1.0, 1.0]])  # column 2 = column 1: rank 1
    b = jnp.asarray([1.0, 2.5, 2.5, 0.5])
    opts = lm.LMOptions(n_data=4, max_step=100.0, capped=(False, False), se_tol=1e-7)
    st, _ = _solve(lambda z: A @ z - b, [3.0, -1.0], opts)
    x_ls, res, rank, _ = np.linalg.lstsq(np.asarray(A), np.asarray(b), rcond=None)
    assert rank == 1
    assert int(st.code) in (lm.CONVERGED, lm.CONVERGED_FTOL, lm.STALLED)
    assert np.all(np.isfinite(np.asarray(st.best_z)))
    f_ls = float(np.sum((np.asarray(A) @ x_ls - np.asarray(b)) ** 2) / 4)
    assert float(st.best_f) == pytest.approx(f_ls, rel=1e-9)
    # only the identifiable combination z0 + z1 is determined
    assert float(st.best_z[0] + st.best_z[1]) == pytest.approx(float(x_ls.sum()), rel=1e-6)  # se_tol: 1e-7 s.e.


def _with_hole(z):
    """exp(z) - e² (root 2): the first Gauss-Newton step from 0 overshoots to 6.4, into NaN territory (z > 4),
    and a start in (0.3, 0.6) is NaN too."""
    r = jnp.concatenate([jnp.exp(z) - np.exp(2.0), NOISE])
    return jnp.where((z[0] > 4.0) | ((z[0] > 0.3) & (z[0] < 0.6)), jnp.nan, r)


def test_nan_trial_is_rejected_and_the_best_point_kept():
    opts = lm.LMOptions(n_data=4, max_step=100.0, capped=(False,), se_tol=1e-8)
    st, infos = _solve(_with_hole, [-1.0], opts)
    finite = [bool(i["finite"]) for i in infos]
    assert not all(finite), "the path never met the NaN region: the test does not test anything"
    assert not finite[1] and not bool(infos[1]["accepted"])  # the first step lands in the NaN region
    assert int(st.code) == lm.CONVERGED
    assert float(st.best_z[0]) == pytest.approx(2.0, abs=1e-7)
    assert np.isfinite(float(st.best_f))


def test_nan_start_gives_the_nonfinite_code():
    opts = lm.LMOptions(n_data=4, max_step=0.5, capped=(True,))
    st, infos = _solve(_with_hole, [0.45], opts)
    assert int(st.code) == lm.NONFINITE and len(infos) == 1
    st2, _ = jax.jit(lambda s: lm.lm_update(lambda z: (_with_hole(z), jax.jacfwd(_with_hole)(z)), s, opts))(st)
    np.testing.assert_array_equal(np.asarray(st2.z_try), np.asarray(st.z_try))  # a finished state stays put


def test_damped_step_matches_lstsq_on_random_problems():
    rng = np.random.default_rng(3)
    for _ in range(5):
        J = rng.normal(size=(12, 4)) * np.array([1.0, 1e-3, 10.0, 1.0])
        r = rng.normal(size=12)
        D = np.linalg.norm(J, axis=0)
        lam = 10 ** rng.uniform(-6, 1)
        ref = np.linalg.lstsq(np.vstack([J, np.sqrt(lam) * np.diag(D)]), -np.concatenate([r, np.zeros(4)]),
                              rcond=None)[0]
        np.testing.assert_allclose(np.asarray(lm.damped_step(jnp.asarray(J), jnp.asarray(r), lam, jnp.asarray(D))),
                                   ref, rtol=1e-10, atol=1e-12)
