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
import sys

import jax

from .backend import prepare_cpu_backend, use_compilation_cache
from .commands._common import PRE, add_shared_options, merge_shared
from .progress import enable_console
from .provenance import version

COMMANDS = ("run", "simulate", "sweep", "tremor", "fit", "impedance", "params", "imu", "prescribe")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wristjax",
        description="Differentiable JAX simulator of the FES-driven wrist (Bó et al. co-contraction model). "
        "All quantities in SI units (rad, s, N, m, N·m).  The shared options (--params, --muscles, --set, "
        "--float32, --out) are accepted before or after the command.",
    )
    add_shared_options(parser, dest_prefix=PRE)
    parser.add_argument("--version", action="version", version=f"wristjax {version()}")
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
    """Run the CLI on ``argv`` (default ``sys.argv[1:]``); returns the exit code (0 ok, 1 a failed fit,
    2 bad input or a meaningless result, 130 interrupted).  argparse's own errors exit with 2."""
    prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    args.command_line = ["wristjax", *argv]
    try:
        merge_shared(args)
    except ValueError as e:
        print(f"wristjax {args.command}: error: {e}", file=sys.stderr)
        return 2
    if not args.float32:  # (x64 is off by default in a fresh process; in-process callers keep theirs)
        jax.config.update("jax_enable_x64", True)
    use_compilation_cache()  # persistent XLA compilation cache: a second run skips most compilation
    enable_console()
    try:
        return int(args.func(args) or 0)
    except ValueError as e:
        print(f"wristjax {args.command}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a missing file, a folder that cannot be written: one line, no traceback
        print(f"wristjax {args.command}: error: {e.strerror or e}: {e.filename or ''}".rstrip(": "), file=sys.stderr)
        return 2
    except (MemoryError, jax.errors.JaxRuntimeError) as e:
        text = str(e)
        if not isinstance(e, MemoryError) and "Out of memory" not in text and "RESOURCE_EXHAUSTED" not in text:
            raise  # not a user's problem: a bug, keep its traceback
        what = text.splitlines()[0][-160:] if text else "MemoryError"
        print(f"wristjax {args.command}: error: out of memory ({what}); make the problem smaller (shorter "
              "--duration, larger --save-every, smaller grids)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"wristjax {args.command}: interrupted; files already written are complete (they are written "
              "atomically), a sweep resumes from its last finished chunk", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
