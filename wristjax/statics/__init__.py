"""Statics: equilibria, stiffness, maps and the zero-torque curve (paper §III-B, MODEL.md §6).

Built on the model's net static moment, bottom up:

* :mod:`.arguments` - validation shared by the public statics functions, :class:`StaticOptions`;
* :mod:`.stiffness` - k = -dM/dθ with settled muscles (the one k_c);
* :mod:`.release` - the release equilibrium (the one equilibrium solve), status codes, tolerance;
* :mod:`.equilibrium` - :func:`solve_equilibrium`, :func:`equilibrium_map` (+ sharded);
* :mod:`.zero_torque` - C0: :func:`zero_torque_point`, :func:`zero_torque_curve`, f0, k_c_at.
"""

from .arguments import StaticOptions, static_options
from .equilibrium import Equilibrium, device_mesh, equilibrium_map, sharded_equilibrium_map, solve_equilibrium
from .release import (AT_EXTENSION_LIMIT, AT_FLEXION_LIMIT, CONVERGED, FAILED, STATUS_NAMES, default_tol,
    release_bracket, release_equilibrium)
from .stiffness import point_stiffness, stiffness
from .zero_torque import ZeroTorqueCurve, f0, k_c_at, stiffness_on_c0, zero_torque_curve, zero_torque_point

__all__ = ["StaticOptions", "static_options", "Equilibrium", "device_mesh", "equilibrium_map",
           "sharded_equilibrium_map", "solve_equilibrium", "AT_EXTENSION_LIMIT", "AT_FLEXION_LIMIT", "CONVERGED",
           "FAILED", "STATUS_NAMES", "default_tol", "release_bracket", "release_equilibrium", "point_stiffness",
           "stiffness", "ZeroTorqueCurve", "f0", "k_c_at", "stiffness_on_c0", "zero_torque_curve",
           "zero_torque_point"]
