"""Reproducer of the jaxlib 0.10.2 CPU hang (README "A jaxlib 0.10.x deadlock on 2 cores"; the pool guard of wristjax.backend now prevents it).

One compiled program with 8 independent *batched* triangular solves (complex128, 40 × 40), each
after an elementwise kernel large enough for XLA to parallelise: on the 2-core machine it stops at
0 % CPU on the first call for a batch of 16 or 64 and runs for a batch of 2.  Both threads of XLA's
CPU pool then sit in jaxlib's ``ParallelBatchMap`` (``lapack_ztrsm_ffi``), each waiting for tasks it
queued on the pool the other holds (gdb stacks).  Each case runs in a subprocess with a timeout:

    python -m benchmarks.lapack_hang_repro [--timeout 40] [--flags "--xla_cpu_multi_thread_eigen=false"]
    python -m benchmarks.lapack_hang_repro --guard      # the children call wristjax.prepare_cpu_backend()

Prints ``batch B: ok`` or ``batch B: HUNG`` per batch size.  Without ``--guard`` the children run
with ``PJRT_NPROC`` removed from their environment (the unguarded case, which hangs by design on
jaxlib 0.10.x); ``tests/test_backend.py`` runs the guarded child at batch 16.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

CHILD = r"""
import os, sys
if sys.argv[2] == "guard":
    import wristjax
    assert wristjax.prepare_cpu_backend()
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
from jax.scipy.linalg import solve_triangular
B = int(sys.argv[1])

@jax.jit
def f(As, bs):
    out = 0.0
    for A, b in zip(As, bs):
        A2 = jnp.tril(jnp.sin(A) * 0.1) + 3.0 * jnp.eye(A.shape[-1])
        out = out + solve_triangular(A2, jnp.cos(b), lower=True).sum()
    return out

As = [(jax.random.normal(jax.random.PRNGKey(i), (B, 40, 40)) + 1j).astype(jnp.complex128) for i in range(8)]
bs = [(jax.random.normal(jax.random.PRNGKey(i + 50), (B, 40, 8)) + 0j) for i in range(8)]
for _ in range(20):
    f(As, bs).block_until_ready()
print("done")
"""


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--timeout", type=float, default=40.0)
    ap.add_argument("--flags", default="", help="extra XLA_FLAGS for the child processes")
    ap.add_argument("--batches", default="2,16,64")
    ap.add_argument("--guard", action="store_true", help="children call wristjax.prepare_cpu_backend() first")
    a = ap.parse_args(argv)
    env = dict(os.environ)
    env.pop("PJRT_NPROC", None)
    if a.flags:
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + a.flags).strip()
    for B in (int(b) for b in a.batches.split(",")):
        try:
            r = subprocess.run([sys.executable, "-c", CHILD, str(B), "guard" if a.guard else "none"], env=env,
                               timeout=a.timeout, capture_output=True, text=True)
            state = "ok" if "done" in r.stdout else f"failed (rc {r.returncode}): {r.stderr.strip()[-200:]}"
        except subprocess.TimeoutExpired:
            state = f"HUNG (no result in {a.timeout:g} s)"
        print(f"batch {B}: {state}", flush=True)


if __name__ == "__main__":
    main()
