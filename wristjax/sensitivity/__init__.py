"""Sensitivity studies: which parameters drive equilibrium, stiffness and tremor attenuation.

All written in JAX and batched (one compiled call per study):

* :mod:`.static` - local sensitivities (exact derivatives) of θ*, k_c and the joint stiffness over
  a co-activation grid or along C0;
* :mod:`.attenuation` - local sensitivities of the tremor attenuation ratio (central differences
  through short simulations);
* :mod:`.sobol` - global sensitivity: Sobol indices with Saltelli sampling;
* :mod:`.fisher` - identifiability: Fisher information of tremor recording protocols;
* :mod:`.plots` - the figures; :mod:`.study` - the whole study for ``wristjax run``.

Parameters are addressed by a :class:`~wristjax.handles.ParamSpec` (static, hashable): a list of
(field, muscle, coefficient) handles with labels such as ``"F0[FCR]"``, ``"lmt_coef[ECRL,1]"``
or ``"k_p"``; ``per_muscle=False`` makes one handle per field that scales the field of every
muscle together.  ``tau_d`` (a delay in whole time steps) and ``theta_min``/``theta_max`` (the
validity range) are never differentiated.
"""

from ..handles import EXCLUDED_FIELDS, ParamSpec, nominal_values, parameter_spec, scale_params
from .attenuation import attenuation_sensitivity
from .fisher import (FIM_FIELDS, IMPEDANCE_FIELDS, FisherProtocol, FisherResult, compare_protocols,
    fisher_information, rate_jacobian, tremor_protocols)
from .plots import plot_fisher, plot_sensitivity_heatmap, plot_sobol
from .sobol import (GLOBAL_RANGES, STATIC_GLOBAL_NAMES, SobolResult, global_sensitivity, params_from_unit,
    saltelli_sample, sobol_estimates, sobol_indices)
from .static import (STATIC_QUANTITIES, LocalSensitivity, c0_values, local_sensitivity, ranked_table,
    ranked_table_markdown, static_quantities, zero_torque_points, zero_torque_sensitivity, zero_torque_stiffness)
from .study import run_study

__all__ = ["EXCLUDED_FIELDS", "ParamSpec", "nominal_values", "parameter_spec", "scale_params",
           "attenuation_sensitivity", "FIM_FIELDS", "IMPEDANCE_FIELDS", "FisherProtocol", "FisherResult",
           "compare_protocols", "fisher_information", "rate_jacobian", "tremor_protocols", "plot_fisher",
           "plot_sensitivity_heatmap", "plot_sobol", "GLOBAL_RANGES", "STATIC_GLOBAL_NAMES", "SobolResult",
           "global_sensitivity", "params_from_unit", "saltelli_sample", "sobol_estimates", "sobol_indices",
           "STATIC_QUANTITIES", "LocalSensitivity", "c0_values", "local_sensitivity", "ranked_table",
           "ranked_table_markdown", "static_quantities", "zero_torque_points", "zero_torque_sensitivity",
           "zero_torque_stiffness", "run_study"]
