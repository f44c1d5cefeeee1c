"""Passes kept a line width apart: a new pass is cut where it would run over ground that a pass
beside it grinds already (numba kernels).

Offsets are exact to their own front, but a pass can still come nearer than d_w to another one:
where the passes of two shards meet at a slant near the rim, where an offset folds onto older
ground, or where a fill pass lies in a strip narrower than 2 d_w.  Such points are found with the
line-width measure itself (``metrics.nearest_line_widths``: the nearest point of a near-parallel
contact segment of another pass; one at that polyline's end does not count, so a pass continuing
another across a region boundary keeps its end), and cut.

``SegmentIndex`` holds the contact segments of a set of passes that grows round by round (the
planner's passes; cut passes lose segments, and their new ends count as ends): a dense grid over
a box, cells of d_w plus the longest chord, a chain of segments per cell (by midpoint), as
``growing.GrowingIndex`` does for points.  ``Keeper`` keeps the passes of a round apart from all
before them, one new pass after the other.  Lengths in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .cellgrid import dense_cells
from .growing import cell_of
from .jit import njit
from .metrics import END_TOL_M, MAX_ANGLE_DEG
from .widthkernel import parallel_distance

APART_TOL_M = 0.02e-3       # a new pass keeps at least d_w minus this from the near-parallel passes beside it
MAX_CELLS = 1 << 19
END_POINTS = 8              # an other pass's end is cut back by at most this many points per new pass


@njit
def _insert(head, nxt, A, B, start, end, lo, h, dims):
    """Chain the segments A[start:end] -> B[start:end] into the cells of their midpoints."""
    ny, nz = dims[1], dims[2]
    for i in range(start, end):
        mx, my, mz = 0.5 * (A[i, 0] + B[i, 0]), 0.5 * (A[i, 1] + B[i, 1]), 0.5 * (A[i, 2] + B[i, 2])
        c = (cell_of(mx, lo[0], h, dims[0]) * ny + cell_of(my, lo[1], h, ny)) * nz + cell_of(mz, lo[2], h, nz)
        nxt[i] = head[c]
        head[c] = i


@njit(leaf=True)
def _nearest_one(head, nxt, A, B, sp, first, last, active, lo, h, dims, px, py, pz, tx, ty, tz, own, pid_lo,
                 pid_hi, reach, cos_min, end_tol):
    """The distance from the point (px, py, pz) (unit feed (tx, ty, tz)) of pass ``own`` to the
    nearest active segment of another pass with id in [pid_lo, pid_hi), within ``cos_min`` of
    parallel and within ``reach`` (<= h minus half the longest segment); inf where none is, or
    where that nearest point is within end_tol of an end of its polyline."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    cx, cy, cz = cell_of(px, lo[0], h, nx), cell_of(py, lo[1], h, ny), cell_of(pz, lo[2], h, nz)
    best = math.inf
    at_end = False
    for ix in range(max(cx - 1, 0), min(cx + 1, nx - 1) + 1):
        for iy in range(max(cy - 1, 0), min(cy + 1, ny - 1) + 1):
            base = (ix * ny + iy) * nz
            for iz in range(max(cz - 1, 0), min(cz + 1, nz - 1) + 1):
                s = head[base + iz]
                while s >= 0:
                    if active[s] and sp[s] != own and pid_lo <= sp[s] < pid_hi:
                        d, t, L = parallel_distance(A, B, s, px, py, pz, tx, ty, tz, cos_min)
                        if d < best:
                            best = d
                            at_end = (first[s] and t * L < end_tol) or (last[s] and (1.0 - t) * L < end_tol)
                    s = nxt[s]
    if best <= reach and not at_end:
        return best
    return math.inf


@njit
def _nearest(head, nxt, A, B, sp, first, last, active, lo, h, dims, X, T, xp, pid_lo, pid_hi, reach, cos_min,
             end_tol):
    """(N,) ``_nearest_one`` of the points X (N, 3), unit feeds T, of the passes xp (N,)."""
    out = np.empty(X.shape[0])
    for i in range(X.shape[0]):
        out[i] = _nearest_one(head, nxt, A, B, sp, first, last, active, lo, h, dims, X[i, 0], X[i, 1], X[i, 2],
                              T[i, 0], T[i, 1], T[i, 2], xp[i], pid_lo, pid_hi, reach, cos_min, end_tol)
    return out


@njit
def _end_cuts(head, nxt, A, B, sp, first, last, active, lo, h, dims, P, T, p0, ka, kb, blo, bhi, j0, pid, qlo,
              qhi, lim, reach, cos_min, end_tol, max_points):
    """For the passes j0 .. pid - 1 (points P[p0[j] + i], unit tangents T, kept [ka[j], kb[j]),
    box blo[j]..bhi[j]) whose box meets [qlo, qhi]: how far their ends are cut back, each end
    while its point lies nearer than lim to pass pid (``_nearest_one``; at most max_points per
    end).  Returns (ids (m,), new a (m,), new b (m,)) of the passes cut."""
    ids = np.empty(pid - j0, np.int64)
    na = np.empty(pid - j0, np.int64)
    nb = np.empty(pid - j0, np.int64)
    m = 0
    for j in range(j0, pid):
        a, b = ka[j], kb[j]
        if b - a < 2:
            continue
        meet = True
        for k in range(3):
            if bhi[j, k] < qlo[k] or blo[j, k] > qhi[k]:
                meet = False
        if not meet:
            continue
        a1, b1 = a, b
        for _ in range(max_points):
            if a1 >= b1:
                break
            r = p0[j] + a1
            if _nearest_one(head, nxt, A, B, sp, first, last, active, lo, h, dims, P[r, 0], P[r, 1], P[r, 2],
                            T[r, 0], T[r, 1], T[r, 2], j, pid, pid + 1, reach, cos_min, end_tol) < lim:
                a1 += 1
            else:
                break
        for _ in range(max_points):
            if b1 <= a1:
                break
            r = p0[j] + b1 - 1
            if _nearest_one(head, nxt, A, B, sp, first, last, active, lo, h, dims, P[r, 0], P[r, 1], P[r, 2],
                            T[r, 0], T[r, 1], T[r, 2], j, pid, pid + 1, reach, cos_min, end_tol) < lim:
                b1 -= 1
            else:
                break
        if a1 != a or b1 != b:
            ids[m], na[m], nb[m] = j, a1, b1
            m += 1
    return ids[:m], na[:m], nb[:m]


def unit_tangents(P: np.ndarray) -> np.ndarray:
    """(K, 3) unit tangents of the polyline P (K, 3) (``np.gradient``, as the line-width measure)."""
    if len(P) < 2:
        return np.zeros((len(P), 3))
    T = np.empty_like(P)                                      # (np.gradient's directions, cheaper)
    T[1:-1] = P[2:] - P[:-2]
    T[0], T[-1] = P[1] - P[0], P[-1] - P[-2]
    return T / np.maximum(np.sqrt(np.einsum("ij,ij->i", T, T)), 1e-30)[:, None]


class SegmentIndex:
    """The contact segments of passes that join one by one (``add``: pass id = order of adding) and
    lose points only (``keep``), for ``nearest`` queries within ``reach_m``.  box_m: (lo (3,),
    hi (3,)) where the passes lie (grown by 2 cells; a segment outside goes into a border cell);
    seg_max_m: the longest segment there will be."""

    def __init__(self, reach_m: float, seg_max_m: float, box_m: tuple):
        self.reach_m = float(reach_m)
        lo, hi = (np.asarray(b, np.float64) for b in box_m)
        h, dims = dense_cells(hi - lo + 4 * (reach_m + seg_max_m), reach_m + seg_max_m, MAX_CELLS)
        self._lo, self._h, self._dims = lo - 2 * (reach_m + seg_max_m), float(h), dims
        self._head = np.full(int(np.prod(dims)), -1, np.int32)
        cap = 1024
        self._A, self._B = np.empty((cap, 3)), np.empty((cap, 3))
        self._sp = np.empty(cap, np.int64)
        self._first, self._last = np.empty(cap, np.bool_), np.empty(cap, np.bool_)
        self._active = np.empty(cap, np.bool_)
        self._nxt = np.empty(cap, np.int32)
        self._n = 0
        self.seg_max_m = float(seg_max_m)
        self._P, self._T = np.empty((cap, 3)), np.empty((cap, 3))       # all passes' points, flat
        self._np = 0
        self.points: list[np.ndarray] = []             # each pass's points as added
        self.tangents: list[np.ndarray] = []           # and their unit tangents (as the measure)
        self._seg0: list[int] = []                     # each pass's first segment
        # per pass: first point in the flat store, kept points [a, b), box corners
        self._p0, self._ka, self._kb = (np.zeros(64, np.int64) for _ in range(3))
        self._blo, self._bhi = np.zeros((64, 3)), np.zeros((64, 3))

    def add(self, P: np.ndarray, T: np.ndarray | None = None, _chain: bool = True) -> int:
        """Add the pass P (K, 3) (unit tangents T, or computed); returns its id."""
        P = np.ascontiguousarray(P, np.float64).reshape(-1, 3)
        m = max(len(P) - 1, 0)
        if self._n + m > len(self._A):
            cap = max(2 * len(self._A), self._n + m)
            for name in ("_A", "_B"):
                setattr(self, name, np.resize(getattr(self, name), (cap, 3)))
            for name in ("_sp", "_first", "_last", "_active", "_nxt"):
                setattr(self, name, np.resize(getattr(self, name), cap))
        a = self._n
        pid = len(self.points)
        if m:
            self._A[a:a + m], self._B[a:a + m] = P[:-1], P[1:]
            self._sp[a:a + m] = pid
            self._first[a:a + m] = False
            self._last[a:a + m] = False
            self._first[a], self._last[a + m - 1] = True, True
            self._active[a:a + m] = True
            self._n += m
            if _chain:
                _insert(self._head, self._nxt, self._A, self._B, a, self._n, self._lo, self._h, self._dims)
        T = unit_tangents(P) if T is None else T
        if self._np + len(P) > len(self._P):
            cap = max(2 * len(self._P), self._np + len(P))
            self._P, self._T = np.resize(self._P, (cap, 3)), np.resize(self._T, (cap, 3))
        self._P[self._np:self._np + len(P)], self._T[self._np:self._np + len(P)] = P, T
        if pid >= len(self._p0):
            cap = 2 * len(self._p0)
            self._p0, self._ka, self._kb = (np.resize(x, cap) for x in (self._p0, self._ka, self._kb))
            self._blo, self._bhi = np.resize(self._blo, (cap, 3)), np.resize(self._bhi, (cap, 3))
        self._p0[pid], self._ka[pid], self._kb[pid] = self._np, 0, len(P)
        self._blo[pid], self._bhi[pid] = (P.min(axis=0), P.max(axis=0)) if len(P) else (np.inf, -np.inf)
        self._np += len(P)
        self.points.append(P)
        self.tangents.append(T)
        self._seg0.append(a)
        return pid

    def add_many(self, passes: list[np.ndarray]) -> None:
        """``add`` each of the passes (each (K, 3)), their segments chained into the grid at once."""
        if not passes:
            return
        a = self._n
        for P in passes:
            self.add(P, _chain=False)
        _insert(self._head, self._nxt, self._A, self._B, a, self._n, self._lo, self._h, self._dims)

    @property
    def n(self) -> int:
        """Passes added."""
        return len(self.points)

    def kept_of(self, pid: int) -> tuple[int, int]:
        """Pass pid's kept points [a, b)."""
        return int(self._ka[pid]), int(self._kb[pid])

    def near_passes(self, lo: np.ndarray, hi: np.ndarray, first: int, end: int) -> np.ndarray:
        """The ids in [first, end) of the passes with 2 kept points or more whose box meets [lo, hi]."""
        j = np.arange(first, end)
        ok = ((self._kb[first:end] - self._ka[first:end] >= 2)
              & np.all((self._bhi[first:end] >= lo) & (self._blo[first:end] <= hi), axis=1))
        return j[ok]

    def end_cuts(self, j0: int, pid: int, qlo: np.ndarray, qhi: np.ndarray, lim: float, max_points: int):
        """``_end_cuts`` of the passes j0 .. pid - 1 against pass pid (ends counted as the measure does)."""
        return _end_cuts(self._head, self._nxt, self._A, self._B, self._sp, self._first, self._last, self._active,
                         self._lo, self._h, self._dims, self._P, self._T, self._p0, self._ka, self._kb, self._blo,
                         self._bhi, int(j0), int(pid), np.asarray(qlo, np.float64), np.asarray(qhi, np.float64),
                         float(lim), self.reach_m, float(np.cos(np.radians(MAX_ANGLE_DEG))), END_TOL_M,
                         int(max_points))

    def keep(self, pid: int, a: int, b: int) -> None:
        """Pass pid keeps its points [a, b) only (inside what it kept; b - a < 2: nothing)."""
        a0, b0 = self.kept_of(pid)
        if b - a < 2:
            a, b = a0, a0
        s0 = self._seg0[pid]
        self._active[s0 + a0:s0 + max(b0 - 1, a0)] = False
        if b - a >= 2:
            self._active[s0 + a:s0 + b - 1] = True
            self._first[s0 + a] = True
            self._last[s0 + b - 2] = True
        self._ka[pid], self._kb[pid] = a, b

    def nearest(self, X: np.ndarray, T: np.ndarray, xp, pid_lo: int = 0, pid_hi: int | None = None,
                ends_count: bool = False) -> np.ndarray:
        """(N,) the line-width measure's distance (inf: none within reach, or the nearest point
        at an end, unless ``ends_count``) from the points X (N, 3), unit feeds T, of the pass
        xp (N,) or one id, to the passes with ids in [pid_lo, pid_hi)."""
        X = np.ascontiguousarray(X, np.float64).reshape(-1, 3)
        if not len(X) or not self._n:
            return np.full(len(X), np.inf)
        xp = np.full(len(X), xp, np.int64) if np.ndim(xp) == 0 else np.ascontiguousarray(xp, np.int64)
        hi = len(self.points) if pid_hi is None else pid_hi
        return _nearest(self._head, self._nxt, self._A, self._B, self._sp, self._first, self._last, self._active,
                        self._lo, self._h, self._dims, X, np.ascontiguousarray(T, np.float64), xp, int(pid_lo),
                        int(hi), self.reach_m, float(np.cos(np.radians(MAX_ANGLE_DEG))),
                        0.0 if ends_count else END_TOL_M)


@dataclass(frozen=True)
class Kept:
    """``Keeper.add``'s answer: the new pass's pieces (index ranges [a, b), 2 points or more) and
    the earlier passes cut back from their ends, with what they keep: {pass id: (a, b)}."""

    pieces: list
    cut: dict


class Keeper:
    """Passes kept apart (see the module docstring): ``add`` a new pass, cut where it comes nearer
    than d_w - tol_m to a near-parallel pass added before it; with ``cut_others`` the earlier
    passes (not the first ``fixed``) are cut back from their ends where those come that near to
    the new one (the measure does not see their end from the new pass, but sees the new pass from
    their end); without (fill passes, which continue no pass), the earlier passes stay whole and
    their ends count.  Cut again until nothing is (a cut end can uncover a nearer point; at most
    ``max_rounds`` times)."""

    def __init__(self, d_w: float, box_m: tuple, seg_max_m: float, cut_others: bool = True, fixed: int = 0,
                 tol_m: float = APART_TOL_M, max_rounds: int = 4, apart_m: float | None = None):
        self.d_w, self.tol_m, self.cut_others, self.fixed, self.max_rounds = d_w, tol_m, cut_others, fixed, max_rounds
        self.lim_m = d_w - tol_m if apart_m is None else float(apart_m)      # (apart_m: keep this far instead)
        self.index = SegmentIndex(d_w, seg_max_m, box_m)

    def add_whole(self, P: np.ndarray, T: np.ndarray | None = None) -> int:
        """Add a pass as it is (the seeds, the passes before); returns its id."""
        return self.index.add(P, T)

    def add_all(self, passes: list[np.ndarray]) -> None:
        """Add passes (each (K, 3)) as they are, at once."""
        self.index.add_many(passes)

    def add(self, P: np.ndarray, lim_m: np.ndarray | None = None) -> Kept:
        """Add the new pass P (K, 3) cut where it runs over ground of the passes before it;
        lim_m: (K,) how far each point keeps (at most d_w; None: the keeper's)."""
        ix = self.index
        T = unit_tangents(P)
        pid = ix.add(P, T)
        lim = np.full(len(P), self.lim_m) if lim_m is None else np.asarray(lim_m, np.float64)
        pieces = [(0, len(P))] if len(P) >= 2 else []
        cut: dict = {}
        for _ in range(self.max_rounds):
            moved = False
            if pieces:
                sel = np.concatenate([np.arange(a, b) for a, b in pieces])
                close = np.zeros(len(P), bool)
                d = ix.nearest(P[sel], T[sel], pid, self.fixed, pid, ends_count=not self.cut_others)
                if self.fixed:                             # (their ends count: they are never cut back)
                    d = np.minimum(d, ix.nearest(P[sel], T[sel], pid, 0, self.fixed, ends_count=True))
                close[sel] = d < lim[sel]
                if close[sel].any():
                    pieces = [(a + r0, a + r1) for a, b in pieces for r0, r1 in _runs(~close[a:b]) if r1 - r0 >= 2]
                    ix.keep(pid, 0, 0)
                    self._reinsert(pid, pieces)
                    moved = True
            if self.cut_others and pieces:
                moved |= self._cut_ends(pid, cut, float(lim.max()))
            elif pieces:                                   # the others whole: the new pass yields
                gone = self._seen_from_others(pid, P, pieces, lim)
                if gone.any():
                    pieces = [(a + r0, a + r1) for a, b in pieces for r0, r1 in _runs(~gone[a:b]) if r1 - r0 >= 2]
                    ix.keep(pid, 0, 0)
                    self._reinsert(pid, pieces)
                    moved = True
            if not moved:
                break
        return Kept(pieces, cut)

    def _seen_from_others(self, pid: int, P: np.ndarray, pieces: list, lim: float) -> np.ndarray:
        """(K,) bool: the points of the new pass P (its kept ``pieces``) within lim[i] (K,) of a
        point of an earlier pass from which the measure sees the new pass nearer than that (the
        measure is not symmetric: from there the new pass may not look like an end, or may look
        near-parallel)."""
        ix = self.index
        lim_all, lim = lim, float(lim.max())
        pad = lim + ix.seg_max_m
        lo, hi = ix._blo[pid] - pad, ix._bhi[pid] + pad
        gone = np.zeros(len(P), bool)
        rows = [ix._p0[j] + np.arange(ix._ka[j], ix._kb[j]) for j in ix.near_passes(lo, hi, 0, pid).tolist()]
        if not rows:
            return gone
        r = np.concatenate(rows)
        X = ix._P[r]
        r = r[np.all((X >= lo) & (X <= hi), axis=1)]
        if not len(r):
            return gone
        d = ix.nearest(ix._P[r], ix._T[r], -1, pid, pid + 1)
        Q, dq = ix._P[r[d < lim]], d[d < lim]
        if not len(Q):
            return gone
        from scipy.spatial import cKDTree
        sel = np.concatenate([np.arange(a, b) for a, b in pieces])
        dist, k = cKDTree(Q).query(P[sel], distance_upper_bound=lim)
        hit = dist < lim
        # (from Q the new pass lies nearer than the point's own limit, and the point is that near)
        hit[hit] &= (dq[k[hit]] < lim_all[sel[hit]]) & (dist[hit] < lim_all[sel[hit]])
        gone[sel[hit]] = True
        return gone

    def _reinsert(self, pid: int, pieces: list) -> None:
        """Pass pid's kept pieces as active segments (its others deactivated)."""
        ix = self.index
        s0 = ix._seg0[pid]
        for a, b in pieces:
            ix._active[s0 + a:s0 + b - 1] = True
            ix._first[s0 + a] = True
            ix._last[s0 + b - 2] = True
        ix._ka[pid], ix._kb[pid] = (pieces[0][0], pieces[-1][1]) if pieces else (0, 0)

    def _cut_ends(self, pid: int, cut: dict, lim: float) -> bool:
        """Cut the earlier passes' ends back where they come nearer than lim to pass pid."""
        ix = self.index
        pad = lim + ix.seg_max_m                           # (the box of the pass as added: it only shrinks)
        ids, na, nb = ix.end_cuts(self.fixed, pid, ix._blo[pid] - pad, ix._bhi[pid] + pad, lim, END_POINTS)
        for j, a1, b1 in zip(ids.tolist(), na.tolist(), nb.tolist()):
            ix.keep(j, a1, b1)
            cut[j] = ix.kept_of(j)
        return bool(len(ids))


def _runs(mask: np.ndarray):
    """(start, end) of the runs of True in mask (K,) bool."""
    edge = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return zip(np.flatnonzero(edge == 1).tolist(), np.flatnonzero(edge == -1).tolist())
