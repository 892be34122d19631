"""Shape keys on the face's surface mesh, derived from the face (bpy <-> numpy only; the surfaces
come from face_sync.py's evaluation).

Derived keys are listed in face.tsplinemm.managed_keys with the CRC-32 of the coordinates the
add-on last wrote into them:

  Basis    the reference key: the neutral identity (cage - expression part - expression detail)
  Scan     the face as it is (the cage: the fitted expression)                  relative to Basis
  <name>   one per expression key in the face's naming style (key_names.py; ARKit by default:
           Apple's 52, browInnerUp / cheekPuff = both ICT halves at once, tongueOut empty):
           its modes on the neutral                                            relative to Basis
  Mean, Identity, Expression   (optional "parts") the model's mean face (relative to Basis), the
           neutral identity and the mean face plus the face's expression, both relative to Mean:
           their offsets are exactly the identity-only and the expression-only part of the face.

The rule: while "Keys Follow the Face" is on, every cage edit, slider change and fit rewrites the
derived keys from the face. Keys of your own are kept and move with the Basis, so their offsets
from it stay the same. A derived key whose coordinates differ from what the add-on wrote (edited
by hand) is never overwritten: it is marked edited and from then on treated like your own keys; a
hand-edited Basis switches "Keys Follow the Face" off (nothing is rewritten until you export
again). Export Shape Keys refuses to overwrite edited keys unless asked to.
"""
import zlib

import numpy as np

from . import key_names

BASIS, SCAN = "Basis", "Scan"
MEAN, IDENTITY, EXPRESSION = "Mean", "Identity", "Expression"
PARTS = (MEAN, IDENTITY, EXPRESSION)


class ShapeKeyError(RuntimeError):
    """A user-facing problem with the surface's shape keys."""


def crc(values32):
    return format(zlib.crc32(memoryview(np.ascontiguousarray(values32, np.float32))), "08x")


def read(block, n):
    out = np.empty(n * 3, np.float32)
    block.data.foreach_get("co", out)
    return out


def _write(block, values32):
    block.data.foreach_set("co", values32)


def has_derived(face):
    return len(face.tsplinemm.managed_keys) > 0 and face.data.shape_keys is not None


def derived_names(entry, parts, style="ARKIT"):
    expression_keys = [name for name, _ in key_names.keys(tuple(entry.expression_names), style)]
    return [BASIS, SCAN, *expression_keys, *(PARTS if parts else ())]


def expression_key_names(face):
    """The derived keys that are expression keys (not Basis, Scan or the parts)."""
    return [item.name for item in face.tsplinemm.managed_keys if item.name not in (BASIS, SCAN, *PARTS)]


def has_parts(face):
    return any(item.name == MEAN for item in face.tsplinemm.managed_keys)


def target(entry, name, neutral, current):
    """(coordinates (V*3,) float32, relative key name) of a derived key; neutral and current are
    the evaluated (V, 3) surfaces of the neutral identity and of the face as it is."""
    if name == BASIS:
        values, relative = neutral, None
    elif name == SCAN:
        values, relative = current, BASIS
    elif name == MEAN:
        values, relative = entry.mean_surface, BASIS
    elif name == IDENTITY:
        values, relative = neutral, MEAN
    elif name == EXPRESSION:
        values, relative = entry.mean_surface + (current - neutral), MEAN
    else:
        values, relative = neutral + entry.key_surface(name), BASIS
    return np.ascontiguousarray(values, np.float32).reshape(-1), relative


def _shift(blocks, names, delta, n):
    """Adds delta (V*3,) to the keys called names (keeps their offsets from a moved Basis)."""
    for name in names:
        block = blocks[name]
        _write(block, (read(block, n).astype(np.float64) + delta).astype(np.float32))


def _set_vertices(mesh, values32):
    mesh.vertices.foreach_set("co", values32)
    mesh.update()


def write_plain(face, surface):
    """Surface of a face without derived keys: the vertices (and the reference key, if the user
    made keys: those move with it)."""
    mesh = face.data
    values = np.ascontiguousarray(surface, np.float32).reshape(-1)
    keys = mesh.shape_keys
    if keys is not None and keys.reference_key is not None:
        n = len(mesh.vertices)
        ref = keys.reference_key
        old = read(ref, n)
        delta = values.astype(np.float64) - old
        if np.any(delta):
            _shift(keys.key_blocks, [b.name for b in keys.key_blocks if b != ref], delta, n)
        _write(ref, values)
    _set_vertices(mesh, values)


def shows(block):
    """A key that changes what the surface looks like now (weight not 0, not muted)."""
    return block.value != 0.0 and not block.mute


def update(face, entry, neutral, current, full=True):
    """Rewrites the derived keys after checking that none was edited by hand; full=False: only
    those that show (Basis, Scan and the keys with a weight; each costs ~1.6 ms to check and
    write), the rest is left for a later full update. Returns notices (str) for the panel."""
    pg = face.tsplinemm
    mesh = face.data
    keys = mesh.shape_keys
    blocks = keys.key_blocks
    n = len(mesh.vertices)
    notices = []
    items = {item.name: item for item in pg.managed_keys}
    gone = [name for name in items if blocks.get(name) is None]
    for name in gone:  # deleted or renamed by the user: no longer derived
        pg.managed_keys.remove(pg.managed_keys.find(name))
        notices.append(f"shape key '{name}' was removed or renamed: it is no longer derived")
    items = {item.name: item for item in pg.managed_keys}
    ref = keys.reference_key
    if BASIS not in items or items[BASIS].edited or ref is None or ref.name != BASIS:
        pg.shape_keys_live = False
        return notices + ["the Basis shape key is no longer the add-on's: the keys are left as they are "
                          "(Export Shape Keys derives them again)"]
    check = [name for name, item in items.items()
             if not item.edited and (full or name in (BASIS, SCAN) or shows(blocks[name]))]
    data = {name: read(blocks[name], n) for name in check}
    edited = [name for name in check if crc(data[name]) != items[name].crc]
    if BASIS in edited:
        items[BASIS].edited = True
        pg.shape_keys_live = False
        return notices + ["the Basis shape key was edited by hand: Keys Follow the Face is off and no key "
                          "was changed (Export Shape Keys with Overwrite Edited Keys derives them again)"]
    for name in edited:
        items[name].edited = True
        notices.append(f"shape key '{name}' was edited by hand: it is kept as it is and moves with the Basis "
                       "like your own keys")
    writable = [name for name in check if name not in edited]
    basis_new, _ = target(entry, BASIS, neutral, current)
    delta = basis_new.astype(np.float64) - data[BASIS]
    if np.any(delta):
        own = [b.name for b in blocks if b.name not in items or items[b.name].edited]
        _shift(blocks, own, delta, n)
    for name in writable:
        values = basis_new if name == BASIS else target(entry, name, neutral, current)[0]
        _write(blocks[name], values)
        items[name].crc = crc(values)
    _set_vertices(mesh, basis_new)
    return notices


def edited_keys(face):
    """Derived keys changed outside the add-on (flagged, or with data that lost its CRC)."""
    keys = face.data.shape_keys
    if keys is None:
        return []
    n = len(face.data.vertices)
    out = []
    for item in face.tsplinemm.managed_keys:
        block = keys.key_blocks.get(item.name)
        if block is not None and (item.edited or crc(read(block, n)) != item.crc):
            out.append(item.name)
    return out


def export(face, entry, neutral, current, parts=False, overwrite_edited=False, scan_value=1.0, style="ARKIT"):
    """Creates or re-derives the derived keys on the surface (see the module doc), expression keys
    named in `style`. Keys of your own are kept with their offsets. Returns the number of derived
    keys."""
    pg = face.tsplinemm
    mesh = face.data
    n = len(mesh.vertices)
    names = derived_names(entry, parts, style)
    if len(set(names)) != len(names):
        raise ShapeKeyError("the model has an expression named like one of the keys Basis, Scan, Mean, "
                            "Identity or Expression")
    items = {item.name: item for item in pg.managed_keys}
    keys = mesh.shape_keys
    if keys is not None:
        blocks = keys.key_blocks
        ref = keys.reference_key
        edited = edited_keys(face)
        if edited and not overwrite_edited:
            raise ShapeKeyError("shape keys edited by hand: " + ", ".join(f"'{e}'" for e in edited[:6]) +
                                (" ..." if len(edited) > 6 else "") + "; rename them to keep them, or export "
                                "with Overwrite Edited Keys")
        clashes = [b.name for b in blocks if b.name in names and b.name not in items and b != ref]
        if clashes:
            raise ShapeKeyError("the surface has shape keys the add-on did not make: " +
                                ", ".join(f"'{c}'" for c in clashes[:6]) + "; rename or remove them first")
        basis_old = read(ref, n)
        ref.name = BASIS
    else:
        basis_old = np.empty(n * 3, np.float32)
        mesh.vertices.foreach_get("co", basis_old)
        face.shape_key_add(name=BASIS, from_mix=False)
        keys = mesh.shape_keys
        blocks = keys.key_blocks
    keys.use_relative = True
    for name in [name for name in items if name not in names and blocks.get(name) is not None]:
        face.shape_key_remove(blocks[name])  # parts no longer wanted
    values = {}
    for name in names:
        block = blocks.get(name)
        if block is None:
            block = face.shape_key_add(name=name, from_mix=False)
            if block.name != name:
                raise ShapeKeyError(f"could not name a shape key '{name}' (got '{block.name}')")
            block.value = 0.0
        values[name], relative = target(entry, name, neutral, current)
        if relative is not None:
            block.relative_key = blocks[relative]
    basis_new = values[BASIS]
    own = [b.name for b in blocks if b.name not in values]
    delta = basis_new.astype(np.float64) - basis_old
    if own and np.any(delta):
        _shift(blocks, own, delta, n)
    pg.managed_keys.clear()
    for name in names:
        _write(blocks[name], values[name])
        item = pg.managed_keys.add()
        item.name = name
        item.crc = crc(values[name])
    blocks[SCAN].value = scan_value
    pg.shape_keys_live = True
    pg.shape_key_notice = ""
    _set_vertices(mesh, basis_new)
    return len(names)


def remove(face):
    """Removes the derived keys (edited ones stay, as your own keys); with no other key left the
    surface has no shape keys at all. Returns the number removed."""
    pg = face.tsplinemm
    keys = face.data.shape_keys
    removed = 0
    if keys is not None:
        edited = set(edited_keys(face))
        for item in list(pg.managed_keys):
            block = keys.key_blocks.get(item.name)
            if block is not None and item.name not in edited and block != keys.reference_key:
                face.shape_key_remove(block)
                removed += 1
        keys = face.data.shape_keys
        if keys is not None and len(keys.key_blocks) == 1:
            face.shape_key_clear()
            removed += 1
    pg.managed_keys.clear()
    pg.shape_key_notice = ""
    pg.shape_keys_live = True
    return removed


def snapshot(face):
    """Every key's coordinates and settings and the derived-key bookkeeping (restore())."""
    pg = face.tsplinemm
    keys = face.data.shape_keys
    n = len(face.data.vertices)
    blocks = []
    if keys is not None:
        for b in keys.key_blocks:
            blocks.append((b.name, read(b, n), b.value, b.relative_key.name, b.mute, b.slider_min, b.slider_max))
    return {"blocks": blocks, "managed": [(i.name, i.crc, i.edited) for i in pg.managed_keys],
            "live": pg.shape_keys_live, "notice": pg.shape_key_notice}


def restore(face, snap):
    pg = face.tsplinemm
    keys = face.data.shape_keys
    if keys is not None:
        for name, data, value, relative, mute, smin, smax in snap["blocks"]:
            b = keys.key_blocks.get(name)
            if b is None:
                continue
            _write(b, data)
            b.slider_min, b.slider_max = smin, smax
            b.value, b.mute = value, mute
            if keys.key_blocks.get(relative) is not None:
                b.relative_key = keys.key_blocks[relative]
        ref = keys.reference_key
        face.data.vertices.foreach_set("co", read(ref, len(face.data.vertices)))
        face.data.update()
    pg.managed_keys.clear()
    for name, value, edited in snap["managed"]:
        item = pg.managed_keys.add()
        item.name, item.crc, item.edited = name, value, edited
    pg.shape_keys_live = snap["live"]
    pg.shape_key_notice = snap["notice"]


# --------------------------------------------------------------------------------------------
# Naming styles


def keys_style(face, entry):
    """The naming style of the face's derived expression keys (None: no such keys, or a mix)."""
    names = [n for n in expression_key_names(face) if not face.tsplinemm.managed_keys[n].edited]
    return key_names.style_of_names(entry.expression_names, names) if names else None


def needs_rename(face, entry, style):
    """True when a derived expression key (not edited by hand) is not named in `style`."""
    wanted = {name for name, _ in key_names.keys(tuple(entry.expression_names), style)}
    pg = face.tsplinemm
    return any(n not in wanted for n in expression_key_names(face) if not pg.managed_keys[n].edited)


def _fcurve(keys, name):
    action = keys.animation_data.action if keys.animation_data is not None else None
    if action is None:
        return None, None
    return action, action.fcurves.find(f'key_blocks["{name}"].value')


def _animation(keys, name):
    """What drives a key's value: its keyframes (frame, value) or its plain value."""
    _, curve = _fcurve(keys, name)
    if curve is None:
        return ("value", round(keys.key_blocks[name].value, 6))
    co = np.empty(len(curve.keyframe_points) * 2, np.float32)
    curve.keyframe_points.foreach_get("co", co)
    return ("keys", tuple(np.round(co, 6)))


def rename(face, entry, style, neutral, current):
    """Renames the derived expression keys to `style` in place: keyframes follow the names (Blender
    renames their fcurves). An ICT half pair becomes one ARKit key (refused when the halves are
    animated differently, nothing changed); an ARKit key of both halves becomes the two halves,
    both with its animation; an animated tongueOut has no ICT key and is refused. Keys edited by
    hand are the user's and keep their names. Keys the style adds (tongueOut) are made, and the
    keys whose shape changed are derived again from neutral / current (evaluated surfaces).
    Returns the number renamed."""
    pg = face.tsplinemm
    keys = face.data.shape_keys
    if keys is None or not len(pg.managed_keys):
        return 0
    blocks = keys.key_blocks
    old = [n for n in expression_key_names(face) if not pg.managed_keys[n].edited and blocks.get(n) is not None]
    new = key_names.keys(tuple(entry.expression_names), style)
    by_indices = {}
    for name in old:
        by_indices.setdefault(frozenset(entry.key_expressions(name)), []).append(name)
    plan, copies, drops = {}, [], []  # old -> new name; (source, new name); old names removed
    for name, indices in new:
        wanted = frozenset(indices)
        if wanted in by_indices:
            plan[by_indices[wanted][0]] = name
            continue
        parts = [by_indices[frozenset([i])][0] for i in indices if frozenset([i]) in by_indices]
        if indices and len(parts) == len(indices):  # halves -> one key
            if len({_animation(keys, p) for p in parts}) > 1:
                raise ShapeKeyError(f"'{parts[0]}' and '{parts[1]}' are animated differently; ARKit's '{name}' "
                                    "moves both halves at once: give them the same keyframes first")
            plan[parts[0]] = name
            drops.extend(parts[1:])
            continue
        whole = [n for n in old if len(entry.key_expressions(n)) > 1 and wanted <= frozenset(entry.key_expressions(n))]
        if whole:  # one key -> halves
            if whole[0] in plan:
                copies.append((plan[whole[0]], name))
            else:
                plan[whole[0]] = name
    for name in old:
        if name not in plan and name not in drops:
            if _animation(keys, name) != ("value", 0.0):
                raise ShapeKeyError(f"'{name}' is animated or set but the {style.lower()} names have no key for it "
                                    "(ICT-FaceKit has no tongue-out shape): remove its keyframes first")
            drops.append(name)
    managed = {item.name for item in pg.managed_keys}
    clashes = [n for n, _ in new if blocks.get(n) is not None and n not in managed]
    if clashes:
        raise ShapeKeyError("the surface has shape keys the add-on did not make: " +
                            ", ".join(f"'{c}'" for c in sorted(clashes)[:6]) + "; rename or remove them first")
    # Two passes, so a name freed by one rename can be taken by another.
    temporary = {}
    for k, (src, dst) in enumerate(plan.items()):
        if src != dst:
            blocks[src].name = temporary[src] = f"__tsplinemm_rename_{k}"
    for src, dst in plan.items():
        if src in temporary:
            blocks[temporary[src]].name = dst
    for src, dst in copies:
        block = blocks.get(dst) or face.shape_key_add(name=dst, from_mix=False)
        block.value = blocks[src].value
        action, curve = _fcurve(keys, src)
        if curve is not None:
            copy = action.fcurves.new(f'key_blocks["{dst}"].value')
            copy.keyframe_points.add(len(curve.keyframe_points))
            co = np.empty(len(curve.keyframe_points) * 2, np.float32)
            curve.keyframe_points.foreach_get("co", co)
            copy.keyframe_points.foreach_set("co", co)
            copy.update()
    for name in drops:
        action, curve = _fcurve(keys, name)
        if curve is not None:
            action.fcurves.remove(curve)
        face.shape_key_remove(blocks[name])
    for item in list(pg.managed_keys):
        if item.name in plan:
            item.name = plan[item.name]
        elif item.name in drops:
            pg.managed_keys.remove(pg.managed_keys.find(item.name))
    new_names = {name for name, _ in new}
    for item in list(pg.managed_keys):  # edited keys no name of the style has: the user's now
        if item.edited and item.name not in (BASIS, SCAN, *PARTS) and item.name not in new_names:
            pg.managed_keys.remove(pg.managed_keys.find(item.name))
    n = len(face.data.vertices)
    for name, _ in new:
        block = blocks.get(name)
        if block is None:
            block = face.shape_key_add(name=name, from_mix=False)
            block.value = 0.0
        item = pg.managed_keys.get(name)
        if item is None:
            item = pg.managed_keys.add()
            item.name = name
        elif item.edited:
            continue
        values, relative = target(entry, name, neutral, current)
        block.relative_key = blocks[relative]
        if item.crc != crc(values) or crc(read(block, n)) != item.crc:
            _write(block, values)
            item.crc = crc(values)
    return sum(1 for src, dst in plan.items() if src != dst)
