"""Probe: an extended-Kalman-filter prediction-error likelihood on the full model (issue 14 item 4, option (a)).

Not a library feature: a measured experiment for the next step.  State: the full model's continuous states,
its reflex delay line (ring buffer at dt = 1 ms), the drive resonator (2) and the gyroscope bias (1); one
prediction per 10 ms sample (10 RK4 steps with the drive's mean held per step, the drive's exact 10 ms noise
added at the end), the Jacobian by forward mode, an exact scalar update with the gyroscope noise.  On the
first N samples of coverage seed 0's recording (FES off from t = 0, at the release equilibrium: P0 = 0 for
the model states), at the truth: the NLL, its cost, its reverse-mode gradient against central differences.

Run: ``python benchmarks/ekf_probe.py [n_samples] [off|on]`` (default 200 off).  Findings:
``benchmarks/results/whittle_findings.md`` (session 9).
"""
import dataclasses
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import whittle_coverage as wc  # noqa: E402  (x64, CPU backend)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from jax import lax  # noqa: E402
from jax.flatten_util import ravel_pytree  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.dynamics import _CONT, _initial_carry, _rk4_step, _step_fn, delay_steps  # noqa: E402
from wristjax.inputs import constant, make_inputs  # noqa: E402
from wristjax.tremor.stochastic import TremorDrive, discretize, stationary_covariance  # noqa: E402

p0 = wj.default_params()
e_af, e_ae = (float(v) for v in wj.f0(wj.zero_torque_curve(p0), wc.U_C0))
rec, truth = wc.make_case(0, p0, e_af, e_ae, "full")
fs, DT, SUB = 100.0, 1e-3, 10
NB = int(delay_steps(p0, DT).max()) + 1
n_use = int(sys.argv[1]) if len(sys.argv) > 1 else 200
COND = sys.argv[2] if len(sys.argv) > 2 else "off"
if COND == "on":  # a recording that is FES-on from t = 0 (same truth and drive), so P0 = 0 holds
    from wristjax.data import sinusoid_protocol, synthetic_recording
    drv_t = wj.TremorDrive(truth["drive_f0"], truth["drive_half_width"], truth["drive_rms"])
    p_t = p0.replace(k_p=truth["k_p"], b_p=truth["b_p"], F0=p0.muscles.F0 * truth["F0"])
    prot = sinusoid_protocol(duration=8.0, tremor_amplitude=0.0, steps=((0.0, e_af, e_ae),), sampling_rate=100.0)
    rec = synthetic_recording(p_t, prot, jax.random.PRNGKey(0), noise_std=0.02, bias=0.01, tremor_drive=drv_t)
EA, EE = (e_af, e_ae) if COND == "on" else (0.0, 0.0)
y_obs = jnp.asarray(rec.angular_rate[:n_use])

def nll(kp, bp, F0s, f0, hw, rms, sg, variant="full"):
    p = p0.replace(k_p=kp, b_p=bp, F0=p0.muscles.F0 * F0s)
    drv = TremorDrive(f0, hw, rms)
    inp0 = make_inputs(p.n_muscles, e_af=EA, e_ae=EE, M_e=0.0)
    carry0, _ = _initial_carry(p, inp0, None, variant, NB)
    st0, buf0, _, _ = carry0
    y0 = {n: getattr(st0, n) for n in _CONT}
    _, delayed = _step_fn(p, inp0, DT, variant, NB, 0)
    n_line = NB + 2
    Ad1, _ = discretize(drv, DT)  # the mean's 1 ms recursion
    _, Qd10 = discretize(drv, DT * SUB)  # the noise of one 10 ms sample
    Pinf = stationary_covariance(drv)
    xm0, unravel = ravel_pytree((y0, buf0))
    nx = xm0.size
    # x = [model (nx), z (2), bias (1)]
    def prop(x, k0):
        (y, buf) = unravel(x[:nx]); z = x[nx:nx + 2]; b = x[nx + 2]
        def sub(c, j):
            y, buf, z = c
            k = k0 + j
            inp = dataclasses.replace(inp0, M_e=constant(z[1:2], 1))
            y2, u_avg = _rk4_step(p, inp, variant, y, k * DT, DT, jnp.zeros((p.n_muscles,)), delayed(buf, k))
            buf = buf.at[jnp.mod(k, n_line)].set(u_avg)
            return (y2, buf, Ad1 @ z), None
        (y, buf, z), _ = lax.scan(sub, (y, buf, z), jnp.arange(SUB))
        return jnp.concatenate([ravel_pytree((y, buf))[0], z, b[None]])
    N = nx + 3
    probe = {n: jnp.zeros_like(v) for n, v in y0.items()}; probe["omega"] = jnp.ones(())
    hvec = jnp.concatenate([ravel_pytree((probe, jnp.zeros_like(buf0)))[0], jnp.zeros(2), jnp.ones(1)])
    Q = jnp.zeros((N, N)).at[nx:nx + 2, nx:nx + 2].set(Qd10).at[nx + 2, nx + 2].set(0.002 ** 2 / fs)
    x0 = jnp.concatenate([xm0, jnp.zeros(2), jnp.zeros(1)])
    P0 = jnp.zeros((N, N)).at[nx:nx + 2, nx:nx + 2].set(Pinf).at[nx + 2, nx + 2].set(0.05 ** 2)
    R = sg ** 2
    def upd(x, P, yk):
        yp = hvec @ x
        S = hvec @ P @ hvec + R
        v = yk - yp
        K = P @ hvec / S
        x = x + K * v
        P = P - jnp.outer(K, hvec @ P)
        P = 0.5 * (P + P.T)
        return x, P, 0.5 * (jnp.log(2 * jnp.pi * S) + v ** 2 / S)
    x, P, l0 = upd(x0, P0, y_obs[0])
    def step(c, i):
        x, P = c
        k0 = i * SUB
        xn, F = prop(x, k0), jax.jacfwd(lambda x: prop(x, k0))(x)
        P = F @ P @ F.T + Q
        x, P, l = upd(xn, P, y_obs[i + 1])
        return (x, P), l
    (_, _), ls = lax.scan(step, (x, P), jnp.arange(n_use - 1))
    return l0 + jnp.sum(ls)

NAMES = ("k_p", "b_p", "F0", "drive_f0", "drive_half_width", "drive_rms", "gyro_noise")
args = [truth[n] for n in NAMES]
out = dict(n_samples=n_use, condition=COND)
f = jax.jit(nll)
t0 = time.time()
out["nll"] = float(f(*args).block_until_ready())
out["nll_first_s"] = time.time() - t0
t0 = time.time()
f(*args).block_until_ready()
out["nll_s"] = time.time() - t0
GRAD = (0, 1, 2, 5)
g = jax.jit(jax.grad(nll, argnums=GRAD))
t0 = time.time()
gv = jax.block_until_ready(g(*args))
out["grad_first_s"] = time.time() - t0
t0 = time.time()
gv = jax.block_until_ready(g(*args))
out["grad_s"] = time.time() - t0
out["grad"] = {}
for j, i in enumerate(GRAD):
    fd = {}
    for h_rel in (1e-3, 1e-5, 1e-7):
        a1, a2 = list(args), list(args)
        h = h_rel * args[i]
        a1[i] += h
        a2[i] -= h
        fd[f"{h_rel:g}"] = (float(f(*a1)) - float(f(*a2))) / (2 * h)
    out["grad"][NAMES[i]] = dict(reverse_mode=float(gv[j]), central_differences=fd)
print(json.dumps(out, indent=1))
res = Path(__file__).resolve().parent / "results" / f"ekf_probe_{COND}_{n_use}.json"
res.parent.mkdir(parents=True, exist_ok=True)
res.write_text(json.dumps(out, indent=1))
