"""wristjax: a differentiable, batched JAX simulator of the FES-driven human wrist.

Model: Bó, Poignet, Zhang & Ang, "FES-controlled co-contraction strategies for
pathological tremor compensation" (IROS 2009), with the decisions of MODEL.md.
The library never changes JAX's global configuration: enable float64 yourself
(``jax.config.update("jax_enable_x64", True)``) for solves and tests.
"""

from . import activation, curves, fes, geometry, joint, muscle, solvers  # noqa: F401
from .inputs import PulseTrain, Signal, constant, make_inputs, sampled, sinusoid, sum_of_sinusoids
from .model import VARIANTS, State, net_moment_static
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
from .simulate import DEFAULT_DT, Trajectory, simulate
from .statics import STATUS_NAMES, release_equilibrium
from .equilibrium import (  # equilibrium and stiffness maps, C0, reduced model (issue 3)
    Equilibrium,
    ZeroTorqueCurve,
    compare_full_reduced,
    device_mesh,
    equilibrium_map,
    f0,
    k_c_at,
    sharded_equilibrium_map,
    simulate_reduced_at,
    solve_equilibrium,
    stiffness,
    zero_torque_curve,
)
from .tremor import (  # tremor suppression study (issue 4)
    AttenuationMap,
    Fig5Result,
    TremorMetrics,
    attenuation_map,
    attenuation_ratio,
    dominant_frequency,
    fes_tremor_pulses,
    fig5_comparison,
    harmonic_fit,
    mechanism_study,
    random_tremor,
    sinusoidal_tremor,
    tremor_metrics,
)
from .recording import (  # recordings and synthetic data (issue 5)
    Protocol,
    Recording,
    bandpass,
    detrend,
    fig3_protocol,
    load_recording,
    save_recording,
    sinusoid_protocol,
    synthetic_recording,
)
from .fit import FitResult, IdentifiabilityWarning, fit, save_fit  # fitting recordings (issue 5)
from . import sensitivity  # noqa: E402,F401  sensitivity studies and identifiability (issue 6)
from .sensitivity import (  # noqa: E402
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

__version__ = "0.1.0"
