"""``wristjax params``: show or write the parameters a command would use (the documented defaults by default)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..params import parameter_table_markdown
from ..params_io import params_toml, save_params
from ._common import add_shared_options, load_params_from_args


def register(sub) -> None:
    p = sub.add_parser("params", help="show or write the parameters (defaults, or --params/--muscles/--set applied)",
                       description="Write the parameters that --params/--muscles/--set give (without them: the "
                       "documented defaults, every field with its unit and confidence) to FILE, or show them.  "
                       "Edit the file, or keep only the lines you change: a partial file loads with the rest "
                       "from the defaults.")
    add_shared_options(p, None, "unused by this command")
    p.add_argument("--write", type=Path, default=None, metavar="FILE", help="write them to FILE (TOML)")
    p.add_argument("--show", action="store_true", help="print them as TOML (the default without --write)")
    p.add_argument("--table", action="store_true", help="print the parameter table (unit, confidence, source)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.write is not None and args.write.exists() and args.write.is_dir():
        raise ValueError(f"--write {args.write} is a folder; give a file name, e.g. params.toml")
    params = load_params_from_args(args)
    if args.table:
        print(parameter_table_markdown(params.names))
    if args.write is not None:
        save_params(params, args.write)
        print(f"wrote the parameters of {', '.join(params.names)} to {args.write}", file=sys.stderr)
    if args.show or (args.write is None and not args.table):
        print(params_toml(params), end="")
    return 0
