"""One global-sensitivity run and the zero-torque curve (issue 7, workloads list).

* ``wristjax.sensitivity.global_sensitivity``: Sobol indices of k_c along C0 over the
  dossier ranges; N (k + 2) model evaluations in one vmapped call (N = 32 quick, 256
  full).  Compile and run reported apart (the run includes the bootstrap).
* The zero-torque curve: ``wristjax.statics.zero_torque_curve(params, n=201)`` when
  it exists, else ``wristjax.sensitivity.zero_torque_points`` on 201 arc lengths.
"""

from __future__ import annotations

import time

import numpy as np


def run(quick: bool = True) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from wristjax.backend import prepare_cpu_backend  # noqa: PLC0415

    prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)
    import wristjax as wj
    from wristjax import sensitivity as S

    from ._timing import time_jax, time_python

    params = wj.default_params()
    timings, checks, notes = {}, {}, []

    # ---- zero-torque curve ----
    try:
        from wristjax import statics as E

        zt = getattr(E, "zero_torque_curve", None)
        if zt is not None:
            fz = jax.jit(lambda p: zt(p, 201))
            tz = time_jax(fz, params, repeats=3)
            out = tz["out"]
            checks["zero_torque_max_residual_Nm"] = float(np.nanmax(np.asarray(out.residual)))
            note = "equilibrium.zero_torque_curve(n=201)"
        else:
            u = np.linspace(0.0, 1.0, 201)
            t0 = time.perf_counter()
            S.zero_torque_points(params, u)  # returns numpy; jitted inside
            first = time.perf_counter() - t0
            tz = time_python(S.zero_torque_points, params, u, repeats=3)
            tz["compile_s"] = first
            note = "sensitivity.zero_torque_points(201 arc lengths) (equilibrium.zero_torque_curve not available)"
        timings["zero_torque_curve_201"] = dict(compile_s=tz["compile_s"], run_s=tz["run_s"], n=201,
                                                per_item_s=tz["run_s"] / 201, repeats=3, note=note)
    except Exception as exc:  # noqa: BLE001
        notes.append(f"zero-torque curve failed: {type(exc).__name__}: {exc}")

    # ---- global sensitivity ----
    n_base = 32 if quick else 256
    k = len(S.STATIC_GLOBAL_NAMES)
    runs = []
    t0 = time.perf_counter()  # global_sensitivity returns numpy (jitted inside): first call includes compilation
    res = S.global_sensitivity(params, n_base=n_base, n_boot=50 if quick else 200)
    first = time.perf_counter() - t0
    for _ in range(2):
        t0 = time.perf_counter()
        res = S.global_sensitivity(params, n_base=n_base, n_boot=50 if quick else 200)
        runs.append(time.perf_counter() - t0)
    n_eval = n_base * (k + 2)
    timings[f"global_sensitivity_N{n_base}"] = dict(compile_s=first, run_s=float(np.median(runs)), n=n_eval,
                                                    per_item_s=float(np.median(runs)) / n_eval, repeats=2,
                                                    note=f"Sobol indices of k_c on C0, k = {k} parameters, "
                                                         f"{n_eval} model evaluations; compile_s = first call")
    try:
        checks["global_sensitivity_outputs"] = len(res.outputs)
    except Exception:  # noqa: BLE001
        pass
    return dict(timings=timings, checks=checks, notes=notes)
