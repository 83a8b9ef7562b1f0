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
    "overdamped": ("overdamped", None),
    "solvers": ("solvers", None),
    "Solver": ("solver", "Solver"),
    "Scene": ("scene", "Scene"),
    "Prepared": ("scene", "Prepared"),
    "Homogeneous": ("scenes.homogeneous", "Homogeneous"),
    "Layered": ("scenes.layered", "Layered"),
    "SCENES": ("scenes", "SCENES"),
    "relax_at": ("protocol", "relax_at"),
    "relax_state": ("protocol", "relax_state"),
    "equilibrate_at": ("protocol", "equilibrate_at"),
    "load": ("protocol", "load"),
    "run_cycles": ("protocol", "run_cycles"),
    "run": ("runner", "run"),
    "RunSettings": ("settings", "RunSettings"),
    "run_sweep": ("sweep", "run"),
    "critical_stress": ("scenes.homogeneous_measurements", "critical_stress"),
    "static_yield": ("scenes.homogeneous_measurements", "static_yield"),
    "failure_height": ("scenes.layered_measurements", "failure_height"),
    "rest_angle": ("scenes.layered_measurements", "rest_angle"),
    "creep_profile": ("scenes.layered_measurements", "creep_profile"),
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


__all__ = sorted(["__version__", *_LAZY])
