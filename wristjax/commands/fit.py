"""``wristjax fit RECORDING [RECORDING ...] --free NAMES --out DIR``: fit the model to recordings.

Writes into ``--out``: ``params.toml`` (fitted parameters, :func:`wristjax.save_params`
format), ``report.md`` (estimates ± standard errors, correlations, identifiability
warnings), ``fit.json``, ``residuals.npz`` and the figures ``fit_rate.png``
(recorded vs fitted angular rate) and ``loss_history.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import numpy as np

import wristjax as wj

from ..handles import split_handle
from ..inference import fit, save_fit
from ..inference.problem import parse_free
from ..io import save_figure
from ..params import JOINT_FIELDS, MUSCLE_FIELDS
from ..params_io import save_params
from ..trajectory import DEFAULT_DT
from ._common import add_shared_options, check_int, check_positive, load_params_from_args, progress, start_output
from ._truth import read_truth, truth_values
from ..plotting import pyplot


def register(sub) -> None:
    p = sub.add_parser(
        "fit",
        help="fit free model/drive parameters to gyroscope recordings (estimates ± s.e., figures)",
        description="Fit the wrist model to one or several recordings (CSV/NPZ in the wristjax-recording-1 "
        "format; see wristjax.data).  Free parameters by name: a per-muscle field alone is a scale "
        "factor for all muscles (e.g. F0), F0[FCR] one muscle's value, joint fields (J, k_p, b_p) their "
        "value, drive parameters tremor_amplitude [N m], tremor_frequency [Hz], tremor_phase [rad], "
        "bias [rad/s], drift [rad/s^2] (NAME@k for recording k only, NAME@* one per recording).",
    )
    p.add_argument("recordings", nargs="+", type=Path, help="recording file(s), .csv or .npz")
    p.add_argument("--free", required=True, help="comma-separated free parameter names, e.g. J,b_p,F0,bias")
    add_shared_options(p, "results/fit", "output folder; --params/--set give the starting parameters")
    p.add_argument("--variant", default="full", choices=["full", "simplified", "no_muscle"],
                   help="model variant (default: %(default)s)")
    p.add_argument("--method", default="adam", choices=["adam", "lbfgs", "lm"],
                   help="optimiser: adam (default), lbfgs, or lm (Levenberg-Marquardt; fastest for few parameters)")
    p.add_argument("--n-steps", type=int, default=None, help="maximum optimiser steps (default: 300 adam, "
                   "100 lbfgs, 50 lm)")
    p.add_argument("--lr", type=float, default=0.02, help="Adam learning rate in log units (default: %(default)s)")
    p.add_argument("--restarts", type=int, default=None, help="starts, batched (default: 4 for --method lm, "
                   "1 otherwise; see wristjax.fit)")
    p.add_argument("--seed", type=int, default=0, help="seed of the restart perturbations (default: %(default)s)")
    p.add_argument("--dt", type=float, default=DEFAULT_DT, help="integration step [s] (default: %(default)s)")
    p.add_argument("--max-step", type=float, default=0.5,
                   help="lm: bound on one step's change of a log/logit coordinate or phase (default: %(default)s)")
    p.add_argument("--se-tol", type=float, default=0.01,
                   help="lm: stop when the remaining Gauss-Newton step is below this many standard errors "
                        "(default: %(default)s)")
    p.add_argument("--tremor-amplitude", type=float, default=None,
                   help="start value of the tremor moment amplitude [N m] (default: none, 0.05 when free)")
    p.add_argument("--tremor-frequency", type=float, default=None,
                   help="start value of the tremor frequency [Hz] (default: spectral peak of the recording)")
    p.add_argument("--sigma-rate", type=float, default=0.02,
                   help="angular-rate noise scale [rad/s] weighting its residuals (default: %(default)s)")
    p.add_argument("--sigma-angle", type=float, default=0.005,
                   help="angle noise scale [rad] weighting its residuals (default: %(default)s)")
    p.add_argument("--truth", type=Path, default=None,
                   help="optional truth for a 'true' column in the report: a JSON {name: true value}, or the "
                        "layout of tests/data/truth.json (params file + per-recording drive)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    plt = pyplot()


    _check_args(args)
    truth = read_truth(args.truth) if args.truth is not None else None
    params = load_params_from_args(args)
    recs = [wj.load_recording(r) for r in args.recordings]
    drive0 = {}
    if args.tremor_amplitude is not None:
        drive0["tremor_amplitude"] = args.tremor_amplitude
    if args.tremor_frequency is not None:
        drive0["tremor_frequency"] = args.tremor_frequency
    try:  # the free names, checked before the banner (the fit resolves them again)
        parse_free(args.free, params, len(recs), drive0=drive0)
    except ValueError as e:
        raise ValueError(f"--free {args.free}: {str(e).removeprefix('free: ')}") from None
    progress(f"fitting {len(recs)} recording(s) ({', '.join(r.label for r in recs)}), free: {args.free}; "
             f"variant {args.variant}, method {args.method} (the first step compiles)")
    res = fit(recs, params, free=args.free, drive0=drive0 or None, variant=args.variant, dt=args.dt,
              method=args.method, n_steps=args.n_steps, learning_rate=args.lr, n_restarts=args.restarts,
              key=jax.random.PRNGKey(args.seed), sigma_rate=args.sigma_rate, sigma_angle=args.sigma_angle,
              max_step=args.max_step, se_tol=args.se_tol, progress=progress)
    out = start_output(args, args.out, params)
    truth = truth_values(truth, res.names, params, args.recordings) if truth is not None else None
    paths = save_fit(res, out, truth=truth)
    fitted = [n for n in res.names if split_handle(n)[0] in MUSCLE_FIELDS + JOINT_FIELDS]
    save_params(res.params, out / "params.toml", fitted=fitted)  # fitted values labelled FITTED, not EXACT
    # figures
    n = len(recs)
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.8 * n), squeeze=False)
    for i, rec in enumerate(recs):
        ax = axes[i, 0]
        ax.plot(rec.t, rec.angular_rate, color="0.5", lw=0.8, label="recorded")
        ax.plot(rec.t, res.model_rate[i], "r--", lw=1.0, label="fitted model")
        ax.set_ylabel("angular rate [rad/s]\n(+ flexion)")
        ax.set_title(rec.label, fontsize=9)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    save_figure(fig, out / "fit_rate.png")
    fig, ax = plt.subplots(figsize=(6, 3.5))
    h = np.asarray(res.loss_history)
    ax.semilogy(np.arange(1, h.shape[0] + 1), h, lw=1)
    ax.set_xlabel("step")
    ax.set_ylabel("loss (mean squared weighted residual)")
    ax.set_title(f"{res.method}: final best loss {res.loss:.4g}")
    save_figure(fig, out / "loss_history.png")
    print(res.summary())
    print(res.table(truth))
    progress(f"final loss {res.loss:.6g}; wrote {', '.join(sorted(p.name for p in paths.values()))}, "
             f"fit_rate.png, loss_history.png to {out}/")
    return 0 if res.status != "diverged" else 1


def _check_args(args) -> None:
    """Every flag in range before any work (one line naming the flag and its unit)."""
    check_positive("--dt", args.dt, "s", allow_none=False)
    check_positive("--tremor-frequency", args.tremor_frequency, "Hz")
    check_positive("--tremor-amplitude", args.tremor_amplitude, "N·m", allow_zero=True)
    check_int("--n-steps", args.n_steps, 1)
    check_int("--restarts", args.restarts, 1)
    for flag, v, unit in (("--lr", args.lr, ""), ("--max-step", args.max_step, ""), ("--se-tol", args.se_tol, ""),
                          ("--sigma-rate", args.sigma_rate, "rad/s"), ("--sigma-angle", args.sigma_angle, "rad")):
        check_positive(flag, v, unit, allow_none=False)
    if not args.free.strip():
        raise ValueError("--free: give at least one parameter name, e.g. --free J,b_p")

