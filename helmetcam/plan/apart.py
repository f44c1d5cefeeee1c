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
a box, cells of d_w plus half the longest chord, a chain of segments per cell (by midpoint), as
``growing.GrowingIndex`` does for points.  ``Keeper`` keeps new passes apart from all before
them, one new pass after the other; ``Keeper.add_each`` does it for all the new passes of a
planner round in one compiled call (``keep_passes``), the index's arrays (``SegmentData``)
updated in place.  Lengths in metres.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass
from itertools import accumulate

import numpy as np

from .cellgrid import dense_cells
from .growing import cell_of
from .jit import njit
from .metrics import END_TOL_M, MAX_ANGLE_DEG
from .widthkernel import parallel_distance

APART_TOL_M = 0.02e-3       # a new pass keeps at least d_w minus this from the near-parallel passes beside it
MAX_CELLS = 1 << 19
END_POINTS = 8              # an other pass's end is cut back by at most this many points per new pass
BOX_SLACK_M = 1e-9          # rounding margin of the tests that skip work (a point this much beyond a box or a reach)

SegmentData = namedtuple("SegmentData", "head nxt A B sp first last active lo h dims P T L p0 ka kb blo bhi seg0 "
                                        "counts longest")
SegmentData.__doc__ = """``SegmentIndex``'s arrays, as the kernels take them (updated in place): the
grid (chain heads ``head`` (cells,) int32, origin lo (3,) m, cell h m, dims (3,) int64); per
segment (capacity S): links nxt (S,) int32, ends A -> B (S, 3) m, pass sp (S,) int64, flags
first / last (S,) bool (the segment opens / closes a kept run of its pass), active (S,) bool; per
point (capacity N, all passes' points stacked): P (N, 3) m, unit tangents T (N, 3), the distance
L (N,) m the point keeps from the passes beside it (``keep_passes``' limits; inf for the passes
added whole); per pass
(capacity M): first point p0 (M,) int64 in P, kept points [ka, kb) (M,) int64 (of its own
points), box corners blo, bhi (M, 3) m (as added), first segment seg0 (M,) int64; counts (3,)
int64: segments, points and passes in use; longest (1,) m: the longest segment added."""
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
def _nearest_one(ix, px, py, pz, tx, ty, tz, own, lo1, hi1, tol1, lo2, hi2, tol2, reach, cos_min):
    """The distance from the point (px, py, pz) (unit feed (tx, ty, tz)) of pass ``own`` to the
    nearest active segment in the index ix (``SegmentData``) of another pass with id in
    [lo1, hi1), within ``cos_min`` of parallel and within ``reach`` (<= h minus half the longest
    segment); inf where none is, or where that nearest point is within tol1 of an end of its
    polyline.  The same for the ids in [lo2, hi2) (an empty range: none) with tol2, in the same
    walk over the cells; the smaller of the two.  A segment whose midpoint lies farther than
    reach plus half the longest segment (plus BOX_SLACK_M) is not measured: it cannot be within
    reach, nor nearer than one that is."""
    head, nxt, A, B, sp, first, last, active, lo, h, dims = (ix.head, ix.nxt, ix.A, ix.B, ix.sp, ix.first, ix.last,
                                                             ix.active, ix.lo, ix.h, ix.dims)
    far = reach + 0.5 * ix.longest[0] + BOX_SLACK_M
    far2 = far * far
    nx, ny, nz = dims[0], dims[1], dims[2]
    cx, cy, cz = cell_of(px, lo[0], h, nx), cell_of(py, lo[1], h, ny), cell_of(pz, lo[2], h, nz)
    best1, best2 = math.inf, math.inf
    end1, end2 = False, False
    for gx in range(max(cx - 1, 0), min(cx + 1, nx - 1) + 1):
        for iy in range(max(cy - 1, 0), min(cy + 1, ny - 1) + 1):
            base = (gx * ny + iy) * nz
            for iz in range(max(cz - 1, 0), min(cz + 1, nz - 1) + 1):
                s = head[base + iz]
                while s >= 0:
                    mx = 0.5 * (A[s, 0] + B[s, 0]) - px
                    my = 0.5 * (A[s, 1] + B[s, 1]) - py
                    mz = 0.5 * (A[s, 2] + B[s, 2]) - pz
                    if mx * mx + my * my + mz * mz <= far2:
                        q = sp[s]
                        one = lo1 <= q < hi1
                        if q != own and active[s] and (one or lo2 <= q < hi2):
                            d, t, L = parallel_distance(A, B, s, px, py, pz, tx, ty, tz, cos_min)
                            if one:
                                if d < best1:
                                    best1 = d
                                    end1 = (first[s] and t * L < tol1) or (last[s] and (1.0 - t) * L < tol1)
                            elif d < best2:
                                best2 = d
                                end2 = (first[s] and t * L < tol2) or (last[s] and (1.0 - t) * L < tol2)
                    s = nxt[s]
    d1 = best1 if best1 <= reach and not end1 else math.inf
    d2 = best2 if best2 <= reach and not end2 else math.inf
    return min(d1, d2)


@njit(leaf=True)
def _near(ix, r, own, lo1, hi1, tol1, lo2, hi2, tol2, reach, cos_min):
    """``_nearest_one`` of the stored point r (``SegmentData`` ix) of pass ``own``."""
    P, T = ix.P, ix.T
    return _nearest_one(ix, P[r, 0], P[r, 1], P[r, 2], T[r, 0], T[r, 1], T[r, 2], own, lo1, hi1, tol1, lo2, hi2,
                        tol2, reach, cos_min)


@njit(leaf=True)
def _near_pass(ix, r, own, pid, s):
    """Whether the stored point r (of pass ``own``) lies nearer than s.lim_m to pass pid, as the
    measure sees it (``_nearest_one``, pid's ends counting as ends); not asked where r lies
    farther than that (plus BOX_SLACK_M) from pid's box on an axis (no segment of pid is that
    near)."""
    far = s.lim_m + BOX_SLACK_M
    for c in range(3):
        if ix.P[r, c] < ix.blo[pid, c] - far or ix.P[r, c] > ix.bhi[pid, c] + far:
            return False
    return _near(ix, r, own, pid, pid + 1, s.end_tol_m, 0, 0, 0.0, s.reach_m, s.cos_min) < s.lim_m


@njit(leaf=True)
def _keeps_own(ix, r, own, pid, s):
    """Whether the stored point r (of pass ``own``) has a limit of its own below s.lim_m
    (``SegmentData.L``) and lies at least that far from pass pid, as the measure sees it."""
    return ix.L[r] < s.lim_m and _near(ix, r, own, pid, pid + 1, s.end_tol_m, 0, 0, 0.0, s.reach_m,
                                       s.cos_min) >= ix.L[r]


@njit
def nearest_points(fields, X, T, xp, pid_lo, pid_hi, reach, cos_min, end_tol):
    """(N,) ``_nearest_one`` in the index of ``fields`` (a ``SegmentData``'s, as a plain tuple) of
    the points X (N, 3) m, unit feeds T (N, 3), of the passes xp (N,) int64, to the passes with
    ids in [pid_lo, pid_hi)."""
    ix = SegmentData(*fields)
    out = np.empty(X.shape[0])
    for i in range(X.shape[0]):
        out[i] = _nearest_one(ix, X[i, 0], X[i, 1], X[i, 2], T[i, 0], T[i, 1], T[i, 2], xp[i], pid_lo, pid_hi,
                              end_tol, 0, 0, 0.0, reach, cos_min)
    return out


@njit
def append_passes(fields, P, starts, lo, hi, only_within):
    """Add the passes P[starts[i]:starts[i + 1]] (K_i, 3) m to the index of ``fields`` (a
    ``SegmentData``'s, as a plain tuple: see ``SegmentIndex.fields``; room made for them), their
    segments chained into the grid; with ``only_within``, only those of 1 point or more whose box
    meets the box lo, hi (3,) m.  Returns the id of the first."""
    ix = SegmentData(*fields)
    pid0 = ix.counts[2]
    for i in range(starts.shape[0] - 1):
        a, b = starts[i], starts[i + 1]
        if only_within:
            meet = b > a
            for c in range(3):
                if meet:
                    plo, phi = P[a, c], P[a, c]
                    for r in range(a + 1, b):
                        plo, phi = min(plo, P[r, c]), max(phi, P[r, c])
                    meet = phi >= lo[c] and plo <= hi[c]
            if not meet:
                continue
        pid = _append(ix, P, a, b)
        ix.L[ix.p0[pid]:ix.p0[pid] + b - a] = math.inf
    return pid0


@njit
def _append(ix, P, a, b):
    """Add the pass P[a:b] to ix (room for it made), its unit tangents with it; returns its id."""
    n, q, pid = ix.counts[0], ix.counts[1], ix.counts[2]
    k = b - a
    m = max(k - 1, 0)
    longest2 = 0.0
    for i in range(m):
        L2 = 0.0
        for c in range(3):
            ix.A[n + i, c] = P[a + i, c]
            ix.B[n + i, c] = P[a + i + 1, c]
            L2 += (P[a + i + 1, c] - P[a + i, c]) ** 2
        longest2 = max(longest2, L2)
        ix.sp[n + i] = pid
        ix.first[n + i] = False
        ix.last[n + i] = False
        ix.active[n + i] = True
    ix.longest[0] = max(ix.longest[0], math.sqrt(longest2) * (1.0 + 1e-12))
    if m:
        ix.first[n] = True
        ix.last[n + m - 1] = True
        _insert(ix.head, ix.nxt, ix.A, ix.B, n, n + m, ix.lo, ix.h, ix.dims)
    for c in range(3):
        lo, hi = math.inf, -math.inf
        for i in range(k):
            ix.P[q + i, c] = P[a + i, c]
            lo, hi = min(lo, P[a + i, c]), max(hi, P[a + i, c])
        ix.blo[pid, c], ix.bhi[pid, c] = lo, hi
    _tangents_into(P, a, b, ix.T, q)
    ix.p0[pid], ix.ka[pid], ix.kb[pid], ix.seg0[pid] = q, 0, k, n
    ix.counts[0], ix.counts[1], ix.counts[2] = n + m, q + k, pid + 1
    return pid


@njit
def _keep_range(ix, pid, a, b):
    """Pass pid keeps its points [a, b) only (inside what it kept; b - a < 2: nothing): its
    segments there active, their first and last flagged."""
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
    _keep_range(ix, pid, 0, 0)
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
    s.pad_m); their ids go to cut[n_cut:] (first time only, ``seen``).  An end point with a
    smaller limit of its own (``SegmentData.L``: a crossing point, see ``bspline._Apart``) that
    this cut alone would take off (the pass whole at that end, one point cut) stays where it lies
    at least that limit from pid.  Returns (cut any, n_cut)."""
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
            if _near_pass(ix, ix.p0[j] + a1, j, pid, s):
                a1 += 1
            else:
                break
        for _ in range(s.end_points):
            if b1 <= a1:
                break
            if _near_pass(ix, ix.p0[j] + b1 - 1, j, pid, s):
                b1 -= 1
            else:
                break
        k = ix.p0[j + 1] - ix.p0[j]                          # (j < pid: pass j + 1 exists)
        if a == 0 and a1 == 1 and _keeps_own(ix, ix.p0[j], j, pid, s):
            a1 = 0
        if b == k and b1 == k - 1 and _keeps_own(ix, ix.p0[j] + k - 1, j, pid, s):
            b1 = k
        if a1 != a or b1 != b:
            _keep_range(ix, j, a1, b1)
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
            if inside and _near_pass(ix, r, -1, pid, s):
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
def keep_passes(fields, P, starts, L, settings):
    """Add the new passes P[starts[i]:starts[i + 1]] (K_i, 3) m to the index of ``fields`` (a
    ``SegmentData``'s, as a plain tuple; room made for them), one after the other, each cut where
    a point comes nearer than its limit L (sum K_i,) m (at most s.lim_m) to a near-parallel pass before it (``Keeper``; s: the
    ``KeepSettings`` of the plain tuple ``settings``), the earlier passes' ends cut back
    (s.cut_others) or the new pass yielding where they see it too near; cut again until nothing
    is (s.max_rounds times at most).  Returns ``KeptPasses``."""
    ix, s = SegmentData(*fields), KeepSettings(*settings)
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
        pid = _append(ix, P, a0, starts[i + 1])
        ix.L[ix.p0[pid]:ix.p0[pid] + k] = L[a0:a0 + k]
        pa, pb = np.empty(k // 2 + 1, np.int64), np.empty(k // 2 + 1, np.int64)
        m = 0
        if k >= 2:
            pa[0], pb[0] = 0, k
            m = 1
        q0 = ix.p0[pid]
        close = np.zeros(k, np.bool_)
        tol = s.end_tol_m if s.cut_others else 0.0
        # a round asks the new pass's points again only after other passes were cut (its own cuts
        # leave their answers as they were: a pass is never measured against itself)
        others_cut = True
        for _ in range(s.max_rounds):
            moved = False
            if m and others_cut:
                hit = False
                for j in range(m):
                    for r in range(pa[j], pb[j]):
                        # (the first ``fixed`` passes' ends count: they are never cut back)
                        close[r] = _near(ix, q0 + r, pid, s.fixed, pid, tol, 0, s.fixed, 0.0, s.reach_m,
                                         s.cos_min) < L[a0 + r]
                        hit |= close[r]
                if hit:
                    m = _split(pa, pb, m, close)
                    _set_pieces(ix, pid, pa, pb, m)
                    moved = True
            others_cut = False
            if s.cut_others and m:
                others_cut, n_cut = _cut_ends(ix, pid, s, cut, n_cut, seen)
                moved |= others_cut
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


@njit(fastmath=False)
def _tangents_into(P, a, b, T, q):
    """The unit tangents of the polyline P[a:b] written to T[q:q + b - a] (``np.gradient``'s
    directions, as the line-width measure; zero for under 2 points).  Without fast-math, the
    squared length summed as numpy's einsum sums it ((x^2 + z^2) + y^2): the tangents of
    ``apart`` before it was compiled, to the bit."""
    for r in range(a, b):
        if b - a < 2:
            T[q + r - a, 0], T[q + r - a, 1], T[q + r - a, 2] = 0.0, 0.0, 0.0
            continue
        lo, hi = max(r - 1, a), min(r + 1, b - 1)
        x, y, z = P[hi, 0] - P[lo, 0], P[hi, 1] - P[lo, 1], P[hi, 2] - P[lo, 2]
        n = max(np.sqrt((x * x + z * z) + y * y), 1e-30)
        T[q + r - a, 0], T[q + r - a, 1], T[q + r - a, 2] = x / n, y / n, z / n


@njit
def stacked_tangents(P, starts):
    """(sum K_i, 3) unit tangents of the polylines stacked in P (m), polyline i rows
    starts[i]:starts[i + 1] (as the index stores them: ``_tangents_into``)."""
    T = np.empty_like(P)
    for i in range(starts.shape[0] - 1):
        _tangents_into(P, starts[i], starts[i + 1], T, starts[i])
    return T


class SegmentIndex:
    """The contact segments of passes that join one by one (``add``: pass id = order of adding) and
    lose points only (``keep_passes``' cuts), for ``nearest`` queries within ``reach_m``.  box_m: (lo (3,),
    hi (3,)) where the passes lie (grown by 2 cells; a segment outside goes into a border cell);
    seg_max_m: the longest segment there will be.  Its arrays: ``data`` (a ``SegmentData``),
    handed to the kernels as ``fields``, the same as a plain tuple (numba types a plain tuple of
    arrays in its C dispatcher, a named one in Python: about 5 against 11 us a call)."""

    def __init__(self, reach_m: float, seg_max_m: float, box_m: tuple):
        self.reach_m = float(reach_m)
        self.seg_max_m = float(seg_max_m)
        self.cos_min = float(np.cos(np.radians(MAX_ANGLE_DEG)))
        lo, hi = (np.asarray(b, np.float64) for b in box_m)
        cell = reach_m + 0.5 * seg_max_m      # (a segment within reach of a point: its midpoint within one cell)
        h, dims = dense_cells(hi - lo + 4 * (reach_m + seg_max_m), cell, MAX_CELLS)
        cap, pcap = 1024, 64
        self._set(SegmentData(
            np.full(int(np.prod(dims)), -1, np.int32), np.empty(cap, np.int32), np.empty((cap, 3)),
            np.empty((cap, 3)), np.empty(cap, np.int64), np.empty(cap, np.bool_), np.empty(cap, np.bool_),
            np.empty(cap, np.bool_), lo - 2 * (reach_m + seg_max_m), float(h), dims, np.empty((cap, 3)),
            np.empty((cap, 3)), np.empty(cap), *(np.zeros(pcap, np.int64) for _ in range(3)), np.zeros((pcap, 3)),
            np.zeros((pcap, 3)), np.zeros(pcap, np.int64), np.zeros(3, np.int64), np.zeros(1)))

    def _set(self, data: SegmentData) -> None:
        self.data, self.fields = data, tuple(data)

    def reserve(self, segments: int, points: int, passes: int) -> None:
        """Room for this many more segments, points and passes (the arrays grown, doubling)."""
        ix = self.data
        n, q, p = ix.counts.tolist()
        grown = {}
        if n + segments > len(ix.A):
            cap = max(2 * len(ix.A), n + segments)
            grown.update({f: np.resize(getattr(ix, f), (cap, 3)) for f in ("A", "B")})
            grown.update({f: np.resize(getattr(ix, f), cap) for f in ("nxt", "sp", "first", "last", "active")})
        if q + points > len(ix.P):
            cap = max(2 * len(ix.P), q + points)
            grown.update({f: np.resize(getattr(ix, f), (cap, 3)) for f in ("P", "T")})
            grown["L"] = np.resize(ix.L, cap)
        if p + passes > len(ix.p0):
            cap = max(2 * len(ix.p0), p + passes)
            grown.update({f: np.resize(getattr(ix, f), cap) for f in ("p0", "ka", "kb", "seg0")})
            grown.update({f: np.resize(getattr(ix, f), (cap, 3)) for f in ("blo", "bhi")})
        if grown:
            self._set(ix._replace(**grown))

    def add(self, P: np.ndarray) -> int:
        """Add the pass P (K, 3); returns its id."""
        return self.add_stacked(*stacked([P]))

    def add_many(self, passes: list[np.ndarray], within_m: tuple | None = None) -> None:
        """``add`` each of the passes (each (K, 3)), in one call; within_m: (lo (3,), hi (3,)) m,
        only the passes of 1 point or more whose box meets that box (None: all)."""
        if passes:
            self.add_stacked(*stacked(passes), within_m)

    def add_stacked(self, P: np.ndarray, starts: np.ndarray, within_m: tuple | None = None) -> int:
        """Add the passes P[starts[i]:starts[i + 1]] (``stacked``; within_m as ``add_many``);
        returns the first one's id."""
        self.reserve(len(P), len(P), len(starts) - 1)
        lo, hi = (np.full(3, -np.inf), np.full(3, np.inf)) if within_m is None else within_m
        return int(append_passes(self.fields, P, starts, np.asarray(lo, np.float64), np.asarray(hi, np.float64),
                                 within_m is not None))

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
        return nearest_points(self.fields, X, np.ascontiguousarray(T, np.float64), xp, int(pid_lo), int(hi),
                              self.reach_m, self.cos_min, 0.0 if ends_count else END_TOL_M)


def stacked(passes: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The polylines (each (K_i, 3) m) stacked: (points (sum K_i, 3) float64, starts (n + 1,) int64)."""
    starts = np.array(list(accumulate((len(P) for P in passes), initial=0)), np.int64)   # (np.cumsum: 3x slower)
    if not passes:
        return np.zeros((0, 3)), starts
    return np.ascontiguousarray(np.concatenate(passes, dtype=np.float64).reshape(-1, 3)), starts


@dataclass(frozen=True)
class Kept:
    """``Keeper.add``'s answer: the new pass's pieces (index ranges [a, b), 2 points or more) and
    the earlier passes cut back from their ends, with what they keep: {pass id: (a, b)}."""

    pieces: list
    cut: dict


@dataclass(frozen=True)
class KeptEach:
    """``Keeper.add_each``'s answer: per new pass, the list of its pieces (as ``Kept.pieces``); the
    earlier passes cut back from their ends, with what they keep after the last new pass."""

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
        self.index = ix = SegmentIndex(d_w, seg_max_m, box_m)
        self.settings = KeepSettings(float(self.lim_m), float(self.lim_m + ix.seg_max_m), int(fixed),
                                     bool(cut_others), int(max_rounds), int(END_POINTS), ix.reach_m, ix.cos_min,
                                     float(END_TOL_M))
        self.settings_fields = tuple(self.settings)          # (as the kernel takes them: a plain tuple)

    def add_whole(self, P: np.ndarray) -> int:
        """Add a pass as it is (the seeds, the passes before); returns its id."""
        return self.index.add(P)

    def add_all(self, passes: list[np.ndarray], within_m: tuple | None = None) -> None:
        """Add passes (each (K, 3)) as they are, at once (within_m: only those whose box meets
        this one, as ``SegmentIndex.add_many``)."""
        self.index.add_many(passes, within_m)

    def add(self, P: np.ndarray) -> Kept:
        """Add the new pass P (K, 3) cut where it runs over ground of the passes before it."""
        each = self.add_each([P])
        return Kept(each.pieces[0], each.cut)

    def add_each(self, passes: list[np.ndarray], lims_m: list | None = None) -> KeptEach:
        """``add`` the new passes (each (K_i, 3)) one after the other, in one compiled call
        (``keep_passes``): a pass is kept apart from those before it, the new ones before it
        included.  lims_m: per pass None or (K_i,) m how far each point keeps (at most the
        keeper's: a smaller one also keeps that end point of the pass when a later pass would cut
        it back, ``_cut_ends``); None: the keeper's everywhere."""
        if not passes:
            return KeptEach([], {})
        P, starts = stacked(passes)
        L = np.full(len(P), self.lim_m)
        for i, lim in enumerate(lims_m or ()):
            if lim is not None:
                L[starts[i]:starts[i + 1]] = np.minimum(np.asarray(lim, np.float64), self.lim_m)
        ix = self.index
        ix.reserve(len(P), len(P), len(passes))
        kept = keep_passes(ix.fields, P, starts, L, self.settings_fields)
        s, a, b = kept.piece_starts.tolist(), kept.piece_a.tolist(), kept.piece_b.tolist()
        pieces = [list(zip(a[s[i]:s[i + 1]], b[s[i]:s[i + 1]])) for i in range(len(passes))]
        return KeptEach(pieces, {j: ix.kept_of(j) for j in kept.cut.tolist()} if len(kept.cut) else {})
