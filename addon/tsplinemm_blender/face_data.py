"""The data of a face on its objects: which face an object belongs to, whether a face is usable,
its coefficients (α, β per mode and shape unit; what the cage reflects: 'synced'), the cage's
points and expression detail, and the neutral (identity-only) control points.

A face is a surface object (role FACE) with a parented control cage (role CAGE, vertices = control
points in the surface's local frame, edges = T-mesh edges). The cage is the source of truth for the
surface. The fit's expression detail is stored on the cage as a point attribute, so the neutral
face is cage - expression part - expression detail; cage edits count as identity.
"""
import numpy as np

from . import mesh_data, model_cache
from .model_cache import FaceError
from .constants import EXPRESSION_DETAIL, SHAPE_UNITS


# --------------------------------------------------------------------------------------------
# Face lookup


def owner_face(obj):
    """The face (surface object) an add-on object belongs to, or None."""
    if obj is None:
        return None
    pg = obj.tsplinemm
    if pg.role == "FACE":
        return obj
    if pg.role in {"CAGE", "HEAD", "LANDMARK", "SHAPE_KEYS"}:
        face = pg.face or (obj.parent if pg.role in {"CAGE", "HEAD"} else None)
        return face if face is not None and face.tsplinemm.role == "FACE" else None
    return None


def active_face(context):
    """The face of the active object, else of the first selected object that belongs to one."""
    face = owner_face(getattr(context, "active_object", None))
    if face is not None:
        return face
    for obj in getattr(context, "selected_objects", None) or []:
        face = owner_face(obj)
        if face is not None:
            return face
    return None


def is_face_part(obj):
    return obj.tsplinemm.role != "NONE"


def check_face(face):
    """(ModelEntry, cage) of a usable face, or FaceError saying what is wrong."""
    pg = face.tsplinemm
    entry = model_cache.get_model(model_cache.model_path_of(face))
    cage = pg.cage
    if cage is None or cage.type != "MESH":
        raise FaceError(f"face '{face.name}' has lost its control cage")
    if len(cage.data.vertices) != entry.n:
        raise FaceError(f"cage '{cage.name}' has {len(cage.data.vertices)} vertices but the model has "
                        f"{entry.n} control points (vertices were added or deleted)")
    if len(face.data.vertices) != entry.vertex_count:
        raise FaceError(f"surface '{face.name}' has {len(face.data.vertices)} vertices, the model's "
                        f"template has {entry.vertex_count}")
    if len(pg.identity) != len(entry.identity_names) or len(pg.expression) != len(entry.expression_names):
        raise FaceError(f"face '{face.name}' was made with another model than {entry.path}")
    return entry, cage


# --------------------------------------------------------------------------------------------
# Coefficients


_suspended = 0


def is_suspended():
    return _suspended > 0


class suspended:
    """Context manager: property update callbacks and handlers do nothing inside."""

    def __enter__(self):
        global _suspended
        _suspended += 1

    def __exit__(self, *exc):
        global _suspended
        _suspended -= 1


def _read_collection(coll):
    n = len(coll)
    value = np.empty(n, np.float32)
    units = np.empty(n * len(SHAPE_UNITS), np.float32)
    if n:
        coll.foreach_get("value", value)
        coll.foreach_get("units", units)
    # Rounded to float32 like the stored 'synced' values, so equal coefficients compare equal.
    total = units.reshape(n, len(SHAPE_UNITS)) + value[:, None]
    return total.astype(np.float32).astype(np.float64)


def coefficients(face):
    """Effective (α (N_id, 9), β (N_ex, 9)): each mode's global value plus its unit values."""
    pg = face.tsplinemm
    return _read_collection(pg.identity), _read_collection(pg.expression)


def write_collection(coll, values):
    """Coefficients (N, 9) per unit, or (N,) for every unit: each mode's slider (its global value)
    gets the mean over the units, so it shows what a fit found, and its unit values the rest."""
    values = np.asarray(values, np.float64)
    if values.ndim == 1:
        values = values[:, None]
    if values.shape[1] == 1:
        values = np.repeat(values, len(SHAPE_UNITS), axis=1)
    if len(coll):
        mean = values.mean(axis=1).astype(np.float32)
        coll.foreach_set("value", mean)
        coll.foreach_set("units", np.ascontiguousarray(values - mean[:, None], np.float32).reshape(-1))


def _read_synced(coll):
    out = np.empty(len(coll) * len(SHAPE_UNITS), np.float32)
    if len(coll):
        coll.foreach_get("synced", out)
    return out.reshape(-1, len(SHAPE_UNITS)).astype(np.float64)


def synced_coefficients(face):
    """(α, β) the cage currently reflects (see TSPLINEMM_PG_coefficient.synced)."""
    pg = face.tsplinemm
    return _read_synced(pg.identity), _read_synced(pg.expression)


def write_synced(face, alpha, beta):
    pg = face.tsplinemm
    for coll, values in ((pg.identity, alpha), (pg.expression, beta)):
        if len(coll):
            coll.foreach_set("synced", np.ascontiguousarray(values, np.float32).reshape(-1))
    pg.synced_valid = True


# --------------------------------------------------------------------------------------------
# Cage


def read_cage(cage, n):
    """(control points (n, 3), expression detail (n, 3)) as the cage holds them now, in Object or
    Edit Mode (where they come from the edit mesh: mesh_data.edit_mode_arrays)."""
    if cage.mode == "EDIT":
        points, attributes = mesh_data.edit_mode_arrays(cage, (EXPRESSION_DETAIL,))
        detail = attributes[EXPRESSION_DETAIL]
    else:
        points, detail = mesh_data.coords(cage.data), mesh_data.point_attribute(cage.data, EXPRESSION_DETAIL)
    if len(points) != n:
        raise FaceError(f"cage '{cage.name}' has {len(points)} vertices but the model has {n} control points: "
                        "undo (Ctrl Z) the vertices added or deleted")
    return points, detail if detail is not None and len(detail) == n else np.zeros((n, 3))


def neutral_points(entry, cage_points, detail, beta):
    """Identity-only control points: cage minus the expression part and the expression detail."""
    return cage_points - entry.expression_part(beta) - detail


def neutral_control_points(face, entry, cage):
    return neutral_points(entry, *read_cage(cage, entry.n), coefficients(face)[1])
