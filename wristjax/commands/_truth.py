"""``fit --truth``: the true values of the free parameters, from a flat JSON or the shipped truth.json layout."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..handles import ParamSpec, nominal_values, parse_handle, split_handle
from ..params import JOINT_FIELDS, MUSCLE_FIELDS
from ..params_io import load_params


def read_truth(path) -> dict:
    """The ``--truth`` JSON: a flat {name: value} or the tests/data/truth.json layout (checked here, before work)."""
    try:
        truth = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"--truth {path}: cannot read a JSON object: {e}") from None
    if not isinstance(truth, dict):
        raise ValueError(f"--truth {path}: expected a JSON object")
    if "recordings" in truth or "params" in truth:  # the layout of scripts/make_test_recordings.py
        if not isinstance(truth.get("recordings", {}), dict) or not isinstance(truth.get("params", ""), str):
            raise ValueError(f"--truth {path}: 'params' must be a file name and 'recordings' an object "
                             "{recording file name: {drive: {...}}}")
        pfile = truth.get("params")
        tp = load_params(Path(path).parent / pfile) if pfile else None
        return {"_layout": "recordings", "params": tp, "recordings": truth.get("recordings", {}), "path": str(path)}
    bad = [k for k, v in truth.items() if isinstance(v, bool) or not isinstance(v, (int, float))]
    if bad:
        raise ValueError(f"--truth {path}: expected {{name: number}} or the tests/data/truth.json layout "
                         f"('params', 'recordings'); not numbers: {bad}")
    return {"_layout": "flat", "values": {k: float(v) for k, v in truth.items()}, "path": str(path)}


def truth_values(truth: dict, names, params0, recordings) -> dict:
    """{free name: true value} in the units of the report (a muscle field alone: the scale factor vs params0)."""
    if truth["_layout"] == "flat":
        vals = truth["values"]
    else:
        vals, tp = {}, truth["params"]
        drives = [truth["recordings"].get(Path(r).name, {}).get("drive", {}) for r in recordings]
        for n in names:
            base, idx, rec = split_handle(n)
            if base in MUSCLE_FIELDS + JOINT_FIELDS and tp is not None and rec is None:
                spec = ParamSpec((parse_handle(n, params0),), (n,))
                t0, p0 = float(nominal_values(tp, spec)[0]), float(nominal_values(params0, spec)[0])
                vals[n] = t0 / p0 if (base in MUSCLE_FIELDS and idx is None and p0 != 0) else t0
            elif rec is not None or base not in MUSCLE_FIELDS + JOINT_FIELDS:
                ks = range(len(drives)) if rec in (None, "*") else [int(rec)]
                got = {drives[k].get(base) for k in ks if k < len(drives)}
                if len(got) == 1 and None not in got:
                    vals[n] = float(got.pop())
    missing = [n for n in names if n not in vals]
    if missing:
        print(f"wristjax fit: warning: --truth {truth['path']} has no true value for {', '.join(missing)} "
              "(shown as '-')", file=sys.stderr)
    if "bias" in {split_handle(n)[0] for n in names} and truth["_layout"] == "recordings":
        print("wristjax fit: note: the truth file's bias is the walking gyro bias's starting value; a constant-bias "
              "fit estimates its time average", file=sys.stderr)
    return {n: vals[n] for n in names if n in vals}
