"""Compiled CPU kernels, called from XLA as FFI custom calls.

The pair sums (``pairs.cc``: U, dU/ds and dU/dB on an ``OrderedSparse`` list
in one pass over the slots), the neighbor-list build (``neighbors.cc``: one
binning pass in the Lees-Edwards box), and the relaxation engine
(``fire.h``: one whole FIRE relaxation of a scene, the steps of
:func:`jaxcreep.relax.relax` on that scene's System, pair sums, rebuild test
and builds included, in one call), written once and instantiated by each
scene from its terms beside it (``jaxcreep/physics/<scene>.cc``). The XLA loop
stays the reference, the differentiable path and the fallback. The loops they
share are the headers ``pair_terms.h`` and ``cell_list.h``. They are
compiled on first use with the system C++ compiler (``$CXX``, default
``g++``) into ``$JAXCREEP_CACHE`` (default ``~/.cache/jaxcreep``), keyed by
the sources, the jaxlib headers and the flags, and registered with
``jax.ffi``. Without a compiler, on another backend, or with
``JAXCREEP_NATIVE=0``, :func:`available` is False and :mod:`jaxcreep.disks`
uses its XLA pair sums (the same numbers, tested to round-off) and jax-md's
cell-list build (a uniform cutoff; with a uniform reach the native build lists
exactly jax-md's pairs, tested), and the scenes relax in the XLA loop.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import subprocess
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike

from .. import _cache

_HERE = Path(__file__).parent
#: Each scene's engine terms, ``physics/<name>.cc``: the engine named after the file.
_ENGINES = tuple(sorted((_HERE.parent / "physics").glob("*.cc")))
_SOURCES = (_HERE / "pairs.cc", _HERE / "neighbors.cc", *_ENGINES)
_HEADERS = tuple(
    _HERE / h for h in ("round_even.h", "pair_terms.h", "cell_list.h", "list_shapes.h", "fire.h")
)
_FLAGS = (
    "-O3",
    "-std=c++17",
    "-shared",
    "-fPIC",
    "-ffp-contract=off",
    "-fno-math-errno",
    "-fno-trapping-math",
)
_DTYPES = {("float64", "int32"): "F64I32", ("float64", "int64"): "F64I64"}
_DTYPES |= {("float32", "int32"): "F32I32", ("float32", "int64"): "F32I64"}
_KERNELS = ("Pairs", "Build", *(f"Fire_{p.stem}_" for p in _ENGINES))


#: What falling back to the XLA path costs, for the warnings (docs/performance.md).
_COST = (
    "every relaxation runs in the XLA path instead, about 12x slower per FIRE step in the "
    "homogeneous scene and 27-30x in the layered one at N = 500-2000 (docs/performance.md)"
)


def _build(lib: Path, include: str) -> None:
    """Compile the sources into ``lib`` (atomically: concurrent processes see a whole library or
    none).

    Raises:
      OSError, subprocess.CalledProcessError: no compiler, or it failed.
    """
    tmp = lib.with_name(f"{lib.name}.{os.getpid()}.tmp")
    cmd = [os.environ.get("CXX", "g++"), *_FLAGS, "-I", include, "-I", str(_HERE)]
    cmd += [*map(str, _SOURCES), "-o", str(tmp)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    os.replace(tmp, lib)


def _register(lib: Path) -> ctypes.CDLL:
    """Load ``lib`` and register its handlers with XLA.

    Raises:
      OSError, AttributeError: a library that cannot be loaded or lacks a handler.
    """
    handle = ctypes.cdll.LoadLibrary(str(lib))
    targets = [
        (kernel + suffix, jax.ffi.pycapsule(getattr(handle, kernel + suffix)))
        for kernel in _KERNELS
        for suffix in _DTYPES.values()
    ]
    for name, capsule in targets:
        jax.ffi.register_ffi_target(name, capsule, platform="cpu")
    return handle


def _source_bytes() -> bytes:
    """The compiled kernels' sources and headers, concatenated."""
    return b"".join(p.read_bytes() for p in (*_SOURCES, *_HEADERS))


def sources_digest() -> str:
    """A digest (12 hex digits) of the compiled kernels' sources, headers and flags: two
    builds with the same digest run the same arithmetic (files record it,
    ``kernel_sources``)."""
    return hashlib.sha256(_source_bytes() + " ".join(_FLAGS).encode()).hexdigest()[:12]


def library_path() -> Path:
    """Where the compiled kernels are cached: ``$JAXCREEP_CACHE`` (default
    ``~/.cache/jaxcreep``, the temporary directory for a read-only home), named by a
    hash of the sources, the jaxlib headers and the flags."""
    key = hashlib.sha256(
        _source_bytes() + " ".join((*_FLAGS, jax.ffi.include_dir(), jax.__version__)).encode()
    ).hexdigest()[:16]
    return _cache.cache_dir() / f"native_{key}.so"


@functools.cache
def _library() -> ctypes.CDLL | None:
    """The compiled kernels, built on first use and cached; None (with a warning that says
    what it costs) where they cannot be built or loaded."""
    include = jax.ffi.include_dir()
    lib = library_path()
    try:
        if not lib.exists():
            _build(lib, include)
        try:
            return _register(lib)
        except (OSError, AttributeError) as e:  # a corrupt or stale cached library
            warnings.warn(
                f"jaxcreep: the cached kernels {lib} cannot be loaded ({e}); rebuilding them",
                stacklevel=2,
            )
            lib.unlink(missing_ok=True)
            _build(lib, include)
            return _register(lib)
    except (OSError, AttributeError, subprocess.CalledProcessError) as e:
        detail = (getattr(e, "stderr", "") or str(e)).strip()[-300:]
        warnings.warn(
            f"jaxcreep: the compiled kernels were not built or loaded ({detail}); {_COST}. "
            "Install a C++ compiler (g++, or set CXX) to get them back",
            stacklevel=2,
        )
        return None


def _loaded() -> None:
    if _library() is None:
        raise RuntimeError("jaxcreep.native: the kernels are not built (see available())")


def enabled() -> bool:
    """Whether the compiled kernels are asked for: ``JAXCREEP_NATIVE`` is not ``0``.

    Read at every call, where the choice is made (an allocation, a compile), so setting it
    in a running process acts on what is made after.
    """
    return os.environ.get("JAXCREEP_NATIVE", "1") != "0"


def kernel_attrs(dtype: DTypeLike) -> dict:
    """The kernels a run of ``dtype`` (int32 indices) uses, as a file records them:
    ``{"kernel": "native" | "xla"}``, with ``kernel_sources`` (:func:`sources_digest`)
    for the native ones."""
    if available(dtype, "int32"):
        return dict(kernel="native", kernel_sources=sources_digest())
    return dict(kernel="xla")


def available(dtype: DTypeLike, index_dtype: DTypeLike) -> bool:
    """Whether the native kernels serve these dtypes on the default backend (and are not
    switched off by ``JAXCREEP_NATIVE=0``)."""
    key = (jnp.dtype(dtype).name, jnp.dtype(index_dtype).name)
    if key not in _DTYPES or not enabled() or jax.default_backend() != "cpu":
        return False
    return _library() is not None


def pairs(
    s: jax.Array,
    idx: jax.Array,
    box: jax.Array,
    radii: jax.Array,
    v0: float | jax.Array,
    live: bool | jax.Array = True,
) -> Sequence[jax.Array]:
    """(U, dU/ds (N, 2), dU/dB (2, 2)) from the compiled kernel; see ``pairs.cc``.

    Args:
      s: (N, 2) fractional positions; idx: (2, M) OrderedSparse pairs (empty = N);
      box: (2, 2) upper-triangular box; radii: (N,); v0: energy scale;
      live: traced bool, False where the result is discarded (zeros come back).

    Under ``vmap`` one call serves the whole batch (``vmap_method="broadcast_all"``).
    It has no derivative: :func:`jaxcreep.disks.energy_and_gradients` supplies one.
    """
    _loaded()
    name = "Pairs" + _DTYPES[(s.dtype.name, idx.dtype.name)]
    out = (
        jax.ShapeDtypeStruct((), s.dtype),
        jax.ShapeDtypeStruct(s.shape, s.dtype),
        jax.ShapeDtypeStruct((2, 2), s.dtype),
    )
    call = jax.ffi.ffi_call(name, out, vmap_method="broadcast_all")
    live = jnp.asarray(live).astype(jnp.int32)
    return call(s, idx, box.astype(s.dtype), radii.astype(s.dtype), jnp.asarray(v0, s.dtype), live)


def build(
    s: jax.Array,
    box: jax.Array,
    reach: jax.Array,
    idx: jax.Array,
    need: bool | jax.Array = True,
) -> Sequence[jax.Array]:
    """Pairs i < j closer than ``reach_i + reach_j`` in the Lees-Edwards box; see ``neighbors.cc``.

    Args:
      s: (N, 2) fractional positions; box: (2, 2) upper-triangular box;
      reach: (N,) per-disk reach (real units); idx: (2, M) the current list,
        whose shape and dtype the new one takes (its buffer is reused);
      need: build only if True (a traced bool): no ``lax.cond`` around it.

    Returns:
      (idx of shape (2, M) in jax-md's ``OrderedSparse`` layout, empty slots N,
      or the input list where ``need`` is False; the int32 number of pairs,
      above M when the list overflowed, 0 where nothing was built).

    Under ``vmap`` one call serves the whole batch (``vmap_method="broadcast_all"``),
    building only the replicas that need it.
    """
    _loaded()
    name = "Build" + _DTYPES[(s.dtype.name, idx.dtype.name)]
    out = (jax.ShapeDtypeStruct(idx.shape, idx.dtype), jax.ShapeDtypeStruct((), jnp.int32))
    call = jax.ffi.ffi_call(name, out, vmap_method="broadcast_all", input_output_aliases={4: 0})
    need = jnp.asarray(need).astype(jnp.int32)
    return call(s, box.astype(s.dtype), reach.astype(s.dtype), need, idx)


class EngineInput(NamedTuple):
    """What a scene hands the compiled engine besides the positions and the neighbors.

    Attributes:
      p: the scene's engine parameters, a NamedTuple of scalars whose field names the
        engine checks against its own ``Params``.
      q: (E,) the scene's extra coordinates (the homogeneous shift; (0,) for none).
      counts: (N,) or (0,) int32 per-disk counts (the layered image counts).
      radii: (N,) the contact radii.
      disk: (D, N) the scene's per-disk data.
    """

    p: NamedTuple
    q: jax.Array
    counts: jax.Array
    radii: jax.Array
    disk: jax.Array


def fire(
    engine: str, s: jax.Array, neighbors: Any, given: EngineInput, status0: int | jax.Array, **attrs
) -> Sequence[jax.Array]:
    """One FIRE relaxation of a scene in the compiled engine; see ``fire.h``.

    Args:
      engine: the scene's engine, the name of its ``physics/<engine>.cc``.
      s: (N, 2) fractional positions.
      neighbors: the :class:`jaxcreep.disks.Neighbors` (its jax-md list ``nbrs``, with
        ``idx`` (2, M) and reference positions (N, 2); ``box_ref`` (2, 2), the box of
        its last build; ``reach`` (N,)). The engine rebuilds them in place when the
        rebuild test asks.
      given: the scene's parameters, extra coordinates, counts, contact radii and
        per-disk data (:class:`EngineInput`).
      status0: int32; nonzero evaluates the start and takes no step.
      attrs: static Python numbers: ``max_steps``, ``r_int``, ``cutoff``, FIRE's
        constants and the status bits ``nan_bit``, ``flowing_bit``,
        ``overflow_bit``, ``escaped_bit`` (ints as int64, the rest float64).

    Returns:
      (s, q, counts, idx, reference positions, box_ref, info (I,), steps, status,
      builds) where I is ``attrs["info_size"]``. Under ``vmap`` one call serves the
      batch, its replicas spread over XLA's intra-op threads. It has no derivative.
    """
    p, q, counts, radii, disk = given
    nbrs, box_ref, reach = neighbors.nbrs, neighbors.box_ref, neighbors.reach
    _loaded()
    dtype = s.dtype
    idx, ref = nbrs.idx, nbrs.reference_position
    name = f"Fire_{engine}_" + _DTYPES[(dtype.name, idx.dtype.name)]
    info_size = attrs.pop("info_size")
    floats = (q, ref, box_ref, reach, radii, disk)
    q, ref, box_ref, reach, radii, disk = (jnp.asarray(a).astype(dtype) for a in floats)
    counts = jnp.asarray(counts).astype(jnp.int32)
    like = (s, q, counts, idx, ref, box_ref)
    out = tuple(jax.ShapeDtypeStruct(a.shape, a.dtype) for a in like)
    out += (jax.ShapeDtypeStruct((info_size,), dtype),)
    out += tuple(jax.ShapeDtypeStruct((), jnp.int32) for _ in range(3))
    aliases = {k: k for k in range(6)}
    call = jax.ffi.ffi_call(name, out, vmap_method="broadcast_all", input_output_aliases=aliases)
    values = jnp.stack([jnp.asarray(v).astype(dtype) for v in p])
    status0 = jnp.asarray(status0).astype(jnp.int32)
    attrs = {k: np.int64(v) if isinstance(v, int) else np.float64(v) for k, v in attrs.items()}
    return call(
        s,
        q,
        counts,
        idx,
        ref,
        box_ref,
        reach,
        radii,
        disk,
        values,
        status0,
        param_names=",".join(type(p)._fields),
        **attrs,
    )
