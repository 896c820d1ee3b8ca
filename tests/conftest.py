"""Shared test configuration: float64 on, default parameter sets, canonical inputs.

Compilation of the full model dominates test time (~10 s per distinct program on a
quiet 2-core CPU), so the tests share ONE canonical simulation shape wherever they
can: ``SIM`` (0.2 s at dt = 0.2 ms, every step saved), an explicit ``theta0`` (a
float, so no release-equilibrium solve is compiled into the program) and inputs
built by :func:`canonical_inputs` (constant u_h and direct FES excitations, and an
external moment made of one sinusoid plus a 41-sample zero-order-hold series).
Any test that calls ``wristjax.simulate(p, canonical_inputs(...), **SIM, theta0=x)``
with the 3-muscle defaults reuses the same compiled program.
"""

from __future__ import annotations

from wristjax.backend import prepare_cpu_backend, use_compilation_cache

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

# The CLI's persistent XLA compilation cache (~/.cache/wristjax/xla, WRISTJAX_CACHE_DIR; "off" disables)
# from the first test on, in every worker: the two workers share the programs they both compile, and a
# later run on the same machine skips most compilation.  (Before, only the CLI tests, which call
# wristjax.cli.main in-process, turned it on, part-way through each worker.)  A cold-cache measurement:
# WRISTJAX_CACHE_DIR=$(mktemp -d) ./scripts/test
use_compilation_cache()

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.inputs import Signal  # noqa: E402

MUSCLES3 = ("FCR", "ECRL", "ECRB")
MUSCLES5 = ("FCR", "FCU", "ECRL", "ECRB", "ECU")

SIM = dict(duration=0.2, dt=2e-4, save_every=1)
N_BUFFER3 = 143  # longest default 3-muscle delay (ECRL/ECRB 28.6 ms) in steps of 0.2 ms
ME_SAMPLES = 41  # samples of the canonical M_e series (5 ms apart, covers 0.2 s)
ME_DT = 0.005


def me_signal(amp=0.1, freq=5.0, samples=None) -> Signal:
    """External moment [N·m]: amp sin(2π freq t) + a zero-order-hold series (41 samples, 5 ms)."""
    s = np.zeros((ME_SAMPLES, 1)) if samples is None else np.asarray(samples, float).reshape(ME_SAMPLES, 1)
    f = jnp.asarray
    return Signal(offset=f(np.zeros(1)), amp=f([[float(amp)]]), freq=f([[float(freq)]]), phase=f([[0.0]]),
                  samples=f(s), t0=f(0.0), dt_s=f(ME_DT), hold=True, extend=True)


def canonical_inputs(n_muscles=3, *, e_af=0.2, e_ae=0.2, u_h=0.0, amp=0.1, freq=5.0, samples=None):
    """Inputs with the canonical pytree structure (see module docstring)."""
    return wj.make_inputs(n_muscles, u_h=jnp.full((n_muscles,), float(u_h)), e_af=float(e_af), e_ae=float(e_ae),
                          M_e=me_signal(amp, freq, samples))


@pytest.fixture(scope="session")
def p3():
    """The default 3-muscle parameter set (FCR, ECRL, ECRB)."""
    return wj.default_params(MUSCLES3)


@pytest.fixture(scope="session")
def p5():
    """The 5-muscle parameter set (FCR, FCU, ECRL, ECRB, ECU)."""
    return wj.default_params(MUSCLES5)


@pytest.fixture(scope="session")
def theta_eq02(p3):
    """Static equilibrium [rad] of the defaults at e_af = e_ae = 0.2, u_h = 0 (a Python float).

    Found with SciPy's brentq on the jitted static net moment (much cheaper to compile than
    ``release_equilibrium``; the wrist released from 0 extends, and the root is bracketed in [-0.6, 0]).
    """
    from scipy.optimize import brentq  # noqa: PLC0415

    net = jax.jit(lambda th: wj.net_moment_static(p3, th, jnp.full(3, 0.2), jnp.zeros(3), 0.0))
    th = brentq(lambda x: float(net(x)), -0.6, 0.0, xtol=1e-14, rtol=1e-14)
    assert abs(float(net(th))) < 1e-9
    return float(th)
