"""Compiled functions shared by several benchmark modules, so the suite compiles each once per process."""

from __future__ import annotations

import functools


@functools.lru_cache(maxsize=None)
def map_fn(n: int, variant: str = "full"):
    """``jax.jit(lambda params: equilibrium_map(params, n, variant=variant))`` (memoised)."""
    import jax

    from wristjax.statics import equilibrium_map

    return jax.jit(lambda p: equilibrium_map(p, n, variant=variant))
