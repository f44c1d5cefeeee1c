"""Report: the measurements behind the plots (against known geometry) and the files written."""

from __future__ import annotations

import json

import numpy as np
import pytest

from helmetcam.errors import InputError
from helmetcam.io import MM
from helmetcam.preview import fixture
from helmetcam.preview.report import (finite_differences, hole_fill_distances, pass_metrics,
                                      point_polyline_distance, write_report)
from helmetcam.types import Surface


def test_point_polyline_distance_and_end_flags():
    line = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]])
    pts = np.array([[0.5, 0.3, 0], [1.5, 0, -0.2], [-1, 0, 0], [1.9, 0.5, 0], [3, 0, 0.0]])
    d, at_end = point_polyline_distance(pts, line, block=2)
    assert np.allclose(d, [0.3, 0.2, 1.0, 0.5, 1.0])
    assert at_end.tolist() == [False, False, True, False, True]


def test_pass_metrics_on_known_circles():
    tp = fixture.fixture_toolpath(step_mm=2.0, line_width_mm=5.0)
    m = pass_metrics(tp, 5 * MM)
    assert m.neighbour[0] == 1 and m.neighbour[1] in (0, 2) and m.neighbour[2] == 1
    steps = np.concatenate(m.steps) / MM
    assert np.abs(steps - 2.0).max() < 1e-5  # chords of exactly 2 mm (CSV rounding aside)
    w = np.concatenate(m.widths) / MM
    w = w[np.isfinite(w)]
    assert len(w) > 100
    # spacing of the circles is a 5 mm chord; the neighbour polyline's chords sag < 0.01 mm
    assert abs(np.mean(w) - 5.0) < 0.01 and np.abs(w - 5.0).max() < 0.01


def test_pass_on_another_shard_is_not_a_neighbour():
    tp = fixture.fixture_toolpath(line_width_mm=5.0)
    far = tp.positions_m.copy()
    far[tp.pass_index == 2] += [0, 0, 0.05]  # pass 2 moved 50 mm away
    from helmetcam.types import ToolPath
    moved = ToolPath(far, tp.normals, tp.feeds, tp.pass_index, tp.kind)
    m = pass_metrics(moved, 5 * MM)
    assert m.neighbour[2] == -1 and np.isnan(m.widths[2]).all()


def test_hole_fill_distance_to_a_plane_mesh_and_to_the_cloud():
    g = np.linspace(-0.05, 0.05, 11)
    X, Y = np.meshgrid(g, g)
    v = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    faces = []
    for i in range(10):
        for j in range(10):
            a = i * 11 + j
            faces += [[a, a + 1, a + 12], [a, a + 12, a + 11]]
    surf = Surface(v, np.array(faces), np.tile([0, 0, 1.0], (len(v), 1)))
    rng = np.random.default_rng(0)
    fill = np.c_[rng.uniform(-0.02, 0.02, (50, 2)), rng.uniform(-1e-3, 1e-3, 50)]
    d = hole_fill_distances(fill, surface=surf)
    assert np.allclose(d, fill[:, 2], atol=1e-6)  # signed, + on the normals' side
    cloud = np.concatenate([np.c_[rng.uniform(-0.05, 0.05, (3000, 2)), np.zeros(3000)], fill])
    d2 = hole_fill_distances(fill, cloud_m=cloud)
    assert np.allclose(np.abs(d2), np.abs(fill[:, 2]), atol=1e-9)


def test_finite_differences_of_a_parabola():
    t = np.r_[0.0, np.cumsum(np.random.default_rng(2).uniform(0.01, 0.1, 40))]
    t = np.r_[t[:10], t[9], t[10:]]  # a repeated stamp is merged
    q = np.stack([t ** 2, 3 * t], 1)
    tv, v, ta, a = finite_differences(t, q)
    assert np.allclose(v[:, 0], 2 * tv) and np.allclose(v[:, 1], 3)
    assert np.allclose(a[:, 0], 2) and np.allclose(a[:, 1], 0, atol=1e-9)


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    return fixture.make_output(tmp_path_factory.mktemp("report") / "out")


def test_write_report_writes_the_plots_and_the_page(out_dir):
    files = write_report(out_dir, robot_loader=fixture.robot_loader(out_dir))
    names = [f.name for f in files]
    assert names == ["report_step_linewidth.png", "report_hole_fill.png", "report_joints.png",
                     "report_stages.png", "report.html"]
    for f in files[:-1]:
        data = f.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    page = (out_dir / "report.html").read_text()
    for n in names[:-1]:
        assert f'src="{n}"' in page
    assert "line width max dev mm" in page and "0.0070" in page  # measured 0.007 mm (chord sag)
    assert "hole fill" in page and "to the fitted surface" in page
    assert "Not plotted" not in page
    assert not list(out_dir.glob(".*"))  # atomic writes leave no temporary files


def test_report_of_a_partial_folder_says_what_is_not_plotted(out_dir, tmp_path):
    import shutil
    part = tmp_path / "plan_only"
    part.mkdir()
    shutil.copy(out_dir / "toolpath.csv", part)
    report = json.loads((out_dir / "report.json").read_text())
    del report["stages"]
    (part / "report.json").write_text(json.dumps(report))
    files = write_report(part)
    assert [f.name for f in files] == ["report_step_linewidth.png", "report.html"]
    page = (part / "report.html").read_text()
    assert "no trajectory.csv" in page and "no hole_fill.ply" in page and "no stages" in page
    with pytest.raises(InputError, match="no such folder"):
        write_report(tmp_path / "absent")


def test_real_robot_limits_are_used_when_installed():
    models = pytest.importorskip("helmetcam.robot.models")
    from helmetcam.preview.report import robot_limits
    try:
        robot = models.load_robot("kuka_kr16_2")
    except InputError as exc:
        pytest.skip(f"kuka_kr16_2 not installed: {exc}")
    lim = robot_limits(robot, 6)
    assert all(np.isfinite(lim[k]).all() for k in lim)
    assert np.allclose(lim["qd_max"], np.radians([156, 156, 156, 330, 330, 615]))


def test_background_report_draws_the_page_and_yields_to_a_newer_run(out_dir, tmp_path):
    import shutil
    from helmetcam.preview import report as R
    copy = tmp_path / "bg"
    shutil.copytree(out_dir, copy, ignore=shutil.ignore_patterns("report*.png", "report.html"))
    proc = R.start_background(copy)
    assert proc.wait(timeout=300) == 0
    assert (copy / "report.html").is_file() and (copy / "report_stages.png").is_file()
    for f in ["report.html", *[p.name for p in copy.glob("report_*.png")]]:
        (copy / f).unlink()
    # started for another report.json (a newer run wrote its own): nothing is written
    assert R._main([str(copy), "0" * 64]) == 1
    assert not (copy / "report.html").exists() and not list(copy.glob("report_*.png"))
