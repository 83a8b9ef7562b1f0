"""The scenes: each one a :class:`jaxcreep.scene.Scene`.

- :class:`~jaxcreep.scenes.homogeneous.Homogeneous`: a periodic Lees-Edwards box
  at fixed shear stress, breathing (observable: the strain increase per cycle).
- :class:`~jaxcreep.scenes.layered.Layered`: a slope on a wall under gravity,
  breathing near its surface (observable: the creep profile).
"""

from __future__ import annotations

from ..scene import plain_fields
from .homogeneous import Homogeneous
from .layered import Layered

#: Every scene by its name (the ``scene`` attribute of its files).
SCENES = {cls.name: cls for cls in (Homogeneous, Layered)}


def from_attrs(attrs: dict):
    """The scene (its structure) that wrote a file, from the file's root attributes.

    Raises:
      ValueError: for an unknown scene name.
    """
    name = attrs.get("scene")
    if name not in SCENES:
        raise ValueError(f"unknown scene {name!r} in the file; known: {sorted(SCENES)}")
    cls = SCENES[name]
    fields = plain_fields(cls)
    return cls(**{k: kind(attrs[k]) for k, kind in fields.items() if k in attrs})
