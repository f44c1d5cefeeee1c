"""Closest points on a triangle mesh by walking over it from a start face (numba), the fast path
of ``meshquery.project_one`` for the planner's Newton iterates.

A Newton iterate lies within micrometres of the mesh, next to the previous iterate, whose face is
known.  ``walk_one`` starts at that hint face (or, when the hint is -1 or its closest point is
more than a grid cell away, at the face stored for the query's cell of a coarse grid: cells of
two median edge lengths, a face of the vertex nearest the cell centre, if that one is closer)
and walks:

* the closest point q on the current triangle (``cellgrid.on_triangle``, Ericson's region test);
* q on an edge: move to the face across it if its closest point is strictly closer;  q on a
  vertex: move to the closest of the faces around the vertex if strictly closer;  q inside the
  face and within twice the query's distance of an edge: the same over the faces around its
  three corners (a concave crease next to the face can hold a closer point; skipped on request);
  otherwise stop (a local minimum of the distance over the mesh).

The steps read a 64-byte record per face (float32 corners, the faces across its edges, its
vertices): one cache line, where the float64 corners and the adjacency take three or four.  The
corners are stored from the centre of the mesh's box, so float32 keeps 1e-7 of the mesh's size
in any frame; the answer is the exact float64 closest point on the face the walk ends on.

The distance strictly decreases at every move, so the walk never cycles.  It does not vouch for
its answer (``good`` False) where it stopped on a boundary (or non-manifold) edge or vertex (the
query may lie beyond the mesh) or when a move was due at the step cap.  A minimum it vouches for
is local: ``project_one`` takes it for queries very close to the surface (where no other part of
a shell can be closer), or within a caller's ``trust_m`` (the planner's first guesses, where any
local minimum will do), and otherwise runs the exact search (``cellgrid.TriangleGrid``).
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from .cellgrid import AT_VERTEX, INSIDE, ON_EDGE, closest_on_triangle, on_triangle
from .jit import njit

WalkData = namedtuple("WalkData", "corners records records_int vertex_face_start vertex_faces on_boundary grid "
                                  "grid_origin_m grid_cell_m median_edge_m records_origin_m")
WalkData.__doc__ = """What the walk takes of a mesh (``MeshWalk.kernel_data``; see ``MeshWalk`` for the fields)."""
WalkEnd = namedtuple("WalkEnd", "face w1 w2 d2 good")
WalkEnd.__doc__ = """``walk_one``'s answer: the face and area coordinates (w0 = 1 - w1 - w2) of the closest point
found, its squared distance (m^2), and whether the walk vouches for it (face -1: the query lies
outside the walk's grid)."""


@njit(leaf=True)
def _grid_face(grid, lo, h, px, py, pz):
    """A mesh face near p from the grid (cell size h, origin lo): -1 if none."""
    nx, ny, nz = grid.shape
    x, y, z = (px - lo[0]) / h, (py - lo[1]) / h, (pz - lo[2]) / h
    if not (0.0 <= x < nx and 0.0 <= y < ny and 0.0 <= z < nz):
        return -1
    return grid[int(x), int(y), int(z)]


@njit(leaf=True)
def _corners(R, f):
    """The corners of face f from the walk's face records R (F, 16) float32, as 9 float64."""
    return (np.float64(R[f, 0]), np.float64(R[f, 1]), np.float64(R[f, 2]), np.float64(R[f, 3]),
            np.float64(R[f, 4]), np.float64(R[f, 5]), np.float64(R[f, 6]), np.float64(R[f, 7]),
            np.float64(R[f, 8]))


@njit(leaf=True)
def _on_record(R, f, px, py, pz):
    """``cellgrid.on_triangle`` of face f of the records R (its float32 corners)."""
    ax, ay, az, bx, by, bz, cx, cy, cz = _corners(R, f)
    return closest_on_triangle(ax, ay, az, bx, by, bz, cx, cy, cz, px, py, pz)


@njit(leaf=True)
def _edge_clearance2(R, f, w1, w2):
    """Squared distance from the point with area coordinates (1 - w1 - w2, w1, w2) on face f (of
    the records R) to the nearest of its edges (in the face's plane)."""
    c = _corners(R, f)
    w0 = 1.0 - w1 - w2
    best = np.inf
    for k in range(3):
        a, b = k, (k + 1) % 3
        ex, ey, ez = c[3 * b] - c[3 * a], c[3 * b + 1] - c[3 * a + 1], c[3 * b + 2] - c[3 * a + 2]
        px = w0 * c[0] + w1 * c[3] + w2 * c[6] - c[3 * a]
        py = w0 * c[1] + w1 * c[4] + w2 * c[7] - c[3 * a + 1]
        pz = w0 * c[2] + w1 * c[5] + w2 * c[8] - c[3 * a + 2]
        cx, cy, cz = ey * pz - ez * py, ez * px - ex * pz, ex * py - ey * px
        best = min(best, (cx * cx + cy * cy + cz * cz) / max(ex * ex + ey * ey + ez * ez, 1e-300))
    return best


@njit(leaf=True)
def walk_one(W, px, py, pz, f, max_steps, creases):
    """Walk the query p from face f (-1: from its grid face).  W: ``MeshWalk.kernel_data``.
    creases: look round the corners of a face whose foot lies near an edge (see the module
    docstring; False for a caller that can do with any local minimum).
    Returns a ``WalkEnd``.  The walk steps on the float32 face records (one cache line a
    face); the answer is the exact (float64) closest point on the face it ends on."""
    T, R, RI, vf_start, vf_faces, on_boundary = W.corners, W.records, W.records_int, W.vertex_face_start, \
        W.vertex_faces, W.on_boundary
    grid, lo, h, org = W.grid, W.grid_origin_m, W.grid_cell_m, W.records_origin_m
    if f < 0:                                                 # no hint: the grid's face
        f = _grid_face(grid, lo, h, px, py, pz)
        if f < 0:                                             # far from the mesh: not vouched for
            return WalkEnd(-1, 0.0, 0.0, np.inf, False)
    sx, sy, sz = px - org[0], py - org[1], pz - org[2]        # the query in the records' frame
    d2, w1, w2, kind, which = _on_record(R, f, sx, sy, sz)
    g = -1 if kind == INSIDE or d2 <= h * h else _grid_face(grid, lo, h, px, py, pz)
    if g >= 0:
        gd2, g1, g2, gk, gw = _on_record(R, g, sx, sy, sz)
        if gd2 < d2:
            f, kind, which, w1, w2, d2 = g, gk, gw, g1, g2, gd2
    n_steps = 0
    good = True
    while True:
        best, bk, bw, b1, b2, bd2 = -1, 0, 0, 0.0, 0.0, d2
        if kind == ON_EDGE:
            g = RI[f, 9 + which]
            if g < 0:                                         # boundary or non-manifold edge
                good = False
                break
            gd2, g1, g2, gk, gw = _on_record(R, g, sx, sy, sz)
            if gd2 < bd2:
                best, bk, bw, b1, b2, bd2 = g, gk, gw, g1, g2, gd2
        else:
            # at a corner: the faces around it; inside: the faces around all three corners when
            # the foot lies within 2 d of an edge (a concave crease next to the face can hold a
            # closer point than the face's own, within 2 d of the foot)
            if kind == INSIDE and (not creases or _edge_clearance2(R, f, w1, w2) >= 4.0 * d2):
                break
            for c in range(3):
                if kind == AT_VERTEX and c != which:
                    continue
                v = RI[f, 12 + c]
                for j in range(vf_start[v], vf_start[v + 1]):
                    g = vf_faces[j]
                    if g == f:
                        continue
                    gd2, g1, g2, gk, gw = _on_record(R, g, sx, sy, sz)
                    if gd2 < bd2:
                        best, bk, bw, b1, b2, bd2 = g, gk, gw, g1, g2, gd2
            if best < 0 and kind == AT_VERTEX:
                good = not on_boundary[RI[f, 12 + which]]
                break
        if best < 0:                                          # nothing closer next to it
            break
        if n_steps >= max_steps:                              # a move is due at the step cap
            good = False
            break
        f, kind, which, w1, w2, d2 = best, bk, bw, b1, b2, bd2
        n_steps += 1
    foot = on_triangle(T, f, px, py, pz)                     # the exact answer on that face
    return WalkEnd(f, foot.w1, foot.w2, foot.d2, good)


class MeshWalk:
    """What the walk needs of a mesh: vertices_m (V, 3) m, faces (F, 3); corners (F, 3, 3) the
    faces' corner positions (vertices_m[faces] when None).

    Builds (numpy, ~0.15 s for 290k faces) ``neighbour`` (F, 3) int64: the face across edge
    k = (corner k, corner k+1), -1 on a boundary or non-manifold edge; the faces around each vertex
    as CSR (``vertex_face_start`` (V+1,), ``vertex_faces``); ``on_boundary`` (V,) bool, the vertex
    is on such an edge; the start ``grid``; ``median_edge_m``; ``records`` (F, 16) float32, the
    walk's face records (corners relative to ``records_origin_m``, the centre of the mesh's box);
    ``kernel_data``, the ``WalkData`` ``walk_one`` takes."""

    def __init__(self, vertices_m: np.ndarray, faces: np.ndarray, corners: np.ndarray | None = None,
                 cell_edges: float = 2.0, median_edge_m: float | None = None):
        self.vertices = np.ascontiguousarray(vertices_m, np.float64)
        self.faces = np.ascontiguousarray(faces, np.int64)
        nv, nf = len(self.vertices), len(self.faces)
        F = self.faces
        self.corners = np.ascontiguousarray(self.vertices[F] if corners is None else corners, np.float64)
        a, b = F.ravel(), F[:, [1, 2, 0]].ravel()                 # half-edge 3f+k: corner k -> k+1
        key = np.minimum(a, b) * nv + np.maximum(a, b)
        order = np.argsort(key)
        ks = key[order]
        first = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
        count = np.diff(np.r_[first, len(ks)])
        pair = first[count == 2]                                  # edges used by exactly two faces
        h0, h1 = order[pair], order[pair + 1]
        nbr = np.full(3 * nf, -1, np.int64)
        nbr[h0], nbr[h1] = h1 // 3, h0 // 3
        self.neighbour = nbr.reshape(nf, 3)
        self.on_boundary = np.zeros(nv, bool)
        self.on_boundary[a[nbr < 0]] = True
        self.on_boundary[b[nbr < 0]] = True
        by_vertex = np.argsort(a, kind="stable")
        self.vertex_face_start = np.r_[0, np.cumsum(np.bincount(a, minlength=nv))].astype(np.int64)
        self.vertex_faces = by_vertex // 3
        if median_edge_m is None:
            median_edge_m = float(np.median(np.linalg.norm(self.corners[:, 1] - self.corners[:, 0], axis=1))) if nf else 0.0
        self.median_edge_m = float(median_edge_m)
        self._build_grid(cell_edges)
        # one 64-byte record a face for the walk's steps: float32 corners (9), then as int32 the
        # faces across its edges (3) and its vertices (3)
        used = np.zeros(nv, bool)
        used[F.ravel()] = True
        self.records_origin_m = (0.5 * (self.vertices[used].min(axis=0) + self.vertices[used].max(axis=0))
                                 if used.any() else np.zeros(3))
        rec = np.zeros((nf, 16), np.float32)                       # corners from the box centre: float32
        rec[:, :9] = (self.corners - self.records_origin_m[None, None, :]).reshape(nf, 9)   # keeps 1e-7 of the size
        rec_i = rec.view(np.int32)
        rec_i[:, 9:12] = self.neighbour
        rec_i[:, 12:15] = F
        self.records = rec
        self.kernel_data = WalkData(self.corners, rec, rec_i, self.vertex_face_start, self.vertex_faces,
                                    self.on_boundary, self.grid, self.grid_origin_m, self.grid_cell_m,
                                    self.median_edge_m, self.records_origin_m)

    def _build_grid(self, cell_edges: float):
        """``grid`` (nx, ny, nz) int32: per cell of size ``grid_cell_m`` (m, ``cell_edges`` median edge
        lengths) a face of the vertex nearest its centre, empty cells next to one filled from it,
        else -1 (one fetch: the walk's start when the hint face is far)."""
        used = np.flatnonzero(self.vertex_face_start[1:] > self.vertex_face_start[:-1])
        lo, hi = self.vertices[used].min(axis=0), self.vertices[used].max(axis=0)
        h = max(cell_edges * self.median_edge_m, float(np.prod(hi - lo + 1e-9)) ** (1 / 3) / 160, 1e-9)
        self.grid_origin_m, self.grid_cell_m = lo - 2 * h, h
        dims = np.floor((hi - lo) / h).astype(np.int64) + 5          # two empty cells on every side
        rel = (self.vertices[used] - self.grid_origin_m) / h
        cell = np.floor(rel).astype(np.int64)
        flat = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
        o = np.lexsort((np.sum((rel - cell - 0.5) ** 2, axis=1), flat))
        take = o[np.r_[True, flat[o][1:] != flat[o][:-1]]]
        grid = np.full(int(np.prod(dims)), -1, np.int32)
        occ, rep = flat[take], self.vertex_faces[self.vertex_face_start[used[take]]].astype(np.int32)
        grid[occ] = rep
        d = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)])
        d = d[np.argsort(np.sum(d * d, axis=1), kind="stable")[1:]]
        for step in (d[:, 0] * dims[1] + d[:, 1]) * dims[2] + d[:, 2]:     # face neighbours first
            t = occ + step
            empty = grid[t] < 0
            grid[t[empty]] = rep[empty]
        self.grid = grid.reshape(tuple(dims))
