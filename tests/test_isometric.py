"""Isometric strength at full activation vs the measured range (dossier §10, MODEL.md §8).

At a fixed wrist angle every muscle is at steady state with e_a = 1 and u_h = 0
(``wristjax.model.muscle_steady_states``).  Flexion moment M_mtf = Σ_flexors F r,
extension moment M_mte = -Σ_extensors F r.  Measured (Delp et al. 1996, 10 males):
peak flexion 12.2 ± 3.7 N·m (range 5.2-18.7, peak at 40° flexion), peak extension
7.1 ± 2.1 N·m (range 3.4-9.4, roughly constant from 30° flexion to 70° extension).
The 5-muscle set (FCR + FCU vs ECRL + ECRB + ECU) is compared with that range; the
paper's 3-muscle set is reported beside it (weaker in flexion by design: FCR alone
≈ 3.9 N·m at θ = 0, fibres short at l_m ≈ 0.7).  Muscles are NOT tuned to the data.

Run ``python tests/test_isometric.py`` to print the table quoted in README
("## Isometric strength").
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.model import flexor_extensor_moments, muscle_steady_states  # noqa: E402

FLEX_RANGE = (5.2, 18.7)
EXT_RANGE = (3.4, 9.4)
ANGLES_DEG = np.arange(-70.0, 71.0, 10.0)


def isometric(params, theta_deg):
    """(M_mtf, M_mte, per-muscle moments, steady-state dict) at full activation; θ in degrees (array)."""
    M = params.n_muscles
    th = jnp.deg2rad(jnp.asarray(theta_deg, dtype=jnp.float64))

    def one(t):
        ss = muscle_steady_states(params, t, jnp.ones(M), jnp.zeros(M))
        fl, ex = flexor_extensor_moments(params, ss["moment"])
        return fl, ex, ss

    return jax.jit(jax.vmap(one))(th)


@pytest.fixture(scope="module")
def curves(p3, p5):
    return {n: isometric(p, ANGLES_DEG) for n, p in (("3", p3), ("5", p5))}


def test_steady_states_are_converged(curves):
    for _fl, _ex, ss in curves.values():
        assert np.max(np.abs(np.asarray(ss["residual"]))) < 1e-10
        assert np.all(np.asarray(ss["a"]) == 1.0)  # full activation
        assert np.all(np.asarray(ss["F"]) > 0)


def test_five_muscle_moments_in_measured_range_at_neutral(curves):
    fl, ex, _ = curves["5"]
    i0 = int(np.where(ANGLES_DEG == 0)[0][0])
    assert FLEX_RANGE[0] <= float(fl[i0]) <= FLEX_RANGE[1]
    assert EXT_RANGE[0] <= float(ex[i0]) <= EXT_RANGE[1]


def test_five_muscle_peak_moments_in_measured_range(curves):
    fl, ex, _ = curves["5"]
    assert FLEX_RANGE[0] <= float(np.max(fl)) <= FLEX_RANGE[1]
    assert EXT_RANGE[0] <= float(np.max(ex)) <= EXT_RANGE[1]
    # extension is "roughly constant from 30° flexion to 70° extension" in the data; the model stays in
    # range from 30° flexion to 60° extension and falls just below it at 70° extension (3.28 N·m)
    sel = (ANGLES_DEG >= -60) & (ANGLES_DEG <= 30)
    assert np.all((np.asarray(ex)[sel] >= EXT_RANGE[0]) & (np.asarray(ex)[sel] <= EXT_RANGE[1]))


def test_five_muscle_flexion_at_measured_peak_angle_is_below_range(curves):
    """Documented shortfall (not tuned away): at 40° flexion, where the measured flexion moment peaks, the
    MoBL flexor fibres are very short (FCU l_m ≈ 0.36) and the model gives ≈ 3.4 N·m, below 5.2 N·m; the
    model's flexion peak lies in extension instead (≈ 8.8 N·m at -57°)."""
    fl, _, ss = curves["5"]
    i40 = int(np.where(ANGLES_DEG == 40)[0][0])
    assert 3.0 < float(fl[i40]) < FLEX_RANGE[0]
    assert float(ss["l_m"][i40, 1]) < 0.4
    assert ANGLES_DEG[int(np.argmax(fl))] < 0


def test_three_muscle_numbers_as_expected(curves, p3):
    fl, ex, ss = curves["3"]
    i0 = int(np.where(ANGLES_DEG == 0)[0][0])
    assert float(fl[i0]) == pytest.approx(3.9, abs=0.1)  # MODEL.md §8: FCR alone ≈ 3.9 N·m at θ = 0
    assert float(ss["l_m"][i0, 0]) == pytest.approx(0.7, abs=0.02)  # FCR fibres short
    assert EXT_RANGE[0] <= float(ex[i0]) <= EXT_RANGE[1]
    # the shared muscles give the same moments in both sets (one muscle model, no coupling)
    fl5, ex5, ss5 = curves["5"]
    np.testing.assert_allclose(ss["moment"][:, 0], ss5["moment"][:, 0], rtol=1e-12)


def test_moment_is_force_times_derived_moment_arm(curves, p5):
    _, _, ss = curves["5"]
    th = np.deg2rad(ANGLES_DEG)
    for i in range(5):
        r = np.asarray(wj.geometry.moment_arm(jnp.asarray(th), p5.muscles.lmt_coef[i]))
        np.testing.assert_allclose(np.asarray(ss["moment"][:, i]), np.asarray(ss["F"][:, i]) * r, rtol=1e-12)


def _table():
    p3, p5 = wj.default_params(("FCR", "ECRL", "ECRB")), wj.default_params(("FCR", "FCU", "ECRL", "ECRB", "ECU"))
    angles = np.array([-60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0])
    f3, e3, _ = isometric(p3, angles)
    f5, e5, s5 = isometric(p5, angles)
    fine = np.linspace(-70, 70, 281)
    ff5, fe5, _ = isometric(p5, fine)
    ff3, fe3, _ = isometric(p3, fine)
    print("| θ (deg) | " + " | ".join(f"{a:+.0f}" for a in angles) + " |")
    print("|---|" + "---|" * len(angles))
    print("| 5-muscle flexion M_mtf (N·m) | " + " | ".join(f"{v:.2f}" for v in np.asarray(f5)) + " |")
    print("| 5-muscle extension M_mte (N·m) | " + " | ".join(f"{v:.2f}" for v in np.asarray(e5)) + " |")
    print("| 3-muscle flexion (FCR) (N·m) | " + " | ".join(f"{v:.2f}" for v in np.asarray(f3)) + " |")
    print("| 3-muscle extension (ECRL+ECRB) (N·m) | " + " | ".join(f"{v:.2f}" for v in np.asarray(e3)) + " |")
    for n, ff, fe in (("5", ff5, fe5), ("3", ff3, fe3)):
        i, j = int(np.argmax(ff)), int(np.argmax(fe))
        print(f"{n}-muscle peak flexion {float(ff[i]):.2f} N·m at {fine[i]:+.1f}°, "
              f"peak extension {float(fe[j]):.2f} N·m at {fine[j]:+.1f}°")
    names = p5.names
    i0 = 3
    print("per-muscle moment at θ = 0 (N·m): " + ", ".join(
        f"{n} {float(s5['moment'][i0, k]):+.2f} (l_m {float(s5['l_m'][i0, k]):.2f})" for k, n in enumerate(names)))


if __name__ == "__main__":
    _table()
