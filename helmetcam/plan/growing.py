"""Is a new point near a pass already laid?  A point set that only grows, round after round of
the planner (numba kernels).

``GrowingIndex`` answers, for the offset candidates of a round, whether a contact point of an
older pass of the same region lies within a distance (an offset folding round the end of a
shorter pass, or a shadow offset running back over the forward passes, would grind that ground
twice).  The passes behind the fronts only grow, so their points go into a hashed grid once, when
their pass joins the set: cells of the index's distance, a chain of points per cell (each point
keeps the index of the next one of its cell), cells found by an open-addressing table keyed by
the cell's integer coordinates.  A query looks at the 27 cells round its own and stops at the
first point close enough.  Lengths in metres.
"""

from __future__ import annotations

import numpy as np

from .cellgrid import _hash_slot
from .jit import njit

_OFF = np.int64(1 << 20)            # cell coordinates are offset by this and kept in 21 bits each
_MAXC = np.int64((1 << 21) - 1)


@njit(leaf=True)
def _cell(x, h):
    return min(max(np.int64(np.floor(x / h)) + _OFF, np.int64(0)), _MAXC)


@njit(leaf=True)
def _key(cx, cy, cz):
    return (cx << np.int64(42)) | (cy << np.int64(21)) | cz


@njit(leaf=True)
def _slot(key, mask):
    """The home slot of a cell key: its three 21-bit coordinates folded together first (the
    multiplicative hash keeps bits 17 and up of the product, which the x bits at 42 and up do not
    reach in a table of under 2^25 slots)."""
    return _hash_slot(key ^ (key >> np.int64(21)) ^ (key >> np.int64(42)), mask)


@njit
def _insert(keys, head, nxt, P, start, end, h):
    """Chain the points P[start:end] into their cells (table keys / head, links nxt); returns the
    number of table slots that became used."""
    mask = np.int64(len(keys) - 1)
    used = 0
    for i in range(start, end):
        k = _key(_cell(P[i, 0], h), _cell(P[i, 1], h), _cell(P[i, 2], h))
        slot = _slot(k, mask)
        while keys[slot] != -1 and keys[slot] != k:
            slot = (slot + 1) & mask
        if keys[slot] == -1:
            keys[slot] = k
            head[slot] = -1
            used += 1
        nxt[i] = head[slot]
        head[slot] = i
    return used


@njit
def _within(keys, head, nxt, P, grp, h, X, g, lim, ask):
    """(N,) bool: a point of group g[q] lies within lim (<= h) of X[q] (N, 3); asked only where
    ``ask`` (N,) (False elsewhere).  Of the 27 cells round the query's, those whose box lies
    farther than lim are skipped."""
    mask = np.int64(len(keys) - 1)
    lim2 = lim * lim
    out = np.zeros(X.shape[0], np.bool_)
    gap = np.empty((3, 3))                              # (axis, dx + 1): squared gap to that cell's box
    for q in range(X.shape[0]):
        if not ask[q]:
            continue
        x, y, z = X[q, 0], X[q, 1], X[q, 2]
        cx, cy, cz = _cell(x, h), _cell(y, h), _cell(z, h)
        for k, (v, c) in enumerate(((x, cx), (y, cy), (z, cz))):
            lo = (np.float64(c - _OFF)) * h                 # the query cell's lower face
            gap[k, 0] = (v - lo) ** 2
            gap[k, 1] = 0.0
            gap[k, 2] = (lo + h - v) ** 2
        found = False
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                gxy = gap[0, dx + 1] + gap[1, dy + 1]
                if gxy > lim2:
                    continue
                for dz in range(-1, 2):
                    if found:
                        break
                    if gxy + gap[2, dz + 1] > lim2:
                        continue
                    k = _key(cx + dx, cy + dy, cz + dz)
                    slot = _slot(k, mask)
                    while keys[slot] != -1 and keys[slot] != k:
                        slot = (slot + 1) & mask
                    if keys[slot] == -1:
                        continue
                    e = head[slot]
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
    point counts as running over these passes (the grid's cell; queries at most this far)."""

    def __init__(self, lim_m: float):
        self.lim_m = float(lim_m)
        self._reset()

    def _reset(self):
        self._count = 0                                           # passes[:_count] are in
        self._P = np.empty((1024, 3))
        self._grp = np.empty(1024, np.int64)
        self._nxt = np.empty(1024, np.int64)
        self._n = 0
        self._keys = np.full(1024, -1, np.int64)
        self._head = np.empty(1024, np.int64)
        self._used = 0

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
        m = sum(len(passes[i].points) for i in new)
        if self._n + m > len(self._P):                           # room for the points
            cap = max(2 * len(self._P), self._n + m)
            self._P = np.resize(self._P, (cap, 3))
            self._grp = np.resize(self._grp, cap)
            self._nxt = np.resize(self._nxt, cap)
        a = self._n
        self._P[a:a + m] = np.concatenate([passes[i].points for i in new])
        self._grp[a:a + m] = np.repeat([passes[i].region for i in new], [len(passes[i].points) for i in new])
        self._n += m
        if 2 * (self._used + m) > len(self._keys):              # a larger table: all points again
            size = len(self._keys)
            while 2 * (self._used + m) > size:
                size *= 2
            self._keys = np.full(size, -1, np.int64)
            self._head = np.empty(size, np.int64)
            self._used = _insert(self._keys, self._head, self._nxt, self._P, 0, self._n, self.lim_m)
        else:
            self._used += _insert(self._keys, self._head, self._nxt, self._P, a, self._n, self.lim_m)
        return self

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
        return _within(self._keys, self._head, self._nxt, self._P, self._grp, self.lim_m, X, g, float(within_m), ask)
