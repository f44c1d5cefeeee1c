"""Closest points on a triangle mesh with interpolated normals.

``MeshQuery.project(points)`` is the paper's "triangular mesh nearest point" correction: the
closest point on the mesh, the normal n_z there by barycentric (area-coordinate) interpolation of
the vertex normals, and whether the point lies beyond the mesh boundary (the closest point is
on the rim or a hole edge and the residual is tangential).  The search is exact, in float64
(``cellgrid.TriangleGrid``, compiled, one call for all points); a query given the face of a
point close by (the planner's Newton iterates) walks from there instead (``meshwalk``) when the
walk ends inside the mesh within a tenth of an edge length of the surface.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import namedtuple
from dataclasses import dataclass

import numpy as np

from .cellgrid import TRIANGLE, PointGrid, TriangleGrid, nearest_item
from .jit import njit
from .meshwalk import MeshWalk, walk_one


@dataclass(frozen=True)
class Projection:
    """points: (N, 3) closest points on the mesh (m); normals: (N, 3) unit interpolated vertex
    normals; face: (N,) int64 triangle index; residual_m: (N,) distance from the query;
    outside: (N,) bool, the query lies beyond the mesh boundary (tangential residual)."""

    points: np.ndarray
    normals: np.ndarray
    face: np.ndarray
    residual_m: np.ndarray
    outside: np.ndarray


MeshData = namedtuple("MeshData", "walk grid corner_normals")
MeshData.__doc__ = """What the kernels take of a mesh (``MeshQuery.kernel_data``): the walk's ``meshwalk.WalkData``,
the triangle grid's ``cellgrid.GridData`` and the vertex normals at the faces' corners (F, 3, 3)."""
PointProjection = namedtuple("PointProjection", "x y z nx ny nz face distance outside")
PointProjection.__doc__ = """``project_one``'s answer: the closest point (x, y, z) m, the unit interpolated normal
(nx, ny, nz), the face, the distance (m) and whether the query lies beyond the mesh boundary."""
ProjectedPoints = namedtuple("ProjectedPoints", "points normals face residual_m outside")
ProjectedPoints.__doc__ = """``project_all``'s answer: the fields of ``Projection`` as arrays."""

_WALK_TRUST = 0.1 ** 2      # a walk's minimum is taken within 0.1 median edge lengths of the mesh
OUTSIDE_RATIO, OUTSIDE_MIN_M = 0.3, 2e-5    # ``project``'s test for a query beyond the boundary


@njit(leaf=True)
def project_one(M, px, py, pz, hint, outside_ratio, outside_min_m, max_d, trust_m, creases):
    """The projection of the point p onto the mesh M (``MeshData``): the exact search,
    or, with a ``hint`` face (-1: none) of a point close by, a walk from there when it ends
    inside the mesh within 0.1 median edge lengths of the surface (a point that close to a
    shell has its foot among the faces the walk looked at), or within trust_m where that is
    larger (a caller that can do with a local minimum farther out: the planner's first guesses,
    which its Newton steps correct).  creases: the walk looks round concave creases next to its
    face (``meshwalk``); a caller whose queries lie within micrometres of the mesh does without
    (a foot on a crease's other face would lie as close, within a fraction of a micrometre).
    Returns a ``PointProjection`` of
    scalars (no arrays: this runs tens of thousands of times a plan); with no face within max_d:
    (p, 0, -1, inf, True), found without searching farther."""
    W, G, FN = M.walk, M.grid, M.corner_normals
    good = False
    f, w1, w2 = -1, 0.0, 0.0
    if hint >= 0:                                        # a walk from the face of a point close by
        end = walk_one(W, px, py, pz, hint, 32, creases)
        f, w1, w2 = end.face, end.w1, end.w2
        good = end.good and end.d2 <= max(_WALK_TRUST * W.median_edge_m * W.median_edge_m, trust_m * trust_m)
    if not good:
        hit = nearest_item(TRIANGLE, G, px, py, pz, 0, max_d, False)
        f, w1, w2 = hit.item, hit.p1, hit.p2
        if f < 0:
            return PointProjection(px, py, pz, 0.0, 0.0, 0.0, -1, np.inf, True)
    T = W.corners
    w0 = 1.0 - w1 - w2
    qx = w0 * T[f, 0, 0] + w1 * T[f, 1, 0] + w2 * T[f, 2, 0]
    qy = w0 * T[f, 0, 1] + w1 * T[f, 1, 1] + w2 * T[f, 2, 1]
    qz = w0 * T[f, 0, 2] + w1 * T[f, 1, 2] + w2 * T[f, 2, 2]
    nx = w0 * FN[f, 0, 0] + w1 * FN[f, 1, 0] + w2 * FN[f, 2, 0]
    ny = w0 * FN[f, 0, 1] + w1 * FN[f, 1, 1] + w2 * FN[f, 2, 1]
    nz = w0 * FN[f, 0, 2] + w1 * FN[f, 1, 2] + w2 * FN[f, 2, 2]
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    nx, ny, nz = nx / nn, ny / nn, nz / nn
    rx, ry, rz = px - qx, py - qy, pz - qz
    d = np.sqrt(rx * rx + ry * ry + rz * rz)
    rn = rx * nx + ry * ny + rz * nz
    outside = max(d * d - rn * rn, 0.0) > (outside_ratio * d) ** 2 and d > outside_min_m
    return PointProjection(qx, qy, qz, nx, ny, nz, f, d, outside)


@njit
def project_all(M, P, hint, outside_ratio, outside_min_m, max_d, trust_m):
    """``project_one`` of every point P (N, 3) from its hint face hint (N,): ``ProjectedPoints``."""
    N = P.shape[0]
    Q, Nq = np.empty((N, 3)), np.empty((N, 3))
    face, dist, outside = np.empty(N, np.int64), np.empty(N), np.empty(N, np.bool_)
    for i in range(N):
        p = project_one(M, P[i, 0], P[i, 1], P[i, 2], hint[i], outside_ratio, outside_min_m, max_d, trust_m,
                        trust_m <= 0.0)
        Q[i, 0], Q[i, 1], Q[i, 2], Nq[i, 0], Nq[i, 1], Nq[i, 2] = p.x, p.y, p.z, p.nx, p.ny, p.nz
        face[i], dist[i], outside[i] = p.face, p.distance, p.outside
    return ProjectedPoints(Q, Nq, face, dist, outside)


BACKENDS = ("compiled", "reference")


def mesh_query(vertices_m: np.ndarray, faces: np.ndarray, vertex_normals: np.ndarray, backend: str | None = None):
    """The closest-point queries of a mesh: ``MeshQuery`` (backend "compiled", the default) or
    ``reference.ReferenceMeshQuery`` ("reference": open3d's RaycastingScene and scipy's cKDTree,
    slower); None: the environment's ``HELMETCAM_PLAN_BACKEND``, else compiled."""
    import os
    name = backend or os.environ.get("HELMETCAM_PLAN_BACKEND", "") or "compiled"
    if name not in BACKENDS:
        from ..errors import InputError
        raise InputError(f"HELMETCAM_PLAN_BACKEND={name!r}: use one of {', '.join(BACKENDS)}")
    if name == "reference":
        from .reference import ReferenceMeshQuery
        return ReferenceMeshQuery(vertices_m, faces, vertex_normals)
    return MeshQuery(vertices_m, faces, vertex_normals)


class MeshSamples(ABC):
    """What both query backends keep of a mesh: vertices (V, 3) metres, faces (F, 3), vertex
    normals (V, 3) and at the faces' corners (F, 3, 3); ``samples``, the surface samples for
    coverage checks (vertices in a face, then face centroids); ``box_m``: (lo (3,), hi (3,)) the
    box of the vertices in faces.  A subclass gives ``points_index(P, cell_m)``, the index of a
    sample set that answers ``near(polylines, lim_m)``."""

    def __init__(self, vertices_m: np.ndarray, faces: np.ndarray, vertex_normals: np.ndarray):
        self.vertices = np.asarray(vertices_m, np.float64)
        self.faces = np.asarray(faces, np.int64)
        if not len(self.faces):
            raise ValueError("a MeshQuery needs at least one face")
        self.vertex_normals = np.asarray(vertex_normals, np.float64)
        self.corner_normals = np.ascontiguousarray(self.vertex_normals[self.faces])   # (F, 3, 3)
        used = np.zeros(len(self.vertices), bool)
        used[self.faces.ravel()] = True
        self.samples = np.concatenate([self.vertices[used], self.vertices[self.faces].mean(axis=1)])
        self.box_m = (self.vertices[used].min(axis=0), self.vertices[used].max(axis=0))
        self._thinned: dict[int, np.ndarray] = {}
        self._sample_grids: dict[tuple, object] = {}

    @abstractmethod
    def points_index(self, P: np.ndarray, cell_m: float):
        """An index of the points P (N, 3) m with ``near(polylines, lim_m) -> (N,) bool``."""

    def thinned_samples(self, n: int) -> np.ndarray:
        """About n (at least 1, at most all) of ``samples``, evenly spread over their order,
        (n', 3) m; cached per n (a plan asks for the same set at every call)."""
        n = int(min(len(self.samples), max(n, 1)))
        if n not in self._thinned:
            self._thinned[n] = self.samples[(np.arange(n) * (len(self.samples) / n)).astype(np.int64)]
        return self._thinned[n]

    def sample_grid(self, n: int, cell_m: float):
        """``points_index`` of ``thinned_samples(n)`` in cells of cell_m; cached per (n, cell)."""
        key = (int(min(len(self.samples), max(n, 1))), float(cell_m))
        if key not in self._sample_grids:
            self._sample_grids[key] = self.points_index(self.thinned_samples(key[0]), cell_m)
        return self._sample_grids[key]


class MeshQuery(MeshSamples):
    """Closest-point queries on a mesh, compiled (``MeshSamples`` for the data kept);
    ``kernel_data``: the ``MeshData`` the kernels take."""

    backend = "compiled"

    def __init__(self, vertices_m: np.ndarray, faces: np.ndarray, vertex_normals: np.ndarray):
        super().__init__(vertices_m, faces, vertex_normals)
        V, F = self.vertices, self.faces
        edge = float(np.median(np.linalg.norm(V[F[:, 1]] - V[F[:, 0]], axis=1)))
        self.grid = TriangleGrid(self.vertices, self.faces, 2.0 * edge if edge > 0 else None)
        self.walk = MeshWalk(self.vertices, self.faces, self.grid.C, median_edge_m=edge)
        self.kernel_data = MeshData(self.walk.kernel_data, self.grid.kernel_data, self.corner_normals)

    def points_index(self, P: np.ndarray, cell_m: float):
        """``cellgrid.PointGrid`` of P in cells of cell_m."""
        return PointGrid(P, cell_m)

    def project(self, points: np.ndarray, outside_ratio: float = OUTSIDE_RATIO, outside_min_m: float = OUTSIDE_MIN_M,
                hint_face: np.ndarray | None = None, max_m: float = np.inf, trust_m: float = 0.0) -> Projection:
        """Project (N, 3) points (m) onto the mesh.  hint_face: (N,) int, a face near each point
        (-1: none), where its walk starts.  max_m: a point with no face within it is not searched
        farther and comes back as itself, with normal 0, face -1, residual inf, outside True.
        trust_m: a walk's answer (a local minimum of the distance) is taken within this of the
        surface too, not only within 0.1 median edges, and the walk then skips its crease check
        (``project_one``)."""
        pts = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3))
        if not np.isfinite(pts).all():
            raise ValueError("closest-point query failed (non-finite query points)")
        hint = np.full(len(pts), -1, np.int64) if hint_face is None else np.asarray(hint_face, np.int64).reshape(-1)
        if len(hint) != len(pts) or (len(hint) and (hint.min() < -1 or hint.max() >= len(self.faces))):
            raise ValueError(f"hint_face: give one face in -1..{len(self.faces) - 1} per point")
        return Projection(*project_all(self.kernel_data, pts, hint, float(outside_ratio), float(outside_min_m),
                                        float(max_m), float(trust_m)))
