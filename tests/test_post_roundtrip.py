"""Round trip per brand: render, read back with the project's reader, compare with the plan.

The job is the dome raster of ``helmetcam.bench.post`` (tool mostly pointing straight down) solved
with the robot model's analytic IK, so FK of every joint row reaches its pose exactly.  Checks:
one motion instruction per path point; Cartesian targets within 0.01 mm / 0.01 deg of the plan;
FK of the program's joint move (and of the planned joints of every Cartesian target) within the same
tolerance; KUKA S/T and ABB confdata consistent with the joint values (the model's configuration
bits recomputed from q, T and quadrants from the joint signs and angles).
"""

from __future__ import annotations

import functools
import re

import numpy as np
import pytest

from postprocessors.motions import plan_motions
from postprocessors.registry import load
from postprocessors.roundtrip import follow, round_trip

CASES = [("kuka_krl", "kuka_kr16_2"), ("abb_rapid", "abb_irb2400"), ("ur_script", "ur10e")]


@functools.lru_cache(maxsize=None)
def _case(post_name: str, robot_name: str):
    from helmetcam.bench.post import synthetic_job
    from helmetcam.robot.models import load_robot
    robot = load_robot(robot_name)
    job = synthetic_job(robot_name, n_points=1500)
    post = load(post_name)
    if post_name in ("kuka_krl", "abb_rapid"):
        post.max_points_per_file = 400      # exercise the split: main + 4 parts
    return post, job, robot, post.render(job)


@pytest.fixture(params=CASES, ids=[c[0] for c in CASES])
def case(request):
    return _case(*request.param)


def test_round_trip_within_tolerance(case):
    post, job, robot, pf = case
    rt = round_trip(post, job, pf, robot=robot, fk_all=True)
    assert rt.n_points == len(job) and rt.n_motions == len(plan_motions(job))
    assert rt.max_pos_err_mm <= 0.01 and rt.max_ori_err_deg <= 0.01
    assert rt.max_fk_pos_err_mm <= 0.01 and rt.max_fk_ori_err_deg <= 0.01
    assert rt.max_joint_err_deg <= 0.01
    assert rt.n_status_problems == 0, rt.problems
    assert rt.ok, rt.problems


def test_split_programs_have_a_main_calling_parts(case):
    post, job, robot, pf = case
    if post.name == "ur_script":
        assert list(pf.files) == [pf.main]
        return
    assert len(pf.files) > 2 and pf.main in pf.files
    parsed = post.read(dict(pf.files), pf.main)
    assert [m.kind for m in parsed.motions[:2]] == ["joint", "linear"]
    plan = plan_motions(job)
    assert [m.kind == "joint" for m in parsed.motions] == plan.joint.tolist()


def test_tool_and_frame_read_back(case):
    post, job, robot, pf = case
    parsed = post.read(dict(pf.files), pf.main)
    assert np.allclose(parsed.T_flange_tcp, job.T_flange_tcp, atol=1e-6)
    assert parsed.tool_mass_kg == pytest.approx(job.tool_mass_kg)
    if post.name != "ur_script":
        assert np.allclose(parsed.T_base_frame, job.T_base_scan, atol=1e-6)


def test_speeds_and_blends_read_back(case):
    post, job, robot, pf = case
    parsed = post.read(dict(pf.files), pf.main)
    plan = plan_motions(job)
    lin = [m for m, j in zip(parsed.motions, plan.joint) if not j]
    v = np.array([m.speed_mps for m in lin])
    assert np.allclose(v, plan.tcp_speed_mps[~plan.joint], atol=1e-4)
    r = np.array([m.blend_m or 0.0 for m in parsed.motions])
    p = plan.T_base_tcp[:, :3, 3]
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    # blend zones never overlap, joint moves are exact stops, and the path ends with an exact stop
    assert (r[:-1] + r[1:] <= seg + 1e-9).all() and r[-1] == 0
    assert (r[plan.joint] == 0).all() and (r[:-1][plan.joint[1:]] == 0).all()


@pytest.mark.parametrize("post_name,robot_name", CASES[:2], ids=[c[0] for c in CASES[:2]])
def test_wrong_status_is_caught(post_name, robot_name):
    """The check can fail: a program whose T (or cf1) disagrees with the joints is reported."""
    post, job, robot, pf = _case(post_name, robot_name)
    files = dict(pf.files)
    if post.name == "kuka_krl":   # flip T bit0 of XP5
        name = next(f for f in files if f.endswith(".dat") and "XP5=" in files[f])
        files[name] = re.sub(r"(XP5=\{[^}]*,T )(\d+)", lambda m: m.group(1) + str(int(m.group(2)) ^ 1), files[name])
    else:                         # shift cf1 of p5 by one quadrant
        name = next(f for f in files if "robtarget p5 " in files[f])
        files[name] = re.sub(r"(robtarget p5 := \[\[[^\]]*\],\[[^\]]*\],\[)(-?\d+)",
                             lambda m: m.group(1) + str(int(m.group(2)) + 1), files[name])
    assert files[name] != pf.files[name]
    from helmetcam.types import ProgramFiles
    rt = round_trip(post, job, ProgramFiles(files, pf.post, pf.main), robot=robot)
    assert rt.n_status_problems >= 1 and not rt.ok


def test_ur_servoj_stream_follows_the_trajectory():
    """The servoj variant samples the timed joint trajectory at 500 Hz; FK of the samples stays on the path."""
    from helmetcam.bench.post import synthetic_job
    from helmetcam.robot.models import load_robot
    robot = load_robot("ur10e")
    job = synthetic_job("ur10e", n_points=300)
    post = load("ur_servoj")
    pf = post.render(job)
    parsed = post.read(dict(pf.files), pf.main)
    assert parsed.motions[0].kind == "joint" and parsed.motions[0].name == "movej"
    q = np.stack([m.q_rad for m in parsed.motions[1:]])
    dt = 1.0 / 500.0
    assert len(q) == int(round((job.t_s[-1] - job.t_s[0]) / dt)) + 1
    assert "t=0.002" in pf.files[pf.main]
    # at every knot time of the plan the stream (interpolated) equals the planned joints
    t = job.t_s[0] + dt * np.arange(len(q))
    q_at_knots = np.column_stack([np.interp(job.t_s, t, q[:, j]) for j in range(q.shape[1])])
    # between samples the plan is linear, so the error is at most one sample's motion
    step = np.abs(np.diff(job.q_rad, axis=0)) / np.maximum(np.diff(job.t_s), 1e-9)[:, None] * dt
    assert np.abs(q_at_knots - job.q_rad).max() <= step.max() + 1e-6
    # and on the contact passes (1 mm steps, small rotations: joint-linear ~ Cartesian-linear) FK of
    # the sample nearest each knot is within one sample's travel (feed * dt) of the planned point
    k = np.clip(np.round((job.t_s - job.t_s[0]) / dt).astype(int), 0, len(q) - 1)
    inner = np.flatnonzero((job.kind == 0) & (np.r_[1, job.kind[:-1]] == 0) & (np.r_[job.kind[1:], 1] == 0))
    T = robot.fk(q[k[inner]]) @ job.T_flange_tcp
    err = np.linalg.norm(T[:, :3, 3] - job.T_base_tcp[inner, :3, 3], axis=1)
    assert len(inner) > 100 and err.max() <= job.feed_mps * dt + 1e-6


def test_posts_write_only_for_their_own_controller():
    """Each brand writes programs for a robot of its controller family only: another brand's job is refused."""
    from helmetcam.errors import InputError
    post, job, robot, pf = _case("kuka_krl", "kuka_kr16_2")
    assert "robot kuka_kr16_2" in pf.files[pf.main]
    for other in ("abb_rapid", "ur_script", "ur_servoj"):
        with pytest.raises(InputError, match=r"writes .* programs but robot kuka_kr16_2 has a KUKA"):
            load(other).render(job)


def test_tool_angle_chosen_by_the_robot_stage_is_written():
    """The robot stage may turn the tool about its axis: targets follow the joints, not the feed frame."""
    from helmetcam.bench.post import synthetic_stages
    from helmetcam.robot.models import load_robot
    from postprocessors.base import PostJob
    tp, traj, cell = synthetic_stages("kuka_kr16_2", n_points=400, tool_angle_rad=np.radians(40))
    robot = load_robot("kuka_kr16_2")
    job = PostJob.from_stages(tp, traj, cell, robot_model=robot)
    plan = PostJob.from_stages(tp, traj, cell, robot_model=robot, use_fk=False)
    assert np.abs(job.T_base_tcp[:, :3, 3] - plan.T_base_tcp[:, :3, 3]).max() == 0       # positions: the plan
    assert np.allclose(job.T_base_tcp[:, :3, 2], plan.T_base_tcp[:, :3, 2], atol=1e-9)   # tool axis: the plan
    twist = np.degrees(np.arccos(np.clip(np.sum(job.T_base_tcp[:, :3, 0] * plan.T_base_tcp[:, :3, 0], axis=1), -1, 1)))
    assert twist.max() > 30                                                             # x: the chosen angle
    post = load("kuka_krl")
    rt = round_trip(post, job, post.render(job), robot=load_robot("kuka_kr16_2"), fk_all=True)
    assert rt.ok, rt.problems
    # the planned feed frame would not match the joints: the FK check of the round trip catches it
    rt_plan = round_trip(post, plan, post.render(plan), robot=load_robot("kuka_kr16_2"), fk_all=True)
    assert not rt_plan.ok and rt_plan.max_fk_ori_err_deg > 30


def test_trajectory_of_another_path_is_refused():
    from helmetcam.bench.post import synthetic_stages
    from helmetcam.errors import InputError
    from helmetcam.robot.models import load_robot
    from helmetcam.types import JointTrajectory
    from postprocessors.base import PostJob
    tp, traj, cell = synthetic_stages("abb_irb2400", n_points=400)
    shifted = JointTrajectory(traj.t_s, np.roll(traj.q_rad, 5, axis=0), traj.pass_index, traj.kind,
                              traj.joint_names, traj.robot, traj.tcp_speed_mps, traj.config,
                              traj.T_base_scan, traj.T_flange_tcp)
    with pytest.raises(InputError, match="do not reach the tool path"):
        PostJob.from_stages(tp, shifted, cell, robot_model=load_robot("abb_irb2400"))


@pytest.mark.slow
def test_round_trip_on_the_robot_stage_output():
    """End to end with the real robot stage (IK, tool angle, branch choice, TOPP-RA) on a short ring path."""
    from helmetcam.robot import solve
    from helmetcam.robot.cell import load_cell
    from helmetcam.robot.models import load_robot
    from helmetcam.robot.testpath import ring_toolpath
    from postprocessors.base import PostJob
    tp = ring_toolpath("m1", step_m=0.004, spacing_m=0.02, max_rings=2)
    res = solve(tp, load_cell(None, robot="kuka_kr16_2"))
    job = PostJob.from_stages(tp, res.trajectory, res.summary["cell"], robot_model=load_robot("kuka_kr16_2"))
    post = load("kuka_krl")
    rt = round_trip(post, job, post.render(job), robot=load_robot("kuka_kr16_2"), fk_all=True)
    plan = plan_motions(job)
    assert rt.ok and rt.n_motions == len(plan), rt.problems
    # approach above the first point and retract off the last, as the timed trajectory does
    assert plan.reason[0] == "approach" and plan.joint[0] and plan.row[1] == 0 and not plan.joint[1]
    assert plan.reason[-1] == "retract" and plan.row[-2] == len(tp) - 1
    for k, r in ((0, 0), (-1, len(tp) - 1)):
        d = plan.T_base_tcp[k, :3, 3] - job.T_base_tcp[r, :3, 3]
        assert np.isclose(np.linalg.norm(d), 0.02) and np.dot(d, job.T_base_tcp[r, :3, 2]) < 0
    assert np.allclose(job.T_base_tcp[:, :3, 3], (res.trajectory.T_base_scan[:3, :3] @ tp.positions_m.T).T
                       + res.trajectory.T_base_scan[:3, 3], atol=1e-12)
