#!/usr/bin/env python
"""Write the notebooks in ``notebooks/`` (stripped of outputs) from the cell sources below.

Run ``python scripts/make_notebooks.py`` after editing; ``tests/test_notebooks.py``
checks that the committed notebooks equal what this script writes, and executes them.
Every notebook reads ``WRISTJAX_NOTEBOOK_QUICK=1`` (set by the default test run) to
shrink grids and simulations to smoke-test sizes; without it the notebook runs at
full size (a few minutes on a laptop CPU).
"""

from __future__ import annotations

import sys
from pathlib import Path

import nbformat

ROOT = Path(__file__).resolve().parents[1]
NB_DIR = ROOT / "notebooks"

SETUP = '''\
import os
from pathlib import Path
import jax
jax.config.update("jax_enable_x64", True)   # the library never flips this itself
import numpy as np
import matplotlib.pyplot as plt
import wristjax as wj
wj.prepare_cpu_backend()   # XLA CPU guards (wristjax.backend); before any computation

QUICK = os.environ.get("WRISTJAX_NOTEBOOK_QUICK", "0") == "1"  # smoke-test sizes (tests/test_notebooks.py)
params = wj.default_params()                                     # FCR, ECRL, ECRB (MODEL.md §8)
print("quick mode" if QUICK else "full size", "| muscles:", params.names)'''


def md(s):
    return nbformat.v4.new_markdown_cell(s)


def code(s):
    return nbformat.v4.new_code_cell(s)


NOTEBOOKS = {}

# -----------------------------------------------------------------------------------------
NOTEBOOKS["01_model_tour"] = [
    md("""# 01 · A tour of the wrist model

**Question.** What does each piece of the Bó et al. wrist model do — the Winters muscle curves,
one musculotendon unit held isometric or shortening against a load, and the whole wrist (FCR
against ECRL + ECRB on a passive joint) when an FES step arrives?

Everything below uses the public API of `wristjax` (SI units at every boundary; muscle curves in
Winters' normalised units: force / F0, length / l0, velocity in l0/s)."""),
    code(SETUP),
    md("## 1. The muscle curves (eqs. 3–9)"),
    code('''\
c = wj.curves
mp = params.muscles
i = 0  # FCR: every muscle shares the default curve shapes
l = np.linspace(0.3, 1.8, 300)
v = np.linspace(-10, 10, 300)
eps = np.linspace(-0.01, 0.05, 300)
fig, ax = plt.subplots(1, 3, figsize=(13, 3.2))
for a in (1.0, 0.5, 0.2):
    ax[0].plot(l, a * c.force_length(l, a, mp.l_sh[i], mp.l_oo[i], mp.l_shft[i]), label=f"active, a = {a}")
ax[0].plot(l, c.passive_force(l, mp.pe_sh[i], mp.pe_xm[i]), "k--", label="passive F_pe (eq. 8)")
ax[0].set(xlabel="CE length l_m / l0", ylabel="force / F0", ylim=(0, 1.3), title="force-length (eqs. 4-5, 8)")
ax[0].legend(fontsize=7)
for a in (1.0, 0.3):
    ax[1].plot(v, c.force_velocity(v, c.v_max(a, mp.v_vm[i], mp.v_rat[i]), mp.v_sh[i], mp.v_shl[i], mp.v_ml[i]),
               label=f"a = {a}")
ax[1].set(xlabel="CE velocity [l0/s] (< 0 shortening)", ylabel="f_v", title="force-velocity (eqs. 6-7)")
ax[1].legend(fontsize=7)
ax[2].plot(eps * 100, c.tendon_force(eps, mp.se_sh[i], mp.eps0_se[i]))
ax[2].set(xlabel="tendon strain [%]", ylabel="force / F0", title="tendon (eq. 9)")
fig.tight_layout()'''),
    md("## 2. One musculotendon unit (FCR): isometric moment–angle and isotonic shortening"),
    code('''\
fcr = jax.tree.map(lambda x: x[0], params.muscles)     # one muscle's parameters (scalars)
theta = np.linspace(-1.2, 1.2, 9 if QUICK else 61)
iso = jax.jit(jax.vmap(jax.vmap(lambda th, ea: wj.muscle.steady_state(th, ea, 0.0, fcr, "full"),
                                in_axes=(0, None)), in_axes=(None, 0)))
levels = np.array([0.0, 0.25, 0.5, 1.0])
ss = iso(theta, levels)                                   # dict of (levels, angles) arrays
F_t = np.linspace(0.0, 1.35, 200)                         # isotonic load / F0
v_iso = jax.vmap(lambda F: wj.muscle.ce_velocity(1.0, 1.0, F, fcr))(F_t)
fig, ax = plt.subplots(1, 3, figsize=(13, 3.2))
for k, ea in enumerate(levels):
    ax[0].plot(np.degrees(theta), ss["moment"][k], label=f"e_a = {ea}")
    ax[1].plot(np.degrees(theta), ss["l_m"][k])
ax[0].set(xlabel="wrist angle [deg] (+ flexion)", ylabel="FCR moment [N m]", title="isometric moment-angle")
ax[0].legend(fontsize=7)
ax[1].set(xlabel="wrist angle [deg]", ylabel="fibre length l_m / l0", title="fibres shorten as the wrist flexes")
ax[2].plot(F_t, v_iso)
ax[2].axvline(1.0, color="k", lw=0.5)
ax[2].set(xlabel="isotonic load / F0", ylabel="CE velocity [l0/s]", title="isotonic: Hill's hyperbola (a = 1, l_m = 1)")
fig.tight_layout()
print(f"FCR isometric moment at 0 deg, e_a = 1: {float(ss['moment'][-1][len(theta) // 2]):.2f} N m")'''),
    md("## 3. The whole wrist: response to an FES step on the flexor channel"),
    code('''\
T = 0.4 if QUICK else 1.5
t_on = 0.1 if QUICK else 0.3
ts = np.linspace(0.0, T, int(round(T / 0.01)) + 1)
step = np.where(ts >= t_on, 0.3, 0.05)
inputs = wj.make_inputs(params.n_muscles, e_af=wj.sampled(ts, step, hold=True), e_ae=0.05)
# quick mode (the default test run) simulates the simplified model: it compiles much faster
traj = wj.simulate(params, inputs, duration=T, save_every=10, variant="simplified" if QUICK else "full")
fig, ax = plt.subplots(1, 3, figsize=(13, 3.2))
ax[0].plot(traj.t, np.degrees(traj.theta))
ax[0].set(xlabel="t [s]", ylabel="theta [deg]", title="wrist angle (FES step on FCR at t_on)")
for m, n in enumerate(params.names):
    ax[1].plot(traj.t, traj.a[:, m], label=n)
    ax[2].plot(traj.t, traj.F[:, m], label=n)
ax[1].set(xlabel="t [s]", ylabel="activation a", title="activation")
ax[2].set(xlabel="t [s]", ylabel="force [N]", title="tendon force")
ax[1].legend(fontsize=7)
fig.tight_layout()
print(f"angle before the step {np.degrees(float(traj.theta[0])):.2f} deg, at the end {np.degrees(float(traj.theta[-1])):.2f} deg")'''),
    md("""## Answer

* **Curves:** the active force–length curve is a Gaussian whose optimum moves to longer fibres at low
  activation; the passive element (eq. 8, with the sign typo fixed) only pulls beyond l0; force–velocity
  is Hill's hyperbola when shortening and saturates at 1.4 F0 when lengthening; the tendon is stiff
  (≈ 3.3 % strain at F0).
* **One muscle:** FCR's isometric moment grows with excitation and falls as the wrist flexes, because
  its fibres shorten below the force–length optimum (l_m ≈ 0.7 at 0°, shorter in flexion); under an
  isotonic load the fibre shortens fast at small loads and stops at the isometric force F0 (the
  printed velocity at load 1 is 0).
* **Whole wrist:** an FES step on the flexor channel flexes the wrist within ≈ 0.1–0.2 s (activation
  rises with T_act = 10 ms, the tendon force builds up, the joint settles at a new equilibrium where
  the extensors' passive and activated forces, the passive joint and FCR balance). The numbers printed
  above give the angles before and after the step."""),
]

# -----------------------------------------------------------------------------------------
NOTEBOOKS["02_equilibrium_and_stiffness_maps"] = [
    md("""# 02 · Equilibrium and stiffness maps (paper Figs. 6–7)

**Question.** For every FES co-activation (e_af, e_ae) ∈ [0, 1]², where does the wrist come to rest
(θ*, Fig. 6), how stiff is it there (k_c, Fig. 7), and how does the muscles' stiffness k_c grow along
the zero-torque curve C0 (the co-activations that hold the wrist at θ = 0)? Why is k_c(f0(u_c0))
a *concave* function of the co-contraction level?"""),
    code(SETUP),
    code('''\
from wristjax import statics as weq
from wristjax import sensitivity as ws
# quick mode (the default test run) swaps in the simplified model to keep compilation short
VARIANT = "simplified" if QUICK else "full"
n = 6 if QUICK else 21
emap = weq.equilibrium_map(params, n=n, variant=VARIANT)   # one compiled call over the n x n grid
e = np.linspace(0.0, 1.0, n)
print(emap.status_counts())'''),
    code('''\
u = np.linspace(0.0, 1.0, 5 if QUICK else 21)
c0 = ws.zero_torque_stiffness(params, u, variant=VARIANT)   # points of C0 at arc lengths u and k_c there
k_simpl = weq.stiffness(params, 0.0, c0["e_af"], c0["e_ae"], variant="simplified")["k_c"]
eq0 = weq.solve_equilibrium(params, c0["e_af"], c0["e_ae"], variant=VARIANT)   # theta* = 0 on C0
k_naive = np.asarray(eq0.k_naive)                 # sum k_mt r^2: omits the -F dr/dtheta term
fig, ax = plt.subplots(1, 3, figsize=(14, 3.6))
im = ax[0].pcolormesh(e, e, np.degrees(np.asarray(emap.theta)).T, cmap="RdBu_r", shading="nearest")
ax[0].plot(c0["e_af"], c0["e_ae"], "k-", lw=2, label="zero-torque curve C0")
fig.colorbar(im, ax=ax[0], label="theta* [deg] (+ flexion)")
ax[0].set(xlabel="e_af (FCR)", ylabel="e_ae (ECRL + ECRB)", title="Fig. 6: equilibrium angle")
ax[0].legend(fontsize=7)
im = ax[1].pcolormesh(e, e, np.asarray(emap.k_c).T, shading="nearest")
ax[1].plot(c0["e_af"], c0["e_ae"], "r-", lw=2)
fig.colorbar(im, ax=ax[1], label="k_c [N m/rad]")
ax[1].set(xlabel="e_af", ylabel="e_ae", title="Fig. 7: muscle stiffness k_c (red: C0)")
ax[2].plot(u, c0["k_c"], "r-o", ms=3, label=f"{VARIANT} model" + (" (compliant tendon, reflex)" if VARIANT == "full" else ""))
ax[2].plot(u, k_simpl, "g--", label="simplified (rigid tendon, no reflex)")
ax[2].plot(u, k_naive, "k:", label=f"{VARIANT}: naive sum k_mt r^2 (no -F dr/dtheta)")
ax[2].set(xlabel="u_c0 (arc length along C0)", ylabel="k_c(f0(u_c0)) [N m/rad]", title="stiffness along C0")
ax[2].legend(fontsize=7)
fig.tight_layout()
slope = np.diff(c0["k_c"]) / np.diff(u)
print("k_c along C0 [N m/rad]:", np.round(c0["k_c"], 3))
print("slope first/last segment:", round(float(slope[0]), 3), round(float(slope[-1]), 3))
print("simplified k_c along C0:", np.round(np.asarray(k_simpl), 3))
print("naive k (no -F dr/dtheta):", np.round(k_naive, 3))
print("theta* at the C0 points [deg]:", np.round(np.degrees(np.asarray(eq0.theta)), 3))'''),
    md("""## Answer

* **Fig. 6:** more flexor drive flexes the wrist, more extensor drive extends it; equal drive extends it
  (the extensors are stronger at θ = 0 with these MoBL muscles), and where one side dominates the
  wrist rests against a range limit (status ≠ 0 in the counts above).  The zero-torque curve C0 starts
  near the origin (e_af ≈ 0.025, e_ae ≈ 0.007: the passive muscles alone hold the wrist slightly
  extended) and leaves the unit square through the right edge (e_af = 1, e_ae ≈ 0.75).
* **Fig. 7:** k_c grows with co-activation; along C0 (full model) it rises from ≈ 0.3 N·m/rad near rest
  to ≈ 2.2 N·m/rad at e_af = 1 (full size: 0.30, 0.54, 0.78, 1.01, 1.23, 1.45, 1.65, 1.84, 2.01, 2.17 at
  u_c0 = 0.1 … 1).  The first point, 0.51 at u_c0 = 0 (the passive rest state), holds ≈ 0.4 N·m/rad of
  static reflex stiffness from a spindle that is taut at rest: with k_rfs = 0 it is 0.11 N·m/rad, while
  further along C0 the reflex changes k_c by < 0.01 N·m/rad.
* **Why concave:** the slope of k_c(f0(u_c0)) falls steadily along the curve (printed first/last
  slopes).  It is *not* the tendon: the rigid-tendon simplified model is far more concave (its k_c
  peaks at ≈ 1.3 N·m/rad near u_c0 ≈ 0.8 and then falls).  Two muscle terms saturate the gain:
  (i) the force–length curve — the optimum shifts to shorter fibres as activation rises (eq. 5,
  l_max = l_oo + l_shft (1 − a)), so fibres that sit near or beyond the optimum (ECRB ≈ 1.04 l0 at
  θ = 0) move onto the flat/descending part and add less stiffness per unit force; (ii) the
  geometric term −F dr/dθ of k = −d(F r)/dθ grows linearly with force and is negative for these moment
  arms (compare the naive Σ k_mt r² curve, which omits it).  The compliant tendon lets the fibres
  shorten under load back towards the ascending limb, which is why the full model is less concave."""),
]

# -----------------------------------------------------------------------------------------
NOTEBOOKS["03_tremor_suppression"] = [
    md("""# 03 · Tremor suppression by co-contraction (paper Fig. 5)

**Question.** Under a sinusoidal tremor moment, how much does FES co-contraction on the zero-torque
curve attenuate the oscillation — in the full model, in the simplified (rigid-tendon, no-reflex)
model and in the reduced model of eqs. (13)–(14) — and where does the reduced model hold?"""),
    code(SETUP),
    code('''\
dur, t_tr = (0.6, 0.3) if QUICK else (2.5, 1.0)
# quick mode (the default test run) leaves out the full model's simulations: they compile slowly
VARIANTS = ("no_muscle", "simplified", "reduced") if QUICK else ("no_muscle", "full", "simplified", "reduced")
res = wj.fig5_comparison(params, u_c0=0.5, amplitude=0.2, frequency=5.0, duration=dur, t_transient=t_tr,
                         variants=VARIANTS)
for line in res.summary_lines():
    print(line)'''),
    code('''\
U = np.linspace(0.0, 1.0, 3 if QUICK else 11)
fr = np.array([5.0]) if QUICK else np.array([3.0, 5.0, 8.0, 12.0])
amap = wj.attenuation_map(params, u_c0=U, frequencies=fr, amplitude=0.2, variants=VARIANTS[1:],
                          duration=dur, t_transient=t_tr)
fig, ax = plt.subplots(1, 2, figsize=(12, 3.6))
for v, tr in res.trajectories.items():
    ax[0].plot(tr.t, np.degrees(tr.theta), label=f"{v} (ratio {res.attenuation[v]:.2f})")
ax[0].set(xlabel="t [s]", ylabel="theta [deg]", title="Fig. 5: tremor at u_c0 = 0.5, 5 Hz")
ax[0].legend(fontsize=7)
j5 = int(np.argmin(np.abs(fr - 5.0)))
for v in amap.attenuation:
    ax[1].plot(U, amap.attenuation[v][:, j5], "o-", ms=3, label=v)
ax[1].set(xlabel="co-contraction level u_c0 (along C0)", ylabel="attenuation ratio (1 = none)",
          title="attenuation at 5 Hz")
ax[1].legend(fontsize=7)
fig.tight_layout()
for v in amap.attenuation:
    print(f"attenuation ratio at 5 Hz, {v:>10s}:", np.round(amap.attenuation[v][:, j5], 3))'''),
    md("""## Joint impedance by exact linearisation (issue 13)

The same question in the small-signal regime, without simulating: `wj.impedance_map` linearises each
variant about its equilibrium (state matrices by `jax.jacfwd`, the reflex delay exact as e^{-sτ}) and
returns stiffness, damping, the muscles' part of Z(f) = M_e/θ and the small-signal attenuation on any
u_c0 × f grid in one compiled call.  Its f → 0 limit is the static k_c."""),
    code('''\
IMP_VARIANTS = ("simplified", "reduced") if QUICK else ("full", "simplified", "reduced")
Ui = np.linspace(0.0, 1.0, 3 if QUICK else 41)
fi = np.linspace(0.5, 15.0, 4 if QUICK else 30)
imap = wj.impedance_map(params, u_c0=Ui, frequencies=fi, variants=IMP_VARIANTS, roots=False)
fig, ax = plt.subplots(1, 2, figsize=(12, 3.6))
for v, col in zip(IMP_VARIANTS, "rgb"):
    if v == "reduced":
        continue
    b = wj.damping_along_c0(imap, variant=v)
    ax[0].plot(Ui, b["b_c"], col, label=f"{v}: b_c in 4-12 Hz")
    j = int(np.argmin(np.abs(fi - 8.0)))
    ax[1].plot(Ui, imap.variants[v]["attenuation"][:, j], col, label=f"{v}, {fi[j]:.1f} Hz (small signal)")
ax[0].set(xlabel="u_c0", ylabel="muscles' damping [N·m·s/rad]", title="co-contraction contribution to damping")
ax[1].axhline(1.0, color="0.5", lw=0.8)
ax[1].set(xlabel="u_c0", ylabel="attenuation ratio", title="small-signal attenuation")
for a in ax:
    a.legend(fontsize=7)
fig.tight_layout()'''),
    md("""## Answer

(Numbers from the full-size run with the default parameters; the tremor study behind them is in the
README section "Tremor suppression".)

* **Full model:** co-contraction on C0 attenuates a 5 Hz tremor, more as u_c0 grows (ratio ≈ 0.5 at the
  paper's Fig. 5 point e_af = 0.2; the map above falls with u_c0), but not everywhere: at u_c0 = 0 and
  above a crossover frequency that rises with co-contraction (≈ 7 Hz at u_c0 = 0.1, 10 Hz at 0.5) the
  full model *amplifies* the tremor (ratio > 1).
* **Simplified model:** it attenuates *more* than the full model (ratio ≈ 0.26 at the Fig. 5 point):
  with a rigid tendon the force–velocity damping of the fibres acts on the joint directly; through a
  compliant tendon it acts through a series spring and adds stiffness rather than damping.  This is
  the opposite of the paper's statement; the mechanism study (README) traces it to tendon compliance.
* **Reduced model (eqs. 13–14):** a pure spring with k_c(f0(u_c0)) ∈ [0.25, 2.2] N·m/rad, below the
  inertial term J ω² ≈ 2.9 N·m/rad at 5 Hz, so it has no damping from the muscles and amplifies the
  tremor at most points (ratio > 1 in the map): the low-frequency stiffness alone does not explain
  tremor attenuation at 3–12 Hz; muscle damping and tendon dynamics do.  It holds only near the full
  model's own resonance.
* **Impedance (small signal, `wj.impedance_map`):** the muscles' damping in the 4–12 Hz band grows
  with co-contraction from ≈ 0.01 to 0.41 N·m·s/rad in the full model and to 1.42 N·m·s/rad in the
  simplified one; the compliant tendon turns much of the fibres' force–velocity damping into a series
  spring, which is why the full model damps less and resonates (attenuation > 1) above a crossover
  frequency.  The f → 0 limit of the muscles' impedance equals the static k_c (≤ 1e-6 relative)."""),
]

# -----------------------------------------------------------------------------------------
NOTEBOOKS["04_fit_tremor_recording"] = [
    md("""# 04 · Fitting a tremor recording

**Question.** Given a shipped angular-rate recording (`tests/data/sinusoid_simplified.csv`: tremor plus a
co-contraction step, synthetic, with sensor noise, bias and drift, generated from known parameters),
can we recover the joint's inertia and damping with `wristjax.fit`, how uncertain are the estimates,
and what can this recording *not* identify?"""),
    code(SETUP),
    code('''\
import json
data = Path(wj.__file__).resolve().parents[1] / "tests" / "data"
rec = wj.load_recording(data / "sinusoid_simplified.csv")
truth = json.loads((data / "truth.json").read_text())
true_params = wj.load_params(data / truth["params"])
print(rec.t.shape, "samples at", 1 / (rec.t[1] - rec.t[0]), "Hz;",
      "true J =", float(true_params.joint.J), "true b_p =", float(true_params.joint.b_p))'''),
    code('''\
free = ["J", "b_p", "k_p", "tremor_amplitude", "bias"]
res = wj.fit(rec, params, free=free, variant="simplified", method="lm", n_steps=4 if QUICK else 30)
print(res.status, "-", res.message)
print(res.table())
print("unidentifiable combinations:", res.unidentifiable or "none")'''),
    code('''\
fig, ax = plt.subplots(1, 2, figsize=(12, 3.4))
ax[0].plot(rec.t, rec.angular_rate, ".", ms=2, color="0.6", label="recording")
ax[0].plot(rec.t, res.model_rate[0], "r-", lw=1, label="fitted model")
ax[0].set(xlabel="t [s]", ylabel="angular rate [rad/s]", title="fit")
ax[0].legend(fontsize=7)
im = ax[1].imshow(res.corr, vmin=-1, vmax=1, cmap="RdBu_r")
ax[1].set_xticks(range(len(res.names)), res.names, rotation=45, ha="right")
ax[1].set_yticks(range(len(res.names)), res.names)
ax[1].set_title("correlation of the estimates")
fig.colorbar(im, ax=ax[1])
fig.tight_layout()
for n, est, se in zip(res.names, res.estimates, res.stderr):
    print(f"{n:>18s}: {est:.5g} ± {se:.2g}")'''),
    md("""## Answer

(Full-size run: 30 Levenberg–Marquardt steps, converged, ≈ 2 min on the 2-core CPU.)

* The fit reproduces the recording, and it recovers the **tremor amplitude** (0.097 ± 0.008 N·m, true
  0.1) and the passive stiffness **k_p** (0.28 ± 0.05 N·m/rad, true 0.3), but **not J and b_p
  separately**: J comes out at 0.0043 ± 0.0004 kg·m² (true 0.0035) and b_p collapses towards 0 (true
  0.03 N·m·s/rad; its standard error, ≈ 0.009, is as large as the true value).
* The reason is in the correlation matrix: J, b_p and the tremor amplitude are correlated at
  0.89–0.95.  A recording at one tremor frequency (5.3 Hz) measures the joint's response to the drive
  at that frequency — the ratio of the drive to |k − J ω² + i b ω| — so a larger inertia with less
  damping and a slightly different drive amplitude fits as well as the truth.  The Gauss–Newton
  standard errors (and the singular values) say so; no combination fell below `rcond`, so the fit
  issued no identifiability warning, but the errors are the honest measure.
* What would identify them: a second tremor frequency (or a broadband drive), or recordings at several
  co-contraction levels — notebook 05's Fisher-information comparison ranks such protocols."""),
]

# -----------------------------------------------------------------------------------------
NOTEBOOKS["05_sensitivity"] = [
    md("""# 05 · Sensitivity: which parameters drive joint impedance modulation?

**Question.** Which subject-specific parameters mostly affect the muscles' stiffness k_c along the
zero-torque curve (locally, by exact autodiff, and globally, by Sobol indices over the dossier's
ranges), and which recording protocol identifies those impedance-relevant parameters best?"""),
    code(SETUP),
    code('''\
from wristjax import sensitivity as ws
# quick mode (the default test run) swaps in the simplified model to keep compilation short
VARIANT = "simplified" if QUICK else "full"
if QUICK:
    spec = ws.parameter_spec(params, ["F0", "l_ts", "eps0_se", "k_p"], per_muscle=True)
    u = np.array([0.25, 0.75])
else:
    spec = ws.parameter_spec(params)               # every parameter of every muscle, geometry included
    u = np.linspace(0.0, 1.0, 11)
loc = ws.zero_torque_sensitivity(params, u, spec=spec, variant=VARIANT)   # one compiled call (jacrev)
rows = ws.ranked_table(loc, "k_c", top=10)
print(ws.ranked_table_markdown(rows))
fig = ws.plot_sensitivity_heatmap(loc, "k_c", top=10)'''),
    code('''\
names = ("F0", "l_ts", "eps0_se", "se_sh") if QUICK else ws.STATIC_GLOBAL_NAMES
sob = ws.global_sensitivity(params, names=names, n_base=8 if QUICK else 256, n_boot=50 if QUICK else 300,
                            u_c0=(0.5,) if QUICK else (0.25, 0.5, 0.75), variant=VARIANT)
for r in sob.ranking("k_c mean")[:5]:
    print(f"{r['parameter']:>8s}: S1 = {r['S1']:.3f} {np.round(r['S1_ci'], 3)}, ST = {r['ST']:.3f} {np.round(r['ST_ci'], 3)}")
fig = ws.plot_sobol(sob, "k_c mean")'''),
    code('''\
protocols = ws.tremor_protocols(params, variant=VARIANT)
fim = ws.fisher_information(params, protocols, window=0.1 if QUICK else 0.3, variant=VARIANT,
                            fields=ws.IMPEDANCE_FIELDS if QUICK else ws.FIM_FIELDS)
ranking = ws.compare_protocols(fim)
for r in ranking:
    print(f"{r['protocol']:>32s}: log det cov = {r['log_det']:8.2f}, mean log10 std = {r['mean_log10_std']:.2f}, "
          f"identifiable directions = {r['n_identifiable']}")
fig = ws.plot_fisher(fim)'''),
    md("""## Answer

(Full-size numbers, default parameters; `wristjax run` writes the same study to `results/sensitivity/`.)

* **Local (exact autodiff along C0, every parameter of every muscle, RMS of S over u_c0 = 0 … 1):**
  the top five are `lmt_coef[ECRB,0]` (11.4), `l_ts[ECRB]` (9.1), `lmt_coef[FCR,0]` (2.7), `l0[ECRB]`
  (2.3) and `l_ts[FCR]` (2.3); with one handle per field: `l_ts` (9.7), `l0` (2.0), `l_oo` (2.0),
  `l_sh` (1.6), `F0` (1.0).  They are one physical quantity: where each fibre sits on its force–length
  curve, l_m ≈ (L_MT − l_ts)/l0 — a 1 % change of ECRB's tendon slack length (2.2 mm) moves its fibre
  by ≈ 4 % of l0.  The largest values are at the rest end of C0 (u_c0 = 0, a taut spindle and a
  tendon at its threshold), where S changes sign (heat map).
* **Global (Sobol, N = 256, 3584 full-model evaluations, 31 of 256 base rows dropped where C0 left the
  square):** over the dossier ranges the mean k_c along C0 is driven by `l_sh` (ST = 0.59, 95 % CI
  0.47–0.73), `F0` (0.19, 0.16–0.24), `l_ts` (0.12, 0.08–0.17), `l_shft` (0.08) and `eps0_se` (0.07).
  Globally the force–length width wins because its range is wide (0.35–0.67) while the tendon slack
  lengths vary by only ±2 %; locally per unit change `l_ts` wins.  First-order indices have wide CIs
  at this N (negative values are sampling error); the total-order ranking is stable.
* **Identifiability (Fisher information of the angular-rate recording, 17 log-parameters, three
  0.3 s windows per protocol, σ = 0.02 rad/s at 200 Hz):** the **co-contraction staircase** (steps
  0 → f0(0.25) → f0(0.5) → f0(0.75)) identifies the impedance-relevant parameters best (log det of
  their covariance −67.0; 12 directions with rel. std < 10 %; J 1.1 %, l_ts 0.2 %, se_sh 2.7 %,
  eps0_se 5.0 %, l_sh 5.0 %, F0 5.6 %, b_p 11 %, k_p 17 %), then **tremor + one co-contraction step**
  (−54.7; 9), **tremor only** (−48.1; 8: F0 53 %, eps0_se 35 %, l_sh 35 % stay near the prior) and
  **several constant co-contraction levels** (−46.7; 7).  The transitions between co-contraction
  levels carry the information about the muscles; a steady tremor at a fixed level mostly informs
  J and the tendon slack length."""),
]

# -----------------------------------------------------------------------------------------
NOTEBOOKS["06_real_recording"] = [
    md("""# 06 · A real tremor trace: from a watch gyroscope to an FES prescription

**Question.** A researcher brings a raw wrist-watch gyroscope trace of a Parkinson's patient (the
shipped `data/paradigma_ppp_watch/gyroscope_0_365s.csv`, 365 s at 100 Hz, deg/s, no FES, no wrist
angle; Apache-2.0).  Where is the tremor, at what frequency, and what flexor–extensor co-contraction
on the zero-torque curve does the model predict would halve its tremor-band angular-rate rms?

The steps are those of `wristjax prescribe TRACE --out DIR` (the main job's `real_trace` stage), done
here with the library's functions."""),
    code(SETUP),
    code('''\
ROOT = Path.cwd().parent if (Path.cwd().parent / "data").exists() else Path.cwd()
TRACE = ROOT / "data" / "paradigma_ppp_watch" / "gyroscope_0_365s.csv"
imu = wj.load_imu(TRACE)   # columns and units read from the header; no options needed
print(f"{imu.n} samples at {imu.fs:g} Hz; flexion rate from {imu.axis.method} ({imu.axis.label}), "
      f"keeping {imu.axis.tremor_power_fraction:.1%} of the 3-8 Hz power")'''),
    md("## 1. Tremor episodes (band-power ratio detector, `wristjax.detect_episodes`)"),
    code('''\
episodes = wj.detect_episodes(imu.t, imu.rate)
for e in episodes.episodes:
    print(f"{e.t_start_s:6.1f}-{e.t_end_s:6.1f} s  peak {e.peak_frequency_hz:.2f} Hz  rms {e.rms_rad_s:.4f} rad/s")
from wristjax.plotting import plot_episodes
fig = plot_episodes(episodes, imu.t, imu.rate, title=TRACE.name)'''),
    md("""## 2. The tremor drive: a Whittle fit on the dominant tremor state

With no FES condition the recording cannot identify the muscles (J, the F0 scales, k_p, b_p and the
drive's rms scale together; the data give only |H_ω|² S_drive at the rest posture), so J, the muscles
and k_p stay the defaults and the drive's f0, half-width, rms, the gyroscope noise and the passive joint
damping b_p are fitted (with J held, b_p sets the width of the rest posture's own resonance, which the
drive cannot imitate) (`wristjax.fit_whittle`, debiased Whittle likelihood over 3–12 Hz; sandwich standard errors with
the exact covariance of the periodogram bins).  The patient's peak moves between episodes (3–6.5 Hz),
and one stationary drive has one peak: the fit uses the episodes whose peak lies within 0.75 Hz of the
median frame peak (`dominant_episodes`), as `wristjax prescribe` does."""),
    code('''\
from wristjax.inference.whittle_fit import dominant_episodes
VARIANT = "simplified" if QUICK else "full"   # the CLI's default is "full"
kept, used = dominant_episodes(episodes)
for row in used["used"] + used["excluded"]:
    print(f"episode {row['index']}: {row['reason']}")
segments = wj.episode_segments(kept)
whittle = wj.fit_whittle(imu, params, segments=segments, band=(3.0, 12.0), variant=VARIANT, progress=False)
print(whittle.summary().splitlines()[0])
print(whittle.table())
check = wj.spectrum_check(whittle, imu.t, imu.rate)
print(f"peak {check['peak_model_hz']:.2f} Hz model vs {check['peak_measured_hz']:.2f} Hz measured; "
      f"3-8 Hz power model/measured {check['band_power_ratio']:.3f}")
from wristjax.plotting import plot_whittle_spectrum
fig = plot_whittle_spectrum(check, title=f"{len(segments)} episodes of the dominant state")'''),
    md("""## 3. The prescription

`wristjax.prescribe` finds the smallest co-contraction u_c0 on the zero-torque curve whose linearised
response reduces the tremor-band rate rms by the target (50 %), inverts the recruitment model for the
pulse amplitudes, and turns a covariance into an interval: here the Whittle covariance of the drive
together with an *assumed* 20 % uncertainty on the F0 scale and k_p (population spread, not measured:
this trace cannot tell), as `wristjax prescribe --prior-se 0.2` does."""),
    code('''\
value = {"F0": 1.0, "k_p": float(params.joint.k_p), "b_p": float(params.joint.b_p)}
prior = [n for n in value if n not in whittle.names]   # b_p is fitted: its error comes from the fit
est = np.array([value[n] for n in prior])
names = prior + whittle.names
k = len(prior)
cov = np.zeros((len(names), len(names)))
cov[:k, :k] = np.diag((0.2 * est) ** 2)
cov[k:, k:] = whittle.cov
covariance = dict(names=names, estimates=np.concatenate([est, whittle.estimates]), cov=cov)
pres = wj.prescribe(whittle.params, whittle.drive, covariance=covariance, variant=VARIANT,
                    n_u=21 if QUICK else 41, n_samples=8 if QUICK else 64)
lo, hi = pres.predicted_reduction_interval
print(f"u_c0 = {pres.u_c0:.3f} (e_af {pres.e_af:.3f}, e_ae {pres.e_ae:.3f}); pulse amplitudes "
      f"{1e3 * pres.pulse_amplitude[0]:.1f} / {1e3 * pres.pulse_amplitude[1]:.1f} mA at "
      f"{1e6 * pres.pulse_width:.0f} µs, {pres.pulse_frequency:g} Hz")
print(f"predicted reduction {pres.predicted_reduction:.1%} (interval {lo:.1%}-{hi:.1%})")
for w in pres.warnings:
    print("warning:", w)
# the linear prediction against the nonlinear model under one realisation of the fitted drive
from wristjax.prescription import simulated_reduction
sim = simulated_reduction(whittle.params, whittle.drive, pres.e_af, pres.e_ae, band=pres.band,
                          duration=8.0 if QUICK else 30.0, variant=VARIANT)
print(f"simulated ({sim['duration_s']:g} s, nonlinear model): reduction {sim['reduction']:.1%}")
c = pres.curve
plt.figure(figsize=(6, 3.5))
plt.plot(c["u_c0"], c["reduction"], label="predicted reduction")
plt.axhline(pres.target_reduction, ls="--", color="k", lw=0.8, label="target")
plt.plot([pres.u_c0], [pres.predicted_reduction], "ro", label="prescribed")
plt.xlabel("u_c0 on C0"); plt.ylabel("reduction of tremor-band rate rms"); plt.legend(fontsize=8);'''),
    md("""## Answer in words

On the shipped trace the detector finds ten tremor episodes (peaks 3.1–6.4 Hz); four of them (128–134 s,
196–236 s in two pieces, 311–365 s; peaks 4.8–5.1 Hz) form the dominant tremor state around the median
frame peak 5.2 Hz, and the drive is fitted to those (the others peak 0.8–2.1 Hz away).  With the
default muscles and the full model the Whittle fit (`wristjax prescribe`) gives a broad drive: f0
5.38 ± 0.24 Hz, half-width 1.36 ± 0.13 Hz, rms 3.0 ± 0.4 mN·m, gyroscope noise 0.022 rad/s, and a
passive joint damping b_p = 0.051 ± 0.014 N·m·s/rad, 2.5 times the default 0.02: the measured spectrum
has a dip near 3.5 Hz where the default wrist has its own rest resonance, and only more joint damping
flattens it (held at the default, the fitted spectrum had two humps and peaked 0.5 Hz too high).  The
predicted spectrum peaks at 4.94 Hz as measured and has the measured 3–8 Hz power (ratio 1.04).  The
model predicts that a co-contraction u_c0 ≈ 0.12 on the zero-torque curve (flexor and extensor
excitations ≈ 0.14 and 0.09, about 17 and 16 mA at 250 µs and 40 Hz) halves the tremor-band
angular-rate rms, interval roughly 38–59 % (32 draws); the nonlinear model, simulated for 30 s under one
realisation of the fitted drive with and without that co-activation, gives 47.9 %.  Both the fit and
the prescription warn that the linear response of the *unstimulated* wrist is unstable (root +43.5 /s
at 14 Hz): in this model the relaxed wrist sits on a small 16 Hz reflex limit cycle
(`benchmarks/results/rest_limit_cycle.md`), so the 50 % is relative to a linear response the simulated
model does not have, and the 30 s simulation is the check that counts; it agrees here because this
patient's tremor is about 7 times the limit cycle.  That interval comes from the fitted errors and
the *assumed* 20 % prior on F0 and k_p; the small-signal response, the default muscles and the
single-resonance drive are the other assumptions.  A recording with at least one FES condition, fitted
with `wristjax.fit_whittle`, is what would identify the muscles and narrow it."""),
]


def build(name, cells) -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook()
    nb.cells = cells
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata["language_info"] = {"name": "python"}
    for i, c in enumerate(nb.cells):  # deterministic ids: the committed files stay byte-identical
        c["id"] = f"{name[:2]}-{i:02d}"
    return nb


def render(name) -> str:
    return nbformat.writes(build(name, NOTEBOOKS[name]))


def main(argv=None) -> int:
    check = "--check" in (argv or sys.argv[1:])
    NB_DIR.mkdir(exist_ok=True)
    stale = []
    for name in NOTEBOOKS:
        path = NB_DIR / f"{name}.ipynb"
        text = render(name)
        if check:
            if not path.exists() or path.read_text() != text:
                stale.append(path.name)
        else:
            path.write_text(text)
            print(f"wrote {path.relative_to(ROOT)}")
    if stale:
        print("out of date (run python scripts/make_notebooks.py):", ", ".join(stale))
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
