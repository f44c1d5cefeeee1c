"""The line-width measure's compiled kernel (numba): for every contact point, the nearest point of
the near-parallel contact segments of the other passes (``metrics.nearest_line_widths``).

Segments sit in a dense grid by their midpoints; a point visits the cells within the reach plus
half the longest segment.  The nearest point of all those segments counts unless it is at (or
within ``end_tol_m`` of) an end of its polyline: that measures a pass end, or a pass continuing
this one, not the spacing."""

from __future__ import annotations

import math

import numpy as np

from .cellgrid import dense_cells
from .jit import njit

_MAX_CELLS = 2_000_000


@njit(leaf=True)
def parallel_distance(A, B, s, px, py, pz, tx, ty, tz, cos_min):
    """The distance from the point (px, py, pz) to segment s (A[s] -> B[s]) when its direction is
    within ``cos_min`` (|cos|) of the unit feed (tx, ty, tz), else inf; with the foot's t (0..1)
    and the segment's length."""
    dx, dy, dz = B[s, 0] - A[s, 0], B[s, 1] - A[s, 1], B[s, 2] - A[s, 2]
    L2 = dx * dx + dy * dy + dz * dz
    if L2 <= 0.0:
        return math.inf, 0.0, 0.0
    L = math.sqrt(L2)
    if abs(dx * tx + dy * ty + dz * tz) / L < cos_min:
        return math.inf, 0.0, L
    t = ((px - A[s, 0]) * dx + (py - A[s, 1]) * dy + (pz - A[s, 2]) * dz) / L2
    t = min(max(t, 0.0), 1.0)
    fx, fy, fz = A[s, 0] + t * dx - px, A[s, 1] + t * dy - py, A[s, 2] + t * dz - pz
    return math.sqrt(fx * fx + fy * fy + fz * fz), t, L


@njit
def _nearest(X, Tx, xp, A, B, sp, first, last, start, count, order, lo, h, dims, reach, pad, cos_min, end_tol,
             out_d, out_p):
    ny, nz = dims[1], dims[2]
    for i in range(X.shape[0]):
        px, py, pz = X[i, 0], X[i, 1], X[i, 2]
        best = math.inf
        who = -1
        at_end = False
        r = reach + pad
        c0x = max(int(math.floor((px - r - lo[0]) / h)), 0)
        c0y = max(int(math.floor((py - r - lo[1]) / h)), 0)
        c0z = max(int(math.floor((pz - r - lo[2]) / h)), 0)
        c1x = min(int(math.floor((px + r - lo[0]) / h)), dims[0] - 1)
        c1y = min(int(math.floor((py + r - lo[1]) / h)), dims[1] - 1)
        c1z = min(int(math.floor((pz + r - lo[2]) / h)), dims[2] - 1)
        for cx in range(c0x, c1x + 1):
            for cy in range(c0y, c1y + 1):
                for cz in range(c0z, c1z + 1):
                    cell = (cx * ny + cy) * nz + cz
                    for q in range(start[cell], start[cell] + count[cell]):
                        s = order[q]
                        if sp[s] == xp[i]:
                            continue
                        d, t, L = parallel_distance(A, B, s, px, py, pz, Tx[i, 0], Tx[i, 1], Tx[i, 2], cos_min)
                        if d < best:
                            best = d
                            who = sp[s]
                            at_end = (first[s] and t * L < end_tol) or (last[s] and (1.0 - t) * L < end_tol)
        if best <= reach and not at_end:
            out_d[i] = best
            out_p[i] = who


def nearest_parallel(X, Tx, xp, A, B, sp, first, last, reach_m: float, cos_min: float, end_tol_m: float):
    """For points X (N, 3) m with unit feeds Tx (N, 3) on passes xp (N,): the distance (N,) m to the
    nearest point of the segments A->B (S, 3) of the other passes sp (S,) within reach_m (inf: none,
    or that point is a polyline end), and that pass (-1: none).  first / last (S,) bool: the segment opens / closes its
    polyline.  cos_min: |cos| of the largest angle between a point's feed and a segment."""
    f = lambda a: np.ascontiguousarray(a, np.float64)  # noqa: E731
    A, B, X = f(A), f(B), f(X)
    out_d = np.full(len(X), np.inf)
    out_p = np.full(len(X), -1, np.int64)
    if not len(X) or not len(A):
        return out_d, out_p
    M = 0.5 * (A + B)
    pad = 0.5 * float(np.max(np.linalg.norm(B - A, axis=1)))
    lo = np.minimum(M.min(axis=0), X.min(axis=0))
    hi = np.maximum(M.max(axis=0), X.max(axis=0))
    h, dims = dense_cells(hi - lo, max(reach_m, 1e-6), _MAX_CELLS)
    cell = np.minimum(np.floor((M - lo) / h).astype(np.int64), dims - 1)
    flat = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    order = np.argsort(flat, kind="stable")
    count = np.bincount(flat, minlength=int(np.prod(dims))).astype(np.int64)
    start = np.concatenate(([0], np.cumsum(count)))
    _nearest(X, f(Tx), np.asarray(xp, np.int64), A, B, np.asarray(sp, np.int64), np.asarray(first, np.bool_),
             np.asarray(last, np.bool_), start, count, order, f(lo), float(h), dims, float(reach_m), pad,
             float(cos_min), float(end_tol_m), out_d, out_p)
    return out_d, out_p
