"""Robot collision model: the part as a thin shell, real collisions flagged, the opening left open;
unwinding of continuous joints; the Cartesian points of transitions."""

from __future__ import annotations

import numpy as np
import pytest

from helmetcam.robot import collision as CO
from helmetcam.robot import feasibility as F
from helmetcam.robot.cell import load_cell
from helmetcam.robot.waypoints import RECONFIG_LIFT_M, RECONFIG_STEP_RAD, off_part_points, transition_points


def _dome(centre, radius_m=0.12, step_m=0.005):
    """Points and outward normals on the upper half of a sphere (a dome with its opening down)."""
    pts = []
    for el in np.arange(0.0, np.pi / 2, step_m / radius_m):
        n_az = max(6, int(2 * np.pi * radius_m * np.cos(el) / step_m))
        az = np.arange(n_az) * 2 * np.pi / n_az
        pts.append(np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.full(n_az, np.sin(el))], 1))
    n = np.concatenate(pts)
    return centre + radius_m * n, n


def test_part_shell_follows_the_surface_and_leaves_the_opening_open():
    P, N = _dome(np.zeros(3))
    V, T = CO.part_shell(P, N)
    assert len(T) > 1.6 * len(P)                      # ~2 triangles per point: the whole dome is covered
    A, B, C = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    centroid_r = np.linalg.norm((A + B + C) / 3, axis=1)
    assert centroid_r.min() > 0.12 - 0.001            # every triangle lies on the shell (none across the opening)
    edges = np.linalg.norm(np.r_[A - B, B - C, C - A], axis=1)
    assert edges.max() <= CO.MAX_EDGE_M


def _coal_collide(V, T, shape, T_world_shape):
    import coal
    mesh = coal.BVHModelOBBRSS()
    mesh.beginModel(len(T), len(V))
    mesh.addVertices(np.ascontiguousarray(V))
    mesh.addTriangles(np.ascontiguousarray(T, np.int64))
    mesh.endModel()
    req, res = coal.CollisionRequest(), coal.CollisionResult()
    M = coal.Transform3s(T_world_shape[:3, :3].copy(), T_world_shape[:3, 3].copy())
    return coal.collide(mesh, coal.Transform3s(), shape, M, req, res) > 0


def test_shell_flags_a_crossing_body_but_not_one_in_the_opening():
    import coal
    P, N = _dome(np.zeros(3))
    V, T = CO.part_shell(P, N)
    cyl = coal.Cylinder(0.03, 0.10)
    M = np.eye(4)
    M[:3, 3] = [0.0, 0.0, -0.02]                    # in the opening, below the dome: the convex hull would hit it
    assert not _coal_collide(V, T, cyl, M)
    M[:3, 3] = [0.0, 0.0, 0.12]                     # through the crown: a real collision
    assert _coal_collide(V, T, cyl, M)
    M[:3, 3] = [0.0, 0.0, 0.20]                     # well above the crown
    assert not _coal_collide(V, T, cyl, M)


def test_robot_scene_detects_a_real_collision_and_not_a_clear_pose():
    cell = load_cell(None, robot="kuka_kr16_2")
    r = cell.robot
    q = r.q_home_rad[None]
    flange = r.fk(q)[0, :3, 3]
    for centre, hit in ((flange - [0, 0, 0.05], True), (flange + [0.6, 0.6, -0.5], False)):
        P, N = _dome(centre)
        scene = CO.build_scene(r, cell, P, N, table_top_z_m=-0.5)
        found = CO.check(scene, q)
        assert bool(found) == hit
        assert bool(len(CO.colliding(scene, q))) == hit
        if hit:
            assert "vs part" in found[0][1]


def test_batched_colliding_matches_one_check_per_configuration():
    # the batched (pooled, threaded) check gives the rows the per-row coal check gives, with the
    # collision margin, after the part has been moved
    import pinocchio as pin
    cell = load_cell(None, robot="kuka_kr16_2")
    r = cell.robot
    flange = r.fk(r.q_home_rad[None])[0, :3, 3]
    P, N = _dome(flange - [0, 0, 0.1], radius_m=0.25)
    scene = CO.build_scene(r, cell, P, N, table_top_z_m=-0.5)
    rng = np.random.default_rng(5)
    q = r.q_home_rad + rng.uniform(-0.6, 0.6, (400, r.n_joints))
    before = CO.colliding(scene, q)                                       # the pool exists before the move
    T_move = np.eye(4)
    T_move[:3, 3] = [0.02, 0.0, -0.01]
    scene.move(T_move, np.eye(4), -0.5, flange[:2])
    ref = [i for i, qi in enumerate(q)
           if pin.computeCollisions(scene.model, scene.data, scene.geom_model, scene.geom_data, qi, True)]
    assert 0 < len(ref) < len(q)
    assert CO.colliding(scene, q).tolist() == ref and before.tolist() != ref      # the move mattered
    named = CO.check(scene, q, max_hits=10)
    assert [i for i, _ in named] == ref[:10] and all(" vs " in why for _, why in named)
    assert CO.colliding(scene, q[:0]).tolist() == []


def test_unwind_keeps_continuous_joints_inside_the_limits_with_margin():
    r = load_cell(None, robot="ur10e").robot
    n_pass, n = 10, 50
    pi = np.repeat(np.arange(n_pass), n)
    # wrist 3 turns 60 deg along every pass and 70 deg more at every pass change: it would wind
    # past +-360 deg after a few passes if the turns were only carried along
    w = np.concatenate([p * np.deg2rad(130) + np.linspace(0, np.deg2rad(60), n) for p in range(n_pass)])
    q = np.tile(r.q_home_rad, (len(pi), 1))
    q[:, 5] = F._wrap(w)
    m = np.deg2rad(2)
    out = F.unwind(r, q, pi, m)
    assert (out[:, 5] >= r.q_min_rad[5] + m - 1e-12).all() and (out[:, 5] <= r.q_max_rad[5] - m + 1e-12).all()
    assert np.allclose(F._wrap(out - q), 0, atol=1e-9)                  # same poses
    inside = np.diff(pi) == 0
    assert np.abs(np.diff(out[:, 5]))[inside].max() < np.deg2rad(2)     # continuous inside every pass


@pytest.mark.parametrize("robot", ["kuka_kr16_2", "ur10e"])
def test_transition_points_lie_on_the_cartesian_move(robot):
    r = load_cell(None, robot=robot).robot
    q0 = r.q_home_rad + np.deg2rad([10, 5, -5, 10, 20, 5])
    q1 = q0 + np.deg2rad([20, 10, 10, -30, 15, 40])
    Tf = r.fk(np.stack([q0, q1]))
    qs, ok = r.ik_all(Tf)
    b = int(np.argmin(np.abs(F._wrap(qs[0] - q0)).max(axis=1)))
    assert ok[0, b] and np.abs(F._wrap(qs[1, b] - q1)).max() < 1e-6     # both ends on one branch
    seg, f, qv = transition_points(r, Tf, np.stack([q0, q1]), np.array([b, b]), np.array([True]))
    assert len(seg) >= 5 and (seg == 0).all() and ((f > 0) & (f < 1)).all()
    p = r.fk(qv)[:, :3, 3]
    want = (1 - f)[:, None] * Tf[0, :3, 3] + f[:, None] * Tf[1, :3, 3]
    assert np.abs(p - want).max() < 1e-6                              # on the straight flange line
    chain = np.vstack([q0, qv, q1])
    assert np.abs(np.diff(chain, axis=0)).max() < np.deg2rad(10)      # continuous joint motion


def test_reconfiguration_between_branches_is_lifted_off_the_part():
    cell = load_cell(None, robot="kuka_kr16_2")
    r = cell.robot
    q0 = r.q_home_rad + np.deg2rad([10, 5, -5, 30, 40, 5])
    T0 = r.fk(q0[None])[0]
    qs, ok = r.ik_all(T0[None])
    b0 = int(np.argmin(np.abs(F._wrap(qs[0] - q0)).max(axis=1)))
    # the same flange pose with the wrist flipped: a big joint step in place
    b1 = next(b for b in range(qs.shape[1]) if ok[0, b] and b != b0
              and np.abs(F._wrap(qs[0, b] - q0)).max() > np.deg2rad(60)
              and np.abs(qs[0, b, :3] - qs[0, b0, :3]).max() < 1e-6)
    q = np.stack([q0, q0 + F._wrap(qs[0, b1] - q0)])
    seg, f, qv = off_part_points(r, cell.T_flange_tcp, np.stack([T0, T0]), q, np.array([b0, b1]), np.array([True]))
    assert (seg == 0).all() and f[0] == 0.25 and f[-1] == 0.75 and (np.diff(f) > 0).all()
    lift = -(T0[:3, :3] @ cell.T_flange_tcp[:3, 2])
    ends = r.fk(qv[[0, -1]])[:, :3, 3]
    assert np.abs(ends - (T0[:3, 3] + RECONFIG_LIFT_M * lift)).max() < 1e-6          # lifted at both ends
    assert np.abs(qv[0] - q[0]).max() < 0.5 and np.abs(qv[-1] - q[1]).max() < 0.5   # lift, swing, lower
    assert np.abs(np.diff(qv, axis=0)).max() <= RECONFIG_STEP_RAD + 1e-9             # the swing in small steps


def test_sphere_cover_holds_the_shape_and_the_inscribed_spheres_lie_inside():
    import coal
    from helmetcam.robot.spheres import cover, inscribed
    rng = np.random.default_rng(3)
    for shape, inside in ((coal.Cylinder(0.035, 0.22), lambda x: (np.hypot(x[:, 0], x[:, 1]) <= 0.035)
                           & (np.abs(x[:, 2]) <= 0.11)),
                          (coal.Box(0.5, 0.2, 0.1), lambda x: (np.abs(x) <= [0.25, 0.1, 0.05]).all(axis=1))):
        x = rng.uniform(-0.3, 0.3, (200_000, 3))
        x = x[inside(x)]
        c, r = cover(shape)
        covered = (np.linalg.norm(x[:, None] - c[None], axis=2) <= r).any(axis=1)
        assert covered.all()
        ci, ri = inscribed(shape)
        assert len(ri)
        y = ci[rng.integers(len(ci), size=5000)] + ri[0] * 0.999 * _unit_ball(rng, 5000)
        assert inside(y).all()


def _unit_ball(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1)[:, None] * rng.uniform(0, 1, (n, 1)) ** (1 / 3)


def test_part_bound_brackets_the_distance_and_chain_fk_matches_pinocchio():
    import pinocchio as pin
    from helmetcam.robot.spheres import ChainFK, PartBound, sample_triangles
    P, N = _dome(np.zeros(3))
    V, T = CO.part_shell(P, N)
    pb = PartBound(V, T)
    rng = np.random.default_rng(4)
    x = rng.uniform(-0.25, 0.25, (3000, 3))
    fine = sample_triangles(V, T, 0.0005)                     # the mesh, densely
    from scipy.spatial import cKDTree
    d, _ = cKDTree(fine).query(x)
    lo = pb.lower(x)
    near = d < 0.05
    assert (lo <= d + 1e-9).all() and near.sum() > 100 and (d - lo)[near].mean() < 0.01   # a useful lower bound
    cell = load_cell(None, robot="ur10e")
    m = cell.robot.pin_model
    fk = ChainFK(m)
    q = rng.uniform(-3, 3, (20, m.nq))
    Fr = fk.frames(q)
    data = m.createData()
    for i in range(len(q)):
        pin.forwardKinematics(m, data, q[i])
        for j in range(1, m.njoints):
            assert np.allclose(Fr[i, j], data.oMi[j].homogeneous, atol=1e-12)


def test_pre_test_decides_most_configurations_as_coal_would():
    import pinocchio as pin
    cell = load_cell(None, robot="kuka_kr16_2")
    r = cell.robot
    flange = r.fk(r.q_home_rad[None])[0, :3, 3]
    P, N = _dome(flange - [0, 0, 0.1], radius_m=0.25)
    scene = CO.build_scene(r, cell, P, N, table_top_z_m=flange[2] - 0.45)
    rng = np.random.default_rng(6)
    q = r.q_home_rad + rng.uniform(-0.8, 0.8, (600, r.n_joints))
    part = scene.geom_model.geometryObjects[scene.part_id].placement.homogeneous
    table = np.asarray(scene.geom_model.geometryObjects[scene.table_id].placement.translation)
    state = scene.pre.decide(q, part, table, 0.5 * scene.table_size)
    hit = np.array([pin.computeCollisions(scene.model, scene.data, scene.geom_model, scene.geom_data, qi, True)
                    for qi in q])
    assert (state == 0).sum() > 50 and (state == 2).sum() > 50       # both decisions are taken
    assert not hit[state == 0].any() and hit[state == 2].all()
