"""Compiled loops of the planner's rounds (numba): contact points at an exact step along dense
curves (paper eq. 14-18, ``step_many``), the runs of valid offset candidates (``clip_runs``) and
the Newton steps that bring points onto the mesh at the line width from the neighbouring pass
(``offset_correct``, ``newton_step``; each point projected and measured in the same loop).

``passes`` and ``bspline._clip_runs`` document the methods; here they loop over the curves or
points in one call, so a planner round with a few short passes costs a few kernel calls instead
of some hundred small numpy operations.  Lengths in metres.
"""

from __future__ import annotations

import numpy as np

from .cellgrid import _SEG, _gap, _nearest
from .jit import njit
from .meshquery import OUTSIDE_MIN_M, OUTSIDE_RATIO, project_one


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
    """Contact points of the curves D_all[starts[i]:starts[i + 1]] (dense, (M_i, 3) each).
    Returns (points (sum K_i, 3), K_i (n,))."""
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


@njit
def _foot(C, s, t):
    """The point at parameter t on segment s of a ``cellgrid`` segment set C."""
    return C[s, 0, 0] + t * C[s, 1, 0], C[s, 0, 1] + t * C[s, 1, 1], C[s, 0, 2] + t * C[s, 1, 2]


@njit
def offset_correct(M, G, X0, groups, d_w, tol, max_iterations, outside_ratio, outside_min_m, first_trust_m):
    """``passes.offset_correct`` for every point X0[i] (N, 3): project onto the mesh M
    (``MeshQuery.kernel_data``), then Newton steps on the distance to the polylines G (a
    ``cellgrid.SegmentGrid``'s kernel data, group groups[i]) until it is within tol of d_w, each
    step projected (walk from the current face).  The first projection walks from the previous
    point's face (the points come in pass order) and takes the walk's answer within first_trust_m
    of the surface (``meshquery.project_one``).  Returns (points (N, 3), normals (N, 3), outside
    (N,), distance (N,), foot (N, 3), segment item (N,), t (N,), first projection (N, 3))."""
    N = X0.shape[0]
    C = G[0]
    X, Nn, first, foot = np.empty((N, 3)), np.empty((N, 3)), np.empty((N, 3)), np.empty((N, 3))
    outside = np.empty(N, np.bool_)
    dist, tt = np.empty(N), np.empty(N)
    seg = np.empty(N, np.int64)
    f = -1
    for i in range(N):
        qx, qy, qz, nx, ny, nz, f, _, out = project_one(M, X0[i, 0], X0[i, 1], X0[i, 2], f, outside_ratio,
                                                        outside_min_m, np.inf, first_trust_m)
        first[i, 0], first[i, 1], first[i, 2] = qx, qy, qz
        d, s, t, _ = _nearest(_SEG, G, qx, qy, qz, groups[i], np.inf, False)
        it = 0
        while not out and s >= 0 and abs(d - d_w) >= tol and it < max_iterations:
            fx, fy, fz = _foot(C, s, t)
            ux, uy, uz = qx - fx, qy - fy, qz - fz
            un = max(np.sqrt(ux * ux + uy * uy + uz * uz), 1e-15)
            ux, uy, uz = ux / un, uy / un, uz / un
            un = ux * nx + uy * ny + uz * nz                    # surface gradient of the distance
            gx, gy, gz = ux - un * nx, uy - un * ny, uz - un * nz
            k = (d - d_w) / max(gx * gx + gy * gy + gz * gz, 0.04)
            qx, qy, qz, nx, ny, nz, f, _, o2 = project_one(M, qx - k * gx, qy - k * gy, qz - k * gz, f,
                                                           outside_ratio, outside_min_m, np.inf, 0.0)
            out = out or o2
            d, s, t, _ = _nearest(_SEG, G, qx, qy, qz, groups[i], np.inf, False)
            it += 1
        X[i, 0], X[i, 1], X[i, 2], Nn[i, 0], Nn[i, 1], Nn[i, 2] = qx, qy, qz, nx, ny, nz
        outside[i], dist[i], seg[i], tt[i] = out, d, s, t
        if s >= 0:
            foot[i, 0], foot[i, 1], foot[i, 2] = _foot(C, s, t)
        else:
            foot[i, 0], foot[i, 1], foot[i, 2] = qx, qy, qz
    return X, Nn, outside, dist, foot, seg, tt, first


@njit
def newton_step(M, G, X, groups, d_w, outside_ratio, outside_min_m):
    """``passes.newton_step`` for every point X[i] (N, 3): one Newton step along the spatial
    gradient of the distance to the polylines G (group groups[i]), then the projection onto the
    mesh M.  Returns (points (N, 3), normals (N, 3))."""
    N = X.shape[0]
    C = G[0]
    P, Nn = np.empty((N, 3)), np.empty((N, 3))
    f = -1
    for i in range(N):
        x0, x1, x2 = X[i, 0], X[i, 1], X[i, 2]
        d, s, t, _ = _nearest(_SEG, G, x0, x1, x2, groups[i], np.inf, False)
        if s >= 0:
            fx, fy, fz = _foot(C, s, t)
            ux, uy, uz = x0 - fx, x1 - fy, x2 - fz
            un = max(np.sqrt(ux * ux + uy * uy + uz * uz), 1e-15)
            k = (d - d_w) / un
            x0, x1, x2 = x0 - k * ux, x1 - k * uy, x2 - k * uz
        P[i, 0], P[i, 1], P[i, 2], Nn[i, 0], Nn[i, 1], Nn[i, 2], f, _, _ = project_one(
            M, x0, x1, x2, f, outside_ratio, outside_min_m, np.inf, 0.0)    # walks from the previous point's face
    return P, Nn


@njit
def offset_sources(M, P_all, N_all, starts, sigma, ext_m, step, d_w, off_m, outside_ratio, outside_min_m):
    """The source curves of an offset round (``bspline._offset_round``) for the passes
    P_all[starts[i]:starts[i + 1]] (K_i >= 2 points, normals N_all): each pass with its tangent
    straight tangent extensions (points every ``step`` over ``ext_m`` at both ends), the
    extension points projected onto the mesh and kept from the pass outwards up to the first that
    is off the mesh or farther than ``off_m`` from it (the paper's 0.5 mm rule); then the
    tangents n_y (``polyline.gradients``), the offset directions n_x = sigma_i (n_y x n_z) and the
    first guesses p' = p + d_w n_x (III-C-2).  Returns (sources (S, 3), normals n_z (S, 3), n_y
    (S, 3), n_x (S, 3), first guesses (S, 3), source lengths (n,))."""
    n = len(starts) - 1
    m = max(1, np.int64(np.ceil(ext_m / step)))
    cap = starts[n] + 2 * m * n
    S, Nz = np.empty((cap, 3)), np.empty((cap, 3))
    lens = np.zeros(n, np.int64)
    E, EN = np.empty((m, 3)), np.empty((m, 3))
    a = 0
    for i in range(n):
        P, Np = P_all[starts[i]:starts[i + 1]], N_all[starts[i]:starts[i + 1]]
        k = P.shape[0]
        mm = m
        t = np.empty((2, 3))
        for side in range(2):                           # head tangent P[0] - P[1], tail P[-1] - P[-2]
            e, o = (0, min(1, k - 1)) if side == 0 else (k - 1, k - 2)
            for c in range(3):
                t[side, c] = P[e, c] - P[o, c]
        span = np.sqrt(np.sum((P[k - 1] - P[0]) ** 2))
        l0, l1 = np.sqrt(np.sum(t[0] ** 2)), np.sqrt(np.sum(t[1] ** 2))
        if k < 2 or span < 1e-9 or l0 < 1e-9 or l1 < 1e-9:
            mm = 0
        b = a
        for side in range(2):
            if mm == 0:
                break
            ln = l0 if side == 0 else l1
            e = 0 if side == 0 else k - 1
            n_keep = 0                                  # from the pass outwards, until one is off
            for j in range(1, mm + 1):
                r = step * np.float64(j)
                x = P[e, 0] + r * (t[side, 0] / ln)
                y = P[e, 1] + r * (t[side, 1] / ln)
                z = P[e, 2] + r * (t[side, 2] / ln)
                qx, qy, qz, nx, ny, nz, f, d, out = project_one(M, x, y, z, -1, outside_ratio, outside_min_m, off_m, 0.0)
                if out or d > off_m:
                    break
                E[n_keep, 0], E[n_keep, 1], E[n_keep, 2] = qx, qy, qz
                EN[n_keep, 0], EN[n_keep, 1], EN[n_keep, 2] = nx, ny, nz
                n_keep += 1
            if side == 0:                               # far to near
                for j in range(n_keep):
                    S[b] = E[n_keep - 1 - j]
                    Nz[b] = EN[n_keep - 1 - j]
                    b += 1
                S[b:b + k] = P
                Nz[b:b + k] = Np
                b += k
            else:
                S[b:b + n_keep] = E[:n_keep]
                Nz[b:b + n_keep] = EN[:n_keep]
                b += n_keep
        if mm == 0:
            S[b:b + k] = P
            Nz[b:b + k] = Np
            b += k
        lens[i] = b - a
        a = b
    S, Nz = S[:a], Nz[:a]
    Ny, Nx, X0 = np.empty((a, 3)), np.empty((a, 3)), np.empty((a, 3))
    a = 0
    for i in range(n):
        k = lens[i]
        for j in range(a, a + k):
            if k == 1:
                Ny[j] = 0.0
            elif j == a:
                Ny[j] = S[j + 1] - S[j]
            elif j == a + k - 1:
                Ny[j] = S[j] - S[j - 1]
            else:
                Ny[j] = 0.5 * (S[j + 1] - S[j - 1])
            ln = max(np.sqrt(Ny[j, 0] * Ny[j, 0] + Ny[j, 1] * Ny[j, 1] + Ny[j, 2] * Ny[j, 2]), 1e-15)
            Ny[j] /= ln
            Nx[j, 0] = sigma[i] * (Ny[j, 1] * Nz[j, 2] - Ny[j, 2] * Nz[j, 1])
            Nx[j, 1] = sigma[i] * (Ny[j, 2] * Nz[j, 0] - Ny[j, 0] * Nz[j, 2])
            Nx[j, 2] = sigma[i] * (Ny[j, 0] * Nz[j, 1] - Ny[j, 1] * Nz[j, 0])
            ln = max(np.sqrt(Nx[j, 0] * Nx[j, 0] + Nx[j, 1] * Nx[j, 1] + Nx[j, 2] * Nx[j, 2]), 1e-15)
            Nx[j] /= ln
            for c in range(3):
                X0[j, c] = S[j, c] + d_w * Nx[j, c]
        a += k
    return S, Nz, Ny, Nx, X0, lens


@njit
def select_runs(X, valid, Ny, clear, starts, region, side, half, xc, yc, rim, src_point, step, lim):
    """The runs of the offset candidates X (N, 3) of an offset round (``bspline._offset_round``),
    pass by pass (candidates starts[j]:starts[j + 1] offset from source j, of region region[j]
    with the shard side side[j] and E2 half half[j]): a candidate is kept where ``valid``, where
    it advances along the source's tangent Ny (the order test against error points), where it is
    ``clear`` of the older passes and not within lim of a candidate kept from an earlier source of
    the same region in this round (overlapping offsets of two pieces); the kept candidates form
    runs closed at the region boundary and at the rim (``clip_runs``, rim points ``rim``,
    min length ``step``).  src_point (N,): the index (into the sources' points, -1: none) of the
    foot of each candidate; a source's neighbouring pass is the source most of its kept
    candidates have their foot on.  Returns (run points (R, 3), run lengths, source of each run,
    neighbouring source of each run)."""
    n = len(starts) - 1
    N = X.shape[0]
    ok = valid.copy()
    g = np.empty(N)
    kept = np.zeros(N, np.bool_)                       # kept inside the region: what later sources avoid
    P_out = np.empty((3 * N, 3))                        # (a run adds at most its two end points)
    lens, owner, near = np.empty(N, np.int64), np.empty(N, np.int64), np.empty(N, np.int64)
    n_runs = 0
    total = 0
    lim2 = lim * lim
    for j in range(n):
        a, b = starts[j], starts[j + 1]
        for i in range(a, b):
            if i > a:
                adv = ((X[i, 0] - X[i - 1, 0]) * Ny[i - 1, 0] + (X[i, 1] - X[i - 1, 1]) * Ny[i - 1, 1]
                       + (X[i, 2] - X[i - 1, 2]) * Ny[i - 1, 2])
                if not adv > 0:
                    ok[i] = False
            if not clear[i]:
                ok[i] = False
            gi = side[j] * (X[i, 0] - xc) + 1e-9
            if half[j] != 0:
                gi = min(gi, half[j] * (X[i, 1] - yc))
            g[i] = gi
        for jj in range(j):                              # earlier sources of the same region
            if region[jj] != region[j]:
                continue
            lo, hi = np.full(3, np.inf), np.full(3, -np.inf)     # the box of its kept candidates
            for e in range(starts[jj], starts[jj + 1]):
                if kept[e]:
                    for k in range(3):
                        lo[k], hi[k] = min(lo[k], X[e, k]), max(hi[k], X[e, k])
            for i in range(a, b):
                if not ok[i] or _gap(X[i, 0], lo[0], hi[0] - lo[0]) + _gap(X[i, 1], lo[1], hi[1] - lo[1]) \
                        + _gap(X[i, 2], lo[2], hi[2] - lo[2]) > lim2:
                    continue
                for e in range(starts[jj], starts[jj + 1]):
                    if kept[e]:
                        dx, dy, dz = X[i, 0] - X[e, 0], X[i, 1] - X[e, 1], X[i, 2] - X[e, 2]
                        if dx * dx + dy * dy + dz * dz <= lim2:
                            ok[i] = False
                            break
        cnt = np.zeros(n, np.int64)
        any_ok = False
        for i in range(a, b):
            if ok[i]:
                any_ok = True
                if g[i] >= 0:
                    kept[i] = True
                if src_point[i] >= 0:
                    cnt[np.searchsorted(starts, src_point[i], side="right") - 1] += 1
        nb = j
        if any_ok:
            nb = np.argmax(cnt)
        R, L = clip_runs(X[a:b], ok[a:b], g[a:b], rim[a:b], True, step, True)
        for r in range(len(L)):
            lens[n_runs], owner[n_runs], near[n_runs] = L[r], j, nb
            n_runs += 1
        P_out[total:total + R.shape[0]] = R
        total += R.shape[0]
    return P_out[:total], lens[:n_runs], owner[:n_runs], near[:n_runs]


@njit
def _project_points(M, X, outside_ratio, outside_min_m):
    """``MeshQuery.project`` of X (N, 3) (exact searches, no hint): (points (N, 3), normals (N, 3))."""
    N = X.shape[0]
    P, Nn = np.empty((N, 3)), np.empty((N, 3))
    for i in range(N):
        P[i, 0], P[i, 1], P[i, 2], Nn[i, 0], Nn[i, 1], Nn[i, 2], _, _, _ = project_one(
            M, X[i, 0], X[i, 1], X[i, 2], -1, outside_ratio, outside_min_m, np.inf, 0.0)
    return P, Nn


@njit
def _chord(P, j):
    dx, dy, dz = P[j + 1, 0] - P[j, 0], P[j + 1, 1] - P[j, 1], P[j + 1, 2] - P[j, 2]
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@njit
def _finalize_once(M, G, D_all, starts, cgroup, step, tol, d_w, has_ref, outside_ratio, outside_min_m):
    """``passes.finalize_many``'s one pass over the dense curves D_all[starts[i]:starts[i + 1]]:
    contact points at the exact step (``step_many``), then on the mesh at d_w from the polylines
    G (one Newton step, group cgroup[i] for curve i) or, without ``has_ref``, projected; a point
    within 0.1 um of the one before it is dropped.  Returns lists of (K_i, 3) points and normals."""
    X, counts = step_many(D_all, starts, step, tol, 2)
    if has_ref:
        g = np.empty(X.shape[0], np.int64)
        a = 0
        for i in range(len(counts)):
            g[a:a + counts[i]] = cgroup[i]
            a += counts[i]
        P, N = newton_step(M, G, X, g, d_w, outside_ratio, outside_min_m)
    else:
        P, N = _project_points(M, X, outside_ratio, outside_min_m)
    Ps, Ns = [], []
    a = 0
    for i in range(len(counts)):
        keep = np.ones(counts[i], np.bool_)
        for j in range(1, counts[i]):
            keep[j] = _chord(P, a + j - 1) > 1e-7
        Ps.append(P[a:a + counts[i]][keep])
        Ns.append(N[a:a + counts[i]][keep])
        a += counts[i]
    return Ps, Ns


@njit
def finalize_many(M, G, Gp, p_seg, p_first, p_last, D_all, starts, cgroup, pgroup, step, tol, d_w, has_ref,
                  redo_tol, end_tol, outside_ratio, outside_min_m):
    """``passes.finalize_many`` in one call: contact points of the dense curves D_all[starts[i]:
    starts[i + 1]] (``_finalize_once``), the uneven passes resampled again on their own contact
    points (twice at most), then (``has_ref``) the end points off the line width trimmed (up to
    six times, measured against the polylines Gp without extensions: ``PolylineSet`` segment
    starts p_seg, first / last flags p_first, p_last, group pgroup[i]), then uneven end chords
    trimmed.  Returns (points (R, 3), normals (R, 3), K_i (n,))."""
    Ps, Ns = _finalize_once(M, G, D_all, starts, cgroup, step, tol, d_w, has_ref, outside_ratio, outside_min_m)
    n = len(Ps)
    for _ in range(2):                                  # uneven chords: resample on the contacts
        redo = []
        for i in range(n):
            k = Ps[i].shape[0]
            if k < 3:
                continue
            c = np.empty(k - 1)
            tot = 0.0
            for j in range(k - 1):
                c[j] = _chord(Ps[i], j)
                tot += c[j]
            mean = tot / (k - 1)
            dev = 0.0
            for j in range(k - 1):
                dev = max(dev, abs(c[j] - mean))
            if dev > redo_tol:
                redo.append(i)
        if len(redo) == 0:
            break
        m = 0
        for i in redo:
            m += Ps[i].shape[0]
        D2 = np.empty((m, 3))
        st2 = np.zeros(len(redo) + 1, np.int64)
        g2 = np.empty(len(redo), np.int64)
        for r in range(len(redo)):
            i = redo[r]
            st2[r + 1] = st2[r] + Ps[i].shape[0]
            D2[st2[r]:st2[r + 1]] = Ps[i]
            g2[r] = cgroup[i]
        A, B = _finalize_once(M, G, D2, st2, g2, step, tol, d_w, has_ref, outside_ratio, outside_min_m)
        for r in range(len(redo)):
            Ps[redo[r]], Ns[redo[r]] = A[r], B[r]
    if has_ref:
        # points near an end off the line width (an end clamped onto an oblique rim by the
        # projection, or the end of a piece next to a gap): trim that end, again while the new
        # end is off too (a piece offset from the extension of a short neighbour)
        n_pts = len(p_first)
        for i in range(n):
            for _ in range(6):
                P = Ps[i]
                k = P.shape[0]
                if k == 0:
                    break
                a0, b0, hit = 0, k, False
                for side in range(2):
                    for jj in range(min(3, k)):
                        j = jj if side == 0 else max(k - 3, 0) + jj
                        d, it, t, _ = _nearest(_SEG, Gp, P[j, 0], P[j, 1], P[j, 2], pgroup[i], np.inf, False)
                        if it < 0 or n_pts == 0:
                            continue                    # no polyline: at an end
                        sg = p_seg[it]
                        if (t <= 1e-9 and p_first[sg]) or (t >= 1 - 1e-9 and p_last[min(sg + 1, n_pts - 1)]):
                            continue                    # the foot is a polyline end
                        if abs(d - d_w) > end_tol:
                            if j < 3:
                                a0 = max(a0, j + 1)
                                hit = True
                            if j >= k - 3:
                                b0 = min(b0, j)
                                hit = True
                if not hit:
                    break
                if b0 - a0 >= 2:
                    Ps[i], Ns[i] = P[a0:b0], Ns[i][a0:b0]
                else:
                    Ps[i], Ns[i] = P[:0], Ns[i][:0]
    # a chord within 3 of an end uneven (against the median; a pass of under 6 points, against the
    # step and its tolerance): trim that end (a pass left with under 2 points is dropped)
    for i in range(n):
        k = Ps[i].shape[0]
        nc = k - 1
        if nc < 1:
            continue
        c = np.empty(nc)
        for j in range(nc):
            c[j] = _chord(Ps[i], j)
        med = 0.0
        if nc >= 5:
            cs = np.sort(c)
            h = nc // 2
            med = cs[h] if nc % 2 else 0.5 * (cs[h - 1] + cs[h])
        a0, b0 = 0, nc + 1
        for j in range(nc):
            off = abs(c[j] - med) > redo_tol if nc >= 5 else abs(c[j] - step) > tol
            if off and j < 3:
                a0 = max(a0, j + 1)
            if off and j >= nc - 3:
                b0 = min(b0, j + 1)
        if a0 > 0 or b0 <= nc:
            if b0 - a0 >= 2:
                Ps[i], Ns[i] = Ps[i][a0:b0], Ns[i][a0:b0]
            else:
                Ps[i], Ns[i] = Ps[i][:0], Ns[i][:0]
    lens = np.empty(n, np.int64)
    total = 0
    for i in range(n):
        lens[i] = Ps[i].shape[0]
        total += lens[i]
    P_out, N_out = np.empty((total, 3)), np.empty((total, 3))
    a = 0
    for i in range(n):
        P_out[a:a + lens[i]] = Ps[i]
        N_out[a:a + lens[i]] = Ns[i]
        a += lens[i]
    return P_out, N_out, lens


def warm(mq) -> None:
    """Compile (or load from the disk cache) the kernels of a planner round, on a few points of
    the mesh ``mq`` (a ``MeshQuery``): done before ``forkjoin`` forks, so that the child does not
    compile them a second time.  Cheap once loaded (a few microseconds a kernel)."""
    from .cellgrid import PointGrid, SegmentGrid
    P = np.ascontiguousarray(mq.vertices[mq.faces[:3, 0]], np.float64)
    g = np.zeros(len(P), np.int64)
    grid = SegmentGrid(P[:-1], P[1:], g[:-1], 1e-3)
    grid.query(P, g, np.inf, False)
    PointGrid(P, 1e-3).near([P], 1e-3)
    mq.project(P)
    offset_correct(mq.kernel_data, grid.kernel_data, P, g, 1e-3, 1e-6, 1, OUTSIDE_RATIO, OUTSIDE_MIN_M, 0.0)
    from .passes import finalize_many as finalize
    from .polyline import PolylineSet
    ref = PolylineSet([P], groups=[0], cell_m=1e-3)
    finalize([P], 1e-3, 1e-5, mq, ref, 1e-3, [0], ref_plain=ref)
    finalize([P], 1e-3, 1e-5, mq)
    offset_sources(mq.kernel_data, P, P, np.array([0, len(P)], np.int64), np.ones(1), 2e-3, 1e-3, 1e-3, 5e-4,
                   OUTSIDE_RATIO, OUTSIDE_MIN_M)
    from .growing import GrowingIndex
    from .passes import Pass
    GrowingIndex(1e-3).update([Pass(P, P)], [0]).near(P, 0, 1e-3)
    one = np.ones(len(P), np.bool_)
    select_runs(P, one, P, one, np.array([0, len(P)], np.int64), np.zeros(1, np.int64), np.ones(1), np.ones(1), 0.0,
                0.0, P, np.zeros(len(P), np.int64), 1e-3, 1e-3)
    clip_runs(P, np.ones(len(P), np.bool_), np.ones(len(P)), P, True, 0.0, True)
