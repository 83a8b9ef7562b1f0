"""A store of prepared packings: a seed's preparation computed once, reused by later runs.

Preparing a seed (:meth:`jaxcreep.scene.Scene.prepare`: the random placement, its
relaxation and, with the homogeneous ``Setup.critical``, the descent from above) is a
function of the scene's structure, the seed, the Setup, the parameters the preparation
reads (:meth:`jaxcreep.scene.Scene.preparation_params`), the dtype, the kernels and the
package version: its *inputs*. A store is a folder with one file per set of inputs,
``<scene>-seed<seed>-<key>.h5``, the key a digest of the inputs, which the file also holds
in full (checked on reading). A run given a store (``RunSettings.preparations``,
``--preparations``) takes each seed's preparation from it where it is there and writes it
there where not, so that a costly descent (the slow-shift one at large N) is done once for
every sweep started from its arrested state.

A file holds ``packing/<field>``, ``state/<field>`` and ``seed_data/<name>`` of the
:class:`jaxcreep.scene.Prepared`, and the attributes ``inputs`` (JSON), ``seed`` and
``seconds`` (the wall time the preparation took). Files are written atomically
(:func:`jaxcreep.io.write_atomic`): an interrupted write leaves no entry.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from . import io, native
from ._version import __version__
from .scene import Prepared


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
    kernel = "native" if native.available(dtype, "int32") else "xla"
    return dict(
        scene=scene.name,
        structure=scene.attrs(),
        seed=int(seed),
        setup={k: _plain(v) for k, v in dataclasses.asdict(setup).items()},
        params={k: float(v) for k, v in read._asdict().items()},
        dtype=str(dtype),
        kernel=kernel,
        kernel_sources=native.sources_digest() if kernel == "native" else "",
        version=__version__,
    )


def _plain(v):
    return v if isinstance(v, (bool, int, float, str)) else str(v)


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
      store: the store's folder (created if missing); None prepares without one.

    Returns:
      The :class:`jaxcreep.scene.Prepared`; one read from the store has its neighbor list
      allocated anew for ``params``.

    Raises:
      io.FileProblem: an entry that cannot be read, or whose inputs differ from these.
      OSError: the store cannot be written.
      and whatever ``scene.prepare`` raises.
    """
    if store is None:
        return scene.prepare(seed, params, setup)
    path, text = entry(store, scene, seed, params, setup)
    if path.exists():
        return _read(path, text, scene, params)
    t0 = time.perf_counter()
    prep = scene.prepare(seed, params, setup)
    path.parent.mkdir(parents=True, exist_ok=True)
    datasets = {f"packing/{k}": np.asarray(v) for k, v in prep.packing._asdict().items()}
    datasets.update({f"state/{k}": np.asarray(v) for k, v in prep.state._asdict().items()})
    datasets.update({f"seed_data/{k}": np.asarray(v) for k, v in prep.seed_data.items()})
    attrs = dict(inputs=text, seed=int(seed), seconds=time.perf_counter() - t0)
    io.write_atomic(path, attrs, datasets)
    return prep


def _read(path: Path, text: str, scene, params) -> Prepared:
    attrs, data = io.read(path)
    if attrs.get("inputs") != text:
        raise io.FileProblem(
            f"{str(path)!r} holds the preparation of other inputs than its name says; "
            "delete it to prepare again"
        )
    try:
        packing = scene.Packing(*(jnp.asarray(data[f"packing/{k}"]) for k in scene.Packing._fields))
        state = scene.State(*(jnp.asarray(data[f"state/{k}"]) for k in scene.State._fields))
    except KeyError as e:
        raise io.FileProblem(f"{str(path)!r} is damaged: it lacks {e}; delete it") from e
    seed_data = {k[10:]: float(v) for k, v in data.items() if k.startswith("seed_data/")}
    return Prepared(packing, state, scene.allocate(state, packing, params), seed_data)
