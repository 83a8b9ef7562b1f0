"""The homogeneous scene's measurements: sigma_c from above by the descending-stress
protocol (:func:`critical_stress`, the paper's) and the static yield stress from below
(:func:`static_yield`), host protocols over the scene's compiled relaxations
(:func:`jaxcreep.protocol.relax_state`), beside the scene (:mod:`.homogeneous`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from .. import _checks, boxes, protocol, solvers
from ..physics.homogeneous import DESCENT_SOLVERS

if TYPE_CHECKING:
    from ..scene import Scene


def descent_hold(solver: str) -> solvers.Solver:
    """The ``solver`` argument of :func:`critical_stress` for a descent by ``solver`` (one
    of :data:`DESCENT_SOLVERS`), at its default settings: FIRE, or the hold of the slow-shift
    or the quasistatic solver (the shift moved to sigma_m = sigma through adiabatic disks).

    Raises:
      ValueError: another solver.
    """
    _checks.choice("solver", solver, DESCENT_SOLVERS)
    return solvers.SOLVERS[solver].make()


class CriticalStress(NamedTuple):
    """Result of the descending-stress protocol.

    Attributes:
      sigma_c: first stress (from above) at which the system arrests.
      sigmas: stresses tried, descending.
      arrested: whether each relaxation converged.
      strain: strain after each relaxation.
      state, nb: the arrested configuration at sigma_c.
      pressure: its pair virial pressure P (so that sigma_c / P is the bulk friction).
    """

    sigma_c: float
    sigmas: np.ndarray
    arrested: np.ndarray
    strain: np.ndarray
    state: Any
    nb: Any
    pressure: float


def _stress_ramp(scene, packing, state, nb, sigmas, params, progress, until_flow: bool, solver):
    """Relax at each stress of ``sigmas`` in turn, each from the previous relaxation's end,
    until one arrests (``until_flow`` False) or flows (True).

    Returns:
      (stresses tried, arrested flags, strains, the last arrested (sigma, state, nb,
      pressure) or None, whether the ramp stopped on its condition).
    """
    tried, arrested, strains, held = [], [], [], None
    for sigma in sigmas:
        p = params._replace(sigma=jnp.asarray(sigma, params.sigma.dtype))
        state, nb, info, steps, status = protocol.relax_state(
            scene, state, packing, p, nb, where=f"stress ramp at sigma={sigma}", solver=solver
        )
        tried.append(sigma)
        arrested.append(status == 0)
        strains.append(float(boxes.strain(state.shift, state.wraps, packing.lengths)))
        if progress is not None:
            progress(sigma, status, strains[-1], steps)
        if status == 0:
            held = (sigma, state, nb, float(info.pressure))
        if (status != 0) == until_flow:
            return tried, arrested, strains, held, True
    return tried, arrested, strains, held, False


def critical_stress(
    scene: Scene,
    packing,
    state,
    nb=None,
    sigma_start=0.02,
    sigma_step=0.0005,
    params: Any = None,
    progress=None,
    solver: solvers.Solver = protocol.FIRE,
) -> CriticalStress:
    """sigma_c from above (the dynamic yield stress): flow at ``sigma_start``, lower in steps
    until the shift arrests.

    At each stress the solver's hold (:meth:`jaxcreep.solver.Solver.equilibrate`; FIRE
    on positions and shift, for up to ``scene.max_steps`` steps; the slow-shift
    solver's: the disks relaxed at fixed shift and the shift moved until sigma_m = sigma)
    reaches equilibrium; the system is
    flowing if the strain moves by more than ``params.flow_strain`` or the cap is hit,
    arrested if it converges. Stresses are lowered by ``sigma_step`` from
    ``sigma_start``.

    Raises:
      ValueError: for bad arguments; RuntimeError if it flows down to sigma = 0
        or is already arrested at ``sigma_start``.
    """
    _checks.positive("sigma_start", sigma_start)
    _checks.in_range("sigma_step", sigma_step, 0.0, sigma_start, lo_open=True)
    params = params if params is not None else scene.make_params()
    count = int(np.floor(sigma_start / sigma_step + 1e-9))
    sigmas = [round(sigma_start - k * sigma_step, 12) for k in range(count)]
    tried, arrested, strains, held, stopped = _stress_ramp(
        scene, packing, state, nb, [s for s in sigmas if s > 0], params, progress, False, solver
    )
    if not stopped:
        raise RuntimeError("the system flowed down to sigma = 0: it is not rigid (below jamming?)")
    if len(tried) == 1:
        raise RuntimeError(
            f"sigma_start={sigma_start} does not make the system flow; raise sigma_start"
        )
    sigma, state, nb, pressure = held
    return CriticalStress(
        sigma, np.array(tried), np.array(arrested), np.array(strains), state, nb, pressure
    )


def static_yield(
    scene: Scene,
    packing,
    state,
    nb=None,
    sigma_step=0.0005,
    sigma_max=0.2,
    params: Any = None,
    progress=None,
) -> CriticalStress:
    """The static yield stress: load an arrested packing (the sigma = 0 one) in steps of
    ``sigma_step`` until it flows; the last stress that held, and its state.

    The way a slope is loaded when g_x is raised, against :func:`critical_stress`'s
    descent from flow (the dynamic yield).

    Returns:
      :class:`CriticalStress` with ``sigma_c`` the last stress that held (and the
      pressure of that state).

    Raises:
      ValueError: for bad arguments; RuntimeError if it holds up to ``sigma_max``, or
        flows at the first step.
    """
    _checks.positive("sigma_step", sigma_step)
    _checks.in_range("sigma_max", sigma_max, sigma_step)
    params = params if params is not None else scene.make_params()
    count = int(np.floor(sigma_max / sigma_step + 1e-9))
    sigmas = [round(k * sigma_step, 12) for k in range(1, count + 1)]
    tried, arrested, strains, held, stopped = _stress_ramp(
        scene, packing, state, nb, sigmas, params, progress, True, protocol.FIRE
    )
    if not stopped:
        raise RuntimeError(f"the packing held up to sigma_max = {sigma_max}; raise sigma_max")
    if held is None:
        raise RuntimeError(f"the packing flowed at sigma = {sigma_step}; lower sigma_step")
    sigma, state, nb, pressure = held
    return CriticalStress(
        sigma, np.array(tried), np.array(arrested), np.array(strains), state, nb, pressure
    )
