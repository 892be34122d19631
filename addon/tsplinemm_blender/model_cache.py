"""Model cache: each model file loaded once (reloaded when the file changes) with what live editing
needs precomputed (the basis matrix at the template vertices, S = B·P and the subspace of Eq. 3 in
numpy), and FaceError, the user-facing error of the face logic."""
import os

import bpy
import numpy as np

from . import key_names, native, settings
from .constants import HANDLE_MIN_WEIGHT, SHAPE_UNITS


class FaceError(RuntimeError):
    """A user-facing problem with a face (shown by operators with self.report)."""


class ModelEntry:
    """A loaded model with everything live editing needs precomputed."""

    def __init__(self, path):
        tsm = native.get()
        self.path = path
        try:
            self.model = model = tsm.load_model(path)
        except ValueError as e:
            raise FaceError(str(e)) from None
        self.n = int(model.mean.shape[0])
        self.mean = np.array(model.mean, np.float64)
        self.identity_names = list(model.identity_names)
        self.expression_names = list(model.expression_names)
        self.faces = np.array(model.template_faces, np.int64)
        self.edges = np.array(model.tmesh.edges, np.int64)
        self.landmark_vertices = np.array(model.landmark_vertices, np.int64)
        self.shape_unit = np.array(model.shape_unit, np.int64)
        csr = tsm.Basis(model.tmesh).matrix(model.template_params)
        self.indptr = np.asarray(csr["indptr"], np.int64)
        self.indices = np.asarray(csr["indices"], np.int64)
        self.data = np.asarray(csr["data"], np.float64)
        self.vertex_count = int(csr["shape"][0])
        counts = np.diff(self.indptr)
        self._rows = np.repeat(np.arange(self.vertex_count), counts)
        # The same matrix padded to a fixed width per row (ELL layout): evaluation is then a
        # gather and a row-wise dot product per coordinate, the fastest numpy form found.
        width = int(counts.max()) if len(counts) else 0
        slot = np.arange(len(self.indices)) - np.repeat(self.indptr[:-1], counts)
        self._ell_index = np.zeros((self.vertex_count, width), np.int64)
        self._ell_weight = np.zeros((self.vertex_count, width), np.float64)
        self._ell_index[self._rows, slot] = self.indices
        self._ell_weight[self._rows, slot] = self.data
        # Smooth shape-unit weights of the template vertices: Σ b_i(u_v) over the unit's points.
        unit_of_entry = self.shape_unit[self.indices]
        self.unit_weights = np.bincount(self._rows * len(SHAPE_UNITS) + unit_of_entry, weights=self.data,
                                        minlength=self.vertex_count * len(SHAPE_UNITS)
                                        ).reshape(self.vertex_count, len(SHAPE_UNITS))
        peak = np.zeros(self.n)
        np.maximum.at(peak, self.indices, self.data)
        self.handles = peak >= HANDLE_MIN_WEIGHT  # the control points the cage shows (constants.py)
        # Bases as (n, 3, N): control point j, coordinate c, mode i.
        self._identity_basis = np.ascontiguousarray(
            np.asarray(model.identity_basis, np.float64).reshape(self.n, 3, -1))
        self._expression_basis = np.ascontiguousarray(
            np.asarray(model.expression_basis, np.float64).reshape(self.n, 3, -1))
        self.expression_modes = np.ascontiguousarray(self._expression_basis.transpose(2, 0, 1))  # (N_ex, n, 3)
        self.mean_surface = self.evaluate(self.mean)
        self.eye_distance = float(_eye_distance(self, self.mean_surface))
        self._fitter = None
        self._mode_surfaces = None
        self._expression_index = {name: i for i, name in enumerate(self.expression_names)}
        self._key_expressions = None
        self._head = None  # HeadTopology, made on first use; False: the model has no head parts

    @property
    def face_loop_uvs(self):
        """(L, 2) ICT's texture coordinates per corner of the face's polygons (the template's faces
        are ICT's face part's, in order), or None for a model without head parts."""
        parts = self.model.head
        if parts is None:
            return None
        faces = np.asarray(parts.faces, np.int64)[:parts.face_begin[1]]
        face_uvs = np.asarray(parts.face_uvs, np.int64)[:parts.face_begin[1]]
        return np.asarray(parts.uvs, np.float64)[face_uvs[faces >= 0]]

    @property
    def head(self):
        """The whole head's topology (HeadTopology), or None for a model without head parts."""
        if self._head is None:
            try:
                self._head = HeadTopology(native.get().HeadRig(self.model))
            except ValueError:
                self._head = False
        return self._head or None

    def mode_surface(self, name):
        """(V, 3) surface offset of one expression mode (S is linear in P: evaluated once)."""
        if self._mode_surfaces is None:
            self._mode_surfaces = np.stack([self.evaluate(mode) for mode in self.expression_modes]) \
                if len(self.expression_modes) else np.zeros((0, self.vertex_count, 3))
        return self._mode_surfaces[self._expression_index[name]]

    def key_expressions(self, name):
        """The model expressions (indices) of an expression key named in any style."""
        if self._key_expressions is None:
            names = tuple(self.expression_names)
            self._key_expressions = {key: indices for style in key_names.STYLES
                                     for key, indices in key_names.keys(names, style)}
        return self._key_expressions[name]

    def key_surface(self, name):
        """(V, 3) surface offset of an expression key (any style): the sum of its modes' offsets,
        zero for a key no expression makes (tongueOut)."""
        out = np.zeros((self.vertex_count, 3))
        for i in self.key_expressions(name):
            out += self.mode_surface(self.expression_names[i])
        return out

    def influence(self, selected):
        """(V,) Σ_j∈selected b_j(u_v): how much of a move of the selected control points each
        template vertex follows (Eq. 1's weights; 1 = all of it)."""
        weights = self.data * np.asarray(selected, bool)[self.indices]
        return np.bincount(self._rows, weights=weights, minlength=self.vertex_count)

    def pull(self, vertex, offset):
        """(control point indices, (k, 3) moves): the least change of the control points, Σ|ΔP_j|²,
        that moves template vertex `vertex` by `offset`: ΔP_j = b_j(u_v) offset / Σ_k b_k(u_v)²
        (the minimum-norm solution of Eq. 1's row b(u_v)·ΔP = offset; only its local support moves)."""
        row = slice(self.indptr[vertex], self.indptr[vertex + 1])
        weights = self.data[row]
        return self.indices[row], np.outer(weights / max(weights @ weights, 1e-30), offset)

    def evaluate(self, control_points):
        """Surface at the template vertices, S = B·P, from the cached basis matrix (~1 ms)."""
        p = np.asarray(control_points, np.float64)
        if p.shape != (self.n, 3):
            raise FaceError(f"{p.shape[0]} control points for a model with {self.n}")
        pt = np.ascontiguousarray(p.T)
        return np.stack([np.einsum("vk,vk->v", self._ell_weight, pt[c].take(self._ell_index)) for c in range(3)],
                        axis=1)

    def subspace(self, alpha, beta):
        """Control points of the subspace part (Eq. 3) for (N_id, 9) α and (N_ex, 9) β: each control
        point takes the coefficients of its own shape unit (as Model.control_points_for_units, in
        numpy: ~1 ms instead of ~30 ms for the full model, which matters while dragging sliders)."""
        return self.mean + _unit_combination(alpha, self._identity_basis, self.shape_unit) + \
            self.expression_part(beta)

    def expression_part(self, beta):
        """The expression term of Eq. 3 alone, Σ_i β_i,k(j) P_ex,i (what the neutral face lacks)."""
        return _unit_combination(beta, self._expression_basis, self.shape_unit)

    @property
    def fitter(self):
        if self._fitter is None:
            self._fitter = native.get().Fitter(self.model)
        return self._fitter

    def summary(self):
        return (f"{os.path.basename(self.path)}: {self.n} control points, {len(self.identity_names)} identity "
                f"modes, {len(self.expression_names)} expressions")


class HeadTopology:
    """ICT-FaceKit's parts around the face as one mesh: the part vertices (ICT's order), then a copy
    of each face vertex a part's faces use (the seam: always equal to the face's vertex), faces,
    per-corner UVs and one material slot per part."""

    def __init__(self, rig):
        parts = rig.parts
        self.rig = rig
        self.part_names = list(parts.names[1:])  # part 0 is the face
        face_vertices = int(parts.face_vertices)
        vertex_count = int(parts.vertex_begin[-1])
        faces = np.asarray(parts.faces, np.int64)[parts.face_begin[1]:]
        corners = faces >= 0
        seam = np.unique(faces[corners & (faces < face_vertices)])
        # rows: the whole-head row (HeadMesh.vertices) each head-mesh vertex copies.
        self.rows = np.concatenate([np.arange(face_vertices, vertex_count), seam])
        local = np.full(vertex_count, -1, np.int64)
        local[self.rows] = np.arange(len(self.rows))
        self.faces = np.where(corners, local[np.where(corners, faces, 0)], -1)
        face_uvs = np.asarray(parts.face_uvs, np.int64)[parts.face_begin[1]:]
        self.loop_uvs = np.asarray(parts.uvs, np.float64)[face_uvs[corners]]  # row-major corners
        self.material_index = np.repeat(np.arange(len(self.part_names)), np.diff(parts.face_begin[1:]))
        self.seam = seam  # face vertices the seam copies
        self.part_of_vertex = np.searchsorted(np.asarray(parts.vertex_begin), self.rows, side="right") - 1
        self.iris = _iris_factor(np.asarray(parts.neutral, np.float64), parts, self.rows)


def _iris_factor(neutral, parts, rows):
    """Per head-mesh vertex: for the eyeballs, the cosine of its angle from the eyeball's front
    (+z, where ICT's eyes look) about the eyeball's centre, else 0: a material draws the iris and
    the pupil from it (it moves with the vertices, so the iris turns with the eyeball)."""
    out = np.zeros(len(rows))
    begin = np.asarray(parts.vertex_begin)
    for k, name in enumerate(parts.names):
        if not name.startswith("eyeball"):
            continue
        in_part = (rows >= begin[k]) & (rows < begin[k + 1])
        ball = neutral[begin[k]:begin[k + 1]]
        centre = 0.5 * (ball.min(axis=0) + ball.max(axis=0))
        d = neutral[rows[in_part]] - centre
        out[in_part] = d[:, 2] / np.maximum(np.linalg.norm(d, axis=1), 1e-12)
    return out


def _unit_combination(coefficients, basis, shape_unit):
    """(n, 3) Σ_i c_i,k(j) basis_i[j] for (N, 9) coefficients per shape unit and (n, 3, N) bases."""
    c = np.asarray(coefficients, np.float64)
    if not c.size:
        return np.zeros(basis.shape[:2])
    return np.einsum("ni,nci->nc", c[:, shape_unit].T, basis, optimize=True)


def _eye_distance(entry, surface):
    lm = entry.landmark_vertices
    right, left = native.get().ibug.EYE_CORNERS
    if len(lm) > max(right, left):
        return np.linalg.norm(surface[lm[right]] - surface[lm[left]])
    return np.linalg.norm(np.ptp(surface, axis=0))


_models = {}


def get_model(path):
    """The cached ModelEntry of a model file (reloaded when the file changes)."""
    if not path:
        raise FaceError("no model: set one in the add-on preferences or on the face (none is baked in)")
    path = os.path.abspath(path)
    try:
        stat = os.stat(path)
    except OSError:
        raise FaceError(f"model file not found: {path}") from None
    stamp = (stat.st_mtime_ns, stat.st_size)
    cached = _models.get(path)
    if cached is None or cached[0] != stamp:
        try:
            native.get()
        except native.NativeUnavailable as e:
            raise FaceError(str(e)) from None
        _models[path] = (stamp, ModelEntry(path))
    return _models[path][1]


def resolve_model_path(path):
    """A face's or an operator's model path (Blender-relative allowed) as an absolute path; empty:
    the add-on's default model."""
    return os.path.abspath(bpy.path.abspath(path)) if path else settings.default_model_path()


def model_path_of(face):
    return resolve_model_path(face.tsplinemm.model_path)
