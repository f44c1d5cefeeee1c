"""Polylines: plane sections of a mesh, arc length, fixed-step resampling and exact
point-to-polyline distances with feet (for the line width).  The paper's equidistant
resampling (eq. 14-18) is ``passes.step_points``.

All lengths metres; polylines are (N, 3) float64 arrays of points in order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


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


def gradients(polylines: list[np.ndarray]) -> np.ndarray:
    """Tangents of several polylines at once, stacked (sum K_i, 3): ``np.gradient`` of each
    (central differences, one-sided at the ends; zero for a one-point polyline; empty
    polylines are skipped)."""
    polylines = [p for p in polylines if len(p)]
    if not polylines:
        return np.zeros((0, 3))
    P = np.concatenate(polylines)
    lens = np.array([len(p) for p in polylines])
    ends = np.cumsum(lens)
    starts = ends - lens
    t = np.zeros_like(P)
    t[1:-1] = 0.5 * (P[2:] - P[:-2])
    multi = lens > 1
    a, b = starts[multi], ends[multi] - 1
    t[a] = P[a + 1] - P[a]
    t[b] = P[b] - P[b - 1]
    t[starts[~multi]] = 0.0
    return t


def interpolate(P: np.ndarray, s_P: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths s (M,) on the polyline P with cumulative arc length s_P."""
    return np.stack([np.interp(s, s_P, P[:, k]) for k in range(3)], axis=1)


# cKDTree options for trees built every round and queried a few times: the sliding-midpoint
# build without the median split and node shrinking takes about half the time, same answers
QUICK_TREE = {"balanced_tree": False, "compact_nodes": False}


@dataclass
class Feet:
    """distance: (N,) m; foot: (N, 3) closest points; seg: (N,) segment index (global);
    t: (N,) position on the segment in [0, 1]; at_end: (N,) the foot is a polyline end point."""

    distance: np.ndarray
    foot: np.ndarray
    seg: np.ndarray
    t: np.ndarray
    at_end: np.ndarray


class PolylineSet:
    """Exact Euclidean distance from points to a set of polylines (the neighbouring pass).

    polylines: list of (K_i, 3) arrays.  Segments join consecutive points of each polyline only.
    """

    GROUP_GAP_M = 1e3   # groups are kept apart in a 4-D tree by this coordinate offset

    def __init__(self, polylines: list[np.ndarray], groups: list[int] | None = None):
        keep = [i for i, p in enumerate(polylines) if len(p)]
        polylines = [np.asarray(polylines[i], np.float64) for i in keep]
        gr = np.zeros(len(polylines)) if groups is None else np.asarray([groups[i] for i in keep], np.float64)
        self.points = np.concatenate(polylines) if polylines else np.zeros((0, 3))
        self.grouped = groups is not None
        starts = np.cumsum([0] + [len(p) for p in polylines])
        self.first = np.zeros(len(self.points), bool)
        self.last = np.zeros(len(self.points), bool)
        self.first[starts[:-1]] = True
        self.last[starts[1:] - 1] = True
        d = np.diff(self.points, axis=0) if len(self.points) > 1 else np.zeros((1, 3))
        self._dP = d
        self._den = np.maximum(np.einsum("ij,ij->i", d, d), 1e-30)
        self._isolated_any = bool(np.any(self.first & self.last))
        if self.grouped:
            g = np.repeat(gr, np.diff(starts)) * self.GROUP_GAP_M
            self.tree = cKDTree(np.column_stack((self.points, g)), **QUICK_TREE)
        else:
            self.tree = cKDTree(self.points, **QUICK_TREE)

    def query(self, X: np.ndarray, k: int = 3, groups: np.ndarray | None = None) -> Feet:
        """Closest points on the polylines to X (N, 3): checks the segments around the k nearest
        vertices (exact for points farther than about one vertex spacing from a sharp corner).
        With groups, (N,) group of each point: only polylines of the same group are searched."""
        P = self.points
        n = len(P)
        k = min(k, n)
        if self.grouped:
            _, idx = self.tree.query(np.column_stack((X, np.asarray(groups, np.float64) * self.GROUP_GAP_M)), k=k)
        else:
            _, idx = self.tree.query(X, k=k)
        idx = np.asarray(idx).reshape(len(X), k)
        # candidate segments (i, i+1): for each vertex the one before and the one after
        segs = np.concatenate([idx - 1, idx], axis=1)              # segment s joins s and s+1
        segs_c = np.clip(segs, 0, max(n - 2, 0))
        ok = (segs >= 0) & (segs < n - 1) & ~self.last[segs_c]     # no segment across polylines
        A = P[segs_c]
        AB = self._dP[segs_c]
        AX = X[:, None, :] - A
        t = np.clip(np.einsum("nkj,nkj->nk", AX, AB) / self._den[segs_c], 0.0, 1.0)
        R = AX - t[..., None] * AB                                 # X - foot
        d2 = np.einsum("nkj,nkj->nk", R, R)
        d2[~ok] = np.inf
        r = np.arange(len(X))
        j = np.argmin(d2, axis=1)
        best = d2[r, j]
        seg = segs_c[r, j]
        tt = t[r, j]
        foot = X - R[r, j]
        use_v = ~np.isfinite(best)
        if self._isolated_any:                                     # one-point polylines
            iso = self.first[idx] & self.last[idx]
            if iso.any():
                Dv = X[:, None, :] - P[idx]
                dv2 = np.where(iso, np.einsum("nkj,nkj->nk", Dv, Dv), np.inf)
                jv = np.argmin(dv2, axis=1)
                use_v = use_v | (dv2[r, jv] < best)
        if use_v.any():
            Dv = X[use_v][:, None, :] - P[idx[use_v]]
            dv2 = np.einsum("nkj,nkj->nk", Dv, Dv)
            jv = np.argmin(dv2, axis=1)
            iv = idx[use_v][np.arange(len(jv)), jv]
            foot[use_v] = P[iv]
            seg[use_v] = iv
            tt[use_v] = 0.0
            best[use_v] = dv2[np.arange(len(jv)), jv]
        dist = np.sqrt(best)
        at_end = use_v | ((tt <= 1e-9) & self.first[seg]) | ((tt >= 1 - 1e-9) & self.last[np.minimum(seg + 1, n - 1)])
        return Feet(dist, foot, seg, tt, at_end)
