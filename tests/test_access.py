"""Tool accessibility (helmetcam.access) on parts with known answers: a plate with a step, concave
cylinders just tighter / looser than the flat disc allows, a pit where the disc fits but the
grinder body does not, a hemisphere, and the tool-path rows."""

from __future__ import annotations

import numpy as np
import pytest

from helmetcam import access as A
from helmetcam.robot.cell import default_tool
from helmetcam.types import CONTACT, TRANSITION, Surface, ToolPath

MM = 1e-3
TOOL = default_tool()                 # 125 mm disc, body 25 mm behind the face
R = TOOL.disc_radius_m


def grid_surface(x, y, z_of) -> Surface:
    """A height field z = z_of(X, Y) on the grid x (nx,) by y (ny,), metres; normals up."""
    import trimesh
    X, Y = np.meshgrid(x, y, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), z_of(X, Y).ravel()], axis=1)
    nx, ny = len(x), len(y)
    i = np.arange(nx - 1)[:, None] * ny + np.arange(ny - 1)[None, :]
    a, b, c, d = i.ravel(), i.ravel() + ny, i.ravel() + ny + 1, i.ravel() + 1
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    tm = trimesh.Trimesh(V, F, process=False)
    N = np.array(tm.vertex_normals)
    N[N[:, 2] < 0] *= -1
    return Surface(V, F, N)


def test_step_plate_gouges_within_a_disc_radius_of_the_wall():
    # lower plate z = 0 for x < 0, upper plate 30 mm higher for x > 0 (a steep 1-cell wall)
    x = np.arange(-200, 200.1, 2.0) * MM
    y = np.arange(-60, 60.1, 3.0) * MM
    s = grid_surface(x, y, lambda X, Y: np.where(X > 0, 0.030, 0.0))
    acc = A.accessibility(s, TOOL)
    P = s.vertices_m
    low = (P[:, 2] < 1e-6) & (np.abs(P[:, 1]) < 0.03)
    near = low & (P[:, 0] > -R + 3 * MM) & (P[:, 0] < -4 * MM)
    far = low & (P[:, 0] < -R - 8 * MM)
    assert near.sum() > 100 and far.sum() > 100
    assert (acc.reason[near] == A.Reason.GOUGE).all()
    assert acc.ok[far].all()
    # the upper plate, its edge included (the disc overhangs it: not a gouge), is accessible
    up = (P[:, 0] > 4 * MM) & (np.abs(P[:, 1]) < 0.03)
    assert acc.ok[up].all()
    # one region of gouge between the wall and a disc radius from it, listed with its size
    big = acc.regions[0]
    assert big.reason == A.Reason.GOUGE
    assert -R - 6 * MM < big.bbox_min_m[0] < -R + 4 * MM and big.bbox_max_m[0] < 3 * MM
    width_m = big.bbox_max_m[0] - big.bbox_min_m[0]
    assert big.area_m2 == pytest.approx((width_m + 0.030) * 0.120, rel=0.1)     # the floor strip and the wall
    summary = acc.summary()
    assert summary["regions"][0]["reason"] == "gouge"
    assert summary["regions"][0]["area_mm2"] == pytest.approx(big.area_m2 * 1e6, rel=1e-3)
    assert 0 < summary["accessible_share"] < 1


def cylinder_inside(radius_m: float) -> Surface:
    """The inside of a cylinder of the given radius, axis along y, 120 x 200 mm patch at its bottom
    (concave seen along the outward normal, which points to the axis)."""
    half = 0.12 / radius_m / 2 * 3                      # +-180 mm of arc
    t = np.linspace(-half, half, 181)
    y = np.arange(-100, 100.1, 2.5) * MM
    T, Y = np.meshgrid(t, y, indexing="ij")
    V = np.stack([radius_m * np.sin(T), Y, radius_m * (1 - np.cos(T))], axis=-1).reshape(-1, 3)
    N = np.stack([-np.sin(T), np.zeros_like(T), np.cos(T)], axis=-1).reshape(-1, 3)
    ny = len(y)
    i = (np.arange(len(t) - 1)[:, None] * ny + np.arange(ny - 1)[None, :]).ravel()
    F = np.concatenate([np.stack([i, i + ny, i + ny + 1], 1), np.stack([i, i + ny + 1, i + 1], 1)])
    return Surface(V, F, N)


def test_concave_cylinder_flat_disc_limit():
    # a flat disc of radius R on a concave cylinder of radius rho sinks its edge by
    # rho - sqrt(rho^2 - R^2); more than the tolerance is a gouge
    tol = 1.0 * MM
    centre = lambda s: np.linalg.norm(s.vertices_m[:, :2], axis=1) < 0.02   # noqa: E731
    tight = cylinder_inside(1.0)          # sag 1.96 mm at the disc edge
    loose = cylinder_inside(4.0)          # sag 0.49 mm
    a_tight = A.accessibility(tight, TOOL, gouge_tol_m=tol)
    a_loose = A.accessibility(loose, TOOL, gouge_tol_m=tol)
    assert (a_tight.reason[centre(tight)] == A.Reason.GOUGE).all()
    assert a_loose.ok[centre(loose)].all()
    # a tilted disc with its edge in contact rises from the point: 5 degrees clear the tight one
    a_tilt = A.accessibility(tight, TOOL, gouge_tol_m=tol, tilt_min_rad=0.0, tilt_max_rad=np.radians(10))
    c = centre(tight)
    assert a_tilt.ok[c].all()
    assert np.all(a_tilt.tilt_rad[c] > 0)


def test_pit_where_the_disc_fits_but_the_body_does_not():
    # a round pit 200 mm across: the disc fits at its centre; 60 mm deep the motor (25 mm behind the
    # face, reaching 255 mm sideways) hits the rim at every tool angle, 10 mm deep it clears it
    x = np.arange(-330, 330.1, 5.0) * MM
    for depth, expect in ((0.060, A.Reason.BODY), (0.010, A.Reason.OK)):
        s = grid_surface(x, x, lambda X, Y: np.where(np.hypot(X, Y) < 0.100, 0.0, depth))
        acc = A.accessibility(s, TOOL)
        P = s.vertices_m
        r = np.hypot(P[:, 0], P[:, 1])
        mid = r < 0.100 - R - 5 * MM
        assert mid.sum() > 20
        assert (acc.reason[mid] == expect).all(), (depth, np.bincount(acc.reason[mid]))
        ring = (r > 0.100 - R + 5 * MM) & (r < 0.100 - 8 * MM)   # the wall inside the disc: gouge
        assert (acc.reason[ring] == A.Reason.GOUGE).all()
        outside = r > 0.100 + 10 * MM
        assert acc.ok[outside & (np.abs(P[:, 0]) < 0.3) & (np.abs(P[:, 1]) < 0.3)].mean() > 0.99


def test_hemisphere_is_accessible_everywhere_rim_included():
    import trimesh
    tm = trimesh.creation.icosphere(subdivisions=5, radius=0.100)
    keep = tm.vertices[tm.faces].min(axis=1)[:, 2] >= -1e-9
    tm.update_faces(keep)
    tm.remove_unreferenced_vertices()
    s = Surface(np.array(tm.vertices), np.array(tm.faces), np.array(tm.vertex_normals))
    acc = A.accessibility(s, TOOL, tilt_min_rad=0.0, tilt_max_rad=np.radians(15))
    assert acc.ok.all()
    assert acc.regions == ()
    assert acc.accessible_share == 1.0
    assert np.all(acc.tilt_rad == 0.0)       # the smallest tilt is tried first and works


def test_sampled_answer_matches_the_test_of_every_vertex():
    x = np.arange(-150, 150.1, 1.5) * MM
    s = grid_surface(x, x[:60], lambda X, Y: np.where(X > 0.02, 0.03, 0.0) + 0.2 * X * X)
    acc = A.accessibility(s, TOOL)
    part = A._Part(s)
    ok, free, _ = A._evaluate(part, TOOL, s.vertices_m, s.vertex_normals, [0.0], np.arange(12) * np.pi / 6,
                              0.005, A.GOUGE_TOL_M, A.body_floor_m(TOOL), A._disc_offsets())
    assert np.mean(ok != acc.ok) < 0.005


def test_toolpath_rows_take_their_nearest_vertex():
    x = np.arange(-200, 200.1, 2.0) * MM
    s = grid_surface(x, x[:50], lambda X, Y: np.where(X > 0, 0.030, 0.0))
    acc = A.accessibility(s, TOOL)
    px = np.array([-150.0, -30.0, -20.0, 50.0, 100.0]) * MM
    P = np.stack([px, np.full(5, -0.1), np.where(px > 0, 0.030, 0.0)], axis=1)
    kind = np.array([CONTACT, CONTACT, TRANSITION, CONTACT, CONTACT], np.int8)
    tp = ToolPath(P, np.tile([0, 0, 1.0], (5, 1)), np.tile([1.0, 0, 0], (5, 1)), np.zeros(5, np.int32), kind)
    rows = A.toolpath_access(acc, s, tp)
    assert rows.keep.tolist() == [True, False, True, True, True]
    assert rows.reason.tolist() == [0, A.Reason.GOUGE, 0, 0, 0]
    assert rows.vertex[2] == -1 and (rows.vertex[[0, 1, 3, 4]] >= 0).all()


def test_flat_plate_is_accessible_everywhere():
    # a flat part: the body pre-test's hull is degenerate (joggled); everything is accessible
    x = np.arange(-150, 150.1, 3.0) * MM
    s = grid_surface(x, x, lambda X, Y: 0 * X)
    acc = A.accessibility(s, TOOL)
    assert acc.ok.all() and acc.accessible_share == 1.0
    h = A._Part(s).support(np.tile([0, 0, 1.0], (5, 1)))
    assert np.allclose(h, 0.0, atol=1e-9)


def test_bad_tilt_range_is_refused():
    s = grid_surface(np.arange(0, 0.05, 0.01), np.arange(0, 0.05, 0.01), lambda X, Y: 0 * X)
    with pytest.raises(ValueError):
        A.accessibility(s, TOOL, tilt_min_rad=0.3, tilt_max_rad=0.1)


@pytest.fixture(scope="module")
def step_plate():
    x = np.arange(-200, 200.1, 2.0) * MM
    y = np.arange(-60, 60.1, 3.0) * MM
    return grid_surface(x, y, lambda X, Y: np.where(X > 0, 0.030, 0.0))


def _passes_across_the_floor() -> ToolPath:
    """Three passes along +x on the lower floor of the step plate, to 5 mm before the wall."""
    xs = np.arange(-190, -5, 2.0) * MM
    P = np.concatenate([np.stack([xs, np.full(len(xs), yy), np.zeros(len(xs))], 1) for yy in (-0.02, 0.0, 0.02)])
    n = len(P)
    return ToolPath(P, np.tile([0, 0, 1.0], (n, 1)), np.tile([1.0, 0, 0], (n, 1)),
                    np.repeat(np.arange(3), len(xs)).astype(np.int32), np.zeros(n, np.int8))


def _flat_cell():
    """The default cell with the disc flat (tilt [0, 0]; the default allows 0-15 deg)."""
    from helmetcam.robot.cell import parse_cell
    return parse_cell({"process": {"tilt_deg": [0, 0]}}, "flat disc")


def test_run_access_leaves_out_the_rows_near_the_wall(step_plate):
    cell = _flat_cell()
    tp = _passes_across_the_floor()
    step = A.run_access(step_plate, tp, cell)
    kept = step.toolpath.positions_m[step.toolpath.kind == CONTACT]
    assert len(kept) > 0 and kept[:, 0].max() < -R + 3 * MM           # nothing within a disc radius of the wall
    gone = tp.positions_m[step.excluded_rows]
    assert gone[:, 0].min() > -R - 6 * MM                             # ... and nothing farther left out
    assert set(step.excluded_reason) <= {"accessibility (gouge)", "piece too short"}
    assert np.sum(step.excluded_reason == "accessibility (gouge)") > 0.9 * len(step.excluded_rows)
    # every planned contact row is either programmed (source_row) or excluded, never both
    src = step.source_row[step.toolpath.kind == CONTACT]
    assert np.array_equal(tp.positions_m[src], kept)
    assert not np.intersect1d(src, step.excluded_rows).size
    assert len(src) + len(step.excluded_rows) == len(tp)
    # rows the robot leaves out later map back to planned rows
    rows, why = step.excluded([int(np.flatnonzero(step.toolpath.kind == CONTACT)[0])], ["reach"])
    assert len(rows) == len(step.excluded_rows) + 1 and "reach" in set(why) and np.all(np.diff(rows) > 0)
    summary = step.summary()
    assert summary["rows"]["left_out"] == len(step.excluded_rows) and summary["rows"]["planned"] == len(tp)


def test_nothing_accessible_is_infeasible(step_plate):
    from helmetcam.errors import InfeasibleError
    tp = _passes_across_the_floor()
    near = tp.positions_m[:, 0] > -0.03
    sub = ToolPath(tp.positions_m[near], tp.normals[near], tp.feeds[near], tp.pass_index[near], tp.kind[near])
    with pytest.raises(InfeasibleError, match="gouge 100%"):
        A.run_access(step_plate, sub, _flat_cell())


def test_inaccessible_ply_preview_layer_and_report(step_plate, tmp_path):
    import json
    from helmetcam.io import write_surface_ply
    from helmetcam.preview.report import write_report
    from helmetcam.preview.scene import load_output
    acc = A.accessibility(step_plate, TOOL)
    step = A.AccessStep(acc, _passes_across_the_floor(), _passes_across_the_floor(), np.zeros(0, np.int64),
                        np.zeros(0, np.int64), np.zeros(0, object))
    step.write(tmp_path)
    write_surface_ply(tmp_path / "surface.ply", step_plate)
    (tmp_path / "report.json").write_text(json.dumps({"accessibility": step.summary()}))
    data = load_output(tmp_path)
    assert len(data.inaccessible_m) == int((~acc.ok).sum())
    assert (data.inaccessible_rgb == A.REASON_COLORS[A.Reason.GOUGE]).all()
    from helmetcam.preview.scene import draw_scene
    from helmetcam.preview.window import RecordingWindow, import_meshcat
    window = RecordingWindow()
    drawn = draw_scene(import_meshcat().Visualizer(window=window), data)
    assert "inaccessible" in drawn.layers and drawn.counts["inaccessible"] == int((~acc.ok).sum())
    assert window.last("set_object", "/meshcat/inaccessible") is not None
    files = write_report(tmp_path)
    assert tmp_path / "report_accessibility.png" in files
    page = (tmp_path / "report.html").read_text()
    assert "Regions left out for the tool" in page and "gouge" in page


def test_brimmed_helmet_matches_the_exact_region_out_of_reach():
    # the synthetic brimmed shell (helmetcam.shapes_brim, with the synth's concave case) knows the
    # exact region a disc cannot reach without gouging (its meridian-plane test, disc only)
    brim = pytest.importorskip("helmetcam.shapes_brim")
    import trimesh
    sh = brim.BRIM_SHAPES["brodie"]
    r = sh.rim_radius_m * np.sqrt(np.linspace(0, 1, 121)[1:])          # rings, denser outwards
    phi = np.linspace(-np.pi, np.pi, 240, endpoint=False)
    Rr, Ph = np.meshgrid(r, phi, indexing="ij")
    V = np.r_[[[0.0, 0.0, float(sh.height(np.zeros(1))[0])]],
              np.stack([Rr * np.cos(Ph), Rr * np.sin(Ph), sh.height(Rr.ravel()).reshape(Rr.shape)], -1).reshape(-1, 3)]
    k = len(phi)
    ring = lambda i: 1 + i * k + (np.arange(k) % k)                     # noqa: E731
    F = [np.stack([np.zeros(k, int), ring(0), np.roll(ring(0), -1)], 1)]
    for i in range(len(r) - 1):
        a, b = ring(i), ring(i + 1)
        F += [np.stack([a, b, np.roll(b, -1)], 1), np.stack([a, np.roll(b, -1), np.roll(a, -1)], 1)]
    tm = trimesh.Trimesh(V, np.concatenate(F), process=False)
    if tm.face_normals[:, 2].mean() < 0:
        tm.invert()
    s = Surface(np.array(tm.vertices), np.array(tm.faces), np.array(tm.vertex_normals))
    for tilt in (0.0, np.radians(15)):
        acc = A.accessibility(s, TOOL, tilt_min_rad=0.0, tilt_max_rad=tilt)
        truth = sh.inaccessible(s.vertices_m, R, (0.0, tilt), gouge_tol_m=A.GOUGE_TOL_M)
        assert 0.02 < truth.mean() < 0.9
        assert np.mean(acc.ok == ~truth) > 0.97, (tilt, np.mean(acc.ok == ~truth))


def test_the_cells_tilt_grid_is_used():
    from dataclasses import dataclass

    @dataclass
    class TiltedCell:                    # a cell with a tilt range and the robot stage's tilt grid
        tool: object = TOOL
        collision_margin_m: float = 0.005
        tilt_min_rad: float = 0.0
        tilt_max_rad: float = np.radians(10)

        def tool_angles_rad(self):
            return np.arange(12) * (np.pi / 6), True

        def tilt_angles_rad(self):
            return np.radians([0.0, 4.0, 10.0])

    acc = A.cell_accessibility(cylinder_inside(1.0), TiltedCell())
    used = np.unique(acc.tilt_rad[np.isfinite(acc.tilt_rad)])
    assert set(np.round(np.degrees(used), 6)) <= {0.0, 4.0, 10.0} and 4.0 in np.round(np.degrees(used), 6)


def test_report_draws_the_rows_the_robot_left_out(tmp_path):
    # excluded.csv holds the access stage's rows and the robot's: the figure's black points are the
    # robot's only, at their positions (mm in the file, m here)
    from helmetcam.io import TOOLPATH_HEADER
    from helmetcam.preview.report import robot_left_out_m
    assert robot_left_out_m(tmp_path).shape == (0, 3)
    rows = [TOOLPATH_HEADER + ["reason"],
            ["0", "1", "contact", "10", "20", "30", "0", "0", "1", "1", "0", "0", "accessibility (gouge)"],
            ["1", "4", "contact", "-5.5", "2", "7.25", "0", "0", "1", "1", "0", "0", "collision tool_1 vs part"]]
    (tmp_path / "excluded.csv").write_text("\n".join(",".join(r) for r in rows) + "\n")
    np.testing.assert_allclose(robot_left_out_m(tmp_path), [[-5.5e-3, 2e-3, 7.25e-3]])
