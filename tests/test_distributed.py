"""Two processes on localhost (jax.distributed, gloo CPU collectives) give the single-process numbers.

Each process is a subprocess with one CPU device; the global mesh has 2 devices.  Process 0 checks
the distributed sweep (interrupted after one chunk, then resumed) against ``equilibrium_map`` and
the sharded tremor batch against ``batched_points``, both computed in that process alone.
"""

import json
import os
import socket
import subprocess
import sys
import textwrap

import pytest

from wristjax import distributed

WORKER = textwrap.dedent("""
    import json, sys
    import numpy as np
    from wristjax.backend import prepare_cpu_backend
    prepare_cpu_backend()
    from wristjax import distributed as D
    pid, port, out, tremor = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4] == "tremor"
    info = D.initialize(f"127.0.0.1:{port}", 2, pid, timeout_s=120)
    import jax
    jax.config.update("jax_enable_x64", True)
    import wristjax as wj
    from wristjax.sweeps import parse_sweep, run_distributed_sweep
    from wristjax.tremor.points import batched_points
    n = 7
    spec = parse_sweep(dict(sweep=dict(name="t", n=n, chunk_rows=3, variant="simplified"),
                            curve=dict(n=11), outputs=dict(figures=False)))
    first = run_distributed_sweep(spec, out, max_chunks=1, quiet=True)
    second = run_distributed_sweep(spec, out, quiet=True)
    p = wj.default_params()
    B = 5  # odd: the padding to the 2 devices is exercised
    rng = np.random.default_rng(0)
    x = (rng.uniform(0.05, 0.3, B), rng.uniform(0.05, 0.3, B), np.full(B, 0.05), rng.uniform(4, 8, B),
         np.zeros(B))
    kw = dict(duration=0.1, dt=2e-4, save_every=10)
    g = D.gather(D.sharded_tremor_points(p, "full", *x, 0.02, **kw), n=B) if tremor else None
    r = dict(info=info, first=[first["complete"], first["computed"], first["skipped"]],
             second=[second["complete"], second["computed"], second["skipped"]])
    if pid == 0:
        ref = wj.equilibrium_map(p, n, variant="simplified")
        with np.load(out + "/equilibrium_map.npz") as z:
            r["map_diff"] = max(float(np.max(np.abs(z[k] - np.asarray(getattr(ref, k)))))
                                for k in ("theta", "k_c", "k_total", "residual"))
            r["map_status_same"] = bool(np.all(z["status"] == np.asarray(ref.status)))
    if pid == 0 and tremor:
        m, ok, st = batched_points(p, "full", *x, 0.02, **kw)
        pairs = [(np.asarray(a, float), np.asarray(b, float)) for a, b in zip(jax.tree.leaves(m), jax.tree.leaves(g[0]))]
        r["tremor_nan_same"] = all(bool(np.all(np.isnan(a) == np.isnan(b))) for a, b in pairs)
        # relative to the size of each metric (the batch of 3 per device and the batch of 5 round differently
        # over the simulated steps: ~1e-12 absolute on phases of ~1 rad; the map, a solve per point, 1e-15)
        r["tremor_diff"] = max(float(np.nanmax(np.abs(a - b), initial=0.0) / max(np.nanmax(np.abs(a), initial=0.0), 1e-300))
                               for a, b in pairs)
        r["tremor_abs_diff"] = max(float(np.nanmax(np.abs(a - b), initial=0.0)) for a, b in pairs)
        r["tremor_finite"] = int(sum(np.isfinite(a).sum() for a, _ in pairs))
        r["tremor_status_same"] = bool(np.all(np.asarray(st) == g[2]) and np.all(np.asarray(ok) == g[1]))
    print("RESULT", json.dumps(r), flush=True)
""")


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run_two(tmp_path, what):
    port = str(_free_port())
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)  # one CPU device per process
    procs = [subprocess.Popen([sys.executable, "-c", WORKER, str(i), port, str(tmp_path / "out"), what], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    outs = []
    try:
        for pr in procs:
            outs.append(pr.communicate(timeout=600))
    finally:
        for pr in procs:
            if pr.poll() is None:
                pr.kill()
    res = []
    for pr, (so, se) in zip(procs, outs):
        assert pr.returncode == 0, se[-3000:]
        res.append(json.loads([ln for ln in so.splitlines() if ln.startswith("RESULT")][0][len("RESULT "):]))
    for i, r in enumerate(res):
        assert r["info"] == dict(process_id=i, num_processes=2, local_devices=1, global_devices=2)
        assert r["first"] == [False, [0], []]  # interrupted after one chunk
        assert r["second"] == [True, [1, 2], [0]]  # resumed: chunk 0 reused from the parts on disk
    r0 = res[0]
    assert r0["map_diff"] <= 1e-12 and r0["map_status_same"], r0
    parts = sorted(p.name for p in (tmp_path / "out" / "chunks" / "parts").iterdir())
    assert parts == [f"rows_{a:05d}_{b:05d}.p{i:04d}of0002.npz" for a, b in ((0, 3), (3, 6), (6, 7)) for i in (0, 1)]
    return r0


def test_two_processes_map_equals_one(tmp_path):
    _run_two(tmp_path, "map")


@pytest.mark.slow
def test_two_processes_map_and_tremor_equal_one(tmp_path):
    r0 = _run_two(tmp_path, "tremor")
    assert r0["tremor_diff"] <= 1e-10 and r0["tremor_status_same"] and r0["tremor_nan_same"], r0
    assert r0["tremor_finite"] > 0, r0  # the comparison is not all NaN


def test_initialize_rejects_bad_ids():
    with pytest.raises(ValueError, match="process_id"):
        distributed.initialize("127.0.0.1:1", 2, 5)
    with pytest.raises(ValueError, match="num_processes"):
        distributed.initialize("127.0.0.1:1", 0, 0)
