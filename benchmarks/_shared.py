"""Compiled functions shared by several benchmark modules, so the suite compiles each once per process."""

from __future__ import annotations

import functools


@functools.lru_cache(maxsize=None)
def map_fn(n: int, variant: str = "full"):
    """``jax.jit(lambda params: equilibrium_map(params, n, variant=variant))`` (memoised)."""
    import jax

    from wristjax.statics import equilibrium_map

    return jax.jit(lambda p: equilibrium_map(p, n, variant=variant))


def random_tremor_inputs(n_muscles: int, B: int, seed: int = 0):
    """B stacked constant co-activations (e_af ~ U(0.05, 0.5), e_ae = 0.68 e_af) with a 0.2 N·m tremor
    moment at f ~ U(3, 12) Hz: the tremor-batch workload of bench_hotpath and bench_sim_speed."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import wristjax as wj

    rng = np.random.default_rng(seed)
    ef = rng.uniform(0.05, 0.5, B)
    return jax.tree.map(lambda *x: jnp.stack(x), *[
        wj.make_inputs(n_muscles, e_af=float(a), e_ae=float(0.68 * a), M_e=wj.sinusoid(0.2, float(f)))
        for a, f in zip(ef, rng.uniform(3.0, 12.0, B), strict=True)])
