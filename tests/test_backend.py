"""The XLA CPU precision guard (wristjax.backend): large vmapped batches agree with the unbatched call."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wristjax as wj
from wristjax.model import state_rates


def test_the_guard_is_in_force_for_the_test_session():
    assert wj.backend.exact_cpu_fusions_enabled()
    assert wj.backend.CPU_FLAG in os.environ["XLA_FLAGS"] or "ynn_fusion_type" in os.environ["XLA_FLAGS"]
    assert wj.use_exact_cpu_fusions()  # idempotent once set
    if "WRISTJAX_SMALL_LOOP_BYTES" not in os.environ:  # the speed setting too (wristjax.backend, 3)
        assert wj.backend.small_loop_flag() in os.environ["XLA_FLAGS"].split()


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


def test_small_loop_setting_follows_the_environment(monkeypatch):
    """use_small_loop_kernels (wristjax.backend, 3): adds its flag once, keeps a user's
    --xla_backend_extra_options, honours WRISTJAX_SMALL_LOOP_BYTES (a number or "off"), names the variable
    on bad input, and does nothing once the backend runs."""
    B = wj.backend
    monkeypatch.setattr(B, "_backend_started", lambda: False)
    monkeypatch.delenv("WRISTJAX_SMALL_LOOP_BYTES", raising=False)
    monkeypatch.setenv("XLA_FLAGS", "--foo=1")
    assert B.use_small_loop_kernels() == B.SMALL_LOOP_BYTES
    assert os.environ["XLA_FLAGS"] == "--foo=1 " + B.small_loop_flag()
    assert B.use_small_loop_kernels() == B.SMALL_LOOP_BYTES  # idempotent
    assert os.environ["XLA_FLAGS"].count("xla_backend_extra_options") == 1
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_extra_options=xla_cpu_optimize_for_size")
    assert B.use_small_loop_kernels() is None
    assert os.environ["XLA_FLAGS"] == "--xla_backend_extra_options=xla_cpu_optimize_for_size"
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setenv("WRISTJAX_SMALL_LOOP_BYTES", "4096")
    assert B.use_small_loop_kernels() == 4096 and os.environ["XLA_FLAGS"] == B.small_loop_flag(4096)
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setenv("WRISTJAX_SMALL_LOOP_BYTES", "off")
    assert B.use_small_loop_kernels() is None and os.environ["XLA_FLAGS"] == ""
    monkeypatch.setenv("WRISTJAX_SMALL_LOOP_BYTES", "many")
    with pytest.raises(ValueError, match="WRISTJAX_SMALL_LOOP_BYTES"):
        B.use_small_loop_kernels()
    with pytest.raises(ValueError, match="threshold"):
        B.small_loop_flag(-1)
    monkeypatch.setattr(B, "_backend_started", lambda: True)
    monkeypatch.delenv("WRISTJAX_SMALL_LOOP_BYTES")
    assert B.use_small_loop_kernels() is None and os.environ["XLA_FLAGS"] == ""


_SMALL_LOOP_CHILD = """
import sys, jax
jax.config.update("jax_enable_x64", True)
import wristjax as wj
wj.prepare_cpu_backend()
p = wj.default_params()
inp = wj.make_inputs(3, e_af=0.1, e_ae=0.1, M_e=wj.sinusoid(0.2, 5.0))
f = jax.jit(lambda i: wj.simulate(p, i, duration=0.3, save_every=25).theta)
txt = f.lower(inp).compile().as_text()
print("small_calls", txt.count('xla_cpu_small_call="true"'))
print("theta", " ".join(repr(float(x)) for x in f(inp)))
"""


def test_small_loop_kernels_hoist_one_trajectory_and_change_no_answer():
    """Under the test session's setting one trajectory's time loop compiles as XLA small calls, and the
    trajectory equals the per-kernel one (WRISTJAX_SMALL_LOOP_BYTES=off, a fresh process) to rounding."""
    import subprocess
    import sys

    def run(setting):
        env = dict(os.environ, WRISTJAX_SMALL_LOOP_BYTES=setting, WRISTJAX_CACHE_DIR="off")
        env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split() if "extra_options" not in f)
        r = subprocess.run([sys.executable, "-c", _SMALL_LOOP_CHILD], env=env, timeout=300, capture_output=True,
                           text=True)
        assert r.returncode == 0, r.stderr[-2000:]
        lines = dict(line.split(" ", 1) for line in r.stdout.strip().splitlines())
        return int(lines["small_calls"]), np.array([float(x) for x in lines["theta"].split()])

    n_on, th_on = run(str(wj.backend.SMALL_LOOP_BYTES))
    n_off, th_off = run("off")
    assert n_on >= 1 and n_off == 0
    assert np.all(np.isfinite(th_on)) and np.ptp(th_on) > 1e-3  # a real oscillation, not a constant
    np.testing.assert_allclose(th_on, th_off, rtol=0, atol=1e-12)
