"""ARKit's 52 blend-shape names, the ICT-FaceKit expressions of each and the naming styles
(model/blendshape_names.h through the bindings)."""
import pytest

# Apple's ARFaceAnchor.BlendShapeLocation, in its documented order.
APPLE = ("eyeBlinkLeft eyeLookDownLeft eyeLookInLeft eyeLookOutLeft eyeLookUpLeft eyeSquintLeft eyeWideLeft "
         "eyeBlinkRight eyeLookDownRight eyeLookInRight eyeLookOutRight eyeLookUpRight eyeSquintRight eyeWideRight "
         "jawForward jawLeft jawRight jawOpen mouthClose mouthFunnel mouthPucker mouthLeft mouthRight "
         "mouthSmileLeft mouthSmileRight mouthFrownLeft mouthFrownRight mouthDimpleLeft mouthDimpleRight "
         "mouthStretchLeft mouthStretchRight mouthRollLower mouthRollUpper mouthShrugLower mouthShrugUpper "
         "mouthPressLeft mouthPressRight mouthLowerDownLeft mouthLowerDownRight mouthUpperUpLeft mouthUpperUpRight "
         "browDownLeft browDownRight browInnerUp browOuterUpLeft browOuterUpRight cheekPuff cheekSquintLeft "
         "cheekSquintRight noseSneerLeft noseSneerRight tongueOut").split()


@pytest.fixture(scope="module")
def ict_expressions(ict_dir):
    import json
    return json.loads((ict_dir / "vertex_indices.json").read_text())["expressions"]


def test_the_52_names_in_apples_order(tsm):
    assert list(tsm.ARKIT_NAMES) == APPLE and len(set(APPLE)) == 52


def test_every_ict_expression_of_the_model_has_its_arkit_shape(tsm, ict_expressions):
    # ICT-FaceKit's 53 fitting expressions make the 51 ARKit shapes other than tongueOut.
    assert len(ict_expressions) == 53
    sources = [s for name in APPLE for s in tsm.ict_sources(name)]
    assert sorted(sources) == sorted(ict_expressions)
    assert list(tsm.ict_sources("browInnerUp")) == ["browInnerUp_L", "browInnerUp_R"]
    assert list(tsm.ict_sources("cheekPuff")) == ["cheekPuff_L", "cheekPuff_R"]
    assert list(tsm.ict_sources("tongueOut")) == []
    assert list(tsm.ict_sources("eyeBlinkLeft")) == ["eyeBlink_L"]
    with pytest.raises(ValueError, match="not one of ARKit's 52"):
        tsm.ict_sources("EyeBlinkLeft")


def test_keys_of_the_full_model_in_each_style(tsm, ict_expressions):
    arkit = tsm.blendshape_keys(ict_expressions, "arkit")
    assert [k.name for k in arkit] == APPLE
    brow = arkit[APPLE.index("browInnerUp")]
    assert sorted(ict_expressions[e] for e in brow.expressions) == ["browInnerUp_L", "browInnerUp_R"]
    assert arkit[-1].name == "tongueOut" and list(arkit[-1].expressions) == []
    blink = arkit[0]
    assert [ict_expressions[e] for e in blink.expressions] == ["eyeBlink_L"]
    capital = tsm.blendshape_keys(ict_expressions, "capitalised")
    assert [k.name for k in capital] == [n[0].upper() + n[1:] for n in APPLE]
    assert [k.arkit for k in capital] == APPLE
    ict = tsm.blendshape_keys(ict_expressions, "ict")
    assert [k.name for k in ict] == list(ict_expressions)
    assert [list(k.expressions) for k in ict] == [[e] for e in range(53)]
    with pytest.raises(ValueError, match="unknown naming style 'ARKit'"):
        tsm.blendshape_keys(ict_expressions, "ARKit")


def test_a_partial_model_gets_the_shapes_it_makes_and_keeps_the_rest(tsm):
    names = ["jawOpen", "browInnerUp_L", "cheekRaiser_L", "mouthSmile_R", "eyeBlink_L"]
    keys = tsm.blendshape_keys(names, "arkit")
    # Apple's order; half a browInnerUp makes no ARKit key, and without the 51 others no tongueOut.
    assert [k.name for k in keys] == ["eyeBlinkLeft", "jawOpen", "mouthSmileRight", "browInnerUp_L",
                                      "cheekRaiser_L"]
    assert [k.arkit for k in keys] == ["eyeBlinkLeft", "jawOpen", "mouthSmileRight", "", ""]
    assert [list(k.expressions) for k in keys] == [[4], [0], [3], [1], [2]]


def test_labels_and_spellings(tsm):
    assert tsm.expression_label("eyeBlink_L", "arkit") == "eyeBlinkLeft"
    assert tsm.expression_label("eyeBlink_L", "capitalised") == "EyeBlinkLeft"
    assert tsm.expression_label("eyeBlink_L", "ict") == "eyeBlink_L"
    assert tsm.expression_label("browInnerUp_R", "arkit") == "browInnerUp (right half)"
    assert tsm.expression_label("cheekPuff_L", "capitalised") == "CheekPuff (left half)"
    assert tsm.expression_label("cheekRaiser_L", "arkit") == "cheekRaiser_L"
    for spelling in ("eyeBlinkLeft", "EyeBlinkLeft", "eyeBlink_L"):
        assert tuple(tsm.shape_of_name(spelling)) == ("eyeBlinkLeft", ["eyeBlink_L"])
    assert tuple(tsm.shape_of_name("BrowInnerUp")) == ("browInnerUp", ["browInnerUp_L", "browInnerUp_R"])
    assert tuple(tsm.shape_of_name("browInnerUp_L")) == ("", ["browInnerUp_L"])
    assert tuple(tsm.shape_of_name("TongueOut")) == ("tongueOut", [])
    # Case-sensitive per style.
    for wrong in ("eyeblinkleft", "EYEBLINKLEFT", "EyeBlink_L", "Basis", ""):
        assert tuple(tsm.shape_of_name(wrong)) == ("", [])
