"""Sweeps: TOML definitions, chunked resumable execution of equilibrium maps, writers, figures.

A sweep file (``sweeps/<name>.toml``) holds::

    [sweep]
    name = "default"        # used in file names and titles
    n = 101                 # grid points per axis (e_af, e_ae in [0, 1])
    variant = "full"        # "full", "simplified" or "no_muscle"
    stiffness = "implicit"  # or "fd" (the paper's perturbation)
    chunk_rows = 10         # grid rows (e_af values) per chunk; each chunk is one file
    muscles = ["FCR", "ECRL", "ECRB"]   # default parameter set (ignored with params_file)
    params_file = ""        # optional parameter file (save_params format), relative to the sweep file
    u_h = 0.0               # descending drive (scalar or one value per muscle)
    M_e = 0.0               # constant external moment [N·m]

    [curve]
    n = 201                 # points on the zero-torque curve C0

    [overrides]             # parameter name = value (scalar, or a list with one value per muscle)
    k_rfs = 18.0

    [outputs]
    figures = true

Execution (:func:`run_sweep`): the grid is cut into chunks of rows; each chunk is one
compiled call (the same shapes every time, so it compiles once) and is written atomically
(temp file, then rename) to ``OUT/chunks/``.  A rerun with the same definition skips the
finished chunks (resume after an interruption); a changed definition starts afresh.
Results: ``OUT/equilibrium_map.npz`` (e_af, e_ae, theta, k_c, k_total, k_mtf, k_mte,
status, residual, ...), ``OUT/zero_torque_curve.csv`` (u_c0, e_af, e_ae, theta, k_c),
``OUT/params.toml`` (:func:`wristjax.save_params`), ``OUT/summary.json`` and the figures
(:func:`wristjax.plotting.plot_maps`) ``equilibrium_map.png`` (paper Fig. 6), ``stiffness_map.png``
(Fig. 7) - 2-D heat maps with C0 drawn on them - and ``k_c_along_C0.png``; with
``outputs.surfaces = true`` also the 3-D surfaces ``equilibrium_surface.png``, ``stiffness_surface.png``.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from functools import lru_cache, partial
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .distributed import barrier, gather, process_rows, read_process_shards, sharded_points, write_process_shard
from .io import read_toml, write_csv, write_json, write_npz
from .params import JOINT_FIELDS, MUSCLE_FIELDS, MUSCLES, default_params, load_params, save_params, validate_params
from .plotting import plot_maps
from .progress import Progress, reporter
from .statics.arguments import dtype_of, static_options, u_h_vector
from .statics.equilibrium import map_rows
from .statics.release import STATUS_NAMES
from .statics.zero_torque import zero_torque_curve

__all__ = ["SweepSpec", "load_sweep", "parse_sweep", "run_sweep", "run_distributed_sweep", "plot_maps"]

_SECTIONS = {
    "sweep": {"name", "n", "variant", "stiffness", "chunk_rows", "muscles", "params_file", "u_h", "M_e"},
    "curve": {"n"},
    "overrides": None,  # any parameter name
    "outputs": {"figures", "surfaces"},
}
MAP_FIELDS = ("theta", "k_c", "k_total", "k_mtf", "k_mte", "k_naive", "status", "residual", "stable", "multiple",
              "M_mtf", "M_mte")


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep definition (see the module docstring for the file format)."""

    name: str = "sweep"
    n: int = 101
    variant: str = "full"
    stiffness: str = "implicit"
    chunk_rows: int = 10
    muscles: tuple = ("FCR", "ECRL", "ECRB")
    params_file: str = ""
    u_h: Any = 0.0
    M_e: float = 0.0
    curve_n: int = 201
    overrides: dict = field(default_factory=dict)
    figures: bool = True
    surfaces: bool = False
    base_dir: str = "."

    def key(self) -> str:
        """Hash of everything that changes the numbers (used to decide whether chunks can be reused)."""
        d = dict(n=self.n, variant=self.variant, stiffness=self.stiffness, chunk_rows=self.chunk_rows,
                 muscles=list(self.muscles), params_file=self.params_file, u_h=self.u_h, M_e=self.M_e,
                 overrides=self.overrides, x64=bool(jax.config.read("jax_enable_x64")))
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def params(self):
        """The parameter set of the sweep (defaults or params_file, then the overrides)."""
        if self.params_file:
            p = Path(self.params_file)
            if not p.is_absolute():
                p = Path(self.base_dir) / p
            params = load_params(p)
        else:
            params = default_params(self.muscles)
        if self.overrides:
            try:
                params = params.replace(**self.overrides)
            except ValueError as e:
                raise ValueError(f"overrides: {e}") from None
            except TypeError as e:
                raise ValueError(f"overrides: value of the wrong shape ({e})") from None
            try:
                validate_params(params)
            except ValueError as e:
                raise ValueError(f"overrides: {e}") from None
        return params


def _num(label, v, *, integer=False, lo=None, hi=None):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
        raise ValueError(f"field {label} must be {'an integer' if integer else 'a number'}, got {v!r}")
    if lo is not None and v < lo:
        raise ValueError(f"field {label} must be >= {lo}, got {v!r}")
    if hi is not None and v > hi:
        raise ValueError(f"field {label} must be <= {hi}, got {v!r}")
    return v


def parse_sweep(data: dict, base_dir=".", source: str = "sweep") -> SweepSpec:
    """Validate a sweep definition (a dict as read from TOML); ValueError names the bad field."""
    if not isinstance(data, dict):
        raise ValueError(f"{source}: a sweep definition must be a table")
    for sect in data:
        if sect not in _SECTIONS:
            raise ValueError(f"{source}: unknown section [{sect}]; known: {sorted(_SECTIONS)}")
        if not isinstance(data[sect], dict):
            raise ValueError(f"{source}: [{sect}] must be a table")
    for sect, allowed in _SECTIONS.items():
        if allowed is None:
            continue
        for k in data.get(sect, {}):
            if k not in allowed:
                raise ValueError(f"{source}: unknown field {sect}.{k}; known: {sorted(allowed)}")
    s = data.get("sweep", {})
    kw = {}
    try:
        if "name" in s:
            if not isinstance(s["name"], str) or not s["name"] or "/" in s["name"]:
                raise ValueError(f"field sweep.name must be a non-empty string without '/', got {s['name']!r}")
            kw["name"] = s["name"]
        if "n" in s:
            kw["n"] = _num("sweep.n", s["n"], integer=True, lo=2, hi=2001)
        if "variant" in s:
            if s["variant"] not in ("full", "simplified", "no_muscle"):
                raise ValueError("field sweep.variant must be 'full', 'simplified' or 'no_muscle', "
                                 f"got {s['variant']!r}")
            kw["variant"] = s["variant"]
        if "stiffness" in s:
            if s["stiffness"] not in ("implicit", "fd"):
                raise ValueError(f"field sweep.stiffness must be 'implicit' or 'fd', got {s['stiffness']!r}")
            kw["stiffness"] = s["stiffness"]
        if "chunk_rows" in s:
            kw["chunk_rows"] = _num("sweep.chunk_rows", s["chunk_rows"], integer=True, lo=1)
        if "muscles" in s:
            m = s["muscles"]
            if not isinstance(m, list) or not m or not all(isinstance(x, str) and x in MUSCLES for x in m):
                raise ValueError(f"field sweep.muscles must be a non-empty list of names from {tuple(MUSCLES)}, "
                                 f"got {m!r}")
            kw["muscles"] = tuple(m)
        if "params_file" in s:
            if not isinstance(s["params_file"], str):
                raise ValueError(f"field sweep.params_file must be a path string, got {s['params_file']!r}")
            kw["params_file"] = s["params_file"]
        if "u_h" in s:
            u = s["u_h"]
            if isinstance(u, list):
                kw["u_h"] = [float(_num("sweep.u_h", x, lo=0.0, hi=1.0)) for x in u]
            else:
                kw["u_h"] = float(_num("sweep.u_h", u, lo=0.0, hi=1.0))
        if "M_e" in s:
            kw["M_e"] = float(_num("sweep.M_e", s["M_e"]))
        c = data.get("curve", {})
        if "n" in c:
            kw["curve_n"] = _num("curve.n", c["n"], integer=True, lo=2, hi=100001)
        ov = {}
        for k, v in data.get("overrides", {}).items():
            if k not in MUSCLE_FIELDS + JOINT_FIELDS:
                raise ValueError(f"field overrides.{k}: unknown parameter name; known: "
                                 f"{', '.join(MUSCLE_FIELDS + JOINT_FIELDS)}")
            if isinstance(v, list):
                ov[k] = [float(_num(f"overrides.{k}", x)) for x in v]
            else:
                ov[k] = float(_num(f"overrides.{k}", v))
        kw["overrides"] = ov
        o = data.get("outputs", {})
        for name in ("figures", "surfaces"):
            if name in o:
                if not isinstance(o[name], bool):
                    raise ValueError(f"field outputs.{name} must be true or false, got {o[name]!r}")
                kw[name] = o[name]
    except ValueError as e:
        raise ValueError(f"{source}: {e}") from None
    return SweepSpec(base_dir=str(base_dir), **kw)


def load_sweep(path) -> SweepSpec:
    """Read and validate ``sweeps/<name>.toml`` (ValueError naming the file and the field)."""
    p = Path(path)
    data = read_toml(p, "sweep file")
    spec = parse_sweep(data, base_dir=p.parent, source=str(p))
    if "name" not in data.get("sweep", {}):
        spec = SweepSpec(**{**spec.__dict__, "name": p.stem})
    return spec


# ---------------------------------------------------------------------------------------
# execution
# ---------------------------------------------------------------------------------------
@partial(jax.jit, static_argnums=(5,))
def _chunk(params, ef_idx, ee_idx, levels, u_h_M_e, opts):
    u_h, M_e = u_h_M_e
    rows = map_rows(params, ef_idx, ee_idx, levels, u_h, M_e, opts)
    return {k: rows[k] for k in MAP_FIELDS}


def _key_and_params(spec, params):
    """The resume key and the parameter set of a sweep (``params`` replaces the sweep's own)."""
    if params is None:
        return spec.key(), spec.params()
    if spec.overrides:
        params = params.replace(**spec.overrides)
    h = hashlib.sha256(spec.key().encode())
    for leaf in jax.tree.leaves(params):
        h.update(np.asarray(leaf).tobytes())
    h.update(repr(params.names).encode())
    return h.hexdigest()[:16], params


def _check_meta(chunks_dir, key, spec, log):
    """Discard the chunks (and per-process parts) of another definition; write ``meta.json``."""
    chunks_dir.mkdir(parents=True, exist_ok=True)
    meta_path = chunks_dir / "meta.json"
    if meta_path.exists():
        try:
            old = json.loads(meta_path.read_text()).get("key")
        except (ValueError, OSError):
            old = None
        if old != key:
            log("sweep definition changed: discarding the old chunks")
            for f in [*chunks_dir.glob("rows_*.npz"), *chunks_dir.glob("parts/rows_*.npz")]:
                f.unlink()
    write_json(meta_path, dict(key=key, name=spec.name, n=spec.n, chunk_rows=spec.chunk_rows))


def _setup(spec, params):
    opts = static_options(variant=spec.variant, stiffness_method=spec.stiffness)
    dt = dtype_of(params)
    n, R = spec.n, min(spec.chunk_rows, spec.n)
    levels = jnp.linspace(0.0, 1.0, n, dtype=dt)
    return opts, levels, u_h_vector(params, spec.u_h), jnp.asarray(spec.M_e, dt), n, R, -(-n // R)


def _chunk_points(c, n, R):
    """Chunk ``c``: rows r0..r1-1, its file name and the (padded, fixed-shape) point indices."""
    r0, r1 = c * R, min((c + 1) * R, n)
    rows = np.minimum(np.arange(r0, r0 + R), n - 1)  # fixed chunk shape (last chunk padded): one compilation
    return r0, r1, f"rows_{r0:05d}_{r1:05d}.npz", np.repeat(rows, n), np.tile(np.arange(n), R)


def run_sweep(spec: SweepSpec, out, *, params=None, max_chunks: int | None = None, quiet: bool = False,
              progress: Progress | None = None) -> dict:
    """Run (or resume) a sweep into the folder ``out``.

    Args:
        spec: a :class:`SweepSpec` (from :func:`load_sweep` or :func:`parse_sweep`).
        out: results folder (created).
        params: optional :class:`~wristjax.params.Params` used instead of the sweep's own
            (muscles / params_file); the overrides still apply.
        max_chunks: stop after computing this many new chunks (returns ``complete=False``);
            used to test interruption and resume.  ``None``: run to the end.
        quiet: no progress lines (same as ``progress=False``).
        progress: callable(message) for the progress lines (default :func:`wristjax.progress.report`).

    Over 80 lines on purpose: the resume logic (key check, chunk loop, assembly, writers) is one
    sequence over the same on-disk state; split, the invariants between the steps would be implicit.

    Returns:
        dict with ``complete`` (bool), ``computed`` (chunk indices computed in this call),
        ``skipped`` (chunk indices reused from disk), ``files`` and, when complete, the
        ``summary`` (ranges, status counts).
    """
    log = reporter(False if quiet else progress)
    out = Path(out)
    chunks_dir = out / "chunks"
    key, params = _key_and_params(spec, params)
    _check_meta(chunks_dir, key, spec, log)
    opts, levels, u_h, M_e, n, R, n_chunks = _setup(spec, params)
    computed, skipped = [], []
    t_start = time.time()
    for c in range(n_chunks):
        r0, r1, name, I, K = _chunk_points(c, n, R)
        path = chunks_dir / name
        if path.exists():
            skipped.append(c)
            continue
        if max_chunks is not None and len(computed) >= max_chunks:
            log(f"stopped after {len(computed)} new chunks (max_chunks); rerun to resume")
            return dict(complete=False, computed=computed, skipped=skipped, files=[])
        t0 = time.time()
        res = _chunk(params, jnp.asarray(I), jnp.asarray(K), levels, (u_h, M_e), opts)
        res = {k: np.asarray(v).reshape((R, n) + np.shape(v)[1:])[: r1 - r0] for k, v in res.items()}
        write_npz(path, **res)
        computed.append(c)
        done = len(computed) + len(skipped)
        log(f"chunk {c + 1}/{n_chunks} (rows {r0}-{r1 - 1}) in {time.time() - t0:.1f} s; "
             f"{done}/{n_chunks} done, elapsed {time.time() - t_start:.0f} s")
    # assemble
    parts = []
    for c in range(n_chunks):
        r0, r1 = c * R, min((c + 1) * R, n)
        with np.load(chunks_dir / f"rows_{r0:05d}_{r1:05d}.npz") as z:
            parts.append({k: z[k] for k in z.files})
    full = {k: np.concatenate([p[k] for p in parts], 0) for k in parts[0]}
    lv = np.asarray(levels)
    EF, EE = np.meshgrid(lv, lv, indexing="ij")
    files = []
    files.append(write_npz(out / "equilibrium_map.npz", e_af=EF, e_ae=EE, **full,
                           status_names=np.array([STATUS_NAMES[i] for i in sorted(STATUS_NAMES)])))
    log(f"zero-torque curve ({spec.curve_n} points) ...")
    curve = zero_torque_curve(params, spec.curve_n, u_h=u_h, M_e=spec.M_e, variant=spec.variant)
    cv = {k: np.asarray(getattr(curve, k)) for k in ("u_c0", "e_af", "e_ae", "theta", "k_c", "k_total",
                                                    "residual", "valid")}
    files.append(write_csv(out / "zero_torque_curve.csv",
                           {k: cv[k] for k in ("u_c0", "e_af", "e_ae", "theta", "k_c", "k_total", "residual")},
                           header_comment=f"wristjax sweep {spec.name}: zero-torque curve C0 (f0(u_c0), "
                                          f"k_c in N·m/rad, theta in rad); exists = {bool(curve.exists)}"))
    save_params(params, out / "params.toml")
    files.append(out / "params.toml")
    summary = _summary(spec, full, cv, bool(curve.exists))
    files.append(write_json(out / "summary.json", summary))
    if spec.figures:
        files += plot_maps(out, EF, EE, full, cv, title=spec.name, surfaces=spec.surfaces)
    log(f"done: {len(computed)} chunks computed, {len(skipped)} reused; results in {out}/")
    return dict(complete=True, computed=computed, skipped=skipped, files=[str(f) for f in files], summary=summary)


@lru_cache(maxsize=8)
def _map_fn(opts):
    def local(i, k, params, levels, u_h, M_e):
        rows = map_rows(params, i, k, levels, u_h, M_e, opts)
        return {f: rows[f] for f in MAP_FIELDS}

    return local


def run_distributed_sweep(spec: SweepSpec, out, *, params=None, max_chunks: int | None = None,
                          quiet: bool = False, progress: Progress | None = None, mesh=None) -> dict:
    """:func:`run_sweep` over the devices of every process (``wristjax.distributed``); call it in every process.

    Each chunk of grid rows is one :func:`wristjax.distributed.sharded_points` call over ``mesh``
    (default: every device of every process); each process writes its rows of it atomically to
    ``out/chunks/parts/rows_<r0>_<r1>.p<id>of<count>.npz``; process 0 joins the parts of a chunk
    into the chunk file of :func:`run_sweep` and then runs ``run_sweep`` on the finished chunks
    (assembly, zero-torque curve, figures).  Resume: a chunk is skipped when its chunk file or all
    its parts exist on every process (the same decision everywhere).  The processes must share ``out``.

    Returns:
        on process 0 the dict of :func:`run_sweep`; elsewhere ``complete``, ``computed``, ``skipped``,
        ``process_id``.  ``computed``/``skipped`` are the same on every process.
    """
    log = reporter(False if (quiet or jax.process_index() != 0) else progress)
    out = Path(out)
    chunks_dir = out / "chunks"
    pid, n_proc = jax.process_index(), jax.process_count()
    params_in = params
    key, params = _key_and_params(spec, params)
    if pid == 0:
        _check_meta(chunks_dir, key, spec, log)
    barrier("wristjax-sweep-meta")
    opts, levels, u_h, M_e, n, R, n_chunks = _setup(spec, params)
    fn = _map_fn(opts)
    computed, skipped, stopped = [], [], False
    for c in range(n_chunks):
        r0, r1, name, I, K = _chunk_points(c, n, R)
        part = chunks_dir / "parts" / name.replace(".npz", f".p{pid:04d}of{n_proc:04d}.npz")
        have = (chunks_dir / name).exists() or part.exists()
        if bool(np.all(gather(np.asarray([have])))):
            skipped.append(c)
            continue
        if max_chunks is not None and len(computed) >= max_chunks:
            stopped = True
            break
        t0 = time.time()
        res = sharded_points(fn, (I, K), (params, levels, u_h, M_e), mesh=mesh)
        write_process_shard(part, res, n=len(I))
        computed.append(c)
        log(f"chunk {c + 1}/{n_chunks} (rows {r0}-{r1 - 1}) on {n_proc} processes in {time.time() - t0:.1f} s")
    barrier("wristjax-sweep-parts")
    if pid != 0:
        return dict(complete=not stopped, computed=computed, skipped=skipped, process_id=pid)
    for c in range(n_chunks):
        r0, r1, name, _, _ = _chunk_points(c, n, R)
        paths = sorted((chunks_dir / "parts").glob(name.replace(".npz", f".p*of{n_proc:04d}.npz")))
        if not (chunks_dir / name).exists() and len(paths) == n_proc:
            rows = read_process_shards(paths)
            write_npz(chunks_dir / name, **{k: v.reshape((R, n) + v.shape[1:])[: r1 - r0] for k, v in rows.items()})
    if stopped:
        log(f"stopped after {len(computed)} new chunks (max_chunks); rerun to resume")
        return dict(complete=False, computed=computed, skipped=skipped, files=[])
    res = run_sweep(spec, out, params=params_in, quiet=quiet, progress=progress)
    return dict(res, computed=computed, skipped=skipped)


def _summary(spec, full, cv, exists) -> dict:
    st = full["status"]
    ok = st == 0
    th = full["theta"][ok]
    valid = cv["valid"].astype(bool)
    kc = cv["k_c"][valid]
    return dict(
        name=spec.name, n=spec.n, variant=spec.variant, stiffness=spec.stiffness,
        status_counts={STATUS_NAMES[c]: int(np.sum(st == c)) for c in sorted(STATUS_NAMES)},
        theta_range_rad=[float(th.min()), float(th.max())] if th.size else None,
        k_c_range_map=[float(full["k_c"][ok].min()), float(full["k_c"][ok].max())] if th.size else None,
        max_residual_converged=float(full["residual"][ok].max()) if th.size else None,
        multiple_equilibria_points=int(np.sum(full["multiple"])),
        C0_exists=exists,
        C0_k_c_range=[float(kc.min()), float(kc.max())] if kc.size else None,
        C0_k_c_start_end=[float(kc[0]), float(kc[-1])] if kc.size else None,
        C0_points_valid=int(valid.sum()), C0_points=int(valid.size),
    )
