"""Timing helpers shared by the benchmark modules (see benchmarks/README.md, "Protocol")."""

from __future__ import annotations

import statistics
import time

import jax

__all__ = ["time_jax", "time_python"]


def time_jax(fn, *args, repeats: int = 5, warmup: int = 1):
    """Time a JAX callable: compile (first call) apart from run time.

    Args:
        fn: a callable returning JAX arrays (typically ``jax.jit``-ed).
        *args: its arguments.
        repeats: number of timed calls after warm-up; the median is reported.
        warmup: extra untimed calls after the first (compiling) one.

    Returns:
        dict(compile_s=first call incl. compilation [s], run_s=median [s], runs=[...], out=last output).
    """
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    for _ in range(warmup):
        out = jax.block_until_ready(fn(*args))
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - t0)
    return dict(compile_s=compile_s, run_s=statistics.median(runs), runs=runs, out=out)


def time_python(fn, *args, repeats: int = 1):
    """Median wall time [s] of ``repeats`` calls of a plain Python callable, and its last output."""
    runs, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn(*args)
        runs.append(time.perf_counter() - t0)
    return dict(run_s=statistics.median(runs), runs=runs, out=out)
