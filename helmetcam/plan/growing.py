"""Is a new point near a pass already laid?  A point set that only grows, round after round of
the planner (numba kernels).

``GrowingIndex`` answers, for the offset candidates of a round, whether a contact point of an
older pass of the same region lies within a distance (an offset folding round the end of a
shorter pass, or a shadow offset running back over the forward passes, would grind that ground
twice).  The passes behind the fronts only grow, so their points go into a grid once, when their
pass joins the set: a dense grid over a box (the mesh's, given, or that of the first points),
cells of the index's distance (larger where the box would need more than ``MAX_CELLS``), a
chain of points per cell (each point keeps the index of the next one of its cell).  A point
outside the box goes into the nearest border cell (the test of a point is exact, so that only
costs time).  A query looks at the 27 cells round its own and stops at the first point close
enough.  Lengths in metres.
"""

from __future__ import annotations

import numpy as np

from .cellgrid import dense_cells
from .jit import njit

MAX_CELLS = 1 << 19                 # 2 MB of chain heads at most (a new index fills them all)


@njit(leaf=True)
def cell_of(v, lo, h, n):
    """The cell (0 .. n - 1, clamped) of coordinate v along an axis of origin lo, cell h."""
    return min(max(np.int64(np.floor((v - lo) / h)), np.int64(0)), n - 1)


@njit
def _insert(head, nxt, P, start, end, lo, h, dims):
    """Chain the points P[start:end] into their cells (heads ``head``, links nxt)."""
    ny, nz = dims[1], dims[2]
    for i in range(start, end):
        c = ((cell_of(P[i, 0], lo[0], h, dims[0]) * ny + cell_of(P[i, 1], lo[1], h, ny)) * nz
             + cell_of(P[i, 2], lo[2], h, nz))
        nxt[i] = head[c]
        head[c] = i


@njit
def _within(head, nxt, P, grp, lo, h, dims, X, g, lim, ask):
    """(N,) bool: a point of group g[q] lies within lim (<= h) of X[q] (N, 3); asked only where
    ``ask`` (N,) (False elsewhere)."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    lim2 = lim * lim
    out = np.zeros(X.shape[0], np.bool_)
    for q in range(X.shape[0]):
        if not ask[q]:
            continue
        x, y, z = X[q, 0], X[q, 1], X[q, 2]
        cx, cy, cz = cell_of(x, lo[0], h, nx), cell_of(y, lo[1], h, ny), cell_of(z, lo[2], h, nz)
        found = False
        for ix in range(max(cx - 1, 0), min(cx + 1, nx - 1) + 1):
            for iy in range(max(cy - 1, 0), min(cy + 1, ny - 1) + 1):
                base = (ix * ny + iy) * nz
                for iz in range(max(cz - 1, 0), min(cz + 1, nz - 1) + 1):
                    if found:
                        break
                    e = head[base + iz]
                    while e >= 0:
                        if grp[e] == g[q]:
                            ex, ey, ez = x - P[e, 0], y - P[e, 1], z - P[e, 2]
                            if ex * ex + ey * ey + ez * ez <= lim2:
                                found = True
                                break
                        e = nxt[e]
        out[q] = found
    return out


class GrowingIndex:
    """Which points lie near the contact points of their own region among a set of passes that
    only grows from round to round: the first n passes of the planner's list (``grow_to``; a
    smaller n than the last starts the index afresh).  lim_m: the distance below which a new
    point counts as running over these passes (queries at most this far; the grid's cells are
    at least that large).  box_m: (lo (3,), hi (3,)) where the points lie (the mesh's box), or
    None: the box of the first points added; either grown by 2 lim_m on every side."""

    def __init__(self, lim_m: float, box_m: tuple | None = None):
        self.lim_m = float(lim_m)
        self._box = None if box_m is None else (np.asarray(box_m[0], np.float64), np.asarray(box_m[1], np.float64))
        self._reset()

    def _reset(self):
        self._count = 0                                           # passes[:_count] are in
        self._P = np.empty((1024, 3))
        self._grp = np.empty(1024, np.int64)
        self._nxt = np.empty(1024, np.int32)
        self._n = 0
        self._head = None                                         # the grid: made with the first points

    def _grid(self, P: np.ndarray) -> None:
        lo, hi = self._box if self._box is not None else (P.min(axis=0), P.max(axis=0))
        lo, hi = lo - 2 * self.lim_m, hi + 2 * self.lim_m
        h, dims = dense_cells(hi - lo, self.lim_m, MAX_CELLS)
        self._lo, self._h, self._dims = lo, float(h), dims
        self._head = np.full(int(np.prod(dims)), -1, np.int32)

    def grow_to(self, passes: list, n: int) -> "GrowingIndex":
        """Make the set passes[:n] (each with ``points`` (K, 3) and ``region``): the passes from the
        last call's n on are added (the planner appends its passes round by round, so the older
        passes are always a leading part of its list)."""
        if n < self._count:
            self._reset()
        new = [i for i in range(self._count, n) if len(passes[i].points)]
        self._count = max(self._count, n)
        if not new:
            return self
        self._append(np.concatenate([passes[i].points for i in new]),
                     np.repeat([passes[i].region for i in new], [len(passes[i].points) for i in new]))
        return self

    def add(self, P: np.ndarray, region: int) -> "GrowingIndex":
        """Add the points P (K, 3) as contact points of ``region`` besides the passes: ground that
        another region's pass grinds (the seed, which both sides of E1 start from, belongs to the
        +X side).  They stay until a ``grow_to`` with a smaller n starts the index afresh."""
        P = np.asarray(P, np.float64).reshape(-1, 3)
        if len(P):
            self._append(P, np.full(len(P), int(region), np.int64))
        return self

    def _append(self, P: np.ndarray, grp: np.ndarray) -> None:
        """Chain the points P (m, 3) of the regions grp (m,) into the grid (made with the first points)."""
        m = len(P)
        if self._n + m > len(self._P):                           # room for the points
            cap = max(2 * len(self._P), self._n + m)
            self._P = np.resize(self._P, (cap, 3))
            self._grp = np.resize(self._grp, cap)
            self._nxt = np.resize(self._nxt, cap)
        a = self._n
        self._P[a:a + m] = P
        self._grp[a:a + m] = grp
        self._n += m
        if self._head is None:
            self._grid(self._P[a:a + m])
        _insert(self._head, self._nxt, self._P, a, self._n, self._lo, self._h, self._dims)

    def near(self, X: np.ndarray, regions, within_m: float, ask: np.ndarray | None = None) -> np.ndarray:
        """(N,) bool: a contact point of the set in the region ``regions`` (N,) (or one int for
        all) of the point X (N, 3) lies within ``within_m`` (at most ``lim_m``).  ask: (N,) bool,
        the points to look at (the others come back False); all when None."""
        X = np.ascontiguousarray(np.asarray(X, np.float64).reshape(-1, 3))
        if within_m > self.lim_m * (1 + 1e-12):
            raise ValueError(f"GrowingIndex.near: within_m {within_m} exceeds the index's {self.lim_m}")
        if not self._n or not len(X):
            return np.zeros(len(X), bool)
        g = np.ascontiguousarray(np.broadcast_to(np.asarray(regions, np.int64), (len(X),)))
        ask = np.ones(len(X), np.bool_) if ask is None else np.ascontiguousarray(ask, np.bool_).reshape(len(X))
        return _within(self._head, self._nxt, self._P, self._grp, self._lo, self._h, self._dims, X, g,
                       float(within_m), ask)
