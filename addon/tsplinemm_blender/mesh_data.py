"""bpy <-> numpy transfers. Only foreach_get / foreach_set (and C-side operators); never a Python
loop over vertices, edges or faces."""
import bmesh
import bpy
import numpy as np


def coords(mesh):
    """(n, 3) float64 vertex positions of a Mesh (object-mode data)."""
    out = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", out)
    return out.reshape(-1, 3).astype(np.float64)


def set_coords(mesh, values, update=True):
    values = np.ascontiguousarray(values, np.float32).reshape(-1)
    if values.size != len(mesh.vertices) * 3:
        raise ValueError(f"{mesh.name}: {values.size // 3} positions for {len(mesh.vertices)} vertices")
    mesh.vertices.foreach_set("co", values)
    keys = mesh.shape_keys
    if keys is not None and keys.reference_key is not None:
        keys.reference_key.data.foreach_set("co", values)
    if update:
        mesh.update()


def transform(matrix, points):
    m = np.array(matrix, np.float64)
    return points @ m[:3, :3].T + m[:3, 3]


def world_coords(obj, mesh=None):
    return transform(obj.matrix_world, coords(mesh or obj.data))


def item_flags(items, name):
    """(n,) bool of a flag ('select', 'hide') of mesh.vertices, .edges or .polygons (object-mode data)."""
    out = np.zeros(len(items), bool)
    items.foreach_get(name, out)
    return out


def vertex_flags(mesh, name):
    """(n,) bool of a vertex flag ('select', 'hide') of object-mode data."""
    return item_flags(mesh.vertices, name)


def triangles(mesh):
    """(t, 3) int32 triangulation (loop triangles; a runtime cache, the mesh data is unchanged)."""
    mesh.calc_loop_triangles()
    out = np.empty(len(mesh.loop_triangles) * 3, np.int32)
    mesh.loop_triangles.foreach_get("vertices", out)
    return out.reshape(-1, 3)


def polygon_sizes(mesh):
    out = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_total", out)
    return out


def edges(mesh):
    out = np.empty(len(mesh.edges) * 2, np.int32)
    mesh.edges.foreach_get("vertices", out)
    return out.reshape(-1, 2)


def new_polygon_mesh(name, vertices, faces):
    """Mesh from (V, 3) positions and (F, 4) faces, -1 in column 3 marking a triangle."""
    faces = np.asarray(faces, np.int64)
    sizes = np.where(faces[:, 3] < 0, 3, 4).astype(np.int32)
    loops = faces[faces >= 0].astype(np.int32)  # row-major: each face's corners in order
    starts = np.zeros(len(faces), np.int32)
    np.cumsum(sizes[:-1], out=starts[1:])
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", np.ascontiguousarray(vertices, np.float32).reshape(-1))
    mesh.loops.add(len(loops))
    mesh.loops.foreach_set("vertex_index", loops)
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", starts)
    try:  # writable up to Blender 3.6; derived from loop_start afterwards
        mesh.polygons.foreach_set("loop_total", sizes)
    except (AttributeError, TypeError, RuntimeError):
        pass
    mesh.polygons.foreach_set("use_smooth", np.ones(len(faces), bool))
    mesh.update(calc_edges=True)
    mesh.validate(verbose=False)
    return mesh


def new_edge_mesh(name, vertices, edge_pairs):
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", np.ascontiguousarray(vertices, np.float32).reshape(-1))
    mesh.edges.add(len(edge_pairs))
    mesh.edges.foreach_set("vertices", np.ascontiguousarray(edge_pairs, np.int32).reshape(-1))
    try:  # Blender < 3.5 draws face-less edges only when flagged loose
        mesh.update(calc_edges_loose=True)
    except TypeError:
        mesh.update()
    return mesh


def set_point_attribute(mesh, name, values, kind="FLOAT_VECTOR"):
    """Creates or overwrites a point-domain attribute ('FLOAT' (n,) or 'FLOAT_VECTOR' (n, 3))."""
    attr = mesh.attributes.get(name)
    if attr is not None and (attr.data_type != kind or attr.domain != "POINT"):
        mesh.attributes.remove(attr)
        attr = None
    if attr is None:
        attr = mesh.attributes.new(name, kind, "POINT")
    field = "vector" if kind == "FLOAT_VECTOR" else "value"
    attr.data.foreach_set(field, np.ascontiguousarray(values, np.float32).reshape(-1))
    return attr


def edit_mode_arrays(obj, attribute_names=(), flag_names=()):
    """(positions (n, 3), {name: values or None}) of a mesh object in Edit Mode, as its edit mesh
    holds them now, with its point attributes and vertex flags ('select', 'hide') by name. A Mesh's
    attribute arrays are empty in Edit Mode, and update_from_editmode() fills only the positions:
    read the evaluated mesh (built from the edit mesh; ~0.6 ms for the cage) when no modifier or
    shape key changes it, else a copy of the edit mesh (bmesh.to_mesh)."""
    def read(mesh):
        values = {name: point_attribute(mesh, name) for name in attribute_names}
        values.update({name: vertex_flags(mesh, name) for name in flag_names})
        return coords(mesh), values

    plain = obj.data.shape_keys is None and not any(m.show_viewport and m.show_in_editmode for m in obj.modifiers)
    if plain:
        evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        mesh = evaluated.to_mesh()
        try:
            return read(mesh)
        finally:
            evaluated.to_mesh_clear()
    copy = bpy.data.meshes.new(obj.data.name + "_edit_copy")
    try:
        bmesh.from_edit_mesh(obj.data).to_mesh(copy)
        return read(copy)
    finally:
        bpy.data.meshes.remove(copy)


def point_attribute(mesh, name, width=3):
    """Values of a point attribute as float64 ((n, 3) for vectors, (n,) for floats), or None."""
    attr = mesh.attributes.get(name)
    if attr is None or attr.domain != "POINT":
        return None
    if len(attr.data) != len(mesh.vertices):
        raise RuntimeError(f"the attribute {name} of {mesh.name} cannot be read (is the mesh in Edit Mode?)")
    field = "vector" if attr.data_type == "FLOAT_VECTOR" else "value"
    out = np.empty(len(mesh.vertices) * width, np.float32)
    attr.data.foreach_get(field, out)
    return out.reshape(-1, width).astype(np.float64) if width > 1 else out.astype(np.float64)


def remove_attribute(mesh, name):
    attr = mesh.attributes.get(name)
    if attr is not None:
        mesh.attributes.remove(attr)


def set_point_colors(mesh, name, rgba):
    """(n, 4) float colours as a point-domain FLOAT_COLOR attribute, made the active colour."""
    attr = mesh.color_attributes.get(name)
    if attr is not None and (attr.data_type != "FLOAT_COLOR" or attr.domain != "POINT"):
        mesh.color_attributes.remove(attr)
        attr = None
    if attr is None:
        attr = mesh.color_attributes.new(name, "FLOAT_COLOR", "POINT")
    attr.data.foreach_set("color", np.ascontiguousarray(rgba, np.float32).reshape(-1))
    mesh.color_attributes.active_color = attr
    try:
        mesh.color_attributes.render_color_index = mesh.color_attributes.active_color_index
    except AttributeError:
        pass
    return attr


def set_vertex_group_members(obj, name, indices, weight=1.0):
    """Vertex group `name` holding exactly `indices` with one weight (a single C call)."""
    old = obj.vertex_groups.get(name)
    if old is not None:
        obj.vertex_groups.remove(old)
    group = obj.vertex_groups.new(name=name)
    if len(indices):
        group.add(np.asarray(indices, int).tolist(), float(weight), "REPLACE")
    return group


def set_vertex_group_weights(obj, name, weights):
    """Vertex group `name` with a weight per vertex (0 = not a member). The weights go in as a
    float attribute which Blender's own converter turns into the group (no Python loop)."""
    mesh = obj.data
    old = obj.vertex_groups.get(name)
    if old is not None:
        obj.vertex_groups.remove(old)
    remove_attribute(mesh, name)
    attr = set_point_attribute(mesh, name, np.asarray(weights, np.float32), kind="FLOAT")
    mesh.attributes.active = attr
    override = {"object": obj, "active_object": obj, "selected_objects": [obj],
                "selected_editable_objects": [obj]}
    with bpy.context.temp_override(**override):
        result = bpy.ops.geometry.attribute_convert(mode="VERTEX_GROUP")
    if "FINISHED" not in result or obj.vertex_groups.get(name) is None:
        remove_attribute(mesh, name)
        raise RuntimeError(f"could not convert the weights of {name} into a vertex group")
    remove_attribute(mesh, name)
    return obj.vertex_groups[name]


def set_loop_uvs(mesh, name, uvs):
    """(L, 2) texture coordinates per face corner (loop order) as the UV map `name`, made active."""
    layer = mesh.uv_layers.get(name) or mesh.uv_layers.new(name=name)
    layer.data.foreach_set("uv", np.ascontiguousarray(uvs, np.float32).reshape(-1))
    mesh.uv_layers.active = layer
    return layer


def set_polygon_materials(mesh, material_index):
    mesh.polygons.foreach_set("material_index", np.ascontiguousarray(material_index, np.int32))
