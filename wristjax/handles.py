"""Parameter handles: names such as ``"F0[FCR]"``, ``"k_p"``, ``"lmt_coef[ECRL,2]"``, ``"bias@1"``.

One grammar and one applier for every study that addresses scalar parameters: the sensitivity
studies (:class:`ParamSpec`: handles scaled by exp(z)) and the fit (free parameters set to a
value or scaled by a factor).

Grammar: ``field`` (a joint field, or every muscle of a muscle field together), ``field[MUSCLE]``
(one muscle), ``field[*]`` (one handle per muscle), ``lmt_coef[MUSCLE,k]`` (one polynomial
coefficient), and for fit drive parameters ``name@k`` / ``name@*`` (recording k / every recording).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from .params import JOINT_FIELDS, MUSCLE_FIELDS, Params

__all__ = ["split_handle", "handle_label", "parse_handle", "field_value", "apply_handles", "ParamSpec",
           "parameter_spec", "scale_params", "nominal_values", "EXCLUDED_FIELDS"]

_GRAMMAR = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[([^\]]+)\])?(?:@(\*|\d+))?$")
#: fields no derivative is taken with respect to (integer delays, range limits)
EXCLUDED_FIELDS = ("tau_d", "theta_min", "theta_max")


def split_handle(name: str, what: str = "free"):
    """``"F0[FCR]@1"`` -> ``("F0", "FCR", "1")`` (missing parts None); ValueError naming ``what``."""
    m = _GRAMMAR.match(name.strip())
    if not m:
        raise ValueError(f"{what}: cannot parse parameter name {name!r} (e.g. 'F0', 'F0[FCR]', 'J', 'bias@0')")
    return m.group(1), m.group(2), m.group(3)


def handle_label(field: str, muscle: str | None = None, coef: int = -1) -> str:
    """The label of a handle: ``"F0"``, ``"F0[FCR]"``, ``"lmt_coef[FCR,3]"``, ``"lmt_coef[3]"``."""
    if coef >= 0:
        return f"{field}[{muscle},{coef}]" if muscle is not None else f"{field}[{coef}]"
    return f"{field}[{muscle}]" if muscle is not None else field


def parse_handle(name: str, params: Params, what: str = "labels") -> tuple:
    """A model-parameter handle name -> ``(field, muscle index or -1, coef index or -1)``.

    Raises:
        ValueError: unknown field or muscle, an index on a joint field, a bad coefficient.
    """
    base, idx, rec = split_handle(name, what)
    names = params.muscles.names
    if rec is not None:
        raise ValueError(f"{what}: {name!r}: model parameters take no '@recording'")
    if base in JOINT_FIELDS:
        if idx is not None:
            raise ValueError(f"{what}: {name!r}: joint parameters take no [muscle]")
        return base, -1, -1
    if base not in MUSCLE_FIELDS:
        raise ValueError(f"{what}: unknown parameter name {base!r}")
    if base == "lmt_coef":
        parts = [p.strip() for p in (idx or "").split(",")]
        try:
            k = int(parts[-1])
        except ValueError:
            raise ValueError(f"{what}: {name!r}: give lmt_coef[MUSCLE,k] or lmt_coef[k]") from None
        if not 0 <= k < 6:
            raise ValueError(f"{what}: {name!r}: coefficient index must be 0..5")
        m = -1 if len(parts) == 1 else _muscle_index(parts[0], names, name, what)
        return base, m, k
    return base, (-1 if idx is None else _muscle_index(idx, names, name, what)), -1


def _muscle_index(mus, names, name, what):
    if mus not in names:
        raise ValueError(f"{what}: {name!r}: muscle {mus!r} is not in this parameter set {names}")
    return names.index(mus)


def field_value(params: Params, field: str):
    """The array (muscle field, (M,) or (M, 6)) or scalar (joint field) of ``field``."""
    return getattr(params.muscles, field) if field in MUSCLE_FIELDS else getattr(params.joint, field)


def apply_handles(params: Params, entries, values, modes) -> Params:
    """Parameters with each handle ``(field, muscle, coef)`` of ``entries`` scaled or set.

    Args:
        params: unbatched parameters; entries: sequence of ``(field, muscle, coef)`` (muscle /
            coef -1: all muscles / none); values: (P,) array (may be traced);
        modes: per entry "scale" (multiply the current value) or "set" (replace it).

    Returns:
        :class:`Params` (differentiable in ``values``).
    """
    new: dict = {}
    for i, ((f, m, k), mode) in enumerate(zip(entries, modes)):
        cur = new.get(f, field_value(params, f))
        x = values[i]
        if f in JOINT_FIELDS:
            new[f] = cur * x if mode == "scale" else x
            continue
        where = (m, k) if (k >= 0 and m >= 0) else (slice(None), k) if k >= 0 else m if m >= 0 else None
        if where is None:
            new[f] = cur * x if mode == "scale" else jnp.full_like(jnp.asarray(cur), x)
        else:
            cur = jnp.asarray(cur)
            new[f] = cur.at[where].multiply(x) if mode == "scale" else cur.at[where].set(x)
    return params.replace(**new)


@dataclass(frozen=True)
class ParamSpec:
    """Static list of scalar parameter handles (hashable: usable as a jit static argument).

    Attributes:
        entries: tuple of ``(field, muscle, coef)``; ``muscle`` is a muscle index or -1
            (every muscle together, or a joint scalar); ``coef`` is the ``lmt_coef``
            index (0..5) or -1.
        labels: one readable label per entry (:func:`handle_label`), e.g. ``"F0[FCR]"``, ``"k_p"``.
    """

    entries: tuple
    labels: tuple

    def __len__(self) -> int:
        return len(self.entries)

    def index(self, label: str) -> int:
        """Position of ``label`` in the spec (ValueError if absent)."""
        try:
            return self.labels.index(label)
        except ValueError:
            raise ValueError(f"label {label!r} is not in this ParamSpec") from None

    @classmethod
    def from_labels(cls, params: Params, labels: Sequence[str]) -> ParamSpec:
        """A spec from handle names (:func:`parse_handle`), e.g. ``["F0[FCR]", "k_p"]``."""
        entries = []
        for lab in labels:
            e = parse_handle(lab, params)
            if e[0] in EXCLUDED_FIELDS:
                raise ValueError(f"labels: {e[0]!r} cannot be differentiated (excluded: {EXCLUDED_FIELDS})")
            entries.append(e)
        if not entries:
            raise ValueError("labels: the parameter spec is empty")
        names = params.muscles.names
        return cls(tuple(entries), tuple(handle_label(f, names[m] if m >= 0 else None, k) for f, m, k in entries))


def parameter_spec(params: Params, fields: Sequence[str] | None = None, *, per_muscle: bool = True,
                   geometry: bool = True) -> ParamSpec:
    """Build the parameter handles to differentiate with respect to.

    Args:
        params: the (unbatched) parameter set; gives the muscle names.
        fields: field names of :data:`wristjax.params.PARAMETER_TABLE` (default: every
            muscle and joint field except ``tau_d``, ``theta_min``, ``theta_max``).
        per_muscle: one handle per muscle for muscle fields (``"F0[FCR]"``), or one
            handle per field scaling all muscles together (``"F0"``).
        geometry: include the six ``lmt_coef`` coefficients (per muscle when
            ``per_muscle``; with ``per_muscle=False`` one handle per coefficient).

    Returns:
        :class:`ParamSpec`.

    Raises:
        ValueError: unknown or excluded field names.
    """
    names = params.muscles.names
    if fields is None:
        fields = [f for f in MUSCLE_FIELDS + JOINT_FIELDS if f not in EXCLUDED_FIELDS]
        if not geometry:
            fields = [f for f in fields if f != "lmt_coef"]
    entries = []
    for f in fields:
        if f in EXCLUDED_FIELDS:
            raise ValueError(f"fields: {f!r} cannot be differentiated (excluded: {EXCLUDED_FIELDS})")
        if f not in MUSCLE_FIELDS + JOINT_FIELDS:
            raise ValueError(f"fields: unknown parameter name {f!r}")
        muscles = range(len(names)) if (per_muscle and f in MUSCLE_FIELDS) else [-1]
        coefs = range(6) if f == "lmt_coef" else [-1]
        entries += [(f, m, k) for m in muscles for k in coefs]
    if not entries:
        raise ValueError("fields: the parameter spec is empty")
    return ParamSpec(tuple(entries), tuple(handle_label(f, names[m] if m >= 0 else None, k) for f, m, k in entries))


def scale_params(params: Params, spec: ParamSpec, z) -> Params:
    """Parameters with every handle of ``spec`` multiplied by ``exp(z_i)``.

    Args:
        params: unbatched parameters; spec: handles; z: (P,) log-scale factors
            (z = 0 gives ``params`` back).  Differentiable in z: ∂y/∂z_i = p_i ∂y/∂p_i.

    Returns:
        :class:`Params`.
    """
    z = jnp.asarray(z)
    if z.shape != (len(spec),):
        raise ValueError(f"z: expected shape ({len(spec)},), got {z.shape}")
    return apply_handles(params, spec.entries, jnp.exp(z), ("scale",) * len(spec))


def nominal_values(params: Params, spec: ParamSpec) -> np.ndarray:
    """Nominal value of each handle (numpy (P,)); for ``muscle = -1`` muscle fields, the mean."""
    out = []
    for f, m, k in spec.entries:
        v = np.asarray(field_value(params, f))
        if f == "lmt_coef":
            v = v[:, k] if m < 0 else v[m, k]
        elif f in MUSCLE_FIELDS and m >= 0:
            v = v[m]
        out.append(float(np.mean(v)))
    return np.array(out)
