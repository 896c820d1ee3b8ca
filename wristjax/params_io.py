"""Parameter files (TOML): strict reading of full or partial files, writing, and ``NAME=VALUE`` overrides.

A parameter file gives only what it changes; everything else comes from a base file or from the
built-in defaults (:data:`wristjax.params.PARAMETER_TABLE`).  The smallest useful file::

    [joint]
    J = 0.004            # kg m^2

The full layout (every part optional; :func:`save_params` writes all of it)::

    base = "other.toml"  # start from this file (path relative to this one), not from the defaults
    [meta]
    format = "wristjax-params-1"
    muscles = ["FCR", "ECRL", "ECRB"]   # default: the base's muscles, else the caller's, else these three
    description = "free text"
    [joint]
    J = 0.004
    [muscles.FCR]        # one table per muscle of meta.muscles
    role = "flexor"      # flexor -> FES channel 0 (e_af), extensor -> channel 1 (e_ae)
    F0 = 450.0

Every name is checked: an unknown top-level key, table or field (``[jiont]``, ``[muscles.FCRR]``,
``l_shh = 1``) is a ``ValueError`` that names the file and lists the known names.  A muscle of the
library (``FCR, ECRL, ECRB, ECU, FCU``) takes its missing fields from the base or the defaults; any
other muscle name must give every field.

Overrides (``wristjax ... --set NAME=VALUE``, :func:`apply_settings`) use the parameter-handle
grammar of :mod:`wristjax.handles`: ``J=0.005``, ``F0[FCR]=450``, ``k_rfs=0`` (every muscle),
``lmt_coef[ECRL,2]=-1e-3``.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Iterable, Sequence

import jax.numpy as jnp
import numpy as np

from .handles import apply_handles, handle_label, parse_handle, split_handle
from .params import (
    EXTENSOR_CHANNEL,
    FLEXOR_CHANNEL,
    JOINT_FIELDS,
    MUSCLE_FIELDS,
    MUSCLES,
    PARAMETER_TABLE,
    RETIRED_FIELDS,
    JointParams,
    MuscleParams,
    Params,
    float_dtype,
    validate_params,
)

__all__ = ["save_params", "params_toml", "load_params", "apply_settings", "FORMAT", "TOP_LEVEL_KEYS", "META_KEYS",
           "DEFAULT_MUSCLES"]

FORMAT = "wristjax-params-1"
TOP_LEVEL_KEYS = ("base", "meta", "joint", "muscles")
META_KEYS = ("format", "muscles", "description")
DEFAULT_MUSCLES = ("FCR", "ECRL", "ECRB")
_ROW = {r["name"]: r for r in PARAMETER_TABLE}
_MUSCLE_KEYS = MUSCLE_FIELDS + ("role", "channel")


# --------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------
def _fmt(v) -> str:
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v.item()
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(u) for u in np.asarray(v).tolist()) + "]"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(float(v))


def _label(name: str, fitted: set, value, default) -> str:
    """FITTED, or the table confidence, marked CHANGED where the value is not the library default."""
    if name in fitted:
        return "FITTED"
    conf = _ROW[name]["confidence"]
    if default is None or np.allclose(np.asarray(value, float), np.asarray(default, float), rtol=1e-6, atol=0.0):
        return conf
    return f"{conf} default, CHANGED (default {_fmt(np.asarray(default, float))})"


def save_params(params: Params, path, *, fitted: Iterable[str] = ()) -> None:
    """Write a parameter set to a human-editable TOML file (atomically): :func:`params_toml`.

    Args:
        params: an unbatched :class:`~wristjax.params.Params`.
        path: destination file (``.toml``).
        fitted: handles whose values came from a fit (labelled ``FITTED``).
    """
    p = Path(path)
    text = params_toml(params, fitted=fitted)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(p)


def params_toml(params: Params, *, fitted: Iterable[str] = ()) -> str:
    """A parameter set as the text of a human-editable TOML file.

    Layout: a ``[meta]`` table with the muscle list, ``[joint]`` with the joint scalars,
    one ``[muscles.NAME]`` table per muscle; each value is followed by a comment giving
    its unit and confidence label (EXACT / RECON / RECALLED / ASSUMED, or FITTED for the
    handles listed in ``fitted``); a value that is not the library default (a ``--set``, an
    edited file) says ``CHANGED`` and gives the default.  Round-trips exactly through
    :func:`load_params`.

    Args:
        params: an unbatched :class:`~wristjax.params.Params`.
        fitted: parameter handles (``"J"``, ``"F0"``, ``"F0[FCR]"``) whose values came from a fit:
            labelled ``FITTED`` instead of their table confidence (``F0[*]``: every muscle).
    """
    mp, jp = params.muscles, params.joint
    fit_all, fit_one = set(), set()
    for h in fitted:
        field, idx, _ = split_handle(h, "fitted")
        muscle = -1 if idx == "*" else parse_handle(h, params, "fitted")[1]
        (fit_all if muscle < 0 else fit_one).add(field if muscle < 0 else (field, mp.names[muscle]))
    lines = [
        "# wristjax parameter file (SI units; curve shapes in Winters normalised units).",
        "# Symbols follow Bó et al. and ../shared/MODEL.md §8; comments give unit and confidence",
        "# (FITTED: estimated by wristjax fit, see report.md beside this file; CHANGED: not the library default,",
        "# so the confidence label describes the default, not this value).",
        "",
        "[meta]",
        f"format = \"{FORMAT}\"",
        f"muscles = {_fmt(list(mp.names))}",
        "",
        "[joint]",
    ]
    for k in JOINT_FIELDS:
        v = np.asarray(getattr(jp, k))
        lines.append(f"{k} = {_fmt(v)}  # {_ROW[k]['unit']}, {_label(k, fit_all, v, _ROW[k]['default'])}")
    for i, name in enumerate(mp.names):
        lines += ["", f"[muscles.{name}]",
                  f"role = \"{mp.roles[i]}\"  # flexor -> FES channel 0 (e_af), extensor -> channel 1 (e_ae)",
                  f"channel = {mp.channels[i]}"]
        mine = fit_all | {f for f, m in fit_one if m == name}
        lib = _library_muscle(name) if name in MUSCLES else {}
        for k in MUSCLE_FIELDS:
            v = np.asarray(getattr(mp, k))
            if v.ndim != (2 if k == "lmt_coef" else 1):
                raise ValueError(f"save_params expects an unbatched Params; field {k} has shape {v.shape}")
            lines.append(f"{k} = {_fmt(v[i])}  # {_ROW[k]['unit']}, {_label(k, mine, v[i], lib.get(k))}")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------
def _library_muscle(name: str) -> dict:
    """Every field of a library muscle at its default (floats; lmt_coef a list of 6)."""
    lib = MUSCLES[name]
    out = {"role": lib["role"]}
    for r in PARAMETER_TABLE:
        if r["group"] == "muscle":
            v = lib[r["name"]] if r["default"] is None else r["default"]
            out[r["name"]] = [float(u) for u in v] if r["name"] == "lmt_coef" else float(v)
    out["channel"] = FLEXOR_CHANNEL if out["role"] == "flexor" else EXTENSOR_CHANNEL
    return out


def _as_float(p, label, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{p}: field {label} must be a number, got {v!r}")
    return float(v)


def _known(names) -> str:
    return ", ".join(names)


def _check_layout(p: Path, data: dict) -> None:
    """Unknown top-level keys, tables and fields are errors listing the known names."""
    for k in data:
        if k not in TOP_LEVEL_KEYS:
            raise ValueError(f"{p}: unknown top-level key or table {k!r}; known: {_known(TOP_LEVEL_KEYS)}")
    for sect in ("meta", "joint", "muscles"):
        if sect in data and not isinstance(data[sect], dict):
            raise ValueError(f"{p}: {sect} must be a table [{sect}]")
    for k in data.get("meta", {}):
        if k not in META_KEYS:
            raise ValueError(f"{p}: unknown field meta.{k}; known: {_known(META_KEYS)}")
    fmt = data.get("meta", {}).get("format", FORMAT)
    if fmt != FORMAT:
        raise ValueError(f"{p}: meta.format = {fmt!r} is not a wristjax parameter file (expected {FORMAT!r})")
    for k in data.get("joint", {}):
        if k not in JOINT_FIELDS:
            raise ValueError(f"{p}: unknown field joint.{k}; known: {_known(JOINT_FIELDS)}")
    for n, tab in data.get("muscles", {}).items():
        if not isinstance(tab, dict):
            raise ValueError(f"{p}: muscles.{n} must be a table [muscles.{n}] (a muscle name), got {tab!r}")
        for k in tab:
            if k not in _MUSCLE_KEYS and k not in RETIRED_FIELDS:
                raise ValueError(f"{p}: unknown field muscles.{n}.{k}; known: {_known(_MUSCLE_KEYS)}")


def _muscle_names(p: Path, data: dict, base_names, muscles) -> list:
    names = data.get("meta", {}).get("muscles")
    if names is None:
        names = list(base_names) if base_names is not None else list(muscles or DEFAULT_MUSCLES)
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ValueError(f"{p}: meta.muscles must be a non-empty list of muscle names")
    if len(set(names)) != len(names):
        raise ValueError(f"{p}: meta.muscles repeats a name: {names}")
    for n in data.get("muscles", {}):
        if n not in names:
            raise ValueError(f"{p}: table [muscles.{n}] is not one of this file's muscles {names}"
                             f" (meta.muscles; the library has {_known(MUSCLES)})")
    return names


def _resolve(p: Path, seen: tuple, muscles) -> dict:
    """The fully resolved content of file ``p`` (its base, then the defaults, fill what it omits)."""
    if not p.is_file():
        raise ValueError(f"parameter file {p} does not exist")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{p}: not a valid TOML parameter file: {e}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{p}: not a text (TOML) parameter file") from None
    _check_layout(p, data)
    base = None
    if "base" in data:
        if not isinstance(data["base"], str) or not data["base"]:
            raise ValueError(f"{p}: base must be a path string (relative to {p.parent}), got {data['base']!r}")
        bp = Path(data["base"])
        bp = bp if bp.is_absolute() else p.parent / bp
        if bp.resolve() in seen:
            raise ValueError(f"{p}: base = {data['base']!r} refers back to a file that includes it (a cycle)")
        base = _resolve(bp, seen + (bp.resolve(),), muscles)
    names = _muscle_names(p, data, None if base is None else base["names"], muscles)
    joint = dict(base["joint"]) if base else {r["name"]: float(r["default"]) for r in PARAMETER_TABLE
                                              if r["group"] == "joint"}
    for k, v in data.get("joint", {}).items():
        joint[k] = _as_float(p, f"joint.{k}", v)
    mus = {}
    for n in names:
        tab = data.get("muscles", {}).get(n, {})
        cur = dict(base["muscles"][n]) if base and n in base["muscles"] else (
            _library_muscle(n) if n in MUSCLES else {})
        mus[n] = _overlay_muscle(p, n, cur, tab)
    return {"names": names, "joint": joint, "muscles": mus}


def _overlay_muscle(p: Path, n: str, cur: dict, tab: dict) -> dict:
    if "role" in tab:
        if tab["role"] not in ("flexor", "extensor"):
            raise ValueError(f"{p}: muscles.{n}.role must be \"flexor\" or \"extensor\", got {tab['role']!r}")
        cur["role"] = tab["role"]
        cur["channel"] = FLEXOR_CHANNEL if tab["role"] == "flexor" else EXTENSOR_CHANNEL  # unless given below
    if "channel" in tab:
        if isinstance(tab["channel"], bool) or tab["channel"] not in (0, 1):
            raise ValueError(f"{p}: muscles.{n}.channel must be 0 or 1, got {tab['channel']!r}")
        cur["channel"] = int(tab["channel"])
    for k in MUSCLE_FIELDS:
        if k not in tab:
            continue
        if k == "lmt_coef":
            v = tab[k]
            if not isinstance(v, list) or len(v) != 6:
                raise ValueError(f"{p}: muscles.{n}.lmt_coef must be a list of 6 numbers")
            cur[k] = [_as_float(p, f"muscles.{n}.lmt_coef", u) for u in v]
        else:
            cur[k] = _as_float(p, f"muscles.{n}.{k}", tab[k])
    for k in ("role",) + MUSCLE_FIELDS:
        if k not in cur:
            what = "role" if k == "role" else f"{k} ({_ROW[k]['meaning']}, {_ROW[k]['unit']})"
            raise ValueError(f"{p}: missing field muscles.{n}.{what}: {n!r} is not a library muscle "
                             f"({_known(MUSCLES)}), so its table must give every field")
    cur.setdefault("channel", FLEXOR_CHANNEL if cur["role"] == "flexor" else EXTENSOR_CHANNEL)
    return cur


def load_params(path, dtype=None, *, muscles: Sequence[str] | None = None) -> Params:
    """Read a parameter file: a full one written by :func:`save_params`, or a partial one.

    Args:
        path: the TOML file (layout in the module docstring).
        dtype: floating dtype of the leaves (default float64 when x64 is enabled).
        muscles: the muscle list to use when neither the file nor its base names one
            (default ``FCR, ECRL, ECRB``); when the file does name one, it must agree.

    Returns:
        :class:`~wristjax.params.Params`, validated.

    Raises:
        ValueError: naming the file and the unknown, missing or malformed key, table or field.
    """
    p = Path(path)
    res = _resolve(p, (p.resolve(),), None if muscles is None else tuple(muscles))
    if muscles is not None and tuple(res["names"]) != tuple(muscles):
        raise ValueError(f"{p}: the file's muscles {res['names']} differ from the requested {list(muscles)}")
    dtype = dtype or float_dtype()
    names = res["names"]
    m = res["muscles"]
    mp = MuscleParams(**{k: jnp.asarray(np.array([m[n][k] for n in names], dtype=np.float64), dtype=dtype)
                         for k in MUSCLE_FIELDS},
                      names=tuple(names), channels=tuple(int(m[n]["channel"]) for n in names),
                      roles=tuple(m[n]["role"] for n in names))
    jp = JointParams(**{k: jnp.asarray(res["joint"][k], dtype=dtype) for k in JOINT_FIELDS})
    params = Params(mp, jp)
    try:
        validate_params(params)
    except ValueError as e:
        raise ValueError(f"{p}: {e}") from None
    return params


# --------------------------------------------------------------------------------------
# NAME=VALUE overrides
# --------------------------------------------------------------------------------------
def apply_settings(params: Params, settings: Sequence[str], what: str = "--set") -> Params:
    """Parameters with each ``"NAME=VALUE"`` of ``settings`` set (NAME: a handle of :mod:`wristjax.handles`).

    ``NAME`` is a joint field (``J``), a muscle field for every muscle (``F0``), one muscle
    (``F0[FCR]``) or one geometry coefficient (``lmt_coef[FCR,2]``); VALUE is a number in the
    field's SI unit (:data:`wristjax.params.PARAMETER_TABLE`).  Later settings win.

    Raises:
        ValueError: naming ``what`` and the setting (unknown name, not a number, a value the
            field does not allow).
    """
    entries, values, labels = [], [], []
    for s in settings:
        if not isinstance(s, str) or s.count("=") != 1:
            raise ValueError(f"{what} {s!r}: expected NAME=VALUE, e.g. J=0.005 or 'F0[FCR]=450'")
        name, val = (x.strip() for x in s.split("="))
        try:
            e = parse_handle(name, params, what)
        except ValueError as err:
            msg = str(err).removeprefix(f"{what}: ")
            if "unknown parameter name" in msg:
                msg += f"; known names: {_known(MUSCLE_FIELDS + JOINT_FIELDS)}"
            elif "muscle" in msg:
                msg += f" (muscles here: {_known(params.names)})"
            raise ValueError(f"{what} {s!r}: {msg}") from None
        if e[0] == "lmt_coef" and e[2] < 0:
            raise ValueError(f"{what} {s!r}: give one coefficient, lmt_coef[MUSCLE,k] or lmt_coef[k]")
        try:
            x = float(val)
        except ValueError:
            raise ValueError(f"{what} {s!r}: {val!r} is not a number (unit of {e[0]}: {_ROW[e[0]]['unit']})") \
                from None
        entries.append(e)
        values.append(x)
        labels.append(s)
    if not entries:
        return params
    dt = jnp.result_type(params.joint.J)
    out = apply_handles(params, entries, jnp.asarray(values, dtype=dt), ("set",) * len(entries))
    try:
        validate_params(out)
    except ValueError as err:
        names = params.names
        given = ", ".join(handle_label(f, names[m] if m >= 0 else None, k) for f, m, k in entries)
        raise ValueError(f"{what} {' '.join(labels)}: {err} (after setting {given})") from None
    return out
