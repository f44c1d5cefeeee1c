"""The planner's compiled loops (``plan.kernels``) on inputs with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from helmetcam.plan.bspline import _clip_runs

MM = 1e-3


def test_clip_runs_closes_at_the_rim_and_the_region_boundary_and_splits_at_jumps():
    x = np.array([0, 1, 2, 3, 4, 5, 9, 10, 11, 12, 13], float) * MM         # a jump between 5 and 9 mm
    X = np.column_stack((x, np.zeros_like(x), np.zeros_like(x)))
    valid = np.ones(len(x), bool)
    valid[4] = False                                                     # off the mesh: its rim point
    rim = np.full((len(x), 3), np.nan)
    rim[4] = [3.4 * MM, 0, 0]
    g = np.ones(len(x))
    g[9:] = -1.0                                                         # the region ends between 11 and 12
    g[8] = 0.5
    runs = _clip_runs(X, valid, g, rim, min_len=0.5 * MM, split_jumps=True)
    assert len(runs) == 2                                                # [5] alone is shorter than min_len
    np.testing.assert_allclose(runs[0][:, 0] / MM, [0, 1, 2, 3, 3.4], atol=1e-9)
    # 9, 10, 11, then the crossing at g = 0 between 11 (g 0.5) and 12 (g -1): 11 + 1/3
    np.testing.assert_allclose(runs[1][:, 0] / MM, [9, 10, 11, 11 + 1 / 3], atol=1e-9)


def test_clip_runs_merges_near_duplicates_and_keeps_order():
    X = np.array([[0, 0, 0], [1, 0, 0], [1 + 1e-5, 0, 0], [2, 0, 0]], float) * MM
    runs = _clip_runs(X, np.ones(4, bool), np.ones(4))
    assert len(runs) == 1 and len(runs[0]) == 3                          # 0.01 um apart: one point
    assert np.all(np.diff(runs[0][:, 0]) > 0)


def test_offset_correct_moves_points_onto_the_mesh_at_the_line_width(plane_mq):
    """Points near a plane z = 0, their neighbouring pass the line y = 0: after the Newton steps
    every point lies on the plane at distance d_w from the line, with its foot; a point whose
    group holds no polyline is only projected."""
    from helmetcam.plan.kernels import NewtonSettings, offset_correct
    from helmetcam.plan.meshquery import OUTSIDE_MIN_M, OUTSIDE_RATIO
    from helmetcam.plan.polyline import PolylineSet
    mq = plane_mq()
    line = np.column_stack((np.linspace(-0.04, 0.04, 41), np.zeros(41), np.zeros(41)))
    ref = PolylineSet([line], groups=[0], cell_m=5 * MM)
    rng = np.random.default_rng(2)
    P = np.column_stack((rng.uniform(-0.03, 0.03, 300), rng.uniform(3 * MM, 7 * MM, 300), rng.uniform(-1, 1, 300) * MM))
    groups = np.zeros(300, np.int64)
    groups[-5:] = 1                                                     # no polyline in group 1
    c = offset_correct(mq.kernel_data, ref.grid.kernel_data, np.ascontiguousarray(P), groups,
                       NewtonSettings(5 * MM, 1e-9, 3, OUTSIDE_RATIO, OUTSIDE_MIN_M, 0.0),
                       np.full((len(P), 2), -1, np.int64))
    Xc, outside, dist, foot, item = c.points, c.outside, c.distance, c.foot, c.item
    np.testing.assert_allclose(Xc[:, 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(np.abs(Xc[:-5, 1]), 5 * MM, atol=1e-9)
    np.testing.assert_allclose(dist[:-5], 5 * MM, atol=1e-9)
    np.testing.assert_allclose(foot[:-5, 1:], 0.0, atol=1e-15)
    assert np.all(item[:-5] >= 0) and np.all(item[-5:] == -1)
    np.testing.assert_allclose(Xc[-5:, :2], P[-5:, :2], atol=1e-15)       # projected only
    assert np.all(np.isinf(dist[-5:])) and not outside.any()
    np.testing.assert_allclose(c.first[:, :2], P[:, :2], atol=1e-15)


def test_finalize_many_gives_equal_chords_at_the_line_width_and_trims_what_leaves_the_mesh(plane_mq):
    """Dense curves near the plane z = 0 at about d_w from the line y = 0: the contact points lie
    on the plane at d_w from the line with equal chords (the step, or the corrected step of a curve
    that ends on the rim); a curve running past the mesh edge x = 0.05 is cut back so that every
    chord stays even; without a reference the points are only projected."""
    from helmetcam.plan.passes import finalize_many
    from helmetcam.plan.polyline import PolylineSet
    mq = plane_mq()
    d_w, step, tol = 5 * MM, 2 * MM, 0.05 * MM
    line = np.column_stack((np.linspace(-0.04, 0.07, 111), np.zeros(111), np.zeros(111)))
    ref = PolylineSet([line], groups=[0], cell_m=d_w)
    x1 = np.linspace(-0.03, 0.0301, 400)
    x2 = np.linspace(0.0011, 0.06, 400)                                 # past the mesh edge at 0.05
    c1 = np.column_stack((x1, d_w + 2e-5 * np.sin(300 * x1), np.full_like(x1, 1e-5)))
    c2 = np.column_stack((x2, np.full_like(x2, d_w), np.zeros_like(x2)))
    out = finalize_many([c1, c2], step, tol, mq, ref, d_w, [0, 0])
    for P, N in out:
        assert len(P) >= 10
        c = np.linalg.norm(np.diff(P, axis=0), axis=1)
        assert np.ptp(c) < 2e-6 and abs(c.mean() - step) <= tol
        np.testing.assert_allclose(P[:, 2], 0.0, atol=1e-15)
        np.testing.assert_allclose(P[:, 1], d_w, atol=1e-8)            # at the line width (one Newton step)
        np.testing.assert_allclose(N, np.tile([0, 0, 1.0], (len(N), 1)), atol=1e-12)
    assert abs(out[1][0][:, 0].max() - 0.05) < 1e-9                  # resampled to end on the rim
    P, N = finalize_many([c1], step, tol, mq)[0]                        # no reference: projected
    np.testing.assert_allclose(P[:, 2], 0.0, atol=1e-15)
    assert np.ptp(np.linalg.norm(np.diff(P, axis=0), axis=1)) < 2e-6


def test_finalize_many_on_random_curves_keeps_even_chords_and_ends_at_the_line_width(plane_mq):
    """Random dense curves (1 to 400 points, 0 to 90 mm, some past the mesh edge) near a wavy
    mesh at about d_w from two reference lines (groups 0 and 2; group 1 has none), the plain
    neighbours shorter than the reference: every pass that comes back has even chords at the step
    (or its tolerance), lies on the mesh, and its three end points on either side are at d_w from
    the plain neighbours within end_tol or have their foot at an end of them."""
    from helmetcam.plan.passes import finalize_many
    from helmetcam.plan.polyline import PolylineSet
    mq = plane_mq(height=lambda x, y: 0.002 * np.sin(30 * x) * np.cos(20 * y))
    d_w, step, tol, end_tol = 5 * MM, 2 * MM, 0.05 * MM, 5e-6
    lines = [np.column_stack((np.linspace(-0.04, 0.07, 111), np.full(111, y), np.zeros(111))) for y in (0.0, -0.02)]
    lines = [mq.project(L).points for L in lines]
    ref = PolylineSet(lines, groups=[0, 2], cell_m=d_w)
    plain = PolylineSet([L[10:-30] for L in lines], groups=[0, 2], cell_m=d_w)
    own = np.tile(np.r_[np.zeros(10), np.ones(111 - 40), np.zeros(30)].astype(bool), 2)   # flags over ref's points
    rng = np.random.default_rng(1)
    n_checked = 0
    for _ in range(120):
        curves, groups = [], []
        for _ in range(int(rng.integers(1, 6))):
            L = float(rng.choice([0.0, 0.5, 3.0, 12.0, 40.0, 90.0])) * MM
            m = int(rng.choice([1, 2, 5, max(2, int(L / (step / 8)))]))
            gi = int(rng.choice([0, 1, 2]))
            x = rng.uniform(-0.06, 0.05) + np.linspace(0, L, m)
            y = (0.0 if gi != 2 else -0.02) + d_w * rng.choice([1, -1]) + 1e-4 * np.sin(200 * x)
            curves.append(mq.project(np.column_stack((x, y, np.zeros(m)))).points)
            groups.append(gi)
        for (P, N), gi in zip(finalize_many(curves, step, tol, mq, ref, d_w, groups, plain=own), groups):
            if len(P) < 2:
                continue
            n_checked += 1
            c = np.linalg.norm(np.diff(P, axis=0), axis=1)
            if len(c) >= 5:
                assert np.ptp(c) < 1e-5
            assert np.all(np.abs(c - step) <= tol + 1e-9)
            np.testing.assert_allclose(mq.project(P).residual_m, 0.0, atol=1e-9)
            ends = np.unique(np.r_[np.arange(min(3, len(P))), np.arange(max(len(P) - 3, 0), len(P))])
            f = plain.query(P[ends], groups=np.full(len(ends), gi))
            assert np.all(f.at_end | (np.abs(f.distance - d_w) <= end_tol))
    assert n_checked > 100


def test_finalize_many_trims_an_end_clamped_onto_an_oblique_rim(plane_mq):
    """A neighbouring pass that runs obliquely towards the mesh edge y = 0.05: the curve at d_w
    beside it leaves the mesh near its end, where the projection clamps its points onto the rim,
    nearer than d_w but still at even chords.  The end is trimmed until every end point is at d_w
    within end_tol again."""
    from helmetcam.plan.passes import finalize_many
    from helmetcam.plan.polyline import PolylineSet
    mq = plane_mq()
    d_w, step, tol = 5 * MM, 2 * MM, 0.05 * MM
    x = np.linspace(-0.04, 0.06, 201)
    line = np.column_stack((x, 0.038 + 0.1 * (x + 0.04), np.zeros_like(x)))     # y = 0.038 .. 0.048
    ref = PolylineSet([line], groups=[0], cell_m=d_w)
    n = np.array([-0.1, 1.0, 0.0]) / np.hypot(0.1, 1.0)                      # its normal in the plane
    xs = np.linspace(-0.03, 0.04, 900)                                       # d_w beside it: y = 0.05 at x ~ 0.03
    curve = np.column_stack((xs, 0.038 + 0.1 * (xs + 0.04), np.zeros_like(xs))) + d_w * n
    P, N = finalize_many([curve], step, tol, mq, ref, d_w, [0])[0]
    assert len(P) >= 10 and P[:, 1].max() <= 0.05 + 1e-12
    f = ref.query(P, groups=np.zeros(len(P), np.int64))
    np.testing.assert_allclose(f.distance, d_w, atol=5e-6)
    c = np.linalg.norm(np.diff(P, axis=0), axis=1)
    assert np.ptp(c) < 2e-6


def test_offset_sources_extend_each_pass_on_the_mesh_up_to_its_edge(plane_mq):
    """Two straight passes on the plane z = 0 (|x|, |y| <= 0.05): each comes back with tangent
    extensions of ext_m at both ends in steps of ``step``, cut where they would leave the mesh; the
    tangents run along the pass, the offset directions are n_y x n_z times the pass's sign, and
    the first guesses lie d_w along them."""
    from helmetcam.plan.meshquery import OUTSIDE_MIN_M, OUTSIDE_RATIO
    from helmetcam.plan.roundkernels import offset_sources
    mq = plane_mq()
    step, ext, d_w = 2 * MM, 9 * MM, 5 * MM
    A = np.column_stack((np.arange(-0.02, 0.0201, step), np.zeros(21), np.zeros(21)))   # room at both ends
    B = np.column_stack((np.zeros(21), np.arange(0.01, 0.0501, step), np.zeros(21)))    # ends at the edge
    P = np.concatenate([A, B])
    N = np.tile([0, 0, 1.0], (len(P), 1))
    src = offset_sources(mq.kernel_data, P, N, np.array([0, 21, 42], np.int64), np.array([1.0, -1.0]), ext, step,
                         d_w, 0.5e-3, OUTSIDE_RATIO, OUTSIDE_MIN_M)
    S, Nz, Ny, Nx, X0, lens, heads = (src.points, src.normals, src.tangents, src.directions, src.guesses, src.lens,
                                      src.heads)
    m = int(np.ceil(ext / step))                                       # 5 extension points an end
    assert list(lens) == [21 + 2 * m, 21 + m]                          # B: none beyond y = 0.05
    assert list(heads) == [m, m]
    from helmetcam.plan.roundkernels import own_points
    own = own_points(np.r_[0, np.cumsum(lens)], heads, np.array([0, 21, 42]))
    np.testing.assert_array_equal(S[own], P)                           # the passes' own points, in order
    Sa, Sb = S[:lens[0]], S[lens[0]:]
    np.testing.assert_allclose(Sa[:, 0], -0.02 + step * np.arange(-m, 21 + m), atol=1e-12)
    np.testing.assert_allclose(Sb[:, 1], 0.01 + step * np.arange(-m, 21), atol=1e-12)
    np.testing.assert_allclose(Ny[:lens[0]], np.tile([1.0, 0, 0], (lens[0], 1)), atol=1e-12)
    np.testing.assert_allclose(Nx[:lens[0]], np.tile([0, -1.0, 0], (lens[0], 1)), atol=1e-12)   # (1,0,0) x (0,0,1)
    np.testing.assert_allclose(Nx[lens[0]:], np.tile([-1.0, 0, 0], (lens[1], 1)), atol=1e-12)  # -(0,1,0) x (0,0,1)
    np.testing.assert_allclose(X0, S + d_w * Nx, atol=1e-15)
    np.testing.assert_allclose(Nz, np.tile([0, 0, 1.0], (len(S), 1)), atol=1e-12)


def test_offset_candidates_work_out_only_the_rows_asked_for(plane_mq):
    """Candidates from a straight pass on the plane z = 0 with every third row asked for: those
    rows come out as with all rows asked for (on the mesh at d_w from the pass, valid), the others
    keep their first guess and are not valid, with no rim point and no foot."""
    from helmetcam.plan.kernels import NewtonSettings
    from helmetcam.plan.meshquery import OUTSIDE_MIN_M, OUTSIDE_RATIO
    from helmetcam.plan.polyline import PolylineSet
    from helmetcam.plan.roundkernels import near_rows, offset_candidates
    mq = plane_mq()
    d_w = 5 * MM
    S = np.column_stack((np.arange(-0.02, 0.0201, 2 * MM), np.zeros(21), np.zeros(21)))
    ref = PolylineSet.from_concatenated(S, np.array([21]), [0], cell_m=1.5 * d_w)
    Nx = np.tile([0, 1.0, 0], (21, 1))
    X0 = S + d_w * Nx + np.array([0, 0, 0.2 * MM])                        # off the mesh a little
    g = np.zeros(21, np.int64)

    def run(compute):
        return offset_candidates(mq.kernel_data, ref.kernel_data, X0, g, Nx,
                                 NewtonSettings(d_w, 1e-7, 3, OUTSIDE_RATIO, OUTSIDE_MIN_M, 0.1 * d_w), compute)
    X_all, valid_all, _, src_all = run(np.ones(21, np.bool_))
    ask = np.arange(21) % 3 == 0
    X, valid, rim, src = run(ask)
    np.testing.assert_allclose(X_all[:, 1], d_w, atol=1e-7)
    np.testing.assert_allclose(X_all[:, 2], 0.0, atol=1e-15)
    assert valid_all[1:-1].all()                                          # (the two ends have their foot at an end)
    np.testing.assert_allclose(X[ask], X_all[ask], atol=1e-12)
    np.testing.assert_array_equal(valid[ask], valid_all[ask])
    np.testing.assert_array_equal(src[ask], src_all[ask])
    np.testing.assert_array_equal(X[~ask], X0[~ask])
    assert not valid[~ask].any() and np.all(src[~ask] == -1) and np.isnan(rim).all()
    # near_rows: the rows within the margin of a flagged row, inside each block only
    m = np.zeros(10, np.bool_)
    m[[0, 7]] = True
    np.testing.assert_array_equal(near_rows(m, np.array([0, 5, 10], np.int64), 2),
                                  [1, 1, 1, 0, 0, 1, 1, 1, 1, 1])


def test_offset_directions_lie_across_each_pass_on_its_side():
    """Random passes: unit tangents along np.gradient, unit offset directions at right angles to
    the normal and the tangent on the side sigma (n_y x n_z) points to, first guesses d_w along
    them."""
    from helmetcam.plan.roundkernels import offset_directions
    rng = np.random.default_rng(5)
    polys = [np.cumsum(rng.normal(size=(k, 3)) * MM, axis=0) for k in (2, 7, 30)]
    N = [rng.normal(size=(len(p), 3)) for p in polys]
    N = [n / np.linalg.norm(n, axis=1, keepdims=True) for n in N]
    sigma = np.array([1.0, -1.0, 1.0])
    d_w = 5 * MM
    Ny, Nx, X = offset_directions(np.concatenate(polys), np.concatenate(N), np.array([0, 2, 9, 39], np.int64),
                                  sigma, d_w)
    for P, n, sg, ty, tx, Xi in zip(polys, N, sigma, *(np.split(A, [2, 9]) for A in (Ny, Nx, X))):
        t = np.gradient(P, axis=0)
        np.testing.assert_allclose(ty, t / np.linalg.norm(t, axis=1, keepdims=True), atol=1e-15)
        want = sg * np.cross(t, n)
        want /= np.linalg.norm(want, axis=1, keepdims=True)
        np.testing.assert_allclose(tx, want, atol=1e-15)
        np.testing.assert_allclose(Xi, P + d_w * want, atol=1e-15)


def test_kernels_use_fast_math_that_keeps_inf_and_nan():
    """Every planner kernel gets the fast-math flags but not the two that would let the compiler
    assume no inf or NaN (the kernels mark "none" with them and test for them); a NaN rim point
    still counts as none (clip_runs adds no rim point for it)."""
    from helmetcam.plan import cellgrid, kernels, meshwalk, roundkernels
    from helmetcam.plan.jit import FASTMATH
    assert {"nnan", "ninf", "fast"}.isdisjoint(FASTMATH)
    for fn in (kernels.offset_correct, roundkernels.offset_candidates, roundkernels.finalize_many,
               meshwalk.walk_one, cellgrid.nearest_item):
        flags = fn.targetoptions["fastmath"]
        assert set(FASTMATH) <= set(getattr(flags, "flags", flags)) and "nnan" not in str(flags)
    X = np.column_stack((np.arange(5) * MM, np.zeros(5), np.zeros(5)))
    valid = np.array([True, True, True, False, False])
    rim = np.full((5, 3), np.nan)
    P, lens, *_ = kernels.clip_runs(X, valid, np.ones(5), rim, True, 0.0, True)
    np.testing.assert_array_equal(P, X[:3])                 # no point added from a NaN rim


def test_per_point_helpers_compile_without_reference_counting():
    # the walk, the closest point and the grid search run tens of thousands of times a plan; with
    # numba's reference counting each call paid for every array it unpacks (``jit`` docstring)
    from helmetcam.plan import cellgrid, jit, kernels, meshquery, meshwalk
    if not jit._has_nrt_option():
        pytest.skip("this numba has no _nrt option: the leaves keep the counting (slower, the same results)")
    for f in (meshwalk.walk_one, meshquery.project_one, cellgrid.nearest_item, cellgrid.closest_on_triangle,
              kernels._foot, kernels.foot_at_end):
        assert f.targetoptions.get("_nrt") is False, f.py_func.__name__
    assert "_nrt" not in cellgrid._query.targetoptions             # an allocating kernel keeps it


def test_leaves_compile_with_the_counting_where_numba_lacks_the_option(monkeypatch):
    from helmetcam.plan import jit
    monkeypatch.setattr(jit, "_has_nrt_option", lambda: False)

    @jit.njit(leaf=True)
    def dot3(a, b):
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    assert dot3(np.array([1.0, 2, 3]), np.array([4.0, 5, 6])) == 32.0
    assert "_nrt" not in dot3.targetoptions
