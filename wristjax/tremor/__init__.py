"""Tremor suppression by co-contraction (paper §III-A, Fig. 5; MODEL.md §7).

* :mod:`.drives` - tremor moments (sinusoidal, multi-sinusoidal, band-limited random) and FES bursts;
* :mod:`.metrics` - :class:`TremorMetrics` of a trajectory, attenuation ratio;
* :mod:`.points` - one tremor simulation at a co-activation of C0 and batches of them;
* :mod:`.study` - the Fig. 5 comparison, attenuation maps, the mechanism study, full vs reduced.
"""

from .drives import fes_tremor_pulses, multi_tremor, random_tremor, random_tremor_components, sinusoidal_tremor
from .metrics import TremorMetrics, attenuation_ratio, tremor_metrics
from .points import co_contraction_curve, simulate_point, tremor_point
from .study import (DEFAULT_MECHANISMS, FIG5_COLORS, FIG5_VARIANTS, MAP_VARIANTS, AttenuationMap, Fig5Result,
    attenuation_map, compare_full_reduced, fig5_comparison, mechanism_study, simulate_reduced_at)

__all__ = ["fes_tremor_pulses", "multi_tremor", "random_tremor", "random_tremor_components", "sinusoidal_tremor",
           "TremorMetrics", "attenuation_ratio", "tremor_metrics", "co_contraction_curve", "simulate_point",
           "tremor_point", "DEFAULT_MECHANISMS", "FIG5_COLORS", "FIG5_VARIANTS", "MAP_VARIANTS", "AttenuationMap",
           "Fig5Result", "attenuation_map", "compare_full_reduced", "fig5_comparison", "mechanism_study",
           "simulate_reduced_at"]
