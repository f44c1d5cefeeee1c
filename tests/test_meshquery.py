"""Closest points on the mesh (``meshquery``: a walk from a nearby face, the exact grid search
where the walk cannot vouch) against exact answers, against brute force and against open3d."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from helmetcam.plan.meshquery import MeshQuery


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# two triangles over the unit square (diagonal 0-2), vertex normals tilted differently
SQ_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
SQ_F = np.array([[0, 1, 2], [0, 2, 3]])
SQ_N = _unit([[0, 0, 1], [1, 0, 1], [0, 1, 1], [-1, -1, 2]])


@pytest.mark.parametrize("hint", [None, [1, 0, 1]])
def test_two_triangles_exact_answers_inside_and_beyond_the_boundary(hint):
    mq = MeshQuery(SQ_V, SQ_F, SQ_N)
    assert mq.walk.neighbour.tolist() == [[-1, -1, 1], [0, -1, -1]] and mq.walk.on_boundary.all()
    r = mq.project([[0.9, 0.2, 0.5], [1.5, 0.5, 0.1], [-0.2, -0.3, 0.2]], hint_face=hint)
    # inside face 0: area coordinates (0.1, 0.7, 0.2) of corners 0, 1, 2
    assert r.face[0] == 0
    np.testing.assert_allclose(r.points[0], [0.9, 0.2, 0.0], atol=1e-15)
    n = _unit(0.1 * SQ_N[0] + 0.7 * SQ_N[1] + 0.2 * SQ_N[2])
    np.testing.assert_allclose(r.normals[0], n, atol=1e-15)
    assert r.outside[0] == (0.5 ** 2 - (0.5 * n[2]) ** 2 > (0.3 * 0.5) ** 2)   # tilted normals
    assert r.residual_m[0] == pytest.approx(0.5, abs=1e-15)
    # beyond the boundary edge x = 1 and beyond the corner 0: the rim points, outside
    np.testing.assert_allclose(r.points[1], [1.0, 0.5, 0.0], atol=1e-15)
    np.testing.assert_allclose(r.points[2], [0.0, 0.0, 0.0], atol=1e-15)
    assert r.outside[1] and r.outside[2]


def test_cone_fan_apex_and_face():
    n = 6
    a = 2 * np.pi * np.arange(n) / n
    V = np.r_[[[0.0, 0, 0]], np.c_[np.cos(a), np.sin(a), np.full(n, -0.3)]]
    F = np.c_[np.zeros(n, int), 1 + np.arange(n), 1 + (np.arange(n) + 1) % n]
    N = _unit(np.c_[0.2 * V[:, 0], 0.1 * V[:, 1], np.ones(n + 1)])
    mq = MeshQuery(V, F, N)
    w = mq.walk
    assert sorted(w.vertex_faces[w.vertex_face_start[0]:w.vertex_face_start[1]]) == list(range(6))
    assert not w.on_boundary[0] and w.on_boundary[1:].all()
    q = np.array([[0.0, 0.0, 0.4], [0.3, 0.1, 0.25]])
    r = mq.project(q, hint_face=[3, 3])                      # walked from the opposite face
    np.testing.assert_allclose(r.points[0], [0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(r.normals[0], N[0], atol=1e-15)
    assert r.face[1] == 0 and not r.outside.any()            # 0.3, 0.1 lies in the sector 0..60 deg
    n0 = _unit(np.cross(V[1] - V[0], V[2] - V[0]))
    np.testing.assert_allclose(r.points[1], q[1] - np.dot(q[1] - V[0], n0) * n0, atol=1e-15)


def test_non_manifold_edges_have_no_neighbour_and_bad_input_says_so():
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 1]], float)
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])               # edge 0-1 used three times
    mq = MeshQuery(V, F, _unit(np.ones((5, 3))))
    assert (mq.walk.neighbour == -1).all() and mq.walk.on_boundary.all()
    r = mq.project([[0.5, 0.5, 0.1]])                             # exact search: face 0 below
    np.testing.assert_allclose(r.points, [[0.5, 0.5, 0.0]], atol=1e-15)
    with pytest.raises(ValueError, match="hint_face"):
        mq.project([[0, 0, 0]], hint_face=[3])
    with pytest.raises(ValueError, match="non-finite"):
        mq.project([[np.nan, 0, 0]])


@pytest.fixture(scope="module", params=["hemisphere", "stahlhelm"])
def planner_mesh(request):
    from helmetcam.bench.plan import _surface
    from helmetcam.plan.prepared import prepare
    return prepare(_surface(request.param)[1]).mq


def _planner_queries(mq, n, rng, d_lo=1e-3, d_hi=15e-3):
    """Points on the mesh offset d_lo..d_hi tangentially and 0-1 mm along the normal; their faces."""
    V, F, N = mq.vertices, mq.faces, mq.vertex_normals
    f = rng.integers(0, len(F), n)
    w = rng.dirichlet(np.ones(3), n)
    s = np.einsum("nk,nkj->nj", w, V[F[f]])
    ns = _unit(np.einsum("nk,nkj->nj", w, N[F[f]]))
    t = rng.normal(size=(n, 3))
    t = _unit(t - np.sum(t * ns, axis=1, keepdims=True) * ns)
    d, h = rng.uniform(d_lo, d_hi, n), rng.uniform(0, 1e-3, n)
    return s + d[:, None] * t + h[:, None] * ns, f


def test_walk_agrees_with_the_exact_search_and_open3d(planner_mesh):
    import open3d as o3d
    mq = planner_mesh
    X, src = _planner_queries(mq, 6000, np.random.default_rng(7))
    exact_d, exact_p, _, _ = mq.grid.query(X)
    for hint in (None, src):
        r = mq.project(X, hint_face=hint)
        np.testing.assert_allclose(r.residual_m, np.linalg.norm(X - r.points, axis=1), atol=1e-15)
        np.testing.assert_allclose(np.linalg.norm(r.normals, axis=1), 1.0, atol=1e-12)
        # the walk ends at the global minimum, or (concave side of a faceted surface) at a local
        # one a fraction of a micrometre farther
        assert np.all(r.residual_m >= exact_d - 1e-15) and np.all(r.residual_m - exact_d < 1e-6)
        assert np.mean(np.linalg.norm(r.points - exact_p, axis=1) < 1e-6) > 0.99
    # the exact search against open3d's BVH (float32 about the mesh centre: ~1e-7 m)
    org = mq.vertices.mean(axis=0)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor((mq.vertices - org).astype(np.float32)),
                        o3d.core.Tensor(mq.faces.astype(np.uint32)))
    cp = scene.compute_closest_points(o3d.core.Tensor((X - org).astype(np.float32)))["points"].numpy() + org
    d_o3d = np.linalg.norm(X - cp, axis=1)
    assert np.all(np.abs(exact_d - d_o3d) < 1e-6) and np.all(exact_d <= d_o3d + 1e-7)


def test_projections_match_the_reference_backend(planner_mesh):
    """The compiled queries against open3d's RaycastingScene + cKDTree (``plan.reference``): the
    same closest points, normals and outside flags, with and without a walk's hint face."""
    from helmetcam.plan.reference import ReferenceMeshQuery
    mq = planner_mesh
    ref = ReferenceMeshQuery(mq.vertices, mq.faces, mq.vertex_normals)
    X, src = _planner_queries(mq, 4000, np.random.default_rng(5), d_lo=0.0, d_hi=25e-3)
    want = ref.project(X)
    np.testing.assert_allclose(want.residual_m, np.linalg.norm(X - want.points, axis=1), atol=1e-15)
    for hint in (None, src):
        r = mq.project(X, hint_face=hint)
        gap = r.residual_m - want.residual_m
        assert np.all(gap >= -1e-15)                                # the reference is the global minimum
        same = np.linalg.norm(r.points - want.points, axis=1) < 1e-9
        if hint is None:
            assert np.all(np.abs(gap) < 1e-15) and same.mean() > 0.999
        else:
            assert np.all(gap < 1e-6) and same.mean() > 0.99        # (a walk's local minimum, see above)
        np.testing.assert_allclose(r.normals[same], want.normals[same], atol=1e-9)
        assert np.mean(r.outside[same] == want.outside[same]) > 0.999
    far = ref.project(X + 0.2 * mq.vertex_normals[mq.faces[src, 0]], max_m=0.05)
    assert np.all(far.face == -1) and np.all(np.isinf(far.residual_m)) and far.outside.all()


def test_the_backend_is_chosen_by_the_environment_and_the_reference_plans(monkeypatch):
    from helmetcam.errors import InputError
    from helmetcam.plan import make_surface, prepare_planner
    from helmetcam.plan.options import PlanOptions
    from helmetcam.shapes import true_surface
    ts = true_surface("pasgt")
    surf = make_surface(None, ts.mesh(60, 180), PlanOptions(), None)
    results = {}
    for backend in ("compiled", "reference"):
        monkeypatch.setenv("HELMETCAM_PLAN_BACKEND", backend)
        for planner in ("bspline", "section"):
            opts = PlanOptions(planner=planner, line_width_m=8e-3)
            with prepare_planner(surf, opts) as ctx:
                assert ctx.backend == backend
                r = ctx.plan(opts)
            assert r.summary["backend"] == backend
            c = r.toolpath.positions_m[r.toolpath.is_contact]
            assert ts.distance(c).max() < 0.2e-3                    # on the part (a 60 x 180 mesh)
            results[backend, planner] = r
    for planner in ("bspline", "section"):
        a, b = results["compiled", planner].toolpath, results["reference", planner].toolpath
        assert abs(a.n_passes - b.n_passes) <= 0.05 * a.n_passes
        assert abs(int(a.is_contact.sum()) - int(b.is_contact.sum())) <= 0.05 * a.is_contact.sum()
    monkeypatch.setenv("HELMETCAM_PLAN_BACKEND", "fast")
    with pytest.raises(InputError, match="HELMETCAM_PLAN_BACKEND"):
        prepare_planner(surf)


def test_beyond_the_rim_is_outside_at_the_rim(planner_mesh):
    mq = planner_mesh
    F, V, w = mq.faces, mq.vertices, mq.walk
    he = np.flatnonzero(w.neighbour.ravel() < 0)                   # boundary half-edges 3f + k
    he = he[np.random.default_rng(3).permutation(len(he))[:500]]
    f, k = he // 3, he % 3
    a, b, c = V[F[f, k]], V[F[f, (k + 1) % 3]], V[F[f, (k + 2) % 3]]
    m = 0.5 * (a + b)
    e = _unit(b - a)
    out = m - c
    out = _unit(out - np.sum(out * e, axis=1, keepdims=True) * e)   # away from the face, across the edge
    X = m + np.linspace(1e-3, 5e-3, len(f))[:, None] * out
    r = mq.project(X, hint_face=f)
    exact_d, _, _, _ = mq.grid.query(X)
    np.testing.assert_allclose(r.residual_m, exact_d, atol=1e-12)   # the walk stops: the exact search answers
    assert r.outside.mean() > 0.9


def test_kernels_compile_without_a_disk_cache():
    """Where numba finds no writable cache directory, ``jit.njit`` compiles in the process."""
    code = ("import numba.core.caching as c; c.CacheImpl._locator_classes = []\n"
            "from helmetcam.plan.jit import njit\n"
            "f = njit(lambda x: 2 * x)\n"
            "assert f(3) == 6 and f._cache.__class__.__name__ == 'NullCache'\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_import_helmetcam_does_not_load_numba():
    code = "import sys, helmetcam, helmetcam.plan; assert 'numba' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_face_with_coincident_corners_is_its_edge():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [1, 1, 0.0]])
    F = np.array([[0, 1, 2], [1, 3, 2], [3, 4, 2]])                 # the last face: corners 3 and 4 coincide
    mq = MeshQuery(V, F, np.tile([0, 0, 1.0], (5, 1)))
    rng = np.random.default_rng(0)
    P = np.column_stack((rng.random(200) * 1.2, rng.random(200) * 1.2, rng.random(200) * 0.2))
    r = mq.project(P)
    want = np.column_stack((np.clip(P[:, 0], 0, 1), np.clip(P[:, 1], 0, 1), np.zeros(len(P))))
    np.testing.assert_allclose(r.points, want, atol=1e-12)
    assert np.all(np.isfinite(r.normals))


def test_walk_next_to_a_concave_crease_finds_the_closer_face(grid_mesh):
    """A V-shaped mesh (two planes meeting at 120 deg along x = 0): queries close to one side's
    surface near the crease, walked from a face of that side, end on the exact closest point."""
    xs, ys = np.linspace(-10e-3, 10e-3, 21), np.linspace(0, 10e-3, 11)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    V, F = grid_mesh(np.stack((X, Y, np.abs(X) * np.tan(np.radians(30))), axis=2))
    mq = MeshQuery(V, F, np.tile([0, 0, 1.0], (len(V), 1)))
    rng = np.random.default_rng(5)
    Q = np.column_stack((rng.uniform(-3e-3, 3e-3, 2000), rng.uniform(2e-3, 8e-3, 2000), np.zeros(2000)))
    Q[:, 2] = np.abs(Q[:, 0]) * np.tan(np.radians(30)) + rng.uniform(0, 0.08e-3, 2000)   # just above
    hint = mq.grid.query(Q - [[0, 0, 0.5e-3]])[2]                    # a face below, possibly the far side
    r = mq.project(Q, hint_face=hint)
    d, P, _, _ = mq.grid.query(Q)
    np.testing.assert_allclose(r.residual_m, d, atol=1e-12)
    np.testing.assert_allclose(r.points, P, atol=1e-9)


def test_a_bounded_projection_gives_up_beyond_its_radius():
    mq = MeshQuery(SQ_V, SQ_F, SQ_N)
    P = np.array([[0.5, 0.4, 0.05], [0.5, 0.4, 0.5], [3.0, 0.5, 0.0]])
    full, near = mq.project(P), mq.project(P, max_m=0.1)
    np.testing.assert_array_equal(near.points[0], full.points[0])
    assert near.residual_m[0] == full.residual_m[0] and near.face[0] == full.face[0]
    assert np.all(np.isinf(near.residual_m[1:])) and near.outside[1:].all() and np.all(near.face[1:] == -1)
    np.testing.assert_array_equal(near.points[1:], P[1:])


def test_trust_takes_the_walks_local_minimum_and_only_within_its_radius(grid_mesh):
    """Two parallel sheets 1 mm apart; a query 0.6 mm above the lower sheet walked from a face of
    it: by default (0.1 edges) the exact search answers (the upper sheet, 0.4 mm away); with
    trust_m = 1 mm the walk's local minimum on the lower sheet is taken; exact answers for points
    within the default radius either way."""
    xs = np.linspace(0, 10e-3, 11)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    sheet, F1 = grid_mesh(np.stack((X, Y, np.zeros_like(X)), axis=2))
    V = np.concatenate([sheet, sheet + [0, 0, 1e-3]])
    mq = MeshQuery(V, np.concatenate([F1, F1 + len(sheet)]), np.tile([0, 0, 1.0], (len(V), 1)))
    Q = np.array([[5.3e-3, 4.6e-3, 0.6e-3], [5.3e-3, 4.6e-3, 0.05e-3]])
    hint = mq.grid.query(Q * [1, 1, 0])[2]                            # faces of the lower sheet
    assert np.all(hint < len(F1))
    exact = mq.project(Q, hint_face=hint)
    walked = mq.project(Q, hint_face=hint, trust_m=1e-3)
    np.testing.assert_allclose(exact.residual_m, [0.4e-3, 0.05e-3], atol=1e-12)
    np.testing.assert_allclose(walked.residual_m, [0.6e-3, 0.05e-3], atol=1e-12)
    assert walked.face[0] < len(F1) <= exact.face[0]
