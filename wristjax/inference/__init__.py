"""Inference: fitting model parameters to tremor recordings, with uncertainty.

Modules: :mod:`.problem` (free-parameter names, the batched residuals), :mod:`.lm` (the
Levenberg–Marquardt solver), :mod:`.fitting` (the driver :func:`fit`), :mod:`.uncertainty`
(Gauss–Newton covariance, identifiability), :mod:`.result` (:class:`FitResult`, :func:`save_fit`),
:mod:`.whittle` / :mod:`.whittle_fit` / :mod:`.whittle_result` (the frequency-domain likelihood under an
unknown stochastic tremor drive: :func:`fit_whittle`, :class:`WhittleResult`, :func:`spectrum_check`;
:mod:`.whittle_sim` its model spectrum simulated from the nonlinear model, :mod:`.whittle_bootstrap` its
parametric bootstrap),
:mod:`.varpro` (the variable-projection start of the sinusoidal drive, :func:`linear_drive_start`; :func:`fit`'s
default ``drive_start``).

:func:`fit` adjusts chosen *free* parameters so that the simulated hand angular
rate (and the wrist angle, where recorded) matches one or several recordings
(:class:`wristjax.data.Recording`), then reports a Gauss–Newton (Laplace)
covariance of the estimates.

Free parameter names
--------------------
* A per-muscle field of :data:`wristjax.params.PARAMETER_TABLE` alone, e.g. ``"F0"``:
  one *scale factor* multiplying that field of ``params0`` for every muscle (its
  value is the scale, 1 = ``params0``).  ``"F0[FCR]"``: that muscle's value itself
  (SI); ``"F0[*]"`` expands to one entry per muscle.
* A joint field, e.g. ``"J"``, ``"k_p"``, ``"b_p"``: its value (SI).
* A drive parameter (:data:`DRIVE_FIELDS`): ``tremor_amplitude`` [N·m],
  ``tremor_frequency`` [Hz], ``tremor_phase`` [rad] of the external tremor moment
  M_e = A sin(2π f t + φ), and the gyroscope ``bias`` [rad/s] and linear bias
  ``drift`` [rad/s²].  ``"bias"`` is shared by all recordings, ``"bias@1"`` belongs
  to recording 1 only, ``"bias@*"`` expands to one per recording.
* Not fittable: ``lmt_coef`` (a polynomial) and ``tau_d`` (the delay must be a whole
  number of steps).

Reparameterisation: positive quantities are fitted as log(x); a parameter given
``bounds=(lo, hi)`` as logit((x - lo)/(hi - lo)); quantities that may be negative
(phase, bias, drift, elevation, ...) as themselves.

Loss
----
Residuals per recording: (ω_model(t_k) + bias + drift·t_k − ω_rec(t_k)) / σ_rate and,
where an angle is recorded, (θ_model(t_k) − θ_rec(t_k)) / σ_angle, with the
simulation sampled at the recording's times (exactly when the sampling interval
is a multiple of ``dt``, else linear interpolation).  Time 0 of the simulation is
the recording's first sample; the wrist starts at the release equilibrium of the
initial inputs.  The loss is the mean squared residual (≈ 1 at the optimum when
σ matches the sensor noise).  All recordings are simulated in one batched
computation (vmap; shorter ones are padded and masked), restarts too.

Optimisers (``method``): ``"adam"`` (default; optax), ``"lbfgs"`` (optax, zoom line
search) and ``"lm"`` (Levenberg–Marquardt, usually 10–30 iterations for these
least-squares problems).  Each optimiser step (residuals, gradient or Jacobian,
update) is one jitted function, vmapped over the restarts.  The gradient is taken
in forward mode (a Jacobian–vector product per free parameter, batched) when few
parameters are free and in reverse mode otherwise (``grad_mode``); see
``benchmarks/bench_fit.py`` for their cost.

A step that produces NaN/inf (or a loss ``divergence_factor`` times the best) stops
that restart; the best parameters seen so far are kept, and when every restart has
stopped the fit ends with ``status="diverged"`` and a message saying so (a
``RuntimeWarning`` is also issued).  Nothing is lost: the result always holds the
best point found.

Uncertainty: at the best point, J = ∂r/∂x (x the free parameters in their natural
units), σ̂² = Σr²/(N − P), cov = σ̂² (JᵀJ)⁻¹, standard errors √diag(cov) and the
correlation matrix.  The singular values of J with unit-normalised columns reveal
combinations the data cannot identify; those below ``rcond`` times the largest are
named in ``FitResult.unidentifiable`` and in an :class:`IdentifiabilityWarning`.
"""

from .fitting import fit
from .problem import DRIVE_FIELDS, FitProblem, FreeParam, make_problem, parse_free
from .result import FitResult, save_fit
from .uncertainty import IdentifiabilityWarning
from .varpro import linear_drive_start
from .whittle import WHITTLE_BAND, WhittleSegment, model_rate_psd
from .whittle_fit import (SCALE_SYMMETRY, WHITTLE_FIELDS, WhittleProblem, dominant_episodes, episode_segments,
                          fit_whittle,
                          make_whittle_problem, recording_segments)
from .whittle_result import WhittleResult, spectrum_check

__all__ = ["fit", "DRIVE_FIELDS", "FitProblem", "FreeParam", "make_problem", "parse_free", "FitResult", "save_fit",
           "IdentifiabilityWarning", "linear_drive_start", "WHITTLE_BAND", "WhittleSegment", "model_rate_psd",
           "SCALE_SYMMETRY", "WHITTLE_FIELDS", "WhittleProblem", "dominant_episodes", "episode_segments", "fit_whittle",
           "make_whittle_problem", "recording_segments", "WhittleResult", "spectrum_check"]
