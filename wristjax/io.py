"""Atomic output writers (temp file, then rename) shared by the commands and sweeps.

An interrupted job never leaves a half-written file under its final name.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import tomllib
from pathlib import Path

import numpy as np

__all__ = ["atomic_path", "write_npz", "write_csv", "write_json", "save_figure", "trajectory_arrays", "read_toml",
           "TRAJECTORY_CSV_UNITS"]

#: the units line of every trajectory CSV (the :func:`trajectory_arrays` columns; l_m, l_if are not metres)
TRAJECTORY_CSV_UNITS = (
    "units: t s, theta rad, omega rad/s, F_* N, moment_* and M_* N·m; l_m_* (fibre) and l_if_* (intrafusal "
    "fibre) in units of the muscle's optimal fibre length l0 (dimensionless, not metres); eps_* strains, "
    "excitations and activations dimensionless")


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary sibling path; on success rename it onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_npz(path, **arrays) -> Path:
    """Write arrays to ``path`` (.npz) atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **{k: np.asarray(v) for k, v in arrays.items()})
    return Path(path)


def write_csv(path, columns: dict, header_comment: str | None = None) -> Path:
    """Write equal-length 1-D columns to a CSV atomically (optional '# ' comment first line)."""
    cols = {k: np.asarray(v).reshape(-1) for k, v in columns.items()}
    n = {len(v) for v in cols.values()}
    if len(n) > 1:
        raise ValueError(f"write_csv: columns have different lengths {n}")
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            if header_comment:
                for line in header_comment.splitlines():
                    fh.write(f"# {line}\n")
            w = csv.writer(fh)
            w.writerow(list(cols))
            for row in zip(*cols.values()):
                w.writerow([f"{float(x):.10g}" for x in row])
    return Path(path)


def write_json(path, obj) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, default=float) + "\n")
    return Path(path)


def save_figure(fig, path, dpi: int = 120) -> Path:
    """Save a matplotlib figure atomically (format from the suffix) and close it."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png", bbox_inches="tight")
    plt.close(fig)
    return path


def trajectory_arrays(traj, names=None) -> dict:
    """A Trajectory as a dict of numpy arrays; per-muscle (T, M) fields split as NAME_MUSCLE, the
    running θ extent (T, 2) as ``theta_min_so_far`` / ``theta_max_so_far``."""
    out = {}
    for field in traj.__dataclass_fields__:
        v = np.asarray(getattr(traj, field))
        if field == "theta_extent":
            out["theta_min_so_far"], out["theta_max_so_far"] = v[..., 0], v[..., 1]
        elif v.ndim == 2 and names is not None:
            for i, n in enumerate(names):
                out[f"{field}_{n}"] = v[:, i]
        else:
            out[field] = v
    return out


def read_toml(path, what: str) -> dict:
    """Parse a TOML file; ValueError naming ``what`` (e.g. "sweep file") when it is missing or malformed."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{what} {p} does not exist")
    try:
        return tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{what} {p} is not valid TOML: {e}") from None
