"""Exact nearest-item queries in a hashed uniform grid (numba kernels): the segments of a set of
polylines (``SegmentGrid``, the neighbouring pass) and the triangles of a mesh
(``TriangleGrid``, the closest point on the surface).

The planner asks, tens of thousands of times a plan, for the closest point on the neighbouring
pass (the line width is the distance to that polyline) and on the mesh (the paper's "triangular
mesh nearest point").  Each item is stored in every grid cell its bounding box touches; a query
searches rings of cells outwards from its own, skipping cells farther than the best item found so
far, and stops when no unvisited cell can hold a closer one: the answer is the exact Euclidean
nearest item.  Cells are keyed by (group, i, j, k) in an open-addressing hash table, so a set
that spans the part but fills a thin band costs memory for the band only; groups (the planner's
regions) are searched separately.  One call answers all query points (no per-point Python), and
the kernels release the GIL, so large queries run in two threads.

Closest point on a triangle: the region test of Ericson (Real-Time Collision Detection, 5.1.5),
float64.  A one-point polyline is a zero-length segment.  All lengths in metres.
"""

from __future__ import annotations

import functools
import os
from collections import namedtuple
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .jit import njit

_EMPTY = np.int64(-1)
SEGMENT, TRIANGLE = 0, 1            # item kinds

GridData = namedtuple("GridData", "C lo dims t_key t_start t_count items EC Eden Ecen group_n h")
GridData.__doc__ = """What the kernels take of a grid (``_Grid.kernel_data``): the items C (S, k, 3) (a segment:
start, direction; a triangle: corners), the grid's origin lo (3,) and dims (3,) cells of h m, the
hash table of cells (keys, start and count of their entries), the entries' items, their copies of
C and den and their bounding spheres (centre, radius), and the items per group."""
Nearest = namedtuple("Nearest", "distance item p1 p2")
Nearest.__doc__ = """``nearest_item``'s answer: distance (m, inf where none), item (-1 where none), p1, p2 (t of a
segment and 0, or the area coordinates w1, w2 of a triangle's closest point)."""
TriangleFoot = namedtuple("TriangleFoot", "d2 w1 w2 kind which")
TriangleFoot.__doc__ = """``on_triangle``'s answer: squared distance d2 (m^2), the area coordinates
(w1, w2) of the closest point (w0 = 1 - w1 - w2), where it lies (kind INSIDE, AT_VERTEX or ON_EDGE)
and which corner (AT_VERTEX) or edge (ON_EDGE, from that corner to the next)."""
_SPLIT_N = 20_000                   # queries above this many points run in two threads
_POINT_CELLS = 1 << 22               # at most this many cells in a PointGrid (32 MB of starts)
_HUGE_BYTES = 4 << 20               # numpy asks for huge pages for arrays from this size


@njit(leaf=True)
def _hash_slot(key, mask):
    h = (key * np.int64(-7046029254386353131)) >> np.int64(17)      # multiplicative hash
    return h & mask


@njit(leaf=True)
def _lookup(t_key, key, mask):
    slot = _hash_slot(key, mask)
    while True:
        k = t_key[slot]
        if k == key:
            return slot
        if k == _EMPTY:
            return -1
        slot = (slot + 1) & mask


@njit(leaf=True)
def cell_gap(q, a, h):
    """Squared distance from the coordinate q to the interval [a, a + h]."""
    d = a - q if q < a else (q - a - h if q > a + h else 0.0)
    return d * d


@njit
def _segments(A, B):
    """Items of the segments A[s] -> B[s] (S, 3): C (S, 2, 3) = (A, B - A), squared lengths (at
    least 1e-30) and bounding boxes (S, 3) x 2."""
    S = A.shape[0]
    C = np.empty((S, 2, 3))
    den = np.empty(S)
    bmin = np.empty((S, 3))
    bmax = np.empty((S, 3))
    for s in range(S):
        q = 0.0
        for k in range(3):
            d = B[s, k] - A[s, k]
            C[s, 0, k] = A[s, k]
            C[s, 1, k] = d
            q += d * d
            bmin[s, k] = min(A[s, k], B[s, k])
            bmax[s, k] = max(A[s, k], B[s, k])
        den[s] = max(q, 1e-30)
    return C, den, bmin, bmax


@njit
def _build(bmin, bmax, grp, h, C, den):
    """The grid of items with bounding boxes bmin/bmax (S, 3) of groups grp (S,) >= 0 in cells of
    size h (grown for long items); C (S, k, 3), den (S,): the items' geometry.  Returns (lo (3,),
    dims (3,), table keys, table start, table count, items grouped by cell, their C, den and
    bounding spheres in that order, items per group, the cell size); two counting passes, no sort.  The copies per entry put the items of a cell together
    in memory: a query reads a few contiguous blocks, not scattered rows."""
    S = bmin.shape[0]
    lo = np.zeros(3)
    hi = np.zeros(3)
    for k in range(3):
        if S:
            lo[k], hi[k] = bmin[0, k], bmax[0, k]
        for s in range(1, S):
            lo[k] = min(lo[k], bmin[s, k])
            hi[k] = max(hi[k], bmax[s, k])
    # long items in small cells: grow the cell until the boxes fill 64 cells each on average
    # (the grid's memory grows with the items' volume in cells)
    while S:
        tot = 0.0
        for s in range(S):
            c = 1.0
            for k in range(3):
                c *= np.floor((bmax[s, k] - bmin[s, k]) / h) + 2.0
            tot += c
        if tot <= 64.0 * S:
            break
        h *= 2.0
    dims = np.ones(3, np.int64)
    for k in range(3):
        dims[k] = np.int64(np.floor((hi[k] - lo[k]) / h)) + 1
    nx, ny, nz = dims[0], dims[1], dims[2]
    c_lo = np.empty((S, 3), np.int64)
    c_hi = np.empty((S, 3), np.int64)
    cnt = 0
    for s in range(S):
        c = 1
        for k in range(3):
            c_lo[s, k] = min(max(np.int64(np.floor((bmin[s, k] - lo[k]) / h)), 0), dims[k] - 1)
            c_hi[s, k] = min(max(np.int64(np.floor((bmax[s, k] - lo[k]) / h)), 0), dims[k] - 1)
            c *= c_hi[s, k] - c_lo[s, k] + 1
        cnt += c
    size = 16
    while size < 2 * cnt:
        size *= 2
    mask = np.int64(size - 1)
    t_key = np.full(size, _EMPTY)
    t_count = np.zeros(size, np.int64)
    for s in range(S):                                  # count the entries of every cell
        for ix in range(c_lo[s, 0], c_hi[s, 0] + 1):
            for iy in range(c_lo[s, 1], c_hi[s, 1] + 1):
                for iz in range(c_lo[s, 2], c_hi[s, 2] + 1):
                    key = ((grp[s] * nx + ix) * ny + iy) * nz + iz
                    slot = _hash_slot(key, mask)
                    while t_key[slot] != _EMPTY and t_key[slot] != key:
                        slot = (slot + 1) & mask
                    t_key[slot] = key
                    t_count[slot] += 1
    t_start = np.zeros(size, np.int64)
    acc = 0
    for i in range(size):
        t_start[i] = acc
        acc += t_count[i]
    fill = t_start.copy()
    items = np.empty(cnt, np.int64)
    for s in range(S):                                  # the entries, grouped by cell
        for ix in range(c_lo[s, 0], c_hi[s, 0] + 1):
            for iy in range(c_lo[s, 1], c_hi[s, 1] + 1):
                for iz in range(c_lo[s, 2], c_hi[s, 2] + 1):
                    slot = _lookup(t_key, ((grp[s] * nx + ix) * ny + iy) * nz + iz, mask)
                    items[fill[slot]] = s
                    fill[slot] += 1
    EC = np.empty((cnt, C.shape[1], 3))
    Eden = np.empty(cnt)
    Ecen = np.empty((cnt, 4))
    for e in range(cnt):
        s = items[e]
        for j in range(C.shape[1]):
            for k in range(3):
                EC[e, j, k] = C[s, j, k]
        Eden[e] = den[s]
        r2 = 0.0
        for k in range(3):                              # the box centre, the box's half diagonal
            Ecen[e, k] = 0.5 * (bmin[s, k] + bmax[s, k])
            r2 += (0.5 * (bmax[s, k] - bmin[s, k])) ** 2
        Ecen[e, 3] = np.sqrt(r2) * (1.0 + 1e-12) + 1e-15
    group_n = np.zeros(grp.max() + 1 if S else 1, np.int64)
    for s in range(S):
        group_n[grp[s]] += 1
    return lo, dims, t_key, t_start, t_count, items, EC, Eden, Ecen, group_n, h


@njit
def _polyline_grid(P, lens, gr, h):
    """The segments of the polylines P[a_i:a_i + lens[i]] (stacked (N, 3); polyline i of group
    gr[i]) in a grid of cells h: (first (N,) and last (N,) point flags, the first point of each
    segment (S,), then ``_build``'s table).  A one-point polyline is a zero-length segment."""
    n = P.shape[0]
    first = np.zeros(n, np.bool_)
    last = np.zeros(n, np.bool_)
    a = 0
    for i in range(len(lens)):
        first[a] = True
        last[a + lens[i] - 1] = True
        a += lens[i]
    S = 0
    for j in range(n):
        if not last[j] or first[j]:
            S += 1
    start = np.empty(S, np.int64)
    A, B = np.empty((S, 3)), np.empty((S, 3))
    grp = np.empty(S, np.int64)
    s, a = 0, 0
    for i in range(len(lens)):
        for j in range(a, a + lens[i]):
            if not last[j] or first[j]:
                e = j if last[j] else j + 1
                start[s] = j
                A[s] = P[j]
                B[s] = P[e]
                grp[s] = gr[i]
                s += 1
        a += lens[i]
    C, den, bmin, bmax = _segments(A, B)
    return first, last, start, C, _build(bmin, bmax, grp, h, C, den)


@njit(leaf=True)
def _on_segment(C, den, s, px, py, pz):
    """Squared distance from p to segment s and its parameter t in [0, 1]."""
    ax, ay, az = px - C[s, 0, 0], py - C[s, 0, 1], pz - C[s, 0, 2]
    t = (ax * C[s, 1, 0] + ay * C[s, 1, 1] + az * C[s, 1, 2]) / den[s]
    t = min(max(t, 0.0), 1.0)
    rx, ry, rz = ax - t * C[s, 1, 0], ay - t * C[s, 1, 1], az - t * C[s, 1, 2]
    return rx * rx + ry * ry + rz * rz, t


INSIDE, AT_VERTEX, ON_EDGE = 0, 1, 2     # where on a triangle its closest point lies (``on_triangle``)


@njit(leaf=True)
def on_triangle(T, f, px, py, pz):
    """The closest point of triangle f (corners T[f], (3, 3)) to p: a ``TriangleFoot`` (squared
    distance, area coordinates, where it lies); Ericson's region test; a face with coincident
    corners is treated as its edges."""
    return closest_on_triangle(T[f, 0, 0], T[f, 0, 1], T[f, 0, 2], T[f, 1, 0], T[f, 1, 1], T[f, 1, 2],
                                T[f, 2, 0], T[f, 2, 1], T[f, 2, 2], px, py, pz)


@njit(leaf=True)
def closest_on_triangle(ax, ay, az, bx, by, bz, cx, cy, cz, px, py, pz):
    """``on_triangle`` of the triangle with corners a, b, c (float64 arithmetic)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    ab_ab = abx * abx + aby * aby + abz * abz
    ab_ac = abx * acx + aby * acy + abz * acz
    ac_ac = acx * acx + acy * acy + acz * acz
    d3, d4 = d1 - ab_ab, d2 - ab_ac                               # ab.(p-b), ac.(p-b)
    d5, d6 = d1 - ab_ac, d2 - ac_ac                               # ab.(p-c), ac.(p-c)
    kind, which, w1, w2 = INSIDE, 0, 0.0, 0.0
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    if d1 <= 0.0 and d2 <= 0.0:
        kind, which = AT_VERTEX, 0
    elif d3 >= 0.0 and d4 <= d3:
        kind, which, w1 = AT_VERTEX, 1, 1.0
    elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        kind, which, w1 = ON_EDGE, 0, d1 / max(d1 - d3, 1e-300)      # d1 - d3 = |ab|^2
    elif d6 >= 0.0 and d5 <= d6:
        kind, which, w2 = AT_VERTEX, 2, 1.0
    elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        kind, which, w2 = ON_EDGE, 2, d2 / max(d2 - d6, 1e-300)      # d2 - d6 = |ac|^2
    elif va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        w2 = (d4 - d3) / max((d4 - d3) + (d5 - d6), 1e-300)           # = |bc|^2
        kind, which, w1 = ON_EDGE, 1, 1.0 - w2
    else:
        s = va + vb + vc
        if s > 0.0:
            w1, w2 = vb / s, vc / s
        else:                                                     # degenerate triangle
            kind, which = AT_VERTEX, 0
    qx = ax + w1 * abx + w2 * acx - px
    qy = ay + w1 * aby + w2 * acy - py
    qz = az + w1 * abz + w2 * acz - pz
    return TriangleFoot(qx * qx + qy * qy + qz * qz, w1, w2, kind, which)


@njit(leaf=True)
def _item_d2(kind, EC, Eden, e, q0, q1, q2):
    """Squared distance from q to grid entry e (a segment or a triangle, by ``kind``) and its
    parameters (t, 0 for a segment; w1, w2 for a triangle)."""
    if kind == SEGMENT:
        d2, t = _on_segment(EC, Eden, e, q0, q1, q2)
        return d2, t, 0.0
    foot = on_triangle(EC, e, q0, q1, q2)
    return foot.d2, foot.w1, foot.w2


@njit(leaf=True)
def nearest_item(kind, G, q0, q1, q2, g, max_d, any_within, accept=None):
    """Nearest item (segment or triangle, by ``kind``) of group g to the point q within max_d
    (inf: no bound); with any_within, the first item found within max_d instead.  G: the grid
    (``GridData``); accept: None, or (n items,) bool, only those items count.  Returns a
    ``Nearest`` (distance, inf where none; item, -1 where none; p1, p2: t of a segment and 0, or
    (w1, w2) of a triangle)."""
    C, lo, dims, t_key, t_start, t_count, items, EC, Eden, Ecen, group_n, h = G
    nx, ny, nz = dims[0], dims[1], dims[2]
    mask = np.int64(len(t_key) - 1)
    best2 = np.inf if max_d == np.inf else max_d * max_d * (1.0 + 1e-12)
    bs = -1
    b1 = 0.0
    b2 = 0.0
    if g < 0 or g >= len(group_n) or group_n[g] == 0:     # no item of this group
        return Nearest(np.inf, -1, 0.0, 0.0)
    c0 = np.int64(np.floor((q0 - lo[0]) / h))
    c1 = np.int64(np.floor((q1 - lo[1]) / h))
    c2 = np.int64(np.floor((q2 - lo[2]) / h))
    # rings beyond r_max hold no cell of the grid, rings before r0 none either (q outside its box)
    r_max = max(max(c0, nx - 1 - c0), max(max(c1, ny - 1 - c1), max(c2, nz - 1 - c2)))
    r0 = max(max(max(-c0, c0 - nx + 1), max(-c1, c1 - ny + 1)), max(max(-c2, c2 - nz + 1), 0))
    best = np.sqrt(best2)                           # (inf while nothing is found)
    if r0 == 0:
        # seed: the item of q's own cell whose sphere centre is nearest, tested first, so that the
        # sphere test below prunes the rest of the cell from the start
        slot = _lookup(t_key, ((g * nx + c0) * ny + c1) * nz + c2, mask)
        if slot >= 0:
            e_min, dmin = -1, np.inf
            for e in range(t_start[slot], t_start[slot] + t_count[slot]):
                if accept is not None and not accept[items[e]]:
                    continue
                sx, sy, sz = q0 - Ecen[e, 0], q1 - Ecen[e, 1], q2 - Ecen[e, 2]
                dc2 = sx * sx + sy * sy + sz * sz
                if dc2 < dmin:
                    e_min, dmin = e, dc2
            if e_min >= 0:
                d2, p1, p2 = _item_d2(kind, EC, Eden, e_min, q0, q1, q2)
                if d2 < best2:
                    best2, bs, b1, b2 = d2, items[e_min], p1, p2
                    best = np.sqrt(best2)
                    if any_within and d2 <= max_d * max_d:
                        return Nearest(best, bs, b1, b2)
    found = False
    r = r0
    while r <= r_max and not found:
        lim = (r - 1) * h                           # unvisited cells are at least this far
        if lim > 0.0 and (best2 <= lim * lim or lim > max_d):
            break
        x0, x1 = max(c0 - r, 0), min(c0 + r, nx - 1)
        y0, y1 = max(c1 - r, 0), min(c1 + r, ny - 1)
        for ix in range(x0, x1 + 1):
            if found:
                break
            ex = ix == c0 - r or ix == c0 + r
            dx = cell_gap(q0, lo[0] + ix * h, h)
            for iy in range(y0, y1 + 1):
                if found:
                    break
                dxy = dx + cell_gap(q1, lo[1] + iy * h, h)
                if dxy >= best2:
                    continue
                if ex or iy == c1 - r or iy == c1 + r:      # a face of the shell: all of z
                    z_a, z_b, z_step = max(c2 - r, 0), min(c2 + r, nz - 1), 1
                else:                                       # inside it: its two z ends
                    z_a, z_b, z_step = c2 - r, c2 + r, 2 * r
                for iz in range(z_a, z_b + 1, z_step):
                    if iz < 0 or iz >= nz or dxy + cell_gap(q2, lo[2] + iz * h, h) >= best2:
                        continue                            # outside, or no closer than the best
                    slot = _lookup(t_key, ((g * nx + ix) * ny + iy) * nz + iz, mask)
                    if slot < 0:
                        continue
                    for e in range(t_start[slot], t_start[slot] + t_count[slot]):
                        # bounding sphere first: most items of a cell are farther than the best
                        # (|q - c| - radius >= best, squared: no root per item)
                        sx, sy, sz = q0 - Ecen[e, 0], q1 - Ecen[e, 1], q2 - Ecen[e, 2]
                        reach = Ecen[e, 3] + best
                        if sx * sx + sy * sy + sz * sz >= reach * reach:
                            continue
                        s = items[e]
                        if accept is not None and not accept[s]:
                            continue
                        d2, p1, p2 = _item_d2(kind, EC, Eden, e, q0, q1, q2)
                        if d2 < best2 or (d2 == best2 and s < bs):
                            best2, bs, b1, b2 = d2, s, p1, p2
                            best = np.sqrt(best2)
                            if any_within and d2 <= max_d * max_d:
                                found = True
                                break
                    if found:
                        break
        r += 1
    best = np.sqrt(best2)
    if bs < 0 or best > max_d:
        return Nearest(np.inf, -1, 0.0, 0.0)
    return Nearest(best, bs, b1, b2)


@njit
def _query(kind, X, qg, G, max_d, any_within):
    """``nearest_item`` of every X[n] (N, 3) in group qg[n] (-1: none).  Returns (distance (N,), inf
    where none; foot (N, 3), X where none; item (N,), -1 where none; parameters (N, 2))."""
    N = X.shape[0]
    C = G.C
    dist = np.full(N, np.inf)
    foot = X.copy()
    item = np.full(N, -1, np.int64)
    par = np.zeros((N, 2))
    for n in range(N):
        hit = nearest_item(kind, G, X[n, 0], X[n, 1], X[n, 2], qg[n], max_d, any_within)
        d, s, p1, p2 = hit.distance, hit.item, hit.p1, hit.p2
        if s < 0:
            continue
        dist[n], item[n], par[n, 0], par[n, 1] = d, s, p1, p2
        for k in range(3):
            if kind == SEGMENT:
                foot[n, k] = C[s, 0, k] + p1 * C[s, 1, k]
            else:
                foot[n, k] = C[s, 0, k] + p1 * (C[s, 1, k] - C[s, 0, k]) + p2 * (C[s, 2, k] - C[s, 0, k])
    return dist, foot, item, par


@njit
def _points_near(Q, start, count, lo, h, dims, A, B, lim):
    """Which of the points Q (N, 3), sorted by cell (cell c holds rows start[c]:start[c + 1] of a
    dense grid of dims cells of h from lo; count (cells,) int32 their numbers), lie within lim of
    any of the segments A[s] -> B[s] (S, 3): (N,) bool, in Q's order.  Each segment visits the
    cells of its bounding box grown by lim, skipping cells whose points are all hit already (the
    segments of neighbouring passes cover most cells after two or three passes)."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    hit = np.zeros(Q.shape[0], np.bool_)
    left = count.copy()                                 # points of each cell not hit yet
    S, den, bmin, bmax = _segments(A, B)
    lim2 = lim * lim
    for s in range(A.shape[0]):
        x0 = max(np.int64(np.floor((bmin[s, 0] - lim - lo[0]) / h)), 0)
        x1 = min(np.int64(np.floor((bmax[s, 0] + lim - lo[0]) / h)), nx - 1)
        y0 = max(np.int64(np.floor((bmin[s, 1] - lim - lo[1]) / h)), 0)
        y1 = min(np.int64(np.floor((bmax[s, 1] + lim - lo[1]) / h)), ny - 1)
        z0 = max(np.int64(np.floor((bmin[s, 2] - lim - lo[2]) / h)), 0)
        z1 = min(np.int64(np.floor((bmax[s, 2] + lim - lo[2]) / h)), nz - 1)
        for ix in range(x0, x1 + 1):
            for iy in range(y0, y1 + 1):
                base = (ix * ny + iy) * nz
                for iz in range(z0, z1 + 1):
                    c = base + iz
                    if left[c] == 0:
                        continue
                    for e in range(start[c], start[c + 1]):
                        if not hit[e] and _on_segment(S, den, s, Q[e, 0], Q[e, 1], Q[e, 2])[0] <= lim2:
                            hit[e] = True
                            left[c] -= 1
    return hit


class _Grid:
    """Items C of one kind in a grid of cells of ``h`` m (built by the subclasses).
    ``kernel_data``: the ``GridData`` the kernels take."""

    kind = SEGMENT

    def _set(self, C, table):
        # large arrays made by the kernels are copied into numpy's memory, which asks the kernel
        # for huge pages (fewer TLB misses in the scattered reads of a query: about 5 % on a
        # 290k-face mesh)
        table = tuple(np.array(a) if isinstance(a, np.ndarray) and a.nbytes >= _HUGE_BYTES else a for a in table)
        self.C, self.h = C, float(table[-1])
        self.kernel_data = GridData(C, *table)

    def _query(self, X, groups, max_m: float, any_within: bool):
        X = np.ascontiguousarray(np.asarray(X, np.float64).reshape(-1, 3))
        g = np.ascontiguousarray(np.broadcast_to(groups, (len(X),)), np.int64)
        G, max_m, any_within = self.kernel_data, float(max_m), bool(any_within)
        if len(X) < _SPLIT_N:
            return _query(self.kind, X, g, G, max_m, any_within)
        m = len(X) // 2                         # in two halves at once (the kernel releases the GIL)
        first = _pool().submit(_query, self.kind, X[:m], g[:m], G, max_m, any_within)
        b = _query(self.kind, X[m:], g[m:], G, max_m, any_within)
        a = first.result()
        return tuple(np.concatenate((u, v)) for u, v in zip(a, b))


class SegmentGrid(_Grid):
    """Segments A[s] -> B[s] (S, 3) m, each of a group ``groups`` (S,) int >= 0, in cells of
    ``cell_m`` (best about the distance the queries are answered at; grown where the segments are
    long against it)."""

    kind = SEGMENT

    def __init__(self, A: np.ndarray, B: np.ndarray, groups: np.ndarray, cell_m: float):
        C, den, bmin, bmax = _segments(np.ascontiguousarray(A, np.float64), np.ascontiguousarray(B, np.float64))
        self._set(C, _build(bmin, bmax, np.ascontiguousarray(groups, np.int64), float(cell_m), C, den))
        self.n = len(C)

    def query(self, X: np.ndarray, groups: np.ndarray, max_m: float = np.inf, any_within: bool = False):
        """Nearest segment to each X (N, 3) among those of its group (N,) (-1: none), searched
        within max_m; with any_within, the first one found within max_m (for "is any within").
        Returns (distance (N,) m, inf where none; foot (N, 3), X where none; segment id (N,)
        int64, -1 where none; t (N,) in [0, 1] along the segment)."""
        d, foot, s, par = self._query(X, groups, max_m, any_within)
        return d, foot, s, par[:, 0].copy()


    @classmethod
    def of_polylines(cls, points: np.ndarray, lens: np.ndarray, groups: np.ndarray, cell_m: float):
        """The segments of the polylines points[a_i:a_i + lens[i]] (stacked, lens > 0; polyline i of
        group groups[i]), built in one compiled call.  Returns (grid, first (N,) and last (N,)
        point flags, the first point of each segment (S,))."""
        points = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3))
        lens = np.ascontiguousarray(np.asarray(lens, np.int64).reshape(-1))
        groups = np.ascontiguousarray(np.asarray(groups, np.int64).reshape(-1))
        if np.any(lens <= 0) or lens.sum() != len(points) or len(groups) != len(lens):
            raise ValueError("polyline lengths must be > 0 and add up to the points, with one group per polyline")
        first, last, start, C, table = _polyline_grid(points, lens, groups, float(cell_m))
        self = cls.__new__(cls)
        self._set(C, table)
        self.n = len(C)
        return self, first, last, start


def dense_cells(extent_m: np.ndarray, cell_m: float, max_cells: int) -> tuple[float, np.ndarray]:
    """Cells of a dense grid over a box of ``extent_m`` (3,): (cell size, at least cell_m, grown by
    1.25 until the grid has at most max_cells cells; dims (3,) int64 cells per axis)."""
    h = float(cell_m)
    while True:
        dims = (np.floor(np.asarray(extent_m, np.float64) / h) + 1).astype(np.int64)
        if float(np.prod(dims.astype(np.float64))) <= max_cells:        # (as floats: no wrap-round)
            return h, dims
        h *= 1.25


class PointGrid:
    """Points P (N, 3) m in a dense grid of cells of ``cell_m`` over their box (grown where that
    would take more than ``_POINT_CELLS`` cells), sorted by cell; ``near``: which of them are
    close to a set of polylines (the coverage of a tool path; cells of 1.5 to 3 times the distance
    are fastest)."""

    def __init__(self, P: np.ndarray, cell_m: float):
        P = np.ascontiguousarray(np.asarray(P, np.float64).reshape(-1, 3))
        self.n = len(P)
        lo = P.min(axis=0) if self.n else np.zeros(3)
        ext = (P.max(axis=0) - lo) if self.n else np.zeros(3)
        h, dims = dense_cells(ext, float(cell_m), _POINT_CELLS)
        cell = np.minimum(np.floor((P - lo) / h).astype(np.int64), dims - 1) if self.n else np.zeros((0, 3), np.int64)
        flat = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
        self._order = np.argsort(flat, kind="stable")          # the points by cell
        self._Q = np.ascontiguousarray(P[self._order])
        self._count = np.bincount(flat, minlength=int(np.prod(dims))).astype(np.int32)
        self._start = np.concatenate(([0], np.cumsum(self._count, dtype=np.int64)))
        self._lo, self._h, self._dims = lo, h, dims

    def near(self, polylines: list[np.ndarray], lim_m: float) -> np.ndarray:
        """(N,) bool: the point lies within lim_m of a segment of the polylines (each (K_i, 3))."""
        segs = [(p[:-1], p[1:]) if len(p) > 1 else (p, p) for p in polylines if len(p)]
        if not segs or not self.n:
            return np.zeros(self.n, bool)
        A = np.ascontiguousarray(np.concatenate([a for a, _ in segs]), np.float64)
        B = np.ascontiguousarray(np.concatenate([b for _, b in segs]), np.float64)
        args = (self._Q, self._start, self._count, self._lo, self._h, self._dims)
        if len(A) < _SPLIT_N // 4:
            hit = _points_near(*args, A, B, float(lim_m))
        else:
            m = len(A) // 2                         # two halves of the segments at once
            first = _pool().submit(_points_near, *args, A[:m], B[:m], float(lim_m))
            hit = _points_near(*args, A[m:], B[m:], float(lim_m)) | first.result()
        out = np.zeros(self.n, bool)
        out[self._order] = hit
        return out


class TriangleGrid(_Grid):
    """The triangles of a mesh: vertices (V, 3) m, faces (F, 3), in cells of ``cell_m`` (default
    twice the median edge length)."""

    kind = TRIANGLE

    def __init__(self, vertices_m: np.ndarray, faces: np.ndarray, cell_m: float | None = None):
        C = np.ascontiguousarray(np.asarray(vertices_m, np.float64)[np.asarray(faces, np.int64)])
        if cell_m is None:
            e = np.linalg.norm(C[:, 1] - C[:, 0], axis=1)
            cell_m = 2.0 * float(np.median(e)) if len(e) and np.median(e) > 0 else 1e-3
        self._set(C, _build(C.min(axis=1), C.max(axis=1), np.zeros(len(C), np.int64), float(cell_m), C,
                            np.ones(len(C))))

    def query(self, X: np.ndarray):
        """Closest points on the mesh to X (N, 3): (distance (N,) m, point (N, 3), face (N,)
        int64, area coordinates (N, 3) of the point in its face's corners)."""
        d, foot, f, par = self._query(X, 0, np.inf, False)
        w = np.column_stack((1.0 - par[:, 0] - par[:, 1], par))
        return d, foot, f, w


@functools.cache
def _pool():
    """One worker thread for the second half of large queries (forked children get their own)."""
    return ThreadPoolExecutor(1, thread_name_prefix="helmetcam-cellgrid")


if hasattr(os, "register_at_fork"):                  # (Unix only)
    os.register_at_fork(after_in_child=_pool.cache_clear)
