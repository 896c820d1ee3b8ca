"""The physical pieces of the wrist model, one module each (paper eqs. (1)-(12), MODEL.md).

* :mod:`.joint` - passive joint moment, gravity, angular acceleration (eq. (1));
* :mod:`.geometry` - musculotendon length and moment arms (polynomial in θ);
* :mod:`.curves` - force-length, force-velocity, passive and tendon force curves;
* :mod:`.activation` - natural excitation and activation dynamics;
* :mod:`.fes` - spatial and temporal FES recruitment;
* :mod:`.muscle` - one muscle: tendon strain, CE and intrafusal velocities, spindle and
  reflex (eq. (12)), and the steady state of all its internal states.
"""

from . import activation, curves, fes, geometry, joint, muscle  # noqa: F401
