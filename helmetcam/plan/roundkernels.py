"""The steps of one offset round of the planner (``bspline._offset_round``, paper III-C-2/3),
each one compiled call (numba) for all the passes of the round:

* ``offset_sources``: each pass with its tangent extensions on the mesh, its tangents n_y, offset
  directions n_x = n_y x n_z and first guesses p' = p + d_w n_x (``own_points``: which of its
  rows are the pass's own points, not its extensions);
* ``offset_candidates``: the guesses on the mesh at d_w from the neighbouring passes
  (``kernels.offset_correct``), and which of them are valid;
* ``select_runs``: the candidates that survive the error-point tests, as runs per source, and
  the neighbouring pass of each;
* ``finalize_many``: the contact points of the runs at the exact step and at d_w from the
  neighbouring pass, uneven passes resampled, ends off the line width and uneven end chords
  trimmed (``passes.finalize_flat`` is its Python face; ``own_segments``: the segments and run
  ends of the neighbours' own points that the end trims measure to).

Lengths in metres.
"""

from __future__ import annotations

import numpy as np

from collections import namedtuple

from .cellgrid import SEGMENT, cell_gap, nearest_item
from .jit import njit
from .kernels import clip_runs, foot_at_end, newton_move, newton_step, offset_correct, step_many
from .meshquery import project_all, project_one
from .polyline import tangents

OffsetSources = namedtuple("OffsetSources", "points normals tangents directions guesses lens heads")
OffsetSources.__doc__ = """``offset_sources``'s answer: the sources (S, 3) (each pass with its
extensions), their normals n_z, tangents n_y, offset directions n_x and first guesses (S, 3 each),
the source lengths (n,) and head extension lengths (n,) (the pass's own points are
points[a_i + heads[i]:][:K_i])."""
OffsetCandidates = namedtuple("OffsetCandidates", "points valid rim source_point")
OffsetCandidates.__doc__ = """``offset_candidates``'s answer: points (N, 3), valid (N,) bool, rim (N, 3) (the first
projection of a guess off the mesh, NaN elsewhere) and source_point (N,) (the first point of the
segment of the foot, -1 at an end or where not computed)."""
FinalizeJob = namedtuple("FinalizeJob", "curves starts groups has_ref ref accept step_m tol_m d_w redo_tol_m end_tol_m "
                                        "outside_ratio outside_min_m")
FinalizeJob.__doc__ = """``finalize_many``'s input: the dense curves (curves[starts[i]:starts[i + 1]], (M_i, 3) m on
the mesh) and the group of each (groups (n,) int64) in the neighbouring passes ``ref`` (used with
``has_ref``): a ``polyline.PolylineData`` whose first / last flags mark the ends of the runs of the
neighbours' own points (``own_segments``), accept (S,) bool its segments between own points; the
step, its tolerance and the line width d_w (m); redo_tol_m, the chord deviation that has a pass
resampled, end_tol_m, the distance off d_w that has an end trimmed (m); the projections' outside
test (``meshquery.project_one``: outside_ratio, outside_min_m m)."""


@njit
def _extension(M, P, Np, e, o, m, step, off_m, outside_ratio, outside_min_m, S, Nz, b, reverse):
    """The straight extension of the pass P beyond its end point P[e], along P[e] - P[o], at
    every ``step`` up to m points, each projected onto the mesh and kept up to the first that is
    off the mesh or farther than off_m from it (the paper's 0.5 mm rule); written to S, Nz from
    row b on (``reverse``: the far point first).  Each projection after the first walks from the
    face of the one before and takes its answer within off_m (``meshquery.project_one``: a point
    off the line's own side of a shell has no closer face elsewhere).  Returns the number
    written."""
    tx, ty, tz = P[e, 0] - P[o, 0], P[e, 1] - P[o, 1], P[e, 2] - P[o, 2]
    ln = np.sqrt(tx * tx + ty * ty + tz * tz)
    n = 0
    f = -1
    for j in range(1, m + 1):
        r = step * np.float64(j)
        p = project_one(M, P[e, 0] + r * (tx / ln), P[e, 1] + r * (ty / ln), P[e, 2] + r * (tz / ln), f,
                        outside_ratio, outside_min_m, off_m, off_m, False)
        f = p.face
        if p.outside or p.distance > off_m:
            break
        S[b + n, 0], S[b + n, 1], S[b + n, 2] = p.x, p.y, p.z
        Nz[b + n, 0], Nz[b + n, 1], Nz[b + n, 2] = p.nx, p.ny, p.nz
        n += 1
    if reverse:
        S[b:b + n] = S[b:b + n][::-1].copy()
        Nz[b:b + n] = Nz[b:b + n][::-1].copy()
    return n


@njit
def offset_sources(M, P_all, N_all, starts, sigma, ext_m, step, d_w, off_m, outside_ratio, outside_min_m):
    """The source curves of an offset round (``bspline._offset_round``) for the passes
    P_all[starts[i]:starts[i + 1]] (K_i >= 2 points, normals N_all): each pass with straight
    tangent extensions at both ends (``_extension``: every ``step`` over ``ext_m``, on the mesh);
    then the tangents n_y (as ``polyline.gradients``), the offset directions n_x = sigma_i
    (n_y x n_z) and the first guesses p' = p + d_w n_x (III-C-2).  Returns ``OffsetSources``."""
    n = len(starts) - 1
    m = max(1, np.int64(np.ceil(ext_m / step)))
    S, Nz = np.empty((starts[n] + 2 * m * n, 3)), np.empty((starts[n] + 2 * m * n, 3))
    lens = np.zeros(n, np.int64)
    heads = np.zeros(n, np.int64)
    a = 0
    for i in range(n):
        P, Np = P_all[starts[i]:starts[i + 1]], N_all[starts[i]:starts[i + 1]]
        k = P.shape[0]
        if k < 2:
            raise ValueError("offset_sources: every pass needs at least 2 points")
        d0 = P[0] - P[1]
        d1 = P[k - 1] - P[k - 2]
        dk = P[k - 1] - P[0]
        extend = min(np.sum(d0 * d0), np.sum(d1 * d1), np.sum(dk * dk)) >= 1e-18     # no zero-length tangent
        b = a
        if extend:                                      # the head, far to near
            b += _extension(M, P, Np, 0, 1, m, step, off_m, outside_ratio, outside_min_m, S, Nz, b, True)
        heads[i] = b - a
        S[b:b + k] = P
        Nz[b:b + k] = Np
        b += k
        if extend:
            b += _extension(M, P, Np, k - 1, k - 2, m, step, off_m, outside_ratio, outside_min_m, S, Nz, b, False)
        lens[i] = b - a
        a = b
    S, Nz = S[:a], Nz[:a]
    Ny, Nx, X0 = offset_directions(S, Nz, np.concatenate((np.zeros(1, np.int64), np.cumsum(lens))), sigma, d_w)
    return OffsetSources(S, Nz, Ny, Nx, X0, lens, heads)


@njit
def offset_directions(S, Nz, starts, sigma, d_w):
    """For the polylines stacked in S (sum K_i, 3) with normals n_z Nz, polyline i rows
    starts[i]:starts[i + 1]: the unit tangents n_y (``polyline.tangents``, zero for a one-point
    polyline), the unit offset directions n_x = sigma[i] (n_y x n_z) and the first guesses
    S + d_w n_x (III-C-2).  Returns (n_y, n_x, guesses), each (sum K_i, 3)."""
    Ny = tangents(S, starts)
    Nx, X0 = np.empty_like(S), np.empty_like(S)
    for i in range(starts.shape[0] - 1):
        for j in range(starts[i], starts[i + 1]):
            ln = max(np.sqrt(Ny[j, 0] * Ny[j, 0] + Ny[j, 1] * Ny[j, 1] + Ny[j, 2] * Ny[j, 2]), 1e-15)
            Ny[j] /= ln
            Nx[j, 0] = sigma[i] * (Ny[j, 1] * Nz[j, 2] - Ny[j, 2] * Nz[j, 1])
            Nx[j, 1] = sigma[i] * (Ny[j, 2] * Nz[j, 0] - Ny[j, 0] * Nz[j, 2])
            Nx[j, 2] = sigma[i] * (Ny[j, 0] * Nz[j, 1] - Ny[j, 1] * Nz[j, 0])
            ln = max(np.sqrt(Nx[j, 0] * Nx[j, 0] + Nx[j, 1] * Nx[j, 1] + Nx[j, 2] * Nx[j, 2]), 1e-15)
            Nx[j] /= ln
            for c in range(3):
                X0[j, c] = S[j, c] + d_w * Nx[j, c]
    return Ny, Nx, X0


@njit
def offset_candidates(M, ref, X0, groups, Nx, newton, compute):
    """The offset candidates of a round from their first guesses X0 (N, 3): ``kernels.offset_correct``
    (settings ``newton``, a ``kernels.NewtonSettings``) against the neighbouring passes (``ref``, a
    ``polyline.PolylineData``; groups (N,)), then which of them are valid: on the mesh, at d_w within 1 % (and
    10 um), on the side of the offset direction Nx (N, 3) (more than d_w / 2 along it from the
    foot) and with a foot inside its polyline (not at an end).  compute (N,) bool: the rows to
    work out; the others keep their guess and are not valid.  Returns ``OffsetCandidates``."""
    seg_start, first, last, d_w = ref.segment_start, ref.first, ref.last, newton.d_w
    N = X0.shape[0]
    rows = np.flatnonzero(compute)
    n = rows.shape[0]
    # the candidates come from the points of the polylines of G (row i from point i): the two
    # segments at point i bound each one's nearest-segment search
    seg_at = np.full(N, -1, np.int64)
    for s in range(seg_start.shape[0]):
        seg_at[seg_start[s]] = s
    seeds = np.full((n, 2), -1, np.int64)
    for k in range(n):
        i = rows[k]
        seeds[k, 0] = seg_at[i]
        if i > 0 and not first[i]:
            seeds[k, 1] = seg_at[i - 1]
    c = offset_correct(M, ref.grid, X0[rows], groups[rows], newton, seeds)
    Xc, outside, dist, foot, item, t, firstp = c.points, c.outside, c.distance, c.foot, c.item, c.t, c.first
    X = X0.copy()
    valid = np.zeros(N, np.bool_)
    rim = np.full((N, 3), np.nan)
    src = np.full(N, -1, np.int64)
    band = 0.01 * d_w + 1e-5
    for k in range(n):
        i = rows[k]
        X[i] = Xc[k]
        at_end = foot_at_end(seg_start, first, last, item[k], t[k])
        src[i] = -1 if at_end else seg_start[item[k]]
        side = ((Xc[k, 0] - foot[k, 0]) * Nx[i, 0] + (Xc[k, 1] - foot[k, 1]) * Nx[i, 1]
                + (Xc[k, 2] - foot[k, 2]) * Nx[i, 2])
        valid[i] = (not outside[k]) and abs(dist[k] - d_w) < band and side > 0.5 * d_w and not at_end
        if outside[k]:
            rim[i, 0], rim[i, 1], rim[i, 2] = firstp[k, 0], firstp[k, 1], firstp[k, 2]
    return OffsetCandidates(X, valid, rim, src)


@njit
def near_rows(mask, starts, margin):
    """(N,) bool: the rows within ``margin`` rows of a True in mask (N,) bool, counted inside
    each block starts[j]:starts[j + 1] only."""
    out = np.zeros(mask.shape[0], np.bool_)
    for j in range(starts.shape[0] - 1):
        a, b = starts[j], starts[j + 1]
        for i in range(a, b):
            if mask[i]:
                for k in range(max(a, i - margin), min(b, i + margin + 1)):
                    out[k] = True
    return out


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
                if not ok[i] or cell_gap(X[i, 0], lo[0], hi[0] - lo[0]) + cell_gap(X[i, 1], lo[1], hi[1] - lo[1]) \
                        + cell_gap(X[i, 2], lo[2], hi[2] - lo[2]) > lim2:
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
def own_segments(plain, first, last, seg_start):
    """For the points of a ``PolylineSet`` (first / last (n,) polyline end flags, segment s from
    point seg_start[s]) of which ``plain`` (n,) are a pass's own (not its extensions): (accept
    (S,), the segment joins two own points (a one-point polyline: its point is own); run_first,
    run_last (n,): the own point starts / ends a run of own points of its polyline)."""
    n = plain.shape[0]
    S = seg_start.shape[0]
    accept = np.empty(S, np.bool_)
    for s in range(S):
        a = seg_start[s]
        b = a if last[a] else a + 1                     # a segment's far end (itself: one point)
        accept[s] = plain[a] and plain[b]
    run_first = np.empty(n, np.bool_)
    run_last = np.empty(n, np.bool_)
    for i in range(n):
        before = i > 0 and plain[i - 1] and not first[i]        # the point before is own, same polyline
        after = i < n - 1 and plain[i + 1] and not last[i]      # the point after is own, same polyline
        run_first[i] = plain[i] and not before
        run_last[i] = plain[i] and not after
    return accept, run_first, run_last


@njit
def own_points(starts, heads, p_starts):
    """Which of the source points (``offset_sources``: source i is rows starts[i]:starts[i + 1],
    heads[i] of them its head extension) are the pass's own points (pass i: rows
    p_starts[i]:p_starts[i + 1] of the stacked passes): (starts[-1],) bool."""
    plain = np.zeros(starts[-1], np.bool_)
    for i in range(starts.shape[0] - 1):
        a = starts[i] + heads[i]
        for j in range(p_starts[i + 1] - p_starts[i]):
            plain[a + j] = True
    return plain


@njit(leaf=True)
def _chord(P, j):
    dx, dy, dz = P[j + 1, 0] - P[j, 0], P[j + 1, 1] - P[j, 1], P[j + 1, 2] - P[j, 2]
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@njit
def _finalize_once(M, job, D_all, starts, cgroup):
    """``passes.finalize_many``'s one pass over the dense curves D_all[starts[i]:starts[i + 1]]
    (``job``: the ``FinalizeJob``, for its neighbours and settings): contact points at the exact
    step (``step_many``), then on the mesh at d_w from the neighbours (one Newton step, group
    cgroup[i] for curve i) or, without ``has_ref``, projected; a point within 0.1 um of the one
    before it is dropped.  Returns lists of (K_i, 3) points and normals."""
    X, counts = step_many(D_all, starts, job.step_m, job.tol_m, 2)
    if job.has_ref:
        g = np.empty(X.shape[0], np.int64)
        a = 0
        for i in range(len(counts)):
            g[a:a + counts[i]] = cgroup[i]
            a += counts[i]
        P, N = newton_step(M, job.ref.grid, X, g, job.d_w, job.outside_ratio, job.outside_min_m)
    else:
        pr = project_all(M, X, np.full(X.shape[0], -1, np.int64), job.outside_ratio, job.outside_min_m, np.inf, 0.0)
        P, N = pr.points, pr.normals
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
def _ends_at_line_width(M, job):
    """A copy of the dense curves of ``job`` (a ``FinalizeJob``) with the two end points of each
    moved to d_w from its neighbours (two Newton steps as in ``kernels.newton_step``, each
    projected by the exact search: the ends of a curve lie far apart, no face of one is a start for
    the other).  A run ends at a region crossing or a rim point, which is not on the mesh at d_w;
    its Newton step would move the end after the equal-chord sampling and leave the end chord
    uneven (then the whole pass is resampled)."""
    D, starts, G = job.curves.copy(), job.starts, job.ref.grid
    for i in range(len(starts) - 1):
        if starts[i + 1] - starts[i] < 2:
            continue
        for j in (starts[i], starts[i + 1] - 1):
            x0, x1, x2 = D[j, 0], D[j, 1], D[j, 2]
            for _ in range(2):
                x0, x1, x2 = newton_move(G, x0, x1, x2, job.groups[i], job.d_w)
                p = project_one(M, x0, x1, x2, -1, job.outside_ratio, job.outside_min_m, np.inf, 0.0, True)
                x0, x1, x2 = p.x, p.y, p.z
            D[j, 0], D[j, 1], D[j, 2] = x0, x1, x2
    return D


@njit
def finalize_many(M, job):
    """``passes.finalize_many`` in one call, on the mesh M (``meshquery.MeshData``) for ``job`` (a
    ``FinalizeJob``): the end points of the dense curves brought to d_w (``has_ref``), their
    contact points (``_finalize_once``), the uneven passes resampled again on their own contact
    points (twice at most), then (``has_ref``) the end points off the line width trimmed (up to
    six times, measured against the neighbours' segments that ``accept`` (without their
    extensions), whose ends are the points flagged first / last in ``job.ref``), then uneven end
    chords trimmed.  Returns (points (R, 3), normals (R, 3), K_i (n,))."""
    has_ref, cgroup, d_w, step, tol = job.has_ref, job.groups, job.d_w, job.step_m, job.tol_m
    redo_tol, end_tol = job.redo_tol_m, job.end_tol_m
    G, p_seg, p_first, p_last, accept = job.ref.grid, job.ref.segment_start, job.ref.first, job.ref.last, job.accept
    D_all = _ends_at_line_width(M, job) if has_ref else job.curves
    Ps, Ns = _finalize_once(M, job, D_all, job.starts, cgroup)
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
        A, B = _finalize_once(M, job, D2, st2, g2)
        for r in range(len(redo)):
            Ps[redo[r]], Ns[redo[r]] = A[r], B[r]
    if has_ref:
        # points near an end off the line width (an end clamped onto an oblique rim by the
        # projection, or the end of a piece next to a gap): trim that end, again while the new
        # end is off too (a piece offset from the extension of a short neighbour)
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
                        near = nearest_item(SEGMENT, G, P[j, 0], P[j, 1], P[j, 2], cgroup[i], np.inf, False, accept)
                        d, it, t = near.distance, near.item, near.p1
                        if foot_at_end(p_seg, p_first, p_last, it, t):
                            continue                    # the foot is a polyline end (or none)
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
