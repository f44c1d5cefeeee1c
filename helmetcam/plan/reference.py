"""The reference backend of the planner's queries: open3d's RaycastingScene and scipy's cKDTree.

Slower than the compiled grids (``cellgrid``, ``meshwalk``) and independent of them, so the tests
use it as their oracle; ``HELMETCAM_PLAN_BACKEND=reference`` (or ``prepare_planner(...,
backend="reference")``) plans with it.

* ``ReferenceMeshQuery``: the interface of ``meshquery.MeshQuery`` (``project`` ->
  ``Projection``, ``samples``, ``thinned_samples``, ``sample_grid``, ``box_m``).  A projection:
  open3d's closest point (float32) gives an upper bound d on the distance; every face whose
  bounding sphere comes within d (plus float32's error) is a candidate (cKDTree of the face
  centres, radius d + the largest face radius), and the exact float64 closest point over the
  candidates is the answer, the normal interpolated from the vertex normals as in ``project_one``.
  Hint faces and ``trust_m`` are accepted and ignored: every query is the exact search.
* ``ReferenceSegments``: nearest segment of a group (``cellgrid.SegmentGrid.query``'s answer):
  a cKDTree of the segment midpoints per group, candidates within the first guess's distance plus
  the longest half segment, exact float64 distances.
* ``ReferencePoints``: which points lie within a distance of a set of polylines
  (``cellgrid.PointGrid.near``): a cKDTree of the points, a ball round each segment's midpoint.

The bspline planner's round kernels (``roundkernels``, ``kernels``) project inside their compiled
loops; with this backend they take the compiled structures that ``kernel_data`` builds on first use
(the planner's own Python-level projections, the fill's coverage and the transitions' clearance
use the reference queries).  All lengths in metres.
"""

from __future__ import annotations

import numpy as np

from .meshquery import OUTSIDE_MIN_M, OUTSIDE_RATIO, MeshSamples, Projection

F32_SLACK_M = 1e-6          # open3d answers in float32: its distance is an upper bound within this


def closest_on_triangles(T: np.ndarray, P: np.ndarray):
    """Exact (float64) closest points on triangles T (N, 3, 3) to points P (N, 3), Ericson's region
    test vectorised: (squared distance (N,), area coordinates (N, 3))."""
    a, b, c = T[:, 0], T[:, 1], T[:, 2]
    ab, ac, ap = b - a, c - a, P - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = P - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = P - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    w = np.zeros((len(P), 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        s = va + vb + vc
        w[:, 1], w[:, 2] = vb / s, vc / s                         # inside (overwritten below where not)
        w[:, 0] = 1.0 - w[:, 1] - w[:, 2]
        done = np.zeros(len(P), bool)

        def put(mask, w0, w1, w2):
            m = mask & ~done
            w[m, 0], w[m, 1], w[m, 2] = w0[m], w1[m], w2[m]
            done[m] = True
        one, zero = np.ones(len(P)), np.zeros(len(P))
        put((d1 <= 0) & (d2 <= 0), one, zero, zero)
        put((d3 >= 0) & (d4 <= d3), zero, one, zero)
        t = d1 / (d1 - d3)
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), 1 - t, t, zero)
        put((d6 >= 0) & (d5 <= d6), zero, zero, one)
        t = d2 / (d2 - d6)
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), 1 - t, zero, t)
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        put((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), zero, 1 - t, t)
        put(~(s > 0), one, zero, zero)                             # degenerate: its first corner
    Q = np.einsum("ik,ikj->ij", w, T)
    return np.sum((Q - P) ** 2, axis=1), w


class ReferenceMeshQuery(MeshSamples):
    """Closest-point queries on a mesh with open3d and scipy (see the module docstring;
    ``meshquery.MeshSamples`` for the data kept)."""

    backend = "reference"

    def __init__(self, vertices_m: np.ndarray, faces: np.ndarray, vertex_normals: np.ndarray):
        import open3d as o3d
        from scipy.spatial import cKDTree
        super().__init__(vertices_m, faces, vertex_normals)
        self.corners = np.ascontiguousarray(self.vertices[self.faces])
        lo, hi = self.corners.min(axis=1), self.corners.max(axis=1)
        self._centre = 0.5 * (lo + hi)
        self._radius = 0.5 * float(np.linalg.norm(hi - lo, axis=1).max())
        self._tree = cKDTree(self._centre)
        self._origin = 0.5 * (self.box_m[0] + self.box_m[1])      # float32 relative to the box centre
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor((self.vertices - self._origin).astype(np.float32)),
                                  o3d.core.Tensor(self.faces.astype(np.uint32)))
        self._compiled = None

    @property
    def kernel_data(self):
        """The compiled structures of this mesh for the kernels that project inside their loops
        (built on first use; see the module docstring)."""
        if self._compiled is None:
            from .meshquery import MeshQuery
            self._compiled = MeshQuery(self.vertices, self.faces, self.vertex_normals)
        return self._compiled.kernel_data

    def points_index(self, P: np.ndarray, cell_m: float):
        """``ReferencePoints`` of P (cell_m is not used)."""
        return ReferencePoints(P)

    def closest(self, points: np.ndarray):
        """Exact closest points of (N, 3) points: (face (N,) int64, area coordinates (N, 3),
        distance (N,) m)."""
        import open3d as o3d
        P = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3))
        ans = self._scene.compute_closest_points(o3d.core.Tensor((P - self._origin).astype(np.float32)))
        q32 = ans["points"].numpy().astype(np.float64) + self._origin
        bound = np.linalg.norm(q32 - P, axis=1) + F32_SLACK_M + 1e-7 * np.linalg.norm(P - self._origin, axis=1)
        cand = self._tree.query_ball_point(P, bound + self._radius, return_sorted=False)
        n = np.fromiter((len(c) for c in cand), np.int64, len(P))
        row = np.repeat(np.arange(len(P)), n)
        face = np.fromiter((f for c in cand for f in c), np.int64, int(n.sum()))
        d2, w = closest_on_triangles(self.corners[face], P[row])
        order = np.lexsort((face, d2, row))                       # per point: nearest, then lowest face id
        first = order[np.r_[True, row[order][1:] != row[order][:-1]]]
        return face[first], w[first], np.sqrt(d2[first])

    def project(self, points: np.ndarray, outside_ratio: float = OUTSIDE_RATIO, outside_min_m: float = OUTSIDE_MIN_M,
                hint_face: np.ndarray | None = None, max_m: float = np.inf, trust_m: float = 0.0) -> Projection:
        """As ``MeshQuery.project`` (the exact search for every point; hint_face and trust_m are
        checked and otherwise ignored)."""
        P = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3))
        if not np.isfinite(P).all():
            raise ValueError("closest-point query failed (non-finite query points)")
        if hint_face is not None:
            hint = np.asarray(hint_face, np.int64).reshape(-1)
            if len(hint) != len(P) or (len(hint) and (hint.min() < -1 or hint.max() >= len(self.faces))):
                raise ValueError(f"hint_face: give one face in -1..{len(self.faces) - 1} per point")
        if not len(P):
            return Projection(np.empty((0, 3)), np.empty((0, 3)), np.empty(0, np.int64), np.empty(0),
                              np.empty(0, bool))
        face, w, d = self.closest(P)
        Q = np.einsum("ik,ikj->ij", w, self.corners[face])
        N = np.einsum("ik,ikj->ij", w, self.corner_normals[face])
        N /= np.linalg.norm(N, axis=1, keepdims=True)
        r = P - Q
        rn = np.einsum("ij,ij->i", r, N)
        outside = (np.maximum(d * d - rn * rn, 0.0) > (outside_ratio * d) ** 2) & (d > outside_min_m)
        far = d > max_m
        if far.any():
            Q[far], N[far], face[far], d[far], outside[far] = P[far], 0.0, -1, np.inf, True
        return Projection(Q, N, face, d, outside)


class ReferenceSegments:
    """Segments A[s] -> B[s] (S, 3) m of groups (S,) int: ``query`` answers as
    ``cellgrid.SegmentGrid.query`` (see the module docstring)."""

    def __init__(self, A: np.ndarray, B: np.ndarray, groups: np.ndarray):
        from scipy.spatial import cKDTree
        self.A, self.B = np.asarray(A, np.float64), np.asarray(B, np.float64)
        self.groups = np.asarray(groups, np.int64)
        self._by_group = {}
        for g in np.unique(self.groups):
            ids = np.flatnonzero(self.groups == g)
            mid = 0.5 * (self.A[ids] + self.B[ids])
            half = 0.5 * float(np.linalg.norm(self.B[ids] - self.A[ids], axis=1).max())
            self._by_group[int(g)] = (ids, cKDTree(mid), half)

    def _on(self, s: np.ndarray, X: np.ndarray):
        d = self.B[s] - self.A[s]
        t = np.clip(np.einsum("ij,ij->i", X - self.A[s], d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-30), 0, 1)
        foot = self.A[s] + t[:, None] * d
        return np.linalg.norm(X - foot, axis=1), foot, t

    def query(self, X: np.ndarray, groups, max_m: float = np.inf):
        """(distance (N,), inf where none; foot (N, 3), X where none; segment (N,), -1 where none;
        t (N,)) of the nearest segment of each point's group within max_m."""
        X = np.asarray(X, np.float64).reshape(-1, 3)
        qg = np.broadcast_to(np.asarray(groups, np.int64), (len(X),))
        dist, foot, seg, tt = np.full(len(X), np.inf), X.copy(), np.full(len(X), -1, np.int64), np.zeros(len(X))
        for g, (ids, tree, half) in self._by_group.items():
            rows = np.flatnonzero(qg == g)
            if not len(rows):
                continue
            _, j = tree.query(X[rows])
            d0, _, _ = self._on(ids[j], X[rows])                   # a first guess's distance bounds the search
            cand = tree.query_ball_point(X[rows], d0 * (1 + 1e-12) + half + 1e-12, return_sorted=False)
            n = np.fromiter((len(c) for c in cand), np.int64, len(rows))
            r = np.repeat(rows, n)
            s = ids[np.fromiter((k for c in cand for k in c), np.int64, int(n.sum()))]
            d, f, t = self._on(s, X[r])
            order = np.lexsort((s, d, r))
            first = order[np.r_[True, r[order][1:] != r[order][:-1]]]
            rr = r[first]
            dist[rr], foot[rr], seg[rr], tt[rr] = d[first], f[first], s[first], t[first]
        far = dist > max_m
        dist[far], foot[far], seg[far], tt[far] = np.inf, X[far], -1, 0.0
        return dist, foot, seg, tt


class ReferencePoints:
    """Points P (N, 3) m: ``near`` answers as ``cellgrid.PointGrid.near``."""

    def __init__(self, P: np.ndarray):
        from scipy.spatial import cKDTree
        self.P = np.asarray(P, np.float64).reshape(-1, 3)
        self.n = len(self.P)
        self._tree = cKDTree(self.P)

    def near(self, polylines: list[np.ndarray], lim_m: float) -> np.ndarray:
        """(N,) bool: the point lies within lim_m of a segment of the polylines (each (K_i, 3))."""
        segs = [(p[:-1], p[1:]) if len(p) > 1 else (p, p) for p in polylines if len(p)]
        hit = np.zeros(self.n, bool)
        if not segs or not self.n:
            return hit
        A = np.concatenate([a for a, _ in segs]).astype(np.float64)
        B = np.concatenate([b for _, b in segs]).astype(np.float64)
        cand = self._tree.query_ball_point(0.5 * (A + B), lim_m + 0.5 * np.linalg.norm(B - A, axis=1) + 1e-12,
                                           return_sorted=False)
        n = np.fromiter((len(c) for c in cand), np.int64, len(A))
        s = np.repeat(np.arange(len(A)), n)
        e = np.fromiter((k for c in cand for k in c), np.int64, int(n.sum()))
        d = B[s] - A[s]
        t = np.clip(np.einsum("ij,ij->i", self.P[e] - A[s], d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-30), 0, 1)
        within = np.linalg.norm(self.P[e] - (A[s] + t[:, None] * d), axis=1) <= lim_m
        hit[e[within]] = True
        return hit
