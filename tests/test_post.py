"""Post-processors: golden files per brand, the contract of every registered post, names, splitting, bad input.

Regenerate the golden files after an intended change with
``HELMETCAM_REGEN_GOLDEN=1 .venv/bin/python -m pytest tests/test_post.py`` and review the diff.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

from helmetcam.errors import InputError
from postprocessors.base import PostJob, blend_radii_m, euler_zyx_deg, quat_wxyz, rot_from_euler_zyx_deg, rotvec
from postprocessors.examples import example_job
from postprocessors.registry import available, describe_all, load

GOLDEN = Path(__file__).parent / "golden" / "post"
BUILTIN = ("kuka_krl", "abb_rapid", "ur_script")


def _golden_case(name: str):
    """(post, job): the example job, split into parts of 3 points for the brands that split."""
    post = load(name)
    if name in ("kuka_krl", "abb_rapid"):
        post.max_points_per_file = 3
    return post, example_job()


@pytest.mark.parametrize("name", BUILTIN)
def test_golden_files(name):
    post, job = _golden_case(name)
    check_golden(GOLDEN / name, post.render(job))


def check_golden(folder: Path, pf) -> None:
    """The rendered files equal the golden files in ``folder`` (HELMETCAM_REGEN_GOLDEN=1 rewrites them)."""
    name = folder.name
    if os.environ.get("HELMETCAM_REGEN_GOLDEN"):
        folder.mkdir(parents=True, exist_ok=True)
        for old in folder.iterdir():
            old.unlink()
        for fname, text in pf.files.items():
            (folder / fname).write_text(text)
    expected = {p.name: p.read_text() for p in folder.iterdir()}
    assert sorted(pf.files) == sorted(expected)
    for fname, text in pf.files.items():
        assert text == expected[fname], f"{name}/{fname} differs from the golden file"


def test_golden_krl_conventions():
    post, job = _golden_case("kuka_krl")
    pf = post.render(job)
    assert pf.main == "helmet.src"
    assert sorted(pf.files) == ["helmet.dat", "helmet.src", "helmet_P01.dat", "helmet_P01.src",
                                "helmet_P02.dat", "helmet_P02.src"]
    main = pf.files["helmet.src"]
    assert "BAS (#INITMOV,0 )" in main and "helmet_P01( )" in main and "helmet_P02( )" in main
    for stem in ("helmet", "helmet_P01", "helmet_P02"):
        assert re.search(rf"^DEF {stem}\( \)$", pf.files[f"{stem}.src"], re.M)
        assert re.search(rf"^DEFDAT {stem}$", pf.files[f"{stem}.dat"], re.M)
    # first motion: PTP with all axis values
    body = [ln.strip() for ln in main.splitlines()]
    motions = [ln for ln in body if ln.startswith(("PTP", "LIN"))]
    assert motions[0] == "PTP XSTART"
    assert re.search(r"DECL E6AXIS XSTART=\{A1 10\.00000,A2 -80\.00000,A3 100\.00000,A4 5\.00000,A5 40\.00000,"
                     r"A6 -20\.00000,", pf.files["helmet.dat"])
    # $TOOL from the cell: (0, 20, 180) mm, rotated 15 deg about y -> A 0, B 15, C 0
    assert "$TOOL = {X 0.0000,Y 20.0000,Z 180.0000,A 0.00000,B 15.00000,C 0.00000}" in main
    assert "$BASE = {X 900.0000,Y 100.0000,Z 250.0000,A 30.00000,B 0.00000,C 0.00000}" in main
    assert "$VEL.CP = 0.0200" in pf.files["helmet_P01.src"]  # m/s from the timing


def test_krl_status_turn_from_joints():
    from postprocessors.kuka_krl import status_turn
    q = np.array([[10, -80, 100, 5, 40, -20], [12, -78, 102, -95, -30, 185], [-5, -75, 105, 2, 45, 3.0]])
    S, T = status_turn(q, [0, 4, 3])
    # T bit j set when axis j+1 < 0
    assert T.tolist() == [0b100010, 0b011010, 0b000011]
    # S: bit0 shoulder back, bit1 elbow up (not CFG_ELBOW_DOWN), bit2 wrist flipped
    assert S.tolist() == [2, 6, 1]


def test_rapid_confdata_quadrants():
    from postprocessors.abb_rapid import confdata
    q = np.array([[10, -80, 100, 5, 40, -20], [12, -78, 102, -95, -30, 185], [-95, 0, 0, 180, -1, -180.0]])
    cf = confdata(q, [0, 4, 7])
    assert cf.tolist() == [[0, 0, -1, 0], [0, -2, 2, 1], [-2, 2, -2, 7]]


def test_rapid_conventions():
    post, job = _golden_case("abb_rapid")
    pf = post.render(job)
    main = pf.files["helmet.mod"]
    assert re.search(r"^MODULE helmet$", main, re.M) and "PROC main()" in main
    tool = re.search(r"PERS tooldata \w+ := \[TRUE,\[\[[^\]]*\],\[[^\]]*\]\],\[([0-9.]+),", main)
    assert tool and float(tool.group(1)) > 0
    assert "PERS wobjdata" in main and "MoveAbsJ jStart" in main
    allt = "".join(pf.files.values())
    for m in re.finditer(r"robtarget \w+ := \[\[[^\]]*\],\[([^\]]*)\],\[[^\]]*\],\[([^\]]*)\]\]", allt):
        q = np.array([float(v) for v in m.group(1).split(",")])
        assert abs(np.linalg.norm(q) - 1) < 1e-8 and q[0] >= 0
        assert m.group(2) == "9E9,9E9,9E9,9E9,9E9,9E9"
    from postprocessors.motions import plan_motions
    plan = plan_motions(job)        # the configuration change where pass 1 starts is a MoveAbsJ
    assert len(re.findall(r"^\s*MoveL ", allt, re.M)) == int((~plan.joint).sum()) == len(job) - 2
    assert len(re.findall(r"^\s*MoveAbsJ ", allt, re.M)) == int(plan.joint.sum()) == 2
    for fname, text in pf.files.items():
        kinds = r"MODULE|PROC|robtarget|speeddata|zonedata|jointtarget|tooldata|wobjdata"
        for ident in re.findall(rf"\b(?:{kinds})\s+(\w+)", text):
            assert len(ident) <= 32


def test_ur_conventions():
    pf = load("ur_script").render(example_job())
    text = pf.files[pf.main]
    lines = [ln.strip() for ln in text.splitlines()]
    assert lines[0] == "def helmet():" and lines[-2] == "end" and lines[-1] == "helmet()"
    assert any(ln.startswith("set_tcp(p[") for ln in lines) and any(ln.startswith("set_payload(2.500") for ln in lines)
    moves = [ln for ln in lines if ln.startswith(("movej", "movel", "movep"))]
    assert moves[0].startswith("movej([0.1745329,")          # joint space, rad
    assert len(moves) == 7
    # contact points movep, transition points movel
    # (the configuration change where pass 1's transition starts is a joint move)
    assert [m[:5] for m in moves[1:]] == ["movep", "movep", "movep", "movej", "movep", "movep"]


def test_blend_radii_never_overlap(rng):
    p = np.cumsum(rng.uniform(-1, 1, (200, 3)) * rng.uniform(0, 3e-3, (200, 1)), axis=0)
    r = blend_radii_m(p, 0.5e-3)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    assert (r[:-1] + r[1:] <= seg + 1e-15).all()
    assert r[0] == 0 and r[-1] == 0 and r.max() <= 0.5e-3


def test_rotation_helpers_at_180_degrees():
    # a tool pointing straight down: 180 deg about x, and about an oblique horizontal axis
    from scipy.spatial.transform import Rotation
    R = Rotation.from_rotvec([[np.pi, 0, 0], [np.pi / np.sqrt(2), np.pi / np.sqrt(2), 0],
                              [0, 0, np.pi], [1e-9, 0, 0], [0, np.pi / 2, 0]]).as_matrix()
    rv = rotvec(R)
    assert np.allclose(Rotation.from_rotvec(rv).as_matrix(), R, atol=1e-12)
    assert np.allclose(np.linalg.norm(rv[:3], axis=1), np.pi)
    abc = euler_zyx_deg(R)          # includes B = 90 deg (gimbal lock): A, B, C still rebuild R
    assert np.allclose(rot_from_euler_zyx_deg(abc), R, atol=1e-12)
    q = quat_wxyz(R)
    assert np.allclose(np.linalg.norm(q, axis=1), 1) and (q[:, 0] >= 0).all()


def test_kuka_euler_is_z_y_x_intrinsic():
    from scipy.spatial.transform import Rotation
    A, B, C = 30.0, -20.0, 45.0
    R = (Rotation.from_euler("z", A, degrees=True) * Rotation.from_euler("y", B, degrees=True)
         * Rotation.from_euler("x", C, degrees=True)).as_matrix()
    assert np.allclose(euler_zyx_deg(R[None])[0], [A, B, C])


# ----------------------------------------------------------------------------- contract
def _posts():
    return sorted(available())


@pytest.mark.parametrize("name", _posts())
def test_contract_every_registered_post(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    post = load(name)
    job = example_job()
    before = set(tmp_path.rglob("*"))
    pf = post.render(job)
    assert set(tmp_path.rglob("*")) == before, "render must not write files"
    assert pf.post == name and pf.main in pf.files and pf.files
    for fname, text in pf.files.items():
        assert isinstance(text, str) and text.endswith("\n")
        assert re.fullmatch(r"[A-Za-z0-9_./-]+", fname) and not fname.startswith("/")
        assert any(fname.endswith(ext) for ext in post.file_types), f"{fname} not among {post.file_types}"
        stem = Path(fname).stem
        assert len(stem) <= post.max_identifier and re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", stem)
    # rendering twice gives the same text (no hidden state between renders)
    assert dict(post.render(job).files) == dict(pf.files)


def test_describe_all_lists_builtin_brands():
    rows = {r["name"]: r for r in describe_all()}
    for name in BUILTIN:
        assert name in rows and rows[name]["controller"] and rows[name]["file_types"]
    assert rows["kuka_krl"]["file_types"] == [".src", ".dat"]


# ----------------------------------------------------------------------------- names and limits
def test_identifier_rules():
    post = load("kuka_krl")
    long = "my helmet grinding job number 42 (left side)"
    pf = post.render(example_job(program_name=long))
    stems = {Path(f).stem for f in pf.files}
    assert all(len(s) <= 24 and re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", s) for s in stems)
    rapid = load("abb_rapid")
    rapid.max_points_per_file = 2
    pf = rapid.render(example_job(program_name="9" * 60))
    names = re.findall(r"^MODULE (\w+)$|PROC (\w+)\(", "".join(pf.files.values()), re.M)
    flat = [a or b for a, b in names]
    assert flat and all(len(n) <= 32 and n[0].isalpha() for n in flat)
    assert len(set(flat)) == len(flat)


def test_split_keeps_every_point_once():
    post = load("kuka_krl")
    post.max_points_per_file = 2
    job = example_job()
    pf = post.render(job)
    allt = "\n".join(t for f, t in sorted(pf.files.items()) if f.endswith(".src"))
    lins = re.findall(r"^\s*(?:LIN XP|PTP XJ)(\d+)", allt, re.M)
    assert sorted(int(i) for i in lins) == list(range(1, len(job)))
    assert len([f for f in pf.files if f.endswith(".src")]) == 1 + 3


def test_path_too_long_without_splitting_names_the_limit():
    post = load("ur_script")
    post.max_points_per_file, post.can_split = 5, False
    with pytest.raises(InputError, match=r"at most 5 per program"):
        post.render(example_job())


# ----------------------------------------------------------------------------- bad input
def test_unknown_post_lists_available():
    with pytest.raises(InputError) as exc:
        load("fanuc_tp")
    msg = str(exc.value)
    assert "fanuc_tp" in msg and all(n in msg for n in BUILTIN)


def test_postjob_validates_shapes():
    job = example_job()
    with pytest.raises(ValueError):
        PostJob(job.T_base_tcp, job.kind[:-1], job.pass_index, job.q_rad, job.config, job.tcp_speed_mps, job.t_s)
    bad = np.array(job.T_base_tcp)
    bad[2, 0, 3] = np.nan
    with pytest.raises(InputError, match="NaN"):
        load("abb_rapid").render(example_job(T_base_tcp=bad))


def test_wrong_number_of_joints_is_refused():
    job = example_job()
    seven = example_job(q_rad=np.column_stack([job.q_rad, np.zeros(len(job))]),
                        joint_names=tuple(f"j{k}" for k in range(7)))
    with pytest.raises(InputError, match="take 6 joints"):
        load("kuka_krl").render(seven)


def test_from_stages_composes_base_scan_and_tool_frames():
    from helmetcam.types import JointTrajectory, ToolPath
    from scipy.spatial.transform import Rotation
    n = 4
    tp = ToolPath(np.array([[0.0, 0, 0.1], [0.01, 0, 0.1], [0.02, 0, 0.1], [0.03, 0, 0.1]]),
                  np.tile([0, 0, 1.0], (n, 1)), np.tile([1.0, 0, 0], (n, 1)), np.zeros(n), np.zeros(n))
    T_bs = np.eye(4)
    T_bs[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    T_bs[:3, 3] = [1.0, 0.5, 0.2]
    tr = JointTrajectory(np.arange(n) * 0.5, np.zeros((n, 6)), tp.pass_index, tp.kind, tuple("abcdef"), "x",
                         np.full(n, 0.02), np.zeros(n), T_bs, np.eye(4))
    job = PostJob.from_stages(tp, tr, {"tool_mass_kg": 3.0, "T_base_scan": None}, robot_model=None)
    # scan point (0.01, 0, 0.1) -> base: rotated 90 deg about z, then shifted
    assert np.allclose(job.T_base_tcp[1, :3, 3], [1.0, 0.51, 0.3])
    # tool z = -normal = down; x = feed = scan x -> base y
    assert np.allclose(job.T_base_tcp[1, :3, 2], [0, 0, -1]) and np.allclose(job.T_base_tcp[1, :3, 0], [0, 1, 0])
    assert job.tool_mass_kg == 3.0 and np.allclose(job.T_base_scan, T_bs)
    assert np.allclose(job.T_scan_tcp[:, :3, 3], tp.positions_m)


def test_fmt_table_writes_numbers_as_fmt_does(rng):
    from postprocessors.base import fmt, fmt_table
    for d in (0, 1, 2, 4, 5, 7, 9):
        x = np.r_[rng.normal(0, 100, 500), rng.normal(0, 10.0 ** -d, 500), -0.0, 0.0, -0.5 * 10.0 ** -d,
                  0.5 * 10.0 ** -d, -(10.0 ** -d), np.nan, np.inf, -np.inf, -1e-300]
        assert fmt_table(f"%.{d}f", x) == [fmt(v, d) for v in x]
    rows = fmt_table("{X %.4f,S %d} 50%%", [1.23456, -0.00001], [3, 4.0])
    assert rows == ["{X 1.2346,S 3} 50%", "{X 0.0000,S 4} 50%"]
    with pytest.raises(ValueError, match="one %.Nf or %d per column"):
        fmt_table("%.4f %s", [1.0], ["a"])
    with pytest.raises(ValueError, match="one %.Nf or %d per column"):
        fmt_table("%.4f", [1.0], [2.0])
