"""``wristjax sweep sweeps/<name>.toml --out DIR``: equilibrium / stiffness maps and the zero-torque curve."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from .. import distributed
from ..sweeps import load_sweep, run_distributed_sweep, run_sweep
from ..params_io import apply_settings
from ._common import add_shared_options, check_int, load_params_from_args, progress, start_output


def register(sub) -> None:
    p = sub.add_parser("sweep", help="run a sweep definition (equilibrium and stiffness maps, C0) into --out",
                       description="Run a sweep file (TOML, see wristjax.sweeps): the equilibrium and stiffness "
                       "maps over the co-activation grid, the zero-torque curve, figures. Interrupted sweeps "
                       "resume from the finished chunks.")
    p.add_argument("sweep_file", type=Path, help="sweep definition, e.g. sweeps/default.toml")
    add_shared_options(p, None, "results folder (default: results/sweeps/<name>); --params/--muscles replace "
                       "the file's params_file/muscles, its [overrides] still apply, then every --set")
    p.add_argument("--max-chunks", type=int, default=None, help="stop after this many new chunks, >= 1 (resume later)")
    p.add_argument("--distributed", action="store_true",
                   help="one of several processes (jax.distributed): join them (JAX_COORDINATOR_ADDRESS, "
                        "JAX_NUM_PROCESSES, JAX_PROCESS_ID, or SLURM's variables) and split every chunk over the "
                        "devices of all; each process writes its part to OUT/chunks/parts/, process 0 the results")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_int("--max-chunks", args.max_chunks, 1)
    lead = True
    if getattr(args, "distributed", False):
        info = distributed.initialize()  # before the first computation
        lead = info["process_id"] == 0
        progress(f"process {info['process_id']} of {info['num_processes']} ({info['global_devices']} devices)")
    spec = load_sweep(args.sweep_file)
    params = None
    if args.params is not None or args.muscles is not None or args.set:
        try:
            base = load_params_from_args(args, settings=False) if (args.params or args.muscles) else spec.params()
            base = base.replace(**spec.overrides)
        except ValueError as e:
            raise ValueError(f"{args.sweep_file}: [overrides]: {e}") from None
        params = apply_settings(base, args.set or [], "--set")
        spec = dataclasses.replace(spec, overrides={})
    else:
        try:
            spec.params()
        except ValueError as e:
            raise ValueError(f"{args.sweep_file}: {e}") from None
    out = args.out if args.out is not None else Path("results/sweeps") / spec.name
    if lead:
        start_output(args, out, params if params is not None else spec.params())
        progress(f"sweep '{spec.name}': {spec.n}x{spec.n} grid, variant {spec.variant}, into {out}/")
    runner = run_distributed_sweep if getattr(args, "distributed", False) else run_sweep
    res = runner(spec, out, params=params, max_chunks=args.max_chunks)
    if not lead:
        return 0
    if not res["complete"]:
        progress("sweep interrupted; rerun the same command to resume")
        return 0
    for line in summary_lines(res["summary"]):
        print(line)
    print(f"results in {Path(out).resolve()}/")
    return 0


def summary_lines(s: dict) -> list:
    """Textual summary of a sweep (range of θ*, k_c along C0, status counts)."""
    lines = []
    if s["theta_range_rad"] is not None:
        a, b = s["theta_range_rad"]
        lines.append(f"theta* range (converged points): [{a:.4f}, {b:.4f}] rad")
    if s["C0_k_c_range"] is not None:
        a, b = s["C0_k_c_range"]
        lines.append(f"k_c along C0: [{a:.4f}, {b:.4f}] N·m/rad (start {s['C0_k_c_start_end'][0]:.4f}, "
                     f"end {s['C0_k_c_start_end'][1]:.4f})")
    else:
        lines.append("zero-torque curve C0 does not intersect the unit square")
    lines.append("points per status: " + ", ".join(f"{k}: {v}" for k, v in s["status_counts"].items()))
    return lines
