"""Smoke test of the public API: what the README and notebooks use exists and works."""

import numpy as np

import jaxcreep


def test_public_api_round_trip(small, tmp_path):
    scene, packing, state, nb = small
    assert isinstance(scene, jaxcreep.Homogeneous) and isinstance(scene, jaxcreep.Scene)
    params = scene.make_params(sigma=0.003, delta=0.05)
    state, nb, info, steps, status = jaxcreep.relax_state(scene, state, packing, params, nb)
    assert status == jaxcreep.Status.OK and jaxcreep.describe(status) == "converged"
    _, _, status, rec = jaxcreep.run_cycles(scene, state, nb, packing, params, 1)
    assert isinstance(rec, scene.Record) and rec.strain.shape == (1,)
    assert np.isfinite(np.asarray(rec.strain)).all()
    assert jaxcreep.__version__
    assert set(jaxcreep.SCENES) == {"homogeneous", "layered"}
    for name in jaxcreep.__all__:
        getattr(jaxcreep, name)


def test_plot_writes_a_png(tmp_path, run_kwargs):
    out = tmp_path / "r.h5"
    jaxcreep.run(out=out, **dict(run_kwargs, cycles=2))
    from jaxcreep.cli import main

    png = tmp_path / "r.png"
    assert main(["plot", str(out), "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_scene_missing_a_class_attribute_fails_where_it_is_defined():
    """A Scene subclass that leaves out one of the class attributes the interface lists is
    refused at its definition, naming it; with all of them it is accepted."""
    import pytest

    from jaxcreep.scene import Scene
    from jaxcreep.scenes.homogeneous import Homogeneous

    names = [k for k, v in Scene.__annotations__.items() if "ClassVar" in str(v)]
    attrs = {k: getattr(Homogeneous, k) for k in names}
    type("Complete", (Scene,), dict(attrs))
    del attrs["grid_names"]
    with pytest.raises(TypeError, match=r"does not set the class attribute\(s\) grid_names "):
        type("NoGrid", (Scene,), attrs)


def test_a_scene_whose_defaults_miss_a_field_fails_where_it_is_defined():
    """DEFAULTS must hold one value per Params field, in their order: a scene breaking it is
    refused at its definition."""
    import pytest

    from jaxcreep.scene import Scene
    from jaxcreep.scenes.homogeneous import Homogeneous

    names = [k for k, v in Scene.__annotations__.items() if "ClassVar" in str(v)]
    attrs = {k: getattr(Homogeneous, k) for k in names}
    reordered = dict(reversed(list(Homogeneous.DEFAULTS.items())))
    with pytest.raises(TypeError, match="DEFAULTS names .* but its Params has"):
        type("Reordered", (Scene,), dict(attrs, DEFAULTS=reordered))


def test_views_are_checked_and_name_what_is_missing():
    """A scene's views module (help lines, command-line defaults, report, frame, figure) is
    checked when first loaded: a HELP without a Params, Setup or structure field's line, or
    a module without ``figure``, is refused with the name; a scene without views refuses the
    command line's use of it."""
    import types

    import pytest

    from jaxcreep.scene import check_views, views_of
    from jaxcreep.scenes import SCENES
    from jaxcreep.scenes.homogeneous import Homogeneous

    for cls in SCENES.values():
        views_of(cls)  # both scenes' modules pass
    real = views_of(Homogeneous)
    entries = {
        k: getattr(real, k)
        for k in ("SUMMARY", "HELP", "CLI_DEFAULTS", "report", "frame", "figure", "FLOW_HINT")
    }
    for field in ("sigma", "packing_fraction", "direction"):  # Params, Setup, structure
        lines = {k: v for k, v in real.HELP.items() if k != field}
        with pytest.raises(TypeError, match=f"HELP has no line for {field}"):
            check_views(Homogeneous, types.SimpleNamespace(**dict(entries, HELP=lines)))
    no_figure = {k: v for k, v in entries.items() if k != "figure"}
    with pytest.raises(TypeError, match="lack.* figure"):
        check_views(Homogeneous, types.SimpleNamespace(**no_figure))
    no_sweep = dict(entries, CLI_DEFAULTS=dict(run=real.CLI_DEFAULTS["run"]))
    with pytest.raises(TypeError, match="CLI_DEFAULTS has no dict sweep"):
        check_views(Homogeneous, types.SimpleNamespace(**no_sweep))
    bare = type("NoViews", (Homogeneous,), dict(views=None, name="noviews"))
    with pytest.raises(ValueError, match="declares no views"):
        views_of(bare)


def test_a_scene_lacking_a_field_the_shared_code_reads_fails_where_it_is_defined():
    """Each NamedTuple class of a scene carries the fields of ``REQUIRED_FIELDS``: a State
    without ``s`` is refused at the scene's definition, naming it."""
    from typing import NamedTuple

    import pytest

    from jaxcreep.scene import REQUIRED_FIELDS, Scene
    from jaxcreep.scenes.homogeneous import Homogeneous

    class Bare(NamedTuple):
        x: float

    assert REQUIRED_FIELDS["State"] == ("s",)
    names = [k for k, v in Scene.__annotations__.items() if "ClassVar" in str(v)]
    attrs = {k: getattr(Homogeneous, k) for k in names}
    with pytest.raises(TypeError, match="its State has no field s "):
        type("NoPositions", (Scene,), dict(attrs, State=Bare))
