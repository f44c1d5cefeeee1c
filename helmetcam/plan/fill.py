"""Fill passes: short passes over the ground the offset passes left uncovered.

The offsets stop where a pass would leave the line width (at the rim, next to holes, where an
offset folds round the end of a shorter pass), which leaves thin strips farther than d_w / 2
from every pass.  ``fill_passes`` finds those strips (surface samples, vertices and face
centroids, farther than d_w / 2 + margin from every pass), groups them by proximity and lays one
pass along the centre line of each group (principal axis, bin means), projected onto the mesh,
split where it would leave the surface, resampled at the exact step (``passes.finalize_many``);
each stage projects all lines in one query.

A fill pass is not offset from a neighbouring pass: like a seed it has no reference pass, so
the line-width measure leaves it out (the summary counts fill passes and their contacts).
All arrays in metres, work frame.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .meshquery import MeshQuery
from .passes import Pass, finalize_many


def covered(mq: MeshQuery, polylines: list[np.ndarray], d_w: float, margin_m: float = 0.05e-3,
            area_m2: float | None = None) -> np.ndarray:
    """Which of the surface samples lie within d_w / 2 + margin of a polyline (each (K_i, 3);
    those of under 2 points are left out): (M,) bool over the samples ``uncovered`` uses.  The
    mask of several sets of polylines is the OR of their masks (the planner marks the passes of
    each process group where they are grown)."""
    n = len(mq.samples) if area_m2 is None else int(area_m2 / (0.2 * d_w) ** 2)
    lim = 0.5 * d_w + margin_m
    grid = mq.sample_grid(n, 3.0 * lim)             # the samples in a grid (cached per surface and n)
    polys = [p for p in polylines if len(p) >= 2]
    return grid.near(polys, lim) if polys else np.zeros(grid.n, bool)


def uncovered(mq: MeshQuery, passes: list[Pass], d_w: float, margin_m: float,
              area_m2: float | None = None, covered_mask: np.ndarray | None = None) -> np.ndarray:
    """Surface samples (M, 3) farther than d_w / 2 + margin from every pass polyline.

    Samples: the mesh vertices and face centroids, thinned to about one per (d_w / 5)^2 of area
    (``area_m2``; all of them when None): a strip a fraction of d_w wide still holds samples.
    covered_mask: ``covered`` of the passes, when it is known already."""
    n = len(mq.samples) if area_m2 is None else int(area_m2 / (0.2 * d_w) ** 2)
    if covered_mask is None:
        covered_mask = covered(mq, [p.points for p in passes], d_w, margin_m, area_m2)
    return mq.thinned_samples(n)[~covered_mask]


def fill_passes(mq: MeshQuery, passes: list[Pass], step_m: float, d_w: float, tolerance_m: float,
                region: int, margin_m: float = 0.05e-3, min_points: int = 3,
                area_m2: float | None = None, covered_mask: np.ndarray | None = None) -> list[Pass]:
    """Fill passes over the uncovered strips (list of Pass, region ``region``, no reference).
    area_m2: the mesh area (sets the sample density of ``uncovered``); covered_mask: ``covered``
    of the passes, with the same margin_m and area_m2, when known (the planner's groups mark it)."""
    U = uncovered(mq, passes, d_w, margin_m, area_m2, covered_mask)
    if len(U) < min_points:
        return []
    pairs = cKDTree(U).query_pairs(0.5 * d_w, output_type="ndarray")
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    n = len(U)
    _, lab = connected_components(coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)),
                                  directed=False)
    lines = []                                                  # centre lines, not yet on the mesh
    for c in range(lab.max() + 1):
        X = U[lab == c]
        if len(X) < min_points:
            continue
        ctr = X.mean(axis=0)
        _, _, vt = np.linalg.svd(X - ctr, full_matrices=False)
        # a strip wider than d_w gets one centre line per band of width d_w across it
        s2 = (X - ctr) @ vt[1] if len(vt) > 1 else np.zeros(len(X))
        nbands = max(1, int(np.ceil((s2.max() - s2.min()) / d_w - 0.25)))
        band = np.minimum(((s2 - s2.min()) / max(s2.max() - s2.min(), 1e-12) * nbands).astype(int), nbands - 1)
        for bi in range(nbands):
            Xb = X[band == bi]
            if len(Xb) >= min_points:
                M = _centre_line(Xb, ctr, vt[0], step_m)
                if M is not None:
                    lines.append(M)
    if not lines:
        return []
    # on the mesh (one projection for all lines), split where a line leaves the surface or jumps,
    # densified and projected again (one projection for all pieces)
    dense = []
    for pr in _project_each(mq, lines):
        good = ~pr.outside & (pr.residual_m < 0.5e-3)           # the paper's 0.5 mm rule
        dense += [_densify(seg, step_m) for seg in _good_pieces(pr.points, good, step_m)]
    runs = [pr.points for pr in _project_each(mq, dense)] if dense else []
    final = [(P, N) for P, N in finalize_many(runs, step_m, tolerance_m, mq) if len(P) >= 2]
    out = []
    mids = _project_each(mq, [0.5 * (P[1:] + P[:-1]) for P, _ in final]) if final else []
    for (P, N), mid in zip(final, mids):
        for a, b in _on_surface_pieces(P, mid, step_m):
            if b - a >= 2 and _even(P[a:b], step_m, tolerance_m):
                out.append(Pass(P[a:b], N[a:b], region=region, k=len(out), ref=-1, neighbours=()))
    return out


def _project_each(mq: MeshQuery, polylines: list[np.ndarray]) -> list:
    """``mq.project`` of several (K_i, 3) polylines in one query: list of Projection."""
    from .meshquery import Projection
    pr = mq.project(np.concatenate(polylines))
    ends = np.cumsum([len(p) for p in polylines])
    return [Projection(*(f[a:b] for f in (pr.points, pr.normals, pr.face, pr.residual_m, pr.outside)))
            for a, b in zip(ends - [len(p) for p in polylines], ends)]


def _centre_line(X: np.ndarray, ctr: np.ndarray, axis: np.ndarray, step_m: float) -> np.ndarray | None:
    """The centre line of the samples X (M, 3): bin means every step along ``axis``, the end bins
    moved out to the strip's ends (K, 3), not projected; None for a strip shorter than step / 2."""
    s = (X - ctr) @ axis
    lo, hi = s.min(), s.max()
    if hi - lo < 0.5 * step_m:
        return None
    nb = max(2, int(np.ceil((hi - lo) / step_m)))
    b = np.minimum(((s - lo) / (hi - lo) * nb).astype(int), nb - 1)
    cnt = np.bincount(b, minlength=nb)
    ok = cnt > 0
    M = np.stack([np.bincount(b, weights=X[:, k], minlength=nb) for k in range(3)], axis=1)[ok] / cnt[ok, None]
    if len(M) >= 2:
        M[0] += axis * (lo - (M[0] - ctr) @ axis)
        M[-1] += axis * (hi - (M[-1] - ctr) @ axis)
    return M


def _good_pieces(P: np.ndarray, good: np.ndarray, step_m: float) -> list[np.ndarray]:
    """The pieces (list of (K, 3), K >= 2) of the projected centre line P between points that are
    not ``good`` and jumps longer than 2.5 steps."""
    jump = np.r_[False, np.linalg.norm(np.diff(P, axis=0), axis=1) > 2.5 * step_m]
    cuts = np.r_[0, np.flatnonzero(~good[1:] | jump[1:]) + 1, len(P)]      # a piece starts at each cut
    pieces = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        seg = P[a:b][good[a:b]]
        if len(seg) >= 2:
            pieces.append(seg)
    return pieces


def _even(P: np.ndarray, step_m: float, tolerance_m: float, in_pass_m: float = 2e-6) -> bool:
    """Chords of P (K, 3) equal to within ``in_pass_m`` and within the step tolerance of the step."""
    c = np.linalg.norm(np.diff(P, axis=0), axis=1)
    return bool(np.max(np.abs(c - c.mean())) <= in_pass_m and np.max(np.abs(c - step_m)) <= tolerance_m)


def _densify(P: np.ndarray, step_m: float) -> np.ndarray:
    """The polyline P (K, 3) with points every ~step/8 (not projected)."""
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    m = np.maximum(1, np.ceil(seg / (step_m / 8)).astype(np.int64))
    i = np.repeat(np.arange(len(m)), m)                       # segment of each new point
    t = (np.arange(len(i)) - np.repeat(np.cumsum(m) - m, m)) / m[i]
    i, t = np.r_[i, len(P) - 2], np.r_[t, 1.0]                # and the end point
    return P[i] + t[:, None] * (P[np.minimum(i + 1, len(P) - 1)] - P[i])


def _on_surface_pieces(P: np.ndarray, mid, step_m: float, tol_m: float = 0.05e-3) -> list:
    """Index ranges [a, b) of the pieces of P (K, 3) whose segments do not bridge a gap: every
    segment's midpoint (``mid``: their projection onto the mesh) within ``tol_m`` of the mesh (not
    beyond its boundary), chords < 1.5 step."""
    ok = (mid.residual_m < tol_m) & ~mid.outside & (np.linalg.norm(np.diff(P, axis=0), axis=1) < 1.5 * step_m)
    edge = np.diff(np.r_[0, ok.astype(np.int8), 0])                     # runs of good segments
    return [(int(a), int(b) + 1) for a, b in zip(np.flatnonzero(edge == 1), np.flatnonzero(edge == -1))]
