"""Stress of the valid range: random parameters and random co-activation, does the joint stay physical?

Run:  ``python benchmarks/range_stress.py [N]``  (N = 4,096 runs by default; ≈ 1 min on the 2-core CPU)

Every run: the full model with the delayed reflex, parameters drawn uniformly over every entry of
:data:`wristjax.sensitivity.GLOBAL_RANGES`, FES excitations e_af, e_ae ~ U(0, 1), started at
θ = 0 with the muscles at steady state, 0.5 s, one vmapped call.  Reports how many runs leave the
valid range ±1.22 rad (flagged by :meth:`wristjax.simulate.Trajectory.left_range`), how far the
worst goes, and whether every run stays finite.  With L_MT continued linearly beyond the range
(MODEL.md §5) the two-sided passive moment stops the joint; with the extrapolated 5th-order fit the
worst run went to -4.3 rad and settled at -3.8 rad.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import wristjax as wj  # noqa: E402
from wristjax.sensitivity import GLOBAL_RANGES, params_from_unit  # noqa: E402

NAMES = tuple(r[0] for r in GLOBAL_RANGES)


def stress(n: int = 4096, seed: int = 0, duration: float = 0.5) -> dict:
    """Run the stress; returns the counts and the per-run flags (NumPy)."""
    p = wj.default_params()
    kx, ke = jax.random.split(jax.random.PRNGKey(seed))
    X = jax.random.uniform(kx, (n, len(NAMES)), dtype=jnp.float64)
    E = jax.random.uniform(ke, (n, 2), dtype=jnp.float64)
    n_buf = int(np.ceil(max(p.muscles.tau_d) / wj.DEFAULT_DT)) + 1

    @jax.jit
    def run(x, e):
        q = params_from_unit(p, NAMES, x)
        inp = wj.make_inputs(3, e_af=wj.constant(e[0]), e_ae=wj.constant(e[1]))
        tr = wj.simulate(q, inp, duration=duration, theta0=0.0,
                         save_every=50, n_buffer=n_buf)
        return tr.theta_extent[-1], tr.theta[-1], tr.finite, tr.left_range(q)

    t0 = time.perf_counter()
    ext, th_end, finite, left = (np.asarray(a) for a in jax.vmap(run)(X, E))
    wall = time.perf_counter() - t0
    out = dict(n=n, finite=int(finite.sum()), left_range=int(left.sum()), min_theta=float(ext[:, 0].min()),
               max_theta=float(ext[:, 1].max()), min_final=float(th_end.min()), max_final=float(th_end.max()),
               wall_s=wall, extent=ext, flags=left)
    return out


if __name__ == "__main__":
    r = stress(int(sys.argv[1]) if len(sys.argv) > 1 else 4096)
    print(f"{r['n']} runs in {r['wall_s']:.1f} s (compile included): {r['finite']} finite, {r['left_range']} left "
          f"±1.22 rad; θ extent [{r['min_theta']:.3f}, {r['max_theta']:.3f}] rad, final θ in "
          f"[{r['min_final']:.3f}, {r['max_final']:.3f}] rad")
