"""A store of prepared packings: a seed's preparation computed once, reused by later runs.

Preparing a seed (:meth:`jaxcreep.scene.Scene.prepare`: the random placement, its
relaxation and, with the homogeneous ``Setup.critical``, the descent from above) is
determined by its *inputs*: the scene's structure, the seed, the Setup, the parameters the
preparation reads (:meth:`jaxcreep.scene.Scene.preparation_params`), the dtype, the kernels,
the JAX backend, the versions of jax and jaxlib, jax's random-number setting
(``jax_threefry_partitionable``) and the package's Python sources (a digest: any change to
them starts new entries). A store is a folder with one file per set of inputs,
``<scene>-seed<seed>-<key>.h5``, the key a digest of the inputs, which the file also holds in
full (checked on reading). A run given a store (``RunSettings.preparations``,
``--preparations``) takes each seed's preparation from it where it is there and writes it
there where not, so that a costly descent (the slow-shift one at large N) is done once for
every sweep started from its arrested state.

A file holds ``packing/<field>``, ``state/<field>`` and ``seed_data/<name>`` of the
:class:`jaxcreep.scene.Prepared`, and the attributes ``inputs`` (JSON), ``seed`` and
``seconds`` (the wall time the preparation took). Files are written atomically
(:func:`jaxcreep.io.write_atomic`), by process 0 only: an interrupted write leaves no entry
(at most a ``.tmp.<pid>`` file, which is never read).
"""

from __future__ import annotations

import hashlib
import json
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import jaxlib
import numpy as np

from . import _cache, io, native
from ._version import __version__
from .scene import Prepared, plain_attrs

_SEED_DATA = "seed_data/"


def inputs(scene, seed: int, params, setup) -> dict:
    """What the preparation of ``seed`` depends on, as plain values.

    Args:
      scene: the scene (its structure).
      seed: the packing's seed.
      params: the scene's Params of the run's first point of that seed (scalars).
      setup: the scene's Setup.
    """
    dtype = jnp.result_type(params[0])
    read = scene.preparation_params(params)
    return dict(
        scene=scene.name,
        structure=scene.attrs(),
        seed=int(seed),
        setup=plain_attrs(setup),
        params={k: float(v) for k, v in read._asdict().items()},
        dtype=str(dtype),
        **native.kernel_attrs(dtype),
        backend=jax.default_backend(),
        jax=jax.__version__,
        jaxlib=jaxlib.__version__,
        threefry_partitionable=bool(jax.config.values["jax_threefry_partitionable"]),
        version=__version__,
        sources=_cache.sources_digest(),
    )


def entry(store, scene, seed: int, params, setup) -> tuple[Path, str]:
    """The file of the store that holds (or will hold) this preparation, and its inputs as
    JSON."""
    text = json.dumps(inputs(scene, seed, params, setup), sort_keys=True)
    key = hashlib.sha256(text.encode()).hexdigest()[:20]
    return Path(store) / f"{scene.name}-seed{int(seed)}-{key}.h5", text


def prepare(scene, seed: int, params, setup, store=None) -> Prepared:
    """``scene.prepare(seed, params, setup)``, taken from ``store`` where it holds it and
    written there where not.

    Args:
      scene, seed, params, setup: as :meth:`jaxcreep.scene.Scene.prepare`.
      store: the store's folder (created if missing, before preparing); None prepares
        without one.

    Returns:
      The :class:`jaxcreep.scene.Prepared`; one read from the store has its neighbor list
      allocated anew for ``params``. A preparation that cannot be written to the store is
      returned all the same, with a warning.

    Raises:
      io.FileProblem: an entry that cannot be read, or whose inputs differ from these.
      OSError: the store's folder cannot be created.
      and whatever ``scene.prepare`` raises.
    """
    if store is None:
        return scene.prepare(seed, params, setup)
    path, text = entry(store, scene, seed, params, setup)
    if path.exists():
        return _read(path, text, scene, params)
    path.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    prep = scene.prepare(seed, params, setup)
    if jax.process_index() == 0:
        datasets = io.fields_datasets("packing", prep.packing)
        datasets.update(io.fields_datasets("state", prep.state))
        datasets.update({_SEED_DATA + k: np.asarray(v) for k, v in prep.seed_data.items()})
        attrs = dict(inputs=text, seed=int(seed), seconds=time.perf_counter() - t0)
        try:
            io.write_atomic(path, attrs, datasets)
        except OSError as e:
            warnings.warn(
                f"jaxcreep: the preparation of seed {seed} could not be written to the store "
                f"({e}); the run goes on with it",
                stacklevel=2,
            )
    return prep


def _read(path: Path, text: str, scene, params) -> Prepared:
    attrs, data = io.read(path)
    if attrs.get("inputs") != text:
        raise io.FileProblem(
            f"{str(path)!r} holds the preparation of other inputs than its name says; "
            "delete it to prepare again"
        )
    try:
        packing = io.fields_read("packing", scene.Packing, data, jnp.asarray)
        state = io.fields_read("state", scene.State, data, jnp.asarray)
    except KeyError as e:
        raise io.FileProblem(f"{str(path)!r} is damaged: it lacks {e}; delete it") from e
    seed_data = {
        k.removeprefix(_SEED_DATA): float(v) for k, v in data.items() if k.startswith(_SEED_DATA)
    }
    return Prepared(packing, state, scene.allocate(state, packing, params), seed_data)
