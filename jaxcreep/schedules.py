"""Breathing schedules: the quasistatic stages of one expansion/contraction cycle."""

from __future__ import annotations

import jax.numpy as jnp


def breathing_scales(delta, increments: int):
    """Scale factors 1 + Delta(t) of one cycle, linear up then back down.

    Stage k of the first half is ``1 + Delta k / n`` (k = 1..n), the second half
    runs back to exactly 1, so a cycle ends on the undeformed box.

    Args:
      delta: breathing amplitude Delta (> -1), traced scalar.
      increments: n, quasistatic increments per half cycle (static).

    Returns:
      Array (2 n,) of scales; the last entry is 1.
    """
    k = jnp.concatenate([jnp.arange(1, increments + 1), jnp.arange(increments - 1, -1, -1)])
    return 1.0 + delta * (k / increments).astype(jnp.result_type(delta))
