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
                     "report_removal.png", "report_stages.png", "report.html"]
    for f in files[:-1]:
        data = f.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    page = (out_dir / "report.html").read_text()
    for n in names[:-1]:
        assert f'src="{n}"' in page
    assert "line width max dev mm" in page and "0.0070" in page  # measured 0.007 mm (chord sag)
    assert "hole fill" in page and "to the fitted surface" in page
    rem = json.loads((out_dir / "report.json").read_text())["removal"]
    assert f"{100 * rem['within_10pct']:.2f}% within +-10% of nominal" in page and "(trajectory)" in page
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
    assert "no removal.ply" in page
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


def test_envelope_keeps_every_bin_extreme():
    from helmetcam.preview.report import envelope
    t = np.linspace(0.0, 10.0, 100_001)
    y = np.c_[np.sin(7 * t) + 0.01 * np.cos(900 * t), t ** 2]
    te, ye = envelope(t, y, n_bins=500)
    assert len(te) == 1000 and np.all(np.diff(te) >= 0)
    assert np.allclose(ye.max(axis=0), y.max(axis=0)) and np.allclose(ye.min(axis=0), y.min(axis=0))
    # every stretch of the series lies within the envelope of its bin
    b = np.minimum((t / 10.0 * 500).astype(int), 499)
    lo, hi = ye[0::2], ye[1::2]
    assert np.all(y >= lo[b] - 1e-12) and np.all(y <= hi[b] + 1e-12)
    short_t, short_y = envelope(t[:50], y[:50], n_bins=500)
    assert short_t is t[:50] or np.array_equal(short_t, t[:50])


def test_face_raster_of_a_plate_with_two_halves():
    from helmetcam.preview.report import face_raster
    n = 60
    x, y = np.meshgrid(np.linspace(0, 59, n), np.linspace(0, 29, n // 2))
    V = np.c_[x.ravel(), y.ravel()]
    idx = np.arange(len(V)).reshape(n // 2, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    F = np.r_[np.c_[a, b, d], np.c_[a, d, c]]
    value = np.where(V[F].mean(axis=1)[:, 0] < 30, 0.5, 1.5)
    img, (x0, x1, y0, y1) = face_raster(V, F, value)
    assert x0 < 1 and x1 > 58 and y0 < 1 and y1 > 28
    cols = np.linspace(x0, x1, img.shape[1] + 1)
    centre = (cols[:-1] + cols[1:]) / 2
    assert np.isfinite(img).mean() > 0.95                  # the plate is filled, holes closed
    left, right = img[:, centre < 28], img[:, centre > 32]
    assert np.nanmax(np.abs(left - 0.5)) < 1e-12 and np.nanmax(np.abs(right - 1.5)) < 1e-12


def test_report_from_memory_matches_the_report_from_files(out_dir, tmp_path):
    import shutil
    from helmetcam.io import read_cloud_ply, read_surface_ply, read_toolpath_csv, read_trajectory_csv
    from helmetcam.preview.report import ReportInputs
    mem = tmp_path / "mem"
    shutil.copytree(out_dir, mem)
    inputs = ReportInputs(toolpath=read_toolpath_csv(out_dir / "toolpath.csv"),
                          trajectory=read_trajectory_csv(out_dir / "trajectory.csv"),
                          surface=read_surface_ply(out_dir / "surface.ply"),
                          hole_fill_m=read_cloud_ply(out_dir / "hole_fill.ply").points_m,
                          robot=fixture.robot_loader(out_dir)(json.loads((out_dir / "report.json").read_text())["cell"]["robot"]))
    for f in mem.glob("*.png"):
        f.unlink()
    names = [f.name for f in write_report(mem, inputs=inputs)]
    assert names == [f.name for f in write_report(out_dir, robot_loader=fixture.robot_loader(out_dir))]
    page_mem, page_files = (mem / "report.html").read_text(), (out_dir / "report.html").read_text()
    strip = lambda p: p.replace(str(mem), "OUT").replace(str(out_dir), "OUT").replace(  # noqa: E731
        f": {mem.name}<", ": OUT<").replace(f": {out_dir.name}<", ": OUT<")
    assert strip(page_mem) == strip(page_files)


def test_plots_drawn_by_the_worker_give_the_same_page_and_files(out_dir, tmp_path):
    # the run's path: the step/line-width, hole-fill and joints plots submitted before the files
    # exist, the rest by write_report into a staging folder, the page naming the final folder
    import shutil
    from helmetcam.io import read_cloud_ply, read_surface_ply, read_toolpath_csv, read_trajectory_csv
    from helmetcam.preview.report import PlotWorker, ReportInputs, RobotLimits, submit_run_plots
    report = json.loads((out_dir / "report.json").read_text())
    robot = fixture.robot_loader(out_dir)(report["cell"]["robot"])
    inputs = ReportInputs(toolpath=read_toolpath_csv(out_dir / "toolpath.csv"),
                          trajectory=read_trajectory_csv(out_dir / "trajectory.csv"),
                          surface=read_surface_ply(out_dir / "surface.ply"),
                          hole_fill_m=read_cloud_ply(out_dir / "hole_fill.ply").points_m, robot=robot)
    here, staged = tmp_path / "here", tmp_path / "staged"
    shutil.copytree(out_dir, here)
    shutil.copytree(out_dir, staged)
    for f in list(here.glob("report*.png")) + list(staged.glob("report*.png")):
        f.unlink()
    files_here = write_report(here, inputs=inputs)
    worker = PlotWorker()
    submit_run_plots(worker, report, inputs, report["cell"]["robot"])
    assert "report_joints.png" in worker and "report_removal.png" not in worker
    files_staged = write_report(staged, inputs=inputs, worker=worker, shown_as=here)
    worker.close()
    assert [f.name for f in files_staged] == [f.name for f in files_here]
    for a, b in zip(files_here[:-1], files_staged[:-1]):
        assert b.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and abs(len(a.read_bytes()) - len(b.read_bytes())) < 0.02 * len(a.read_bytes())
    assert (staged / "report.html").read_text() == (here / "report.html").read_text()
    lim = RobotLimits.of(robot, 6)
    assert RobotLimits.of(lim, 6) is lim and np.array_equal(lim.qd_max_rad_s, robot.qd_max_rad_s)


def _start_in_child(q):
    from helmetcam.preview.report import PlotWorker
    q.put(PlotWorker.start() is None)


def test_no_plot_worker_in_a_daemonic_process():
    # a batch job runs in a daemonic worker process, which may not start one: the report is then drawn in-process
    import multiprocessing
    ctx = multiprocessing.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_start_in_child, args=(q,), daemon=True)
    p.start()
    assert q.get(timeout=120) is True
    p.join(30)


def test_plots_are_drawn_here_when_the_worker_is_gone(out_dir, tmp_path):
    import os
    import shutil
    import signal
    from helmetcam.preview.report import PlotWorker
    here = tmp_path / "here"
    shutil.copytree(out_dir, here)
    worker = PlotWorker()
    worker.submit("report_stages.png", "stages", lambda: (json.loads((out_dir / "report.json").read_text())["stages"],))
    worker.result("report_stages.png")
    for pid in list(worker._pool._processes):            # the plot process dies
        os.kill(pid, signal.SIGKILL)
    files = write_report(here, robot_loader=fixture.robot_loader(out_dir), worker=worker)
    worker.close()
    assert [f.name for f in files][-1] == "report.html" and len(files) == 6
    assert all(f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for f in files[:-1])
