"""Forward simulation: one jitted ``lax.scan`` of classical RK4 with a reflex ring buffer.

Numerics (see ``benchmarks/integrator_study.py`` and README "Integrator"):

* Continuous states (θ, ω, e_n, a, l_m, l_if, a_if) advance with fixed-step RK4.
* The stretch reflex is a delay equation: each step's *average* reflex output
  (the RK4-weighted mean of its stage values) enters a ring buffer and is read
  τ_d later, held over that step (MODEL.md §4/§8).  With τ_d / dt = n + φ
  (n = floor, 0 <= φ < 1) the delayed signal averaged over step k is
  (1 - φ) buf[k - n] + φ buf[k - n - 1]: exact for the piecewise-constant
  step-average representation, identical to the whole-step read when dt divides
  τ_d (φ = 0), and differentiable in τ_d.  Any dt <= min τ_d works (:func:`delay_steps`).
* FES temporal recruitment e_at is integrated exactly over the pulses
  (:func:`wristjax.fes.temporal_step`); the activation dynamics see its exact step
  average, so results do not depend on how pulses fall on the time grid.
* Smooth inputs (u_h, direct FES excitation, M_e) are evaluated at RK4 stage times.

Everything is a pure function of (params, inputs): it vmaps over both.
"""

from __future__ import annotations

import dataclasses

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .inputs import Inputs
from .model import (
    MUSCLE_STATES,
    SIMULATE_VARIANTS,
    State,
    channel_to_muscles,
    check_variant,
    flexor_extensor_moments,
    muscle_steady_states,
    state_rates,
)
from .params import Params, validate_params
from .physics.fes import spatial_recruitment, temporal_step
from .physics.muscle import spindle_strain
from .reduced import simulate_reduced
from .statics.release import release_equilibrium
from .trajectory import DEFAULT_DT, Trajectory

__all__ = ["Trajectory", "simulate", "initial_state", "DEFAULT_DT", "delay_steps"]

_CONT = ("theta", "omega") + MUSCLE_STATES  # the continuous state: the joint's, then per muscle


#: |τ_d/dt - round(τ_d/dt)| below this (relative) counts as a whole number of steps (φ = 0 exactly)
_WHOLE_STEP_TOL = 1e-9


def delay_steps(params: Params, dt: float) -> np.ndarray:
    """Reflex delay of each muscle in steps, rounded UP to a whole number: ceil(τ_d / dt), (M,) int.

    Its maximum is the ring-buffer size ``n_buffer`` of :func:`simulate` (a delay that is a whole
    number of steps to within a relative 1e-9 counts as whole).  ValueError naming ``dt`` if
    dt > min τ_d: the delayed reflex would then be read within the step that produces it.
    """
    tau = np.asarray(params.muscles.tau_d, dtype=float)
    r = tau / dt
    whole = np.abs(r - np.rint(r)) <= _WHOLE_STEP_TOL * np.maximum(r, 1.0)
    n = np.where(whole, np.rint(r), np.ceil(r))
    if np.any(np.where(whole, np.rint(r), np.floor(r)) < 1):  # dt > tau_d: the read would need step k itself
        raise ValueError(
            f"dt = {dt} s is longer than the shortest reflex delay min tau_d = {tau.min()} s; "
            f"dt must be <= every tau_d = {tau.tolist()} s")
    return n.astype(np.int32)


def _delay_read(tau_d, dt, n_buffer):
    """(n, φ) of the fractional delay read, in traced code: τ_d / dt = n + φ, n = floor (a delay
    within 1e-9 of whole steps reads with φ = 0 exactly).  φ carries the derivative 1/dt w.r.t. τ_d.
    Delays beyond (n_buffer + 1) dt are clipped to it (the traced case; concrete params are checked)."""
    r = jnp.minimum(tau_d / dt, n_buffer + 1.0)
    r_round = jnp.rint(r)
    whole = jnp.abs(r - r_round) <= _WHOLE_STEP_TOL * jnp.maximum(r, 1.0)
    n = lax.stop_gradient(jnp.where(whole, r_round, jnp.floor(r)))
    phi = (r - lax.stop_gradient(r)) + lax.stop_gradient(jnp.where(whole, 0.0, r - n))
    return jnp.maximum(n, 1.0).astype(jnp.int32), phi


#: the default layout pads one trajectory's per-muscle arrays to a multiple of this many muscles: the
#: float64 SIMD width of the CPU (AVX2: 4).  XLA's CPU loops over a (3,) array run 3 scalar lanes, over
#: a (4,) one a single vector operation: one trajectory runs 1.3-1.5x faster with M = 3 padded to 4
#: (README, "Speed of a trajectory").  The padding muscles copy muscle 0 with F0 = 0, so they add
#: exactly nothing to the joint, and the outputs drop them.
_MUSCLE_LANES = 4
_META = ("names", "channels", "roles")
#: the per-muscle (T, M) fields of a Trajectory
_PER_MUSCLE = ("e_n", "e_at", "e_a", "e_m", "a", "l_m", "l_if", "a_if", "eps_t", "eps_if", "u_rf", "F", "moment")


def _pad_index(M, Mp):
    """Indices that take M muscles to Mp: 0..M-1, then muscle 0 for each padding muscle."""
    return np.r_[np.arange(M), np.zeros(Mp - M, np.int64)]


def _pad_muscles(params):
    """``params`` with its muscles padded to a multiple of :data:`_MUSCLE_LANES` (copies of muscle 0
    with F0 = 0, so that their force and moment are exactly 0)."""
    M = params.n_muscles
    Mp = -(-M // _MUSCLE_LANES) * _MUSCLE_LANES
    if Mp == M:
        return params
    mp = params.muscles
    idx = _pad_index(M, Mp)
    ch = {f.name: jnp.take(jnp.asarray(getattr(mp, f.name)), idx, axis=0)
          for f in dataclasses.fields(mp) if f.name not in _META}
    ch["F0"] = jnp.where(jnp.arange(Mp) < M, ch["F0"], 0.0)
    ch.update({k: tuple(getattr(mp, k)) + (getattr(mp, k)[0],) * (Mp - M) for k in _META})
    ch["names"] = ch["names"][:M] + tuple(f"(padding {i})" for i in range(Mp - M))
    return dataclasses.replace(params, muscles=dataclasses.replace(mp, **ch))


def _muscle_inputs(params, inputs: Inputs, t):
    u_h = inputs.u_h(t)
    if u_h.shape[-1] != params.n_muscles:  # padded muscles (_pad_muscles) take muscle 0's drive
        u_h = jnp.take(u_h, _pad_index(u_h.shape[-1], params.n_muscles), axis=-1)
    e_dir = channel_to_muscles(params, inputs.e_a(t))
    return u_h, e_dir, inputs.M_e(t)[0]


def _fes_spatial(params, inputs, t):
    """Per-muscle e_as and pulse-train parameters (held over the step) at time t."""
    pt = inputs.pulses
    amp = channel_to_muscles(params, pt.amplitude(t))
    pw = channel_to_muscles(params, pt.pulse_width(t))
    fr = channel_to_muscles(params, pt.frequency(t))
    on = channel_to_muscles(params, pt.on(t)) >= 0.5
    mp = params.muscles
    e_as = spatial_recruitment(amp, pw, mp.i_rh, mp.p_ch, mp.x_mid, mp.x_slope)
    return e_as, (amp > 0.0) & on, pw, fr


def initial_state(params: Params, inputs: Inputs, *, variant: str = "full", theta0=None):
    """Initial state: muscles at steady state at θ0 with the inputs at t = 0, ω = 0.

    ``theta0=None`` starts at the release equilibrium of the t = 0 inputs (no
    transient from a wrong posture).  FES pulse trains start at t = 0 with e_at = 0.

    Returns (State, u_rf_static (M,), theta0, equilibrium status).
    """
    u_h, e_dir, M_e = _muscle_inputs(params, inputs, 0.0)
    M = params.n_muscles
    dtype = jnp.result_type(params.joint.J)
    if theta0 is None:
        th, _, status = release_equilibrium(params, e_dir, u_h, M_e, variant)
    else:
        th, status = jnp.asarray(theta0, dtype), jnp.zeros((), jnp.int32)
    ss = muscle_steady_states(params, th, e_dir, u_h, variant)
    st = State(theta=th, omega=jnp.zeros((), dtype), e_n=ss["e_n"], a=ss["a"], l_m=ss["l_m"],
               l_if=ss["l_if"], a_if=ss["a_if"], e_at=jnp.zeros((M,), dtype), phase=jnp.zeros((2,), dtype))
    return st, ss["u_rf"], th, status


def _split_muscles(y, M):
    """The continuous state with each per-muscle (..., M) entry as a tuple of M (...) arrays."""
    return {n: tuple(y[n][..., i] for i in range(M)) if n in MUSCLE_STATES else y[n] for n in y}


def _join_muscles(y):
    """Inverse of :func:`_split_muscles`."""
    return {n: jnp.stack(v, -1) if isinstance(v, tuple) else v for n, v in y.items()}


_RK4_A = np.array([0.0, 0.5, 0.5, 1.0])  # stage offsets (c_i = a_i for classical RK4)
# The inputs of the last stage are read just inside the step (at t + (1 - 2^-20) dt): a held input
# (a recording's columns, a gate) that switches exactly at the end of a step belongs to the NEXT
# step; read at t + dt it leaked one stage of the new value into the old step, an O(dt) error per
# switch (a first-order error of 2e-3 rad/s rms at dt = 0.2 ms on a bursting FES recording, against
# the reference's delay equation integrated with breaks at the switches).  For continuous inputs
# the shift is a relative 1e-6 of a step: far below RK4's own error.
_RK4_C_INPUT = np.array([0.0, 0.5, 0.5, 1.0 - 2.0 ** -20])
_RK4_B = np.array([1.0, 2.0, 2.0, 1.0]) / 6.0


def _rk4_step(params, inputs, variant, y, t, dt, e_pulse, u_rf_del, split=False):
    """One classical RK4 step; the four stages run as a ``lax.scan`` so the right-hand
    side is traced (and compiled) once.  Returns (y_new, step-average reflex output).

    The step average of eq. (12), u_rf = max(k_rfs ε⁺ + k_rfd ε̇⁺, 0), is taken term by term:
    the static part from the RK4-weighted stage values of ε⁺ = max(ε_if, 0), the dynamic part
    EXACTLY as k_rfd (ε⁺(t + dt) - ε⁺(t)) / dt (ε̇⁺ is the time derivative of ε⁺).  A stage average
    of ε̇⁺ itself is O(1) wrong on the step where a spindle turns taut (ε̇⁺ jumps there), which made
    the reflexive model converge at first order (integrator study, section C).

    ``split`` (static): inside the stages each muscle's state is its own array (tuples of M, see
    :func:`wristjax.model.muscle_rates`); ``y`` and the result keep the (M,) layout either way.
    """
    M = params.n_muscles
    ys = _split_muscles(y, M) if split else y

    def stage(carry, cb):
        acc, k_prev, e_acc = carry
        c, b, c_in = cb[0], cb[1], cb[2]
        yy = jax.tree.map(lambda v, kv: v + c * dt * kv, ys, k_prev)
        u_h, e_dir, M_e = _muscle_inputs(params, inputs, t + c_in * dt)
        k, aux = state_rates(params, yy, u_h, e_dir + e_pulse, M_e, u_rf_del, variant, split)
        acc = jax.tree.map(lambda s_, kv: s_ + b * kv, acc, k)
        e_acc = jax.tree.map(lambda s_, e: s_ + b * jnp.maximum(e, 0.0), e_acc, aux["eps_if"])
        return (acc, k, e_acc), None

    zero = jax.tree.map(jnp.zeros_like, ys)
    cb = jnp.stack([jnp.asarray(v, y["theta"].dtype) for v in (_RK4_A, _RK4_B, _RK4_C_INPUT)], 1)
    (acc, _, e_avg), _ = lax.scan(stage, (zero, zero, zero["a"]), cb)
    if split:
        acc, e_avg = _join_muscles(acc), jnp.stack(e_avg, -1)
    y_new = {n: y[n] + dt * acc[n] for n in _CONT}
    if variant != "full":
        return y_new, jnp.zeros_like(y["a"])
    mp = params.muscles
    e_old = jnp.maximum(spindle_strain(y["l_m"], y["l_if"], mp), 0.0)
    e_new = jnp.maximum(spindle_strain(y_new["l_m"], y_new["l_if"], mp), 0.0)
    u_avg = jnp.maximum(mp.k_rfs * e_avg + mp.k_rfd * (e_new - e_old) / dt, 0.0)
    return y_new, u_avg


def _observe(params, inputs, variant, st: State, t, e_pulse, u_rf_del, extent):
    y = {n: getattr(st, n) for n in _CONT}
    u_h, e_dir, M_e = _muscle_inputs(params, inputs, t)
    e_a = e_dir + e_pulse
    _, aux = state_rates(params, y, u_h, e_a, M_e, u_rf_del, variant)
    M_mtf, M_mte = flexor_extensor_moments(params, aux["moment"])
    l_m = aux["l_fibre"]
    return Trajectory(t=t, theta=st.theta, omega=st.omega, e_n=st.e_n, e_at=st.e_at, e_a=e_a, e_m=aux["e_m"],
                      a=st.a, l_m=l_m, l_if=st.l_if, a_if=st.a_if, eps_t=aux["eps_t"], eps_if=aux["eps_if"],
                      u_rf=aux["u_rf"], F=aux["F"], moment=aux["moment"], M_muscle=aux["M_muscle"], M_mtf=M_mtf,
                      M_mte=M_mte, M_p=aux["M_p"], M_g=aux["M_g"], M_e=M_e, theta_extent=extent)


def _validate_call(params, inputs, duration, dt, variant, save_every, max_frequency):
    validate_params(params)
    if not isinstance(inputs, Inputs):
        raise ValueError("inputs must be built with wristjax.make_inputs(...)")
    if inputs.u_h.dim != params.n_muscles:
        raise ValueError(f"inputs.u_h has dimension {inputs.u_h.dim} but params has {params.n_muscles} muscles")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    if not (isinstance(save_every, int) and save_every >= 1):
        raise ValueError(f"save_every must be a positive int, got {save_every!r}")
    if not (isinstance(max_frequency, (int, float)) and max_frequency > 0):
        raise ValueError(f"max_frequency must be > 0 Hz, got {max_frequency!r}")
    check_variant(variant)
    if inputs.pulses is not None and not isinstance(inputs.pulses.frequency.offset, jax.core.Tracer):
        f_hi = inputs.pulses.frequency.bounds()[1].max()
        if f_hi > max_frequency:
            raise ValueError(f"pulses['frequency'] reaches {f_hi} Hz, above max_frequency = {max_frequency} Hz")
        p_hi = inputs.pulses.pulse_width.bounds()[1].max()
        if f_hi > 0 and p_hi >= 1.0 / f_hi:
            raise ValueError("pulses['pulse_width'] must be shorter than the pulse period 1/frequency")


def simulate(params: Params, inputs: Inputs, *, duration: float, dt: float = DEFAULT_DT, variant: str = "full",
             theta0=None, save_every: int = 1, max_frequency: float = 200.0, n_buffer: int | None = None,
             reduced_stiffness=None, vectorize: str = "muscles") -> Trajectory:
    """Simulate the wrist under the given inputs.

    Args:
        params: :class:`~wristjax.params.Params`.
        inputs: :class:`~wristjax.inputs.Inputs` from :func:`~wristjax.inputs.make_inputs`.
        duration: simulated time [s]; the number of steps is round(duration / dt).
        dt: fixed step [s], at most the shortest reflex delay τ_d (delays need not be whole
            numbers of steps: the delay line is read at a fractional position).  Default 0.2 ms.
        variant: "full", "simplified", "no_muscle", or "reduced" (eqs. (13)-(14): the
            joint with M_c = k_c θ; needs ``reduced_stiffness`` = k_c [N·m/rad]).
        theta0: initial angle [rad]; ``None`` = release equilibrium of the t = 0 inputs.
        save_every: keep every n-th step (T = steps // save_every + 1 samples).
        max_frequency: static bound on FES pulse frequencies [Hz] (sizes the exact
            pulse integration).
        n_buffer: static size of the reflex delay line: the longest delay in steps, rounded up,
            ``delay_steps(params, dt).max()`` (the default; larger is fine, smaller an error).
            Needed only when ``params`` is traced (e.g. under ``vmap`` over parameters); the
            line then holds n_buffer + 2 step averages and reads traced delays up to
            (n_buffer + 1)·dt exactly (longer ones are clipped to that).
        reduced_stiffness: k_c for ``variant="reduced"``.
        vectorize: what the compiled right-hand side's arrays run along, a performance choice only
            (the same arithmetic; results agree to ~1e-13 rad, the muscles' moments are summed in
            another order).  ``"muscles"`` (default): each per-muscle state is one (M,) array, padded
            inside the program to a multiple of 4 muscles (the float64 SIMD width of an AVX2 CPU; the
            padding muscles have F0 = 0 and the outputs drop them), the fastest for one trajectory and
            for gradients; under ``jax.vmap`` the (batch, 4) arrays vectorise over the muscle lanes.
            ``"batch"``: each muscle's state is its own array inside the RK4 stages, so that under
            ``jax.vmap`` XLA's CPU backend vectorises across the batch, with no padding lane.
            Measured on the 2-core CPU (README, "Speed of a trajectory"): batches of 64-1,024
            1.1-1.2x faster than ``"muscles"``, one trajectory about 2x slower, and (measured before the
            padding) a reverse-mode gradient 2x slower.  The library's tremor batches use ``"batch"``.

    Returns:
        :class:`Trajectory`.  Under ``jax.vmap`` over params and/or inputs, batched.
    """
    check_variant(variant, SIMULATE_VARIANTS)
    if variant == "reduced":
        return simulate_reduced(params, inputs, reduced_stiffness, duration=duration, dt=dt, theta0=theta0,
                                save_every=save_every)
    _validate_call(params, inputs, duration, dt, variant, save_every, max_frequency)
    if vectorize not in ("muscles", "batch"):
        raise ValueError(f"vectorize must be 'muscles' or 'batch', got {vectorize!r}")
    # the inputs follow the parameters' dtype: float32 params in an x64 session (a float32 throughput
    # study) would otherwise promote the state to float64 inside the scan and fail there
    dtype = jnp.result_type(params.joint.J)
    inputs = jax.tree.map(lambda x: jnp.asarray(x).astype(dtype) if jnp.issubdtype(jnp.result_type(x), jnp.floating)
                          else x, inputs)
    n_steps = int(round(duration / dt))
    n_save = n_steps // save_every
    concrete = not any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(params))
    if concrete:
        nd = delay_steps(params, dt)
        n_buf = int(nd.max()) if n_buffer is None else int(n_buffer)
        if n_buf < nd.max():
            raise ValueError(f"n_buffer = {n_buf} is shorter than the longest delay ({nd.max()} steps of dt = {dt} s)")
    elif n_buffer is None:
        raise ValueError("n_buffer must be given when params are traced (e.g. under vmap over parameters)")
    else:
        n_buf = int(n_buffer)
        if n_buf < 1:
            raise ValueError(f"n_buffer must be a positive number of steps, got {n_buffer!r}")
    n_pulses = int(math.ceil((dt + 0.01) * max_frequency)) + 1 if inputs.pulses is not None else 0
    return _simulate(params, inputs, theta0, n_save, save_every, float(dt), variant, n_buf, n_pulses,
                     vectorize == "batch")


def _step_fn(params, inputs, dt, variant, n_buf, n_pulses, split=False):
    """The scan body of :func:`_simulate`, ``one_step(carry, k) -> (carry, None)`` with carry =
    (State, delay line (n_buf + 2, M), e_pulse (M,), θ extent (2,)), and ``delayed(buf, k)``, the
    delayed reflex averaged over step k.  Separate so that benchmarks can compile one step."""
    M = params.n_muscles
    nd, phi = _delay_read(params.muscles.tau_d, dt, n_buf)
    n_line = n_buf + 2  # slots k-n and k-n-1 are read before slot k is written: n + 1 <= n_buf + 2
    cols = jnp.arange(M)
    mp = params.muscles

    def delayed(buf, k):
        """Delayed reflex averaged over step k: (1 - φ) buf[k - n] + φ buf[k - n - 1]."""
        return ((1.0 - phi) * buf[jnp.mod(k - nd, n_line), cols]
                + phi * buf[jnp.mod(k - nd - 1, n_line), cols])

    def one_step(carry, k):
        st, buf, _, ext = carry
        dtype = st.theta.dtype
        t = k * dt
        u_del = delayed(buf, k)
        if inputs.pulses is not None:
            e_as, active, pw, fr = _fes_spatial(params, inputs, t)
            ch_idx = np.asarray(mp.channels)
            phase_m = st.phase[ch_idx]
            e_at_new, e_at_mean, phase_new_m = temporal_step(
                st.e_at, phase_m, dt, fr, pw, active, mp.k_ea_rise, mp.T_ea_rise, mp.T_ea_fall, n_pulses)
            e_pulse = e_as * e_at_mean
            # channel phase: all muscles of a channel share it; take it from the first muscle of each
            first = [ch_idx.tolist().index(c) if c in ch_idx else None for c in (0, 1)]
            phase_new = jnp.stack([phase_new_m[i] if i is not None else st.phase[c] for c, i in enumerate(first)])
        else:
            e_at_new, phase_new, e_pulse = st.e_at, st.phase, jnp.zeros((M,), dtype)
        y = {n: getattr(st, n) for n in _CONT}
        y_new, u_avg = _rk4_step(params, inputs, variant, y, t, dt, e_pulse, u_del, split)
        buf = buf.at[jnp.mod(k, n_line)].set(u_avg)
        st_new = State(**y_new, e_at=e_at_new, phase=phase_new)
        ext = jnp.stack([jnp.minimum(ext[0], st_new.theta), jnp.maximum(ext[1], st_new.theta)])
        return (st_new, buf, e_pulse, ext), None

    return one_step, delayed


def _initial_carry(params, inputs, theta0, variant, n_buf):
    """(carry of :func:`_step_fn` at t = 0, u_rf at rest (M,))."""
    M = params.n_muscles
    st0, u_rf0, _, _ = initial_state(params, inputs, variant=variant, theta0=theta0)
    dtype = st0.theta.dtype
    buf0 = jnp.broadcast_to(u_rf0, (n_buf + 2, M)).astype(dtype)
    return (st0, buf0, jnp.zeros((M,), dtype), jnp.stack([st0.theta, st0.theta])), u_rf0


@partial(jax.jit, static_argnums=(3, 4, 5, 6, 7, 8, 9))
def _simulate(params, inputs, theta0, n_save, save_every, dt, variant, n_buf, n_pulses, split=False):
    M = params.n_muscles
    if not split:
        params = _pad_muscles(params)
    carry0, u_rf0 = _initial_carry(params, inputs, theta0, variant, n_buf)
    one_step, delayed = _step_fn(params, inputs, dt, variant, n_buf, n_pulses, split)

    def save_block(carry, i):
        k0 = i * save_every
        carry, _ = lax.scan(one_step, carry, k0 + jnp.arange(save_every))
        st, buf, e_pulse, ext = carry
        k = k0 + save_every
        u_del = delayed(buf, k)
        return carry, _observe(params, inputs, variant, st, k * dt, e_pulse, u_del, ext)

    st0, _, e0, ext0 = carry0
    obs0 = _observe(params, inputs, variant, st0, jnp.zeros((), st0.theta.dtype), e0, u_rf0, ext0)
    _, obs = lax.scan(save_block, carry0, jnp.arange(n_save))
    tr = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b], 0), obs0, obs)
    if params.n_muscles != M:
        tr = dataclasses.replace(tr, **{n: getattr(tr, n)[..., :M] for n in _PER_MUSCLE})
    return tr
