"""The removal integral's compiled kernel (numba): every contact segment against the surface
vertices of the grid cells its footprint can reach, the time-integrated pressure summed per vertex.

The vertices are sorted into a dense grid (``helmetcam.plan.cellgrid.dense_cells``, cells of about
the footprint's reach); a segment visits the cells of its box grown by the reach.  Per (segment,
vertex) pair: the vertex in the segment's tangent frame (s along, y across, h off the plane), the
overlap of the footprint's chord at y with the segment, and the integral of the pressure profile
over it (see ``helmetcam.removal.model``)."""

from __future__ import annotations

import math

import numpy as np

from ..plan.cellgrid import dense_cells
from ..plan.jit import njit

STRIP, DISC_UNIFORM, DISC_HERTZ = 0, 1, 2
EDGE_M = 1e-7            # half-width of the strip edge's ramp (m)
_MAX_CELLS = 4_000_000


@njit(leaf=True)
def _hertz_F(w, b):
    """Antiderivative of sqrt(b^2 - w^2), w clipped to [-b, b]."""
    if w > b:
        w = b
    elif w < -b:
        w = -b
    if b <= 0.0:
        return 0.0
    r = b * b - w * w
    x = w / b
    if x > 1.0:
        x = 1.0
    elif x < -1.0:
        x = -1.0
    return 0.5 * (w * math.sqrt(max(r, 0.0)) + b * b * math.asin(x))


@njit
def _dwell(Q, NQ, start, count, lo, h, dims, A, T, N, L, inv_v, kind, half_y, half_u, h_max, reach, out):
    """out[k] += integral of p/p_mean dt over every segment's footprint at sorted vertex k (s)."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    for i in range(A.shape[0]):
        ax, ay, az = A[i, 0], A[i, 1], A[i, 2]
        tx, ty, tz = T[i, 0], T[i, 1], T[i, 2]
        mx, my, mz = N[i, 0], N[i, 1], N[i, 2]
        bx, by, bz = my * tz - mz * ty, mz * tx - mx * tz, mx * ty - my * tx
        Li = L[i]
        ex, ey, ez = ax + Li * tx, ay + Li * ty, az + Li * tz
        c0 = np.empty(3, np.int64)
        c1 = np.empty(3, np.int64)
        c0[0] = int(math.floor((min(ax, ex) - reach - lo[0]) / h))
        c0[1] = int(math.floor((min(ay, ey) - reach - lo[1]) / h))
        c0[2] = int(math.floor((min(az, ez) - reach - lo[2]) / h))
        c1[0] = int(math.floor((max(ax, ex) + reach - lo[0]) / h))
        c1[1] = int(math.floor((max(ay, ey) + reach - lo[1]) / h))
        c1[2] = int(math.floor((max(az, ez) + reach - lo[2]) / h))
        for d in range(3):
            if c0[d] < 0:
                c0[d] = 0
            if c1[d] > dims[d] - 1:
                c1[d] = dims[d] - 1
        for cx in range(c0[0], c1[0] + 1):
            for cy in range(c0[1], c1[1] + 1):
                base = (cx * ny + cy) * nz
                for cz in range(c0[2], c1[2] + 1):
                    cell = base + cz
                    for k in range(start[cell], start[cell] + count[cell]):
                        dx, dy, dz = Q[k, 0] - ax, Q[k, 1] - ay, Q[k, 2] - az
                        hh = dx * mx + dy * my + dz * mz
                        if hh > h_max or hh < -h_max:
                            continue
                        y = dx * bx + dy * by + dz * bz
                        yabs = abs(y)
                        if yabs >= half_y + EDGE_M:
                            continue
                        wy = 1.0                        # the strip's edge: a ramp of 2 EDGE_M, so a vertex
                        if kind == STRIP and yabs > half_y - EDGE_M:   # on the line between two passes
                            wy = 0.5 + 0.5 * (half_y - yabs) / EDGE_M  # gets half from each
                        elif yabs >= half_y:
                            continue
                        if NQ[k, 0] * mx + NQ[k, 1] * my + NQ[k, 2] * mz <= 0.5:
                            continue
                        s = dx * tx + dy * ty + dz * tz
                        if kind == STRIP:
                            hu = half_u
                        else:
                            hu = math.sqrt(max(half_u * half_u - y * y, 0.0))
                        w0 = max(s - Li, -hu)
                        w1 = min(s, hu)
                        if w1 <= w0:
                            continue
                        if kind == DISC_HERTZ:
                            pw = 1.5 * (_hertz_F(w1, hu) - _hertz_F(w0, hu)) / half_u
                        else:
                            pw = w1 - w0
                        out[k] += wy * pw * inv_v[i]


def dwell_per_vertex(V, NV, A, T, N, L, v, kind: int, half_y: float, half_u: float, h_max: float) -> np.ndarray:
    """(V,) float64: the integral of p/p_mean dt (s) at each vertex of V (V, 3) m with unit normals
    NV (V, 3), over the contact segments (starts A (S, 3), unit directions T, unit normals N,
    lengths L (S,) m, speeds v (S,) m/s)."""
    V = np.ascontiguousarray(V, np.float64)
    out = np.zeros(len(V))
    if not len(V) or not len(A):
        return out
    reach = float(math.sqrt(half_u ** 2 + half_y ** 2 + h_max ** 2))
    lo = V.min(axis=0)
    hcell, dims = dense_cells(V.max(axis=0) - lo, max(reach, 1e-6), _MAX_CELLS)
    cell = np.minimum(np.floor((V - lo) / hcell).astype(np.int64), dims - 1)
    flat = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    order = np.argsort(flat, kind="stable")
    count = np.bincount(flat, minlength=int(np.prod(dims))).astype(np.int64)
    start = np.concatenate(([0], np.cumsum(count)))
    acc = np.zeros(len(V))
    f = lambda x: np.ascontiguousarray(x, np.float64)  # noqa: E731
    _dwell(f(V[order]), f(NV[order]), start, count, f(lo), float(hcell), dims, f(A), f(T), f(N), f(L),
           f(1.0 / np.asarray(v)), int(kind), float(half_y), float(half_u), float(h_max), reach, acc)
    out[order] = acc
    return out
