"""The C++ terms of each scene declare the parameters and info fields its Python side names
(checked at import); a mismatch on either side is refused, naming both lists."""

import pytest

from jaxcreep.native import terms
from jaxcreep.physics import homogeneous, layered


@pytest.mark.parametrize(
    "module, engine", [(homogeneous, "homogeneous"), (layered, "layered")], ids=["hom", "lay"]
)
def test_each_scene_declares_its_python_fields(module, engine):
    struct, names, info = terms.declared(engine)
    assert struct == names == module._Engine._fields
    assert info == module.Info._fields


@pytest.mark.parametrize(
    "edit, what",
    [
        (("T sigma, v0,", "T sigma, extra, v0,"), "Params struct"),
        (('"sigma,v0,', '"v0,sigma,'), "kParamNames"),
        (('"energy,sigma_m,', '"energy,'), "kInfoNames"),
    ],
)
def test_a_field_on_one_side_only_is_refused(edit, what):
    source = (terms._PHYSICS / "homogeneous.cc").read_text()
    assert edit[0] in source
    with pytest.raises(TypeError, match=f"the {what} of physics/homogeneous.cc"):
        terms.check(
            "homogeneous",
            homogeneous._Engine._fields,
            homogeneous.Info._fields,
            source.replace(*edit),
        )


def test_a_source_without_the_declarations_is_refused():
    with pytest.raises(ValueError, match="declares no struct Params, kParamNames, kInfoNames"):
        terms.declared("nothing", source="struct X {};")
