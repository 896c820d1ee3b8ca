"""Same-model baseline: wristjax against the NumPy/SciPy point-by-point implementation (issue 7, item 3).

The baseline is :mod:`benchmarks.reference_numpy` (independent implementation of the
same equations).  Two workloads, each checked to agree before it is timed:

* **Maps**: equilibrium angle (march + brentq) and k_c (central FD with re-settled
  muscles) per co-activation, on a seeded random subset of the 101×101 grid, against
  ``equilibrium_map(params, 101)`` (one compiled call, full model with reflex; the
  reference includes the static reflex too).  Reported per point.
* **Tremor**: one reflex-free full-model simulation (k_rfs = k_rfd = 0: the reference ODE
  has no delay line) under a 5 Hz tremor moment with ``solve_ivp`` (LSODA, rtol 1e-7),
  against a batch of wristjax simulations of the same model (RK4, dt = 0.2 ms), as
  throughput in simulated seconds per wall second; θ(t) of the first batch member is
  compared with the SciPy solution.
"""

from __future__ import annotations

import math
import time

import numpy as np


def run(quick: bool = True) -> dict:
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    import wristjax as wj

    from . import reference_numpy as R
    from ._shared import map_fn
    from ._timing import time_jax

    timings, ratios, checks, notes = {}, {}, {}, []
    params = wj.default_params()
    P = R.numpy_params(params)

    # ---------------- maps ----------------
    n = 101
    tj = time_jax(map_fn(n), params, repeats=3)
    eq = tj["out"]
    wj_pp = tj["run_s"] / n ** 2
    timings["wristjax_map_101"] = dict(compile_s=tj["compile_s"], run_s=tj["run_s"], n=n * n, per_item_s=wj_pp,
                                       repeats=3, note="equilibrium_map, full model, implicit stiffness")
    rng = np.random.default_rng(7)
    n_sub = 8 if quick else 40
    idx = rng.integers(0, n, size=(n_sub, 2))
    lv = np.linspace(0.0, 1.0, n)
    dth, dk = [], []
    names = {0: "converged", 1: "at_flexion_limit", 2: "at_extension_limit"}
    status_mismatch = 0
    t0 = time.perf_counter()
    for i, k in idx:
        th, st = R.equilibrium_np(lv[i], lv[k], P)
        kc = R.stiffness_fd_np(th, lv[i], lv[k], P)["k_c"]
        if names.get(int(eq.status[i, k])) != st:
            status_mismatch += 1
        dth.append(abs(th - float(eq.theta[i, k])))
        dk.append(abs(kc - float(eq.k_c[i, k])) / max(abs(float(eq.k_c[i, k])), 1e-3))
    sp_s = time.perf_counter() - t0
    sp_pp = sp_s / n_sub
    timings["scipy_map_points"] = dict(run_s=sp_s, n=n_sub, per_item_s=sp_pp, repeats=1,
                                       note="reference_numpy: equilibrium_np + stiffness_fd_np per point")
    ratios["maps_scipy_vs_wristjax_per_point"] = sp_pp / wj_pp
    checks["maps_max_abs_theta_diff_rad"] = float(max(dth))
    checks["maps_max_rel_k_c_diff"] = float(max(dk))
    checks["maps_status_mismatches"] = status_mismatch

    # ---------------- tremor ----------------
    p0 = params.replace(k_rfs=0.0, k_rfd=0.0)
    P0 = R.numpy_params(p0)
    dur = 0.5 if quick else 2.0
    B = 64 if quick else 1024
    A, f = 0.1, 5.0
    e_af, e_ae = 0.2, 0.3
    ins = wj.make_inputs(3, e_af=e_af, e_ae=e_ae, M_e=wj.sinusoid(A, f))
    save_every = 50
    t0 = time.perf_counter()
    sol = R.simulate_np(P0, R.InputsNP(e_af=e_af, e_ae=e_ae, M_e=lambda t: A * math.sin(2 * math.pi * f * t)), dur,
                        theta0=0.0, t_eval=np.arange(0, int(round(dur / 2e-4)) + 1, save_every) * 2e-4, rtol=1e-7,
                        atol=1e-10)
    sp_sim = time.perf_counter() - t0
    # batch: the same drive with amplitudes spread +-50 % (member 0 = the SciPy case)
    amps = A * np.concatenate([[1.0], np.linspace(0.5, 1.5, B - 1)])
    batch = jax.tree.map(lambda *xs: jnp.stack(xs),
                         *[wj.make_inputs(3, e_af=e_af, e_ae=e_ae, M_e=wj.sinusoid(float(a), f)) for a in amps])
    del ins
    fb = jax.jit(lambda p, b: jax.vmap(lambda i: wj.simulate(p, i, duration=dur, theta0=0.0, save_every=save_every,
                                                             n_buffer=143).theta)(b))
    tb = time_jax(fb, p0, batch, repeats=1 if not quick else 2)
    th_b = np.asarray(tb["out"])
    checks["tremor_max_abs_theta_diff_vs_solve_ivp_rad"] = float(np.max(np.abs(th_b[0] - sol.y[0])))
    checks["tremor_theta_amplitude_rad"] = float(np.ptp(sol.y[0]) / 2)
    thr_sp = dur / sp_sim
    thr_wj = B * dur / tb["run_s"]
    timings["scipy_tremor_1"] = dict(run_s=sp_sim, n=1, per_item_s=sp_sim, repeats=1,
                                     note=f"solve_ivp LSODA rtol 1e-7, {dur} s simulated, {sol.nfev} rhs calls")
    timings[f"wristjax_tremor_{B}"] = dict(compile_s=tb["compile_s"], run_s=tb["run_s"], n=B, per_item_s=tb["run_s"] / B,
                                          repeats=1 if not quick else 2,
                                          note=f"{dur} s simulated each, RK4 dt = 0.2 ms, reflex gains 0")
    ratios[f"tremor_{B}_throughput_wristjax_vs_scipy"] = thr_wj / thr_sp
    checks["tremor_scipy_simulated_s_per_wall_s"] = thr_sp
    checks["tremor_wristjax_simulated_s_per_wall_s"] = thr_wj
    notes.append("tremor baseline is reflex-free (the reference ODE has no delay line); wristjax runs the same "
                 "reflex-free model for a like-for-like comparison")
    return dict(timings=timings, ratios=ratios, checks=checks, notes=notes)
