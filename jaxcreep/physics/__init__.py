"""The scenes' physics: each scene's coordinates, parameters, compiled systems
(:class:`jaxcreep.relax.System`, with the C++ terms of ``<scene>.cc`` for the compiled
engine) and geometry, above the disks and boxes and below the solvers, which see them
through :class:`jaxcreep.scene.Scene`. The scenes themselves (:mod:`jaxcreep.scenes`) add
the preparation and the files' summary on top.
"""
