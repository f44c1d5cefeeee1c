"""Pass geometry shared by the planners: contact points on the mesh at an exact step (paper
III-C-1, eq. 14-18) and, for offset passes, at an exact distance d_w from the neighbouring pass
(III-C-2, corrected by Newton steps on the exact distance instead of the tangent approximation).

All arrays in metres, work frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .meshquery import OUTSIDE_MIN_M, OUTSIDE_RATIO, MeshQuery
from .polyline import PolylineSet, resample_fixed


@dataclass
class Pass:
    """One grinding pass: contact points (K, 3) and outward normals (K, 3), work frame.

    region: index of the shard/side region; k: offset count from the seed in that region;
    ref: index of the pass it was offset from (-1 for a seed); neighbours: the passes of the
    front it was offset from (its neighbouring pass when that one is split by a gap)."""

    points: np.ndarray
    normals: np.ndarray
    region: int = 0
    k: int = 0
    ref: int = -1
    neighbours: tuple = ()      # all passes of the front it was offset from (split passes)


def offset_correct(X: np.ndarray, ref: PolylineSet, d_w: float, mq: MeshQuery, groups=None,
                   max_iterations: int = 3, tol_m: float = 1e-6):
    """Move points X (N, 3) over the mesh until their distance to ``ref`` is within ``tol_m`` of
    d_w: Newton steps on the exact Euclidean distance along its surface gradient, each projected
    back onto the mesh.  Only the points still off by more than ``tol_m`` take a step (a good
    first guess takes none), at most ``max_iterations``.

    Returns (points (N, 3) on the mesh, normals (N, 3), outside (N,) bool, distance (N,) m,
    feet (``polyline.Feet``), first projection (N, 3)).  Each point's steps run in one compiled
    loop (``kernels.offset_correct``).
    """
    from . import kernels
    from .polyline import Feet
    X0 = np.ascontiguousarray(X, np.float64)
    g = ref.group_index(len(X0), groups)
    X, n, outside, dist, foot, item, t, first = kernels.offset_correct(
        mq.kernel_data, ref.grid.kernel_data, X0, g, float(d_w), float(tol_m), int(max_iterations),
        OUTSIDE_RATIO, OUTSIDE_MIN_M)
    seg, at_end = ref.segment_ends(item, t)
    return X, n, outside, dist, Feet(dist, foot, seg, t, at_end), first


def newton_step(X: np.ndarray, ref: PolylineSet, d_w: float, mq: MeshQuery, groups=None):
    """One Newton step on the distance to ``ref`` for points X (N, 3) already near the mesh, then
    one projection.  The step follows the spatial gradient u of the distance (the projection
    removes its normal part: for a neighbour at d_w on a surface of radius R, u.n ~ d_w / 2R, and
    the step's relative error (u.n)^2 is below 1 % for d_w / R < 0.2).  Returns (points, normals)."""
    from . import kernels
    X = np.ascontiguousarray(X, np.float64)
    return kernels.newton_step(mq.kernel_data, ref.grid.kernel_data, X, ref.group_index(len(X), groups),
                               float(d_w), OUTSIDE_RATIO, OUTSIDE_MIN_M)


def step_points(curves: list[np.ndarray], step_m: float, tolerance_m: float, rounds: int = 2):
    """Contact points with equal chords on several dense curves D_i (M_i, 3) of points on the
    mesh, all curves in one call.  Returns (points (sum K_i, 3), K_i (n,)).

    Per curve of arc length L: the corrected step d'_s = L / round(L / d_s) (eq. 14, rounding
    instead of floor: half the error) makes the pass start and end on the curve's ends; when d'_s
    would differ from d_s by more than ``tolerance_m`` (short passes) d_s is kept and the remainder
    split evenly at both ends; a curve shorter than d_s / 2 gets one point in its middle.  The
    carried remainder L_e of eq. (15-18) is implicit in the cumulative arc length.  Then (``rounds``
    times) the arc increments are scaled by step/chord so each chord (not each arc) equals the
    step; when a fitted curve's equal chord would leave the tolerance, the fixed step with end
    margins is used.  The loop over the curves is compiled (``kernels``).
    """
    from .kernels import step_many
    lens = np.array([len(D) for D in curves], np.int64)
    starts = np.concatenate(([0], np.cumsum(lens)))
    return step_many(np.ascontiguousarray(np.concatenate(curves), np.float64), starts, float(step_m),
                     float(tolerance_m), int(rounds))


def finalize_many(curves: list[np.ndarray], step_m: float, tolerance_m: float, mq: MeshQuery,
                  ref: PolylineSet | None = None, d_w: float = 0.0, groups: list[int] | None = None,
                  redo_tol_m: float = 2e-6, end_tol_m: float = 5e-6, ref_plain: PolylineSet | None = None):
    """See ``_finalize_once``; passes whose chords came out uneven (an end point moved onto the
    mesh boundary by the last projection) are resampled once more on their own contact points."""
    out = _finalize_once(curves, step_m, tolerance_m, mq, ref, d_w, groups)
    for _ in range(2):
        c, o, _ = _chords([P for P, _ in out])
        nc = np.bincount(o, minlength=len(out))
        dev = np.zeros(len(out))
        np.maximum.at(dev, o, np.abs(c - (np.bincount(o, c, minlength=len(out)) / np.maximum(nc, 1))[o]))
        redo = list(np.flatnonzero((nc >= 2) & (dev > redo_tol_m)))
        if not redo:
            break
        again = _finalize_once([out[i][0] for i in redo], step_m, tolerance_m, mq, ref, d_w,
                               None if groups is None else [groups[i] for i in redo])
        for i, r in zip(redo, again):
            out[i] = r
    if ref is not None and out:
        # points near an end off the line width (an end clamped onto an oblique rim by the
        # projection, or the end of a piece next to a gap): trim that end, again while the new
        # end is off too (a piece offset from the extension of a short neighbour)
        todo = list(range(len(out)))
        for _ in range(6):
            todo = [i for i in todo if len(out[i][0])]
            if not todo:
                break
            sel = [np.concatenate((np.arange(min(3, n)), np.arange(max(n - 3, 0), n)))
                   for n in (len(out[i][0]) for i in todo)]
            pts = np.concatenate([out[i][0][ix] for i, ix in zip(todo, sel)])
            gr = None if groups is None else np.concatenate([np.full(len(ix), groups[i]) for i, ix in zip(todo, sel)])
            f = (ref_plain or ref).query(pts, groups=gr)            # the neighbours without extensions
            bad = (np.abs(f.distance - d_w) > end_tol_m) & ~f.at_end
            a = 0
            again = []
            for i, ix in zip(todo, sel):
                P, N = out[i]
                bi = ix[bad[a:a + len(ix)]]
                a += len(ix)
                lo = bi[bi < 3]
                hi = bi[bi >= len(P) - 3]
                if not len(lo) and not len(hi):
                    continue
                a0 = int(lo.max()) + 1 if len(lo) else 0
                b0 = int(hi.min()) if len(hi) else len(P)
                out[i] = (P[a0:b0], N[a0:b0]) if b0 - a0 >= 2 else (P[:0], N[:0])
                again.append(i)
            todo = again
    # a chord within 3 of an end uneven (against the median; a pass of under 6 points, against the
    # step and its tolerance): trim that end (a pass left with under 2 points is dropped)
    c, o, j = _chords([P for P, _ in out])
    if len(c):
        nc = np.bincount(o, minlength=len(out))
        cs = c[np.lexsort((c, o))]                               # chords sorted inside each pass
        st = np.cumsum(nc) - nc
        h = nc // 2
        med = np.where(nc % 2, cs[np.minimum(st + h, len(cs) - 1)],
                       0.5 * (cs[np.maximum(st + h - 1, 0)] + cs[np.minimum(st + h, len(cs) - 1)]))
        off = np.where(nc[o] >= 5, np.abs(c - med[o]) > redo_tol_m, np.abs(c - step_m) > tolerance_m)
        a0 = np.zeros(len(out), np.int64)
        b0 = nc + 1                                              # len(P): no trim at the far end
        lo, hi = off & (j < 3), off & (j >= nc[o] - 3)
        np.maximum.at(a0, o[lo], j[lo] + 1)
        np.minimum.at(b0, o[hi], j[hi] + 1)
        for i in np.flatnonzero((a0 > 0) | (b0 <= nc)):
            P, N = out[i]
            out[i] = (P[a0[i]:b0[i]], N[a0[i]:b0[i]]) if b0[i] - a0[i] >= 2 else (P[:0], N[:0])
    return out


def _chords(polylines: list[np.ndarray]):
    """The chords of several polylines (K_i, 3), stacked: (lengths (C,) m, polyline index (C,),
    chord index inside its polyline (C,))."""
    lens = np.array([len(P) for P in polylines], np.int64)
    if not len(lens) or lens.sum() < 2:
        return np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64)
    own = np.repeat(np.arange(len(lens)), lens)
    same = np.flatnonzero(own[1:] == own[:-1])
    X = np.concatenate(polylines)
    c = np.linalg.norm(X[same + 1] - X[same], axis=1)
    o = own[same]
    return c, o, same - (np.cumsum(lens) - lens)[o]


def _finalize_once(curves: list[np.ndarray], step_m: float, tolerance_m: float, mq: MeshQuery,
                   ref: PolylineSet | None = None, d_w: float = 0.0, groups: list[int] | None = None):
    """Contact points of several dense curves at once (one batched projection / Newton step).

    curves: dense (M_i, 3) curves on the mesh.  Returns a list of (points (K_i, 3), normals).
    With ``ref`` the points are also brought to distance d_w from it (one Newton step: the dense
    curve already lies at d_w at its vertices, only the chord sagitta is corrected).
    """
    if not curves:
        return []
    X, sizes = step_points(curves, step_m, tolerance_m)
    if ref is not None:
        X, N = newton_step(X, ref, d_w, mq, None if groups is None else np.repeat(groups, sizes))
    else:
        pr = mq.project(X)
        X, N = pr.points, pr.normals
    out = []
    a = 0
    for n in sizes:
        P, NN = X[a:a + n], N[a:a + n]
        keep = np.concatenate(([True], np.linalg.norm(np.diff(P, axis=0), axis=1) > 1e-7))
        out.append((P[keep], NN[keep]))
        a += n
    return out


def extend_ends(P: np.ndarray, length_m: float, spacing_m: float) -> tuple[np.ndarray, int]:
    """P (K, 3) with straight tangent extensions of ``length_m`` at both ends (points every
    ``spacing_m``).  Returns (extended (K + 2m, 3), m)."""
    m = max(1, int(np.ceil(length_m / spacing_m)))
    if len(P) < 2 or np.linalg.norm(P[-1] - P[0]) < 1e-9:
        return P, 0
    t0 = P[0] - P[min(1, len(P) - 1)]
    t1 = P[-1] - P[-2]
    if np.linalg.norm(t0) < 1e-9 or np.linalg.norm(t1) < 1e-9:
        return P, 0
    t0 /= np.linalg.norm(t0)
    t1 /= np.linalg.norm(t1)
    a = spacing_m * np.arange(m, 0, -1)[:, None]
    b = spacing_m * np.arange(1, m + 1)[:, None]
    return np.concatenate([P[0] + a * t0, P, P[-1] + b * t1]), m


def nearest_pass(passes: list[Pass], ids: list[int], P: np.ndarray) -> int:
    """The pass among ``ids`` whose points are nearest to P's centre (-1 when none)."""
    if not ids:
        return -1
    c = P.mean(axis=0)
    d = [np.min(np.linalg.norm(passes[i].points - c, axis=1)) for i in ids]
    return ids[int(np.argmin(d))]


def passes_from_levels(mq, k_max: int, chains_at, step_m: float) -> list[Pass]:
    """Passes of a level-by-level baseline planner (section, geodesic), in the work frame.

    chains_at(k, side) -> list of (M, 3) polylines of level k on side +1/-1 (level 0 is the seed
    and is asked once, with side +1).  Each chain is sampled every ``step_m`` from its start and
    projected onto the mesh; ``ref`` is the nearest pass of the previous level on the same side.
    """
    passes: list[Pass] = []
    prev: dict[int, list[int]] = {1: [], -1: []}
    for k in range(0, k_max + 1):
        for side in ((1,) if k == 0 else (1, -1)):
            ids = []
            for C in chains_at(k, side):
                P = resample_fixed(C, step_m)
                if len(P) < 2:
                    continue
                pr = mq.project(P)
                ref = nearest_pass(passes, prev[side], pr.points)
                passes.append(Pass(pr.points, pr.normals, region=0 if side > 0 else 1, k=k, ref=ref,
                                   neighbours=tuple(prev[side])))
                ids.append(len(passes) - 1)
            if k == 0:
                prev[1] = prev[-1] = ids
            else:
                prev[side] = ids
    return passes
