"""The whole head around a face: ICT-FaceKit's other 16 parts (head and neck, mouth socket, eye
sockets, gums and tongue, teeth, eyeballs, lacrimal fluid, eye blend, eye occlusion, eyelashes) as
one mesh object parented to the face, in ICT's topology and UV layout, one material slot per part.

What follows what (the native HeadRig, docs/whole_head.md):
  vertices / Basis   rig.whole_head(neutral face): the parts of the face's identity, meeting the
                     face exactly at the seam (the seam's vertices are copies of face vertices)
  Scan               rig.pose_head(..., the face as it is, the fitted β): the fitted expression
  <expression key>   Basis + the parts' own deltas of the key's expressions (jawOpen turns the
                     lower teeth, eyeLook* the eyeballs, eyeBlink closes the lids and the lashes)
Each of the head's keys is driven by the face's key of the same name (a driver), so sliders,
keyframes and capture playback on the face move the head too. The head's keys are derived: they are
rewritten from the face whenever it changes (edit the face, not the head).
"""
import bpy
import numpy as np

from . import mesh_data, native, shape_keys
from .shape_keys import BASIS, SCAN

UV_MAP = "UVMap"  # the name Blender gives a first UV map (what exporters and engines expect)
IRIS = "tsm_iris"  # per vertex: the eyeball's cosine from its front (the eye material's iris)


EYE_LOOKS = {side: tuple(f"eyeLook{d}{side}" for d in ("In", "Out", "Up", "Down")) for side in ("Left", "Right")}


def eye_look_turns(entry):
    """{ARKit eyeLook key: (yaw, pitch)}: how far the key at 1 turns its eyeball (radians, from the
    eyeball's rigid motion on the model's mean head; yaw about the up axis +Y, positive toward +X,
    the face's left; pitch about +X, positive downward); {} for a model without head parts."""
    topology = entry.head
    if topology is None:
        return {}
    rig, parts = topology.rig, topology.rig.parts
    whole = rig.whole_head(entry.mean_surface, model_to_face=native.get().Similarity(), with_expressions=False)
    begin = np.asarray(parts.vertex_begin)
    balls = [slice(begin[k], begin[k + 1]) for k, name in enumerate(parts.names) if name.startswith("eyeball")]
    turns = {}
    for name in EYE_LOOKS["Left"] + EYE_LOOKS["Right"]:
        try:
            expressions = entry.key_expressions(name)
        except KeyError:  # a model without that key
            continue
        delta = sum((rig.expression_delta(whole, i) for i in expressions), np.zeros((1, 3)))
        if not np.any(delta):
            continue
        ball = max(balls, key=lambda b: np.abs(delta[b]).max())  # the eyeball the key turns
        gaze = _rotation(whole.vertices[ball], whole.vertices[ball] + delta[ball]) @ (0.0, 0.0, 1.0)
        turns[name] = (float(np.arctan2(gaze[0], gaze[2])), float(np.arctan2(-gaze[1], np.hypot(gaze[0], gaze[2]))))
    return turns


def _rotation(before, after):
    """The rotation that best takes the points `before` to `after` about their centroids (Kabsch)."""
    u, _, vt = np.linalg.svd((before - before.mean(axis=0)).T @ (after - after.mean(axis=0)))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def head_object(face):
    """The face's head object, or None (no head, or it was deleted)."""
    head = face.tsplinemm.head
    if head is None or head.type != "MESH" or head.name not in bpy.data.objects:
        return None
    return head


def create(face, entry):
    """Adds the head object of a face (its parts at the mean head until the next sync)."""
    topology = entry.head
    if topology is None:
        raise ValueError("the model has no head parts (rebuild it with build-model)")
    name = face.name + "_head"
    mesh = mesh_data.new_polygon_mesh(name, topology.rig.parts.neutral[topology.rows], topology.faces)
    mesh_data.set_loop_uvs(mesh, UV_MAP, topology.loop_uvs)
    mesh_data.set_point_attribute(mesh, IRIS, topology.iris, kind="FLOAT")
    for part in topology.part_names:
        mesh.materials.append(_material(part))
    mesh_data.set_polygon_materials(mesh, topology.material_index)
    if not face.data.uv_layers and entry.face_loop_uvs is not None:
        mesh_data.set_loop_uvs(face.data, UV_MAP, entry.face_loop_uvs)  # a face made without them
    if not face.data.materials:
        face.data.materials.append(_material("face"))  # the same skin as the head's, seamless
    head = bpy.data.objects.new(name, mesh)
    for collection in face.users_collection or [bpy.context.scene.collection]:
        collection.objects.link(head)
    head.parent = face  # the face's local frame is the model's: the head is written in it
    hpg = head.tsplinemm
    hpg.role = "HEAD"
    hpg.face = face
    face.tsplinemm.head = head
    return head


def remove(face):
    head = head_object(face)
    if head is not None:
        mesh = head.data
        bpy.data.objects.remove(head)
        if mesh.users == 0:
            bpy.data.meshes.remove(mesh)
    face.tsplinemm.head = None


def follow(face, entry, neutral, current, beta, full_keys=True):
    """Writes the head from the face's neutral and current surfaces ((V, 3), model frame) and its
    β (N_ex, 9): its vertices, or its keys when the face has derived keys (full_keys=False: only
    Basis, Scan and the keys that show on the face; the rest with the next full update)."""
    head = head_object(face)
    topology = entry.head
    if head is None or topology is None:
        return
    rig, rows = topology.rig, topology.rows
    keyed = shape_keys.has_derived(face) and face.tsplinemm.shape_keys_live
    # Every expression's delta only when every key is written; else those that are used.
    write_all = keyed and full_keys
    whole = rig.whole_head(neutral, model_to_face=native.get().Similarity(), with_expressions=write_all)
    weights = np.asarray(beta, np.float64).mean(axis=1) if len(beta) else np.zeros(0)
    posed = rig.pose_head(whole, current, weights)[rows]
    mesh = head.data
    if not keyed:
        if mesh.shape_keys is not None:
            head.shape_key_clear()
        mesh_data.set_coords(mesh, posed)
        return
    face_blocks = face.data.shape_keys.key_blocks
    names = [item.name for item in face.tsplinemm.managed_keys
             if item.name in (BASIS, SCAN) or item.name in shape_keys.expression_key_names(face)]
    _ensure_keys(head, face, names)
    blocks = mesh.shape_keys.key_blocks
    basis = whole.vertices[rows]

    def delta(i):
        return whole.expression_deltas[i] if write_all else rig.expression_delta(whole, i)

    for name in names:
        if name == BASIS:
            values = basis
        elif name == SCAN:
            values = posed
        elif full_keys or shape_keys.shows(face_blocks[name]):
            values = basis.copy()
            for i in entry.key_expressions(name):
                values += delta(i)[rows]
        else:
            continue
        blocks[name].data.foreach_set("co", np.ascontiguousarray(values, np.float32).reshape(-1))
    mesh.vertices.foreach_set("co", np.ascontiguousarray(basis, np.float32).reshape(-1))
    mesh.update()


def _ensure_keys(head, face, names):
    """Gives the head exactly the keys `names` (Basis first), each driven by the face's key of the
    same name; rebuilt only when the names or the face's key datablock changed."""
    keys = head.data.shape_keys
    face_keys = face.data.shape_keys
    have = [b.name for b in keys.key_blocks] if keys is not None else []
    if have == names and _drivers_follow(keys, face_keys, names[1:]):
        return
    if keys is not None:
        head.shape_key_clear()
    head.shape_key_add(name=BASIS, from_mix=False)
    keys = head.data.shape_keys
    keys.use_relative = True
    for name in names[1:]:
        drive_from(head.shape_key_add(name=name, from_mix=False), face_keys, name)


def drive_from(block, face_keys, name):
    """Makes a shape key's value follow the face's key `name` (a driver; slider range copied)."""
    source = face_keys.key_blocks[name]
    block.slider_min, block.slider_max = source.slider_min, source.slider_max
    driver = block.driver_add("value").driver
    driver.type = "AVERAGE"  # the one variable's value: no Python expression to trust
    variable = driver.variables.new()
    variable.type = "SINGLE_PROP"
    variable.targets[0].id_type = "KEY"
    variable.targets[0].id = face_keys
    variable.targets[0].data_path = f'key_blocks["{name}"].value'


def _drivers_follow(keys, face_keys, names):
    drivers = keys.animation_data.drivers if keys.animation_data is not None else []
    if len(drivers) != len(names):
        return False
    return all(d.driver.variables[0].targets[0].id == face_keys for d in drivers)


def evaluated_seam_gap(face, entry, depsgraph):
    """Largest distance between a seam vertex of the evaluated head and its face vertex (the
    objects' local frames are the same): 0 when the head meets the face."""
    head = head_object(face)
    if head is None:
        return 0.0
    topology = entry.head
    face_mesh = face.evaluated_get(depsgraph).to_mesh()
    head_mesh = head.evaluated_get(depsgraph).to_mesh()
    try:
        seam = mesh_data.coords(head_mesh)[len(topology.rows) - len(topology.seam):]
        return float(np.abs(seam - mesh_data.coords(face_mesh)[topology.seam]).max())
    finally:
        face.evaluated_get(depsgraph).to_mesh_clear()
        head.evaluated_get(depsgraph).to_mesh_clear()


# --------------------------------------------------------------------------------------------
# Default materials: a plain Cycles or EEVEE render looks like a head


def _material(part):
    """The material of a part (shared by faces and files: one per part name)."""
    name = "TSM " + part
    material = bpy.data.materials.get(name)
    if material is not None:
        return material
    material = bpy.data.materials.new(name)
    material.use_nodes = True
    r, g, b, a = native.get().part_base_color(part)
    bsdf = material.node_tree.nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = (r, g, b, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.25 if ("eyeball" in part or "lacrimal" in part) else 0.55
    material.diffuse_color = (r, g, b, a)  # the viewport's solid colour
    if a < 1.0:
        bsdf.inputs["Alpha"].default_value = a
        material.blend_method = "BLEND"
        material.shadow_method = "NONE"
        material.use_backface_culling = False
        material.show_transparent_back = False
    if part.startswith("eyeball"):
        _iris_nodes(material, bsdf)
    return material


def _iris_nodes(material, bsdf):
    """Sclera, iris and pupil from the eyeball's IRIS attribute (a colour ramp on the cosine)."""
    nodes, links = material.node_tree.nodes, material.node_tree.links
    attribute = nodes.new("ShaderNodeAttribute")
    attribute.attribute_name = IRIS
    ramp = nodes.new("ShaderNodeValToRGB")
    stops = ramp.color_ramp.elements
    stops[0].position, stops[0].color = 0.905, tuple(bsdf.inputs["Base Color"].default_value)
    stops[1].position, stops[1].color = 0.915, (0.16, 0.09, 0.04, 1.0)  # iris
    iris_edge = stops.new(0.975)
    iris_edge.color = (0.08, 0.045, 0.02, 1.0)
    pupil = stops.new(0.982)
    pupil.color = (0.005, 0.005, 0.005, 1.0)
    links.new(attribute.outputs["Fac"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
