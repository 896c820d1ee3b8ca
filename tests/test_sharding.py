"""The equilibrium map sharded over 4 (virtual CPU) devices gives the single-device numbers."""

import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import wristjax as wj
    assert len(jax.devices()) == 4, jax.devices()
    p = wj.default_params()
    a = wj.equilibrium_map(p, 5, variant="simplified")
    b = wj.sharded_equilibrium_map(p, 5, mesh=wj.device_mesh(), variant="simplified")
    d = max(float(np.max(np.abs(np.asarray(getattr(a, k)) - np.asarray(getattr(b, k)))))
            for k in ("theta", "k_c", "k_total", "residual", "l_m"))
    same = bool(np.all(np.asarray(a.status) == np.asarray(b.status)))
    print("MAXDIFF", d, "STATUS_SAME", same)
""")


def test_sharded_map_equals_single_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("MAXDIFF")][0]
    _, d, _, same = line.split()
    assert float(d) <= 1e-12 and same == "True", line
