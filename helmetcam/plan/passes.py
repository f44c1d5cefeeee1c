"""Pass geometry shared by the planners: contact points on the mesh at an exact step (paper
III-C-1, eq. 14-18) and, for offset passes, at an exact distance d_w from the neighbouring pass
(III-C-2, corrected by Newton steps on the exact distance instead of the tangent approximation).

All arrays in metres, work frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .meshquery import MeshQuery
from .polyline import PolylineSet, arc_length, equidistant_parameters, interpolate, resample_fixed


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
    feet (``polyline.Feet``), first projection).
    """
    first = mq.project(X)
    outside = first.outside.copy()               # beyond the boundary at any step: off the mesh
    X, n = first.points.copy(), first.normals.copy()
    G = None if groups is None else np.asarray(groups)
    f = ref.query(X, groups=G)
    todo = np.flatnonzero(~outside & (np.abs(f.distance - d_w) >= tol_m))
    for _ in range(max_iterations):
        if not len(todo):
            break
        Xi, ni = X[todo], n[todo]
        u = Xi - f.foot[todo]
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-15)
        g = u - np.sum(u * ni, axis=1, keepdims=True) * ni              # surface gradient of distance
        gm2 = np.maximum(np.sum(g * g, axis=1, keepdims=True), 0.04)
        pr = mq.project(Xi - (f.distance[todo] - d_w)[:, None] * g / gm2)
        outside[todo] |= pr.outside
        X[todo], n[todo] = pr.points, pr.normals
        fi = ref.query(pr.points, groups=None if G is None else G[todo])
        for name in ("distance", "foot", "seg", "t", "at_end"):
            getattr(f, name)[todo] = getattr(fi, name)
        todo = todo[~outside[todo] & (np.abs(fi.distance - d_w) >= tol_m)]
    return X, n, outside, f.distance, f, first


def newton_step(X: np.ndarray, ref: PolylineSet, d_w: float, mq: MeshQuery, groups=None):
    """One Newton step on the distance to ``ref`` for points X (N, 3) already near the mesh, then
    one projection.  The step follows the spatial gradient u of the distance (the projection
    removes its normal part: for a neighbour at d_w on a surface of radius R, u.n ~ d_w / 2R, and
    the step's relative error (u.n)^2 is below 1 % for d_w / R < 0.2).  Returns (points, normals)."""
    f = ref.query(X, groups=groups)
    u = X - f.foot
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-15)
    pr = mq.project(X - (f.distance - d_w)[:, None] * u)
    return pr.points, pr.normals


def step_parameters(D: np.ndarray, step_m: float, tolerance_m: float, rounds: int = 2) -> np.ndarray:
    """Arc-length parameters on the dense curve D (M, 3) of contact points with equal chords.

    Start from eq. (14-18) (``equidistant_parameters``); then arc increments are scaled by
    step/chord so each chord (not each arc) equals the step.  When the pass is fitted end to end
    (d'_s) and the equal chord would leave the tolerance, the fixed step with end margins is used.
    """
    s_D = arc_length(D)
    L = s_D[-1]
    s = equidistant_parameters(L, step_m, tolerance_m)
    fitted = len(s) > 1 and abs(s[0]) < 1e-12 and abs(s[-1] - L) < 1e-9
    for _ in range(rounds):
        if len(s) < 2:
            break
        X = interpolate(D, s_D, s)
        c = np.linalg.norm(np.diff(X, axis=0), axis=1)
        w = np.diff(s) / np.maximum(c, 1e-12)
        if fitted:
            s_new = np.concatenate(([0.0], np.cumsum(w * L / np.sum(w))))
            chord = L / np.sum(w)
            if abs(chord - step_m) > tolerance_m:                    # chords too short: fixed step
                fitted = False
                n = int(np.floor(np.sum(c) / step_m))
                s = 0.5 * (L - n * step_m) + np.arange(n + 1) * step_m
                continue
            s = s_new
        else:
            inc = np.cumsum(w * step_m)
            s0 = min(s[0], max(0.0, L - inc[-1]))
            s = s0 + np.concatenate(([0.0], inc))
            s = s[s <= L + 1e-9]
    return s


def finalize_many(curves: list[np.ndarray], step_m: float, tolerance_m: float, mq: MeshQuery,
                  ref: PolylineSet | None = None, d_w: float = 0.0, groups: list[int] | None = None,
                  redo_tol_m: float = 2e-6, end_tol_m: float = 5e-6, ref_plain: PolylineSet | None = None):
    """See ``_finalize_once``; passes whose chords came out uneven (an end point moved onto the
    mesh boundary by the last projection) are resampled once more on their own contact points."""
    out = _finalize_once(curves, step_m, tolerance_m, mq, ref, d_w, groups)
    for _ in range(2):
        redo = [i for i, (P, _) in enumerate(out) if len(P) > 2 and _uneven(P, redo_tol_m)]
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
            sel = [np.r_[0:min(3, len(out[i][0])), max(len(out[i][0]) - 3, 0):len(out[i][0])] for i in todo]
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
    for i, (P, N) in enumerate(out):
        # a chord within 3 of an end uneven (against the median; a pass of under 6 points, against
        # the step and its tolerance): trim that end (a pass left with under 2 points is dropped)
        if len(P) < 2:
            continue
        c = np.linalg.norm(np.diff(P, axis=0), axis=1)
        off = np.abs(c - np.median(c)) > redo_tol_m if len(P) >= 6 else np.abs(c - step_m) > tolerance_m
        bad = np.flatnonzero(off)
        lo = bad[bad < 3]
        hi = bad[bad >= len(c) - 3]
        if not len(lo) and not len(hi):
            continue
        a0 = int(lo.max()) + 1 if len(lo) else 0
        b0 = int(hi.min()) + 1 if len(hi) else len(P)
        out[i] = (P[a0:b0], N[a0:b0]) if b0 - a0 >= 2 else (P[:0], N[:0])
    return out


def _uneven(P: np.ndarray, tol_m: float) -> bool:
    c = np.linalg.norm(np.diff(P, axis=0), axis=1)
    return bool(np.max(np.abs(c - c.mean())) > tol_m)


def _finalize_once(curves: list[np.ndarray], step_m: float, tolerance_m: float, mq: MeshQuery,
                   ref: PolylineSet | None = None, d_w: float = 0.0, groups: list[int] | None = None):
    """Contact points of several dense curves at once (one batched projection / Newton step).

    curves: dense (M_i, 3) curves on the mesh.  Returns a list of (points (K_i, 3), normals).
    With ``ref`` the points are also brought to distance d_w from it (one Newton step: the dense
    curve already lies at d_w at its vertices, only the chord sagitta is corrected).
    """
    pts, sizes, gr = [], [], []
    for i, D in enumerate(curves):
        s = step_parameters(D, step_m, tolerance_m)
        X = interpolate(D, arc_length(D), s)
        pts.append(X)
        sizes.append(len(X))
        if groups is not None:
            gr.append(np.full(len(X), groups[i]))
    if not pts:
        return []
    X = np.concatenate(pts)
    if ref is not None:
        X, N = newton_step(X, ref, d_w, mq, np.concatenate(gr) if gr else None)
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
