"""Tests run in float64; compiled functions are shared through session fixtures.

Strict dtype promotion is not switched on: jax-md's neighbor-list code mixes
Python floats with int64 arrays and fails under it (checked with jax-md 0.2.29).
"""

import jax
import pytest

jax.config.update("jax_enable_x64", True)


def _compiled() -> bool:
    from jaxcreep import native

    return native.available("float64", "int32")


#: Tests of the compiled kernels themselves: skipped, with the reason, where they are not
#: built (no C++ compiler, JAXCREEP_NATIVE=0, another backend); the XLA path is tested
#: everywhere.
requires_native = pytest.mark.skipif(
    not _compiled(),
    reason="the compiled kernels are not built here (no C++ compiler, "
    "JAXCREEP_NATIVE=0 or not a CPU): they have nothing to be tested against",
)


@pytest.fixture(scope="session")
def small():
    """A relaxed stress-free packing of 100 disks (side 28), shared by the tests:
    (scene, packing, state, nb)."""
    from jaxcreep.scenes.homogeneous import Homogeneous

    scene = Homogeneous(n=100, increments=6)
    prep = scene.prepare(3)
    return scene, prep.packing, prep.state, prep.nb


@pytest.fixture(scope="session")
def run_kwargs():
    """Arguments of a tiny checkpointed homogeneous run (N = 100, 3 cycles of 12 stages)."""
    from jaxcreep.scenes.homogeneous import Homogeneous

    return dict(
        scene=Homogeneous(n=100, increments=6),
        sigma=0.004,
        delta=0.08,
        cycles=3,
        seed=3,
        chunk=1,
        progress=False,
    )


@pytest.fixture(scope="session")
def slope():
    """A deposited slope of 120 disks on a strip 14 wide (about 70 high), buffer y < 10:
    (scene, packing, state, nb)."""
    from jaxcreep.scenes.layered import Layered, Setup

    scene = Layered(n=120, increments=6)
    prep = scene.prepare(1, setup=Setup(lx=14.0, yb=10.0))
    return scene, prep.packing, prep.state, prep.nb


@pytest.fixture(scope="session")
def layered_kwargs():
    """Arguments of a tiny checkpointed layered run."""
    from jaxcreep.scenes.layered import Layered, Setup

    return dict(
        scene=Layered(n=120, increments=6),
        setup=Setup(lx=14.0, yb=10.0, bin_width=10.0),
        gx=0.0005,
        delta0=0.1,
        y0=35.0,
        cycles=3,
        seed=1,
        chunk=1,
        transient=1,
        progress=False,
    )
