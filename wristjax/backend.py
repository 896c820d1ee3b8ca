"""Guards against two bugs of XLA's CPU backend in jax/jaxlib 0.10.x, and a speed setting: :func:`prepare_cpu_backend`.

**1. Precision** (:func:`use_exact_cpu_fusions`).

Measured (``tests/test_backend.py``): on the CPU, a ``jax.vmap`` batch of 4,096 or more copies of
the model's right-hand side returns θ̈ with a relative error of ≈ 1e-6 (float32-like; 2e-16 at
batch 1,024 and in the unbatched call), and batched simulations then drift apart from the unbatched
ones (3e-6 rad after 0.3 s; with random parameters 3,650 of 4,096 runs ended elsewhere, some at
-3.4 rad instead of -1.8 rad).  XLA hands large fused computations to its YNNPACK library fusion;
disabling that fusion with ``--xla_cpu_experimental_ynn_fusion_type=`` (an empty list) restores
float64 agreement to rounding.  The flag must be in ``XLA_FLAGS`` before JAX initialises its
backend (the first computation).

**2. A deadlock of batched LAPACK calls** (:func:`avoid_lapack_pool_deadlock`).  jaxlib 0.10.0 to
0.11.0 split a *batched* LAPACK call (``jnp.linalg.solve``, ``pinv``, ``solve_triangular``, ... under
``vmap``) into tasks on XLA's intra-op thread pool and wait for them from a pool thread
(``ParallelBatchMap`` in ``jaxlib/cpu/lapack_kernels.cc``, added upstream in April 2026 and disabled
for open-source builds in July 2026, after 0.11.0).  When a compiled program runs as many such calls at
once as the pool has threads, every thread waits for tasks queued behind the others and the process
stops for good at 0 % CPU.  On a 2-core machine two concurrent calls suffice: it hung the impedance
agreement table, ``bench_impedance`` and a test run (gdb stacks: both threads in ``ParallelBatchMap``);
``python -m benchmarks.lapack_hang_repro`` reproduces it.  With a one-thread pool jaxlib runs the
batch inline and nothing can wait: ``PJRT_NPROC=1`` (read by XLA's CPU client when the backend
starts) does that, and the reproducer then completes.  Cost measured on the 2-core machine (best of
3, alternating runs): the 101² map 1.3-1.6x slower, a 256 x 1 s tremor batch 1.05-1.15x, one
trajectory unchanged within noise.  jax 0.9.2, which has no parallel LAPACK, ran the default test suite in
1,198 s against 545 s for 0.10.2 with the guard (same machine, one process), so pinning it is not the fix.  A user who wants the full pool on a many-core
machine sets ``PJRT_NPROC`` to the core count (the guard then leaves it alone) and accepts the risk.

**3. Speed: small loops as one compiled function** (:func:`use_small_loop_kernels`).  XLA's CPU
compiler runs every fusion of a ``while`` body as a separate kernel; one RK4 step of the full model is
about 150 of them, so one trajectory (and a fit, which simulates one recording at a time) is bound by
dispatching kernels, not by arithmetic.  XLA compiles a loop whose cost analysis touches fewer than
``xla_cpu_small_while_loop_byte_threshold`` bytes (default 1,024) into ONE function instead
(``SmallWhileLoopHoistingPass``).  :data:`SMALL_LOOP_BYTES` raises the threshold so that one
trajectory's time loop, and a fit's forward-mode Jacobian, qualify (3x and 4.8x faster), while batches
of 256 and more and the maps do not (unchanged); a batch of 64 does qualify and runs 10-30 % slower,
the price of the choice.  Chosen from ``python -m benchmarks.small_loop_study``
(``benchmarks/results/small_loop*.md``, README "XLA CPU small loops").  Only speed changes: results
agree with the per-kernel code to rounding (the study compares checksums).  Like the flag of 1 it is
read from ``XLA_FLAGS`` when the backend starts (JAX's per-call ``compiler_options`` cannot set this map
option); ``WRISTJAX_SMALL_LOOP_BYTES`` overrides the threshold (``off`` leaves XLA's default), and a
``XLA_FLAGS`` that already sets ``--xla_backend_extra_options`` is left alone.

The library does not change global configuration on import (as for ``jax_enable_x64``): the CLI,
the tests, the notebooks and the benchmark scripts call :func:`prepare_cpu_backend`; a user
script calls it first thing (or sets the environment variables).
"""

from __future__ import annotations

import os
import warnings

__all__ = ["CPU_FLAG", "SMALL_LOOP_BYTES", "prepare_cpu_backend", "use_small_loop_kernels", "small_loop_flag",
           "compilation_cache_dir", "use_compilation_cache", "use_exact_cpu_fusions",
           "exact_cpu_fusions_enabled", "avoid_lapack_pool_deadlock", "lapack_pool_deadlock_possible"]

#: The XLA flag that disables the YNNPACK library fusion of the CPU backend.
CPU_FLAG = "--xla_cpu_experimental_ynn_fusion_type="
_NAME = "xla_cpu_experimental_ynn_fusion_type"


def exact_cpu_fusions_enabled() -> bool:
    """True when ``XLA_FLAGS`` sets the YNNPACK fusion list (to the empty list or any list the user chose)."""
    return _NAME in os.environ.get("XLA_FLAGS", "")


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge  # noqa: PLC0415  (private, so guarded)

        return bool(xla_bridge.backends_are_initialized())
    except Exception:  # pragma: no cover - a JAX without this helper: assume the worst
        return True


def use_exact_cpu_fusions() -> bool:
    """Add :data:`CPU_FLAG` to ``XLA_FLAGS`` unless the user set that option; returns whether it is in force.

    Call before the first JAX computation.  If the backend already runs and the flag is missing,
    nothing can be changed: a ``RuntimeWarning`` says so and the function returns False.
    """
    if exact_cpu_fusions_enabled():
        return True
    if _backend_started():
        warnings.warn("wristjax.use_exact_cpu_fusions() was called after JAX started its backend; set "
                      f"XLA_FLAGS={CPU_FLAG} before the first computation (CPU batches of >= 4,096 lose "
                      "float64 precision without it, see wristjax.backend)", RuntimeWarning, stacklevel=2)
        return False
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + CPU_FLAG).strip()
    return True


#: jaxlib releases whose CPU LAPACK kernels run batches on the intra-op pool (module docstring, 2).
DEADLOCK_JAXLIB = ((0, 10, 0), (0, 11, 0))


def _jaxlib_version() -> tuple[int, ...]:
    from importlib.metadata import PackageNotFoundError, version  # noqa: PLC0415

    try:
        v = version("jaxlib")
    except PackageNotFoundError:  # pragma: no cover
        return ()
    parts = []
    for piece in v.split(".")[:3]:
        digits = "".join(ch for ch in piece if ch.isdigit()) or "0"
        parts.append(int(digits))
    return tuple(parts)


def lapack_pool_deadlock_possible(jaxlib_version: tuple[int, ...] | None = None) -> bool:
    """True when the installed (or the given) jaxlib version runs batched LAPACK calls on the pool."""
    v = _jaxlib_version() if jaxlib_version is None else tuple(jaxlib_version)
    lo, hi = DEADLOCK_JAXLIB
    return bool(v) and lo <= v[:3] <= hi


def avoid_lapack_pool_deadlock() -> bool:
    """Set ``PJRT_NPROC=1`` on an affected jaxlib unless the user set it; returns whether the process is safe.

    Call before the first JAX computation (module docstring, 2).  Safe: jaxlib is not affected, or
    ``PJRT_NPROC`` is 1 (set here or by the user).  A user's other value is kept (returns False).
    If the backend already runs without it, a ``RuntimeWarning`` says so and it returns False.
    """
    if not lapack_pool_deadlock_possible():
        return True
    if "PJRT_NPROC" in os.environ:
        return os.environ["PJRT_NPROC"].strip() == "1"
    if _backend_started():
        warnings.warn("wristjax.prepare_cpu_backend() was called after JAX started its backend; on this "
                      "jaxlib batched LAPACK calls can deadlock the CPU pool (see wristjax.backend): set "
                      "PJRT_NPROC=1 before the first computation", RuntimeWarning, stacklevel=3)
        return False
    os.environ["PJRT_NPROC"] = "1"
    return True


#: Loop-byte threshold of XLA's CPU small-loop kernels set by :func:`use_small_loop_kernels` (module docstring, 3).
SMALL_LOOP_BYTES = 262144
_SMALL_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
_EXTRA_OPTIONS = "xla_backend_extra_options"


def small_loop_flag(threshold: int = SMALL_LOOP_BYTES) -> str:
    """The ``XLA_FLAGS`` entry that sets XLA's CPU small-loop threshold to ``threshold`` bytes."""
    if not (isinstance(threshold, int) and threshold >= 0):
        raise ValueError(f"threshold must be a number of bytes >= 0, got {threshold!r}")
    return f"--{_EXTRA_OPTIONS}={_SMALL_LOOP_OPTION}={threshold}"


def use_small_loop_kernels(threshold: int | None = None) -> int | None:
    """Add :func:`small_loop_flag` to ``XLA_FLAGS`` (module docstring, 3); returns the threshold in force
    (bytes), or None where XLA's default stays (``WRISTJAX_SMALL_LOOP_BYTES=off``, the backend already
    started, or ``XLA_FLAGS`` already sets ``--xla_backend_extra_options``: the user's options are kept).

    ``threshold``: bytes; default ``WRISTJAX_SMALL_LOOP_BYTES`` or :data:`SMALL_LOOP_BYTES`.  Speed only:
    nothing is guarded, so no warning is given when it cannot be applied.
    """
    env = os.environ.get("WRISTJAX_SMALL_LOOP_BYTES", "").strip()
    if threshold is None:
        if env.lower() in ("off", "none"):
            return None
        try:
            threshold = int(env) if env else SMALL_LOOP_BYTES
        except ValueError:
            raise ValueError(f"WRISTJAX_SMALL_LOOP_BYTES must be a number of bytes or 'off', got {env!r}") from None
    flag = small_loop_flag(threshold)
    flags = os.environ.get("XLA_FLAGS", "")
    if _EXTRA_OPTIONS in flags:
        return threshold if flag in flags.split() else None
    if _backend_started():
        return None
    os.environ["XLA_FLAGS"] = (flags + " " + flag).strip()
    return threshold


def prepare_cpu_backend() -> bool:
    """Both CPU guards (module docstring): :func:`use_exact_cpu_fusions` and :func:`avoid_lapack_pool_deadlock`,
    and the speed setting :func:`use_small_loop_kernels`.

    Call first thing, before the first JAX computation; returns whether both guards are in force.
    """
    ok_flag = use_exact_cpu_fusions()
    ok_pool = avoid_lapack_pool_deadlock()
    use_small_loop_kernels()
    return ok_flag and ok_pool


def compilation_cache_dir() -> str | None:
    """The persistent XLA compilation cache's folder: ``WRISTJAX_CACHE_DIR`` or ``~/.cache/wristjax/xla``;
    None when ``WRISTJAX_CACHE_DIR`` is "off" (or empty)."""
    from pathlib import Path  # noqa: PLC0415

    cache = os.environ.get("WRISTJAX_CACHE_DIR", str(Path.home() / ".cache" / "wristjax" / "xla"))
    return None if not cache or cache.lower() == "off" else cache


def use_compilation_cache(min_compile_time_s: float = 0.5) -> str | None:
    """Point JAX's persistent compilation cache at :func:`compilation_cache_dir` (a later process skips
    the compilation of every program that took ``min_compile_time_s`` or more); returns the folder, or
    None when the cache is off.  Global JAX configuration: the CLI and the tests call it, the library
    never does on import."""
    import jax  # noqa: PLC0415

    cache = compilation_cache_dir()
    if cache is not None:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time_s))
    return cache
