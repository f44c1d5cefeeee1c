"""The one neighbour structure of the repair stage, shared by every sub-stage.

Each library call (Open3D's DBSCAN, boundary detection, normals, MLS) builds its own neighbour
search; at 200k points that costs more than the work itself.  Here one ``scipy.spatial.cKDTree``
is built over the input points and one k-nearest-neighbour query is made; every later stage
works on a subset of those points and reuses the lists through an index map (points that were
removed drop out of the lists, marked -1).  Ball queries of later stages use the same tree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Neighbours:
    """k-nearest-neighbour lists over a subset of the points of one KD-tree.

    tree:   ``cKDTree`` over all input points (``tree.data``, metres).
    orig:   (N,) int64 index of each current point in the tree's points.
    local:  (M,) int64 current index of each tree point, -1 when not in the subset.
    idx:    (N, k) int64 current index of the neighbours, sorted by distance, -1 where the
            neighbour was removed or is farther than the search radius; column 0 is the point.
    dist:   (N, k) float64 distances (metres), ``inf`` where ``idx`` is -1.
    """

    tree: object
    orig: np.ndarray
    local: np.ndarray
    idx: np.ndarray
    dist: np.ndarray

    @classmethod
    def build(cls, points_m: np.ndarray, k: int, radius_m: float) -> tuple["Neighbours", np.ndarray]:
        """Build the tree over points (N,3) m and query the k nearest within ``radius_m``.

        The current points are put in the tree's leaf order (spatially coherent, so the later
        gathers of neighbour coordinates stay in cache).  Returns (graph, order): current point i
        is input point ``order[i]``.
        """
        from scipy.spatial import cKDTree
        tree = cKDTree(points_m)
        n = len(points_m)
        order = np.asarray(tree.indices, np.int64)
        k = int(min(k, n))
        dist, oi = tree.query(points_m[order], k=k, workers=-1, distance_upper_bound=radius_m)
        local = np.empty(n, np.int64)
        local[order] = np.arange(n)
        bad = oi >= n
        idx = local[np.minimum(oi, n - 1)]
        idx[bad] = -1
        dist[bad] = np.inf
        return cls(tree, order, local, idx, dist), order

    def __len__(self) -> int:
        return len(self.orig)

    @property
    def valid(self) -> np.ndarray:
        """(N, k) bool: the neighbour entry exists."""
        return self.idx >= 0

    def subset(self, keep: np.ndarray) -> "Neighbours":
        """The graph restricted to the current points ``keep`` (bool mask or index array)."""
        keep_idx = np.flatnonzero(keep) if keep.dtype == bool else np.asarray(keep, np.int64)
        remap = np.full(len(self.orig), -1, np.int64)
        remap[keep_idx] = np.arange(len(keep_idx))
        idx = self.idx[keep_idx]
        new = np.where(idx >= 0, remap[np.maximum(idx, 0)], -1)
        dist = np.where(new >= 0, self.dist[keep_idx], np.inf)
        orig = self.orig[keep_idx]
        local = np.full(len(self.local), -1, np.int64)
        local[orig] = np.arange(len(orig))
        return Neighbours(self.tree, orig, local, new, dist)

    def ball(self, centres_m: np.ndarray, radius_m) -> np.ndarray:
        """Current indices of the points within ``radius_m`` of any of ``centres_m`` (K,3), unique."""
        hits = self.tree.query_ball_point(np.atleast_2d(centres_m), radius_m, return_sorted=False)
        if len(hits) == 0:
            return np.empty(0, np.int64)
        flat = np.fromiter((j for h in hits for j in h), np.int64)
        cur = self.local[unique(flat)]
        return cur[cur >= 0]

    def components(self, threshold_m: float, members: np.ndarray | None = None) -> tuple[int, np.ndarray]:
        """Connected components of the graph with edges shorter than ``threshold_m``.

        members: optional (N,) bool, only these points and edges between them take part.
        Returns (count, labels (N,) int64; -1 for non-members).
        """
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import connected_components
        n = len(self.orig)
        if members is None:
            sub = np.arange(n)
            idx = self.idx
            ok = (self.dist < threshold_m) & (idx >= 0)
        else:
            sub = np.flatnonzero(members)
            remap = np.full(n, -1, np.int64)
            remap[sub] = np.arange(len(sub))
            idx = self.idx[sub]
            ok = (self.dist[sub] < threshold_m) & (idx >= 0)
            idx = remap[np.where(ok, idx, 0)]
            ok &= idx >= 0
        m, k = idx.shape
        cols = np.where(ok, idx, np.arange(m)[:, None])  # a missing edge becomes a self loop
        # float64 weights: csgraph works in float64 and would convert (and re-sort) any other type
        g = csr_matrix((np.ones(m * k), cols.ravel(), np.arange(0, m * k + 1, k)), shape=(m, m))
        count, lab = connected_components(g, directed=True, connection="weak")
        out = np.full(n, -1, np.int64)
        out[sub] = lab
        return count, out


def voxel_grid(points_m: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The working grid: (centroids (G,3) metres, cell (N,) int64 of each point)."""
    key = ((points_m - points_m.min(0)) / voxel_m).astype(np.int64)       # >= 0: truncation is the floor
    dims = key.max(0) + 1
    flat = (key[:, 0] * dims[1] + key[:, 1]) * dims[2] + key[:, 2]
    _, inv, cnt = np.unique(flat, return_inverse=True, return_counts=True)
    g = len(cnt)
    cen = np.stack([np.bincount(inv, points_m[:, j], g) for j in range(3)], 1) / cnt[:, None]
    return cen, inv.reshape(-1)


def unique(a: np.ndarray) -> np.ndarray:
    """The sorted distinct values of the 1-D array a (``np.unique`` by a plain sort: numpy 2's
    hash-based ``np.unique`` is several times slower on index arrays)."""
    a = np.sort(a)
    return a[np.r_[True, a[1:] != a[:-1]]] if len(a) else a


def members_by_label(labels: np.ndarray, n: int) -> list[np.ndarray]:
    """For each label 0..n-1, the indices (int64, ascending) of the entries of ``labels`` (N,)
    carrying it (one stable sort; entries with other labels, e.g. -1, are left out)."""
    order = np.argsort(labels, kind="stable")
    cuts = np.searchsorted(labels[order], np.arange(n + 1))
    return [order[cuts[h]:cuts[h + 1]] for h in range(n)]


def ball(tree, q: np.ndarray, r: float) -> np.ndarray:
    """Unique indices of the points of ``tree`` (anything with ``query_ball_point``) within r of
    any query point q (K,3) metres."""
    q = np.atleast_2d(q)
    if len(q) == 0:
        return np.empty(0, np.int64)
    hits = tree.query_ball_point(q, r, return_sorted=False)
    return unique(np.concatenate([np.asarray(h, np.int64) for h in hits]))
