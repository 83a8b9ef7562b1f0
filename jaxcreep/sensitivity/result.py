"""The result type shared by the three estimators, and the check that a scene declares one."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from ..scene import Scene


def require(scene: Scene, estimator: str) -> str:
    """What ``scene`` declares for ``estimator`` (its ``gradients`` entry: the observable).

    Raises:
      ValueError: naming the scene and the estimators it declares.
    """
    if estimator not in scene.gradients:
        offered = "; ".join(f"{k}: {v}" for k, v in scene.gradients.items()) or "none"
        raise ValueError(
            f"the {estimator} estimator is not declared by the {scene.name} scene (its "
            f"gradients: {offered})"
        )
    return scene.gradients[estimator]


class Gradient(NamedTuple):
    """A gradient estimate on the host.

    Attributes:
      estimator: ``"factorial"``, ``"central"``, ``"restarts"``, ``"implicit"`` or
        ``"pathwise"``.
      observable: what was differentiated, in words.
      names: parameter names, e.g. ``("sigma", "delta")``.
      value: the gradient, shape (P,), observable units per parameter unit.
      se: its standard error, shape (P,): 0 for the deterministic estimators
        (their error is numerical, see ``info``).
      info: estimator diagnostics (iterations, residuals, steps, samples).
    """

    estimator: str
    observable: str
    names: tuple
    value: np.ndarray
    se: np.ndarray
    info: dict

    def __str__(self) -> str:
        parts = [
            f"d/d{n} = {v:.6g}" + (f" +- {e:.2g}" if e > 0 else "")
            for n, v, e in zip(self.names, self.value, self.se, strict=True)
        ]
        return f"{self.estimator} ({self.observable}): " + ", ".join(parts)
