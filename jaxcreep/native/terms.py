"""What a scene's C++ terms declare, read from their source and checked against Python.

A scene's engine terms (``jaxcreep/physics/<name>.cc``, a ``Terms<T>`` for
``native/fire.h``) read their parameters as a struct of ``T`` in the order of its
fields and write an info vector named by ``kInfoNames``. The Python side names
the same things once, in the scene's ``_Engine`` and ``Info`` NamedTuples;
:func:`check` compares the two at the scene's import, so a field added on one
side only fails there, naming both lists, instead of being read at the wrong
offset. (The engine also compares ``kParamNames`` with the names passed at
every call.) Reading the source needs no compiler: the check runs on the XLA
path too.
"""

from __future__ import annotations

import re
from pathlib import Path

_PHYSICS = Path(__file__).resolve().parent.parent / "physics"


def declared(engine: str, source: str | None = None) -> tuple[tuple[str, ...], ...]:
    """The parameter struct's fields, ``kParamNames`` and ``kInfoNames`` of
    ``physics/<engine>.cc`` (or of the C++ text ``source``), each a tuple of names.

    Raises:
      ValueError: where the source does not declare one of the three.
    """
    text = (_PHYSICS / f"{engine}.cc").read_text() if source is None else source
    text = re.sub(r"//[^\n]*", "", text)
    struct = re.search(r"struct\s+Params\s*\{\s*T\s+([^;]*);\s*\}", text)
    found = {"struct Params": struct.group(1) if struct else None}
    for name in ("kParamNames", "kInfoNames"):
        m = re.search(rf"{name}\s*=\s*((?:\"[^\"]*\"\s*)+);", text)
        found[name] = "".join(re.findall(r"\"([^\"]*)\"", m.group(1))) if m else None
    missing = [k for k, v in found.items() if v is None]
    if missing:
        raise ValueError(f"physics/{engine}.cc declares no {', '.join(missing)}")
    return tuple(tuple(n.strip() for n in str(v).split(",") if n.strip()) for v in found.values())


def check(
    engine: str, params: tuple[str, ...], info: tuple[str, ...], source: str | None = None
) -> None:
    """That ``physics/<engine>.cc`` (or the C++ text ``source``) reads the parameters
    ``params`` and writes the info fields ``info``, in these orders.

    Raises:
      TypeError: naming the two lists that differ.
    """
    struct, param_names, info_names = declared(engine, source)
    for what, cc, py in (
        ("Params struct", struct, params),
        ("kParamNames", param_names, params),
        ("kInfoNames", info_names, info),
    ):
        if tuple(cc) != tuple(py):
            raise TypeError(
                f"the {what} of physics/{engine}.cc is ({', '.join(cc)}) but the Python side "
                f"names ({', '.join(py)}): the two must list the same fields in one order"
            )
