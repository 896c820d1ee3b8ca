"""Equilibrium and stiffness maps, the zero-torque curve C0 and the reduced model (paper §III-B).

Public API (MODEL.md §6; all SI units; every function jit/vmap-able and
differentiable with respect to every parameter):

* ``solve_equilibrium(params, e_af, e_ae, *, u_h=None, M_e=0.0, variant="full",
  stiffness_method="implicit", fd_step=1e-4, n_scan=24, n_polish=2, tol=1e-8)
  -> Equilibrium``: for FES co-activations of any (broadcastable) shapes, the stable
  equilibrium angle reached on release from θ = 0, its residual, ``converged``,
  ``status`` (0 converged / 1 rests at the flexion limit / 2 rests at the extension
  limit / 3 failed), per-muscle steady states (``l_m, l_if, a, eps_if, u_rf, F,
  moment, r``: shape ``batch + (M,)``) and the stiffnesses ``k_mtf, k_mte, k_c,
  k_total, k_naive`` [N·m/rad].
* ``stiffness(params, theta, e_af, e_ae, *, u_h=None, variant="full", method="implicit",
  fd_step=1e-4) -> dict``: k = -dM/dθ with every internal state re-settled.
* ``equilibrium_map(params, n=101, *, ...) -> Equilibrium`` with ``(n, n)`` fields over
  ``e_af`` (axis 0) × ``e_ae`` (axis 1) ∈ [0, 1]², in one compiled call.
* ``zero_torque_curve(params, n=201, *, u_h=None, variant="full") -> ZeroTorqueCurve``
  with fields ``u_c0, e_af, e_ae, theta, k_c, k_total, residual, valid`` (each ``(n,)``),
  computed by root finding on the lines e_af + e_ae = σ (not by contouring).
* ``f0(curve, u) -> (e_af, e_ae)`` and ``k_c_at(curve, u) -> k_c`` [N·m/rad]:
  the paper's f0(u_c0) and k_c(f0(u_c0)) for u ∈ [0, 1] (any shape), by interpolation
  along the dense polyline; differentiable in u and in the parameters.
* ``simulate_reduced_at(params, curve, u_c0, inputs, *, duration, dt) -> Trajectory``
  (eqs. (13)-(14)) and ``compare_full_reduced(...)`` for full and reduced side by side.
* ``sharded_equilibrium_map(params, n, *, mesh=None, ...)``: the same map with the grid
  rows split over all devices (``jax.sharding``).
"""
