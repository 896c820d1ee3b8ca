"""Options and helpers shared by several commands."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..params import default_params, load_params
from ..progress import report as progress  # noqa: F401  the one progress idiom (the CLI shows it)


def add_params_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", type=Path, default=None,
                   help="parameter file (TOML, as written by wristjax.save_params); default: built-in defaults")
    p.add_argument("--muscles", default="FCR,ECRL,ECRB",
                   help="comma-separated muscles for the default parameters (FCR, ECRL, ECRB, ECU, FCU); "
                        "ignored with --params (default: %(default)s)")


def load_params_from_args(args):
    if args.params is not None:
        return load_params(args.params)
    return default_params(tuple(m.strip() for m in args.muscles.split(",") if m.strip()))


