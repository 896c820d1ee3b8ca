"""The XLA CPU precision guard (wristjax.backend): large vmapped batches agree with the unbatched call."""

import os

import jax
import jax.numpy as jnp
import numpy as np

import wristjax as wj
from wristjax.model import state_rates


def test_the_guard_is_in_force_for_the_test_session():
    assert wj.backend.exact_cpu_fusions_enabled()
    assert wj.backend.CPU_FLAG in os.environ["XLA_FLAGS"] or "ynn_fusion_type" in os.environ["XLA_FLAGS"]
    assert wj.use_exact_cpu_fusions()  # idempotent once set


def test_a_batch_of_4096_right_hand_sides_equals_the_unbatched_one(p3):
    """Without the flag this batch returns θ̈ wrong by ≈ 5e-4 rad/s² (relative 1e-6) on jaxlib 0.10.x."""
    y = dict(theta=jnp.asarray(0.1), omega=jnp.asarray(0.5), e_n=jnp.zeros(3), a=jnp.full(3, 0.3),
             l_m=jnp.array([0.75, 0.8, 0.95]), l_if=jnp.ones(3), a_if=jnp.zeros(3))

    def rates(s):
        yy = {k: v * (1.0 + 0.0 * s) for k, v in y.items()}
        return state_rates(p3, yy, jnp.zeros(3), jnp.full(3, 0.3), 0.01, jnp.zeros(3), "full")[0]

    one = jax.jit(rates)(jnp.asarray(0.0))
    big = jax.jit(jax.vmap(rates))(jnp.zeros(4096))
    for k in one:
        scale = max(1.0, float(jnp.max(jnp.abs(one[k]))))
        np.testing.assert_allclose(np.asarray(big[k]) - np.asarray(one[k]), 0.0, atol=1e-12 * scale, err_msg=k)


def test_the_lapack_pool_guard_is_in_force_for_the_test_session():
    """On jaxlib 0.10.0-0.11.0 the guard sets a one-thread CPU pool (wristjax.backend, 2)."""
    if wj.backend.lapack_pool_deadlock_possible():
        assert os.environ.get("PJRT_NPROC") == "1"
    assert wj.backend.lapack_pool_deadlock_possible((0, 10, 2))
    assert not wj.backend.lapack_pool_deadlock_possible((0, 9, 2))
    assert not wj.backend.lapack_pool_deadlock_possible((0, 11, 1))


def test_concurrent_batched_lapack_calls_complete_under_the_guard():
    """The reproducer's program (8 concurrent batched triangular solves at batch 16), which stops for
    good at 0 % CPU on jaxlib 0.10.2 with a 2-thread pool, completes in a guarded child process."""
    import subprocess
    import sys

    from benchmarks.lapack_hang_repro import CHILD

    env = dict(os.environ)
    env.pop("PJRT_NPROC", None)
    r = subprocess.run([sys.executable, "-c", CHILD, "16", "guard"], env=env, timeout=120,
                       capture_output=True, text=True)
    assert "done" in r.stdout, r.stderr[-2000:]


def test_compilation_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    """WRISTJAX_CACHE_DIR names the persistent cache's folder, "off" (or empty) turns it off, and without
    it the folder is ~/.cache/wristjax/xla (the CLI and the tests use this one function)."""
    monkeypatch.setenv("WRISTJAX_CACHE_DIR", str(tmp_path / "xla"))
    assert wj.backend.compilation_cache_dir() == str(tmp_path / "xla")
    for off in ("off", "OFF", ""):
        monkeypatch.setenv("WRISTJAX_CACHE_DIR", off)
        assert wj.backend.compilation_cache_dir() is None
        assert wj.backend.use_compilation_cache() is None
    monkeypatch.delenv("WRISTJAX_CACHE_DIR")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert wj.backend.compilation_cache_dir() == str(tmp_path / ".cache" / "wristjax" / "xla")
