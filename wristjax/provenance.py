"""Provenance of an output folder: ``provenance.json`` (version, git commit, command line) and the parameters.

:func:`write_provenance` is the one helper every command calls for each folder it writes: it records
the wristjax version, the git commit of the source tree when there is one (``null`` without git or
outside a checkout, never an error), the exact command line, the Python / JAX versions and the
floating precision, and writes the parameters used as ``params_used.toml`` beside it
(:func:`wristjax.save_params` format, loadable with ``--params``).
"""

from __future__ import annotations

import functools
import importlib.metadata
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

import jax

from .io import write_json
from .params_io import save_params

__all__ = ["version", "git_commit", "provenance", "write_provenance", "PARAMS_FILE"]

PARAMS_FILE = "params_used.toml"


def version() -> str:
    """The installed wristjax version ("unknown (not installed)" from a bare source tree)."""
    try:
        return importlib.metadata.version("wristjax")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed)"


@functools.lru_cache(maxsize=1)
def git_commit() -> dict:
    """``{"commit": sha or None, "dirty": bool or None}`` of the source tree holding this package."""
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10)
        if sha.returncode != 0:
            return {"commit": None, "dirty": None}
        st = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                            capture_output=True, text=True, timeout=10)
        return {"commit": sha.stdout.strip(), "dirty": bool(st.stdout.strip()) if st.returncode == 0 else None}
    except (OSError, subprocess.SubprocessError):  # no git, or it hangs
        return {"commit": None, "dirty": None}


def provenance(command_line=None, params=None) -> dict:
    """The provenance record (a JSON-able dict).

    Args:
        command_line: the argv list (``["wristjax", "simulate", ...]``) or None for ``sys.argv``.
        params: the :class:`~wristjax.params.Params` used, or None.
    """
    argv = list(sys.argv) if command_line is None else [str(a) for a in command_line]
    g = git_commit()
    return {
        "wristjax_version": version(),
        "git_commit": g["commit"],
        "git_dirty": g["dirty"],
        "command_line": shlex.join(argv),
        "argv": argv,
        "python": platform.python_version(),
        "jax": jax.__version__,
        "float64": bool(jax.config.read("jax_enable_x64")),
        "muscles": list(params.names) if params is not None else None,
        "params_file": PARAMS_FILE if params is not None else None,
        "written_at_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def write_provenance(out, *, params=None, command_line=None) -> Path:
    """Write ``out/provenance.json`` and, with ``params``, ``out/params_used.toml``; returns the JSON path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if params is not None:
        save_params(params, out / PARAMS_FILE)
    return write_json(out / "provenance.json", provenance(command_line, params))
