"""Command-line interface: ``wristjax <command> [options]`` (``wristjax --help``).

Each command lives in its own module under :mod:`wristjax.commands` and exposes
``register(subparsers)``; the list below is the whole registry.  The CLI enables
float64 (``jax_enable_x64``) before any computation (solves need it) and a persistent
XLA compilation cache in ``~/.cache/wristjax/xla`` (``WRISTJAX_CACHE_DIR``; "off" to
disable), so only the first run pays for compilation.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import sys
from pathlib import Path

import jax

from .backend import use_exact_cpu_fusions
from .progress import enable_console

COMMANDS = ("run", "simulate", "sweep", "tremor", "fit", "impedance", "imu", "prescribe")


def _version() -> str:
    try:
        return importlib.metadata.version("wristjax")
    except importlib.metadata.PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wristjax",
        description="Differentiable JAX simulator of the FES-driven wrist (Bó et al. co-contraction model). "
        "All quantities in SI units (rad, s, N, m, N·m).",
    )
    parser.add_argument("--float32", action="store_true",
                        help="compute in float32 instead of the default float64 (faster, less accurate)")
    parser.add_argument("--version", action="version", version=f"wristjax {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"wristjax.commands.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"wristjax.commands.{name}":
                continue  # command not part of this build
            raise
        mod.register(sub)
    return parser


def main(argv=None) -> int:
    use_exact_cpu_fusions()  # before JAX starts its backend (wristjax.backend)
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.float32:
        jax.config.update("jax_enable_x64", True)
    cache = os.environ.get("WRISTJAX_CACHE_DIR", str(Path.home() / ".cache" / "wristjax" / "xla"))
    if cache and cache.lower() != "off":
        # persistent XLA compilation cache: a second run skips most compilation
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    enable_console()
    try:
        return int(args.func(args) or 0)
    except ValueError as e:
        print(f"wristjax {args.command}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a missing file, a folder that cannot be written: one line, no traceback
        print(f"wristjax {args.command}: error: {e.strerror or e}: {e.filename or ''}".rstrip(": "), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"wristjax {args.command}: interrupted; files already written are complete (they are written "
              "atomically), a sweep resumes from its last finished chunk", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
