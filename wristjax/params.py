"""Model parameters: pytrees of arrays, the sourced default set, save/load.

The parameters of the wrist model are two pytrees (frozen dataclasses registered
with :func:`jax.tree_util.register_dataclass`):

* :class:`MuscleParams`: one array of shape ``(M,)`` per symbol (``(M, 6)`` for the
  musculotendon-length polynomial), one entry per muscle.  The static structure
  (muscle names, which FES channel drives each muscle, flexor/extensor role) is
  metadata, not traced.
* :class:`JointParams`: scalars of the joint, eq. (1)-(2), and gravity.

Units: SI at the boundary (N, m, s, rad, A, kg).  The Winters curve shapes are
dimensionless (normalised units: force / F0, CE length / l0, velocity in l0/s).

Every default comes from ``../shared/MODEL.md`` §8 and the parameter dossier
(``reference/parameters.md``); :data:`PARAMETER_TABLE` carries unit, source and
confidence label (EXACT / RECON / RECALLED / ASSUMED) for each one and is the
single source of truth for the defaults (the README table is generated from it
by :func:`parameter_table_markdown`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .physics.geometry import FIT_RANGE

__all__ = [
    "MuscleParams",
    "JointParams",
    "Params",
    "MUSCLES",
    "PARAMETER_TABLE",
    "default_params",
    "save_params",
    "load_params",
    "validate_params",
    "parameter_table_markdown",
    "FLEXOR_CHANNEL",
    "EXTENSOR_CHANNEL",
]

FLEXOR_CHANNEL = 0
EXTENSOR_CHANNEL = 1

# --------------------------------------------------------------------------------------
# Muscle library (dossier §3.1 MoBL-ARMS 4.1 architecture, EXACT; §4.2 MoBL L_MT fits,
# RECON).  L_MT(θ) = Σ_k d_k θ^k [m], θ in rad (+ = flexion), elbow at 90°.
# --------------------------------------------------------------------------------------
MUSCLES: dict[str, dict[str, Any]] = {
    "FCR": dict(
        role="flexor",
        F0=407.9,
        l0=0.0628,
        l_ts=0.2440,
        lmt_coef=(2.9478e-01, -1.4831e-02, -1.2439e-03, 1.0496e-04, 1.4954e-04, 1.4453e-04),
        tau_d=0.0258,
    ),
    "ECRL": dict(
        role="extensor",
        F0=337.3,
        l0=0.0810,
        l_ts=0.2440,
        lmt_coef=(3.0897e-01, 9.6463e-03, -1.0556e-03, 5.4784e-04, -1.9180e-04, -8.0885e-05),
        tau_d=0.0286,
    ),
    "ECRB": dict(
        role="extensor",
        F0=252.5,
        l0=0.0585,
        l_ts=0.2223,
        lmt_coef=(2.8258e-01, 1.3267e-02, -1.0854e-03, -5.9436e-05, -2.0104e-05, 6.4557e-06),
        tau_d=0.0286,
    ),
    "ECU": dict(
        role="extensor",
        F0=192.9,
        l0=0.0622,
        l_ts=0.2285,
        lmt_coef=(2.9919e-01, 6.5469e-03, -8.4690e-04, -1.2986e-03, 7.2368e-04, -8.4452e-05),
        tau_d=0.0283,
    ),
    "FCU": dict(
        role="flexor",
        F0=479.8,
        l0=0.0509,
        l_ts=0.2650,
        lmt_coef=(2.9814e-01, -1.4925e-02, -1.4525e-03, 1.4385e-04, -2.8720e-05, -2.4765e-05),
        tau_d=0.0364,
    ),
}

# --------------------------------------------------------------------------------------
# The parameter table.  Each row: symbol, group ("muscle" = per-muscle, "joint" =
# scalar), default (None for per-muscle values taken from MUSCLES), unit, confidence,
# source, meaning.
# --------------------------------------------------------------------------------------
_DOSSIER = "dossier"  # ../shared/reference/parameters.md
PARAMETER_TABLE: list[dict[str, Any]] = [
    # --- architecture (per muscle) ---
    dict(name="F0", group="muscle", default=None, unit="N", confidence="EXACT",
         source="MoBL-ARMS 4.1 (dossier §3.1)", meaning="maximum isometric force"),
    dict(name="l0", group="muscle", default=None, unit="m", confidence="EXACT",
         source="MoBL-ARMS 4.1 (dossier §3.1)", meaning="optimal fibre length"),
    dict(name="l_ts", group="muscle", default=None, unit="m", confidence="EXACT",
         source="MoBL-ARMS 4.1 (dossier §3.1)", meaning="tendon slack length"),
    dict(name="lmt_coef", group="muscle", default=None, unit="m (θ in rad)", confidence="RECON",
         source="5th-order fit to MoBL-ARMS 4.1 in OpenSim 4.6 (dossier §4.2)",
         meaning="L_MT(θ) polynomial coefficients d_0..d_5; r = -dL_MT/dθ"),
    # --- Winters curves, eq. (4)-(9) ---
    dict(name="l_sh", group="muscle", default=0.45, unit="-", confidence="ASSUMED",
         source="MODEL.md §8, dossier §5.1", meaning="force-length Gaussian width, eq. (4)"),
    dict(name="l_oo", group="muscle", default=1.0, unit="-", confidence="ASSUMED",
         source="MODEL.md §8, dossier §5.1", meaning="optimum length at full activation, eq. (5)"),
    dict(name="l_shft", group="muscle", default=0.15, unit="-", confidence="ASSUMED",
         source="MODEL.md §8 (Lloyd & Besier 2003, RECALLED)", meaning="optimum shift at low activation, eq. (5)"),
    dict(name="v_sh", group="muscle", default=0.25, unit="-", confidence="ASSUMED",
         source="MODEL.md §8, dossier §5.2", meaning="Hill curvature, eq. (6)"),
    dict(name="v_shl", group="muscle", default=0.16, unit="-", confidence="ASSUMED",
         source="MODEL.md §8 (derived: eccentric slope 2x concentric)", meaning="eccentric shape, eq. (6)"),
    dict(name="v_ml", group="muscle", default=1.4, unit="-", confidence="ASSUMED",
         source="MODEL.md §8, dossier §5.2", meaning="eccentric force asymptote, eq. (6)"),
    dict(name="v_vm", group="muscle", default=10.0, unit="l0/s", confidence="ASSUMED",
         source="MODEL.md §8 (MoBL max_contraction_velocity)", meaning="v_max at full activation, eq. (7)"),
    dict(name="v_rat", group="muscle", default=0.5, unit="-", confidence="ASSUMED",
         source="MODEL.md §8 (Chow & Darling 1999)", meaning="v_max(a=0)/v_max(a=1), eq. (7)"),
    dict(name="pe_sh", group="muscle", default=5.0, unit="-", confidence="ASSUMED",
         source="MODEL.md §8 (OpenSim Thelen KshapePassive)", meaning="PE exponential shape, eq. (8)"),
    dict(name="pe_xm", group="muscle", default=0.6, unit="-", confidence="ASSUMED",
         source="MODEL.md §8 (OpenSim Thelen FmaxMuscleStrain)", meaning="CE strain where F_pe = 1, eq. (8)"),
    dict(name="se_sh", group="muscle", default=3.0, unit="-", confidence="ASSUMED",
         source="MODEL.md §8 (Thelen k_toe, RECALLED)", meaning="tendon toe shape, eq. (9)"),
    dict(name="eps0_se", group="muscle", default=0.033, unit="-", confidence="ASSUMED",
         source="MODEL.md §8 (Zajac 1989)", meaning="tendon strain at F0, eq. (9); k_se from continuity"),
    dict(name="d_ce", group="muscle", default=0.001, unit="F0/(l0/s)", confidence="ASSUMED",
         source="MODEL.md §8 (regularisation study)", meaning="parallel CE damping regularising the velocity solve"),
    # --- excitation / activation, eq. (10) ---
    dict(name="T_en", group="muscle", default=0.03, unit="s", confidence="ASSUMED",
         source="MODEL.md §8, dossier §7", meaning="natural excitation time constant, eq. (10)"),
    dict(name="T_act", group="muscle", default=0.010, unit="s", confidence="ASSUMED",
         source="MODEL.md §3 (OpenSim default)", meaning="activation time constant"),
    dict(name="T_deact", group="muscle", default=0.040, unit="s", confidence="ASSUMED",
         source="MODEL.md §3 (OpenSim default)", meaning="deactivation time constant"),
    # --- FES spatial recruitment e_as(i, p) ---
    dict(name="i_rh", group="muscle", default=0.006, unit="A", confidence="ASSUMED",
         source="MODEL.md §3 (Weiss-Lapicque; i_th = 12 mA at 250 µs)", meaning="rheobase current"),
    dict(name="p_ch", group="muscle", default=0.00025, unit="s", confidence="ASSUMED",
         source="MODEL.md §3", meaning="chronaxie"),
    dict(name="x_mid", group="muscle", default=1.75, unit="-", confidence="ASSUMED",
         source="MODEL.md §3", meaning="recruitment sigmoid midpoint in x = i/i_th(p)"),
    dict(name="x_slope", group="muscle", default=0.1917, unit="-", confidence="ASSUMED",
         source="MODEL.md §3 (chosen so that x = 2.5 gives 98 %)", meaning="recruitment sigmoid slope"),
    # --- FES temporal recruitment, eq. (11) ---
    dict(name="k_ea_rise", group="muscle", default=2.2936, unit="-", confidence="ASSUMED",
         source="MODEL.md §3 design rule: mean e_at = 1.00 at 40 Hz, 0.35 at 10 Hz (p = 250 µs)",
         meaning="gain of eq. (11) while a pulse is on (u_a > e_at)"),
    dict(name="T_ea_rise", group="muscle", default=0.0005, unit="s", confidence="ASSUMED",
         source="dossier §8 (pulse-scale rise)", meaning="time constant of eq. (11) while a pulse is on"),
    dict(name="T_ea_fall", group="muscle", default=0.040, unit="s", confidence="ASSUMED",
         source="dossier §8 (twitch relaxation scale)", meaning="time constant of eq. (11) between pulses"),
    # --- spindle and reflex, eq. (12) ---
    dict(name="phi_if", group="muscle", default=0.2, unit="-", confidence="ASSUMED",
         source="MODEL.md §8", meaning="sensory-region slack length / spindle length"),
    dict(name="eps0_if", group="muscle", default=0.10, unit="-", confidence="ASSUMED",
         source="MODEL.md §8, dossier §9", meaning="sensory-region strain at intrafusal F0"),
    dict(name="v_vm_if", group="muscle", default=4.0, unit="l_if0/s", confidence="ASSUMED",
         source="MODEL.md §8, dossier §9", meaning="intrafusal v_max at full activation"),
    dict(name="d_if", group="muscle", default=0.003, unit="F0_if/(l_if0/s)", confidence="ASSUMED",
         source="MODEL.md §8", meaning="intrafusal CE damping (regularisation)"),
    dict(name="u_gamma", group="muscle", default=0.0, unit="-", confidence="ASSUMED",
         source="MODEL.md §8", meaning="background fusimotor drive added to u_h for the spindle"),
    dict(name="k_rfs", group="muscle", default=18.0, unit="1/strain", confidence="ASSUMED",
         source="MODEL.md §8 (Winters' ±10 % over ±10° criterion)", meaning="static reflex gain, eq. (12)"),
    dict(name="k_rfd", group="muscle", default=0.9, unit="s", confidence="ASSUMED",
         source="MODEL.md §8", meaning="dynamic reflex gain, eq. (12)"),
    dict(name="tau_d", group="muscle", default=None, unit="s", confidence="EXACT",
         source="dossier §9 (Charles-lab afferent + efferent + central; sums RECON)",
         meaning="reflex loop delay"),
    # --- joint, eq. (1)-(2) ---
    dict(name="J", group="joint", default=0.0029, unit="kg m^2", confidence="EXACT",
         source="dossier §1.1 (Charles lab I*.csv, rounded)", meaning="hand inertia about the FE axis"),
    dict(name="k_p", group="joint", default=0.3, unit="N m/rad", confidence="ASSUMED",
         source="MODEL.md §8 (non-muscular tissue only)", meaning="linear passive stiffness, eq. (2)"),
    dict(name="b_p", group="joint", default=0.02, unit="N m s/rad", confidence="ASSUMED",
         source="MODEL.md §8", meaning="passive damping, eq. (2)"),
    dict(name="k_pg_f", group="joint", default=5.0e-7, unit="N m", confidence="RECON",
         source="dossier §1.3 (fit to Delp 1996)", meaning="flexion-limit exponential gain"),
    dict(name="k_pe_f", group="joint", default=8.80, unit="1/rad", confidence="RECON",
         source="dossier §1.3", meaning="flexion-limit exponential rate"),
    dict(name="k_pg_e", group="joint", default=1.2e-6, unit="N m", confidence="RECON",
         source="dossier §1.3 (fit to Delp 1996)", meaning="extension-limit exponential gain"),
    dict(name="k_pe_e", group="joint", default=8.80, unit="1/rad", confidence="RECON",
         source="dossier §1.3", meaning="extension-limit exponential rate"),
    dict(name="m_h", group="joint", default=0.5819, unit="kg", confidence="EXACT",
         source="MoBL-ARMS 4.1 hand body (dossier §1.2)", meaning="hand mass"),
    dict(name="d_h", group="joint", default=0.055, unit="m", confidence="RECON",
         source="MoBL hand COM to radiocarpal centre (dossier §1.2)", meaning="hand COM distance from the FE axis"),
    dict(name="g", group="joint", default=9.81, unit="m/s^2", confidence="EXACT",
         source="standard gravity", meaning="gravitational acceleration"),
    dict(name="pronation", group="joint", default=math.pi / 2, unit="rad", confidence="ASSUMED",
         source="MODEL.md §5 (neutral forearm: no gravity moment)",
         meaning="forearm orientation: 0 = pronated (gravity flexes), π/2 = neutral, π = supinated"),
    dict(name="elevation", group="joint", default=0.0, unit="rad", confidence="ASSUMED",
         source="MODEL.md §5", meaning="forearm elevation above horizontal (φ in M_g = m g d cos(θ+φ))"),
    dict(name="theta_min", group="joint", default=FIT_RANGE[0], unit="rad", confidence="EXACT",
         source="OpenSim model coordinate range (dossier §10)", meaning="extension limit of the valid range"),
    dict(name="theta_max", group="joint", default=FIT_RANGE[1], unit="rad", confidence="EXACT",
         source="OpenSim model coordinate range (dossier §10)", meaning="flexion limit of the valid range"),
]

MUSCLE_FIELDS: tuple[str, ...] = tuple(r["name"] for r in PARAMETER_TABLE if r["group"] == "muscle")
JOINT_FIELDS: tuple[str, ...] = tuple(r["name"] for r in PARAMETER_TABLE if r["group"] == "joint")
UNITS: dict[str, str] = {r["name"]: r["unit"] for r in PARAMETER_TABLE}

#: fields of earlier parameter files that are read and ignored (why), so old files stay loadable
RETIRED_FIELDS = {"k_ea_fall": "the gain of eq. (11) between pulses multiplies u_a = 0: it never had an effect"}

# Fields whose value may be zero or negative (everything else must be > 0).
MAY_BE_ZERO = {"u_gamma", "k_rfs", "k_rfd", "d_ce", "d_if", "l_shft", "k_p", "b_p", "k_pg_f",
                "k_pg_e", "k_pe_f", "k_pe_e", "m_h", "d_h", "g", "pronation"}
MAY_BE_NEGATIVE = {"lmt_coef", "elevation", "theta_min", "pronation"}


def _dataclass_pytree(cls, meta=()):
    data = [f.name for f in dataclasses.fields(cls) if f.name not in meta]
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=list(meta))


@dataclass(frozen=True)
class MuscleParams:
    """Per-muscle parameters; every array field has shape ``(M,)`` (``lmt_coef``: ``(M, 6)``).

    See :data:`PARAMETER_TABLE` for the unit, source and confidence of each field.
    ``names`` (muscle names), ``channels`` (FES channel of each muscle: 0 = flexor
    channel e_af, 1 = extensor channel e_ae) and ``roles`` ("flexor"/"extensor") are
    static metadata.
    """

    F0: Any
    l0: Any
    l_ts: Any
    lmt_coef: Any
    l_sh: Any
    l_oo: Any
    l_shft: Any
    v_sh: Any
    v_shl: Any
    v_ml: Any
    v_vm: Any
    v_rat: Any
    pe_sh: Any
    pe_xm: Any
    se_sh: Any
    eps0_se: Any
    d_ce: Any
    T_en: Any
    T_act: Any
    T_deact: Any
    i_rh: Any
    p_ch: Any
    x_mid: Any
    x_slope: Any
    k_ea_rise: Any
    T_ea_rise: Any
    T_ea_fall: Any
    phi_if: Any
    eps0_if: Any
    v_vm_if: Any
    d_if: Any
    u_gamma: Any
    k_rfs: Any
    k_rfd: Any
    tau_d: Any
    names: tuple = ()
    channels: tuple = ()
    roles: tuple = ()


MuscleParams = _dataclass_pytree(MuscleParams, meta=("names", "channels", "roles"))
assert tuple(f.name for f in dataclasses.fields(MuscleParams))[: len(MUSCLE_FIELDS)] == MUSCLE_FIELDS


@dataclass(frozen=True)
class JointParams:
    """Scalar joint parameters of eq. (1)-(2) and gravity (SI units, see :data:`PARAMETER_TABLE`)."""

    J: Any
    k_p: Any
    b_p: Any
    k_pg_f: Any
    k_pe_f: Any
    k_pg_e: Any
    k_pe_e: Any
    m_h: Any
    d_h: Any
    g: Any
    pronation: Any
    elevation: Any
    theta_min: Any
    theta_max: Any


JointParams = _dataclass_pytree(JointParams)
assert tuple(f.name for f in dataclasses.fields(JointParams)) == JOINT_FIELDS


@dataclass(frozen=True)
class Params:
    """The whole model's parameters: ``muscles`` (:class:`MuscleParams`) and ``joint`` (:class:`JointParams`).

    A pytree: ``jax.vmap`` over a batch of parameter sets maps over a leading axis of
    every leaf (e.g. ``jax.tree.map(lambda x: jnp.stack([x] * 10), p)``).
    """

    muscles: MuscleParams
    joint: JointParams

    @property
    def names(self) -> tuple:
        return self.muscles.names

    @property
    def n_muscles(self) -> int:
        return len(self.muscles.names)

    def replace(self, **changes) -> "Params":
        """Return a copy with named fields changed (muscle fields take ``(M,)`` arrays or scalars).

        Example: ``p.replace(J=0.004, k_rfs=0.0)``.
        """
        mus, jnt = {}, {}
        for k, v in changes.items():
            if k in MUSCLE_FIELDS:
                ref = getattr(self.muscles, k)
                v = jnp.asarray(v, dtype=jnp.result_type(ref))
                if not _broadcasts(jnp.shape(v), jnp.shape(ref)):
                    raise ValueError(self._shape_message(k, jnp.shape(v), jnp.shape(ref)))
                mus[k] = jnp.broadcast_to(v, jnp.shape(ref))
            elif k in JOINT_FIELDS:
                ref = getattr(self.joint, k)
                jnt[k] = jnp.asarray(v, dtype=jnp.result_type(ref))
            else:
                raise ValueError(f"unknown parameter name {k!r}; known: {MUSCLE_FIELDS + JOINT_FIELDS}")
        return Params(dataclasses.replace(self.muscles, **mus), dataclasses.replace(self.joint, **jnt))

    def _shape_message(self, k, got, want) -> str:
        per = "one list of 6 coefficients per muscle" if k == "lmt_coef" else "one value per muscle"
        n = got[0] if got else 1
        return (f"{k}: got {n} value{'s' if n != 1 else ''} (shape {tuple(got)}) for the {self.n_muscles} muscles "
                f"{', '.join(self.names)}; give one number for every muscle or {per} (shape {tuple(want)})")

    def muscle_index(self, name: str) -> int:
        try:
            return self.muscles.names.index(name)
        except ValueError:
            raise ValueError(f"muscle {name!r} is not in this parameter set {self.muscles.names}") from None


Params = _dataclass_pytree(Params)


def _broadcasts(got: tuple, want: tuple) -> bool:
    """Whether an array of shape ``got`` broadcasts to ``want`` (numpy rules)."""
    if len(got) > len(want):
        return False
    return all(g in (1, w) for g, w in zip(reversed(got), reversed(want), strict=False))


def float_dtype():
    return jnp.float64 if jax.config.read("jax_enable_x64") else jnp.float32


def default_params(muscles: Sequence[str] = ("FCR", "ECRL", "ECRB"), dtype=None) -> Params:
    """The library's default parameter set (MODEL.md §8 and the dossier).

    Args:
        muscles: muscle names, any of ``FCR, ECRL, ECRB, ECU, FCU``.  Flexors (FCR, FCU)
            are driven by FES channel 0 (e_af), extensors by channel 1 (e_ae).
        dtype: floating dtype of the leaves (default: float64 when x64 is enabled,
            else float32).

    Returns:
        :class:`Params` with muscle leaves of shape ``(M,)`` (``lmt_coef``: ``(M, 6)``).

    Raises:
        ValueError: unknown or repeated muscle names, or an empty list.
    """
    muscles = tuple(muscles)
    if isinstance(muscles, str) or len(muscles) == 0:
        raise ValueError(f"muscles must be a non-empty sequence of names, got {muscles!r}")
    for m in muscles:
        if m not in MUSCLES:
            raise ValueError(f"unknown muscle name {m!r} in muscles; available: {tuple(MUSCLES)}")
    if len(set(muscles)) != len(muscles):
        raise ValueError(f"muscles contains repeated names: {muscles}")
    dtype = dtype or float_dtype()
    mvals = {}
    for row in PARAMETER_TABLE:
        if row["group"] != "muscle":
            continue
        k = row["name"]
        if row["default"] is None:
            mvals[k] = jnp.asarray(np.array([MUSCLES[m][k] for m in muscles], dtype=np.float64), dtype=dtype)
        else:
            mvals[k] = jnp.full((len(muscles),), row["default"], dtype=dtype)
    roles = tuple(MUSCLES[m]["role"] for m in muscles)
    channels = tuple(FLEXOR_CHANNEL if r == "flexor" else EXTENSOR_CHANNEL for r in roles)
    mp = MuscleParams(**mvals, names=muscles, channels=channels, roles=roles)
    jp = JointParams(**{r["name"]: jnp.asarray(r["default"], dtype=dtype)
                        for r in PARAMETER_TABLE if r["group"] == "joint"})
    return Params(mp, jp)


# --------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------
def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def validate_params(params: Params) -> None:
    """Check a parameter set; raise ``ValueError`` naming the offending field.

    Checks (on concrete values only; traced values are skipped): shapes consistent with
    the number of muscles, finite values, positivity where physical, ``0 < phi_if < 1``,
    ``theta_min < theta_max``.  Batched parameter sets (extra leading axes) are accepted.
    """
    if not isinstance(params, Params):
        raise ValueError(f"params must be a wristjax Params, got {type(params).__name__}")
    mp, jp = params.muscles, params.joint
    M = len(mp.names)
    if M == 0 or len(mp.channels) != M or len(mp.roles) != M:
        raise ValueError("params.muscles: names, channels and roles must have one entry per muscle")
    for ch in mp.channels:
        if ch not in (FLEXOR_CHANNEL, EXTENSOR_CHANNEL):
            raise ValueError(f"params.muscles.channels: channel {ch!r} must be 0 (flexor) or 1 (extensor)")
    for k in MUSCLE_FIELDS:
        x = getattr(mp, k)
        if not _is_concrete(x):
            continue
        x = np.asarray(x)
        want = (M, 6) if k == "lmt_coef" else (M,)
        if x.shape[x.ndim - len(want):] != want:
            raise ValueError(f"params.muscles.{k}: expected trailing shape {want} for {M} muscles, got {x.shape}")
        _check_values(f"params.muscles.{k}", k, x)
    for k in JOINT_FIELDS:
        x = getattr(jp, k)
        if _is_concrete(x):
            _check_values(f"params.joint.{k}", k, np.asarray(x))
    if _is_concrete(mp.phi_if) and np.any(np.asarray(mp.phi_if) >= 1):
        raise ValueError("params.muscles.phi_if must lie in (0, 1)")
    if _is_concrete(jp.theta_min) and _is_concrete(jp.theta_max):
        if np.any(np.asarray(jp.theta_min) >= np.asarray(jp.theta_max)):
            raise ValueError("params.joint.theta_min must be smaller than params.joint.theta_max")


def _check_values(label, name, x):
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{label} contains NaN or infinite values: {x}")
    if name in MAY_BE_NEGATIVE:
        return
    if name in MAY_BE_ZERO:
        if np.any(x < 0):
            raise ValueError(f"{label} must be >= 0, got {x}")
    elif np.any(x <= 0):
        raise ValueError(f"{label} must be > 0, got {x}")


def parameter_table_markdown(muscles: Sequence[str] = ("FCR", "ECRL", "ECRB", "ECU", "FCU")) -> str:
    """The parameter table (symbol, default, unit, confidence, source) as Markdown."""
    out = ["| symbol | default | unit | confidence | source | meaning |", "|---|---|---|---|---|---|"]
    for r in PARAMETER_TABLE:
        if r["default"] is None:
            if r["name"] == "lmt_coef":
                val = "per muscle (see `wristjax.params.MUSCLES`)"
            else:
                val = ", ".join(f"{m} {MUSCLES[m][r['name']]:g}" for m in muscles)
        else:
            val = f"{r['default']:g}"
        out.append(f"| `{r['name']}` | {val} | {r['unit']} | {r['confidence']} | {r['source']} | {r['meaning']} |")
    return "\n".join(out)


# File reading/writing lives in params_io, which builds on this module: imported last (a real cycle).
from .params_io import load_params, save_params  # noqa: E402
