"""A guard against a precision bug of XLA's CPU backend (jax/jaxlib 0.10.x), and the flag that avoids it.

Measured (``tests/test_backend.py``): on the CPU, a ``jax.vmap`` batch of 4,096 or more copies of
the model's right-hand side returns θ̈ with a relative error of ≈ 1e-6 (float32-like; 2e-16 at
batch 1,024 and in the unbatched call), and batched simulations then drift apart from the unbatched
ones (3e-6 rad after 0.3 s; with random parameters 3,650 of 4,096 runs ended elsewhere, some at
-3.4 rad instead of -1.8 rad).  XLA hands large fused computations to its YNNPACK library fusion;
disabling that fusion with ``--xla_cpu_experimental_ynn_fusion_type=`` (an empty list) restores
float64 agreement to rounding.  The flag must be in ``XLA_FLAGS`` before JAX initialises its
backend (the first computation).

The library does not change global configuration on import (as for ``jax_enable_x64``): the CLI,
the tests, the notebooks and the benchmark scripts call :func:`use_exact_cpu_fusions`; a user
script calls it first thing (or sets the environment variable).
"""

from __future__ import annotations

import os
import warnings

__all__ = ["CPU_FLAG", "use_exact_cpu_fusions", "exact_cpu_fusions_enabled"]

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
