"""Joint impedance maps from the exact linearisation (issue 13): stiffness, damping, attenuation.

Built on :mod:`wristjax.linear`.  Every map is one compiled, vmapped call per variant:

* :func:`impedance_at`: impedance, muscles' contribution and attenuation of any batch of
  co-activations on any frequency grid;
* :func:`impedance_map`: the same along the zero-torque curve C0 (u_c0 × f), with the
  static k_c of :func:`wristjax.k_c_at` alongside (the f → 0 limit of the muscles' part);
* :func:`damping_along_c0`: the co-contraction contribution to damping b_c(u_c0) averaged
  over a tremor band (the paper's open question);
* :func:`stability_map`: the rightmost characteristic roots over the co-activation grid;
* :func:`claim_search`: where (in the dossier's parameter ranges) the full model would
  attenuate more than the simplified one at the tremor band (the paper's claim).

Definitions (SI): Z(f) = M_e/θ [N·m/rad]; stiffness K = Re Z + J(2πf)² [N·m/rad]; damping
B = Im Z/(2πf) [N·m·s/rad]; the muscles' contribution Z_mus = Z - Z_joint(θ*) with
Z_joint = -J(2πf)² + j2πf ∂M_p/∂ω + ∂(M_p - M_g)/∂θ the passive joint at the same angle;
attenuation = |H_θ| / |H_θ of the no-muscle joint| (the same ratio as
:func:`wristjax.tremor.attenuation_map`, whose reference is the no-muscle response).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

# --- the only names imported from the rest of the package (remap here after a re-layout) ---
from .statics import f0, k_c_at, zero_torque_curve
from .physics.joint import gravity_moment, passive_moment
from .linear import characteristic_roots, describing_response, joint_impedance, linearise
from .params import Params
from .tremor.points import batched_points

__all__ = ["ImpedanceMap", "impedance_at", "compare_with_simulation", "impedance_map", "damping_along_c0",
           "stability_map", "band_mask",
           "claim_search", "TREMOR_BAND", "CLAIM_RANGES"]

#: tremor band [Hz] over which the damping and attenuation summaries are averaged
TREMOR_BAND = (4.0, 12.0)


def _dtype(params):
    return jnp.result_type(params.joint.J)


def _check_freq(frequencies):
    f = np.asarray(frequencies, float).ravel()
    if f.size == 0 or not np.all(np.isfinite(f)) or np.any(f < 0):
        raise ValueError("frequencies must be a non-empty array of finite values >= 0 Hz")
    return f


def _joint_impedance(params, theta, frequencies):
    """Passive joint's Z_joint(f) at θ (ω = 0): -J w² + j w ∂M_p/∂ω + ∂(M_p - M_g)/∂θ."""
    jp = params.joint
    w = 2 * jnp.pi * frequencies
    k = jax.grad(lambda th: passive_moment(th, 0.0, jp) - gravity_moment(th, jp))(theta)
    b = jax.grad(lambda om: passive_moment(theta, om, jp))(jnp.zeros_like(theta))
    return -jp.J * w**2 + 1j * w * b + k


def _reference_response(params, frequencies):
    """H_θ of the no-muscle joint (its release equilibrium at zero excitation), (F,)."""
    z = jnp.zeros((), _dtype(params))
    lin = linearise(params, z, z, variant="no_muscle")
    return joint_impedance(lin, frequencies)["H_theta"]


def impedance_at(params: Params, e_af, e_ae, frequencies, *, variant: str = "full", u_h=None, k_c=None) -> dict:
    """Impedance, the muscles' part and the small-signal attenuation at given co-activations.

    Args:
        params: unbatched :class:`~wristjax.params.Params`.
        e_af, e_ae: FES excitations in [0, 1], one broadcast shape ``B``.
        frequencies: (F,) [Hz].
        variant: "full", "simplified", "no_muscle" or "reduced" (needs ``k_c`` [N·m/rad]).
        u_h: descending drive (scalar or (M,)).

    Returns:
        dict of numpy arrays: ``Z``, ``H_theta`` (complex ``B + (F,)``), ``stiffness``,
        ``damping`` (``B + (F,)``), ``Z_muscle``, ``stiffness_muscle``, ``damping_muscle``
        (muscles' contribution, ``B + (F,)``), ``attenuation`` |H_θ / H_θ,no muscle| and
        ``phase`` arg H_θ [rad] (``B + (F,)``), ``theta`` [rad], ``k_static``, ``k_c_static``
        [N·m/rad], ``ok`` and ``status`` (``B``).
    """
    f = _check_freq(frequencies)
    lin = linearise(params, e_af, e_ae, u_h=u_h, variant=variant, k_c=k_c)
    out = _impedance_arrays(params, lin, jnp.asarray(f, _dtype(params)))
    return jax.tree.map(np.asarray, out)


@jax.jit
def _impedance_arrays(params, lin, f):
    Zd = joint_impedance(lin, f)
    Zj = jax.vmap(lambda th: _joint_impedance(params, th, f))(lin.theta.reshape(-1)).reshape(lin.theta.shape + f.shape)
    Zm = Zd["Z"] - Zj
    w = 2 * jnp.pi * f
    ref = _reference_response(params, f)
    safe = jnp.where(w > 0, w, 1.0)
    return dict(Z=Zd["Z"], H_theta=Zd["H_theta"], stiffness=Zd["stiffness"], damping=Zd["damping"], Z_muscle=Zm,
                stiffness_muscle=jnp.real(Zm), damping_muscle=jnp.where(w > 0, jnp.imag(Zm) / safe, jnp.nan),
                attenuation=jnp.abs(Zd["H_theta"] / ref), phase=jnp.angle(Zd["H_theta"]), theta=lin.theta,
                k_static=lin.k_static, k_c_static=lin.k_c_static, ok=lin.ok, status=lin.status)


@dataclass(frozen=True)
class ImpedanceMap:
    """Result of :func:`impedance_map` (numpy arrays).

    Attributes:
        u_c0 (U,), frequency (F,) [Hz], e_af, e_ae (U,): the grid along C0.
        k_c_curve (U,): the existing static k_c(f0(u_c0)) of :func:`wristjax.k_c_at` [N·m/rad].
        variants: variant -> dict of :func:`impedance_at` arrays ((U, F) or (U,)).
        roots: variant -> dict of :func:`wristjax.linear.characteristic_roots` arrays, or {}.
    """

    u_c0: Any
    frequency: Any
    e_af: Any
    e_ae: Any
    k_c_curve: Any
    variants: dict
    roots: dict

    def to_columns(self) -> dict:
        """Long-format columns (one row per variant × u_c0 × frequency) for CSV output."""
        U, F = len(self.u_c0), len(self.frequency)
        uu, ff = np.meshgrid(np.arange(U), np.arange(F), indexing="ij")
        cols: dict = {k: [] for k in ("variant_index", "u_c0", "e_af", "e_ae", "frequency", "stiffness", "damping",
                                      "stiffness_muscle", "damping_muscle", "attenuation", "phase", "k_c_curve",
                                      "ok")}
        for vi, (v, d) in enumerate(self.variants.items()):
            cols["variant_index"].append(np.full(U * F, vi))
            cols["u_c0"].append(self.u_c0[uu].ravel())
            cols["e_af"].append(self.e_af[uu].ravel())
            cols["e_ae"].append(self.e_ae[uu].ravel())
            cols["frequency"].append(self.frequency[ff].ravel())
            for k in ("stiffness", "damping", "stiffness_muscle", "damping_muscle", "attenuation", "phase"):
                cols[k].append(np.asarray(d[k]).ravel())
            cols["k_c_curve"].append(self.k_c_curve[uu].ravel())
            cols["ok"].append(np.asarray(d["ok"])[uu].astype(float).ravel())
        return {k: np.concatenate(v) for k, v in cols.items()}


def impedance_map(params: Params, *, u_c0=None, frequencies=None, variants=("full", "simplified", "reduced"),
                  u_h=None, curve=None, roots: bool = True, n_curve: int = 201) -> ImpedanceMap:
    """Stiffness, damping, muscles' contribution and attenuation over u_c0 × f along C0.

    The co-activations are f0(u_c0) on the full model's zero-torque curve
    (:func:`wristjax.zero_torque_curve`); every variant sees the same co-activation (as in
    :func:`wristjax.tremor.attenuation_map`) and is linearised at its own release equilibrium;
    "reduced" uses the curve's k_c.  One compiled call per variant.

    Args:
        params: unbatched :class:`~wristjax.params.Params`.
        u_c0: (U,) levels in [0, 1] (default 101 levels); frequencies: (F,) [Hz] (default
            50 values 0.5..20 Hz).
        variants: any of "full", "simplified", "no_muscle", "reduced".
        u_h: descending drive; curve: a precomputed :class:`~wristjax.ZeroTorqueCurve`.
        roots: also compute the rightmost characteristic roots of each variant.
        n_curve: points of the zero-torque curve when it is computed here.

    Returns:
        :class:`ImpedanceMap`.
    """
    u = np.linspace(0.0, 1.0, 101) if u_c0 is None else np.asarray(u_c0, float).ravel()
    if u.size == 0 or np.any(~np.isfinite(u)) or np.any(u < 0) or np.any(u > 1):
        raise ValueError("u_c0 must be a non-empty array of values in [0, 1]")
    f = _check_freq(np.linspace(0.5, 20.0, 50) if frequencies is None else frequencies)
    curve = zero_torque_curve(params, n=n_curve, u_h=u_h) if curve is None else curve
    if not bool(np.asarray(curve.exists)):
        raise ValueError("the zero-torque curve does not cross the unit square for these params")
    ef, ee = (np.asarray(x) for x in f0(curve, jnp.asarray(u)))
    kc = np.asarray(k_c_at(curve, jnp.asarray(u)))
    out, rts = {}, {}
    for v in variants:
        out[v] = impedance_at(params, ef, ee, f, variant=v, u_h=u_h, k_c=kc if v == "reduced" else None)
        if roots:
            lin = linearise(params, ef, ee, u_h=u_h, variant=v, k_c=kc if v == "reduced" else None)
            rts[v] = jax.tree.map(np.asarray, characteristic_roots(lin))
    return ImpedanceMap(u, f, ef, ee, kc, out, rts)


def band_mask(frequencies, band=TREMOR_BAND):
    """Boolean mask of the frequencies inside ``band`` = (lo, hi) [Hz]; ValueError if empty."""
    f = np.asarray(frequencies, float)
    m = (f >= band[0]) & (f <= band[1])
    if not m.any():
        raise ValueError(f"no frequency of the grid lies in the band {band} Hz")
    return m


def damping_along_c0(imap: ImpedanceMap, *, band=TREMOR_BAND, variant: str = "full") -> dict:
    """Co-contraction contribution to damping b_c(u_c0), averaged over the tremor ``band``.

    Returns:
        dict (U,) arrays: ``b_c`` (mean muscles' damping in the band [N·m·s/rad]), ``b_c_min``,
        ``b_c_max`` (its range over the band), ``k_c_band`` (mean muscles' stiffness in the band
        [N·m/rad]), ``attenuation_band`` (mean attenuation in the band).
    """
    d = imap.variants[variant]
    m = band_mask(imap.frequency, band)
    bm = d["damping_muscle"][:, m]
    return dict(b_c=bm.mean(1), b_c_min=bm.min(1), b_c_max=bm.max(1),
                k_c_band=d["stiffness_muscle"][:, m].mean(1), attenuation_band=d["attenuation"][:, m].mean(1))


def stability_map(params: Params, n: int = 21, *, variant: str = "full", u_h=None, n_roots: int = 4) -> dict:
    """Rightmost characteristic roots over the co-activation grid e_af × e_ae ∈ [0, 1]² (n × n).

    Returns:
        dict of numpy arrays: ``levels`` (n,), ``abscissa`` (n, n) [1/s] (> 0: the equilibrium
        is unstable), ``roots`` (n, n, n_roots), ``frequency`` (n, n, n_roots) [Hz],
        ``damping_ratio`` (n, n, n_roots), ``residual`` (n, n, n_roots), ``ok`` (n, n).
    """
    lv = np.linspace(0.0, 1.0, int(n))
    E, K = np.meshgrid(lv, lv, indexing="ij")
    lin = linearise(params, E, K, u_h=u_h, variant=variant)
    r = jax.tree.map(np.asarray, characteristic_roots(lin, n_roots=n_roots))
    return dict(levels=lv, ok=np.asarray(lin.ok), **r)


# ---------------------------------------------------------------------------------------
# item 5: where would the paper's claim (full attenuates more than simplified) hold?
# ---------------------------------------------------------------------------------------
#: dossier ranges searched (parameters.md §5, §9): scalar multipliers or values applied to every muscle
CLAIM_RANGES = {
    "eps0_se": (0.02, 0.05),
    "u_gamma": (0.0, 0.3),
    "k_rfs": (1.0, 36.0),
    "k_rfd_ratio": (0.02, 0.1),  # k_rfd / k_rfs [s]
    "tau_d": (0.020, 0.040),
}


def _claim_point(params, eps0_se, u_gamma, k_rfs, k_rfd, tau_d, e_af, e_ae, f):
    M = params.n_muscles
    p = params.replace(eps0_se=jnp.full((M,), eps0_se), u_gamma=jnp.full((M,), u_gamma),
                       k_rfs=jnp.full((M,), k_rfs), k_rfd=jnp.full((M,), k_rfd), tau_d=jnp.full((M,), tau_d))
    lf = linearise(p, e_af, e_ae, variant="full")
    ls = linearise(p, e_af, e_ae, variant="simplified")
    hf = joint_impedance(lf, f)["H_theta"]
    hs = joint_impedance(ls, f)["H_theta"]
    ratio = jnp.mean(jnp.abs(hf) / jnp.abs(hs))
    ab = characteristic_roots(lf, n_roots=2)["abscissa"]
    return ratio, ab, lf.ok & ls.ok


def claim_search(params: Params, *, axes=("eps0_se", "u_gamma"), n: int = 9, u_c0=(0.2, 0.5, 0.8),
                 fixed: dict | None = None, band=TREMOR_BAND, n_freq: int = 9, curve=None) -> dict:
    """Full-vs-simplified attenuation at the tremor band over two parameter axes and u_c0.

    For each point of an n × n grid over two of :data:`CLAIM_RANGES` (the others fixed at
    ``fixed`` or the defaults' values) and each co-contraction level (f0(u_c0) on the
    default parameters' C0), the ratio |H_full| / |H_simplified| averaged over ``n_freq``
    frequencies in ``band``: < 1 is where the paper's claim (the simplified model
    underestimates the muscles' impedance) holds.  One vmapped call.

    Returns:
        dict of numpy arrays: ``axes`` (names), ``x``, ``y`` (n,), ``u_c0`` (C,), ``ratio``
        (C, n, n), ``abscissa`` (C, n, n) [1/s] of the full model, ``ok`` (C, n, n).
    """
    for a in axes:
        if a not in CLAIM_RANGES:
            raise ValueError(f"axes: unknown axis {a!r}; choose from {sorted(CLAIM_RANGES)}")
    mp = params.muscles
    base = dict(eps0_se=float(np.mean(mp.eps0_se)), u_gamma=float(np.mean(mp.u_gamma)),
                k_rfs=float(np.mean(mp.k_rfs)), k_rfd_ratio=float(np.mean(mp.k_rfd) / np.mean(mp.k_rfs)),
                tau_d=float(np.mean(mp.tau_d)))
    for k, v in (fixed or {}).items():
        if k not in base:
            raise ValueError(f"fixed: unknown parameter {k!r}; choose from {sorted(base)}")
        base[k] = float(v)
    xs = np.linspace(*CLAIM_RANGES[axes[0]], n)
    ys = np.linspace(*CLAIM_RANGES[axes[1]], n)
    curve = zero_torque_curve(params) if curve is None else curve
    uc = np.asarray(u_c0, float)
    ef, ee = (np.asarray(v) for v in f0(curve, jnp.asarray(uc)))
    fr = np.linspace(band[0], band[1], n_freq)
    C = len(uc)
    cols = {k: np.full((C, n, n), v) for k, v in base.items()}
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    cols[axes[0]] = np.broadcast_to(X, (C, n, n)).copy()
    cols[axes[1]] = np.broadcast_to(Y, (C, n, n)).copy()
    EF = np.broadcast_to(ef[:, None, None], (C, n, n))
    EE = np.broadcast_to(ee[:, None, None], (C, n, n))
    dt = _dtype(params)
    args = [jnp.asarray(np.ravel(a), dt) for a in (cols["eps0_se"], cols["u_gamma"], cols["k_rfs"],
                                                     cols["k_rfd_ratio"] * cols["k_rfs"], cols["tau_d"], EF, EE)]
    ratio, ab, ok = _claim_batch(params, *args, jnp.asarray(fr, dt))
    shp = (C, n, n)
    return dict(axes=tuple(axes), x=xs, y=ys, u_c0=uc, ratio=np.asarray(ratio).reshape(shp),
                abscissa=np.asarray(ab).reshape(shp), ok=np.asarray(ok).reshape(shp), fixed=base, band=band)


@jax.jit
def _claim_batch(params, *args):
    *pts, f = args
    return jax.vmap(partial(_claim_point, params), in_axes=(0,) * 7 + (None,))(*pts, f)


# ---------------------------------------------------------------------------------------
# verification against simulation (the existing tremor point simulation and metrics)
# ---------------------------------------------------------------------------------------
def compare_with_simulation(params: Params, u_c0, frequencies, *, amplitude: float = 0.01,
                            variants=("full", "simplified"), duration: float = 3.0, t_transient: float = 1.5,
                            dt: float = 2e-4, save_every: int = 5, curve=None) -> dict:
    """Small-signal attenuation and phase vs simulated steady-state harmonics at (u_c0, f) points.

    Each point is simulated with the cached batch of :func:`wristjax.tremor.points.batched_points` (constant co-activation
    f0(u_c0), M_e = A sin(2πft), metrics from :func:`wristjax.tremor.tremor_metrics`, i.e. the
    harmonic fit at f after ``t_transient``), as is the no-muscle reference at the same f; all
    points of a variant are one vmapped call.

    Args:
        params: :class:`~wristjax.params.Params`; u_c0, frequencies: (P,) paired points
            ([0, 1], [Hz]); amplitude: A [N·m]; variants; duration, t_transient, dt [s];
            save_every.

    Returns:
        dict: ``u_c0``, ``frequency`` (P,) and per variant ``<v>_att_sim``, ``<v>_att_lin``,
        ``<v>_phase_sim``, ``<v>_phase_lin`` [rad], ``<v>_att_err`` (relative), ``<v>_phase_err``
        [deg] (linear minus simulated, wrapped), the same with ``_hb`` for the harmonic-balance
        small-signal response (:func:`wristjax.linear.describing_response`), ``<v>_hb_converged``
        (its Newton iteration settled), ``<v>_ok`` (both sides ok) (P,) numpy arrays.
    """
    u = np.asarray(u_c0, float).ravel()
    fr = _check_freq(frequencies)
    if u.shape != fr.shape:
        raise ValueError(f"u_c0 and frequencies must pair up, got shapes {u.shape} and {fr.shape}")
    curve = zero_torque_curve(params) if curve is None else curve
    ef, ee = (np.asarray(x) for x in f0(curve, jnp.asarray(u)))
    kc = np.asarray(k_c_at(curve, jnp.asarray(u)))
    dtp = _dtype(params)

    def sim(variant, a, b, f, k):  # one cached compiled batch per variant (tremor.batched_points)
        m, ok, st = batched_points(params, variant, a, b, np.full_like(f, float(amplitude)), f, k, float(t_transient),
                                   duration=float(duration), dt=float(dt), save_every=int(save_every))
        return np.asarray(m.theta_amplitude), np.asarray(m.theta_phase), np.asarray(ok) & (np.asarray(st) == 0)

    z = np.zeros_like(u)
    ref_amp, _, ref_ok = sim("no_muscle", z, z, fr, z)
    out = dict(u_c0=u, frequency=fr, amplitude=float(amplitude))
    idx = np.arange(len(u))
    for v in variants:
        amp, ph, ok = sim(v, ef, ee, fr, kc)
        d = impedance_at(params, ef, ee, fr, variant=v, k_c=kc if v == "reduced" else None)
        att_lin, ph_lin = d["attenuation"][idx, idx], d["phase"][idx, idx]
        lin = linearise(params, ef, ee, variant=v, k_c=kc if v == "reduced" else None)
        dr = describing_response(params, lin, fr, variant=v, paired=True)
        hb = np.asarray(dr["theta"])
        out[f"{v}_hb_converged"] = np.asarray(dr["converged"])
        href = np.asarray(_reference_response(params, jnp.asarray(fr, dtp)))
        out[f"{v}_att_hb"] = np.abs(hb / href)
        out[f"{v}_phase_hb"] = np.angle(hb)
        att_sim = amp / ref_amp
        out[f"{v}_att_err_hb"] = out[f"{v}_att_hb"] / att_sim - 1.0
        out[f"{v}_phase_err_hb"] = np.degrees(np.angle(np.exp(1j * (np.angle(hb) - ph))))
        out[f"{v}_att_sim"], out[f"{v}_att_lin"] = att_sim, att_lin
        out[f"{v}_phase_sim"], out[f"{v}_phase_lin"] = ph, ph_lin
        out[f"{v}_att_err"] = att_lin / att_sim - 1.0
        out[f"{v}_phase_err"] = np.degrees(np.angle(np.exp(1j * (ph_lin - ph))))
        out[f"{v}_ok"] = ok & ref_ok & d["ok"]
    return out
