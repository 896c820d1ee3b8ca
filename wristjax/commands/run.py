"""``wristjax run``: the main job on the built-in defaults (what ./scripts/run calls).

It runs each stage of :data:`STAGES` in order, each writing into its own
subfolder of ``--out`` and returning summary lines that are printed at the end.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..sensitivity import run_study as run_sensitivity_study
from ..sweeps import load_sweep, run_sweep
from ..trajectory import DEFAULT_DT
from .. import cli
from ._common import add_shared_options, load_params_from_args, merge_shared, progress, start_output
from .prescribe import run as run_prescribe
from .simulate import run as run_sim
from .sweep import summary_lines
from .tremor import load_config
from .tremor import run_study as run_tremor_study


def _stage_maps(params, out: Path, args) -> list[str]:
    """Equilibrium and stiffness maps and the zero-torque curve (issue 3): the default sweep."""

    spec = load_sweep(Path(__file__).resolve().parents[2] / "sweeps" / "default.toml")
    res = run_sweep(spec, out, params=params)
    return [f"maps: {line}" for line in summary_lines(res["summary"])] + [
        f"maps: equilibrium_map.npz, zero_torque_curve.csv, params.toml and figures in {out}/"]


def _stage_simulation(params, out: Path, args) -> list[str]:
    """Default tremor simulation of the three variants (θ(t) plot)."""

    ns = argparse.Namespace(**{**vars(args), "variant": "all", "duration": 2.0, "dt": DEFAULT_DT, "save_every": 5,
                               "u_h": 0.0, "e_af": 0.2, "e_ae": 0.2, "fes_amplitude": None, "fes_width": None,
                               "fes_frequency": None, "tremor_amplitude": 0.1, "tremor_frequency": 5.0,
                               "theta0": None, "out": out})
    run_sim(ns)
    return [f"simulation: trajectories of the three variants and theta.png in {out}/"]


def _stage_tremor(params, out: Path, args) -> list[str]:
    """Tremor suppression study (issue 4): Fig. 5, attenuation maps, mechanisms, FES-induced tremor."""

    cfg_path = Path(__file__).resolve().parents[2] / "sweeps" / "tremor.toml"
    cfg = load_config(cfg_path if cfg_path.exists() else None)
    return ["tremor: " + line for line in run_tremor_study(params, out, cfg)]


#: the real watch-gyroscope tremor trace shipped with the repository (Apache-2.0; its README says what it is)
REAL_TRACE = Path(__file__).resolve().parents[2] / "data" / "paradigma_ppp_watch" / "gyroscope_0_365s.csv"


def _stage_real_trace(params, out: Path, args) -> list[str]:
    """The shipped real trace from import to prescription (issue 14): ``wristjax prescribe`` on it."""
    if not REAL_TRACE.exists():
        return [f"real_trace: skipped, {REAL_TRACE} is not there (a source checkout ships it)"]
    argv = ["prescribe", str(REAL_TRACE), "--out", str(out)]
    for flag in ("params", "muscles"):
        if getattr(args, flag, None):
            argv += [f"--{flag}", str(getattr(args, flag))]
    for s in getattr(args, "set", None) or []:
        argv += ["--set", s]
    pargs = cli.build_parser().parse_args(argv)
    merge_shared(pargs)
    pargs.command_line = getattr(args, "command_line", None)
    run_prescribe(pargs)
    return [f"real_trace: episodes, drive, prescription (summary.json) and figures of {REAL_TRACE.name} in {out}/"]


def _stage_sensitivity(params, out: Path, args) -> list[str]:
    """Sensitivity studies (issue 6): local/global k_c along C0, attenuation, Fisher-information protocols."""

    return ["sensitivity: " + line for line in run_sensitivity_study(params, out, progress=progress)]


# (name, function(params, out_dir, args) -> summary lines, part of the default run?)
# The sensitivity studies compile for several minutes on a 2-core CPU, so they run only
# when asked for (--all or --only sensitivity).
STAGES = [
    ("maps", _stage_maps, True),
    ("simulation", _stage_simulation, True),
    ("tremor", _stage_tremor, True),
    ("real_trace", _stage_real_trace, True),
    ("sensitivity", _stage_sensitivity, False),
]


def register(sub) -> None:
    p = sub.add_parser("run", help="the main job on the defaults: every study, with figures, into --out",
                       description="Run the main job: " + "; ".join(n for n, _, d in STAGES if d)
                       + " (add the slower stages with --all or --only).")
    add_shared_options(p, "results", "results folder (one subfolder per stage)")
    p.add_argument("--only", default=None,
                   help="comma-separated subset of stages: " + ", ".join(n for n, _, _ in STAGES))
    p.add_argument("--all", action="store_true",
                   help="also run the stages that are off by default: "
                        + ", ".join(n for n, _, d in STAGES if not d))
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    only = None if args.only is None else {s.strip() for s in args.only.split(",")}
    summary = []
    unknown = set() if only is None else only - {n for n, _, _ in STAGES}
    if unknown:
        raise ValueError(f"--only: unknown stage(s) {sorted(unknown)}; known: {[n for n, _, _ in STAGES]}")
    params = load_params_from_args(args)
    out = start_output(args, args.out, params)
    for name, fn, default in STAGES:
        if only is not None and name not in only:
            continue
        if only is None and not (default or args.all):
            continue
        t0 = time.time()
        progress(f"stage '{name}' ...")
        lines = fn(params, start_output(args, out / name, params), args)
        summary += lines
        progress(f"stage '{name}' done in {time.time() - t0:.1f} s")
    print("\nSummary")
    for line in summary:
        print(f"  {line}")
    print(f"\nAll results are in {out.resolve()}/")
    return 0
