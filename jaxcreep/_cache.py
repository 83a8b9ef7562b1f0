"""The package's cache folder and the digest of its sources (no JAX import: the command
line reads both before it decides whether to start JAX)."""

from __future__ import annotations

import functools
import hashlib
import os
import tempfile
from pathlib import Path


def cache_dir() -> Path:
    """``$JAXCREEP_CACHE`` (default ``~/.cache/jaxcreep``; the temporary directory for a
    read-only home), made if missing: the compiled kernels and the command line's parsers."""
    cache = Path(os.environ.get("JAXCREEP_CACHE", Path.home() / ".cache" / "jaxcreep"))
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only home
        cache = Path(tempfile.gettempdir()) / f"jaxcreep-{os.getuid()}"
        cache.mkdir(parents=True, exist_ok=True)
    return cache


@functools.cache
def sources_digest() -> str:
    """A digest (16 hex digits) of the package's Python sources."""
    root = Path(__file__).parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]
