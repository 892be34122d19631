"""The names of a face's expression keys and sliders in its naming style (the native core's table,
model/blendshape_names.h): ARKit (default: 'eyeBlinkLeft', Apple's 52 with browInnerUp and
cheekPuff combined and an empty tongueOut), ICT-FaceKit ('eyeBlink_L') or capitalised
('EyeBlinkLeft'); and what a name of any style stands for (capture columns, keys of older files)."""
import functools

from . import native

STYLES = ("ARKIT", "ICT", "CAPITALISED")  # the face property's values; native: lower case


def native_style(style):
    return style.lower()


@functools.lru_cache(maxsize=64)
def keys(expression_names, style):
    """((key name, (expression indices...)), ...) of a model's expressions in a style (a tuple of
    names): the keys Export Shape Keys makes after Basis and Scan."""
    tsm = native.get()
    return tuple((k.name, tuple(k.expressions))
                 for k in tsm.blendshape_keys(list(expression_names), native_style(style)))


@functools.lru_cache(maxsize=64)
def labels(expression_names, style):
    """The β sliders' names in a style, one per model expression."""
    tsm = native.get()
    return tuple(tsm.expression_label(name, native_style(style)) for name in expression_names)


@functools.lru_cache(maxsize=4096)
def shape_of(name):
    """(ARKit name or '', frozenset of ICT-FaceKit expressions) a name of any style stands for;
    ('', frozenset()) for a name of none (case-sensitive per style)."""
    arkit, expressions = native.get().shape_of_name(name)
    return arkit, frozenset(expressions)


def same_shape(a, b):
    """True when two names of any style drive the same shape or share an expression (a half of
    browInnerUp in ICT names and the ARKit browInnerUp)."""
    (arkit_a, ex_a), (arkit_b, ex_b) = shape_of(a), shape_of(b)
    return bool(arkit_a and arkit_a == arkit_b) or bool(ex_a & ex_b)


def style_of_names(expression_names, names):
    """The style whose keys are exactly these derived expression key names, or None."""
    names = set(names)
    for style in STYLES:
        if {name for name, _ in keys(tuple(expression_names), style)} == names:
            return style
    return None
