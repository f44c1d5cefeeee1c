"""Toolpath planning (paper section III): steps, line widths, contacts, normals, transitions, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from helmetcam.errors import InputError
from helmetcam.plan import make_surface, plan
from helmetcam.plan.options import PlanOptions
from helmetcam.plan import metrics
from helmetcam.shapes import true_surface
from helmetcam.types import CONTACT, TRANSITION, Cloud, Surface

MM = 1e-3


@pytest.fixture(scope="module")
def hemi():
    ts = true_surface("hemisphere")
    V, F = ts.mesh(100, 300)
    return ts, make_surface(None, (V, F), PlanOptions(), None)


@pytest.fixture(scope="module")
def hemi_plan(hemi):
    ts, surf = hemi
    opts = PlanOptions(step_m=2 * MM, line_width_m=8 * MM)
    return ts, surf, opts, plan(surf, opts)


def test_steps_and_line_widths_on_hemisphere(hemi_plan):
    ts, surf, opts, r = hemi_plan
    P = metrics.toolpath_passes(r.toolpath)
    st = metrics.step_stats(P, opts.step_m)
    assert st["max_dev_in_pass_mm"] < 0.005
    assert st["max_dev_mm"] < 0.05
    w = metrics.line_widths(P, opts.line_width_m)
    assert len(w) > 0.8 * r.summary["contact_points"]
    assert abs(w.mean() - opts.line_width_m) < 0.01 * MM
    assert np.max(np.abs(w - opts.line_width_m)) < 0.03 * MM


def test_contacts_on_surface_normals_outward_and_covered(hemi_plan, rng):
    ts, surf, opts, r = hemi_plan
    tp = r.toolpath
    c = tp.positions_m[tp.is_contact]
    _, n_true, dist, _, _ = ts.closest(c)
    assert dist.max() < 0.02 * MM
    cosang = np.sum(n_true * tp.normals[tp.is_contact], axis=1)
    assert np.degrees(np.arccos(np.clip(cosang.min(), -1, 1))) < 0.5       # outward, along the true normal
    # feeds are unit and tangent
    f = tp.feeds[tp.is_contact]
    assert np.allclose(np.linalg.norm(f, axis=1), 1, atol=1e-9)
    assert np.abs(np.sum(f * tp.normals[tp.is_contact], axis=1)).max() < 1e-6
    samples = ts.sample(20000, rng)[0]
    assert metrics.coverage(metrics.toolpath_passes(tp), samples, opts.line_width_m) > 0.99


def test_transitions_lifted_between_every_pair_of_passes(hemi_plan):
    from helmetcam.plan.toolpath import LEAD_M, LEAD_ROWS
    ts, surf, opts, r = hemi_plan
    tp = r.toolpath
    tr = tp.kind == TRANSITION
    lead = np.zeros(len(tp), bool)
    for idx in tp.contact_passes():
        a, b = idx[0], idx[-1]
        for rows, end, sign in ((np.arange(a - LEAD_ROWS, a), a, -1), (np.arange(b + 1, b + 1 + LEAD_ROWS), b, 1)):
            # lead-in / lead-out: transition rows of the same pass on its tangent line, just off the part
            assert tr[rows].all() and (tp.pass_index[rows] == tp.pass_index[end]).all()
            u = (tp.positions_m[rows] - tp.positions_m[end]) @ tp.feeds[end]
            np.testing.assert_allclose(np.sort(sign * u), np.arange(1, LEAD_ROWS + 1) * LEAD_M / LEAD_ROWS, atol=1e-9)
            off_line = tp.positions_m[rows] - tp.positions_m[end] - u[:, None] * tp.feeds[end]
            assert np.abs(off_line).max() < 1e-9
            # just off the part (on a convex part the tangent line is outside), or past its rim
            _, _, dist, signed, on_rim = ts.closest(tp.positions_m[rows])
            assert np.all(on_rim | ((dist < 0.2 * MM) & (signed > -1e-9)))
            lead[rows] = True
    assert tr.sum() >= 2 * (tp.n_passes - 1) + lead.sum()
    assert ts.distance(tp.positions_m[tr & ~lead]).min() > 0.99 * opts.lift_m
    # every other transition point carries the pass it leads into and comes right before it
    for i in np.flatnonzero(tr & ~lead):
        j = i
        while tp.kind[j] == TRANSITION:
            j += 1
        assert tp.kind[j] == CONTACT and tp.pass_index[j] == tp.pass_index[i]


@pytest.mark.parametrize("step_mm", [4.0, 6.0])
def test_large_steps_stay_within_the_step_tolerance(hemi, step_mm):
    """Short passes (a chord or two) at the rim keep the step too: none is off by more than the
    tolerance of eq. (14) plus the projection (0.05 mm target; was 0.1-0.19 mm before the fix)."""
    ts, surf = hemi
    opts = PlanOptions(step_m=step_mm * MM, line_width_m=max(5.0, step_mm) * MM)
    P = metrics.toolpath_passes(plan(surf, opts).toolpath)
    st = metrics.step_stats(P, opts.step_m)
    assert st["max_dev_mm"] < 0.05 and st["max_dev_in_pass_mm"] < 0.005


def test_growing_index_matches_brute_force():
    """growing.GrowingIndex answers like a search over all points of the set, per region, as the
    set grows round by round (and after a smaller set than the last one)."""
    from helmetcam.plan.growing import GrowingIndex
    from helmetcam.plan.passes import Pass
    rng = np.random.default_rng(3)
    passes = [Pass(rng.uniform(0, 0.05, (int(rng.integers(2, 40)), 3)), np.zeros((1, 3)), region=int(rng.integers(0, 3)))
              for _ in range(60)]
    X = rng.uniform(0, 0.05, (500, 3))
    reg = rng.integers(0, 3, len(X))
    # the box of the first points, and a given box over a corner only (the points beyond it go
    # into its border cells)
    grown, cornered = GrowingIndex(4 * MM), GrowingIndex(4 * MM, (np.zeros(3), np.full(3, 0.01)))
    for index, n in [(grown, n) for n in (3, 4, 10, 11, 12, 30, 60, 20)] + [(cornered, n) for n in (10, 60)]:
        ids = list(range(n))
        index.grow_to(passes, n)
        want = np.zeros(len(X), bool)
        for i in ids:
            d = np.linalg.norm(X[:, None, :] - passes[i].points[None], axis=2).min(axis=1)
            want |= (d <= 4 * MM) & (reg == passes[i].region)
        assert np.array_equal(index.near(X, reg, 4 * MM), want)
        d3 = np.zeros(len(X), bool)
        for i in ids:
            d3 |= (np.linalg.norm(X[:, None, :] - passes[i].points[None], axis=2).min(axis=1) <= 3 * MM) \
                & (reg == passes[i].region)
        assert np.array_equal(index.near(X, reg, 3 * MM), d3)
    # points added besides the passes (another region's ground) answer for their region only,
    # and stay when more passes join
    extra = rng.uniform(0, 0.05, (30, 3))
    grown.grow_to(passes, 20).add(extra, 1).grow_to(passes, 40)
    d_extra = np.linalg.norm(X[:, None, :] - extra[None], axis=2).min(axis=1) <= 4 * MM
    want = d_extra & (reg == 1)
    for i in range(40):
        want |= (np.linalg.norm(X[:, None, :] - passes[i].points[None], axis=2).min(axis=1) <= 4 * MM) \
            & (reg == passes[i].region)
    assert np.array_equal(grown.near(X, reg, 4 * MM), want)


def test_transition_orientations_at_thirds_and_retracts_keep_pass_ends(hemi_plan):
    """p_A / p_B at 1/3 and 2/3 of the rotation between the passes' lead ends; a retract (ends
    farther apart than RETRACT_SPAN_M: a oneway plan has them) leaves and reaches the part with
    the lead-end orientations."""
    from scipy.spatial.transform import Rotation

    from helmetcam.plan.toolpath import LEAD_ROWS, RETRACT_SPAN_M
    ts, surf, opts, r = hemi_plan
    seen = {"plain": 0, "retract": 0}
    for tp in (r.toolpath, plan(surf, PlanOptions(step_m=opts.step_m, line_width_m=opts.line_width_m,
                                                  order="oneway")).toolpath):
        R = Rotation.from_matrix(tp.tool_rotations())
        tr = np.flatnonzero(tp.kind == TRANSITION)
        runs = np.split(tr, np.flatnonzero(np.diff(tr) > 1) + 1)
        for run in runs:
            if run[0] == 0 or run[-1] == len(tp) - 1:
                continue                                      # (the first lead-in, the last lead-out)
            # lead-out rows, p_A, ..., p_B, lead-in rows: the rotation between the lead ends
            a, b = run[LEAD_ROWS], run[-LEAD_ROWS - 1]
            R0, R1 = R[a - 1], R[b + 1]
            rel = (R0.inv() * R1).as_rotvec()
            if np.linalg.norm(tp.positions_m[b] - tp.positions_m[a]) > RETRACT_SPAN_M:
                seen["retract"] += 1
                want_a, want_b = R0, R1
            else:
                seen["plain"] += 1
                want_a, want_b = R0 * Rotation.from_rotvec(rel / 3), R0 * Rotation.from_rotvec(2 * rel / 3)
            assert np.degrees((want_a.inv() * R[a]).magnitude()) < 1e-6
            assert np.degrees((want_b.inv() * R[b]).magnitude()) < 1e-6
    assert seen["plain"] > 10 and seen["retract"] >= 1


def test_pose_frame_is_rigid_and_toolpath_in_scan_frame(hemi):
    ts0, _ = hemi
    # the same hemisphere moved: contacts still on the moved surface
    ang = 0.7
    T = np.eye(4)
    T[:3, :3] = [[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]]
    T[:3, :3] = T[:3, :3] @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    T[:3, 3] = [0.3, -0.2, 0.5]
    ts = true_surface("hemisphere", T)
    V, F = ts.mesh(80, 240)
    surf = make_surface(None, (V, F), PlanOptions(), None)
    r = plan(surf, PlanOptions(line_width_m=10 * MM, shards=2))
    R = np.array(r.summary["T_scan_work"])
    assert np.allclose(R[:3, :3] @ R[:3, :3].T, np.eye(3), atol=1e-9) and np.linalg.det(R[:3, :3]) > 0
    c = r.toolpath.positions_m[r.toolpath.is_contact]
    assert ts.distance(c).max() < 0.05 * MM


def test_passes_do_not_bridge_a_hole():
    ts = true_surface("hemisphere")
    V, F = ts.mesh(100, 300)
    centres = V[F].mean(axis=1)
    hole_c = ts.eval(np.array([0.45]), np.array([0.1]))[0]
    keep = np.linalg.norm(centres - hole_c, axis=1) > 12 * MM
    surf = make_surface(None, (V, F[keep]), PlanOptions(), None)
    r = plan(surf, PlanOptions(line_width_m=6 * MM))
    for P in metrics.toolpath_passes(r.toolpath):
        mids = 0.5 * (P[1:] + P[:-1])
        assert np.all(np.linalg.norm(mids - hole_c, axis=1) > 11 * MM)
        assert np.all(np.linalg.norm(np.diff(P, axis=0), axis=1) < 2.1 * MM)


@pytest.mark.parametrize("planner", ["section", "geodesic"])
def test_baselines_run_and_stay_on_surface(hemi, planner):
    ts, surf = hemi
    r = plan(surf, PlanOptions(planner=planner, line_width_m=10 * MM))
    c = r.toolpath.positions_m[r.toolpath.is_contact]
    assert r.toolpath.n_passes > 5
    assert ts.distance(c).max() < 0.02 * MM
    assert r.summary["planner"] == planner


def test_surface_from_cloud(rng):
    ts = true_surface("hemisphere")
    p = ts.sample(30000, rng)[0]
    surf = make_surface(Cloud(p), None, PlanOptions(), None)
    area_m2 = surf.to_trimesh().area
    assert area_m2 > 0.98 * 2 * np.pi * 0.1 ** 2                  # covers the hemisphere, no big holes
    assert ts.distance(surf.vertices_m).max() < 0.1 * MM         # sparse cloud: plane-fit bias
    _, n_true, _, _, _ = ts.closest(surf.vertices_m)
    assert np.median(np.sum(n_true * surf.vertex_normals, axis=1)) > 0.999   # outward


@pytest.mark.parametrize("kw,msg", [
    (dict(step_m=0.0), "step"), (dict(step_m=-1 * MM), "step"), (dict(line_width_m=float("nan")), "line-width"),
    (dict(step_m=6 * MM, line_width_m=5 * MM), "larger than the line width"),
    (dict(line_width_m=900 * MM, step_m=2 * MM), "larger than the part"),
    (dict(planner="zigzag"), "planner")])
def test_bad_options_raise_one_line(hemi, kw, msg):
    _, surf = hemi
    with pytest.raises(InputError) as e:
        plan(surf, PlanOptions(**kw))
    assert msg in str(e.value) and "\n" not in str(e.value)


def test_empty_or_degenerate_surface_raises():
    z = np.zeros((0, 3))
    with pytest.raises(InputError):
        plan(Surface(z, np.zeros((0, 3), np.int64), z), PlanOptions())
    V = np.array([[0, 0, 0], [1e-3, 0, 0], [2e-3, 0, 0], [3e-3, 0, 0.0]])
    F = np.array([[0, 1, 2], [1, 2, 3]])
    with pytest.raises(InputError):
        plan(Surface(V, F, np.tile([0, 0, 1.0], (4, 1))), PlanOptions())
    with pytest.raises(InputError):
        make_surface(Cloud(np.zeros((5, 3))), None, PlanOptions(), None)


def test_plan_cli_on_mesh_file(tmp_path):
    from helmetcam.cli import main
    from helmetcam.io import read_report, read_toolpath_csv
    import trimesh
    ts = true_surface("hemisphere")
    V, F = ts.mesh(60, 180)
    trimesh.Trimesh(V / MM, F, process=False).export(tmp_path / "hemi.ply")
    out = tmp_path / "out"
    rc = main(["plan", str(tmp_path / "hemi.ply"), "-o", str(out), "--line-width-mm", "12", "--quiet"])
    assert rc in (0, None)
    tp = read_toolpath_csv(out / "toolpath.csv")
    assert tp.n_passes > 5
    assert ts.distance(tp.positions_m[tp.is_contact]).max() < 0.05 * MM
    assert read_report(out)["plan"]["planner"] == "bspline"
    assert main(["plan", str(tmp_path / "hemi.ply"), "-o", str(out), "--step-mm", "-1", "--quiet"]) == 2


@pytest.mark.slow
def test_real_scan_plans_and_covers_its_main_surface(shared_dir):
    import trimesh
    from helmetcam.io import load_scan
    from helmetcam.plan.pose import rotate
    loaded = load_scan(shared_dir / "data" / "real" / "dac_scan.ply")
    surf = make_surface(loaded.cloud, loaded.mesh, PlanOptions(), None)
    r = plan(surf, PlanOptions())
    tm = surf.to_trimesh()
    pts, fidx = trimesh.sample.sample_surface_even(tm, 20000, seed=0)
    up = rotate(np.linalg.inv(np.array(r.summary["T_scan_work"])), tm.face_normals[fidx])[:, 2] > 0.5
    cov = metrics.coverage(metrics.toolpath_passes(r.toolpath), pts[up], 5 * MM)
    assert cov > 0.95
    c = r.toolpath.positions_m[r.toolpath.is_contact]
    import open3d as o3d
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(tm.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(tm.faces, np.uint32)))
    d = scene.compute_distance(o3d.core.Tensor(c[::50].astype(np.float32))).numpy()
    assert d.max() < 0.05 * MM


@pytest.fixture(scope="module")
def holed():
    """The hemisphere (100 x 300 mesh) with a 12 mm hole cut on the flank (jagged boundary)."""
    ts = true_surface("hemisphere")
    V, F = ts.mesh(100, 300)
    hole_c = ts.eval(np.array([0.45]), np.array([0.1]))[0]
    keep = np.linalg.norm(V[F].mean(axis=1) - hole_c, axis=1) > 12 * MM
    return ts, make_surface(None, (V, F[keep]), PlanOptions(), None), hole_c


def test_a_planner_context_plans_again_as_a_one_shot_plan_does_and_then_closes(hemi):
    from helmetcam.plan import prepare_planner
    ts, surf = hemi
    opts = PlanOptions(line_width_m=12 * MM)
    with prepare_planner(surf, opts) as ctx:
        r1, r2 = ctx.plan(opts), ctx.plan(opts)
        assert r1.summary["surface_prepared_cached"] is False and r2.summary["surface_prepared_cached"] is True
        assert r1.summary["surface_prepared_s"] > 0
    assert ctx.worker is None
    with pytest.raises(RuntimeError, match="closed"):
        ctx.plan(opts)
    plain = Surface(surf.vertices_m.copy(), surf.faces.copy(), surf.vertex_normals.copy())
    r3 = plan(plain, opts)
    for tp in (r2.toolpath, r3.toolpath):
        assert np.allclose(tp.positions_m, r1.toolpath.positions_m, atol=1e-9)


def test_boundary_normals_at_a_jagged_hole_match_the_true_normals(holed):
    from helmetcam.plan.prepared import prepare
    from helmetcam.plan.pose import apply, rotate
    ts, surf, hole_c = holed
    prep = prepare(surf)
    T_scan_work = prep.pose.T_scan_work
    V = apply(T_scan_work, prep.mq.vertices)
    N = rotate(T_scan_work, prep.mq.vertex_normals)
    near = np.linalg.norm(V - hole_c, axis=1) < 14 * MM
    _, n_true, _, _, _ = ts.closest(V[near])
    ang = np.degrees(np.arccos(np.clip(np.sum(n_true * N[near], axis=1), -1, 1)))
    assert near.sum() > 20 and ang.max() < 0.05
    # the contacts next to the hole carry those normals
    r = plan(surf, PlanOptions(line_width_m=6 * MM))
    tp = r.toolpath
    c, n = tp.positions_m[tp.is_contact], tp.normals[tp.is_contact]
    _, n_true, _, _, _ = ts.closest(c)
    assert np.degrees(np.arccos(np.clip(np.sum(n_true * n, axis=1), -1, 1))).max() < 0.5


def test_fill_passes_cover_what_the_offsets_leave_and_keep_the_step(holed, rng):
    """Fill passes go where the offsets leave ground uncovered, and only where nothing is ground
    yet: no fill point lies on the strip of a near-parallel pass (nearer than d_w / 2; fills are
    the last passes of the tool path)."""
    ts, surf, hole_c = holed
    samples = ts.sample(20000, rng)[0]
    cov = {}
    for fill in (False, True):
        opts = PlanOptions(line_width_m=10 * MM, fill=fill)
        r = plan(surf, opts)
        P = metrics.toolpath_passes(r.toolpath)
        cov[fill] = metrics.coverage(P, samples, opts.line_width_m)
        if fill:
            n_fill = r.summary["fill_passes"]
            assert n_fill >= 1
            w = np.concatenate(metrics.nearest_line_widths(P, opts.line_width_m)[0][-n_fill:])
            assert np.all(np.isnan(w) | (w >= 0.5 * opts.line_width_m))
            st = metrics.step_stats(P, opts.step_m)
            assert st["max_dev_in_pass_mm"] < 0.005 and st["max_dev_mm"] < 0.05
            for Q in P:                                    # no pass bridges the hole
                mids = 0.5 * (Q[1:] + Q[:-1])
                assert np.all(np.linalg.norm(mids - hole_c, axis=1) > 11 * MM)
            assert ts.distance(r.toolpath.positions_m[r.toolpath.is_contact]).max() < 0.02 * MM
        else:
            assert r.summary["fill_passes"] == 0
    assert cov[True] > cov[False]


def test_shadow_rounds_work_out_only_candidates_on_new_ground_and_lose_nothing(holed, monkeypatch):
    """Behind the hole the shadow rounds offset passes backwards; they work out only the
    candidates near a first guess on ground no pass covers.  The tool path is the same as with
    every candidate of those rounds worked out, and the rounds skip some of them."""
    from helmetcam.plan import roundkernels
    ts, surf, _ = holed
    monkeypatch.setenv("HELMETCAM_PLAN_PROCESSES", "1")          # (the spies below see both groups)
    opts = PlanOptions(line_width_m=8 * MM)
    asked = []
    real = roundkernels.offset_candidates

    def spy(*args):
        asked.append(np.asarray(args[-1]).copy())
        return real(*args)
    monkeypatch.setattr(roundkernels, "offset_candidates", spy)
    lean = plan(surf, opts)
    skipped = [a for a in asked if not a.all()]
    assert skipped and sum(int((~a).sum()) for a in skipped) > 20
    monkeypatch.setattr(roundkernels, "near_rows", lambda mask, starts, margin: np.ones(len(mask), np.bool_))
    full = plan(surf, opts)
    assert lean.summary["passes"] == full.summary["passes"]
    np.testing.assert_allclose(lean.toolpath.positions_m, full.toolpath.positions_m, atol=1e-9)


def test_wide_line_width_next_to_a_hole_stays_exact(holed):
    ts, surf, _ = holed
    opts = PlanOptions(line_width_m=15 * MM)
    r = plan(surf, opts)
    P = metrics.toolpath_passes(r.toolpath)
    w = np.concatenate(metrics.nearest_line_widths(P, opts.line_width_m)[0])
    away = ts.distance_to_rim(np.concatenate(P)) >= 0.5 * opts.line_width_m     # (the hole's edge counts)
    assert np.isfinite(w[away]).sum() > 0.7 * r.summary["contact_points"]
    assert np.nanmax(np.abs(w[away] - opts.line_width_m)) < 0.06 * MM


def test_shards_keep_the_line_width_where_they_meet_on_a_helmet():
    """On the m1 helmet (4 shards) the passes of E2's two halves meet near the rim at a slant
    when grown apart; grown as one (each measures d_w to both fronts) and kept apart, every
    contact point of an offset pass at least d_w from the rim has its nearest near-parallel offset
    pass at d_w (fill passes, the last ones, may overlap a pass by up to half a strip), and no
    pass is ground twice anywhere."""
    from helmetcam.bench.plan import MESH_RES
    ts = true_surface("m1")
    V, F = ts.mesh(*MESH_RES)
    surf = make_surface(None, (V, F), PlanOptions(), None)
    opts = PlanOptions(line_width_m=10 * MM)
    r = plan(surf, opts)
    P = metrics.toolpath_passes(r.toolpath)
    W, nb = metrics.nearest_line_widths(P, opts.line_width_m)
    n_off = len(P) - r.summary["fill_passes"]
    w = np.concatenate(W[:n_off])
    away = ((ts.distance_to_rim(np.concatenate(P[:n_off])) >= opts.line_width_m)
            & (np.concatenate(nb[:n_off]) < n_off))                 # (measured to an offset pass)
    assert np.isfinite(w[away]).sum() > 0.9 * away.sum()
    assert np.nanmax(np.abs(w[away] - opts.line_width_m)) < 0.06 * MM
    assert np.nanmin(np.concatenate(W)) >= 0.5 * opts.line_width_m - 0.03 * MM


def test_step_many_equal_chords_per_curve_and_batching_keeps_curves_apart():
    from helmetcam.plan.kernels import step_many

    def step_points(curves, step, tol):
        starts = np.concatenate(([0], np.cumsum([len(D) for D in curves]))).astype(np.int64)
        return step_many(np.concatenate(curves), starts, step, tol, 2)
    step, tol = 2e-3, 0.05e-3
    curves = []
    for L, R in ((0.1003, 0.08), (0.0415, 0.03), (0.0049, 0.05), (0.0007, 0.05), (0.2, 0.02)):
        t = np.linspace(0.0, L / R, 400)
        curves.append(np.c_[R * np.cos(t), R * np.sin(t), 0.3 * R * t])        # helix: arc L * 1.04
    X, K = step_points(curves, step, tol)
    assert len(K) == len(curves) and K.sum() == len(X)
    ends = np.cumsum(K)
    for D, P, k in zip(curves, np.split(X, ends[:-1]), K):
        assert k == len(step_points([D], step, tol)[0])                  # no interaction between curves
        assert np.allclose(step_points([D], step, tol)[0], P, atol=1e-12)
        if k < 2:
            assert np.linalg.norm(D[-1] - D[0]) < step                    # too short for a chord
            continue
        c = np.linalg.norm(np.diff(P, axis=0), axis=1)
        assert np.all(np.abs(c - step) <= tol + 1e-9)
        assert np.max(c) - np.min(c) < 1e-6                               # equal chords (eq. 14-18 + chord fix)
        d_end = min(np.linalg.norm(P[0] - D[0]), np.linalg.norm(P[-1] - D[-1]))
        assert d_end < step                                               # inside the curve, margins < one step


def test_a_transition_that_would_dip_into_the_part_is_lifted_over_it():
    """Two passes on a cylinder (radius 10 mm) 19 mm apart round it, lift 1 mm: the straight move
    between the lifted ends would cut 4.5 mm into the part, so lifted points are inserted and every
    transition row stays at least half the lift outside the surface."""
    import trimesh
    from helmetcam.plan.meshquery import MeshQuery
    from helmetcam.plan.toolpath import assemble
    R, lift = 0.01, 1e-3
    m = trimesh.creation.cylinder(radius=R, height=0.06, sections=360).subdivide()
    mq = MeshQuery(m.vertices, m.faces, m.vertex_normals)
    th = np.arcsin(9.5e-3 / (R + lift))
    A = np.array([[R * np.cos(-th), R * np.sin(-th), z] for z in (-0.01, 0.0)])
    B = np.array([[R * np.cos(th), R * np.sin(th), z] for z in (0.0, -0.01)])
    from helmetcam.plan.toolpath import LEAD_ROWS
    tp = assemble([(A, A * [1, 1, 0] / R), (B, B * [1, 1, 0] / R)], lift, "normal", np.array([0, 0, 1.0]), 0.02, mq)
    # the move between the passes: after the lead-out rows of pass 0, before the lead-in of pass 1
    tr = np.flatnonzero(tp.kind != CONTACT)
    run = np.split(tr, np.flatnonzero(np.diff(tr) > 1) + 1)[1][LEAD_ROWS:-LEAD_ROWS]
    moves = tp.positions_m[run]
    assert len(moves) > 2                                             # points between p_A and p_B
    assert np.hypot(moves[:, 0], moves[:, 1]).min() >= R + 0.5 * lift - 1e-6
    # (the lead rows run along the cylinder's axis, on the surface line of the pass)
    lead = np.setdiff1d(tr, run)
    np.testing.assert_allclose(np.hypot(tp.positions_m[lead, 0], tp.positions_m[lead, 1]), R, atol=1e-9)


def test_coverage_masks_of_pass_groups_or_to_the_mask_of_all_passes(plane_mq):
    """fill.covered of two groups of polylines ORs to that of all of them (the planner's two
    process groups each mark their own), and a sample is covered exactly when it lies within
    d_w / 2 + margin of a segment (brute force)."""
    from helmetcam.plan.fill import covered
    mq = plane_mq(n=41)
    d_w, area = 5 * MM, 0.01
    rng = np.random.default_rng(4)
    polys = [np.cumsum(rng.normal(0, 2e-3, (int(rng.integers(1, 30)), 3)) * [1, 1, 0], axis=0) for _ in range(12)]
    both = covered(mq, polys, d_w, area_m2=area)
    np.testing.assert_array_equal(covered(mq, polys[:5], d_w, area_m2=area) | covered(mq, polys[5:], d_w, area_m2=area),
                                  both)
    S = mq.thinned_samples(int(area / (0.2 * d_w) ** 2))
    lim = 0.5 * d_w + 0.05e-3
    want = np.zeros(len(S), bool)
    for P in polys:
        for p, q in zip(P[:-1], P[1:]):
            t = np.clip((S - p) @ (q - p) / max((q - p) @ (q - p), 1e-30), 0, 1)
            want |= np.linalg.norm(S - (p + t[:, None] * (q - p)), axis=1) <= lim
    np.testing.assert_array_equal(both, want)
    assert 0 < both.sum() < len(S)


def test_transition_rotations_match_scipy():
    """toolpath's compiled frame rotations (theta between two tool frames, frames turned by a part
    of it) agree with scipy's Rotation, near no turn and near a half turn too."""
    from scipy.spatial.transform import Rotation

    from helmetcam.plan.toolpath import relative_rotvecs, turned
    A, B = Rotation.random(300, random_state=1), Rotation.random(300, random_state=2)
    few = A[:5]
    near = [few * Rotation.from_rotvec(np.tile(v, (5, 1))) for v in ([1e-9, 0, 0], [0, np.pi - 1e-7, 0], [0, 0, 0])]
    R0, R1 = Rotation.concatenate([A] + [few] * 3), Rotation.concatenate([B] + near)
    rv = relative_rotvecs(R0.as_matrix(), R1.as_matrix())
    np.testing.assert_allclose(rv, (R0.inv() * R1).as_rotvec(), atol=1e-12)
    for s in (1 / 3, 2 / 3, 1.0):
        got = turned(R0.as_matrix(), rv, np.full(len(rv), s))
        np.testing.assert_allclose(got, (R0 * Rotation.from_rotvec(s * rv)).as_matrix(), atol=1e-12)


def test_stahlhelm_removal_shows_no_gap_at_e2_or_the_skirt_crease():
    """On the stahlhelm (10 mm, 4 shards) E2's two halves meet at a slant on the flanks and the
    passes bend sharply over the skirt's crease: most offset passes that reach E2 away from the
    rim end on it (their crossing point kept; a pass a step short of E2 left a strip at 0.6x:
    37% of them when the crossing points were cut, 21% now, on the folded flanks), and the
    removal map at the planned feed stays above half depth on all but 0.8% of the surface (1.55%
    when the crossing points were cut and the runs split at the crease; 0.62% now)."""
    from helmetcam.bench.plan import MESH_RES
    from helmetcam.removal import RemovalOptions, compute
    ts = true_surface("stahlhelm")
    V, F = ts.mesh(*MESH_RES)
    surf = make_surface(None, (V, F), PlanOptions(), None)
    opts = PlanOptions(line_width_m=10 * MM)
    r = plan(surf, opts)
    d_w = opts.line_width_m
    T = np.array(r.summary["T_scan_work"])
    yc = 0.5 * r.summary["work_extent_mm"][1] * MM
    P = metrics.toolpath_passes(r.toolpath)
    n_off = len(P) - r.summary["fill_passes"]
    ends = np.array([Q[i] for Q in P[:n_off] for i in (0, -1)])
    y = ((ends - T[:3, 3]) @ T[:3, :3])[:, 1]                      # (work frame)
    near_e2 = (np.abs(y - yc) < d_w) & (ts.distance_to_rim(ends) >= 2 * d_w)
    assert near_e2.sum() >= 40
    assert np.mean(np.abs(y[near_e2] - yc) > 0.05 * MM) <= 0.25
    s = compute(surf, r.toolpath, RemovalOptions(), d_w).summary
    assert s["below_0_5x"] <= 0.008
    assert s["within_10pct"] >= 0.94
