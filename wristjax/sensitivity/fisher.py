"""Identifiability: Fisher information of angular-rate recordings under tremor protocols.

The Fisher information matrix F = Σ_k J_kᵀ J_k / σ² of an angular-rate recording (the paper's
Fig. 3 sensor) with respect to log-parameters, for the recording protocols of
:func:`tremor_protocols`, its eigen-directions (identifiable parameter combinations) and
Cramér-Rao bounds with a weak log-normal prior.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..handles import parameter_spec, scale_params
from ..inputs import Signal, make_inputs, sinusoid
from ..model import MUSCLE_VARIANTS, check_variant
from ..params import Params
from ..simulate import delay_steps, simulate
from ..trajectory import DEFAULT_DT
from .static import zero_torque_points

__all__ = ["FIM_FIELDS", "IMPEDANCE_FIELDS", "FisherProtocol", "tremor_protocols", "rate_jacobian", "FisherResult",
           "fisher_information", "compare_protocols"]


FIM_FIELDS = ("F0", "l_ts", "l_sh", "l_shft", "pe_xm", "se_sh", "eps0_se", "v_sh", "v_vm", "k_rfs", "k_rfd",
              "eps0_if", "T_act", "T_deact", "J", "k_p", "b_p")
# parameters that shape the low-frequency impedance (the k_c ranking of the local and
# global studies plus the joint's own terms); the protocol comparison is judged on these
IMPEDANCE_FIELDS = ("F0", "l_ts", "eps0_se", "se_sh", "l_sh", "k_p", "b_p", "J")


@dataclass(frozen=True)
class FisherProtocol:
    """A tremor recording protocol made of ``W`` windows of equal length.

    Each window starts at rest at the release equilibrium of its start co-activation
    and steps (20 ms linear ramp at ``t_step``) to its end co-activation while the
    sinusoidal tremor moment acts; the angular rate is recorded.  Arrays (W, 2):
    ``start``, ``end`` co-activations (e_af, e_ae).
    """

    name: str
    start: np.ndarray
    end: np.ndarray


def tremor_protocols(params: Params, *, levels=(0.25, 0.5, 0.75), step_level: float = 0.5, variant: str = "full"):
    """The protocols compared by :func:`compare_protocols` (3 windows each).

    * ``tremor only``: no co-contraction (three windows at rest);
    * ``tremor + co-contraction step``: the paper's Fig. 3 experiment, tremor then a
      co-contraction step to f0(``step_level``) (three such windows);
    * ``several co-contraction levels``: constant co-contraction at f0(u) for u in ``levels``;
    * ``co-contraction staircase``: steps 0 -> f0(levels[0]) -> f0(levels[1]) -> f0(levels[2]).

    Levels are arc lengths on the zero-torque curve of ``variant`` (so the wrist stays near θ = 0).
    """
    L = zero_torque_points(params, list(levels) + [step_level], variant=variant)
    z = np.zeros((3, 2))
    s = np.repeat(L[3:4], 3, 0)
    return [FisherProtocol("tremor only", z, z), FisherProtocol("tremor + co-contraction step", z, s),
            FisherProtocol("several co-contraction levels", L[:3], L[:3]),
            FisherProtocol("co-contraction staircase", np.concatenate([z[:1], L[:2]]), L[:3])]


@partial(jax.jit, static_argnames=("spec", "window", "dt", "save_every", "n_buffer", "mode", "variant"))
def rate_jacobian(params, start, end, t_step, amplitude, frequency, spec, window, dt, save_every, n_buffer, mode,
                   variant="full"):
    def rate(z, s, e):
        p = scale_params(params, spec, z)
        ef = _step_signal(window, s[0], e[0], t_step)
        ee = _step_signal(window, s[1], e[1], t_step)
        inp = make_inputs(p.n_muscles, e_af=ef, e_ae=ee, M_e=sinusoid(amplitude, frequency))
        return simulate(p, inp, duration=window, dt=dt, save_every=save_every, n_buffer=n_buffer,
                        variant=variant).omega

    z0 = jnp.zeros(len(spec), start.dtype)
    jac = jax.jacfwd if mode == "fwd" else jax.jacrev
    return jax.vmap(lambda s, e: (rate(z0, s, e), jac(rate)(z0, s, e)))(start, end)


_RAMP = 0.02  # s, duration of the co-contraction step ramp


def _step_signal(window, start, end, t_step):
    """1-D Signal: ``start`` until ``t_step``, a linear ramp over 20 ms, then ``end`` (traceable)."""
    n = int(math.ceil(window / _RAMP)) + 2
    tg = jnp.arange(n, dtype=jnp.result_type(start)) * _RAMP
    v = jnp.where(tg <= t_step + 1e-12, start, end)[:, None]
    z = jnp.zeros((0, 1), v.dtype)
    # t0 and dt_s stay concrete (numpy): make_inputs compares the two channels' grids in Python
    return Signal(offset=jnp.zeros((1,), v.dtype), amp=z, freq=z, phase=z, samples=v, t0=np.asarray(0.0),
                  dt_s=np.asarray(_RAMP))


@dataclass(frozen=True)
class FisherResult:
    """Fisher information of one protocol (numpy).

    ``F``: (P, P) information in log-parameters (z = log p) from angular-rate samples
    with white noise ``noise_std`` [rad/s]; ``labels`` (P,); ``eigvals`` (P,)
    descending and ``eigvecs`` (P, P) (columns: parameter combinations, the
    identifiable ones have large eigenvalues); ``rel_std`` (P,): Cramér-Rao bound of
    each log-parameter's standard deviation (≈ relative std) with a weak log-normal
    prior of std ``prior_std`` (so unidentifiable parameters come out at ≈ prior_std
    instead of infinity); ``n_identifiable``: eigen-directions whose bound is below
    ``threshold`` (eigenvalue > 1/threshold²); ``n_samples``: recorded samples.
    """

    name: str
    labels: tuple
    F: np.ndarray
    eigvals: np.ndarray
    eigvecs: np.ndarray
    rel_std: np.ndarray
    n_identifiable: int
    n_samples: int
    noise_std: float
    prior_std: float

    def subset_score(self, names) -> dict:
        """Bounds for a subset of parameters: their rel. std and the D-optimality criterion.

        Returns dict: ``rel_std`` {name: value}, ``mean_log10_std`` (mean of log10 rel.
        std; lower is better), ``log_det`` (log det of the subset's posterior covariance;
        lower is better).
        """
        idx = [self.labels.index(n) for n in names]
        C = np.linalg.inv(self.F + np.eye(len(self.labels)) / self.prior_std ** 2)
        Cs = C[np.ix_(idx, idx)]
        return dict(rel_std={n: float(self.rel_std[i]) for n, i in zip(names, idx)},
                    mean_log10_std=float(np.mean(np.log10(self.rel_std[idx]))),
                    log_det=float(np.linalg.slogdet(Cs)[1]))


def fisher_information(params: Params, protocols, *, fields=FIM_FIELDS, window: float = 0.3,
                       t_step: float = 0.1, amplitude: float = 0.2, frequency: float = 5.0,
                       sampling_rate: float = 200.0, noise_std: float = 0.02, prior_std: float = 1.0,
                       threshold: float = 0.1, dt: float = DEFAULT_DT, mode: str = "fwd", variant: str = "full"):
    """Fisher information of angular-rate recordings under each protocol, in one call.

    The measurement is ω(t) (the paper's angular-rate sensor) sampled at
    ``sampling_rate`` with white Gaussian noise of std ``noise_std`` [rad/s] (the value
    used by :func:`wristjax.synthetic_recording`); F = Σ_windows Σ_k J_kᵀ J_k / σ²
    with J_k = ∂ω(t_k)/∂ log p by forward-mode autodiff through the simulation
    (every window of every protocol vmapped in one compiled call).  Windows are short
    (default 0.3 s, 1.5 tremor cycles) because trajectory derivatives of the full model
    with its reflex thresholds are reliable only over a few tremor cycles (see
    :func:`attenuation_sensitivity`); each window starts at the release equilibrium.

    Args:
        params: unbatched :class:`Params`; protocols: list of :class:`FisherProtocol`
            (e.g. :func:`tremor_protocols`), all with the same number of windows;
        fields: parameter fields (one handle per field, every muscle together);
        window, t_step [s]; amplitude [N·m], frequency [Hz] of the tremor moment;
        sampling_rate [Hz] (must divide 1/dt); noise_std [rad/s]; prior_std: std of the
        weak log-normal prior used for the bounds; threshold: rel. std below which an
        eigen-direction counts as identifiable; dt [s]; mode: "fwd" or "rev";
        variant: model variant simulated ("full" or "simplified").

    Returns:
        list of :class:`FisherResult`, one per protocol.
    """
    se = 1.0 / (sampling_rate * dt)
    if abs(se - round(se)) > 1e-6 or round(se) < 1:
        raise ValueError(f"sampling_rate = {sampling_rate} Hz must divide 1/dt = {1 / dt} Hz")
    if noise_std <= 0 or prior_std <= 0:
        raise ValueError("noise_std and prior_std must be > 0")
    if not protocols:
        raise ValueError("protocols must be a non-empty list")
    if mode not in ("fwd", "rev"):
        raise ValueError(f"mode must be 'fwd' or 'rev', got {mode!r}")
    W = len(protocols[0].start)
    if any(len(p.start) != W or len(p.end) != W for p in protocols):
        raise ValueError("protocols: every protocol must have the same number of windows")
    spec = parameter_spec(params, list(fields), per_muscle=False)
    dtype = jnp.result_type(params.joint.J)
    start = jnp.asarray(np.concatenate([p.start for p in protocols]), dtype)
    end = jnp.asarray(np.concatenate([p.end for p in protocols]), dtype)
    nb = int(delay_steps(params, dt).max())
    _, J = rate_jacobian(params, start, end, jnp.asarray(t_step, dtype), jnp.asarray(amplitude, dtype),
                          jnp.asarray(frequency, dtype), spec, float(window), float(dt), int(round(se)), nb, mode,
                          check_variant(variant, MUSCLE_VARIANTS))
    J = np.asarray(J)[:, 1:, :]  # (n_windows, T, P); drop t = 0 (no information: ω(0) = 0)
    if not np.all(np.isfinite(J)):
        raise FloatingPointError("fisher_information: non-finite trajectory sensitivities")
    out = []
    for i, pr in enumerate(protocols):
        Jp = J[i * W:(i + 1) * W].reshape(-1, len(spec))
        F = Jp.T @ Jp / noise_std ** 2
        w, V = np.linalg.eigh(F)
        w, V = w[::-1], V[:, ::-1]
        C = np.linalg.inv(F + np.eye(len(spec)) / prior_std ** 2)
        out.append(FisherResult(pr.name, spec.labels, F, w, V, np.sqrt(np.diag(C)),
                                int(np.sum(w > 1.0 / threshold ** 2)), Jp.shape[0], float(noise_std),
                                float(prior_std)))
    return out


def compare_protocols(results, impedance=IMPEDANCE_FIELDS):
    """Rank protocols by how well they identify the impedance-relevant parameters.

    Args:
        results: list of :class:`FisherResult` (from :func:`fisher_information`);
        impedance: parameter labels the comparison is judged on.

    Returns:
        list of dicts sorted best first: ``protocol``, ``mean_log10_std``, ``log_det``,
        ``n_identifiable`` and ``rel_std`` per impedance parameter.
    """
    rows = []
    for r in results:
        s = r.subset_score(impedance)
        rows.append(dict(protocol=r.name, n_identifiable=r.n_identifiable, **s))
    return sorted(rows, key=lambda d: d["log_det"])
