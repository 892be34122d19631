"""Writing the surface from the cage and the coefficients: sync() moves the cage by the change of
the subspace part when the coefficients changed (so fitted details and hand edits of the cage are
kept), then evaluates S = B·P into the surface's vertices or its derived shape keys. Also the
runtime state behind it: the cage each face was last evaluated from, the faces whose expression
keys wait for a full update, and each face's last live-update problem (shown in the panel)."""
import numpy as np

from . import face_data, head, mesh_data, shape_keys


class _State:
    __slots__ = ("cage", "detail")

    def __init__(self, cage, detail):
        self.cage = cage  # the cage and expression detail the surface was last written from
        self.detail = detail


_states = {}  # _key(face) -> _State (runtime only; rebuilt after undo / file load)


def _key(face):
    return face.as_pointer(), face.name


_errors = {}  # face name -> last live-update problem (shown in the panel)
OUT_OF_STEP = "The surface is out of step with the cage"
_keys_pending = set()  # faces whose expression keys wait for a full update
_deferred = set()  # faces whose surface was in Edit Mode when their cage changed


def sync(face, force=False, full_keys=True):
    """Brings cage and surface in line with the coefficients and the cage (see the module doc).
    full_keys=False rewrites only the shape keys that show (Basis, Scan and those with a weight;
    the rest follows later: the face is then keys_pending). Returns True when the surface was
    rewritten. The state moves on only after a complete write, so an update that failed (or was
    skipped while the surface is in Edit Mode) is made again by the next sync."""
    entry, cage = face_data.check_face(face)
    pg = face.tsplinemm
    alpha, beta = face_data.coefficients(face)
    cage_points, detail = face_data.read_cage(cage, entry.n)
    if not pg.synced_valid:  # a face saved before the cage's coefficients were recorded
        with face_data.suspended():
            face_data.write_synced(face, alpha, beta)
    state = _states.get(_key(face))
    changed = force or state is None  # None: a fresh start (new session, undo, file load)
    if cage.mode != "EDIT":
        synced_alpha, synced_beta = face_data.synced_coefficients(face)
        if not np.array_equal(alpha, synced_alpha) or not np.array_equal(beta, synced_beta):
            # float32 storage of both sides: compare and move with what is stored.
            difference = entry.subspace(alpha, beta) - entry.subspace(synced_alpha, synced_beta)
            with face_data.suspended():
                mesh_data.set_coords(cage.data, cage_points + difference)
                face_data.write_synced(face, alpha, beta)
            cage_points = mesh_data.coords(cage.data)
            changed = True
    if not changed and np.array_equal(cage_points, state.cage) and np.array_equal(detail, state.detail):
        return False
    if face.mode == "EDIT":
        _deferred.add(face.name)  # the surface itself is being edited: written when it leaves Edit Mode
        return False
    with face_data.suspended():
        write_surface(face, entry, cage_points, detail, alpha, beta, full_keys)
    _states[_key(face)] = _State(cage_points, detail)
    _errors.pop(face.name, None)
    _deferred.discard(face.name)
    return True


def write_surface(face, entry, cage_points, detail, alpha, beta, full_keys=True):
    """The surface from the cage: its vertices, or its derived shape keys when it has them."""
    pg = face.tsplinemm
    current = entry.evaluate(cage_points)
    has_head = head.head_object(face) is not None
    neutral = current - _expression_surface(face, entry, beta, detail) \
        if has_head or shape_keys.has_derived(face) else None
    if not shape_keys.has_derived(face):
        if len(pg.managed_keys):
            pg.managed_keys.clear()  # the user removed every shape key
        shape_keys.write_plain(face, current)
        if has_head:
            head.follow(face, entry, neutral, current, beta)
        return
    if not pg.shape_keys_live:
        return  # keys switched off or frozen after a hand edit: the surface stays as it is
    notices = shape_keys.update(face, entry, neutral, current, full=full_keys)
    if has_head:
        head.follow(face, entry, neutral, current, beta, full_keys)
    if notices:
        pg.shape_key_notice = "; ".join(notices)
        print(f"T-spline Face '{face.name}': {pg.shape_key_notice}")
    if full_keys:
        _keys_pending.discard(face.name)
    else:
        _keys_pending.add(face.name)


_expression_surfaces = {}  # _key(face) -> (model entry, β, detail, S of their control points)


def _expression_surface(face, entry, beta, detail):
    """S = B·(expression part + expression detail): the fitted face minus its neutral (S is linear
    in P), kept while β and the detail stay as they are (a cage drag changes neither)."""
    cached = _expression_surfaces.get(_key(face))
    if cached is not None and cached[0] is entry and np.array_equal(cached[1], beta) and \
            np.array_equal(cached[2], detail):
        return cached[3]
    surface = entry.evaluate(entry.expression_part(beta) + detail)
    _expression_surfaces[_key(face)] = (entry, beta.copy(), detail.copy(), surface)
    return surface


def reset_state(face=None):
    if face is None:
        _states.clear()
        _expression_surfaces.clear()
    else:
        _states.pop(_key(face), None)
        _expression_surfaces.pop(_key(face), None)


def reset_runtime():
    """Forgets every runtime state (undo, redo, file loads and unregistering replace the data)."""
    _states.clear()
    _keys_pending.clear()
    _errors.clear()
    _deferred.clear()
    _expression_surfaces.clear()


# --------------------------------------------------------------------------------------------
# Expression keys waiting for a full update


def keys_pending(face):
    return face.name in _keys_pending


def any_keys_pending():
    return bool(_keys_pending)


def mark_keys_pending(name):
    _keys_pending.add(name)


def keys_done(name):
    _keys_pending.discard(name)


def take_keys_pending():
    """The names of the faces whose keys wait, which are no longer listed as waiting."""
    names = list(_keys_pending)
    _keys_pending.clear()
    return names


# --------------------------------------------------------------------------------------------
# Live-update problems


def live_error(face):
    return _errors.get(face.name, "")


def set_live_error(name, text):
    _errors[name] = text


def deferred(face):
    """True when a cage edit waits for the surface to leave Edit Mode."""
    return face.name in _deferred
