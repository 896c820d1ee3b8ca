"""``wristjax simulate``: one simulation (or the three variants side by side) to files."""

from __future__ import annotations

import argparse
import inspect
import math
import sys

import numpy as np

import wristjax as wj

from ..io import TRAJECTORY_CSV_UNITS, save_figure, trajectory_arrays, write_csv, write_json, write_npz
from ..plotting import VARIANT_STYLES, pyplot
from ..trajectory import DEFAULT_DT
from ._common import add_shared_options, check_positive, load_params_from_args, progress, start_output



#: bounds of one run: integration steps, and memory of the saved trajectory (≈ 200 float64 per sample
#: covers 14 fields per muscle for up to 5 muscles plus the joint's; GiB)
MAX_STEPS = 5e7
BYTES_PER_SAMPLE = 8 * (11 + 14 * 5)
MAX_OUTPUT_GIB = 4
#: the pulse-frequency bound of wristjax.simulate's default max_frequency [Hz]
MAX_PULSE_FREQUENCY = inspect.signature(wj.simulate).parameters["max_frequency"].default


def register(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate the wrist and write the trajectory (NPZ + CSV) and a plot of θ(t)",
        description="Simulate the wrist model under constant drive / FES and a sinusoidal external "
        "(tremor) moment; writes trajectory_<variant>.npz/.csv and theta.png into --out.",
    )
    add_shared_options(p, "results/simulate")
    p.add_argument("--variant", default="all", choices=["full", "simplified", "no_muscle", "all"],
                   help="model variant; 'all' runs the three side by side (default: %(default)s)")
    p.add_argument("--duration", type=float, default=2.0, help="simulated time [s] (default: %(default)s)")
    p.add_argument("--dt", type=float, default=DEFAULT_DT,
                   help="integration step [s]; at most the shortest reflex delay (default: %(default)s)")
    p.add_argument("--save-every", type=int, default=5, help="keep every n-th step (default: %(default)s)")
    p.add_argument("--u-h", type=float, default=0.0, help="descending drive u_h for every muscle, in [0, 1]")
    p.add_argument("--e-af", type=float, default=None,
                   help="FES excitation of the flexor channel, in [0, 1] (default: 0.2)")
    p.add_argument("--e-ae", type=float, default=None,
                   help="FES excitation of the extensor channel, in [0, 1] (default: 0.2)")
    p.add_argument("--fes-amplitude", type=float, nargs=2, default=None, metavar=("I_F", "I_E"),
                   help="instead of --e-af/--e-ae: pulse amplitudes [A] of the flexor and extensor channel")
    p.add_argument("--fes-width", type=float, default=None,
                   help="with --fes-amplitude: pulse width [s] (default: 250e-6)")
    p.add_argument("--fes-frequency", type=float, default=None,
                   help="with --fes-amplitude: pulse frequency [Hz] (default: 40)")
    p.add_argument("--tremor-amplitude", type=float, default=0.1,
                   help="amplitude of the sinusoidal external moment [N·m] (default: %(default)s)")
    p.add_argument("--tremor-frequency", type=float, default=5.0, help="tremor frequency [Hz] (default: %(default)s)")
    p.add_argument("--theta0", type=float, default=None,
                   help="initial angle [rad]; default: the equilibrium of the initial inputs")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    plt = pyplot()


    _check_args(args)
    params = load_params_from_args(args)
    lo, hi = float(params.joint.theta_min), float(params.joint.theta_max)
    if args.theta0 is not None and not (math.isfinite(args.theta0) and lo <= args.theta0 <= hi):
        raise ValueError(f"--theta0 = {args.theta0} rad is outside the model's valid range [{lo}, {hi}] rad "
                         "(MODEL.md §5); start inside it (the default is the equilibrium of the initial inputs)")
    M = params.n_muscles
    kw = dict(u_h=args.u_h, M_e=wj.sinusoid(args.tremor_amplitude, args.tremor_frequency))
    if args.fes_amplitude is not None:
        kw["pulses"] = dict(amplitude=list(args.fes_amplitude), pulse_width=args.fes_width or 250e-6,
                            frequency=args.fes_frequency or 40.0)
    else:
        kw.update(e_af=0.2 if args.e_af is None else args.e_af, e_ae=0.2 if args.e_ae is None else args.e_ae)
    inputs = wj.make_inputs(M, **kw)
    variants = ["no_muscle", "full", "simplified"] if args.variant == "all" else [args.variant]
    out = start_output(args, args.out, params)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    flags = {}
    for v in variants:
        progress(f"simulating variant '{v}' for {args.duration} s (dt = {args.dt} s; first call compiles)")
        tr = wj.simulate(params, inputs, duration=args.duration, dt=args.dt, variant=v,
                         theta0=args.theta0, save_every=args.save_every)
        flags[v] = _check_trajectory(tr, params, v)
        arr = trajectory_arrays(tr, params.names)
        write_npz(out / f"trajectory_{v}.npz", muscles=list(params.names), **arr)
        write_csv(out / f"trajectory_{v}.csv", {k: arr[k] for k in arr},
                  header_comment=f"wristjax simulate, variant {v}; {TRAJECTORY_CSV_UNITS}")
        ax.plot(arr["t"], arr["theta"], lw=1.2, label=v.replace("_", " "), **VARIANT_STYLES.get(v, {}))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("θ [rad] (+ flexion)")
    ax.set_title(f"tremor {args.tremor_amplitude} N·m at {args.tremor_frequency} Hz")
    ax.legend()
    save_figure(fig, out / "theta.png")
    write_json(out / "flags.json", flags)
    progress(f"wrote {', '.join(sorted(p.name for p in out.iterdir()))} to {out}/")
    return 0


def _check_args(args) -> None:
    """Reject nonsense before any work, naming the flag and its unit."""
    if args.fes_amplitude is not None and (args.e_af is not None or args.e_ae is not None):
        raise ValueError("--fes-amplitude (pulse trains) and --e-af/--e-ae (direct excitation) are two ways to "
                         "give the FES: use one")
    for flag, v in (("--e-af", args.e_af), ("--e-ae", args.e_ae), ("--u-h", args.u_h)):
        if v is not None and not (math.isfinite(v) and 0.0 <= v <= 1.0):
            raise ValueError(f"{flag} = {v} must lie in [0, 1]")
    if not (math.isfinite(args.tremor_frequency) and args.tremor_frequency >= 0.0):
        raise ValueError(f"--tremor-frequency = {args.tremor_frequency} Hz must be >= 0")
    if not math.isfinite(args.tremor_amplitude):
        raise ValueError(f"--tremor-amplitude = {args.tremor_amplitude} N·m must be finite")
    check_positive("--fes-frequency", args.fes_frequency, "Hz")
    if args.fes_frequency is not None and args.fes_frequency > MAX_PULSE_FREQUENCY:
        raise ValueError(f"--fes-frequency = {args.fes_frequency} Hz is above the {MAX_PULSE_FREQUENCY:g} Hz the "
                         "pulse integration is sized for")
    check_positive("--fes-width", args.fes_width, "s")
    if args.fes_amplitude is None:
        for flag, v in (("--fes-width", args.fes_width), ("--fes-frequency", args.fes_frequency)):
            if v is not None:
                raise ValueError(f"{flag} sets the pulse trains of --fes-amplitude I_F I_E [A]; without "
                                 "--fes-amplitude it has no effect (the FES is then --e-af/--e-ae)")
    else:
        if not all(math.isfinite(a) and a >= 0.0 for a in args.fes_amplitude):
            raise ValueError(f"--fes-amplitude = {list(args.fes_amplitude)} A must be >= 0 on both channels")
        width, freq = args.fes_width or 250e-6, args.fes_frequency or 40.0
        if not width < 1.0 / freq:
            raise ValueError(f"--fes-width = {width} s must be shorter than the pulse period "
                             f"1/--fes-frequency = {1.0 / freq:g} s")
    if not (math.isfinite(args.duration) and args.duration > 0.0):
        raise ValueError(f"--duration = {args.duration} s must be > 0")
    if not (math.isfinite(args.dt) and args.dt > 0.0):
        raise ValueError(f"--dt = {args.dt} s must be > 0")
    if args.save_every < 1:
        raise ValueError(f"--save-every = {args.save_every} must be >= 1")
    n_steps = args.duration / args.dt
    if n_steps > MAX_STEPS:
        raise ValueError(f"--duration = {args.duration} s at --dt = {args.dt} s is {n_steps:.3g} integration steps, "
                         f"more than this command runs ({MAX_STEPS:.0e}); shorten --duration or raise --dt")
    gib = n_steps / args.save_every * BYTES_PER_SAMPLE / 2**30
    if gib > MAX_OUTPUT_GIB:
        raise ValueError(f"--duration = {args.duration} s with --dt = {args.dt} s and --save-every = "
                         f"{args.save_every} keeps {n_steps / args.save_every:.3g} samples (~{gib:.0f} GiB per "
                         f"variant, above {MAX_OUTPUT_GIB} GiB); raise --save-every or shorten --duration")


def _check_trajectory(tr, params, variant: str) -> dict:
    """Flags of one trajectory; ValueError (exit 2, nothing written for it) when it is not finite,
    a warning on stderr when it left the valid range (usable: beyond it the geometry is a linear
    continuation, MODEL.md §5)."""
    ext = [float(x) for x in tr.theta_extent[-1]]
    if not bool(tr.finite):
        bad = int(np.argmax(~np.isfinite(np.asarray(tr.theta))))
        raise ValueError(f"variant {variant}: the trajectory is not finite (θ is NaN/inf from t = "
                         f"{float(tr.t[bad]):.4g} s); nothing was written for it.  Check --theta0, --dt and the inputs")
    left = bool(tr.left_range(params))
    if left:
        print(f"wristjax simulate: warning: variant {variant} left the valid range "
              f"[{float(params.joint.theta_min)}, {float(params.joint.theta_max)}] rad (θ reached "
              f"[{ext[0]:.3f}, {ext[1]:.3f}] rad); beyond it the geometry is a linear continuation (MODEL.md §5). "
              "Flagged in flags.json", file=sys.stderr)
    return {"finite": True, "left_valid_range": left, "theta_min_reached_rad": ext[0], "theta_max_reached_rad": ext[1]}
