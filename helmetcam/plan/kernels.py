"""Compiled loops of the planner (numba): contact points at an exact step along dense curves
(paper eq. 14-18, ``step_many``), the runs of valid offset candidates (``clip_runs``) and the
Newton steps that bring points onto the mesh at the line width from the neighbouring pass
(``offset_correct``, ``newton_step``; each point projected and measured in the same loop).  The
steps of a whole offset round built from them are in ``roundkernels``.

``bspline`` and ``passes`` document the methods; here they loop over the curves or points in
one call, so a planner round with a few short passes costs a few kernel calls instead of some
hundred small numpy operations.  Lengths in metres.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from .cellgrid import SEGMENT, nearest_item
from .jit import njit
from .meshquery import project_one

NEWTON_MIN_GRADIENT2 = 0.04
"""The smallest squared length the Newton steps of ``offset_correct`` divide by (dimensionless).
A step moves a point along the surface gradient g of its distance d to the neighbouring pass by
(d - d_w) / |g|^2, and |g| <= 1 (the distance's spatial gradient is a unit vector; g is its
tangential part).  Where |g| is small the neighbour's foot lies nearly along the surface normal
(a pass end folding under the point, a tight fold of the shell) and the full step would throw the
point far off; the clamp |g|^2 >= 0.04 (|g| >= 0.2) limits a step to 5 |d - d_w|, and the next
iterations (or the run's validity test) take it from there.  On a smooth part away from the
pass ends |g|^2 is close to 1 (the foot lies beside the point, in its tangent plane), far from the
clamp."""

NewtonSettings = namedtuple("NewtonSettings", "d_w tol max_iterations outside_ratio outside_min_m first_trust_m")
NewtonSettings.__doc__ = """How ``offset_correct`` brings points to the line width: d_w (m) from the
polylines, within tol (m), at most max_iterations Newton steps; the projections' outside test
(``meshquery.project_one``: outside_ratio, outside_min_m m) and the first projection's trust radius
first_trust_m (m)."""
Corrected = namedtuple("Corrected", "points normals outside distance foot item t first")
Corrected.__doc__ = """``offset_correct``'s answer: points (N, 3) on the mesh, their normals (N, 3), outside (N,) bool,
distance (N,) m to the polylines (inf where the group has none), foot (N, 3) and segment item (N,)
(-1 where none) and its parameter t (N,), and the first projection (N, 3) of each point."""


@njit
def _interp(s, s_D, D, L):
    """Points (K, 3) at arc lengths s (clipped to [0, L]) of the dense curve D (M, 3) whose
    cumulative arc length is s_D (M,)."""
    u = np.minimum(np.maximum(s, 0.0), L)
    X = np.empty((len(s), 3))
    for k in range(3):
        X[:, k] = np.interp(u, s_D, D[:, k])
    return X


@njit
def _one_curve(D, step, tol, rounds):
    """The arc lengths (K,) of the contact points on one dense curve D (M, 3) and its arc length
    table (M,) and length L."""
    M = D.shape[0]
    s_D = np.zeros(M)
    for i in range(1, M):
        dx, dy, dz = D[i, 0] - D[i - 1, 0], D[i, 1] - D[i - 1, 1], D[i, 2] - D[i - 1, 2]
        s_D[i] = s_D[i - 1] + np.sqrt(dx * dx + dy * dy + dz * dz)
    L = s_D[M - 1]
    # eq. (14-18): d'_s = L / n when it stays within the tolerance, else the step with end margins
    n = max(1, np.int64(np.rint(L / step)))
    fit = abs(L / n - step) <= tol
    d0 = L / n if fit else step
    if not fit:
        n = np.int64(np.floor(L / step))
    s0 = 0.0 if fit else 0.5 * (L - n * step)
    if L < 0.5 * step:                                  # one point in the middle
        n, d0, s0 = 0, 0.0, 0.5 * L
    s = s0 + d0 * np.arange(n + 1).astype(np.float64)
    fitted = n >= 1 and abs(s[0]) < 1e-12 and abs(s[n] - L) < 1e-9
    for _ in range(rounds):
        if len(s) < 2:
            break
        X = _interp(s, s_D, D, L)
        K = len(s)
        c = np.empty(K - 1)
        w = np.empty(K - 1)
        sw = 0.0
        for j in range(K - 1):
            dx, dy, dz = X[j + 1, 0] - X[j, 0], X[j + 1, 1] - X[j, 1], X[j + 1, 2] - X[j, 2]
            c[j] = np.sqrt(dx * dx + dy * dy + dz * dz)
            w[j] = (s[j + 1] - s[j]) / max(c[j], 1e-12)
            sw += w[j]
        ratio = L / (sw if sw > 0 else 1.0)
        if fitted and abs(ratio - step) > tol:          # chords too short: the fixed step
            n_f = np.int64(np.floor(c.sum() / step))
            s = 0.5 * (L - n_f * step) + step * np.arange(n_f + 1).astype(np.float64)
            fitted = False
            continue
        scale = ratio if fitted else step
        inc = np.cumsum(w * scale)
        start = 0.0 if fitted else min(s[0], max(0.0, L - inc[K - 2]))
        s_new = np.empty(K)
        s_new[0] = start
        s_new[1:] = start + inc
        if not fitted:
            s_new = s_new[s_new <= L + 1e-9]
        s = s_new
    return s, s_D, L


@njit
def step_many(D_all, starts, step, tol, rounds):
    """Contact points with equal chords on the dense curves D_all[starts[i]:starts[i + 1]] ((M_i, 3)
    each, points on the mesh), all curves in one call.  Returns (points (sum K_i, 3), K_i (n,)).

    Per curve of arc length L: the corrected step d'_s = L / round(L / d_s) (eq. 14, rounding
    instead of floor: half the error) makes the pass start and end on the curve's ends; when d'_s
    would differ from d_s by more than ``tol`` (short passes) d_s is kept and the remainder split
    evenly at both ends; a curve shorter than d_s / 2 gets one point in its middle.  The carried
    remainder L_e of eq. (15-18) is implicit in the cumulative arc length.  Then (``rounds`` times)
    the arc increments are scaled by step/chord so each chord (not each arc) equals the step; when a
    fitted curve's equal chord would leave the tolerance, the fixed step with end margins is used."""
    n_c = len(starts) - 1
    out = []
    counts = np.zeros(n_c, np.int64)
    total = 0
    for i in range(n_c):
        D = D_all[starts[i]:starts[i + 1]]
        if D.shape[0] == 0:                             # an empty curve: no points
            out.append(np.empty((0, 3)))
            continue
        s, s_D, L = _one_curve(D, step, tol, rounds)
        X = _interp(s, s_D, D, L)
        out.append(X)
        counts[i] = len(X)
        total += len(X)
    P = np.empty((total, 3))
    a = 0
    for i in range(n_c):
        P[a:a + counts[i]] = out[i]
        a += counts[i]
    return P, counts


@njit
def clip_runs(X, valid, g, rim, has_rim, min_len, split_jumps):
    """Runs of the ordered candidates X (N, 3) that are valid and inside (g >= 0), each closed at
    a region boundary by the linear crossing point and, with ``has_rim``, at the rim by the
    boundary point rim[nb] (N, 3; NaN: none) of the first outside candidate nb, continued along
    the end tangent; split_jumps: also split where a gap is over 3 median gaps.  Consecutive
    points closer than 0.1 um are merged; runs shorter than 2 points or min_len are dropped.
    Returns (points (R, 3), run lengths (n_runs,))."""
    n = X.shape[0]
    ok = valid & (g >= 0)
    gaps = np.empty(max(n - 1, 0))
    for i in range(n - 1):
        dx, dy, dz = X[i + 1, 0] - X[i, 0], X[i + 1, 1] - X[i, 1], X[i + 1, 2] - X[i, 2]
        gaps[i] = np.sqrt(dx * dx + dy * dy + dz * dz)
    both = ok[1:] & ok[:-1]
    h = np.median(gaps[both]) if both.any() else np.inf
    out = np.empty((3 * n, 3))
    lens = np.empty(n, np.int64)
    n_out = 0
    n_runs = 0
    run = np.empty((n + 2, 3))
    i = 0
    while i < n:
        if not ok[i]:
            i += 1
            continue
        j = i                                           # the run i..j
        while j + 1 < n and ok[j + 1] and not (split_jumps and gaps[j] > 3.0 * h):
            j += 1
        m = 0
        for side in range(2):
            end, nb = (i, i - 1) if side == 0 else (j, j + 1)
            pt = np.empty(3)
            have = False
            if 0 <= nb < n:
                if valid[nb] and g[nb] < 0:                      # region boundary: crossing point
                    t = g[end] / (g[end] - g[nb])
                    for k in range(3):
                        pt[k] = X[end, k] + t * (X[nb, k] - X[end, k])
                    have = True
                elif has_rim and not valid[nb] and np.isfinite(rim[nb, 0]) and np.isfinite(rim[nb, 1]) \
                        and np.isfinite(rim[nb, 2]):
                    inner = end + 1 if side == 0 else end - 1   # the end tangent, up to the rim point
                    if i <= inner <= j:
                        u = X[end] - X[inner]
                        u = u / max(np.sqrt(np.sum(u * u)), 1e-15)
                        t = np.sum((rim[nb] - X[end]) * u)
                        if 1e-6 < t <= 2.0 * h:
                            pt[:] = X[end] + t * u
                            have = True
            if side == 0:
                if have:
                    run[m] = pt
                    m += 1
                run[m:m + j - i + 1] = X[i:j + 1]
                m += j - i + 1
            elif have:
                run[m] = pt
                m += 1
        a = n_out                                       # merge near-duplicates, then the length
        total = 0.0
        for k in range(m):
            if k > 0:
                dx, dy, dz = run[k, 0] - run[k - 1, 0], run[k, 1] - run[k - 1, 1], run[k, 2] - run[k - 1, 2]
                if np.sqrt(dx * dx + dy * dy + dz * dz) <= 1e-7:
                    continue
            if n_out > a:
                dx, dy, dz = run[k, 0] - out[n_out - 1, 0], run[k, 1] - out[n_out - 1, 1], run[k, 2] - out[n_out - 1, 2]
                total += np.sqrt(dx * dx + dy * dy + dz * dz)
            out[n_out] = run[k]
            n_out += 1
        if n_out - a >= 2 and total >= min_len:
            lens[n_runs] = n_out - a
            n_runs += 1
        else:
            n_out = a
        i = j + 1
    return out[:n_out], lens[:n_runs]


@njit(leaf=True)
def foot_at_end(seg_start, first, last, item, t):
    """Whether the foot at parameter t on segment item of a ``PolylineSet`` (its segment_start,
    first and last point flags; item -1: none) is an end of its polyline (or there is none)."""
    n = len(first)
    if item < 0 or n == 0:
        return True
    s = seg_start[item]
    return (t <= 1e-9 and first[s]) or (t >= 1 - 1e-9 and last[min(s + 1, n - 1)])


@njit
def feet_at_ends(seg_start, first, last, item, t):
    """``foot_at_end`` of every (item[i], t[i]): (N,) bool."""
    out = np.empty(len(item), np.bool_)
    for i in range(len(item)):
        out[i] = foot_at_end(seg_start, first, last, item[i], t[i])
    return out


@njit(leaf=True)
def _foot(C, s, t):
    """The point at parameter t on segment s of a ``cellgrid`` segment set C (``GridData.C``)."""
    return C[s, 0, 0] + t * C[s, 1, 0], C[s, 0, 1] + t * C[s, 1, 1], C[s, 0, 2] + t * C[s, 1, 2]


@njit(leaf=True)
def _seed_bound(C, seeds, i, qx, qy, qz):
    """An upper bound (m) on the distance from q to the segments of a grid (C (S, 2, 3): start,
    direction): its distance to the segments seeds[i] (-1: none), a little more; inf with none.
    With it as the search bound the nearest segment comes out the same, found sooner."""
    best2 = np.inf
    for k in range(seeds.shape[1]):
        s = seeds[i, k]
        if s < 0:
            continue
        ax, ay, az = qx - C[s, 0, 0], qy - C[s, 0, 1], qz - C[s, 0, 2]
        dx, dy, dz = C[s, 1, 0], C[s, 1, 1], C[s, 1, 2]
        t = min(max((ax * dx + ay * dy + az * dz) / max(dx * dx + dy * dy + dz * dz, 1e-30), 0.0), 1.0)
        rx, ry, rz = ax - t * dx, ay - t * dy, az - t * dz
        best2 = min(best2, rx * rx + ry * ry + rz * rz)
    return np.sqrt(best2) * (1.0 + 1e-9) + 1e-12


@njit
def offset_correct(M, G, X0, groups, newton, seeds):
    """Move every point X0[i] (N, 3) over the mesh M (``meshquery.MeshData``) until its
    distance to the polylines G (a ``cellgrid.SegmentGrid``'s ``GridData``, group groups[i]) is
    within newton.tol of newton.d_w (a ``NewtonSettings``): projected onto the mesh, then Newton
    steps on the exact Euclidean distance along its surface gradient (at most
    newton.max_iterations, the gradient clamped at ``NEWTON_MIN_GRADIENT2``; a good first guess
    takes none), each step
    projected (a walk from the current face, without the look round concave creases).  The first
    projection walks from the previous point's face (the points come in pass order; not from a
    point farther than d_w) and takes the walk's answer within first_trust_m of the surface
    (``meshquery.project_one``; a local minimum farther out is as good a start for the Newton
    steps).  seeds: (N, k) int64, segments of G in
    each point's group near it (-1: none; its source's, for an offset candidate), which bound the
    nearest-segment searches (``_seed_bound``).  Returns a ``Corrected``."""
    d_w, tol, max_iterations = newton.d_w, newton.tol, newton.max_iterations
    outside_ratio, outside_min_m, first_trust_m = newton.outside_ratio, newton.outside_min_m, newton.first_trust_m
    N = X0.shape[0]
    C = G.C
    X, Nn, first, foot = np.empty((N, 3)), np.empty((N, 3)), np.empty((N, 3)), np.empty((N, 3))
    outside = np.empty(N, np.bool_)
    dist, tt = np.empty(N), np.empty(N)
    seg = np.empty(N, np.int64)
    f = -1
    for i in range(N):
        if i > 0 and ((X0[i, 0] - X0[i - 1, 0]) ** 2 + (X0[i, 1] - X0[i - 1, 1]) ** 2
                      + (X0[i, 2] - X0[i - 1, 2]) ** 2) > d_w * d_w:
            f = -1                                      # the previous point is not close by (another pass)
        p = project_one(M, X0[i, 0], X0[i, 1], X0[i, 2], f, outside_ratio, outside_min_m, np.inf, first_trust_m,
                        first_trust_m <= 0.0)
        qx, qy, qz, nx, ny, nz, f, out = p.x, p.y, p.z, p.nx, p.ny, p.nz, p.face, p.outside
        first[i, 0], first[i, 1], first[i, 2] = qx, qy, qz
        hit = nearest_item(SEGMENT, G, qx, qy, qz, groups[i], _seed_bound(C, seeds, i, qx, qy, qz), False)
        d, s, t = hit.distance, hit.item, hit.p1
        it = 0
        while not out and s >= 0 and abs(d - d_w) >= tol and it < max_iterations:
            fx, fy, fz = _foot(C, s, t)
            ux, uy, uz = qx - fx, qy - fy, qz - fz
            un = max(np.sqrt(ux * ux + uy * uy + uz * uz), 1e-15)
            ux, uy, uz = ux / un, uy / un, uz / un
            un = ux * nx + uy * ny + uz * nz                    # surface gradient of the distance
            gx, gy, gz = ux - un * nx, uy - un * ny, uz - un * nz
            k = (d - d_w) / max(gx * gx + gy * gy + gz * gz, NEWTON_MIN_GRADIENT2)
            p = project_one(M, qx - k * gx, qy - k * gy, qz - k * gz, f, outside_ratio, outside_min_m, np.inf, 0.0,
                            False)
            qx, qy, qz, nx, ny, nz, f = p.x, p.y, p.z, p.nx, p.ny, p.nz, p.face
            out = out or p.outside
            hit = nearest_item(SEGMENT, G, qx, qy, qz, groups[i], _seed_bound(C, seeds, i, qx, qy, qz), False)
            d, s, t = hit.distance, hit.item, hit.p1
            it += 1
        X[i, 0], X[i, 1], X[i, 2], Nn[i, 0], Nn[i, 1], Nn[i, 2] = qx, qy, qz, nx, ny, nz
        outside[i], dist[i], seg[i], tt[i] = out, d, s, t
        if s >= 0:
            foot[i, 0], foot[i, 1], foot[i, 2] = _foot(C, s, t)
        else:
            foot[i, 0], foot[i, 1], foot[i, 2] = qx, qy, qz
    return Corrected(X, Nn, outside, dist, foot, seg, tt, first)


@njit(leaf=True)
def newton_move(G, x0, x1, x2, g, d_w):
    """The point x moved by one Newton step on its distance d to the polylines G (group g) along
    the distance's spatial gradient u: x - (d - d_w) u (unchanged where the group has none)."""
    x0, x1, x2, _ = _newton_move(G, x0, x1, x2, g, d_w, np.inf)
    return x0, x1, x2


@njit(leaf=True)
def _newton_move(G, x0, x1, x2, g, d_w, bound):
    """``newton_move`` with the nearest-segment search bounded by ``bound`` (m; at least the
    distance, as ``_seed_bound`` gives); also returns the nearest segment (-1: none)."""
    hit = nearest_item(SEGMENT, G, x0, x1, x2, g, bound, False)
    d, s, t = hit.distance, hit.item, hit.p1
    if s < 0:
        return x0, x1, x2, s
    fx, fy, fz = _foot(G.C, s, t)
    ux, uy, uz = x0 - fx, x1 - fy, x2 - fz
    k = (d - d_w) / max(np.sqrt(ux * ux + uy * uy + uz * uz), 1e-15)
    return x0 - k * ux, x1 - k * uy, x2 - k * uz, s


@njit
def newton_step(M, G, X, groups, d_w, outside_ratio, outside_min_m):
    """For every point X[i] (N, 3) already near the mesh M: one Newton step on the distance to the
    polylines G (group groups[i]) along its spatial gradient u, then the projection onto the mesh
    (a walk from the previous point's face, without the look round concave creases: the point is
    within micrometres of the mesh).  The projection removes the step's normal part: for a
    neighbour at d_w on a surface of radius R, u.n ~ d_w / 2R, and the step's relative error
    (u.n)^2 is below 1 % for d_w / R < 0.2.  The points come in pass order: the segment nearest to
    the one before (same group) bounds each one's search (``_seed_bound``).  Returns (points
    (N, 3), normals (N, 3))."""
    N = X.shape[0]
    P, Nn = np.empty((N, 3)), np.empty((N, 3))
    C = G.C
    seed = np.full((1, 1), -1, np.int64)
    f = -1
    for i in range(N):
        if i == 0 or groups[i] != groups[i - 1]:
            seed[0, 0] = -1
        x0, x1, x2, seed[0, 0] = _newton_move(G, X[i, 0], X[i, 1], X[i, 2], groups[i], d_w,
                                              _seed_bound(C, seed, 0, X[i, 0], X[i, 1], X[i, 2]))
        p = project_one(M, x0, x1, x2, f, outside_ratio, outside_min_m, np.inf, 0.0, False)   # from the previous face
        P[i, 0], P[i, 1], P[i, 2], Nn[i, 0], Nn[i, 1], Nn[i, 2], f = p.x, p.y, p.z, p.nx, p.ny, p.nz, p.face
    return P, Nn

