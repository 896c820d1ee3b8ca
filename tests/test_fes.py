"""FES: spatial recruitment e_as(i, p) (threshold, saturation) and temporal recruitment e_at, eq. (11).

e_at is integrated exactly over pulses (``wristjax.fes.temporal_step``): the result must not
depend on dt, must equal an independent event-by-event solution, and its periodic mean must
match ``temporal_mean_steady``: ≈ 1 at 40 Hz and 0.3-0.5 at 10 Hz (dossier §8, MODEL.md §3).
"""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wristjax import fes

PW = 250e-6  # s


@pytest.fixture(scope="module")
def mp(p3):
    m = p3.muscles
    return {k: float(getattr(m, k)[0]) for k in ("i_rh", "p_ch", "x_mid", "x_slope", "k_ea_rise", "T_ea_rise",
                                                  "T_ea_fall")}


def test_threshold_current_strength_duration(mp):
    p = np.array([50e-6, 100e-6, 250e-6, 500e-6, 1e-3])
    ith = np.asarray(fes.threshold_current(p, mp["i_rh"], mp["p_ch"]))
    np.testing.assert_allclose(ith, mp["i_rh"] * (1 + mp["p_ch"] / p), rtol=1e-14)
    assert np.all(np.diff(ith) < 0) and ith[-1] > mp["i_rh"]  # longer pulses need less current, > rheobase


def test_spatial_recruitment_threshold_and_saturation(mp):
    e_as = partial(fes.spatial_recruitment, i_rh=mp["i_rh"], p_ch=mp["p_ch"], x_mid=mp["x_mid"],
                   x_slope=mp["x_slope"])
    for p in (100e-6, 250e-6, 400e-6):
        ith = float(fes.threshold_current(p, mp["i_rh"], mp["p_ch"]))
        below = np.asarray(e_as(np.linspace(0.0, ith, 20), p))
        assert np.all(below == 0.0)  # nothing recruited at or below threshold
        assert float(e_as(ith * 1.01, p)) > 0.0
        assert float(e_as(ith * 1.75, p)) == pytest.approx(
            (0.5 - 1 / (1 + np.exp(0.75 / mp["x_slope"]))) / (1 - 1 / (1 + np.exp(0.75 / mp["x_slope"]))), rel=1e-12)
        assert 0.97 < float(e_as(2.5 * ith, p)) < 0.99  # ≈ 98 % at x = 2.5
        assert float(e_as(10 * ith, p)) == pytest.approx(1.0, abs=1e-6)
        grid = np.asarray(e_as(np.linspace(ith, 4 * ith, 400), p))
        assert np.all(np.diff(grid) >= 0) and np.all((grid >= 0) & (grid <= 1))
    # 12 mA threshold at 250 us (MODEL.md §3)
    assert float(e_as(0.0119, 250e-6)) == 0.0 and float(e_as(0.0121, 250e-6)) > 0.0


@partial(jax.jit, static_argnums=(0, 1, 2))
def _scan_e_at(dt, n_steps, n_pulses, freq, k, Tr, Tf):
    def step(c, _):
        e, ph = c
        e1, mean, ph1 = fes.temporal_step(e, ph, dt, freq, PW, jnp.asarray(True), k, Tr, Tf, n_pulses)
        return (e1, ph1), (e1, mean)

    (_, _), (e, mean) = jax.lax.scan(step, (jnp.zeros(()), jnp.zeros(())), None, length=n_steps)
    return e, mean


def _exact_events(t_end, freq, k, Tr, Tf, t_obs):
    """Independent event-by-event solution of eq. (11) for a pulse train starting at t = 0."""
    out = np.empty(len(t_obs))
    e, t = 0.0, 0.0
    onsets = np.arange(0.0, t_end + 1.0 / freq, 1.0 / freq)
    segs = []  # (t_start, t_end, kind, e_start)
    for n, t_on in enumerate(onsets):
        segs.append((t_on, t_on + PW, "on", e))
        e = k + (e - k) * np.exp(-PW / Tr)
        t_next = onsets[n + 1] if n + 1 < len(onsets) else t_end + 1.0
        segs.append((t_on + PW, t_next, "off", e))
        e = e * np.exp(-(t_next - t_on - PW) / Tf)
    for i, t in enumerate(t_obs):
        for a, b, kind, e0 in segs:
            if a <= t < b or (t == b and kind == "off"):
                out[i] = k + (e0 - k) * np.exp(-(t - a) / Tr) if kind == "on" else e0 * np.exp(-(t - a) / Tf)
                break
    return out


@pytest.mark.parametrize("freq", [10.0, 40.0, 33.0])
def test_e_at_exact_and_independent_of_dt(mp, freq):
    k, Tr, Tf = mp["k_ea_rise"], mp["T_ea_rise"], mp["T_ea_fall"]
    T_end = 0.5
    res = {}
    for dt in (1e-3, 2e-4, 1e-4, 5e-5):
        n = int(round(T_end / dt))
        npul = int(np.ceil(dt * 200.0)) + 1
        e, mean = _scan_e_at(dt, n, npul, freq, k, Tr, Tf)
        stride = int(round(1e-3 / dt))
        res[dt] = (np.asarray(e)[stride - 1::stride], np.asarray(mean).reshape(-1, stride).mean(axis=1))
    t_obs = np.arange(1, int(round(T_end / 1e-3)) + 1) * 1e-3
    exact = _exact_events(T_end, freq, k, Tr, Tf, t_obs)
    for dt, (e, mean) in res.items():
        np.testing.assert_allclose(e, exact, atol=1e-9, err_msg=f"dt={dt}")  # same values at common times
        np.testing.assert_allclose(mean, res[5e-5][1], atol=1e-9, err_msg=f"dt={dt}")  # same 1 ms averages
    assert exact.max() > 0.5  # pulses really act


def test_e_at_periodic_mean_matches_closed_form(mp):
    k, Tr, Tf = mp["k_ea_rise"], mp["T_ea_rise"], mp["T_ea_fall"]
    for freq, lo, hi in ((40.0, 0.95, 1.05), (10.0, 0.3, 0.5)):
        closed = float(fes.temporal_mean_steady(freq, PW, k, Tr, Tf))
        assert lo <= closed <= hi, (freq, closed)
        dt = 1e-4
        n_period = int(round(1 / freq / dt))
        n = n_period * int(round(2.0 * freq))  # 2 s: periodic steady state reached (T_fall = 40 ms)
        _, mean = _scan_e_at(dt, n, 3, freq, k, Tr, Tf)
        sim = float(np.mean(np.asarray(mean)[-n_period:]))
        assert sim == pytest.approx(closed, rel=1e-9)
    # documented design point: 1.00 at 40 Hz, 0.35 at 10 Hz
    assert float(fes.temporal_mean_steady(40.0, PW, k, Tr, Tf)) == pytest.approx(1.00, abs=0.005)
    assert float(fes.temporal_mean_steady(10.0, PW, k, Tr, Tf)) == pytest.approx(0.35, abs=0.005)
    # the frequency response rises monotonically with frequency
    f = np.array([5.0, 10.0, 20.0, 30.0, 40.0, 60.0])
    m = np.asarray(fes.temporal_mean_steady(f, PW, k, Tr, Tf))
    assert np.all(np.diff(m) > 0)


def test_no_pulses_when_inactive(mp):
    e, mean, ph = fes.temporal_step(jnp.asarray(0.5), jnp.asarray(0.3), 1e-3, 40.0, PW, jnp.asarray(False),
                                    mp["k_ea_rise"], mp["T_ea_rise"], mp["T_ea_fall"], 3)
    assert float(e) == pytest.approx(0.5 * np.exp(-1e-3 / mp["T_ea_fall"]), rel=1e-13)
    assert float(ph) == pytest.approx(0.34, abs=1e-12)  # the phase keeps running
