"""Peer benchmark: the same equilibrium + stiffness map task in OpenSim 4.6 (issue 7, item 4).

Built here through OpenSim's Python API: a one-degree-of-freedom wrist (a PinJoint
between ground = forearm and the hand, coordinate ``flexion``, + = flexion, range
±1.22 rad, no gravity: the default neutral forearm has M_g = 0) with FCR, ECRL and
ECRB as ``Millard2012EquilibriumMuscle`` with wristjax's default F0, l0 and l_ts
(pennation 0, compliant tendon, the tendon curve's strain at F0 set to wristjax's
eps0_se, every other curve at Millard's defaults), and the same two-sided passive
joint moment M_p as an ``ExpressionBasedCoordinateForce``.

Each muscle path has two points: the origin fixed on the forearm and the insertion a
``MovingPathPoint`` on the hand (an OpenSim feature for tendons that slide over
bones) whose hand-frame location follows θ so that the path length equals wristjax's
L_MT(θ) polynomial over the whole range.  The moment arm OpenSim computes is then
-dL_MT/dθ: it matches the default geometry at θ = 0 (as the issue asks) and over the
range (checks ``moment_arm_*``), so the two maps differ only by the muscle models
(Millard's curves vs Winters', no reflex in OpenSim).  A fixed two-point path cannot
do this: its moment arm changes by up to 9 mm over the range.

Task, as wristjax's map: for each co-activation (e_af -> FCR, e_ae -> ECRL and ECRB;
activation = excitation, activation dynamics ignored, Millard's minimum activation
0.01 applies), the equilibrium angle reached on release from θ = 0 (march from 0 in
the direction the net moment pushes, brentq on the first sign change; the net moment
calls ``equilibrateMuscles`` at every evaluation) and the muscle stiffness k_c by a
central finite difference (h = 1e-3 rad) of Σ F_t r with re-equilibrated muscles.
No reflex in OpenSim (its muscles have no spindles), so the wristjax map used for the
side-by-side figure is computed with k_rfs = 0 as well; the per-point timing compares
against the full wristjax map (reflex included), the harder of the two.

Skips with a clear message when ``import opensim`` fails (``pip install -e .[peers]``).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def _moving_insertion(coef, D, theta_range=1.3, n_knots=105):
    """Hand-frame insertion path (x_h(θ), y_h(θ)) [m] reproducing L_MT(θ) exactly.

    The origin is fixed on the forearm at O = (dL/dθ(0), -D); the insertion is placed, in
    ground coordinates, at G(θ) = (dL/dθ(0), -D + L_MT(θ)): the path stays parallel to the
    forearm, its length is the polynomial's L_MT(θ), and the moment arm OpenSim computes is
    -dL_MT/dθ (a straight line at x = dL/dθ(0) through the joint frame gives exactly r(0)).
    Returned in the hand frame, P(θ) = R(-θ) G(θ), sampled on ``n_knots`` knots for SimmSpline.
    """
    c = np.asarray(coef, float)
    th = np.linspace(-theta_range, theta_range, n_knots)
    L = np.polyval(c[::-1], th)
    gx = np.full_like(th, c[1])
    gy = -D + L
    xh = gx * np.cos(th) + gy * np.sin(th)
    yh = -gx * np.sin(th) + gy * np.cos(th)
    return th, xh, yh


def _spline(osim, xs, ys):
    f = osim.SimmSpline()
    for a, b in zip(xs, ys):
        f.addPoint(float(a), float(b))
    return f


class OpenSimWrist:
    """The OpenSim 1-DOF wrist (see module docstring)."""

    def __init__(self, P):
        import opensim as osim

        try:  # no opensim.log in the working directory, and no per-muscle info chatter
            osim.Logger.removeFileSink()
            osim.Logger.setLevelString("Warn")
        except Exception:  # noqa: BLE001
            pass
        self.osim = osim
        self.P = P
        j = P["joint"]
        model = osim.Model()
        model.setName("wrist_1dof")
        model.setGravity(osim.Vec3(0, 0, 0))
        hand = osim.Body("hand", j["m_h"], osim.Vec3(j["d_h"], 0, 0), osim.Inertia(j["J"], j["J"], j["J"]))
        model.addBody(hand)
        joint = osim.PinJoint("wrist", model.getGround(), osim.Vec3(0), osim.Vec3(0), hand, osim.Vec3(0),
                              osim.Vec3(0))
        coord = joint.updCoordinate()
        coord.setName("flexion")
        coord.setRangeMin(j["theta_min"])
        coord.setRangeMax(j["theta_max"])
        model.addJoint(joint)
        self.muscles = []
        for m in P["muscles"]:
            D = m["coef"][0] - 0.03  # origin 3 cm short of the whole length: insertion ~3 cm distal
            th, xh, yh = _moving_insertion(m["coef"], D)
            mus = osim.Millard2012EquilibriumMuscle(m["name"], m["F0"], m["l0"], m["l_ts"], 0.0)
            mus.addNewPathPoint(m["name"] + "_origin", model.getGround(), osim.Vec3(m["coef"][1], -D, 0))
            mus.set_ignore_activation_dynamics(True)
            mus.set_ignore_tendon_compliance(False)
            mus.upd_TendonForceLengthCurve().set_strain_at_one_norm_force(m["eps0_se"])
            mpp = osim.MovingPathPoint()
            mpp.setName(m["name"] + "_insertion")
            mpp.setParentFrame(hand)
            mpp.set_x_location(_spline(osim, th, xh))
            mpp.set_y_location(_spline(osim, th, yh))
            mpp.set_z_location(osim.Constant(0.0))
            mpp.setXCoordinate(coord)
            mpp.setYCoordinate(coord)
            mpp.setZCoordinate(coord)
            mus.updGeometryPath().updPathPointSet().adoptAndAppend(mpp)
            model.addForce(mus)
            self.muscles.append(mus)
        expr = (f"-({j['k_p']}*q + {j['b_p']}*qdot + {j['k_pg_f']}*(exp({j['k_pe_f']}*q) - 1)"
                f" - {j['k_pg_e']}*(exp(-{j['k_pe_e']}*q) - 1))")
        passive = osim.ExpressionBasedCoordinateForce("flexion", expr)
        passive.setName("passive_joint")
        model.addForce(passive)
        self.passive = passive
        self.model = model
        self.state = model.initSystem()
        self.coord = model.getCoordinateSet().get("flexion")
        self.n_evals = 0

    def muscle_moments(self, theta, e_af, e_ae):
        """Per-muscle F_t r [N·m] at θ with equilibrated fibres (θ̇ = 0)."""
        s = self.state
        self.coord.setValue(s, float(theta))
        self.coord.setSpeedValue(s, 0.0)
        for m, mus in zip(self.P["muscles"], self.muscles):
            mus.setActivation(s, float(e_af if m["channel"] == 0 else e_ae))
        self.model.equilibrateMuscles(s)
        self.model.realizeDynamics(s)
        self.n_evals += 1
        return [mus.getTendonForce(s) * mus.computeMomentArm(s, self.coord) for mus in self.muscles]

    def net_moment(self, theta, e_af, e_ae):
        """Σ F_t r + the passive coordinate force [N·m]."""
        mm = self.muscle_moments(theta, e_af, e_ae)
        return sum(mm) + self.passive.getForceMagnitude(self.state)

    def moment_arms(self, thetas):
        out = []
        for t in thetas:
            self.coord.setValue(self.state, float(t))
            self.model.realizePosition(self.state)
            out.append([mus.computeMomentArm(self.state, self.coord) for mus in self.muscles])
        return np.asarray(out)

    def equilibrium(self, e_af, e_ae, step=0.05):
        """(θ*, status) on release from θ = 0, as :func:`benchmarks.reference_numpy.equilibrium_np`."""
        from scipy.optimize import brentq

        j = self.P["joint"]

        def f(t):
            return self.net_moment(t, e_af, e_ae)

        m0 = f(0.0)
        s = 1.0 if m0 >= 0 else -1.0
        lim = j["theta_max"] if s > 0 else j["theta_min"]
        n = int(math.ceil(abs(lim) / step))
        prev = 0.0
        for k in range(1, n + 1):
            t = lim if k == n else s * k * step
            if s * f(t) < 0:
                return brentq(f, min(prev, t), max(prev, t), xtol=1e-10), "converged"
            prev = t
        return lim, ("at_flexion_limit" if s > 0 else "at_extension_limit")

    def k_c(self, theta, e_af, e_ae, h=1e-3):
        """Muscle stiffness -dΣ F r/dθ [N·m/rad] by central differences (muscles re-equilibrated)."""
        return -(sum(self.muscle_moments(theta + h, e_af, e_ae)) - sum(self.muscle_moments(theta - h, e_af, e_ae))) / (
            2 * h)

    def map(self, levels):
        n = len(levels)
        th = np.zeros((n, n))
        kc = np.zeros((n, n))
        st = np.empty((n, n), dtype=object)
        for i, a in enumerate(levels):
            for k, b in enumerate(levels):
                th[i, k], st[i, k] = self.equilibrium(a, b)
                kc[i, k] = self.k_c(th[i, k], a, b)
        return th, kc, st


def run(quick: bool = True) -> dict:
    """OpenSim vs wristjax on the equilibrium + stiffness map (see module docstring)."""
    try:
        import opensim  # noqa: F401
    except Exception as exc:  # noqa: BLE001
        return {"skipped": f"OpenSim not importable ({exc!r}); install the optional peer with "
                           "`pip install -e .[peers]` (opensim 4.6 wheels on PyPI)"}
    import jax

    jax.config.update("jax_enable_x64", True)
    from wristjax.backend import prepare_cpu_backend  # noqa: PLC0415

    prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)
    import wristjax as wj
    from ._shared import map_fn
    from ._timing import time_jax
    from .reference_numpy import moment_arm_np, numpy_params

    params = wj.default_params()
    P = numpy_params(params)
    t0 = time.perf_counter()
    osw = OpenSimWrist(P)
    build_s = time.perf_counter() - t0
    n = 5 if quick else 11
    levels = np.linspace(0.0, 1.0, n)
    osw.n_evals = 0
    t0 = time.perf_counter()
    th_os, kc_os, st_os = osw.map(levels)
    os_s = time.perf_counter() - t0
    os_per_point = os_s / (n * n)
    evals_per_point = osw.n_evals / (n * n)

    # wristjax: per-point cost from the 101x101 map (full model, reflex on), same process
    f101 = map_fn(101)
    t101 = time_jax(f101, params, repeats=3)
    wj_per_point = t101["run_s"] / 101 ** 2
    # the reference scan path (the map before the table method), same process
    fscan = jax.jit(lambda q: wj.equilibrium_map(q, 101, method="scan"))
    tscan = time_jax(fscan, params, repeats=3)
    scan_per_point = tscan["run_s"] / 101 ** 2
    # side-by-side map without reflex (OpenSim has none), same grid as OpenSim
    p0 = params.replace(k_rfs=0.0, k_rfd=0.0)
    eq = map_fn(n)(p0)
    th_wj, kc_wj = np.asarray(eq.theta), np.asarray(eq.k_c)

    # geometry check: OpenSim's moment arms against r(θ) = -dL_MT/dθ of the polynomial
    tg = np.linspace(-1.22, 1.22, 49)
    r_os = osw.moment_arms(tg)
    r_wj = np.stack([[moment_arm_np(t, m["coef"]) for m in P["muscles"]] for t in tg])
    r0_err = float(np.max(np.abs(osw.moment_arms([0.0])[0] - r_wj[24])))

    RESULTS.mkdir(parents=True, exist_ok=True)
    fig_path = RESULTS / "opensim_maps.png"
    conv_wj = np.asarray(eq.status) == 0
    _figure(fig_path, levels, th_wj, th_os, np.where(conv_wj, kc_wj, np.nan), np.where(st_os == "converged", kc_os,
            np.nan), tg, r_wj, r_os, [m["name"] for m in P["muscles"]])
    conv = np.mean(st_os == "converged")
    return {
        "timings": {
            "opensim_map": {"run_s": os_s, "n": n * n, "per_item_s": os_per_point, "repeats": 1,
                            "note": f"{n}x{n} grid, {evals_per_point:.1f} equilibrateMuscles calls per point; "
                                    f"model build {build_s:.2f} s"},
            "wristjax_map_101": {"compile_s": t101["compile_s"], "run_s": t101["run_s"], "n": 101 ** 2,
                                 "per_item_s": wj_per_point, "repeats": 3,
                                 "note": "full model, reflex on, method='tables' (default)"},
            "wristjax_map_101_scan": {"compile_s": tscan["compile_s"], "run_s": tscan["run_s"], "n": 101 ** 2,
                                      "per_item_s": scan_per_point, "repeats": 3,
                                      "note": "full model, reflex on, method='scan' (reference path)"},
        },
        "ratios": {"maps_opensim_vs_wristjax_per_point": os_per_point / wj_per_point,
                   "maps_opensim_vs_wristjax_scan_per_point": os_per_point / scan_per_point},
        "checks": {
            "moment_arm_at_0_max_abs_diff_m": r0_err,
            "moment_arm_max_abs_diff_over_range_m": float(np.max(np.abs(r_os - r_wj))),
            "theta_max_abs_diff_vs_wristjax_noreflex_rad": float(np.max(np.abs(th_os - th_wj))),
            "k_c_max_abs_diff_vs_wristjax_noreflex_Nm_per_rad_both_converged": float(
                np.max(np.abs(kc_os - kc_wj)[conv_wj & (st_os == "converged")], initial=0.0)),
            "wristjax_noreflex_fraction_converged": float(np.mean(conv_wj)),
            "opensim_fraction_converged": float(conv),
        },
        "figures": [str(fig_path.relative_to(RESULTS.parent.parent))],
        "notes": ["OpenSim muscles: Millard2012EquilibriumMuscle, default curves except tendon strain at F0 = "
                  "eps0_se; MovingPathPoint insertions reproducing L_MT(θ); no reflex. wristjax map in the figure: "
                  "k_rfs = k_rfd = 0."],
    }


def _figure(path, levels, th_wj, th_os, kc_wj, kc_os, tg, r_wj, r_os, names):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wristjax.io import save_figure

    fig, ax = plt.subplots(2, 3, figsize=(14, 8))
    def mesh(a, z, **kw):
        return a.pcolormesh(levels, levels, np.ma.masked_invalid(z).T, shading="nearest", **kw)

    vt = np.degrees(max(np.abs(th_wj).max(), np.abs(th_os).max()))
    for a, z, title in ((ax[0, 0], th_wj, "wristjax θ* [deg] (no reflex)"), (ax[0, 1], th_os, "OpenSim θ* [deg]")):
        im = mesh(a, np.degrees(z), cmap="coolwarm", vmin=-vt, vmax=vt)
        a.set(xlabel="e_af", ylabel="e_ae", title=title)
        fig.colorbar(im, ax=a)
    kmax = np.nanmax([np.nanmax(kc_wj), np.nanmax(kc_os)])
    for a, z, title in ((ax[1, 0], kc_wj, "wristjax k_c [N·m/rad] (blank: at a limit)"),
                        (ax[1, 1], kc_os, "OpenSim k_c [N·m/rad] (blank: at a limit)")):
        im = mesh(a, z, cmap="viridis", vmin=0, vmax=kmax)
        a.set(xlabel="e_af", ylabel="e_ae", title=title)
        fig.colorbar(im, ax=a)
    d = np.degrees(th_os - th_wj)
    im = mesh(ax[0, 2], d, cmap="PuOr")
    ax[0, 2].set(xlabel="e_af", ylabel="e_ae", title="θ* OpenSim − wristjax [deg]")
    fig.colorbar(im, ax=ax[0, 2])
    for i, nm in enumerate(names):
        ax[1, 2].plot(np.degrees(tg), 1e3 * r_wj[:, i], "-", label=f"{nm} wristjax")
        ax[1, 2].plot(np.degrees(tg), 1e3 * r_os[:, i], "--", label=f"{nm} OpenSim path")
    ax[1, 2].set(xlabel="θ [deg]", ylabel="moment arm [mm]", title="moment arms")
    ax[1, 2].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
