"""Polylines: plane sections of a mesh, arc length, fixed-step resampling and exact
point-to-polyline distances with feet (for the line width).  The paper's equidistant
resampling (eq. 14-18) is ``kernels.step_many``.

All lengths metres; polylines are (N, 3) float64 arrays of points in order.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass

import numpy as np

from .jit import njit


def plane_section(vertices: np.ndarray, faces: np.ndarray, origin: np.ndarray, normal: np.ndarray,
                  ) -> list[np.ndarray]:
    """Section of a mesh with the plane (origin, normal): ordered polylines (list of (K, 3)).

    Each point lies on a mesh edge (exactly on the mesh).  Open chains end on the mesh boundary;
    closed chains repeat their first point at the end.
    """
    return level_set(vertices, faces, (vertices - origin) @ normal)


def level_set(vertices: np.ndarray, faces: np.ndarray, s: np.ndarray) -> list[np.ndarray]:
    """The zero level of the per-vertex field s (V,) on the mesh (linear on each triangle), as
    ordered polylines (list of (K, 3)); see ``plane_section``."""
    s = np.where(s == 0.0, 1e-15, s)
    sf = s[faces]
    cross = (sf.min(axis=1) < 0) & (sf.max(axis=1) > 0)
    fc = faces[cross]
    if not len(fc):
        return []
    nv = len(vertices)
    keys = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        a, b = fc[:, i], fc[:, j]
        ok = (s[a] < 0) != (s[b] < 0)
        keys.append(np.where(ok, np.minimum(a, b) * nv + np.maximum(a, b), -1))
    keys = np.stack(keys, axis=1)                                  # (Fc, 3), two valid per face
    valid = keys >= 0
    pair = np.sort(np.where(valid, keys, np.iinfo(np.int64).max), axis=1)[:, :2]
    uniq, inv = np.unique(pair.ravel(), return_inverse=True)
    inv = inv.reshape(-1, 2)
    a, b = uniq // nv, uniq % nv
    t = s[a] / (s[a] - s[b])
    P = vertices[a] + t[:, None] * (vertices[b] - vertices[a])
    # adjacency of crossing points through faces (each point has 1 or 2 faces)
    n = len(uniq)
    nbr = -np.ones((n, 2), np.int64)
    deg = np.zeros(n, np.int64)
    for u, v in inv:
        nbr[u, deg[u]] = v
        deg[u] += 1
        nbr[v, deg[v]] = u
        deg[v] += 1
    seen = np.zeros(n, bool)
    chains = []
    starts = list(np.flatnonzero(deg == 1)) + list(range(n))
    for s0 in starts:
        if seen[s0] or deg[s0] == 0:
            continue
        chain = [s0]
        seen[s0] = True
        prev, cur = -1, s0
        while True:
            nxt = -1
            for k in range(deg[cur]):
                c = nbr[cur, k]
                if c != prev and not seen[c]:
                    nxt = c
                    break
            if nxt < 0:
                if deg[cur] == 2 and s0 in nbr[cur] and len(chain) > 2:
                    chain.append(s0)                               # closed loop
                break
            seen[nxt] = True
            chain.append(nxt)
            prev, cur = cur, nxt
        if len(chain) >= 2:
            chains.append(P[np.array(chain)])
    return chains


def resample_fixed(P: np.ndarray, step_m: float) -> np.ndarray:
    """Points every ``step_m`` of arc length from the start of P (the remainder is dropped), as a
    plain raster planner does.  (n, 3)."""
    s_P = arc_length(P)
    return interpolate(P, s_P, np.arange(0.0, s_P[-1] + 1e-12, step_m))


def arc_length(P: np.ndarray) -> np.ndarray:
    """(N,) cumulative arc length of the polyline P (N, 3), starting at 0."""
    if len(P) < 2:
        return np.zeros(len(P))
    d = np.diff(P, axis=0)
    return np.concatenate(([0.0], np.cumsum(np.sqrt(np.einsum("ij,ij->i", d, d)))))


def split_rows(X: np.ndarray, lens) -> list[np.ndarray]:
    """The rows of X (sum lens, ...) cut into consecutive pieces of ``lens`` rows: a list of views
    (``np.split`` without its per-piece overhead: 5 us a piece there, a few hundred pieces a plan)."""
    out, a = [], 0
    for n in np.asarray(lens, np.int64).tolist():
        out.append(X[a:a + n])
        a += n
    return out


def ranks(lens) -> np.ndarray:
    """For pieces of ``lens`` (n,) consecutive rows: each row's index inside its piece, (sum lens,)
    int64 (0, 1, .., lens[0] - 1, 0, 1, ..)."""
    lens = np.asarray(lens, np.int64)
    return np.arange(int(lens.sum())) - np.repeat(np.cumsum(lens) - lens, lens)


def gradients(polylines: list[np.ndarray]) -> np.ndarray:
    """Tangents of several polylines at once, stacked (sum K_i, 3): ``np.gradient`` of each
    (central differences, one-sided at the ends; zero for a one-point polyline; empty
    polylines are skipped)."""
    polylines = [p for p in polylines if len(p)]
    if not polylines:
        return np.zeros((0, 3))
    P = np.ascontiguousarray(np.concatenate(polylines), np.float64)
    return tangents(P, np.cumsum(np.r_[0, [len(p) for p in polylines]]))


@njit
def tangents(P, starts):
    """``gradients`` of the polylines stacked in P (sum K_i, 3), polyline i rows
    starts[i]:starts[i + 1]: (sum K_i, 3), one compiled loop."""
    t = np.zeros_like(P)
    for i in range(starts.shape[0] - 1):
        a, b = starts[i], starts[i + 1]
        if b - a < 2:
            continue
        for k in range(3):
            t[a, k] = P[a + 1, k] - P[a, k]
            t[b - 1, k] = P[b - 1, k] - P[b - 2, k]
            for j in range(a + 1, b - 1):
                t[j, k] = 0.5 * (P[j + 1, k] - P[j - 1, k])
    return t


def interpolate(P: np.ndarray, s_P: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths s (M,) on the polyline P with cumulative arc length s_P."""
    return np.stack([np.interp(s, s_P, P[:, k]) for k in range(3)], axis=1)


@dataclass
class Feet:
    """distance: (N,) m; foot: (N, 3) closest points; seg: (N,) segment index (global);
    t: (N,) position on the segment in [0, 1]; at_end: (N,) the foot is a polyline end point."""

    distance: np.ndarray
    foot: np.ndarray
    seg: np.ndarray
    t: np.ndarray
    at_end: np.ndarray


PolylineData = namedtuple("PolylineData", "grid segment_start first last")
PolylineData.__doc__ = """What the kernels take of a ``PolylineSet`` (``PolylineSet.kernel_data``): its segment grid
(``cellgrid.GridData``), the first point of each segment (S,) and the first / last point flags
(N,)."""


class PolylineSet:
    """Exact Euclidean distance from points to a set of polylines (the neighbouring pass).

    polylines: list of (K_i, 3) arrays.  Segments join consecutive points of each polyline only;
    a one-point polyline is its point.  groups: optional int per polyline (0 to 2**20); a query then searches
    only the polylines of its own group.  cell_m: the grid cell (``cellgrid``), best about the
    distance the queries are answered at (default four times the median segment length)."""

    def __init__(self, polylines: list[np.ndarray], groups: list[int] | None = None,
                 cell_m: float | None = None):
        keep = [i for i, p in enumerate(polylines) if len(p)]
        lens = np.array([len(polylines[i]) for i in keep], np.int64)
        points = np.concatenate([polylines[i] for i in keep]).astype(np.float64) if keep else np.zeros((0, 3))
        self._setup(points, lens, None if groups is None else [groups[i] for i in keep], cell_m)

    @classmethod
    def from_concatenated(cls, points: np.ndarray, lens: np.ndarray, groups: list[int] | None = None,
                          cell_m: float | None = None) -> "PolylineSet":
        """The set of the polylines points[a_i:a_i + lens[i]] (stacked (sum lens, 3); lens > 0)."""
        self = cls.__new__(cls)
        self._setup(np.asarray(points, np.float64).reshape(-1, 3), np.asarray(lens, np.int64).reshape(-1), groups,
                    cell_m)
        return self

    def _setup(self, points: np.ndarray, lens: np.ndarray, groups, cell_m):
        from .cellgrid import SegmentGrid
        self.points = points
        self.grouped = groups is not None
        gr = np.array(groups if self.grouped else np.zeros(len(lens)), np.int64)
        if len(gr) and (gr.min() < 0 or gr.max() >= 1 << 20):
            raise ValueError("polyline groups must be integers in [0, 2**20)")
        if cell_m is None:
            last = np.zeros(len(points), bool)
            last[np.cumsum(lens) - 1] = True
            L = np.linalg.norm(np.diff(points, axis=0)[~last[:-1]], axis=1)
            cell_m = 4.0 * float(np.median(L[L > 0])) if np.any(L > 0) else 1e-3
        # segment s starts at point segment_start[s] (to the next point of its polyline), or is a
        # one-point polyline
        self.grid, self.first, self.last, self.segment_start = SegmentGrid.of_polylines(points, lens, gr, cell_m)

    @property
    def kernel_data(self) -> PolylineData:
        return PolylineData(self.grid.kernel_data, self.segment_start, self.first, self.last)

    def query(self, X: np.ndarray, groups: np.ndarray | None = None, max_m: float = np.inf) -> Feet:
        """Closest points on the polylines to X (N, 3), exact.  With groups, (N,) group of each
        point: only polylines of the same group are searched.  max_m: points with no polyline
        within it get distance inf (and their own position as foot, segment 0, at_end True)."""
        X = np.asarray(X, np.float64).reshape(-1, 3)
        if not np.isfinite(X).all():
            raise ValueError("polyline distance query with non-finite points")
        dist, foot, s, t = self.grid.query(X, self.group_index(len(X), groups), max_m)
        seg, at_end = self.segment_ends(s, t)
        return Feet(dist, foot, seg, t, at_end)

    def segment_ends(self, item: np.ndarray, t: np.ndarray):
        """For grid items (N,) (-1: none) and their parameters t (N,): (segment index (N,), the
        index of its first point, 0 where none; at_end (N,), the foot is a polyline end or none)."""
        from .kernels import feet_at_ends
        item = np.ascontiguousarray(item, np.int64)
        seg = np.where(item < 0, 0, self.segment_start[np.maximum(item, 0)]) if len(self.points) else \
            np.zeros(len(item), np.int64)
        return seg, feet_at_ends(self.segment_start, self.first, self.last, item,
                                 np.ascontiguousarray(t, np.float64))

    def group_index(self, n: int, groups) -> np.ndarray:
        """Group of each of n query points (a group with no polyline finds none)."""
        if self.grouped and groups is not None:
            return np.asarray(groups, np.int64).reshape(n)
        return np.zeros(n, np.int64)
