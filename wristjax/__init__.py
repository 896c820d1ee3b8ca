"""wristjax: a differentiable, batched JAX simulator of the FES-driven human wrist.

Model: Bó, Poignet, Zhang & Ang, "FES-controlled co-contraction strategies for
pathological tremor compensation" (IROS 2009), with the decisions of MODEL.md.
The library never changes JAX's global configuration: enable float64 yourself
(``jax.config.update("jax_enable_x64", True)``) for solves and tests, and call
:func:`prepare_cpu_backend` before the first computation on a CPU (a precision bug of XLA's
CPU backend in batches of >= 4,096 and a deadlock of batched LAPACK calls in jaxlib 0.10-0.11,
and the small-loop setting that makes one trajectory and a fit 2-5x faster; :mod:`wristjax.backend`).

Layout (imports run downward only):

* ``physics/`` - one module per physical piece (joint, geometry, curves, activation, FES, muscle);
* ``params`` (and ``params_io``: full or partial parameter files, ``NAME=VALUE`` overrides), ``inputs``,
  ``model`` (state, right-hand side, variants), ``solvers``;
* ``trajectory``, ``reduced``, ``simulate`` - dynamics;
* ``statics/`` - release equilibrium, stiffness, maps, the zero-torque curve C0;
* ``signal`` - harmonic fit, RMS, dominant frequency, detrend, band-pass;
* ``tremor/`` - tremor drives, metrics and studies (Fig. 5, attenuation maps);
* ``data/`` - recordings, protocols, raw IMU traces and tremor episodes; ``handles`` - parameter names;
* ``inference/`` - fitting and uncertainty; ``sensitivity/`` - local, Sobol, Fisher;
* ``sweeps``, ``io``, ``progress``, ``provenance``, ``backend``, ``cli`` and ``commands/`` - orchestration.
"""

from . import physics, signal, solvers  # noqa: F401
from .backend import prepare_cpu_backend, use_exact_cpu_fusions
from .physics import activation, curves, fes, geometry, joint, muscle  # noqa: F401
from .inputs import PulseTrain, Signal, constant, make_inputs, sampled, sinusoid, sum_of_sinusoids
from .model import MUSCLE_VARIANTS, SIMULATE_VARIANTS, VARIANTS, State, net_moment_static
from .params import (
    PARAMETER_TABLE,
    JointParams,
    MuscleParams,
    Params,
    default_params,
    load_params,
    parameter_table_markdown,
    save_params,
    validate_params,
)
from .trajectory import DEFAULT_DT, Trajectory
from .dynamics import simulate
from . import statics  # noqa: F401
from .statics import (  # equilibrium and stiffness maps, C0 (issue 3)
    STATUS_NAMES,
    Equilibrium,
    ZeroTorqueCurve,
    default_tol,
    device_mesh,
    equilibrium_map,
    f0,
    k_c_at,
    release_equilibrium,
    sharded_equilibrium_map,
    solve_equilibrium,
    stiffness,
    zero_torque_curve,
    zero_torque_point,
)
from .signal import bandpass, detrend, dominant_frequency, harmonic_fit, rms
from . import tremor  # noqa: F401
from .tremor import (  # tremor suppression study (issue 4)
    AttenuationMap,
    Fig5Result,
    TremorMetrics,
    attenuation_map,
    attenuation_ratio,
    compare_full_reduced,
    fes_tremor_pulses,
    fig5_comparison,
    mechanism_study,
    TremorDrive,
    drive_psd,
    drive_signal,
    random_tremor,
    sample_drive,
    simulate_reduced_at,
    sinusoidal_tremor,
    tremor_metrics,
)
from . import data  # noqa: F401
from .data import (  # recordings and synthetic data (issue 5)
    Protocol,
    Recording,
    fig3_protocol,
    load_recording,
    save_recording,
    sinusoid_protocol,
    synthetic_recording,
)
from .data import AxisInfo, Events, ImuRecording, load_events, load_imu  # raw IMU traces (issue 14)
from .data import Episode, TremorEpisodes, detect_episodes  # tremor episodes (issue 14)
from . import inference  # noqa: F401
from .inference import FitResult, IdentifiabilityWarning, fit, make_problem, save_fit  # fitting (issue 5)
from .inference import (  # Whittle fit under an unknown stochastic drive (issue 14)
    WhittleResult,
    WhittleSegment,
    dominant_episodes,
    episode_segments,
    fit_whittle,
    model_rate_psd,
    recording_segments,
    spectrum_check,
)
from . import sensitivity  # noqa: F401  sensitivity studies and identifiability (issue 6)
from .sensitivity import (
    LocalSensitivity,
    SobolResult,
    attenuation_sensitivity,
    compare_protocols,
    fisher_information,
    global_sensitivity,
    local_sensitivity,
    parameter_spec,
    ranked_table,
    sobol_indices,
    tremor_protocols,
    zero_torque_sensitivity,
)

from . import linear  # noqa: E402,F401  joint impedance by exact linearisation (issue 13)
from .linear import LinearSystem, characteristic_roots, describing_response, frequency_response, linearise  # noqa: E402
from .impedance import (  # noqa: E402
    ImpedanceMap,
    claim_search,
    damping_along_c0,
    impedance_at,
    impedance_map,
    stability_map,
)

from .prescription import Prescription, prescribe  # noqa: E402  FES prescription (issue 14)

__version__ = "0.1.0"
