"""Helpers shared by the add-on tests that run inside Blender (test_addon*.py; fixtures are in
bl_fixtures.py, loaded by conftest.py)."""
import importlib
import os
import sys

import bpy
import numpy as np
from mathutils import Matrix

ADDON = "tsplinemm_blender"
ADDON_DIR = os.environ.get("TSPLINEMM_TEST_ADDON_DIR", "")
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(REPO, "tests", "fit"))  # synthetic.py

import synthetic as syn  # noqa: E402

SU = ("A", "B1", "B2", "C", "D1", "D2", "E", "F", "G")
TO_Z_UP = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # ICT (Y up, looking +Z) -> Blender (Z up, -Y)


def sub(name):
    """A submodule of the installed add-on (looked up afresh: tests re-register the add-on)."""
    return importlib.import_module(f"{ADDON}.{name}")


def add_face():
    assert bpy.ops.tsplinemm.add_face() == {"FINISHED"}
    face = bpy.context.active_object
    return face, face.tsplinemm.cage


def posed_face(model, seed):
    """A new face with random identity (α ~ N(0, 0.5²)) and expression (β ~ U(0, 0.4)) coefficients
    per shape unit. Returns (face, cage, α, β)."""
    face, cage = add_face()
    rng = np.random.default_rng(seed)
    alpha = rng.normal(size=(len(model.identity_names), 9)) * 0.5
    beta = rng.uniform(0, 0.4, size=(len(model.expression_names), 9))
    sub("face_actions").set_coefficients(face, alpha, beta)
    return face, cage, alpha, beta


def coords(obj):
    return sub("mesh_data").coords(obj.data)


def world(obj):
    return sub("mesh_data").world_coords(obj)


def select_only(*objs, active=None):
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    for o in objs:
        o.select_set(True)
    bpy.context.view_layer.objects.active = active or objs[0]


def mesh_object(name, vertices, faces=None, matrix=None):
    mesh_data = sub("mesh_data")
    if faces is None or len(faces) == 0:
        mesh = bpy.data.meshes.new(name)
        mesh.vertices.add(len(vertices))
        mesh.vertices.foreach_set("co", np.asarray(vertices, np.float32).ravel())
        mesh.update()
    else:
        quads = np.column_stack([faces, -np.ones(len(faces), int)])
        mesh = mesh_data.new_polygon_mesh(name, vertices, quads)
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    if matrix is not None:
        obj.matrix_world = matrix
    return obj


def fingerprint(obj):
    """Every array of a mesh object, for byte-for-byte comparisons."""
    me = obj.data
    out = {"matrix": np.array(obj.matrix_world).tobytes(), "names": (obj.name, me.name),
           "attributes": sorted((a.name, a.domain, a.data_type) for a in me.attributes)}
    for coll, field, width in ((me.vertices, "co", 3), (me.edges, "vertices", 2), (me.loops, "vertex_index", 1),
                               (me.polygons, "loop_start", 1), (me.polygons, "loop_total", 1)):
        dtype = np.float32 if field == "co" else np.int32
        arr = np.empty(len(coll) * width, dtype)
        coll.foreach_get(field, arr)
        out[f"{field}{len(out)}"] = arr.tobytes()
    return out


def scan_object(scan_data, name="Scan"):
    return mesh_object(name, scan_data["local"], scan_data["faces"], Matrix(scan_data["matrix"].tolist()))


def score(tsm, facekit, fitted, scan_data):
    return syn.scores(tsm, fitted, scan_data["truth"], scan_data["truth_faces"], syn.face_triangles(facekit),
                      scan_data["eye"])


def place_clicked_landmarks(face, scan_data):
    """Landmark empties at the synthetic clicks (as a user would place them)."""
    coll = bpy.data.collections.new("clicks")
    bpy.context.scene.collection.children.link(coll)
    for i, p in zip(scan_data["landmark_indices"], scan_data["landmarks"]):
        e = bpy.data.objects.new(f"LM{i}", None)
        coll.objects.link(e)
        e.location = p
        e.tsplinemm.role = "LANDMARK"
        e.tsplinemm.landmark_index = int(i)
        e.tsplinemm.face = face
    face.tsplinemm.landmarks = coll
    bpy.context.view_layer.update()


def keys_state(obj):
    """(name, coordinates bytes, value, relative key, mute) of every shape key of a mesh object."""
    keys = obj.data.shape_keys
    if keys is None:
        return []
    out = []
    for k in keys.key_blocks:
        arr = np.empty(len(obj.data.vertices) * 3, np.float32)
        k.data.foreach_get("co", arr)
        out.append((k.name, arr.tobytes(), k.value, k.relative_key.name, k.mute))
    return out


def key_coords(obj, name):
    arr = np.empty(len(obj.data.vertices) * 3, np.float32)
    obj.data.shape_keys.key_blocks[name].data.foreach_get("co", arr)
    return arr.reshape(-1, 3).astype(np.float64)


def evaluated_coords(obj):
    """Vertex positions after shape keys and modifiers (what the viewport and renders show)."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(depsgraph)
    mesh = ev.to_mesh()
    try:
        arr = np.empty(len(mesh.vertices) * 3, np.float32)
        mesh.vertices.foreach_get("co", arr)
    finally:
        ev.to_mesh_clear()
    return arr.reshape(-1, 3).astype(np.float64)


def face_state(face):
    """Everything of a face that an operator may change, for exact comparisons."""
    pg = face.tsplinemm
    state = {"surface": coords(face), "cage": coords(pg.cage), "matrix": np.array(face.matrix_world),
             "attributes": sorted(a.name for a in face.data.attributes),
             "cage_attributes": sorted(a.name for a in pg.cage.data.attributes),
             "keys": keys_state(face), "managed": [(m.name, m.crc, m.edited) for m in pg.managed_keys],
             "keys_live": pg.shape_keys_live, "fit_summary": pg.fit_summary,
             "groups": [g.name for g in face.vertex_groups], "cage_groups": [g.name for g in pg.cage.vertex_groups]}
    detail = sub("mesh_data").point_attribute(pg.cage.data, "tsm_expression_detail")
    state["detail"] = detail if detail is not None else np.zeros(0)
    for name in ("identity", "expression"):
        c = getattr(pg, name)
        v = np.empty(len(c), np.float32)
        u = np.empty(len(c) * 9, np.float32)
        c.foreach_get("value", v)
        c.foreach_get("units", u)
        state[name] = (v, u)
    return state


def assert_same_state(a, b):
    for key in a:
        if isinstance(a[key], tuple):
            for x, y in zip(a[key], b[key]):
                np.testing.assert_array_equal(x, y, err_msg=key)
        elif isinstance(a[key], np.ndarray):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        else:
            assert a[key] == b[key], key


# UI drawing (background mode draws nothing, so panels are drawn into a recording layout that
# checks every property, operator, operator property and icon name against Blender's RNA).

ICONS = set(bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items.keys())


class _OperatorProps:
    def __init__(self, rna):
        object.__setattr__(self, "_rna", rna)

    def __setattr__(self, name, value):
        assert name in self._rna.properties, f"operator has no property {name}"


class RecordingLayout:
    def __init__(self, log):
        self.log = log
        self.alert = False
        self.enabled = True
        self.active = True

    def _child(self, *args, **kwargs):
        return RecordingLayout(self.log)

    row = column = box = split = grid_flow = column_flow = _child

    def _icon(self, icon):
        assert icon in ICONS, f"unknown icon {icon}"

    def label(self, text="", icon="NONE", **kwargs):
        self._icon(icon)
        self.log.append(("label", text))

    def separator(self, **kwargs):
        pass

    def prop(self, data, prop, text=None, icon="NONE", index=-1, **kwargs):
        self._icon(icon)
        assert prop in data.bl_rna.properties, f"{data} has no property {prop}"
        self.log.append(("prop", prop))
        self.log.append(("text", text if text is not None else data.bl_rna.properties[prop].name))

    def operator(self, idname, text=None, icon="NONE", **kwargs):
        self._icon(icon)
        module, name = idname.split(".")
        op = getattr(getattr(bpy.ops, module), name)
        self.log.append(("operator", idname))
        self.log.append(("text", text if text is not None else op.get_rna_type().name))
        return _OperatorProps(op.get_rna_type())

    def operator_menu_enum(self, idname, prop, text=None, icon="NONE", **kwargs):
        props = self.operator(idname, text=text, icon=icon)
        module, name = idname.split(".")
        assert prop in getattr(getattr(bpy.ops, module), name).get_rna_type().properties, prop

    def template_list(self, listtype, list_id, dataptr, propname, active_dataptr, active_propname, **kwargs):
        assert hasattr(bpy.types, listtype), listtype
        assert propname in dataptr.bl_rna.properties and active_propname in active_dataptr.bl_rna.properties
        self.log.append(("list", propname))


def draw(cls, context=None):
    log = []
    self = type("PanelSelf", (), {})()
    self.layout = RecordingLayout(log)
    cls.draw(self, context or bpy.context)
    return log


def expression_keys(model, style="arkit"):
    """The names of a face's expression keys in a naming style (after Basis and Scan)."""
    return [k.name for k in sub("native").get().blendshape_keys(list(model.expression_names), style)]


def expression_key_modes(model, style="arkit"):
    """(key name, the model expressions in it) of a face's expression keys in a naming style."""
    return [(k.name, list(k.expressions))
            for k in sub("native").get().blendshape_keys(list(model.expression_names), style)]
