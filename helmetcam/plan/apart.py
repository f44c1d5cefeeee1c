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
``growing.GrowingIndex`` does for points.  ``Keeper`` keeps new passes apart from all before
them, one new pass after the other; ``Keeper.add_each`` does it for all the new passes of a
planner round in one compiled call (``keep_passes``), the index's arrays (``SegmentData``)
updated in place.  Lengths in metres.
"""

from __future__ import annotations

import math
from collections import namedtuple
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

SegmentData = namedtuple("SegmentData", "head nxt A B sp first last active lo h dims P T p0 ka kb blo bhi seg0 "
                                        "counts")
SegmentData.__doc__ = """``SegmentIndex``'s arrays, as the kernels take them (updated in place): the
grid (chain heads ``head`` (cells,) int32, origin lo (3,) m, cell h m, dims (3,) int64); per
segment (capacity S): links nxt (S,) int32, ends A -> B (S, 3) m, pass sp (S,) int64, flags
first / last (S,) bool (the segment opens / closes a kept run of its pass), active (S,) bool; per
point (capacity N, all passes' points stacked): P (N, 3) m, unit tangents T (N, 3); per pass
(capacity M): first point p0 (M,) int64 in P, kept points [ka, kb) (M,) int64 (of its own
points), box corners blo, bhi (M, 3) m (as added), first segment seg0 (M,) int64; counts (3,)
int64: segments, points and passes in use."""
KeepSettings = namedtuple("KeepSettings", "lim_m pad_m fixed cut_others max_rounds end_points reach_m cos_min "
                                          "end_tol_m")
KeepSettings.__doc__ = """How ``keep_passes`` keeps passes apart (see ``Keeper``): the distance lim_m
(m) a new pass keeps; pad_m = lim_m + the longest segment (m, the reach of a pass's box); the
first ``fixed`` passes are never cut back, and their ends count; cut_others (bool): the earlier
passes' ends are cut back (else the new pass yields where they see it too near); at most
max_rounds rounds of cuts per new pass, at most end_points points per end and round; the
measure's reach_m (m), |cos| of its largest angle ``cos_min`` and its end tolerance end_tol_m (m)."""
KeptPasses = namedtuple("KeptPasses", "piece_starts piece_a piece_b cut")
KeptPasses.__doc__ = """``keep_passes``'s answer for its n new passes: new pass i keeps the pieces
piece_starts[i] .. piece_starts[i + 1] - 1 ((n + 1,) int64), each its points [piece_a, piece_b)
(int64; 2 points or more); cut (m,) int64: the earlier passes cut back from their ends, in the
order of their first cut (what they keep: the index's ka, kb)."""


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


@njit(leaf=True)
def _near(ix, r, own, pid_lo, pid_hi, reach, cos_min, end_tol):
    """``_nearest_one`` of the stored point r (``SegmentData`` ix) of pass ``own``."""
    P, T = ix.P, ix.T
    return _nearest_one(ix.head, ix.nxt, ix.A, ix.B, ix.sp, ix.first, ix.last, ix.active, ix.lo, ix.h, ix.dims,
                        P[r, 0], P[r, 1], P[r, 2], T[r, 0], T[r, 1], T[r, 2], own, pid_lo, pid_hi, reach, cos_min,
                        end_tol)


@njit
def nearest_points(ix, X, T, xp, pid_lo, pid_hi, reach, cos_min, end_tol):
    """(N,) ``_nearest_one`` in the index ix (``SegmentData``) of the points X (N, 3) m, unit feeds
    T (N, 3), of the passes xp (N,) int64, to the passes with ids in [pid_lo, pid_hi)."""
    out = np.empty(X.shape[0])
    for i in range(X.shape[0]):
        out[i] = _nearest_one(ix.head, ix.nxt, ix.A, ix.B, ix.sp, ix.first, ix.last, ix.active, ix.lo, ix.h,
                              ix.dims, X[i, 0], X[i, 1], X[i, 2], T[i, 0], T[i, 1], T[i, 2], xp[i], pid_lo, pid_hi,
                              reach, cos_min, end_tol)
    return out


@njit
def append_passes(ix, P, T, starts):
    """Add the passes P[starts[i]:starts[i + 1]] (K_i, 3) m, unit tangents T, to the index ix (a
    ``SegmentData`` with room for them), their segments chained into the grid; returns the id of
    the first."""
    pid0 = ix.counts[2]
    for i in range(starts.shape[0] - 1):
        _append(ix, P, T, starts[i], starts[i + 1])
    return pid0


@njit
def _append(ix, P, T, a, b):
    """Add the pass P[a:b] (unit tangents T[a:b]) to ix (room for it made); returns its id."""
    n, q, pid = ix.counts[0], ix.counts[1], ix.counts[2]
    k = b - a
    m = max(k - 1, 0)
    for i in range(m):
        for c in range(3):
            ix.A[n + i, c] = P[a + i, c]
            ix.B[n + i, c] = P[a + i + 1, c]
        ix.sp[n + i] = pid
        ix.first[n + i] = False
        ix.last[n + i] = False
        ix.active[n + i] = True
    if m:
        ix.first[n] = True
        ix.last[n + m - 1] = True
        _insert(ix.head, ix.nxt, ix.A, ix.B, n, n + m, ix.lo, ix.h, ix.dims)
    for c in range(3):
        lo, hi = math.inf, -math.inf
        for i in range(k):
            ix.P[q + i, c] = P[a + i, c]
            ix.T[q + i, c] = T[a + i, c]
            lo, hi = min(lo, P[a + i, c]), max(hi, P[a + i, c])
        ix.blo[pid, c], ix.bhi[pid, c] = lo, hi
    ix.p0[pid], ix.ka[pid], ix.kb[pid], ix.seg0[pid] = q, 0, k, n
    ix.counts[0], ix.counts[1], ix.counts[2] = n + m, q + k, pid + 1
    return pid


@njit
def keep_range(ix, pid, a, b):
    """Pass pid keeps its points [a, b) only (inside what it kept; b - a < 2: nothing): its
    segments there active, their first and last flagged (``SegmentIndex.keep``)."""
    a0, b0 = ix.ka[pid], ix.kb[pid]
    if b - a < 2:
        a, b = a0, a0
    s0 = ix.seg0[pid]
    for s in range(s0 + a0, s0 + max(b0 - 1, a0)):
        ix.active[s] = False
    if b - a >= 2:
        for s in range(s0 + a, s0 + b - 1):
            ix.active[s] = True
        ix.first[s0 + a] = True
        ix.last[s0 + b - 2] = True
    ix.ka[pid], ix.kb[pid] = a, b


@njit
def _set_pieces(ix, pid, pa, pb, m):
    """Pass pid keeps its m pieces [pa[i], pb[i]) only (as active segments)."""
    keep_range(ix, pid, 0, 0)
    s0 = ix.seg0[pid]
    for i in range(m):
        for s in range(s0 + pa[i], s0 + pb[i] - 1):
            ix.active[s] = True
        ix.first[s0 + pa[i]] = True
        ix.last[s0 + pb[i] - 2] = True
    if m:
        ix.ka[pid], ix.kb[pid] = pa[0], pb[m - 1]
    else:
        ix.ka[pid], ix.kb[pid] = 0, 0


@njit
def _split(pa, pb, m, drop):
    """The runs of 2 points or more of the pieces [pa[i], pb[i]) (i < m) without the points where
    ``drop`` (K,) bool; written to pa, pb, returns their count."""
    na, nb = np.empty(drop.shape[0], np.int64), np.empty(drop.shape[0], np.int64)
    c = 0
    for i in range(m):
        r = pa[i]
        while r < pb[i]:
            if drop[r]:
                r += 1
                continue
            r0 = r
            while r < pb[i] and not drop[r]:
                r += 1
            if r - r0 >= 2:
                na[c], nb[c] = r0, r
                c += 1
    pa[:c], pb[:c] = na[:c], nb[:c]
    return c


@njit
def _cut_ends(ix, pid, s, cut, n_cut, seen):
    """Cut the ends of the passes s.fixed .. pid - 1 back while they lie nearer than s.lim_m to
    pass pid (at most s.end_points points per end; only passes whose box meets pid's, grown by
    s.pad_m); their ids go to cut[n_cut:] (first time only, ``seen``).  Returns (cut any, n_cut)."""
    moved = False
    for j in range(s.fixed, pid):
        a, b = ix.ka[j], ix.kb[j]
        if b - a < 2:
            continue
        meet = True
        for k in range(3):
            if ix.bhi[j, k] < ix.blo[pid, k] - s.pad_m or ix.blo[j, k] > ix.bhi[pid, k] + s.pad_m:
                meet = False
        if not meet:
            continue
        a1, b1 = a, b
        for _ in range(s.end_points):
            if a1 >= b1:
                break
            if _near(ix, ix.p0[j] + a1, j, pid, pid + 1, s.reach_m, s.cos_min, s.end_tol_m) < s.lim_m:
                a1 += 1
            else:
                break
        for _ in range(s.end_points):
            if b1 <= a1:
                break
            if _near(ix, ix.p0[j] + b1 - 1, j, pid, pid + 1, s.reach_m, s.cos_min, s.end_tol_m) < s.lim_m:
                b1 -= 1
            else:
                break
        if a1 != a or b1 != b:
            keep_range(ix, j, a1, b1)
            if not seen[j]:
                seen[j] = True
                cut[n_cut] = j
                n_cut += 1
            moved = True
    return moved, n_cut


@njit
def _seen_from_others(ix, pid, k, pa, pb, m, s):
    """(k,) bool: the points of the new pass pid (k points; its m kept pieces [pa, pb)) within s.lim_m of a
    kept point of an earlier pass (in pid's box grown by s.pad_m) from which the measure sees
    pass pid nearer than s.lim_m (the measure is not symmetric: from there the new pass may not
    look like an end, or may look near-parallel)."""
    q0 = ix.p0[pid]
    gone = np.zeros(k, np.bool_)
    lo, hi = np.empty(3), np.empty(3)
    for c in range(3):
        lo[c], hi[c] = ix.blo[pid, c] - s.pad_m, ix.bhi[pid, c] + s.pad_m
    Q = np.empty((0, 3))
    nq = 0
    for j in range(pid):
        if ix.kb[j] - ix.ka[j] < 2:
            continue
        meet = True
        for c in range(3):
            if not (ix.bhi[j, c] >= lo[c] and ix.blo[j, c] <= hi[c]):
                meet = False
        if not meet:
            continue
        for r in range(ix.p0[j] + ix.ka[j], ix.p0[j] + ix.kb[j]):
            inside = True
            for c in range(3):
                if not (ix.P[r, c] >= lo[c] and ix.P[r, c] <= hi[c]):
                    inside = False
            if inside and _near(ix, r, -1, pid, pid + 1, s.reach_m, s.cos_min, s.end_tol_m) < s.lim_m:
                if nq == Q.shape[0]:
                    grown = np.empty((max(16, 2 * nq), 3))
                    grown[:nq] = Q[:nq]
                    Q = grown
                Q[nq] = ix.P[r]
                nq += 1
    if nq == 0:
        return gone
    lim2 = s.lim_m * s.lim_m
    for i in range(m):
        for r in range(pa[i], pb[i]):
            x, y, z = ix.P[q0 + r, 0], ix.P[q0 + r, 1], ix.P[q0 + r, 2]
            for e in range(nq):
                dx, dy, dz = x - Q[e, 0], y - Q[e, 1], z - Q[e, 2]
                d2 = dx * dx + dy * dy + dz * dz
                if d2 < lim2 and math.sqrt(d2) < s.lim_m:
                    gone[r] = True
                    break
    return gone


@njit
def keep_passes(ix, P, T, starts, s):
    """Add the new passes P[starts[i]:starts[i + 1]] (K_i, 3) m (unit tangents T) to the index ix
    (a ``SegmentData`` with room for them), one after the other, each cut where it comes nearer
    than s.lim_m to a near-parallel pass before it (``Keeper``; s: ``KeepSettings``), the earlier
    passes' ends cut back (s.cut_others) or the new pass yielding where they see it too near;
    cut again until nothing is (s.max_rounds times at most).  Returns ``KeptPasses``."""
    n = starts.shape[0] - 1
    cap = 0
    for i in range(n):
        cap += (starts[i + 1] - starts[i]) // 2 + 1
    out_s = np.zeros(n + 1, np.int64)
    out_a, out_b = np.empty(cap, np.int64), np.empty(cap, np.int64)
    seen = np.zeros(ix.counts[2] + n, np.bool_)
    cut = np.empty(ix.counts[2] + n, np.int64)
    n_cut = 0
    c = 0
    for i in range(n):
        a0 = starts[i]
        k = starts[i + 1] - a0
        pid = _append(ix, P, T, a0, starts[i + 1])
        pa, pb = np.empty(k // 2 + 1, np.int64), np.empty(k // 2 + 1, np.int64)
        m = 0
        if k >= 2:
            pa[0], pb[0] = 0, k
            m = 1
        q0 = ix.p0[pid]
        close = np.zeros(k, np.bool_)
        for _ in range(s.max_rounds):
            moved = False
            if m:
                hit = False
                for j in range(m):
                    for r in range(pa[j], pb[j]):
                        d = _near(ix, q0 + r, pid, s.fixed, pid, s.reach_m, s.cos_min,
                                  s.end_tol_m if s.cut_others else 0.0)
                        if s.fixed:                # (their ends count: they are never cut back)
                            d = min(d, _near(ix, q0 + r, pid, 0, s.fixed, s.reach_m, s.cos_min, 0.0))
                        close[r] = d < s.lim_m
                        hit |= close[r]
                if hit:
                    m = _split(pa, pb, m, close)
                    _set_pieces(ix, pid, pa, pb, m)
                    moved = True
            if s.cut_others and m:
                cut_any, n_cut = _cut_ends(ix, pid, s, cut, n_cut, seen)
                moved |= cut_any
            elif m:                                # the others whole: the new pass yields
                gone = _seen_from_others(ix, pid, k, pa, pb, m, s)
                if gone.any():
                    m = _split(pa, pb, m, gone)
                    _set_pieces(ix, pid, pa, pb, m)
                    moved = True
            if not moved:
                break
        out_a[c:c + m], out_b[c:c + m] = pa[:m], pb[:m]
        c += m
        out_s[i + 1] = c
    return KeptPasses(out_s, out_a[:c], out_b[:c], cut[:n_cut])


def unit_tangents(P: np.ndarray, starts: np.ndarray | None = None) -> np.ndarray:
    """(K, 3) unit tangents of the polyline P (K, 3) (``np.gradient``, as the line-width measure),
    or of the polylines stacked in P, polyline i rows starts[i]:starts[i + 1] (zero for one of
    under 2 points)."""
    P = np.asarray(P, np.float64)
    starts = np.array([0, len(P)], np.int64) if starts is None else np.asarray(starts, np.int64)
    T = np.zeros_like(P)                                      # (np.gradient's directions, cheaper)
    if len(P) < 2:
        return T
    T[1:-1] = P[2:] - P[:-2]
    a, b = starts[:-1], starts[1:]
    two = b - a >= 2
    a, b = a[two], b[two]
    T[a], T[b - 1] = P[a + 1] - P[a], P[b - 1] - P[b - 2]
    short = np.flatnonzero(~two)
    for i in short.tolist():                                  # (a one-point polyline: zero)
        T[starts[i]:starts[i + 1]] = 0.0
    return T / np.maximum(np.sqrt(np.einsum("ij,ij->i", T, T)), 1e-30)[:, None]


class SegmentIndex:
    """The contact segments of passes that join one by one (``add``: pass id = order of adding) and
    lose points only (``keep``), for ``nearest`` queries within ``reach_m``.  box_m: (lo (3,),
    hi (3,)) where the passes lie (grown by 2 cells; a segment outside goes into a border cell);
    seg_max_m: the longest segment there will be.  Its arrays: ``data`` (``SegmentData``)."""

    def __init__(self, reach_m: float, seg_max_m: float, box_m: tuple):
        self.reach_m = float(reach_m)
        self.seg_max_m = float(seg_max_m)
        self.cos_min = float(np.cos(np.radians(MAX_ANGLE_DEG)))
        lo, hi = (np.asarray(b, np.float64) for b in box_m)
        h, dims = dense_cells(hi - lo + 4 * (reach_m + seg_max_m), reach_m + seg_max_m, MAX_CELLS)
        cap, pcap = 1024, 64
        self.data = SegmentData(
            np.full(int(np.prod(dims)), -1, np.int32), np.empty(cap, np.int32), np.empty((cap, 3)),
            np.empty((cap, 3)), np.empty(cap, np.int64), np.empty(cap, np.bool_), np.empty(cap, np.bool_),
            np.empty(cap, np.bool_), lo - 2 * (reach_m + seg_max_m), float(h), dims, np.empty((cap, 3)),
            np.empty((cap, 3)), *(np.zeros(pcap, np.int64) for _ in range(3)), np.zeros((pcap, 3)),
            np.zeros((pcap, 3)), np.zeros(pcap, np.int64), np.zeros(3, np.int64))

    def reserve(self, segments: int, points: int, passes: int) -> None:
        """Room for this many more segments, points and passes (the arrays grown, doubling)."""
        ix = self.data
        n, q, p = (int(v) for v in ix.counts)
        grown = {}
        if n + segments > len(ix.A):
            cap = max(2 * len(ix.A), n + segments)
            grown.update({f: np.resize(getattr(ix, f), (cap, 3)) for f in ("A", "B")})
            grown.update({f: np.resize(getattr(ix, f), cap) for f in ("nxt", "sp", "first", "last", "active")})
        if q + points > len(ix.P):
            cap = max(2 * len(ix.P), q + points)
            grown.update({f: np.resize(getattr(ix, f), (cap, 3)) for f in ("P", "T")})
        if p + passes > len(ix.p0):
            cap = max(2 * len(ix.p0), p + passes)
            grown.update({f: np.resize(getattr(ix, f), cap) for f in ("p0", "ka", "kb", "seg0")})
            grown.update({f: np.resize(getattr(ix, f), (cap, 3)) for f in ("blo", "bhi")})
        if grown:
            self.data = ix._replace(**grown)

    def add(self, P: np.ndarray, T: np.ndarray | None = None) -> int:
        """Add the pass P (K, 3) (unit tangents T, or computed); returns its id."""
        P = np.ascontiguousarray(P, np.float64).reshape(-1, 3)
        T = unit_tangents(P) if T is None else np.ascontiguousarray(T, np.float64)
        return self.add_stacked(P, T, np.array([0, len(P)], np.int64))

    def add_many(self, passes: list[np.ndarray]) -> None:
        """``add`` each of the passes (each (K, 3)), in one call."""
        if passes:
            P, starts = stacked(passes)
            self.add_stacked(P, unit_tangents(P, starts), starts)

    def add_stacked(self, P: np.ndarray, T: np.ndarray, starts: np.ndarray) -> int:
        """Add the passes P[starts[i]:starts[i + 1]] (unit tangents T (sum K_i, 3)); returns the
        first one's id."""
        self.reserve(len(P), len(P), len(starts) - 1)
        return int(append_passes(self.data, P, T, starts))

    @property
    def n(self) -> int:
        """Passes added."""
        return int(self.data.counts[2])

    def points_of(self, pid: int) -> np.ndarray:
        """(K, 3) pass pid's points as added."""
        a = int(self.data.p0[pid])
        b = int(self.data.p0[pid + 1]) if pid + 1 < self.n else int(self.data.counts[1])
        return self.data.P[a:b]

    def tangents_of(self, pid: int) -> np.ndarray:
        """(K, 3) pass pid's unit tangents (as the measure's)."""
        a = int(self.data.p0[pid])
        return self.data.T[a:a + len(self.points_of(pid))]

    def kept_of(self, pid: int) -> tuple[int, int]:
        """Pass pid's kept points [a, b)."""
        return int(self.data.ka[pid]), int(self.data.kb[pid])

    def keep(self, pid: int, a: int, b: int) -> None:
        """Pass pid keeps its points [a, b) only (inside what it kept; b - a < 2: nothing)."""
        keep_range(self.data, int(pid), int(a), int(b))

    def nearest(self, X: np.ndarray, T: np.ndarray, xp, pid_lo: int = 0, pid_hi: int | None = None,
                ends_count: bool = False) -> np.ndarray:
        """(N,) the line-width measure's distance (inf: none within reach, or the nearest point
        at an end, unless ``ends_count``) from the points X (N, 3), unit feeds T, of the pass
        xp (N,) or one id, to the passes with ids in [pid_lo, pid_hi)."""
        X = np.ascontiguousarray(X, np.float64).reshape(-1, 3)
        if not len(X) or not self.data.counts[0]:
            return np.full(len(X), np.inf)
        xp = np.full(len(X), xp, np.int64) if np.ndim(xp) == 0 else np.ascontiguousarray(xp, np.int64)
        hi = self.n if pid_hi is None else pid_hi
        return nearest_points(self.data, X, np.ascontiguousarray(T, np.float64), xp, int(pid_lo), int(hi),
                              self.reach_m, self.cos_min, 0.0 if ends_count else END_TOL_M)


def stacked(passes: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The polylines (each (K_i, 3)) stacked: (points (sum K_i, 3) float64, starts (n + 1,) int64)."""
    lens = [len(P) for P in passes]
    P = np.concatenate([np.asarray(P, np.float64).reshape(-1, 3) for P in passes]) if passes else np.zeros((0, 3))
    return np.ascontiguousarray(P), np.concatenate(([0], np.cumsum(lens))).astype(np.int64)


@dataclass(frozen=True)
class Kept:
    """``Keeper.add``'s answer: the new pass's pieces (index ranges [a, b), 2 points or more) and
    the earlier passes cut back from their ends, with what they keep: {pass id: (a, b)}."""

    pieces: list
    cut: dict


@dataclass(frozen=True)
class KeptEach:
    """``Keeper.add_each``'s answer: per new pass, its pieces (list of index ranges [a, b), 2
    points or more); the earlier passes cut back from their ends, with what they keep at the end:
    {pass id: (a, b)}."""

    pieces: list
    cut: dict


class Keeper:
    """Passes kept apart (see the module docstring): ``add`` a new pass, cut where it comes nearer
    than d_w - tol_m to a near-parallel pass added before it; with ``cut_others`` the earlier
    passes (not the first ``fixed``) are cut back from their ends where those come that near to
    the new one (the measure does not see their end from the new pass, but sees the new pass from
    their end); without (fill passes, which continue no pass), the earlier passes stay whole and
    their ends count, and the new pass yields where they see it that near.  Cut again until
    nothing is (a cut end can uncover a nearer point; at most ``max_rounds`` times)."""

    def __init__(self, d_w: float, box_m: tuple, seg_max_m: float, cut_others: bool = True, fixed: int = 0,
                 tol_m: float = APART_TOL_M, max_rounds: int = 4, apart_m: float | None = None):
        self.d_w, self.tol_m, self.cut_others, self.fixed, self.max_rounds = d_w, tol_m, cut_others, fixed, max_rounds
        self.lim_m = d_w - tol_m if apart_m is None else float(apart_m)      # (apart_m: keep this far instead)
        self.index = SegmentIndex(d_w, seg_max_m, box_m)
        ix = self.index
        self.settings = KeepSettings(float(self.lim_m), float(self.lim_m + ix.seg_max_m), int(fixed),
                                     bool(cut_others), int(max_rounds), int(END_POINTS), ix.reach_m, ix.cos_min,
                                     float(END_TOL_M))

    def add_whole(self, P: np.ndarray, T: np.ndarray | None = None) -> int:
        """Add a pass as it is (the seeds, the passes before); returns its id."""
        return self.index.add(P, T)

    def add_all(self, passes: list[np.ndarray]) -> None:
        """Add passes (each (K, 3)) as they are, at once."""
        self.index.add_many(passes)

    def add(self, P: np.ndarray) -> Kept:
        """Add the new pass P (K, 3) cut where it runs over ground of the passes before it."""
        each = self.add_each([P])
        return Kept(each.pieces[0], each.cut)

    def add_each(self, passes: list[np.ndarray]) -> KeptEach:
        """``add`` the new passes (each (K_i, 3)) one after the other, in one compiled call
        (``keep_passes``): a pass is kept apart from those before it, the new ones before it
        included."""
        P, starts = stacked(passes)
        ix = self.index
        ix.reserve(len(P), len(P), len(passes))
        kept = keep_passes(ix.data, P, unit_tangents(P, starts), starts, self.settings)
        s, a, b = kept.piece_starts.tolist(), kept.piece_a.tolist(), kept.piece_b.tolist()
        pieces = [list(zip(a[s[i]:s[i + 1]], b[s[i]:s[i + 1]])) for i in range(len(passes))]
        return KeptEach(pieces, {j: ix.kept_of(j) for j in kept.cut.tolist()})
