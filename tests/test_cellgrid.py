"""Exact nearest-segment queries (``cellgrid.SegmentGrid`` and ``polyline.PolylineSet``) against the
reference backend (``plan.reference``: scipy's cKDTree, open3d), itself checked against brute force."""

from __future__ import annotations

import numpy as np
import pytest

from helmetcam.plan.polyline import PolylineSet
from helmetcam.plan.cellgrid import _SPLIT_N, SegmentGrid
from helmetcam.plan.reference import ReferenceMeshQuery, ReferencePoints, ReferenceSegments


def _brute(A, B, G, X, g):
    """Nearest segment of group g[n] to X[n]: (distance, foot) by checking every segment."""
    D = B - A
    t = np.clip(np.einsum("nsk,sk->ns", X[:, None] - A[None], D) / np.maximum(np.sum(D * D, 1), 1e-30), 0, 1)
    F = A[None] + t[..., None] * D[None]
    d = np.linalg.norm(X[:, None] - F, axis=2)
    d[G[None, :] != g[:, None]] = np.inf
    j = np.argmin(d, axis=1)
    return d[np.arange(len(X)), j], F[np.arange(len(X)), j]


@pytest.fixture(scope="module")
def segs():
    rng = np.random.default_rng(7)
    walks = [np.cumsum(rng.normal(0, 2e-3, (int(rng.integers(1, 60)), 3)), axis=0) + rng.uniform(0, 0.05, 3)
             for _ in range(40)]
    groups = [int(rng.integers(0, 3)) for _ in walks]
    return rng, walks, groups


@pytest.mark.parametrize("cell_m", [1e-3, 5e-3, 3e-2])
def test_nearest_segment_is_exact_for_any_cell_size(segs, cell_m):
    rng, walks, groups = segs
    ps = PolylineSet(walks, groups=groups, cell_m=cell_m)
    A = np.concatenate([w[:-1] if len(w) > 1 else w for w in walks])
    B = np.concatenate([w[1:] if len(w) > 1 else w for w in walks])
    G = np.concatenate([np.full(max(len(w) - 1, 1), g) for w, g in zip(walks, groups)])
    X = rng.uniform(-0.01, 0.07, (3000, 3))
    g = rng.integers(0, 3, len(X))
    d, F, _, _ = ReferenceSegments(A, B, G).query(X, g)
    f = ps.query(X, groups=g)
    assert np.allclose(f.distance, d, rtol=0, atol=1e-12)
    assert np.allclose(f.foot, F, rtol=0, atol=1e-9)
    # the segment and its parameter give the foot back
    P = ps.points
    nxt = np.where(ps.last[f.seg], f.seg, f.seg + 1)
    assert np.allclose(P[f.seg] + f.t[:, None] * (P[nxt] - P[f.seg]), f.foot, atol=1e-12)


def _segments_of(walks, groups):
    A = np.concatenate([w[:-1] if len(w) > 1 else w for w in walks])
    B = np.concatenate([w[1:] if len(w) > 1 else w for w in walks])
    G = np.concatenate([np.full(max(len(w) - 1, 1), g) for w, g in zip(walks, groups)])
    return A, B, G


def test_the_reference_segments_match_brute_force(segs):
    rng, walks, groups = segs
    A, B, G = _segments_of(walks, groups)
    X = rng.uniform(-0.01, 0.07, (2000, 3))
    g = rng.integers(-1, 4, len(X))                                  # (groups -1 and 3 have no segment)
    d, F = _brute(A, B, G, X, g)
    rd, rF, rs, rt = ReferenceSegments(A, B, G).query(X, g)
    np.testing.assert_allclose(rd, d, rtol=0, atol=1e-15)
    has = np.isfinite(d)
    assert np.allclose(rF[has], F[has], atol=1e-15) and np.all(rs[~has] == -1) and np.all(G[rs[has]] == g[has])
    np.testing.assert_allclose(A[rs[has]] + rt[has, None] * (B - A)[rs[has]], rF[has], atol=1e-15)
    lim = 3e-3
    near = ReferenceSegments(A, B, G).query(X, g, max_m=lim)[0]
    assert np.array_equal(np.isfinite(near), d <= lim)


def test_search_radius_and_any_within(segs):
    rng, walks, groups = segs
    ps = PolylineSet(walks, groups=groups, cell_m=4e-3)
    X = rng.uniform(-0.01, 0.07, (2000, 3))
    g = rng.integers(0, 3, len(X))
    full = ps.query(X, groups=g)
    lim = 3e-3
    near = ps.query(X, groups=g, max_m=lim)
    inside = full.distance <= lim
    assert np.allclose(near.distance[inside], full.distance[inside], atol=1e-15)
    assert np.all(np.isinf(near.distance[~inside])) and np.all(near.at_end[~inside])
    assert np.array_equal(ps.grid.query(X, g, lim, any_within=True)[2] >= 0, inside)   # first found within lim


def test_one_point_polylines_ends_and_absent_groups():
    line = np.array([[0.0, 0, 0], [1e-2, 0, 0], [2e-2, 0, 0]])
    dot = np.array([[0.0, 5e-3, 0]])
    ps = PolylineSet([line, dot, np.zeros((0, 3))], groups=[0, 0, 1], cell_m=5e-3)
    f = ps.query(np.array([[0.0, 4e-3, 0], [1e-2, -1e-3, 0], [3e-2, 0, 0], [1e-2, 1e-3, 0]]), groups=np.array([0, 0, 0, 1]))
    assert np.allclose(f.distance[:3], [1e-3, 1e-3, 1e-2])
    assert f.at_end[0] and not f.at_end[1] and f.at_end[2]          # the dot, interior, the line's end
    assert np.isinf(f.distance[3]) and f.at_end[3]                   # group 1 holds only an empty polyline


def test_large_queries_split_over_two_threads_give_the_same_answer(segs):
    rng, walks, groups = segs
    grid = PolylineSet(walks, cell_m=4e-3).grid
    X = rng.uniform(-0.01, 0.07, (_SPLIT_N + 501, 3))
    g = np.zeros(len(X), np.int64)
    whole = grid.query(X, g)
    parts = [grid.query(X[a:a + 5000], g[a:a + 5000]) for a in range(0, len(X), 5000)]
    for k in range(4):
        assert np.array_equal(whole[k], np.concatenate([p[k] for p in parts]))


def test_empty_grid_finds_nothing():
    grid = SegmentGrid(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64), 1e-3)
    d, foot, s, _ = grid.query(np.ones((4, 3)), np.zeros(4, np.int64))
    assert np.all(np.isinf(d)) and np.all(s == -1) and np.array_equal(foot, np.ones((4, 3)))


def test_points_near_polylines_match_brute_force(segs):
    from helmetcam.plan.cellgrid import PointGrid
    rng, walks, _ = segs
    S = rng.uniform(-0.01, 0.07, (4000, 3))
    lim = 2.5e-3
    A = np.concatenate([w[:-1] for w in walks if len(w) > 1])
    B = np.concatenate([w[1:] for w in walks if len(w) > 1])
    dots = [w for w in walks if len(w) == 1]
    d, _ = _brute(np.concatenate([A] + dots), np.concatenate([B] + dots), np.zeros(len(A) + len(dots), int),
                  S, np.zeros(len(S), int))
    ref = ReferencePoints(S).near(walks, lim)
    assert np.array_equal(ref, d <= lim) and 0 < ref.sum() < len(S)     # the oracle, against brute force
    for cell in (lim, 3 * lim):
        assert np.array_equal(PointGrid(S, cell).near(walks, lim), ref)


def test_closest_points_on_triangles_match_brute_force():
    from helmetcam.plan.cellgrid import TriangleGrid
    rng = np.random.default_rng(11)
    V = rng.uniform(0, 0.02, (60, 3))
    F = np.array([rng.choice(60, 3, replace=False) for _ in range(80)])
    X = rng.uniform(-0.005, 0.025, (1500, 3))
    d, P, f, w = TriangleGrid(V, F, 4e-3).query(X)
    # brute force over every triangle: the foot on its plane where it falls inside, else the
    # nearest of its three edges
    T = V[F]                                                         # (F, 3, 3)
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    h = np.einsum("nfk,fk->nf", X[:, None] - T[None, :, 0], n)
    foot = X[:, None] - h[..., None] * n[None]
    inside = np.ones(h.shape, bool)
    for i in range(3):
        e = T[:, (i + 1) % 3] - T[:, i]
        inside &= np.einsum("nfk,fk->nf", np.cross(e[None], foot - T[None, :, i]), n) >= 0
    best = np.where(inside, np.abs(h), np.inf)
    for i in range(3):
        A, B = T[:, i], T[:, (i + 1) % 3]
        t = np.clip(np.einsum("nfk,fk->nf", X[:, None] - A[None], B - A) / np.sum((B - A) ** 2, axis=1), 0, 1)
        best = np.minimum(best, np.linalg.norm(X[:, None] - (A[None] + t[..., None] * (B - A)[None]), axis=2))
    np.testing.assert_allclose(d, best.min(axis=1), atol=1e-14, rtol=0)
    rf, rw, rd = ReferenceMeshQuery(V, F, np.tile([0, 0, 1.0], (60, 1))).closest(X)   # the reference backend
    np.testing.assert_allclose(rd, best.min(axis=1), atol=1e-14, rtol=0)
    np.testing.assert_allclose(d, rd, atol=1e-15, rtol=0)
    np.testing.assert_allclose(np.einsum("nk,nkj->nj", rw, V[F[rf]]), P, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nk,nkj->nj", w, V[F[f]]), P, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(X - P, axis=1), d, atol=1e-15)
    assert np.all(w >= -1e-12) and np.allclose(w.sum(axis=1), 1.0)


def test_polyline_grid_checks_its_lengths_and_matches_the_list_form():
    rng = np.random.default_rng(8)
    polys = [rng.uniform(0, 0.01, (n, 3)) for n in (1, 2, 5)]
    a = PolylineSet(polys, groups=[0, 1, 1], cell_m=2e-3)
    b = PolylineSet.from_concatenated(np.concatenate(polys), [1, 2, 5], [0, 1, 1], cell_m=2e-3)
    X = rng.uniform(0, 0.01, (50, 3))
    g = rng.integers(0, 2, 50)
    fa, fb = a.query(X, g), b.query(X, g)
    np.testing.assert_array_equal(fa.distance, fb.distance)
    np.testing.assert_array_equal(fa.at_end, fb.at_end)
    np.testing.assert_array_equal(a.segment_start, [0, 1, 3, 4, 5, 6])
    for lens in ([1, 2, 4], [0, 3, 5], [8, 0]):                       # wrong sum, empty polylines
        with pytest.raises(ValueError):
            SegmentGrid.of_polylines(np.concatenate(polys), lens, [0] * len(lens), 2e-3)


def test_nearest_among_accepted_segments_matches_brute_force(segs):
    """``nearest_item`` with an accept mask answers as the grid of the accepted segments alone would
    (the planner's end trims measure to the neighbours without their extensions that way)."""
    from helmetcam.plan.cellgrid import SEGMENT, nearest_item
    from helmetcam.plan.jit import njit

    @njit
    def query(G, X, g, accept):
        out = np.empty(len(X))
        for i in range(len(X)):
            out[i] = nearest_item(SEGMENT, G, X[i, 0], X[i, 1], X[i, 2], g[i], np.inf, False, accept).distance
        return out
    rng, walks, groups = segs
    A = np.concatenate([w[:-1] if len(w) > 1 else w for w in walks])
    B = np.concatenate([w[1:] if len(w) > 1 else w for w in walks])
    G = np.concatenate([np.full(max(len(w) - 1, 1), g) for w, g in zip(walks, groups)])
    accept = rng.random(len(A)) < 0.4
    grid = SegmentGrid(A, B, G, 5e-3)
    X = rng.uniform(-0.01, 0.07, (2000, 3))
    g = rng.integers(0, 3, len(X))
    d, _ = _brute(A[accept], B[accept], G[accept], X, g)
    np.testing.assert_allclose(query(grid.kernel_data, X, g, accept), d, rtol=0, atol=1e-12)
