"""``wristjax simulate``: one simulation (or the three variants side by side) to files."""

from __future__ import annotations

import argparse
from pathlib import Path

import wristjax as wj

from ..io import save_figure, trajectory_arrays, write_csv, write_npz
from ..trajectory import DEFAULT_DT
from ._common import add_params_options, load_params_from_args, progress


def register(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate the wrist and write the trajectory (NPZ + CSV) and a plot of θ(t)",
        description="Simulate the wrist model under constant drive / FES and a sinusoidal external "
        "(tremor) moment; writes trajectory_<variant>.npz/.csv and theta.png into --out.",
    )
    add_params_options(p)
    p.add_argument("--variant", default="all", choices=["full", "simplified", "no_muscle", "all"],
                   help="model variant; 'all' runs the three side by side (default: %(default)s)")
    p.add_argument("--duration", type=float, default=2.0, help="simulated time [s] (default: %(default)s)")
    p.add_argument("--dt", type=float, default=DEFAULT_DT,
                   help="integration step [s]; must divide the reflex delays (default: %(default)s)")
    p.add_argument("--save-every", type=int, default=5, help="keep every n-th step (default: %(default)s)")
    p.add_argument("--u-h", type=float, default=0.0, help="descending drive u_h for every muscle, in [0, 1]")
    p.add_argument("--e-af", type=float, default=0.2,
                   help="FES excitation of the flexor channel, in [0, 1] (default: %(default)s)")
    p.add_argument("--e-ae", type=float, default=0.2,
                   help="FES excitation of the extensor channel, in [0, 1] (default: %(default)s)")
    p.add_argument("--fes-amplitude", type=float, nargs=2, default=None, metavar=("I_F", "I_E"),
                   help="instead of --e-af/--e-ae: pulse amplitudes [A] of the flexor and extensor channel")
    p.add_argument("--fes-width", type=float, default=250e-6, help="pulse width [s] (default: %(default)s)")
    p.add_argument("--fes-frequency", type=float, default=40.0, help="pulse frequency [Hz] (default: %(default)s)")
    p.add_argument("--tremor-amplitude", type=float, default=0.1,
                   help="amplitude of the sinusoidal external moment [N·m] (default: %(default)s)")
    p.add_argument("--tremor-frequency", type=float, default=5.0, help="tremor frequency [Hz] (default: %(default)s)")
    p.add_argument("--theta0", type=float, default=None,
                   help="initial angle [rad]; default: the equilibrium of the initial inputs")
    p.add_argument("--out", type=Path, default=Path("results/simulate"), help="output folder (default: %(default)s)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415


    params = load_params_from_args(args)
    M = params.n_muscles
    kw = dict(u_h=args.u_h, M_e=wj.sinusoid(args.tremor_amplitude, args.tremor_frequency))
    if args.fes_amplitude is not None:
        kw["pulses"] = dict(amplitude=list(args.fes_amplitude), pulse_width=args.fes_width,
                            frequency=args.fes_frequency)
    else:
        kw.update(e_af=args.e_af, e_ae=args.e_ae)
    inputs = wj.make_inputs(M, **kw)
    variants = ["no_muscle", "full", "simplified"] if args.variant == "all" else [args.variant]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    colors = {"no_muscle": "k", "full": "r", "simplified": "g"}
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for v in variants:
        progress(f"simulating variant '{v}' for {args.duration} s (dt = {args.dt} s; first call compiles)")
        tr = wj.simulate(params, inputs, duration=args.duration, dt=args.dt, variant=v,
                         theta0=args.theta0, save_every=args.save_every)
        arr = trajectory_arrays(tr, params.names)
        write_npz(out / f"trajectory_{v}.npz", muscles=list(params.names), **arr)
        write_csv(out / f"trajectory_{v}.csv", {k: arr[k] for k in arr},
                  header_comment=f"wristjax simulate, variant {v}; SI units (s, rad, rad/s, N, N·m)")
        ax.plot(arr["t"], arr["theta"], colors.get(v, None), lw=1, label=v)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("θ [rad] (+ flexion)")
    ax.set_title(f"tremor {args.tremor_amplitude} N·m at {args.tremor_frequency} Hz")
    ax.legend()
    save_figure(fig, out / "theta.png")
    progress(f"wrote {', '.join(sorted(p.name for p in out.iterdir()))} to {out}/")
    return 0
