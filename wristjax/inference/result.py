"""The outcome of a fit and how it is written to disk."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io import atomic_path, write_json, write_npz
from ..params import Params, save_params

__all__ = ["FitResult", "save_fit"]


def parameter_table(names, units, start, estimates, stderr, extra, truth=None) -> str:
    """The markdown table of a fit's parameters (both fits' ``table``).

    Args:
        names, units, start, estimates, stderr: per parameter; extra: (column title, per-parameter
        strings); truth: optional {name: true value} (a "true" column, "-" where missing).
    """
    title, cells = extra
    out = [f"| parameter | unit | start | estimate ± s.e. | {title} |" + (" true |" if truth else ""),
           "|---|---|---|---|---|" + ("---|" if truth else "")]
    for i, n in enumerate(names):
        row = f"| `{n}` | {units[i]} | {start[i]:.5g} | {estimates[i]:.5g} ± {stderr[i]:.2g} | {cells[i]} |"
        if truth:
            tv = truth.get(n)
            row += f" {tv:.5g} |" if tv is not None else " - |"
        out.append(row)
    return "\n".join(out)


@dataclass
class FitResult:
    """Outcome of :func:`fit`.

    Attributes:
        params: fitted :class:`~wristjax.params.Params` (write with :func:`wristjax.save_params`).
        drive: fitted drive values, name -> (R,) array, one per recording.
        names: free parameter names (P,); ``units`` their units.
        start: starting values (P,), natural units (best restart's start).
        estimates: fitted values (P,), natural units.
        stderr: standard errors (P,) (inf where not identifiable).
        cov: covariance (P, P); ``corr``: correlation matrix (P, P).
        singular_values: of the column-normalised Jacobian, descending (P,).
        unidentifiable: descriptions of poorly identified combinations ([] if none).
        loss: best loss (mean squared weighted residual); ``sigma2``: Σr²/(N − P).
        loss_history: (n_steps, n_restarts) loss at each step (NaN after a restart stopped).
        param_history: (n_steps, n_restarts, P) the point (natural units) whose loss is
            ``loss_history`` (for LM: the trial point of that step, accepted or not).
        gn_step_se: (n_steps, n_restarts) lm: length of the undamped Gauss-Newton step
            still to go from the current accepted point, in standard errors (the
            stopping rule ``se_tol``); NaN for adam / lbfgs.
        restart_losses: best loss of each restart; ``best_restart``: its index.
        residuals: per recording, the weighted angular-rate residuals at the best point
            (and ``residuals_angle`` where an angle was recorded, else None).
        model_rate, model_angle: per recording, the fitted model's rate [rad/s] (with
            bias/drift) and angle [rad] (None where no angle was recorded) at the
            recording's times.
        status: "converged", "max_steps", "diverged" or "stalled"; ``message``: why.
        n_steps: optimiser steps taken; ``method``; ``wall_time`` [s]; ``n_data``: N.
    """

    params: Params
    drive: dict
    names: list
    units: list
    start: np.ndarray
    estimates: np.ndarray
    stderr: np.ndarray
    cov: np.ndarray
    corr: np.ndarray
    singular_values: np.ndarray
    unidentifiable: list
    loss: float
    sigma2: float
    loss_history: np.ndarray
    param_history: np.ndarray
    gn_step_se: np.ndarray
    restart_losses: np.ndarray
    best_restart: int
    residuals: list
    residuals_angle: list
    model_rate: list
    model_angle: list
    status: str
    message: str
    n_steps: int
    method: str
    wall_time: float
    n_data: int
    recordings: list = field(default_factory=list, repr=False)

    def table(self, truth: dict | None = None) -> str:
        """Markdown table: parameter, unit, start, estimate ± s.e., relative s.e. (and truth)."""
        rel = [f"{100 * abs(se / est):.2g} %" if est != 0 else "inf %" for est, se in zip(self.estimates, self.stderr)]
        return parameter_table(self.names, self.units, self.start, self.estimates, self.stderr, ("rel. s.e.", rel),
                               truth)

    def summary(self) -> str:
        """A few lines: status, loss, σ̂², N, and the identifiability warnings."""
        lines = [f"status: {self.status} ({self.message})",
                 f"method {self.method}, {self.n_steps} steps, {self.wall_time:.1f} s; best loss {self.loss:.6g} "
                 f"(restart {self.best_restart}), sigma^2 = {self.sigma2:.4g}, N = {self.n_data}, "
                 f"P = {len(self.names)}"]
        for u in self.unidentifiable:
            lines.append(f"not identifiable: {u}")
        return "\n".join(lines)


def save_fit(result: FitResult, out_dir, *, truth: dict | None = None) -> dict:
    """Write a fit's outputs into ``out_dir``: ``params.toml`` (:func:`wristjax.save_params`
    format), ``report.md`` (estimates ± s.e., correlations, warnings), ``fit.json``
    (all numbers), ``residuals.npz`` (per recording: t, recorded and model rate,
    residuals, loss history).  Returns {kind: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    save_params(result.params, out / "params.toml")
    paths["params"] = out / "params.toml"
    lines = ["# wristjax fit report", "", result.summary().replace("\n", "\n\n"), "",
             "## Estimates (Gauss–Newton standard errors)", "", result.table(truth), "",
             "Drive values per recording: " + ", ".join(
                 f"{k} = {np.array2string(np.asarray(v), precision=5)}" for k, v in result.drive.items()), ""]
    if len(result.names) > 1:
        lines += ["## Correlation matrix", "", "| | " + " | ".join(f"`{n}`" for n in result.names) + " |",
                  "|---|" + "---|" * len(result.names)]
        for i, n in enumerate(result.names):
            lines.append(f"| `{n}` | " + " | ".join(f"{c:+.3f}" for c in result.corr[i]) + " |")
        lines.append("")
    lines += ["Relative singular values of the column-normalised Jacobian: "
              + ", ".join(f"{s:.3g}" for s in result.singular_values), ""]
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    paths["report"] = out / "report.md"
    write_json(out / "fit.json", dict(
        names=result.names, units=result.units, start=result.start.tolist(), estimates=result.estimates.tolist(),
        stderr=[float(s) for s in result.stderr], corr=np.nan_to_num(result.corr, nan=0.0).tolist(),
        cov=result.cov.tolist(), singular_values=result.singular_values.tolist(),
        unidentifiable=result.unidentifiable, loss=result.loss, sigma2=result.sigma2, status=result.status,
        message=result.message, n_steps=result.n_steps, method=result.method, wall_time=result.wall_time,
        drive={k: np.asarray(v).tolist() for k, v in result.drive.items()},
        recordings=[r.source or r.label for r in result.recordings], truth=truth))
    paths["json"] = out / "fit.json"
    arrs = {"loss_history": result.loss_history}
    for i, rec in enumerate(result.recordings):
        arrs[f"t_{i}"] = rec.t
        arrs[f"rate_recorded_{i}"] = rec.angular_rate
        arrs[f"rate_model_{i}"] = result.model_rate[i]
        if result.model_angle[i] is not None:
            arrs[f"angle_model_{i}"] = result.model_angle[i]
        arrs[f"residual_{i}"] = result.residuals[i]
    write_npz(out / "residuals.npz", **arrs)
    paths["residuals"] = out / "residuals.npz"
    return paths
