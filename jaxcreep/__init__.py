"""jaxcreep: differentiable simulation of granular creep under breathing cycles (JAX, jax-md).

The model is E. A. Jagla's "Down-hill creep of a granular material under
expansion/contraction cycles": polydisperse soft disks (radii in [1, 2],
V = (d - R_i - R_j)^2 on overlap), quasistatic, below the yield stress.
Units: r_min = 1, V0 = 1. The library never changes ``jax_enable_x64``;
float64 (the reference precision) needs it switched on by the caller.
"""

import importlib

from ._version import __version__ as __version__

# Names resolved on first use (PEP 562), so that ``import jaxcreep`` loads no
# JAX backend: ``jax.distributed.initialize()`` must run before jax-md is imported.
_LAZY = {
    "io": ("io", None),
    "plots": ("plots", None),
    "sweep": ("sweep", None),
    "sensitivity": ("sensitivity", None),
    "run_homogeneous": ("runner", "homogeneous"),
    "run_sweep": ("sweep", "run"),
    "CriticalStress": ("scenes.homogeneous", "CriticalStress"),
    "CycleRecord": ("scenes.homogeneous", "CycleRecord"),
    "HomogeneousConfig": ("scenes.homogeneous", "HomogeneousConfig"),
    "Packing": ("scenes.homogeneous", "Packing"),
    "Params": ("scenes.homogeneous", "Params"),
    "ShearState": ("scenes.homogeneous", "ShearState"),
    "critical_stress": ("scenes.homogeneous", "critical_stress"),
    "make_params": ("scenes.homogeneous", "make_params"),
    "prepare": ("scenes.homogeneous", "prepare"),
    "relax_state": ("scenes.homogeneous", "relax_state"),
    "run_cycles": ("scenes.homogeneous", "run_cycles"),
    "SimulationError": ("status", "SimulationError"),
    "Status": ("status", "Status"),
    "describe": ("status", "describe"),
}


def __getattr__(name):
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module, attr = _LAZY[name]
    value = importlib.import_module(f".{module}", __name__)
    return value if attr is None else getattr(value, attr)


def __dir__():
    return sorted([*globals(), *_LAZY])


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
    "run_sweep",
    "sensitivity",
    "sweep",
]
