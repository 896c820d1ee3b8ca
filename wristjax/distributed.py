"""Beyond one machine: JAX's multi-controller runtime (``jax.distributed``) for maps and tremor batches.

Every process runs the same program.  :func:`initialize` joins the processes (coordinator address,
process count and id from the arguments, from ``JAX_COORDINATOR_ADDRESS`` / ``JAX_NUM_PROCESSES`` /
``JAX_PROCESS_ID``, or from the cluster - SLURM, Open MPI, ... - through JAX's own detection); after
it, ``jax.devices()`` lists the devices of every process and :func:`wristjax.device_mesh` is the
global 1-D mesh.  A batch of points is then one compiled ``jax.shard_map`` call over that mesh
(:func:`sharded_points`): each process computes the points of its own devices.
:func:`process_rows` gives a process its own rows (to write them, :func:`write_process_shard`);
:func:`gather` gives every process the whole result.

:func:`wristjax.sweeps.run_distributed_sweep` is :func:`wristjax.sweeps.run_sweep` over all processes: each chunk
of grid rows is one global call; each process writes its own part of it atomically to
``OUT/chunks/parts/``; process 0 joins the parts into the chunk files ``run_sweep`` reads and
assembles the results as ``run_sweep`` does.  A rerun resumes: a chunk is skipped when its chunk
file, or every process's part of it, exists (with the same number of processes).  The processes
must share the results folder (one file system).

On the CPU, cross-process collectives need an implementation (``gloo``); :func:`initialize` sets it
(``jax_cpu_collectives_implementation``) before the backend starts.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as P

from .io import write_npz
from .statics.equilibrium import device_mesh
from .tremor.points import _run_batch, n_buffer

__all__ = ["initialize", "process_info", "sharded_points", "sharded_tremor_points", "process_rows",
           "write_process_shard", "read_process_shards", "gather", "barrier"]


def _env_int(name):
    v = os.environ.get(name)
    if v in (None, ""):
        return None
    try:
        return int(v)
    except ValueError:
        raise ValueError(f"environment variable {name}={v!r}: give an integer") from None


def initialize(coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None,
               *, local_device_ids=None, cpu_collectives: str | None = "gloo", timeout_s: int = 300) -> dict:
    """Join this process to the others (``jax.distributed.initialize``); call before any JAX computation.

    Args:
        coordinator: ``host:port`` of process 0's coordinator (default ``JAX_COORDINATOR_ADDRESS``,
            else the cluster's, e.g. SLURM's first node).
        num_processes: number of processes (default ``JAX_NUM_PROCESSES``, else the cluster's).
        process_id: this process's index in ``[0, num_processes)`` (default ``JAX_PROCESS_ID``, else
            the cluster's, e.g. ``SLURM_PROCID``).
        local_device_ids: devices of this process (default: all, or ``JAX_LOCAL_DEVICE_IDS``).
        cpu_collectives: CPU collectives implementation (``"gloo"``; ``None`` keeps JAX's setting).
        timeout_s: seconds to wait for the other processes [s].

    Returns:
        :func:`process_info`.  A second call returns it without joining again.
    """
    if jax.distributed.is_initialized():
        return process_info()
    num_processes = _env_int("JAX_NUM_PROCESSES") if num_processes is None else int(num_processes)
    process_id = _env_int("JAX_PROCESS_ID") if process_id is None else int(process_id)
    if num_processes is not None and num_processes < 1:
        raise ValueError(f"num_processes={num_processes}: give >= 1")
    if process_id is not None and num_processes is not None and not 0 <= process_id < num_processes:
        raise ValueError(f"process_id={process_id}: give 0 <= process_id < num_processes={num_processes}")
    if cpu_collectives is not None:
        jax.config.update("jax_cpu_collectives_implementation", cpu_collectives)
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                               process_id=process_id, local_device_ids=local_device_ids,
                               initialization_timeout=int(timeout_s))
    return process_info()


def process_info() -> dict:
    """``process_id``, ``num_processes``, ``local_devices`` and ``global_devices`` (counts)."""
    return dict(process_id=jax.process_index(), num_processes=jax.process_count(),
                local_devices=jax.local_device_count(), global_devices=jax.device_count())


def barrier(name: str) -> None:
    """Wait until every process reaches the barrier ``name`` (no-op with one process)."""
    if jax.process_count() > 1:
        multihost_utils.sync_global_devices(name)


def _global(x, mesh, spec):
    """A global array with sharding ``spec`` from the host array ``x`` (the same on every process)."""
    x = np.asarray(x)
    return jax.make_array_from_callback(x.shape, NamedSharding(mesh, spec), lambda idx: x[idx])


def sharded_points(fn, points, replicated=(), *, mesh=None):
    """``fn(*point_shards, *replicated)`` over the global mesh, the points split along axis 0.

    Args:
        fn: jit-able function of per-point arrays (leading axis = points) and replicated arguments,
            returning a pytree of arrays with the same leading axis (it must map points one to one).
        points: tuple of host arrays ``(B, ...)``, identical on every process.
        replicated: tuple of pytrees (parameters, options as arrays) given whole to every device.
        mesh: 1-D mesh (default :func:`wristjax.device_mesh`: every device of every process).

    Returns:
        pytree of global ``jax.Array`` with a padded leading axis ``B_pad >= B`` (a multiple of the
        device count; the padding repeats point 0), sharded over the mesh.  Use :func:`gather` or
        :func:`process_rows` (both drop the padding when given ``B``).
    """
    mesh = device_mesh() if mesh is None else mesh
    axis = mesh.axis_names[0]
    B = int(np.shape(points[0])[0])
    pad = (-B) % mesh.devices.size
    pts = tuple(np.concatenate([np.asarray(p), np.repeat(np.asarray(p)[:1], pad, 0)], 0) for p in points)
    gpts = tuple(_global(p, mesh, P(axis)) for p in pts)
    grep = jax.tree.map(lambda a: _global(a, mesh, P()), replicated)
    return _compiled(fn, mesh, len(gpts), len(replicated))(*gpts, *grep)


@lru_cache(maxsize=64)
def _compiled(fn, mesh, n_points, n_replicated):
    """One jitted shard_map per (function, mesh, arity): a second batch of the same shapes does not compile."""
    axis = mesh.axis_names[0]
    return jax.jit(jax.shard_map(fn, mesh=mesh, in_specs=(P(axis),) * n_points + (P(),) * n_replicated,
                                 out_specs=P(axis), check_vma=False))  # per-point work, no collectives


def sharded_tremor_points(params, variant, e_af, e_ae, amp, freq, k_c, t_start, *, duration, dt, save_every,
                          batch_size=None, mesh=None):
    """:func:`wristjax.tremor.points.batched_points` with the points split over the global mesh.

    Arguments and units as in ``batched_points`` ((B,) arrays; amp [N·m], freq [Hz], k_c [N·m/rad],
    t_start, duration, dt [s]).  Returns the same ``(metrics, ok, status)`` as global arrays of
    padded length (see :func:`sharded_points`; :func:`gather` with ``n=B`` gives the (B,) result).
    """
    dtype = jnp.result_type(params.joint.J)
    xs = tuple(np.asarray(v, dtype) for v in (e_af, e_ae, amp, freq, k_c))
    fn = _tremor_fn(variant, float(duration), float(dt), int(save_every), n_buffer(params, dt),
                    None if batch_size is None else int(batch_size))
    return sharded_points(fn, xs, (params, np.asarray(t_start, dtype)), mesh=mesh)


@lru_cache(maxsize=16)
def _tremor_fn(variant, duration, dt, save_every, n_buf, batch_size):
    def local(ef, ee, a, f, kc, params, t0):
        return _run_batch(params, (ef, ee, a, f, kc), t0, variant=variant, duration=duration, dt=dt,
                          save_every=save_every, n_buffer=n_buf, batch_size=batch_size)

    return local


def gather(tree, n: int | None = None):
    """The whole value of every global array in ``tree`` on every process, as numpy (first ``n`` rows)."""
    if jax.process_count() > 1:
        tree = multihost_utils.process_allgather(tree, tiled=True)
    return jax.tree.map(lambda a: np.asarray(a) if n is None else np.asarray(a)[:n], tree)


def process_rows(tree, n: int | None = None):
    """This process's rows of the global arrays in ``tree``: ``(start, stop, tree of numpy)``.

    The rows are those of this process's devices along axis 0 (contiguous in the 1-D mesh of
    :func:`wristjax.device_mesh`), cut at ``n`` (the unpadded length).
    """
    leaves, treedef = jax.tree.flatten(tree)
    starts, stops, parts = None, None, []
    for leaf in leaves:
        shards = sorted(leaf.addressable_shards, key=lambda s: s.index[0].start or 0)
        seen, blocks = set(), []
        for s in shards:
            sl = s.index[0]
            if (sl.start, sl.stop) not in seen:
                seen.add((sl.start, sl.stop))
                blocks.append((sl.start or 0, sl.stop if sl.stop is not None else leaf.shape[0], np.asarray(s.data)))
        for (_, b1, _), (a2, _, _) in zip(blocks, blocks[1:]):
            if a2 != b1:
                raise ValueError("process_rows: this process's rows are not contiguous; use the 1-D device_mesh()")
        a, b = blocks[0][0], blocks[-1][1]
        data = np.concatenate([blk[2] for blk in blocks], 0)
        if n is not None:
            b2 = max(min(b, n), a)
            data, b = data[: b2 - a], b2
        starts, stops = a, b
        parts.append(data)
    return starts, stops, jax.tree.unflatten(treedef, parts)


def write_process_shard(path, tree, n: int | None = None) -> Path:
    """Write this process's rows of the dict of global arrays ``tree`` to ``path`` (.npz, atomic).

    The file holds the arrays plus ``row_start``/``row_stop`` (its rows of the whole result).
    """
    a, b, rows = process_rows(tree, n)
    return write_npz(path, row_start=np.asarray(a), row_stop=np.asarray(b), **rows)


def read_process_shards(paths) -> dict:
    """Join the files of :func:`write_process_shard` (any order) into whole arrays (rows in order)."""
    parts = []
    for p in paths:
        with np.load(p) as z:
            parts.append({k: z[k] for k in z.files})
    parts.sort(key=lambda d: int(d["row_start"]))
    for d0, d1 in zip(parts, parts[1:]):
        if int(d1["row_start"]) != int(d0["row_stop"]):
            raise ValueError(f"read_process_shards: rows {int(d0['row_stop'])}-{int(d1['row_start'])} are missing")
    keys = [k for k in parts[0] if k not in ("row_start", "row_stop")]
    return {k: np.concatenate([d[k] for d in parts], 0) for k in keys}
