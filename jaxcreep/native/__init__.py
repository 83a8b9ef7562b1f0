"""Compiled CPU kernels, called from XLA as FFI custom calls.

The pair kernel (``pairs.cc``: U, dU/ds and dU/dB on an ``OrderedSparse``
list in one pass over the slots) is compiled on first use with the system C++
compiler (``$CXX``, default ``g++``) into ``$JAXCREEP_CACHE`` (default
``~/.cache/jaxcreep``), keyed by the source, the jaxlib headers and the flags,
and registered with ``jax.ffi``. Without a compiler, on another backend, or
with ``JAXCREEP_NATIVE=0``, :func:`available` is False and
:func:`jaxcreep.disks.energy_and_gradients` uses its XLA version, which
computes the same numbers (tested to round-off).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import subprocess
import tempfile
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp

_SOURCE = Path(__file__).with_name("pairs.cc")
_FLAGS = ("-O3", "-std=c++17", "-shared", "-fPIC", "-ffp-contract=off", "-fno-math-errno")
_TARGETS = {
    ("float64", "int32"): "PairsF64I32",
    ("float64", "int64"): "PairsF64I64",
    ("float32", "int32"): "PairsF32I32",
    ("float32", "int64"): "PairsF32I64",
}


@functools.cache
def _library():
    if os.environ.get("JAXCREEP_NATIVE", "1") == "0":
        return None
    include = jax.ffi.include_dir()
    key = hashlib.sha256(
        _SOURCE.read_bytes() + " ".join((*_FLAGS, include, jax.__version__)).encode()
    ).hexdigest()[:16]
    cache = Path(os.environ.get("JAXCREEP_CACHE", Path.home() / ".cache" / "jaxcreep"))
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only home: build into the temporary directory instead
        cache = Path(tempfile.gettempdir()) / f"jaxcreep-{os.getuid()}"
        cache.mkdir(parents=True, exist_ok=True)
    lib = cache / f"pairs_{key}.so"
    if not lib.exists():
        tmp = lib.with_name(f"{lib.name}.{os.getpid()}.tmp")
        cmd = [os.environ.get("CXX", "g++"), *_FLAGS, "-I", include, str(_SOURCE), "-o", str(tmp)]
        try:
            subprocess.run(cmd, check=True, capture_output=True, text=True)
        except (OSError, subprocess.CalledProcessError) as e:
            detail = getattr(e, "stderr", "") or str(e)
            warnings.warn(
                f"jaxcreep: the native pair kernel was not built ({detail.strip()[-300:]}); "
                "using the XLA kernel",
                stacklevel=2,
            )
            return None
        os.replace(tmp, lib)  # atomic: concurrent processes see a whole library or none
    handle = ctypes.cdll.LoadLibrary(str(lib))
    for name in _TARGETS.values():
        jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(getattr(handle, name)), platform="cpu")
    return handle


def available(dtype, index_dtype) -> bool:
    """Whether the native kernel serves these dtypes on the default backend."""
    key = (jnp.dtype(dtype).name, jnp.dtype(index_dtype).name)
    return key in _TARGETS and jax.default_backend() == "cpu" and _library() is not None


def pairs(s, idx, box, radii, v0):
    """(U, dU/ds (N, 2), dU/dB (2, 2)) from the compiled kernel; see ``pairs.cc``.

    Args:
      s: (N, 2) fractional positions; idx: (2, M) OrderedSparse pairs (empty = N);
      box: (2, 2) upper-triangular box; radii: (N,); v0: energy scale.

    Under ``vmap`` the kernel runs once per replica (``vmap_method="sequential"``).
    It has no derivative: :func:`jaxcreep.disks.energy_and_gradients` supplies one.
    """
    name = _TARGETS[(s.dtype.name, idx.dtype.name)]
    out = (
        jax.ShapeDtypeStruct((), s.dtype),
        jax.ShapeDtypeStruct(s.shape, s.dtype),
        jax.ShapeDtypeStruct((2, 2), s.dtype),
    )
    call = jax.ffi.ffi_call(name, out, vmap_method="sequential")
    return call(s, idx, box.astype(s.dtype), radii.astype(s.dtype), jnp.asarray(v0, s.dtype))
