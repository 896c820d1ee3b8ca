"""Tremor studies: the Fig. 5 comparison, attenuation maps, the mechanism study, full vs reduced.

Paper §III-A and Fig. 5 (Bó et al. 2009); MODEL.md §7.  :func:`fig5_comparison` runs the
variants under the same drive and FES in one call; :func:`attenuation_map` the attenuation over
u_c0 × tremor frequency for each variant and the reduced model (one vectorised call per
variant); :func:`mechanism_study` switches tendon compliance, reflex gains, delay, activation and
frequency one at a time; :func:`simulate_reduced_at` / :func:`compare_full_reduced` run the
reduced model of eqs. (13)-(14) beside the full one.  Metric definitions: :mod:`.metrics`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..inputs import Signal, make_inputs
from ..model import MUSCLE_VARIANTS, SIMULATE_VARIANTS, channel_to_muscles
from ..params import Params, validate_params
from ..dynamics import simulate
from ..statics.release import release_equilibrium
from ..statics.stiffness import point_stiffness
from ..statics.zero_torque import ZeroTorqueCurve, f0, k_c_at, zero_torque_point
from ..trajectory import DEFAULT_DT
from .drives import sinusoidal_tremor
from .metrics import tremor_metrics
from .points import batched_points, co_contraction_curve, curve_at, n_buffer, tremor_point

__all__ = ["FIG5_VARIANTS", "FIG5_COLORS", "MAP_VARIANTS", "Fig5Result", "fig5_comparison", "AttenuationMap",
           "attenuation_map", "mechanism_study", "DEFAULT_MECHANISMS", "simulate_reduced_at", "compare_full_reduced"]

#: the variants of the paper's Fig. 5, in plotting order
FIG5_VARIANTS = ("no_muscle", "full", "simplified")
#: colours of the paper's Fig. 5 (black: no muscle action, red: full model, green: simplified model)
FIG5_COLORS = {"no_muscle": "k", "full": "r", "simplified": "g", "reduced": "b"}
#: what an attenuation map can compare: the muscle variants and the reduced model
MAP_VARIANTS = MUSCLE_VARIANTS + ("reduced",)

_zero_torque_point_jit = jax.jit(zero_torque_point, static_argnames=("variant",))
_release_jit = jax.jit(release_equilibrium, static_argnums=(4,))


@partial(jax.jit, static_argnames=("variant",))
def _k_c_at_zero(params, e_af, e_ae, variant="full"):
    """k_c [N·m/rad] at θ = 0 for the co-activation (e_af, e_ae), no descending drive."""
    e = channel_to_muscles(params, jnp.stack([e_af, e_ae]))
    z = jnp.zeros((), e.dtype)
    return point_stiffness(params, z, e, jnp.zeros_like(e), 0.0, variant)["k_c"]


# ---------------------------------------------------------------------------------------
# Fig. 5
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Fig5Result:
    """Result of :func:`fig5_comparison`.

    Attributes:
        trajectories: variant -> :class:`~wristjax.simulate.Trajectory`.
        metrics: variant -> :class:`TremorMetrics` (numpy scalars).
        attenuation: variant -> θ-amplitude attenuation ratio vs "no_muscle".
        e_af, e_ae: the co-activation used (same for every variant).
        k_c: muscles' static stiffness at θ = 0 for "full" and "simplified" [N·m/rad].
        theta_eq: variant -> release-equilibrium angle of the co-activation [rad].
        drive: dict(amplitude [N·m], frequency [Hz], phase [rad]).
        t_transient: start of the analysis window [s].
    """

    trajectories: dict
    metrics: dict
    attenuation: dict
    e_af: float
    e_ae: float
    k_c: dict
    theta_eq: dict
    drive: dict
    t_transient: float

    def summary_lines(self) -> list[str]:
        """Human-readable lines: amplitudes in degrees, ratios, phases."""
        out = [f"co-activation e_af = {self.e_af:.4f}, e_ae = {self.e_ae:.4f}; tremor "
               f"{self.drive['amplitude']} N·m at {self.drive['frequency']} Hz"]
        for v, m in self.metrics.items():
            out.append(f"{v:>10s}: theta amplitude {np.degrees(float(m.theta_amplitude)):.3f} deg, "
                       f"omega amplitude {float(m.omega_amplitude):.3f} rad/s, attenuation "
                       f"{float(self.attenuation[v]):.3f}, phase {np.degrees(float(m.theta_phase)):.1f} deg, "
                       f"mean {np.degrees(float(m.theta_mean)):.2f} deg")
        return out


def fig5_comparison(params: Params, *, e_af: float = 0.2, e_ae: float | None = None, u_c0: float | None = None,
                    amplitude: float = 0.2, frequency: float = 5.0, phase: float = 0.0, M_e: Signal | None = None,
                    pulses: dict | None = None, u_h=0.0, variants=FIG5_VARIANTS, duration: float = 2.5,
                    t_transient: float = 1.0, dt: float = DEFAULT_DT, save_every: int = 5,
                    theta0=None) -> Fig5Result:
    """The paper's Fig. 5 as one call: the variants under the same tremor drive and the same FES.

    The co-activation is (e_af, e_ae); with ``e_ae=None`` e_ae is chosen on the zero-torque
    curve of the full model for the given e_af (so the full model trembles about θ = 0),
    or, with ``u_c0``, both come from f0(u_c0).  The same co-activation (and ``pulses``,
    if given) drives every variant.  Variants: any of "no_muscle", "full",
    "simplified", "reduced" (eqs. (13)-(14) with k_c of the full model at this point).

    Args:
        params: :class:`~wristjax.params.Params`.
        e_af, e_ae, u_c0: co-activation (see above).
        amplitude [N·m], frequency [Hz], phase [rad]: the sinusoidal tremor, or ``M_e``:
            any Signal (then ``frequency``/``phase`` are used by the metrics only).
        pulses: optional FES pulse trains (``make_inputs`` format), e.g.
            :func:`fes_tremor_pulses`.
        u_h: descending drive; variants; duration [s]; t_transient: analysis start [s];
        dt [s]; save_every; theta0: initial angle (None = release equilibrium).

    Returns:
        :class:`Fig5Result`.
    """
    validate_params(params)
    for v in variants:
        if v not in SIMULATE_VARIANTS:
            raise ValueError(f"variants: unknown variant {v!r}; choose from {SIMULATE_VARIANTS}")
    if not (0 <= t_transient < duration):
        raise ValueError(f"t_transient must be in [0, duration), got {t_transient!r}")
    if u_c0 is not None:
        curve = co_contraction_curve(params)
        e_af, e_ae, _ = (float(x) for x in curve_at(curve, u_c0))
    elif e_ae is None:
        if not (0.0 <= e_af <= 1.0):
            raise ValueError(f"e_af must be in [0, 1], got {e_af!r}")
        ea, _, valid = _zero_torque_point_jit(params, jnp.asarray(e_af, jnp.result_type(params.joint.J)))
        if not bool(valid):
            raise ValueError(f"e_af = {e_af}: no e_ae in [0, 1] gives zero torque at θ = 0; pass e_ae explicitly")
        e_ae = float(ea)
    if M_e is None:
        M_e = sinusoidal_tremor(amplitude, frequency, phase)
    inp = make_inputs(params.n_muscles, u_h=u_h, e_af=float(e_af), e_ae=float(e_ae), M_e=M_e, pulses=pulses)
    dtype = jnp.result_type(params.joint.J)
    k_c = {v: float(_k_c_at_zero(params, jnp.asarray(e_af, dtype), jnp.asarray(e_ae, dtype), variant=v))
           for v in MUSCLE_VARIANTS}
    trajs, mets, th_eq = {}, {}, {}
    e_m = channel_to_muscles(params, jnp.asarray([e_af, e_ae]))
    uh_m = inp.u_h(0.0)
    metric_fn = jax.jit(partial(tremor_metrics, t_start=t_transient, drive_phase=phase))
    for v in variants:
        if v == "reduced":
            tr = simulate(params, inp, duration=duration, dt=dt, variant="reduced", reduced_stiffness=k_c["full"],
                          save_every=save_every, theta0=theta0)
            th_eq[v] = 0.0
        else:
            tr = simulate(params, inp, duration=duration, dt=dt, variant=v, save_every=save_every, theta0=theta0)
            th, _, st = _release_jit(params, e_m, uh_m, 0.0, v)
            th_eq[v] = float(th) if int(st) == 0 else float("nan")
        trajs[v] = tr
        mets[v] = jax.tree.map(np.asarray, metric_fn(tr.t, tr.theta, tr.omega, frequency))
    ref = mets.get("no_muscle")
    if ref is None:
        tr = simulate(params, inp, duration=duration, dt=dt, variant="no_muscle", save_every=save_every,
                      theta0=theta0)
        ref = jax.tree.map(np.asarray, metric_fn(tr.t, tr.theta, tr.omega, frequency))
    att = {v: float(m.theta_amplitude / ref.theta_amplitude) for v, m in mets.items()}
    return Fig5Result(trajs, mets, att, float(e_af), float(e_ae), k_c, th_eq,
                      dict(amplitude=float(amplitude), frequency=float(frequency), phase=float(phase)),
                      float(t_transient))


# ---------------------------------------------------------------------------------------
# attenuation maps
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AttenuationMap:
    """Result of :func:`attenuation_map` (numpy arrays).

    Attributes:
        u_c0 (U,), frequency (F,) [Hz], amplitude [N·m]: the grid and the drive amplitude.
        e_af, e_ae, k_c (U,): the co-activation f0(u_c0) and the full model's k_c [N·m/rad].
        reference: :class:`TremorMetrics` of the no-muscle response, fields (F,).
        metrics: variant -> :class:`TremorMetrics` with fields (U, F).
        attenuation: variant -> θ-amplitude ratio vs the no-muscle response (U, F).
        ok: variant -> bool (U, F): finite, inside the range of motion, and the
            co-activation's static equilibrium converged (status 0) for muscle variants.
        status: variant -> int (U, F) release-equilibrium status of the co-activation.
        curve_source: which zero-torque implementation gave f0.
    """

    u_c0: Any
    frequency: Any
    amplitude: float
    e_af: Any
    e_ae: Any
    k_c: Any
    reference: Any
    metrics: dict
    attenuation: dict
    ok: dict
    status: dict
    curve_source: str

    def to_columns(self) -> dict:
        """Long-format columns (one row per variant × u_c0 × frequency) for CSV output."""
        cols = {k: [] for k in ("variant_index", "u_c0", "e_af", "e_ae", "k_c", "frequency", "theta_amplitude",
                                "omega_amplitude", "theta_phase", "theta_mean", "dominant_frequency",
                                "reference_theta_amplitude", "attenuation", "ok")}
        U, F = len(self.u_c0), len(self.frequency)
        uu, ff = np.meshgrid(np.arange(U), np.arange(F), indexing="ij")
        for vi, (v, m) in enumerate(self.metrics.items()):
            cols["variant_index"].append(np.full(U * F, vi))
            cols["u_c0"].append(np.asarray(self.u_c0)[uu].ravel())
            cols["e_af"].append(np.asarray(self.e_af)[uu].ravel())
            cols["e_ae"].append(np.asarray(self.e_ae)[uu].ravel())
            cols["k_c"].append(np.asarray(self.k_c)[uu].ravel())
            cols["frequency"].append(np.asarray(self.frequency)[ff].ravel())
            for k in ("theta_amplitude", "omega_amplitude", "theta_phase", "theta_mean", "dominant_frequency"):
                cols[k].append(np.asarray(getattr(m, k)).ravel())
            cols["reference_theta_amplitude"].append(np.asarray(self.reference.theta_amplitude)[ff].ravel())
            cols["attenuation"].append(np.asarray(self.attenuation[v]).ravel())
            cols["ok"].append(np.asarray(self.ok[v]).astype(float).ravel())
        return {k: np.concatenate(v) for k, v in cols.items()}


def attenuation_map(params: Params, *, u_c0=None, frequencies=None, amplitude: float = 0.2,
                    variants=MAP_VARIANTS, duration: float = 2.0, t_transient: float = 1.0,
                    dt: float = DEFAULT_DT, save_every: int = 10, batch_size: int | None = None,
                    curve: dict | None = None) -> AttenuationMap:
    """Tremor attenuation over co-contraction level u_c0 (along C0) × tremor frequency.

    For each variant, every (u_c0, f) point is one simulation of the wrist at the constant
    co-activation f0(u_c0) under M_e = A sin(2π f t), and the whole grid is ONE compiled,
    vectorised call (``vmap``; ``lax.map`` over chunks of ``batch_size`` to bound memory).
    Only the metrics leave the compiled call (trajectories are reduced inside).  The
    reference is the no-muscle response at each frequency; "reduced" is eqs. (13)-(14)
    with the full model's k_c(f0(u_c0)) (no damping, no reflex dynamics).

    Args:
        params: :class:`~wristjax.params.Params`.
        u_c0: co-contraction levels in [0, 1] (U,) (default 11 levels 0..1).
        frequencies: tremor frequencies [Hz] (F,) (default 3..12 Hz, 10 values).
        amplitude: tremor moment amplitude [N·m].
        variants: subset of ("full", "simplified", "reduced").
        duration [s], t_transient [s] (analysis start), dt [s], save_every.
        batch_size: simulations per vmapped chunk (None = all at once).
        curve: precomputed :func:`co_contraction_curve` (default: computed here).

    Returns:
        :class:`AttenuationMap`.
    """
    validate_params(params)
    u = np.linspace(0.0, 1.0, 11) if u_c0 is None else np.asarray(u_c0, float).ravel()
    f = np.linspace(3.0, 12.0, 10) if frequencies is None else np.asarray(frequencies, float).ravel()
    if np.any(f <= 0) or not np.all(np.isfinite(f)):
        raise ValueError("frequencies must be positive and finite [Hz]")
    if np.any(f * (duration - t_transient) < 1.0 - 1e-9):
        raise ValueError("duration - t_transient must hold at least one period of the lowest frequency")
    for v in variants:
        if v not in MAP_VARIANTS:
            raise ValueError(f"variants: unknown variant {v!r}; choose from {MAP_VARIANTS}")
    curve = co_contraction_curve(params) if curve is None else curve
    e_af, e_ae, k_c = curve_at(curve, u)
    U, F = len(u), len(f)
    kw = dict(duration=duration, dt=dt, save_every=save_every, batch_size=batch_size)
    ref, _, _ = batched_points(params, "no_muscle", np.zeros(F), np.zeros(F), np.full(F, amplitude), f,
                                np.zeros(F), t_transient, **kw)
    ref = jax.tree.map(np.asarray, ref)
    uu, ff = np.meshgrid(np.arange(U), np.arange(F), indexing="ij")
    uu, ff = uu.ravel(), ff.ravel()
    mets, att, oks, sts = {}, {}, {}, {}
    for v in variants:
        m, ok, st = batched_points(params, v, e_af[uu], e_ae[uu], np.full(U * F, amplitude), f[ff], k_c[uu],
                                    t_transient, **kw)
        m = jax.tree.map(lambda x: np.asarray(x).reshape(U, F), m)
        mets[v] = m
        att[v] = m.theta_amplitude / ref.theta_amplitude[None, :]
        sts[v] = np.asarray(st).reshape(U, F)
        oks[v] = np.asarray(ok).reshape(U, F) & (sts[v] == 0)
    return AttenuationMap(u, f, float(amplitude), e_af, e_ae, k_c, ref, mets, att, oks, sts, curve["source"])


# ---------------------------------------------------------------------------------------
# mechanism study: which ingredient decides full vs simplified
# ---------------------------------------------------------------------------------------
#: (label, parameter overrides for the full model, e_af or None (= study default), frequency or None)
DEFAULT_MECHANISMS = (
    ("baseline", {}, None, None),
    ("reflex off (k_rfs = k_rfd = 0)", dict(k_rfs=0.0, k_rfd=0.0), None, None),
    ("velocity reflex off (k_rfd = 0)", dict(k_rfd=0.0), None, None),
    ("reflex gains x2", "gains_x2", None, None),
    ("reflex delay 10 ms", dict(tau_d=0.010), None, None),
    ("reflex delay 50% longer", "delay_x1.5", None, None),
    ("stiff tendon (eps0_se / 4)", "eps0_div4", None, None),
    ("very stiff tendon (eps0_se / 20)", "eps0_div20", None, None),
    ("very stiff tendon + reflex off", "stiff_noreflex", None, None),
    ("compliant tendon (eps0_se x 2)", "eps0_x2", None, None),
    ("low activation (e_af = 0.05)", {}, 0.05, None),
    ("high activation (e_af = 0.5)", {}, 0.5, None),
    ("frequency 3 Hz", {}, None, 3.0),
    ("frequency 8 Hz", {}, None, 8.0),
    ("frequency 12 Hz", {}, None, 12.0),
)


def _resolve_overrides(params, ov):
    mp = params.muscles
    if isinstance(ov, dict):
        return ov
    table = {
        "gains_x2": dict(k_rfs=2 * np.asarray(mp.k_rfs), k_rfd=2 * np.asarray(mp.k_rfd)),
        # exactly 1.5 x (the delay line reads fractional delays; it was rounded to whole steps before)
        "delay_x1.5": dict(tau_d=1.5 * np.asarray(mp.tau_d)),
        "eps0_div4": dict(eps0_se=np.asarray(mp.eps0_se) / 4),
        "eps0_div20": dict(eps0_se=np.asarray(mp.eps0_se) / 20),
        "stiff_noreflex": dict(eps0_se=np.asarray(mp.eps0_se) / 20, k_rfs=0.0, k_rfd=0.0),
        "eps0_x2": dict(eps0_se=np.asarray(mp.eps0_se) * 2),
    }
    return table[ov]


def mechanism_study(params: Params, *, e_af: float = 0.2, amplitude: float = 0.2, frequency: float = 5.0,
                    mechanisms=DEFAULT_MECHANISMS, duration: float = 2.0, t_transient: float = 1.0,
                    dt: float = DEFAULT_DT, save_every: int = 10) -> dict:
    """Switch one ingredient at a time and compare full vs simplified tremor attenuation.

    Each case changes the full model's parameters (tendon compliance eps0_se, reflex
    gains k_rfs/k_rfd, delay τ_d), the activation level e_af (e_ae on the zero-torque
    curve of the *modified* full model, so every case trembles about θ = 0) or the
    frequency.  The simplified model (rigid tendon, no reflex) runs at the same
    co-activation.  All cases of one variant run as one vmapped call over stacked
    parameter sets (delays are traced; the ring buffer is sized for the longest).

    Returns:
        dict of numpy arrays/lists, one entry per case: ``label``, ``e_af``, ``e_ae``,
        ``frequency``, ``amp_no_muscle``, ``amp_full``, ``amp_simplified`` [rad],
        ``att_full``, ``att_simplified`` (ratios vs no muscle), ``k_c_full``,
        ``k_c_simplified`` [N·m/rad] (static stiffness at θ = 0), ``phase_full``,
        ``phase_simplified`` [rad], ``ok``.
    """
    validate_params(params)
    plist, rows = [], []
    for label, ov, eaf, fr in mechanisms:
        p = params.replace(**_resolve_overrides(params, ov)) if ov else params
        eaf = e_af if eaf is None else eaf
        fr = frequency if fr is None else fr
        ea, _, valid = _zero_torque_point_jit(p, jnp.asarray(eaf, jnp.result_type(p.joint.J)))
        plist.append(p)
        rows.append((label, float(eaf), float(ea), float(fr), bool(valid)))
    P = jax.tree.map(lambda *xs: jnp.stack(xs), *plist)
    nb = max(n_buffer(p, dt) for p in plist)
    dtype = jnp.result_type(params.joint.J)
    eaf = jnp.asarray([r[1] for r in rows], dtype)
    eae = jnp.asarray([r[2] for r in rows], dtype)
    fr = jnp.asarray([r[3] for r in rows], dtype)
    out = {}
    for v in ("no_muscle", "full", "simplified"):
        fn = partial(tremor_point, variant=v, duration=float(duration), dt=float(dt), save_every=int(save_every),
                     n_buffer=nb, vectorize="batch")
        ts = jnp.asarray(t_transient, dtype)
        m, ok, st = jax.jit(jax.vmap(lambda p, a, b, f: fn(p, a, b, jnp.asarray(amplitude, dtype), f,
                                                           jnp.zeros((), dtype), ts)))(P, eaf, eae, fr)
        out[v] = (jax.tree.map(np.asarray, m), np.asarray(ok) & (np.asarray(st) == 0))
    kc = {v: np.asarray(jax.jit(jax.vmap(partial(_k_c_at_zero, variant=v)))(P, eaf, eae)) for v in MUSCLE_VARIANTS}
    ref = out["no_muscle"][0].theta_amplitude
    return dict(
        label=[r[0] for r in rows], e_af=np.asarray(eaf), e_ae=np.asarray(eae), frequency=np.asarray(fr),
        amp_no_muscle=ref, amp_full=out["full"][0].theta_amplitude, amp_simplified=out["simplified"][0].theta_amplitude,
        att_full=out["full"][0].theta_amplitude / ref, att_simplified=out["simplified"][0].theta_amplitude / ref,
        phase_full=out["full"][0].theta_phase, phase_simplified=out["simplified"][0].theta_phase,
        k_c_full=kc["full"], k_c_simplified=kc["simplified"],
        ok=out["full"][1] & out["simplified"][1] & np.asarray([r[4] for r in rows]))


# ---------------------------------------------------------------------------------------
# reduced model from the curve, eqs. (13)-(14)
# ---------------------------------------------------------------------------------------
def simulate_reduced_at(params, curve: ZeroTorqueCurve, u_c0, inputs, *, duration: float, dt: float = DEFAULT_DT,
                        theta0=None, save_every: int = 1):
    """Simulate the reduced model J θ̈ = -M_p - k_c(f0(u_c0)) θ + M_g + M_e (eqs. (13)-(14)).

    Args:
        params: :class:`~wristjax.params.Params`; curve: from :func:`zero_torque_curve`;
        u_c0: co-contraction level in [0, 1] (scalar); inputs: :class:`~wristjax.inputs.Inputs`
            (only ``M_e`` is used); duration, dt [s]; theta0 [rad] (default 0).

    Returns:
        :class:`~wristjax.simulate.Trajectory` (muscle fields zero, M_muscle = -k_c θ).
    """
    k = k_c_at(curve, u_c0)
    return simulate(params, inputs, duration=duration, dt=dt, variant="reduced", reduced_stiffness=k,
                    theta0=theta0, save_every=save_every)


def compare_full_reduced(params, curve: ZeroTorqueCurve, u_c0, M_e, *, duration: float, dt: float = DEFAULT_DT,
                         save_every: int = 1, variant: str = "full"):
    """Full (or simplified) model at the co-activation f0(u_c0) and the reduced model, same M_e.

    Args:
        params: :class:`~wristjax.params.Params`; curve: :class:`ZeroTorqueCurve`;
        u_c0: co-contraction level in [0, 1] (Python float or concrete scalar);
        M_e: external moment, a :class:`~wristjax.inputs.Signal` (e.g. ``sinusoid(0.1, 5.0)``) or
            a constant [N·m]; duration, dt [s]; variant: "full" or "simplified".

    Returns:
        (full Trajectory, reduced Trajectory, dict(e_af, e_ae, k_c)).  Both start at θ = 0,
        the zero-torque posture of f0(u_c0).
    """
    e_af, e_ae = f0(curve, u_c0)
    k = k_c_at(curve, u_c0)
    inputs = make_inputs(params.n_muscles, e_af=float(e_af), e_ae=float(e_ae), M_e=M_e)
    full = simulate(params, inputs, duration=duration, dt=dt, variant=variant, theta0=0.0, save_every=save_every)
    red = simulate(params, inputs, duration=duration, dt=dt, variant="reduced", reduced_stiffness=k, theta0=0.0,
                   save_every=save_every)
    return full, red, dict(e_af=e_af, e_ae=e_ae, k_c=k)
