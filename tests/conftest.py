"""Tests run in float64; compiled functions are shared through session fixtures.

Strict dtype promotion is not switched on: jax-md's neighbor-list code mixes
Python floats with int64 arrays and fails under it (checked with jax-md 0.2.29).
"""

import jax
import pytest

jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="session")
def small():
    """A relaxed stress-free packing of 100 disks (side 28), shared by the tests."""
    from jaxcreep.scenes import homogeneous as hom

    config = hom.HomogeneousConfig(n=100, increments=6)
    packing, state, nb, config = hom.prepare(3, 100, config)
    return packing, state, nb, config


@pytest.fixture(scope="session")
def run_kwargs():
    """Arguments of a tiny checkpointed homogeneous run (N = 100, 3 cycles of 12 stages)."""
    from jaxcreep.scenes import homogeneous as hom

    return dict(
        n=100,
        sigma=0.004,
        delta=0.08,
        cycles=3,
        seed=3,
        chunk=1,
        progress=False,
        config=hom.HomogeneousConfig(n=100, increments=6),
    )


@pytest.fixture(scope="session")
def slope():
    """A deposited slope of 120 disks on a strip 14 wide (about 70 high), buffer y < 10."""
    from jaxcreep.scenes import layered as lay

    config = lay.LayeredConfig(n=120, increments=6)
    return lay.deposit(1, 120, 14.0, 10.0, config)


@pytest.fixture(scope="session")
def layered_kwargs():
    """Arguments of a tiny checkpointed layered run."""
    from jaxcreep.scenes import layered as lay

    return dict(
        n=120,
        lx=14.0,
        gx=0.0005,
        delta0=0.1,
        y0=35.0,
        yb=10.0,
        cycles=3,
        seed=1,
        chunk=1,
        transient=1,
        bin_width=10.0,
        progress=False,
        config=lay.LayeredConfig(n=120, increments=6),
    )
