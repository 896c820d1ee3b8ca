"""How close the map workload runs to the CPU's limit, and float32 against float64 (issue 7, items 5-6).

1. **Flops.**  The equilibrium + stiffness map (``wristjax.statics.equilibrium_map``)
   is lowered and compiled; XLA's ``cost_analysis()`` gives its flop count.  XLA's
   HloCostAnalysis counts the body of a ``while`` loop ONCE, whatever its trip count,
   and the map is mostly loops (root solvers with fixed iteration counts), so the
   suite also counts flops itself from the optimised HLO text (:func:`hlo_flops`):
   elementwise arithmetic = 1 flop per element, transcendentals separately, ``dot``
   = 2·M·N·K, reductions = 1 per input element, ``while`` bodies multiplied by XLA's
   ``known_trip_count``.  On a loop-free function the two counts are compared (check
   ``hlo_counter_vs_xla_loop_free``).  Achieved flop/s = counted flops / median run
   time; fraction of peak against :func:`cpu_peak_flops` (its docstring says which
   peak is assumed and why).
2. **Hot path, before / after.**  Before: the grid as a plain ``vmap`` of
   ``wristjax.statics.release_equilibrium`` (each point scans its own net-moment
   curve, 49 full steady-state evaluations per point) plus the stiffness by
   ``jax.grad``; after: ``equilibrium_map``, whose release scan uses the separability
   of the net moment (each muscle sees only its channel, so the scan needs M·n
   steady-state curves instead of n²).  Both timed and flop-counted here; the same
   θ* within 1e-8 rad is checked.
3. **Precision.**  float32 against float64 (parameters built with
   ``default_params(dtype=...)``, inputs cast) for the map and for a tremor batch:
   speed ratio and the largest differences in θ*, k_c and θ(t).
"""

from __future__ import annotations

import math
import re
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"

_ELEMENTWISE = {"add", "subtract", "multiply", "divide", "maximum", "minimum", "negate", "abs", "compare",
                "select", "clamp", "floor", "ceil", "round-nearest-afz", "round-nearest-even", "sign", "remainder",
                "and", "or", "not", "xor", "is-finite", "atan2"}
_TRANSCENDENTAL = {"exponential", "exponential-minus-one", "log", "log-plus-one", "power", "sqrt", "rsqrt", "cbrt",
                   "tanh", "sine", "cosine", "tan", "logistic", "erf"}
_SHAPE_RE = re.compile(r"\b(?:f16|bf16|f32|f64|s8|s16|s32|s64|u8|u16|u32|u64|pred|c64|c128)\[([0-9,]*)\]")


def _elements(type_str: str) -> int:
    """Number of elements of the (first array of the) result type string."""
    m = _SHAPE_RE.search(type_str)
    if not m:
        return 1
    dims = [int(d) for d in m.group(1).split(",") if d]
    return int(np.prod(dims)) if dims else 1


def _parse_hlo(text: str):
    comps, entry, cur = {}, None, None
    for line in text.splitlines():
        s = line.strip()
        if cur is None:
            m = re.match(r"^(ENTRY\s+)?%?([\w.\-]+)\s*(\(.*\))?\s*->.*\{$", s)
            if m:
                cur = m.group(2)
                comps[cur] = []
                if m.group(1):
                    entry = cur
            continue
        if s == "}":
            cur = None
            continue
        m = re.match(r"^(?:ROOT\s+)?%?[\w.\-]+\s*=\s*(.+?)\s+([\w\-]+)\((.*)$", s)
        if m:
            comps[cur].append((m.group(2), m.group(1), m.group(3), s))
    return comps, entry


def hlo_flops(text: str) -> dict:
    """Flops and transcendentals of an optimised HLO module, with while-loop trip counts applied.

    Returns dict(flops, transcendentals, unknown_trip_loops) where flops counts elementwise
    arithmetic (1 per element), ``dot`` (2·M·N·K from the operand shapes), ``reduce`` and
    ``reduce-window`` (1 per input element); transcendentals (exp, log, pow, ...) are counted separately, as XLA does.
    """
    comps, entry = _parse_hlo(text)
    memo = {}
    unknown = [0]
    shapes = {}
    for _name, instrs in comps.items():
        for _op, typ, _rest, full in instrs:
            nm = re.match(r"^(?:ROOT\s+)?%?([\w.\-]+)\s*=", full)
            if nm:
                shapes[nm.group(1)] = typ

    def cost(name):
        if name in memo:
            return memo[name]
        memo[name] = (0.0, 0.0)
        f = t = 0.0
        for op, typ, rest, full in comps.get(name, []):
            n = _elements(typ)
            if op in _ELEMENTWISE:
                f += n
            elif op in _TRANSCENDENTAL:
                t += n
            elif op == "dot":
                ops = re.findall(r"%([\w.\-]+)", rest)
                k = 1
                mm = re.search(r"lhs_contracting_dims=\{([0-9,]*)\}", full)
                if ops and mm and ops[0] in shapes:
                    dims = _SHAPE_RE.search(shapes[ops[0]])
                    if dims:
                        dl = [int(d) for d in dims.group(1).split(",") if d]
                        for c in mm.group(1).split(","):
                            if c:
                                k *= dl[int(c)]
                f += 2.0 * n * k
            elif op in ("reduce", "reduce-window"):  # (a tree reduction's first level is a reduce-window)
                ops = re.findall(r"%([\w.\-]+)", rest)
                if ops and ops[0] in shapes:
                    f += _elements(shapes[ops[0]])
            elif op == "while":
                body = re.search(r"body=%?([\w.\-]+)", full)
                cond = re.search(r"condition=%?([\w.\-]+)", full)
                trip = re.search(r'"known_trip_count":\{"n":"(\d+)"', full)
                nt = int(trip.group(1)) if trip else 1
                if not trip:
                    unknown[0] += 1
                for c in (body, cond):
                    if c:
                        cf, ct = cost(c.group(1))
                        f += nt * cf
                        t += nt * ct
            elif op in ("fusion", "call", "async-start"):
                c = re.search(r"(?:calls|to_apply)=%?([\w.\-]+)", full)
                if c:
                    cf, ct = cost(c.group(1))
                    f += cf
                    t += ct
            elif op == "conditional":
                br = re.search(r"branch_computations=\{([^}]*)\}", full)
                if br:
                    cs = [cost(b.strip().lstrip("%")) for b in br.group(1).split(",")]
                    f += max(c[0] for c in cs)
                    t += max(c[1] for c in cs)
        memo[name] = (f, t)
        return memo[name]

    f, t = cost(entry)
    return dict(flops=f, transcendentals=t, unknown_trip_loops=unknown[0])


def cpu_peak_flops(dtype_bits: int = 64) -> dict:
    """Assumed peak floating-point rate of this CPU (all cores), with the reasoning.

    peak = cores × clock × flops/cycle/core.  Cores = ``os.cpu_count()`` (the cores this
    process may use), clock = the ``cpu MHz`` of /proc/cpuinfo (no turbo assumed),
    flops/cycle from the micro-architecture: AMD family 23 models < 0x30 (Zen 1: two
    128-bit FMA pipes) 8 DP / 16 SP; AMD Zen 2+ and Intel AVX2+FMA (two 256-bit FMA) 16 DP /
    32 SP; AVX-512 32 DP / 64 SP; otherwise SSE2 4 DP / 8 SP.  It is the FMA peak: code
    without FMAs, with divides or transcendentals, cannot reach it.
    """
    import os

    info = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if ":" in line:
                k, v = (x.strip() for x in line.split(":", 1))
                info.setdefault(k, v)
    except OSError:
        pass
    cores = os.cpu_count() or 1
    mhz = float(info.get("cpu MHz", "2000") or 2000)
    flags = set(info.get("flags", "").split())
    vendor, fam = info.get("vendor_id", ""), int(info.get("cpu family", "0") or 0)
    model = int(info.get("model", "0") or 0)
    if "avx512f" in flags:
        dp, why = 32, "AVX-512 with two FMA units"
    elif vendor == "AuthenticAMD" and fam == 23 and model < 0x30 and "avx2" in flags:
        dp, why = 8, "AMD Zen 1 (family 23, model < 0x30): AVX2 split into two 128-bit FMA pipes"
    elif "avx2" in flags and "fma" in flags:
        dp, why = 16, "AVX2 with two 256-bit FMA units"
    else:
        dp, why = 4, "SSE2"
    per_cycle = dp if dtype_bits == 64 else 2 * dp
    peak = cores * mhz * 1e6 * per_cycle
    return dict(peak_flops=peak, cores=cores, ghz=mhz / 1e3, flops_per_cycle=per_cycle,
                reason=f"{cores} cores x {mhz / 1e3:.2f} GHz x {per_cycle} flop/cycle ({why}; "
                       f"{'double' if dtype_bits == 64 else 'single'} precision FMA peak, no turbo)")


def _xla_cost(compiled) -> dict:
    ca = compiled.cost_analysis()
    if isinstance(ca, (list, tuple)):
        ca = ca[0] if ca else {}
    return dict(ca or {})


def _cast_inputs(inputs, dtype):
    import jax
    import jax.numpy as jnp

    return jax.tree.map(lambda x: x.astype(dtype) if jnp.issubdtype(jnp.result_type(x), jnp.floating) else x,
                        inputs)


def run(quick: bool = True) -> dict:
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    from wristjax.backend import prepare_cpu_backend  # noqa: PLC0415

    prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)
    import wristjax as wj
    from wristjax.model import channel_to_muscles, net_moment_static
    from wristjax.statics import release_equilibrium

    from wristjax.dynamics import delay_steps

    from wristjax.statics import equilibrium_map

    from ._shared import map_fn
    from ._timing import time_jax

    timings, ratios, checks, notes = {}, {}, {}, []
    p64 = wj.default_params(dtype=jnp.float64)
    p32 = wj.default_params(dtype=jnp.float32)
    n = 51 if quick else 101
    reps = 3 if quick else 5

    # ---------------- 1. flops of the map workload ----------------
    fmap = map_fn(n)
    t0 = time.perf_counter()
    compiled = fmap.lower(p64).compile()
    compile_map = time.perf_counter() - t0
    xla = _xla_cost(compiled)
    mine = hlo_flops(compiled.as_text())
    t_map = time_jax(compiled, p64, repeats=reps)
    t_map["compile_s"] = compile_map
    if compile_map < 0.5:  # JAX reuses an executable compiled earlier in this process (e.g. by bench_reference)
        notes.append(f"map_{n}x{n}_f64 compile time is a cache hit ({compile_map:.3g} s): the same map was "
                     "compiled earlier in this process; see that module's compile time")
    eq64 = t_map["out"]
    th_map = np.asarray(eq64.theta)
    peak = cpu_peak_flops(64)
    achieved = mine["flops"] / t_map["run_s"]
    timings[f"map_{n}x{n}_f64"] = dict(compile_s=t_map["compile_s"], run_s=t_map["run_s"], n=n * n,
                                       per_item_s=t_map["run_s"] / n ** 2, repeats=reps,
                                       note="equilibrium_map, full model, implicit stiffness")
    checks.update({
        "map_flops_xla_cost_analysis": float(xla.get("flops", float("nan"))),
        "map_transcendentals_xla_cost_analysis": float(xla.get("transcendentals", float("nan"))),
        "map_bytes_accessed_xla": float(xla.get("bytes accessed", float("nan"))),
        "map_flops_hlo_count_with_trip_counts": mine["flops"],
        "map_transcendentals_hlo_count": mine["transcendentals"],
        "map_while_loops_without_known_trip_count": mine["unknown_trip_loops"],
        "map_flops_per_point": mine["flops"] / n ** 2,
        "map_achieved_gflops": achieved / 1e9,
        "map_achieved_gflops_incl_transcendentals": (mine["flops"] + mine["transcendentals"]) / t_map["run_s"] / 1e9,
        "cpu_peak_gflops_f64_assumed": peak["peak_flops"] / 1e9,
        "map_fraction_of_peak": achieved / peak["peak_flops"],
    })
    notes.append("assumed peak: " + peak["reason"])
    notes.append("XLA cost_analysis counts each while-loop body once; the HLO count multiplies by known trip "
                 "counts (loops without one are counted once, see map_while_loops_without_known_trip_count)")

    # validate the counter on a loop-free function (steady-state free: just curves)
    def loop_free(x):
        return jnp.sum(jnp.exp(-((x - 1.1) / 0.45) ** 2) * (x * 3.0 + 1.0) / (x + 2.0))

    c_lf = jax.jit(loop_free).lower(jnp.linspace(0.5, 1.5, 10000)).compile()
    lf_x, lf_m = _xla_cost(c_lf).get("flops", float("nan")), hlo_flops(c_lf.as_text())["flops"]
    checks["hlo_counter_vs_xla_loop_free"] = float(lf_m / lf_x) if lf_x else float("nan")

    # ---------------- 2. hot path before / after ----------------
    try:
        lv = jnp.linspace(0.0, 1.0, n)
        EF, EE = jnp.meshgrid(lv, lv, indexing="ij")

        def naive(p):
            def one(a, b):
                e = channel_to_muscles(p, jnp.stack([a, b]))
                u = jnp.zeros(p.n_muscles)
                th, res, st = release_equilibrium(p, e, u)
                k = -jax.grad(lambda t: net_moment_static(p, t, e, u))(th)
                return th, k, st

            return jax.vmap(one)(EF.reshape(-1), EE.reshape(-1))

        t0 = time.perf_counter()
        c_naive = jax.jit(naive).lower(p64).compile()
        compile_naive = time.perf_counter() - t0
        f_naive = hlo_flops(c_naive.as_text())
        t_naive = time_jax(c_naive, p64, repeats=reps)
        t_naive["compile_s"] = compile_naive
        th_naive = np.asarray(t_naive["out"][0]).reshape(n, n)
        timings[f"map_{n}x{n}_before_vmap_release"] = dict(
            compile_s=t_naive["compile_s"], run_s=t_naive["run_s"], n=n * n, per_item_s=t_naive["run_s"] / n ** 2,
            repeats=reps, note="before: vmap(release_equilibrium) + grad stiffness")
        ratios["map_before_over_after_time"] = t_naive["run_s"] / t_map["run_s"]
        checks["map_before_flops_hlo_count"] = f_naive["flops"]
        checks["map_before_over_after_flops"] = f_naive["flops"] / mine["flops"]
        ok = np.asarray(eq64.status) == 0
        checks["map_before_vs_after_max_abs_theta_diff_rad"] = float(np.max(np.abs(th_naive - th_map)[ok])) if ok.any() \
            else float("nan")
        # fewer polish iterations: what the default n_polish = 3 buys
        fp2 = jax.jit(lambda p: equilibrium_map(p, n, n_polish=2))
        t_p2 = time_jax(fp2, p64, repeats=reps)
        eqp2 = t_p2["out"]
        timings[f"map_{n}x{n}_n_polish_2"] = dict(compile_s=t_p2["compile_s"], run_s=t_p2["run_s"], n=n * n,
                                                  per_item_s=t_p2["run_s"] / n ** 2, repeats=reps,
                                                  note="equilibrium_map(n_polish=2) instead of the default 3")
        ratios["map_n_polish_3_over_2_time"] = t_map["run_s"] / t_p2["run_s"]
        checks["map_n_polish_2_max_abs_theta_diff_rad"] = float(np.max(np.abs(np.asarray(eqp2.theta) - th_map)[ok]))
        checks["map_n_polish_2_max_residual_Nm"] = float(np.max(np.asarray(eqp2.residual)[ok]))
        checks["map_n_polish_2_status_mismatches"] = int(np.sum(np.asarray(eqp2.status) != np.asarray(eq64.status)))
    except Exception as exc:  # noqa: BLE001  (keep the other sections)
        notes.append(f"hot path before/after failed: {type(exc).__name__}: {exc}")

    # ---------------- 3. precision: maps ----------------
    try:
        t32 = time_jax(fmap, p32, repeats=reps)
        eq32 = t32["out"]
        timings[f"map_{n}x{n}_f32"] = dict(compile_s=t32["compile_s"], run_s=t32["run_s"], n=n * n,
                                           per_item_s=t32["run_s"] / n ** 2, repeats=reps, note="float32 parameters")
        # compare wherever float64 converged (float32 cannot reach the default residual tolerance
        # tol = 1e-8 N·m, so its status flags are reported separately)
        both = np.asarray(eq64.status) == 0
        checks["map_f32_status_counts"] = {str(c): int(np.sum(np.asarray(eq32.status) == c)) for c in range(4)}
        checks["map_f32_max_residual_Nm"] = float(np.nanmax(np.asarray(eq32.residual)[both]))
        ratios["map_f64_over_f32_time"] = t_map["run_s"] / t32["run_s"]
        checks["map_f32_dtype"] = str(eq32.theta.dtype)
        checks["map_f32_vs_f64_max_abs_theta_rad"] = float(np.max(np.abs(np.asarray(eq32.theta, float) - th_map)[both]))
        checks["map_f32_vs_f64_max_abs_k_c_Nm_per_rad"] = float(
            np.max(np.abs(np.asarray(eq32.k_c, float) - np.asarray(eq64.k_c))[both]))
        checks["map_f32_vs_f64_max_rel_k_c"] = float(np.max(
            (np.abs(np.asarray(eq32.k_c, float) - np.asarray(eq64.k_c)) / np.maximum(np.abs(np.asarray(eq64.k_c)), 1e-3))[
                both]))
        checks["map_f32_vs_f64_status_mismatches"] = int(np.sum(np.asarray(eq32.status) != np.asarray(eq64.status)))
        checks["map_f32_any_nan"] = bool(np.isnan(np.asarray(eq32.theta)).any() or np.isnan(np.asarray(eq32.k_c)).any())
    except Exception as exc:  # noqa: BLE001  (keep the other sections)
        notes.append(f"float32 map failed: {type(exc).__name__}: {exc}")

    # ---------------- 3. precision: tremor batch ----------------
    try:
        B = 16 if quick else 256
        dur = 0.5 if quick else 2.0
        rng = np.random.default_rng(0)
        cof = rng.uniform(0.05, 0.5, B)
        coe = rng.uniform(0.05, 0.5, B)
        frq = rng.uniform(3.0, 12.0, B)
        ins = [wj.make_inputs(3, e_af=float(a), e_ae=float(b), M_e=wj.sinusoid(0.1, float(f)))
               for a, b, f in zip(cof, coe, frq)]
        batch64 = jax.tree.map(lambda *xs: jnp.stack(xs), *ins)
        batch32 = _cast_inputs(batch64, jnp.float32)

        nbuf = int(delay_steps(p64, 2e-4).max())

        def trem(p, inp):
            return jax.vmap(lambda i: wj.simulate(p, i, duration=dur, save_every=10, n_buffer=nbuf).theta)(inp)

        ftrem = jax.jit(trem)
        tt64 = time_jax(ftrem, p64, batch64, repeats=2)
        tt32 = time_jax(ftrem, p32, batch32, repeats=2)
        th64, th32 = np.asarray(tt64["out"]), np.asarray(tt32["out"])
        for nm, tt in (("f64", tt64), ("f32", tt32)):
            timings[f"tremor_batch_{B}_{nm}"] = dict(compile_s=tt["compile_s"], run_s=tt["run_s"], n=B,
                                                     per_item_s=tt["run_s"] / B, repeats=2,
                                                     note=f"{dur} s simulated each, dt = 0.2 ms, full model")
        ratios["tremor_f64_over_f32_time"] = tt64["run_s"] / tt32["run_s"]
        checks["tremor_f32_dtype"] = str(th32.dtype)
        checks["tremor_f32_vs_f64_max_abs_theta_rad"] = float(np.nanmax(np.abs(th32.astype(float) - th64)))
        checks["tremor_f32_any_nan"] = bool(np.isnan(th32).any())
        checks["tremor_theta_range_rad"] = float(np.ptp(th64))
    except Exception as exc:  # noqa: BLE001  (keep the other sections)
        notes.append(f"float32 tremor failed: {type(exc).__name__}: {exc}")

    return dict(timings=timings, ratios=ratios, checks=checks, notes=notes)


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(run(quick=True), indent=2, default=str))
