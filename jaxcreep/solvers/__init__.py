"""The solvers (:mod:`jaxcreep.solver`): each one module implementing the interface.

- :class:`Fire` (``"fire"``): quasistatic increments, each relaxed by FIRE;
- :class:`Overdamped` (``"overdamped"``): the paper's overdamped dynamics, explicit Euler;
- :class:`SlowShift` (``"slow-shift"``): the paper's shift feedback at a finite eta and
  period over adiabatically relaxed disks, and :class:`Quasistatic` (``"quasistatic"``):
  its period -> inf limit, the feedback to equilibrium at every increment.

Importing this package registers them (:data:`jaxcreep.solver.SOLVERS`).
"""

from ..solver import SOLVERS as SOLVERS
from ..solver import Solver as Solver
from ..solver import make as make
from ..solver import offered as offered
from .fire import Fire as Fire
from .overdamped import Overdamped as Overdamped
from .slow_shift import Quasistatic as Quasistatic
from .slow_shift import SlowShift as SlowShift
