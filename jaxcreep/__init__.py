"""jaxcreep: differentiable simulation of granular creep under breathing cycles (JAX, jax-md).

The model is E. A. Jagla's "Down-hill creep of a granular material under
expansion/contraction cycles": polydisperse soft disks (radii in [1, 2],
V = (d - R_i - R_j)^2 on overlap), quasistatic, below the yield stress.
Units: r_min = 1, V0 = 1. The library never changes ``jax_enable_x64``;
float64 (the reference precision) needs it switched on by the caller.
"""

from . import io as io
from . import plots as plots
from ._version import __version__ as __version__
from .runner import homogeneous as run_homogeneous
from .scenes.homogeneous import CriticalStress as CriticalStress
from .scenes.homogeneous import CycleRecord as CycleRecord
from .scenes.homogeneous import HomogeneousConfig as HomogeneousConfig
from .scenes.homogeneous import Packing as Packing
from .scenes.homogeneous import Params as Params
from .scenes.homogeneous import ShearState as ShearState
from .scenes.homogeneous import critical_stress as critical_stress
from .scenes.homogeneous import make_params as make_params
from .scenes.homogeneous import prepare as prepare
from .scenes.homogeneous import relax_state as relax_state
from .scenes.homogeneous import run_cycles as run_cycles
from .status import SimulationError as SimulationError
from .status import Status as Status
from .status import describe as describe

__all__ = [
    "CriticalStress",
    "CycleRecord",
    "HomogeneousConfig",
    "Packing",
    "Params",
    "ShearState",
    "SimulationError",
    "Status",
    "__version__",
    "critical_stress",
    "describe",
    "io",
    "make_params",
    "plots",
    "prepare",
    "relax_state",
    "run_cycles",
    "run_homogeneous",
]
