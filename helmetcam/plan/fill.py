"""Fill passes: short passes over the ground the offset passes left uncovered.

The offsets stop where a pass would leave the line width (at the rim, next to holes, where an
offset folds round the end of a shorter pass), which leaves thin strips farther than d_w / 2
from every pass.  ``fill_passes`` finds those strips (surface samples, vertices and face
centroids, farther than d_w / 2 + margin from every pass), groups them by proximity and lays one
pass along the centre line of each group (principal axis, bin means), projected onto the mesh,
split where it would leave the surface, resampled at the exact step (``passes.finalize_many``);
each stage projects all lines in one query.

Fill passes go only where nothing is ground yet: each is cut where its line comes onto the strip
of a near-parallel pass or of a fill pass before it, nearer than d_w / 2 (``apart.Keeper``, every
pass end counting), so none lies on a pass; in a strip narrower than d_w its own strip still
overlaps the passes beside it (keeping it d_w away would leave those strips unground: the real
scan's coverage fell from 99.6 to 98.1%, 98.4% with d_w / 2 within d_w of the boundary only).
A fill pass is not
offset from a neighbouring pass: like a seed it has no reference pass (the summary counts fill
passes and their contacts).  All arrays in metres, work frame.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .jit import njit
from .meshquery import MeshQuery
from .apart import Keeper
from .passes import Pass, finalize_many
from .polyline import ranks, split_rows


FILL_APART = 0.5        # a fill pass's line keeps this share of d_w from a near-parallel pass (off its strip)


def covered(mq: MeshQuery, polylines: list[np.ndarray], d_w: float, margin_m: float = 0.05e-3,
            area_m2: float | None = None) -> np.ndarray:
    """Which of the surface samples lie within d_w / 2 + margin of a polyline (each (K_i, 3);
    those of under 2 points are left out): (M,) bool over the samples ``uncovered`` uses.  The
    mask of several sets of polylines is the OR of their masks (the planner marks the passes of
    each process group where they are grown)."""
    n = len(mq.samples) if area_m2 is None else int(area_m2 / (0.2 * d_w) ** 2)
    lim = 0.5 * d_w + margin_m
    grid = mq.sample_grid(n, 1.5 * lim)             # the samples in a grid (cached per surface and n)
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
    of the passes, with the same margin_m and area_m2, when known (the planner's groups mark it).
    Every stage works on all strips at once (flat arrays with a strip or piece index)."""
    U = uncovered(mq, passes, d_w, margin_m, area_m2, covered_mask)
    if len(U) < min_points:
        return []
    pairs = cKDTree(U).query_pairs(0.5 * d_w, output_type="ndarray")
    lab = components(len(U), np.ascontiguousarray(pairs, np.int64).reshape(-1, 2))
    L, line = _centre_lines(U, lab, d_w, step_m, min_points)      # centre lines, not yet on the mesh
    if not len(L):
        return []
    # on the mesh (one projection for all lines), split where a line leaves the surface or jumps,
    # densified and projected again (one projection for all pieces)
    pr = mq.project(L)
    good = ~pr.outside & (pr.residual_m < 0.5e-3)               # the paper's 0.5 mm rule
    Q, piece, Qface = _good_pieces(pr.points, line, good, step_m, pr.face)
    if not len(Q):
        return []
    D, dpiece, j = _densify(Q, piece, step_m)
    runs = _split(mq.project(D, hint_face=Qface[j]).points, dpiece)   # (walks from the projected point's face)
    final = [(P, N) for P, N in finalize_many(runs, step_m, tolerance_m, mq) if len(P) >= 2]
    if not final:
        return []
    P_all = np.concatenate([P for P, _ in final])
    N_all = np.concatenate([N for _, N in final])
    own = np.repeat(np.arange(len(final)), [len(P) for P, _ in final])
    pieces = _on_surface_pieces(P_all, own, mq, step_m, tolerance_m)
    # only where nothing is ground yet: each fill pass cut where its line comes onto the strip of
    # a near-parallel pass or of a fill pass before it (nearer than FILL_APART d_w)
    out = []
    if not pieces:
        return out
    keeper = Keeper(d_w, mq.box_m, 1.5 * step_m, cut_others=False, apart_m=FILL_APART * d_w)
    lo = np.min([P_all[a:b].min(axis=0) for a, b in pieces], axis=0) - 2 * d_w
    hi = np.max([P_all[a:b].max(axis=0) for a, b in pieces], axis=0) + 2 * d_w
    keeper.add_all([p.points for p in passes], within_m=(lo, hi))             # (those near the fills)
    kept = keeper.add_each([P_all[a:b] for a, b in pieces])
    for (a, b), kept_ab in zip(pieces, kept.pieces):
        for r0, r1 in kept_ab:
            out.append(Pass(P_all[a + r0:a + r1], N_all[a + r0:a + r1], region=region, k=len(out), ref=-1,
                            neighbours=()))
    return out


@njit
def components(n, pairs):
    """The connected components of the graph of n nodes and the edges pairs (E, 2): (n,) int64
    label of each node, numbered in the order of their first node (scipy's connected_components
    numbering), by union-find with path halving."""
    parent = np.arange(n)
    for k in range(pairs.shape[0]):
        a, b = pairs[k, 0], pairs[k, 1]
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if a != b:
            parent[max(a, b)] = min(a, b)
    lab = np.empty(n, np.int64)
    label_of = np.full(n, -1, np.int64)
    c = 0
    for i in range(n):
        r = i
        while parent[r] != r:
            r = parent[r]
        if label_of[r] < 0:
            label_of[r] = c
            c += 1
        lab[i] = label_of[r]
    return lab


def _split(X: np.ndarray, owner: np.ndarray) -> list[np.ndarray]:
    """The rows of X (N, ...) by their non-decreasing owner index (N,): list, one per owner run."""
    cuts = np.flatnonzero(owner[1:] != owner[:-1]) + 1
    return split_rows(X, np.diff(np.r_[0, cuts, len(X)])) if len(X) else []


def _centre_lines(U: np.ndarray, lab: np.ndarray, d_w: float, step_m: float, min_points: int):
    """The centre lines of the strips of uncovered samples U (M, 3) (connected component lab
    (M,) of each): per strip of at least ``min_points`` samples, its principal axes (of the
    covariance); a strip wider than d_w is cut across into bands of width d_w, and each band of at
    least min_points samples gets one line: bin means every step along the strip's axis, the end
    bins moved out to the band's ends (a band shorter than step / 2 gets none).  Returns (points
    (K, 3), not projected; line index (K,), non-decreasing), lines in (strip, band) order."""
    cnt = np.bincount(lab)
    keep = cnt[lab] >= min_points
    X, c = U[keep], lab[keep]
    if not len(X):
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    _, c = np.unique(c, return_inverse=True)                  # strips 0..S-1, in label order
    nS = c.max() + 1
    m = np.bincount(c, minlength=nS).astype(np.float64)
    ctr = np.stack([np.bincount(c, X[:, k], nS) for k in range(3)], axis=1) / m[:, None]
    R = X - ctr[c]
    cov = np.empty((nS, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            cov[:, i, j] = cov[:, j, i] = np.bincount(c, R[:, i] * R[:, j], nS)
    _, vec = np.linalg.eigh(cov)                              # ascending: the strip's axis is the last
    axis, across = vec[:, :, 2], vec[:, :, 1]
    for v in (axis, across):                                  # a fixed sign: the largest component > 0
        v *= np.sign(v[np.arange(nS), np.argmax(np.abs(v), axis=1)])[:, None]
    # bands of width d_w across a wide strip
    s2 = np.sum(R * across[c], axis=1)
    lo2, hi2 = _by(np.minimum, s2, c, nS), _by(np.maximum, s2, c, nS)
    nb2 = np.maximum(1, np.ceil((hi2 - lo2) / d_w - 0.25).astype(np.int64))
    w2 = np.maximum(hi2 - lo2, 1e-12)
    band = np.minimum(((s2 - lo2[c]) / w2[c] * nb2[c]).astype(np.int64), nb2[c] - 1)
    g = np.cumsum(nb2)[c] - nb2[c] + band                     # (strip, band) in order
    ok = np.bincount(g)[g] >= min_points
    X, R, c, g = X[ok], R[ok], c[ok], g[ok]
    if not len(X):
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    _, g = np.unique(g, return_inverse=True)
    nG = g.max() + 1
    gs = np.zeros(nG, np.int64)
    gs[g] = c                                                 # the strip of each band
    s = np.sum(R * axis[c], axis=1)
    lo, hi = _by(np.minimum, s, g, nG), _by(np.maximum, s, g, nG)
    long = hi - lo >= 0.5 * step_m
    nb = np.where(long, np.maximum(2, np.ceil((hi - lo) / step_m)), 1).astype(np.int64)
    span = np.where(long, hi - lo, 1.0)
    b = np.minimum(((s - lo[g]) / span[g] * nb[g]).astype(np.int64), nb[g] - 1)
    key = np.cumsum(nb)[g] - nb[g] + b                        # (band, bin) in order
    nK = int(nb.sum())
    bc = np.bincount(key, minlength=nK)
    M = np.stack([np.bincount(key, X[:, k], nK) for k in range(3)], axis=1)
    bin_line = np.repeat(np.arange(nG), nb)
    used = (bc > 0) & long[bin_line]
    M, line = M[used] / bc[used, None], bin_line[used]
    if not len(M):
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    first = np.r_[True, line[1:] != line[:-1]]
    last = np.r_[line[1:] != line[:-1], True]
    two = (np.bincount(line, minlength=nG) >= 2)[line]
    for ends, lim in ((first & two, lo), (last & two, hi)):   # the end bins out to the band's ends
        li = line[ends]
        ax, cc = axis[gs[li]], ctr[gs[li]]
        M[ends] += ax * (lim[li] - np.sum((M[ends] - cc) * ax, axis=1))[:, None]
    return M, line


def _by(ufunc, v: np.ndarray, owner: np.ndarray, n: int) -> np.ndarray:
    """``ufunc`` (np.minimum / np.maximum) of v (M,) over each owner index 0..n-1 (each present)."""
    out = np.full(n, np.inf if ufunc is np.minimum else -np.inf)
    ufunc.at(out, owner, v)
    return out


def _good_pieces(P: np.ndarray, line: np.ndarray, good: np.ndarray, step_m: float, face: np.ndarray):
    """The pieces of the projected centre lines P (K, 3) (line index (K,), non-decreasing) between
    points that are not ``good`` and jumps longer than 2.5 steps: (points (K', 3), piece index
    (K',), non-decreasing, their ``face`` (K,) entries); pieces of under 2 points are dropped."""
    new_line = np.r_[True, line[1:] != line[:-1]]
    jump = np.r_[False, np.linalg.norm(np.diff(P, axis=0), axis=1) > 2.5 * step_m]
    piece = np.cumsum(new_line | ~good | jump) - 1           # a piece starts at each cut
    P, piece, face = P[good], piece[good], face[good]
    two = np.bincount(piece)[piece] >= 2 if len(piece) else np.zeros(0, bool)
    return P[two], piece[two], face[two]


def _densify(P: np.ndarray, piece: np.ndarray, step_m: float):
    """The polylines P (K, 3) (piece index (K,), non-decreasing; 2 points or more each) with points
    every ~step/8 (not projected): (points (K', 3), piece index (K',), the point of P each new one
    follows (K',))."""
    inner = np.flatnonzero(piece[1:] == piece[:-1])          # the segments P[j] -> P[j + 1]
    seg = np.linalg.norm(P[inner + 1] - P[inner], axis=1)
    m = np.maximum(1, np.ceil(seg / (step_m / 8)).astype(np.int64))
    last = np.r_[piece[inner[1:]] != piece[inner[:-1]], True]    # a piece's last segment: its end too
    n = m + last
    j = np.repeat(inner, n)                                   # the segment of each new point
    t = ranks(n) / np.repeat(m, n)
    return P[j] + t[:, None] * (P[j + 1] - P[j]), piece[j], j


def _on_surface_pieces(P: np.ndarray, own: np.ndarray, mq: MeshQuery, step_m: float, tolerance_m: float,
                       tol_m: float = 0.05e-3, in_pass_m: float = 2e-6) -> list:
    """Index ranges [a, b) into the passes P (K, 3) (pass index own (K,), non-decreasing) of the
    pieces that do not bridge a gap: every segment's midpoint within ``tol_m`` of the mesh (not
    beyond its boundary), chords < 1.5 step; kept when of 2 points or more with chords equal to
    within ``in_pass_m`` and within ``tolerance_m`` of the step."""
    c = np.linalg.norm(np.diff(P, axis=0), axis=1)
    ok = (own[1:] == own[:-1]) & (c < 1.5 * step_m)
    j = np.flatnonzero(ok)
    mid = mq.project(0.5 * (P[j] + P[j + 1]), max_m=2 * tol_m)    # (no need to search farther)
    ok[j] = (mid.residual_m < tol_m) & ~mid.outside
    edge = np.diff(np.r_[0, ok.astype(np.int8), 0])                     # runs of good segments
    a, b = np.flatnonzero(edge == 1), np.flatnonzero(edge == -1)         # run r: segments a[r]:b[r]
    if not len(a):
        return []
    n = b - a
    cs = np.r_[0.0, np.cumsum(c)]
    mean = (cs[b] - cs[a]) / n
    run = np.repeat(np.arange(len(a)), n)
    seg = ranks(n) + np.repeat(a, n)
    first = np.cumsum(n) - n
    dev = np.maximum.reduceat(np.abs(c[seg] - mean[run]), first)          # per run, all at once
    off = np.maximum.reduceat(np.abs(c[seg] - step_m), first)
    even = (dev <= in_pass_m) & (off <= tolerance_m)
    return [(int(x), int(y) + 1) for x, y in zip(a[even], b[even])]
