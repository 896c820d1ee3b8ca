"""Options and helpers shared by every command.

The shared option set (``--params``, ``--muscles``, ``--set``, ``--float32``, ``--out``) is accepted
before or after the command name (``wristjax --float32 simulate`` = ``wristjax simulate --float32``):
:func:`add_shared_options` adds it to the main parser (``dest`` prefixed ``pre_``) and to every
command's parser, both with suppressed defaults, and :func:`merge_shared` joins the two after parsing
(``--set`` from both places, in order; any other option given in both places must agree).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ..params import default_params
from ..params_io import DEFAULT_MUSCLES, apply_settings, load_params
from ..progress import report as progress  # noqa: F401  the one progress idiom (the CLI shows it)
from ..provenance import write_provenance

SHARED = ("params", "muscles", "set", "float32", "out")
PRE = "pre_"


def add_shared_options(p: argparse.ArgumentParser, out_default=None, out_help: str = "output folder",
                       dest_prefix: str = "") -> None:
    """Add the shared options to ``p``; ``out_default`` is the command's default ``--out`` (None: its own rule)."""
    S = argparse.SUPPRESS
    g = p.add_argument_group("shared options (accepted before or after the command)")
    g.add_argument("--params", type=Path, default=S, dest=dest_prefix + "params", metavar="FILE",
                   help="parameter file (TOML); a partial file gives only what it changes, the rest comes from "
                        "its 'base' file or the defaults (wristjax params --write FILE writes them all)")
    g.add_argument("--muscles", default=S, dest=dest_prefix + "muscles", metavar="NAMES",
                   help="comma-separated muscles (FCR, ECRL, ECRB, ECU, FCU) when --params names none "
                        f"(default: {','.join(DEFAULT_MUSCLES)})")
    g.add_argument("--set", action="append", default=S, dest=dest_prefix + "set", metavar="NAME=VALUE",
                   help="set one parameter, SI units (repeatable): J=0.005 (kg m^2), 'F0[FCR]=450' (N), "
                        "k_rfs=0 (every muscle), 'lmt_coef[ECRL,2]=-1e-3'")
    g.add_argument("--float32", action="store_true", default=S, dest=dest_prefix + "float32",
                   help="compute in float32 instead of the default float64 (faster, less accurate)")
    g.add_argument("--out", type=Path, default=S, dest=dest_prefix + "out", metavar="DIR",
                   help=out_help + (f" (default: {out_default})" if out_default is not None else ""))
    if not dest_prefix:
        p.set_defaults(out_default=out_default)


def merge_shared(args: argparse.Namespace) -> argparse.Namespace:
    """Join the shared options given before and after the command into ``args`` (in place)."""
    for name in SHARED:
        pre = getattr(args, PRE + name, None)
        post = getattr(args, name, None)
        if hasattr(args, PRE + name):
            delattr(args, PRE + name)
        if name == "set":
            val = list(pre or []) + list(post or [])
        elif pre is not None and post is not None and pre != post:
            raise ValueError(f"--{name} is given before and after the command with different values "
                             f"({pre} and {post}); give it once")
        else:
            val = post if post is not None else pre
        if name == "float32":
            val = bool(val)
        if name == "out" and val is None:
            val = getattr(args, "out_default", None)
            val = None if val is None else Path(val)
        setattr(args, name, val)
    return args


def muscle_list(args) -> tuple | None:
    """``--muscles`` as a tuple of names (None when not given)."""
    if getattr(args, "muscles", None) is None:
        return None
    names = tuple(m.strip() for m in args.muscles.split(",") if m.strip())
    if not names:
        raise ValueError(f"--muscles {args.muscles!r}: give comma-separated names, e.g. FCR,ECRL,ECRB")
    return names


def load_params_from_args(args, settings: bool = True):
    """The parameters of a command: ``--params`` (or the defaults of ``--muscles``), then every ``--set``
    (unless ``settings`` is False)."""
    muscles = muscle_list(args)
    if args.params is not None:
        try:
            params = load_params(args.params, muscles=muscles)
        except ValueError as e:
            hint = " (--muscles)" if muscles is not None and "requested" in str(e) else ""
            raise ValueError(f"--params: {e}{hint}") from None
    else:
        try:
            params = default_params(muscles or DEFAULT_MUSCLES)
        except ValueError as e:
            raise ValueError(f"--muscles {args.muscles}: {e}") from None
    return apply_settings(params, args.set or [], "--set") if settings else params


def start_output(args, out, params=None) -> Path:
    """Create the output folder and write its ``provenance.json`` (and ``params_used.toml``)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_provenance(out, params=params, command_line=getattr(args, "command_line", None))
    return out


# ---------------------------------------------------------------------------------------------
# value checks: one line naming the flag and its unit
# ---------------------------------------------------------------------------------------------
def check_positive(flag: str, v, unit: str = "", *, allow_zero: bool = False, allow_none: bool = True) -> None:
    """ValueError unless ``v`` is finite and > 0 (>= 0 with ``allow_zero``); None passes with ``allow_none``."""
    if v is None and allow_none:
        return
    u = f" {unit}" if unit else ""
    ok = v is not None and math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        raise ValueError(f"{flag} = {v}{u} must be {'>= 0' if allow_zero else '> 0'}")


def check_int(flag: str, v, lo: int, allow_none: bool = True) -> None:
    """ValueError unless the integer ``v`` is >= ``lo``."""
    if v is None and allow_none:
        return
    if v is None or v < lo:
        raise ValueError(f"{flag} = {v} must be an integer >= {lo}")


def check_finite(flag: str, v, unit: str = "") -> None:
    if v is not None and not math.isfinite(v):
        raise ValueError(f"{flag} = {v}{(' ' + unit) if unit else ''} must be finite")


def check_unit_interval(flag: str, v) -> None:
    if v is not None and not (math.isfinite(v) and 0.0 <= v <= 1.0):
        raise ValueError(f"{flag} = {v} must lie in [0, 1]")
