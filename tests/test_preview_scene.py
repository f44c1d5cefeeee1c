"""Preview scene: the meshcat command stream (objects, transforms, camera, animation) without a
browser, missing outputs, the static page's content, and the live server on a busy port."""

from __future__ import annotations

import base64
import json
import socket
import urllib.request

import numpy as np
import pytest

from helmetcam.errors import InputError
from helmetcam.io import read_cloud_ply, read_toolpath_csv, read_trajectory_csv
from helmetcam.preview import fixture
from helmetcam.preview.scene import LINE_LIFT_M, PASS_COLORS, _hex, draw_scene, load_output, pass_color


def _positions(cmd: dict) -> np.ndarray:
    """(N, 3) float32 vertex positions of a recorded set_object command."""
    arr = cmd["object"]["geometries"][0]["data"]["attributes"]["position"]["array"]
    return np.frombuffer(arr.data, np.float32).reshape(-1, 3)


def _matrix(cmd: dict) -> np.ndarray:
    return np.array(cmd["matrix"], np.float64).reshape(4, 4).T


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    return fixture.make_output(tmp_path_factory.mktemp("preview") / "out")


@pytest.fixture(scope="module")
def recorded(out_dir):
    from helmetcam.preview.window import import_meshcat
    meshcat = import_meshcat()
    from helmetcam.preview.window import RecordingWindow
    window = RecordingWindow()
    vis = meshcat.Visualizer(window=window)
    summary = draw_scene(vis, load_output(out_dir), robot_loader=fixture.robot_loader(out_dir))
    return window, summary


def _transform(T, p):
    return p @ T[:3, :3].T + T[:3, 3]


def test_every_layer_is_drawn_in_the_robot_base_frame(out_dir, recorded):
    window, s = recorded
    assert s.frame == "robot base"
    assert set(s.layers) == {"scan_raw", "cloud_repaired", "removed", "hole_fill", "surface", "removal", "passes",
                             "contact_frames", "transitions", "workpiece", "robot_base", "table", "robot"}
    assert s.missing == {}
    T = fixture.T_BASE_SCAN
    # hole-fill points: the file's points moved by T_base_scan (float32 in the stream)
    fill = read_cloud_ply(out_dir / "hole_fill.ply").points_m
    got = _positions(window.last("set_object", "/meshcat/hole_fill"))
    assert got.shape == fill.shape
    assert np.abs(got - _transform(T, fill)).max() < 1e-6
    # the workpiece triad sits at T_base_scan
    assert np.allclose(_matrix(window.last("set_transform", "/meshcat/workpiece")), T)


def test_removal_layer_is_the_surface_coloured_by_depth_and_hidden_at_start(out_dir, recorded):
    from helmetcam.preview.scene import removal_colors
    from helmetcam.removal.run import read_removal_ply
    window, s = recorded
    V, F, depth, ratio = read_removal_ply(out_dir / "removal.ply")
    cmd = window.last("set_object", "/meshcat/removal")
    got = _positions(cmd)
    assert np.abs(got - _transform(fixture.T_BASE_SCAN, V)).max() < 1e-6
    col = cmd["object"]["geometries"][0]["data"]["attributes"]["color"]["array"]
    rgb = np.frombuffer(col.data, np.float32).reshape(-1, 3)
    assert np.abs(rgb * 255 - removal_colors(ratio)).max() < 0.01
    assert ratio.max() > 0.9 and (ratio == 0).any()     # three passes ground a band of the hemisphere
    assert removal_colors(np.array([0.0, 1.0, 2.0])).tolist() == [[40, 60, 220], [245, 245, 245], [220, 20, 20]]
    vis = [c for c in window.commands if c.get("type") == "set_property" and c.get("path") == "/meshcat/removal"]
    assert vis and vis[-1]["value"] is False


def test_passes_are_one_line_each_in_their_colour_and_transitions_separate(out_dir, recorded):
    window, s = recorded
    tp = read_toolpath_csv(out_dir / "toolpath.csv").transformed(fixture.T_BASE_SCAN, "base")
    assert s.counts["passes"] == tp.n_passes == 3
    for p, idx in enumerate(tp.contact_passes()):
        cmd = window.last("set_object", f"/meshcat/passes/pass_{p:03d}")
        assert cmd["object"]["object"]["type"] == "Line"
        assert cmd["object"]["materials"][0]["color"] == _hex(pass_color(p))
        want = tp.positions_m[idx] + LINE_LIFT_M * tp.normals[idx]
        assert np.abs(_positions(cmd) - want).max() < 1e-6
    assert len({pass_color(p) for p in range(len(PASS_COLORS))}) == len(PASS_COLORS)
    # transitions: 2 passes joined by 3 transition rows each -> 4 moves per change
    tr = window.last("set_object", "/meshcat/transitions")
    assert tr["object"]["object"]["type"] == "LineSegments"
    assert s.counts["transitions"] == 8 and len(_positions(tr)) == 16
    # contact frames: triads (3 segments) at contact points, hidden until toggled on
    cf = window.last("set_object", "/meshcat/contact_frames")
    assert len(_positions(cf)) == 6 * s.counts["contact_frames"]
    vis_cmd = window.last("set_property", "/meshcat/contact_frames")
    assert vis_cmd["property"] == "visible" and vis_cmd["value"] is False


def test_camera_frames_the_part(out_dir, recorded):
    window, s = recorded
    data = load_output(out_dir)
    v = data.surface.vertices_m
    centre = (v.min(0) + v.max(0)) / 2
    root = _matrix(window.last("set_transform", "/meshcat"))
    assert np.allclose(root[:3, 3], -centre, atol=1e-9)  # the part's centre at the orbit centre
    pos = window.last("set_property", "/Cameras/default/rotated/<object>")
    assert pos["property"] == "position"
    dist = np.linalg.norm(pos["value"])
    radius = np.linalg.norm(v.max(0) - v.min(0)) / 2
    assert 1.2 * radius < dist < 3 * radius  # close enough that the part fills the view


def test_robot_is_animated_in_real_time_and_the_tcp_follows_the_path(out_dir, recorded):
    window, s = recorded
    a = s.animation
    traj = read_trajectory_csv(out_dir / "trajectory.csv")
    assert a["duration_s"] == pytest.approx(traj.t_s[-1] - traj.t_s[0])
    assert a["tcp_path_error_mm"] < 1e-3
    cmd = [c for c in window.commands if c["type"] == "set_animation"][-1]
    assert cmd["options"]["play"] is False
    anims = {x["path"]: x["clip"] for x in cmd["animations"]}
    assert "/meshcat/robot/tool" in anims
    assert sum(p.startswith("/meshcat/robot/visuals/") for p in anims) == a["n_geometries"] == 7
    clip = anims["/meshcat/robot/tool"]
    keys = {t["name"]: t["keys"] for t in clip["tracks"]}
    # key times are frames of the clip's fps: the last key is the end of the motion
    assert keys[".position"][-1]["time"] / clip["fps"] == pytest.approx(a["duration_s"], abs=1e-6)
    assert len(keys[".position"]) == a["n_keys"]
    # the tool at each key = flange pose of the interpolated joints; at t = 0 it is row 0's TCP
    robot = fixture.robot_loader(out_dir)("gantry")
    T0 = robot.fk(traj.q_rad[0])[0]
    assert np.allclose(keys[".position"][0]["value"], T0[:3, 3], atol=1e-9)
    tp = read_toolpath_csv(out_dir / "toolpath.csv").transformed(fixture.T_BASE_SCAN, "base")
    tcp0 = (T0 @ fixture.T_FLANGE_TCP)[:3, 3]
    assert np.linalg.norm(tcp0 - tp.positions_m[0]) < 1e-6


def test_robot_from_robots_folder_matches_its_fk():
    """With a real robot model the flange node follows RobotModel.fk (skipped until it exists)."""
    models = pytest.importorskip("helmetcam.robot.models")
    from helmetcam.preview.window import import_meshcat
    meshcat = import_meshcat()
    from helmetcam.io import TrajectoryTable
    from helmetcam.preview.robotviz import add_robot
    from helmetcam.preview.window import RecordingWindow
    try:
        robot = models.load_robot("kuka_kr16_2")
    except InputError as exc:
        pytest.skip(f"kuka_kr16_2 not installed: {exc}")
    t = np.linspace(0, 2, 21)
    q = robot.q_home_rad + 0.2 * np.sin(t)[:, None]
    traj = TrajectoryTable(t, np.zeros(21, np.int32), np.arange(21), np.zeros(21, np.int8), q)
    window = RecordingWindow()
    info = add_robot(meshcat.Visualizer(window=window), robot, traj, np.eye(4))
    assert info["n_keys"] == 61 and info["n_geometries"] >= 6
    anim = [c for c in window.commands if c["type"] == "set_animation"][-1]["animations"]
    tool = {x["path"]: x["clip"] for x in anim}["/meshcat/robot/tool"]
    pos = {tr["name"]: tr["keys"] for tr in tool["tracks"]}[".position"]
    k = 30  # t = 1 s: exactly row 10
    assert np.allclose(pos[k]["value"], robot.fk(q[10])[0][:3, 3], atol=1e-9)


def test_folder_with_only_the_repair_shows_what_exists_and_names_what_is_missing(tmp_path, out_dir):
    import shutil
    part = tmp_path / "repair_only"
    part.mkdir()
    for name in ("cloud_repaired.ply", "hole_fill.ply", "removed.ply"):
        shutil.copy(out_dir / name, part / name)
    from helmetcam.preview.html import write_static_html
    info = write_static_html(part, tmp_path / "p.html")
    assert {"cloud_repaired", "hole_fill", "removed"} <= set(info["layers"])
    assert info["frame"] == "scan"
    for layer, hint in (("surface", "surface.ply"), ("passes", "toolpath.csv"), ("robot", "trajectory.csv"),
                        ("workpiece", "T_base_scan")):
        assert hint in info["missing"][layer]
    page = (tmp_path / "p.html").read_text()
    assert "missing:" in page and "surface.ply" in page


def test_nothing_to_draw_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="no such folder"):
        load_output(tmp_path / "absent")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(InputError, match="nothing to preview"):
        load_output(tmp_path)


def test_static_page_is_self_contained_and_replays_the_scene(out_dir, tmp_path):
    import umsgpack
    from helmetcam.preview.html import write_static_html
    page_p = tmp_path / "preview.html"
    info = write_static_html(out_dir, page_p, robot_loader=fixture.robot_loader(out_dir))
    page = page_p.read_text()
    assert info["bytes"] == len(page.encode())
    assert "MeshCat.Viewer" in page and "<script src" not in page and "<link" not in page
    body = page.split("var helmetcamScene = [", 1)[1].split("];", 1)[0]
    cmds = [umsgpack.unpackb(base64.b64decode(b.strip().strip('"'))) for b in body.split(",") if b.strip()]
    kinds = [c["type"] for c in cmds]
    assert kinds.count("set_animation") == 1
    paths = {c["path"] for c in cmds if c["type"] == "set_object"}
    for layer in ("scan_raw", "removed", "hole_fill", "surface", "transitions", "table", "workpiece"):
        assert f"/meshcat/{layer}/<object>" in paths or f"/meshcat/{layer}" in paths
    assert sum(p.startswith("/meshcat/passes/") for p in paths) == 3


def test_no_robot_flag_leaves_the_robot_out(out_dir, tmp_path):
    from helmetcam.preview.html import write_static_html
    info = write_static_html(out_dir, tmp_path / "p.html", include_robot=False)
    assert "robot" not in info["layers"] and "no-robot" in info["missing"]["robot"]
    assert info["animation"] == {}


def test_unknown_robot_is_reported_missing_not_fatal(out_dir, tmp_path):
    from helmetcam.preview.html import write_static_html

    def loader(name):
        raise InputError(f"unknown robot {name!r}; installed: none")

    info = write_static_html(out_dir, tmp_path / "p.html", robot_loader=loader)
    assert "robot" not in info["layers"] and "unknown robot" in info["missing"]["robot"]
    assert "passes" in info["layers"]


def test_serve_on_a_busy_port_picks_another_and_says_so(out_dir, capsys):
    from helmetcam.preview.scene import serve, stop_server
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        info = serve(out_dir, port=port, include_robot=False, block=False)
        try:
            assert info["port"] != port and info["port_asked"] == port
            assert f"port {port} is busy" in info["port_note"]
            assert info["url"].startswith(f"http://127.0.0.1:{info['port']}/")
            page = urllib.request.urlopen(info["url"], timeout=10).read().decode()
            assert "main.min.js" in page
            assert "passes" in info["layers"]
        finally:
            stop_server(info)
    err = capsys.readouterr().err
    assert f"port {port} is busy" in err and info["url"] in err
    json.dumps(info)  # the summary is plain JSON for --json


def test_cli_preview_html_draws_the_robot_from_a_robot_folder(out_dir, tmp_path, monkeypatch, capsys):
    """`helmetcam preview OUT --html FILE --json`, the robot found through HELMETCAM_ROBOTS."""
    pytest.importorskip("helmetcam.robot.models")
    from helmetcam.cli import main
    monkeypatch.setenv("HELMETCAM_ROBOTS", str(out_dir.parent))  # fixture.make_output wrote gantry/ there
    page = tmp_path / "preview.html"
    assert main(["preview", str(out_dir), "--html", str(page), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert "robot" in info["layers"] and info["animation"]["tcp_path_error_mm"] < 1e-3
    assert page.stat().st_size == info["bytes"] > 1_000_000  # the viewer script is inside
    assert main(["preview", str(tmp_path / "absent"), "--html", str(tmp_path / "x.html")]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert not (tmp_path / "x.html").exists()


def test_key_times_are_real_time_and_capped():
    from helmetcam.preview.robotviz import interpolate_q, key_times
    t = np.array([0.0, 0.5, 0.5, 2.0])
    k = key_times(t, 30.0, 1000)
    assert k[0] == 0 and k[-1] == 2.0 and np.allclose(np.diff(k), 1 / 30)
    long = key_times(np.array([0.0, 100.0]), 30.0, 500)
    assert len(long) == 500 and long[-1] == 100.0
    q = np.array([[0.0], [1.0], [5.0], [4.0]])  # a repeated stamp keeps its first row
    assert np.allclose(interpolate_q(t, q, np.array([0.25, 0.5, 1.25])), [[0.5], [1.0], [2.5]])
