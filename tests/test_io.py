"""File edges: units, loaders, the CSV contract, atomic outputs."""

import numpy as np
import pytest

from helmetcam.errors import InputError
from helmetcam.io import (MM, TOOLPATH_HEADER, decide_units, load_scan, ply_bytes, read_toolpath_csv,
                          read_trajectory_csv, staged_output, toolpath_csv_text, trajectory_csv_text)
from helmetcam.types import CONTACT, TRANSITION, JointTrajectory, ToolPath


def _toolpath(n=7):
    t = np.linspace(0, 1, n)
    pos = np.stack([t * 0.01, np.zeros(n), 0.1 + 0 * t], 1)
    nrm = np.tile([0, 0, 1.0], (n, 1))
    feed = np.tile([1.0, 0, 0], (n, 1))
    pi = np.array([0, 0, 0, 1, 1, 1, 1][:n])
    kind = np.array([CONTACT, CONTACT, CONTACT, TRANSITION, TRANSITION, CONTACT, CONTACT][:n])
    return ToolPath(pos, nrm, feed, pi, kind, 0.02)


def test_units_auto_decides_from_extent():
    assert decide_units(0.3, "auto")[0] == "m"
    assert decide_units(300.0, "auto")[0] == "mm"
    assert decide_units(0.3, "mm") == ("mm", "given")
    with pytest.raises(InputError):
        decide_units(1.0, "inch")


def test_ply_roundtrip_in_millimetres(tmp_path, rng):
    pts = rng.uniform(-0.1, 0.1, (500, 3))
    (tmp_path / "a.ply").write_bytes(ply_bytes(pts))
    scan = load_scan(tmp_path / "a.ply", units="auto")
    assert scan.units == "mm"
    np.testing.assert_allclose(scan.cloud.points_m, pts, atol=1e-12)


def test_xyz_and_mesh_inputs(tmp_path, rng):
    pts = rng.uniform(0, 0.2, (300, 3))
    np.savetxt(tmp_path / "a.xyz", pts)  # metres
    s = load_scan(tmp_path / "a.xyz", units="auto")
    assert s.units == "m"
    np.testing.assert_allclose(s.cloud.points_m, pts)
    import trimesh
    box = trimesh.creation.icosphere(subdivisions=3, radius=50.0)  # mm
    box.export(tmp_path / "s.stl")
    v = load_scan(tmp_path / "s.stl", units="auto", mesh_points="vertices")
    assert v.source == "mesh vertices" and v.mesh is not None
    np.testing.assert_allclose(np.linalg.norm(v.cloud.points_m, axis=1), 0.05, atol=1e-6)
    smp = load_scan(tmp_path / "s.stl", units="mm", mesh_points="sample", sample_count=2000)
    assert smp.source == "mesh samples" and len(smp.cloud) == 2000


@pytest.mark.parametrize("content,match", [
    (b"", "empty"),
    (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\n1\n", "cannot read"),
    (b"\x00\x01garbage", "cannot read"),
])
def test_bad_files_are_one_line_input_errors(tmp_path, content, match):
    p = tmp_path / "bad.ply"
    p.write_bytes(content)
    with pytest.raises(InputError, match=match) as e:
        load_scan(p)
    assert "\n" not in str(e.value)


def test_nan_missing_few_points_and_wrong_suffix(tmp_path):
    p = tmp_path / "n.xyz"
    p.write_text("0 0 0\n1 nan 0\n" * 100)
    with pytest.raises(InputError, match="NaN"):
        load_scan(p)
    with pytest.raises(InputError, match="no such file"):
        load_scan(tmp_path / "missing.ply")
    q = tmp_path / "few.xyz"
    q.write_text("0 0 0\n1 1 1\n")
    with pytest.raises(InputError, match="only 2 points"):
        load_scan(q)
    r = tmp_path / "a.docx"
    r.write_text("x")
    with pytest.raises(InputError, match="unsupported"):
        load_scan(r)


def test_toolpath_csv_contract_roundtrip(tmp_path):
    tp = _toolpath()
    text = toolpath_csv_text(tp)
    lines = text.splitlines()
    assert lines[0] == ",".join(TOOLPATH_HEADER)
    assert lines[4].split(",")[:3] == ["1", "0", "transition"]
    assert lines[1].split(",")[3] == "0.000000"  # x in mm
    (tmp_path / "toolpath.csv").write_text(text)
    back = read_toolpath_csv(tmp_path / "toolpath.csv")
    np.testing.assert_allclose(back.positions_m, tp.positions_m, atol=1e-9)
    np.testing.assert_array_equal(back.kind, tp.kind)
    np.testing.assert_array_equal(back.pass_index, tp.pass_index)


def test_trajectory_csv_contract(tmp_path):
    tp = _toolpath()
    n = len(tp)
    traj = JointTrajectory(np.linspace(0, 3, n), np.zeros((n, 6)) + 0.1, tp.pass_index, tp.kind,
                           tuple(f"a{i}" for i in range(1, 7)), "kuka_kr16_2", np.full(n, 0.02), np.zeros(n))
    text = trajectory_csv_text(traj)
    assert text.splitlines()[0] == "t_s,pass,index,kind,q1_rad,q2_rad,q3_rad,q4_rad,q5_rad,q6_rad"
    (tmp_path / "trajectory.csv").write_text(text)
    back = read_trajectory_csv(tmp_path / "trajectory.csv")
    np.testing.assert_allclose(back.q_rad, 0.1)
    np.testing.assert_array_equal(back.index, tp.index_in_pass())


def test_staged_output_writes_all_or_nothing(tmp_path):
    out = tmp_path / "OUT"
    with staged_output(out) as tmp:
        (tmp / "a.txt").write_text("first")
    assert (out / "a.txt").read_text() == "first"
    with pytest.raises(RuntimeError):
        with staged_output(out) as tmp:
            (tmp / "a.txt").write_text("second")
            (tmp / "b.txt").write_text("half")
            raise RuntimeError("stage failed")
    assert (out / "a.txt").read_text() == "first"
    assert not (out / "b.txt").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["OUT"]  # no temporary folder left


def test_units_constant():
    assert MM == 1e-3


def test_surface_ply_roundtrip(tmp_path):
    from helmetcam.io import read_surface_ply, write_surface_ply
    from helmetcam.shapes import true_surface
    from helmetcam.types import Surface
    import trimesh
    v, f = true_surface("hemisphere").mesh(10, 36)
    m = trimesh.Trimesh(v, f, process=False)
    s = Surface(v, f, m.vertex_normals)
    write_surface_ply(tmp_path / "surface.ply", s)
    back = read_surface_ply(tmp_path / "surface.ply")
    np.testing.assert_allclose(back.vertices_m, v, atol=1e-12)
    np.testing.assert_array_equal(back.faces, f)


def test_staged_output_removes_stale_entries_only_inside_the_folder(tmp_path):
    from helmetcam.io import atomic_write_text, staged_output
    out = tmp_path / "OUT"
    (out / "programs" / "kuka_krl").mkdir(parents=True)
    (out / "programs" / "kuka_krl" / "a.src").write_text("x")
    (out / "trajectory.csv").write_text("x")
    (tmp_path / "beside.txt").write_text("keep")
    with staged_output(out, remove=("programs", "trajectory.csv", "not_there.png")) as tmp:
        atomic_write_text(tmp / "toolpath.csv", "new")
    assert not (out / "programs").exists() and not (out / "trajectory.csv").exists()
    assert (out / "toolpath.csv").read_text() == "new"
    for bad in ("../beside.txt", str(tmp_path / "beside.txt")):
        with pytest.raises(ValueError):
            with staged_output(out, remove=(bad,)):
                pass
    assert (tmp_path / "beside.txt").read_text() == "keep"


# ----------------------------------------------------------------------------- E57
def _quat_wxyz(axis, angle_rad):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.r_[np.cos(angle_rad / 2), np.sin(angle_rad / 2) * axis]


def _rot(axis, angle_rad):
    from scipy.spatial.transform import Rotation
    return Rotation.from_rotvec(np.asarray(axis, float) / np.linalg.norm(axis) * angle_rad).as_matrix()


def _write_fields_scan(path, fields: dict):
    """One scan with exactly the given point fields (float64 or uint8), written with libe57's
    own nodes: pye57's writer always writes cartesianX/Y/Z, this lets a test leave them out."""
    import pye57
    from pye57 import libe57
    e57 = pye57.E57(str(path), mode="w")
    imf = e57.image_file
    scan = libe57.StructureNode(imf)
    scan.set("guid", libe57.StringNode(imf, "{00000000-0000-0000-0000-000000000001}"))
    proto = libe57.StructureNode(imf)
    for name, v in fields.items():
        if v.dtype == np.uint8:
            proto.set(name, libe57.IntegerNode(imf, 0, 0, 255))
        else:
            proto.set(name, libe57.FloatNode(imf, float(v.min(initial=0)), libe57.E57_DOUBLE,
                                                    float(v.min(initial=0)), float(v.max(initial=0))))
    points = libe57.CompressedVectorNode(imf, proto, libe57.VectorNode(imf, True))
    scan.set("points", points)
    e57.data3d.append(scan)
    n = len(next(iter(fields.values())))
    if n:
        arrays, buffers = e57.make_buffers(list(fields), n)
        for name, v in fields.items():
            arrays[name][:] = v
        writer = points.writer(buffers)
        writer.write(n)
        writer.close()
    e57.close()


def test_e57_scans_merged_in_the_file_frame_with_intensity_and_colour(tmp_path, rng):
    """Two scans with different poses: every point lands at R p + t of its own scan's pose (file
    frame, metres), intensity scaled by each scan's limits and colour kept row for row."""
    import pye57
    n1, n2 = 300, 200
    p1 = rng.uniform(-0.1, 0.1, (n1, 3))
    p2 = rng.uniform(-0.1, 0.1, (n2, 3))
    q1, t1 = _quat_wxyz([0, 0, 1], np.pi / 2), np.array([0.5, 0.0, 0.2])
    q2, t2 = _quat_wxyz([1, 1, 0], -0.7), np.array([-0.3, 0.4, 0.1])
    col1 = rng.integers(0, 256, (n1, 3)).astype(np.uint8)
    col2 = rng.integers(0, 256, (n2, 3)).astype(np.uint8)
    i1 = rng.uniform(10, 20, n1).astype(np.float32)
    i2 = rng.uniform(0, 4000, n2).astype(np.float32)
    path = tmp_path / "two.e57"
    w = pye57.E57(str(path), mode="w")
    for p, q, t, c, it in ((p1, q1, t1, col1, i1), (p2, q2, t2, col2, i2)):
        w.write_scan_raw({"cartesianX": p[:, 0], "cartesianY": p[:, 1], "cartesianZ": p[:, 2], "intensity": it,
                          "colorRed": c[:, 0], "colorGreen": c[:, 1], "colorBlue": c[:, 2]},
                         rotation=q, translation=t)
    w.close()
    s = load_scan(path)
    assert s.units == "m" and "E57" in s.units_reason and s.n_scans == 2
    assert "2 scans merged" in s.source and "intensity" in s.source and "colour" in s.source
    expect = np.r_[p1 @ _rot([0, 0, 1], np.pi / 2).T + t1, p2 @ _rot([1, 1, 0], -0.7).T + t2]
    # pye57 stores coordinates as 32-bit floats: agreement to a few micrometres
    np.testing.assert_allclose(s.cloud.points_m, expect, atol=2e-6)
    np.testing.assert_array_equal(s.colors, np.r_[col1, col2])
    scaled = np.r_[(i1 - i1.min()) / (i1.max() - i1.min()), (i2 - i2.min()) / (i2.max() - i2.min())]
    np.testing.assert_allclose(s.intensity, scaled, atol=1e-5)
    assert s.intensity.dtype == np.float32 and s.colors.dtype == np.uint8
    # read as millimetres when told: same points x 1e-3
    np.testing.assert_allclose(load_scan(path, units="mm").cloud.points_m, expect * MM, atol=2e-9)


def test_e57_attributes_kept_only_when_every_scan_has_them(tmp_path, rng):
    import pye57
    path = tmp_path / "mixed.e57"
    w = pye57.E57(str(path), mode="w")
    for k in range(2):
        p = rng.uniform(0, 0.2, (150, 3))
        d = {"cartesianX": p[:, 0], "cartesianY": p[:, 1], "cartesianZ": p[:, 2]}
        if k == 0:
            d["intensity"] = rng.uniform(0, 1, 150).astype(np.float32)
        w.write_scan_raw(d)
    w.close()
    s = load_scan(path)
    assert len(s.cloud) == 300 and s.intensity is None and s.colors is None
    assert s.source == "E57 points (2 scans merged)"


def test_e57_spherical_scan_is_converted(tmp_path, rng):
    n = 400
    r = rng.uniform(0.5, 1.5, n)
    az = rng.uniform(-np.pi, np.pi, n)
    el = rng.uniform(-0.6, 0.6, n)
    path = tmp_path / "sph.e57"
    _write_fields_scan(path, {"sphericalRange": r, "sphericalAzimuth": az, "sphericalElevation": el})
    s = load_scan(path)
    expect = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], 1)
    np.testing.assert_allclose(s.cloud.points_m, expect, atol=1e-9)


@pytest.mark.parametrize("case,match", [
    ("no_scans", "no scans"),
    ("no_coordinates", "no Cartesian"),
    ("empty_scan", "no points"),
    ("garbage", "cannot read"),
])
def test_bad_e57_is_a_one_line_input_error(tmp_path, rng, case, match):
    import pye57
    path = tmp_path / "bad.e57"
    if case == "no_scans":
        pye57.E57(str(path), mode="w").close()
    elif case == "no_coordinates":
        _write_fields_scan(path, {"intensity": rng.uniform(0, 1, 50),
                                  "colorRed": np.full(50, 7, np.uint8)})
    elif case == "empty_scan":
        _write_fields_scan(path, {"cartesianX": np.zeros(0), "cartesianY": np.zeros(0),
                                  "cartesianZ": np.zeros(0)})
    else:
        path.write_bytes(b"ASTM-E57" + bytes(2000))
    with pytest.raises(InputError, match=match) as info:
        load_scan(path)
    assert "\n" not in str(info.value)


def test_bad_e57_on_the_command_line_exits_2_and_writes_nothing(tmp_path, capsys):
    from helmetcam.cli import main
    import pye57
    bad = tmp_path / "empty.e57"
    pye57.E57(str(bad), mode="w").close()
    out = tmp_path / "out"
    assert main(["repair", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "no scans" in err[-1] and err[-1].startswith("helmetcam: error:")
    assert not out.exists()


def test_e57_points_flagged_invalid_are_dropped(tmp_path, rng):
    import pye57
    p = rng.uniform(-0.1, 0.1, (400, 3))
    invalid = (rng.random(400) < 0.25).astype(np.int8)
    path = tmp_path / "inv.e57"
    w = pye57.E57(str(path), mode="w")
    w.write_scan_raw({"cartesianX": p[:, 0], "cartesianY": p[:, 1], "cartesianZ": p[:, 2],
                      "cartesianInvalidState": invalid})
    w.close()
    s = load_scan(path)
    np.testing.assert_allclose(s.cloud.points_m, p[invalid == 0], atol=2e-6)


def test_as_written_is_what_the_csv_files_read_back(tmp_path, rng):
    # the run renders its programs from these; `helmetcam post OUT` from the files: bit for bit the same numbers
    from helmetcam.io import as_written_toolpath, as_written_trajectory
    tp = _toolpath()
    n = len(tp)
    tp = ToolPath(tp.positions_m + rng.normal(0, 1e-3, (n, 3)), tp.normals, tp.feeds, tp.pass_index, tp.kind)
    traj = JointTrajectory(np.sort(rng.uniform(0, 30, n)), rng.uniform(-3, 3, (n, 6)), tp.pass_index, tp.kind,
                           tuple(f"a{i}" for i in range(1, 7)), "kuka_kr16_2", np.full(n, 0.02), np.zeros(n))
    (tmp_path / "toolpath.csv").write_text(toolpath_csv_text(tp))
    (tmp_path / "trajectory.csv").write_text(trajectory_csv_text(traj))
    back_tp, back_tr = read_toolpath_csv(tmp_path / "toolpath.csv"), read_trajectory_csv(tmp_path / "trajectory.csv")
    w_tp, w_tr = as_written_toolpath(tp), as_written_trajectory(traj)
    for a, b in ((w_tp.positions_m, back_tp.positions_m), (w_tp.normals, back_tp.normals),
                 (w_tp.feeds, back_tp.feeds), (w_tr.q_rad, back_tr.q_rad), (w_tr.t_s, back_tr.t_s)):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(w_tr.q_rad, traj.q_rad)          # (the digits the files drop are gone)
