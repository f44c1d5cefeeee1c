"""Configuration changes become joint moves away from the part; no zero-length moves; each brand its robot.

The job is the dome raster of ``helmetcam.bench.post`` solved with the robot's analytic IK; from the
middle pass on, the joints are on the wrist-flipped branch (axis 5 negated, axes 4 and 6 half a turn
away), so one step between two passes changes the configuration, as the robot stage does between
passes.  Each brand's program is read back and followed the way a controller runs it: joint moves
go to their joint values, a linear move keeps the arm configuration (the IK solution nearest the
joints before it).  No linear move may change the configuration bits or move a joint more than
30 degrees, the joints after every row are the planned ones, and the joint move that changes the
configuration starts and ends at least 100 mm from every contact point.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from postprocessors.motions import plan_motions
from postprocessors.registry import available, load, load_class
from postprocessors.roundtrip import follow, round_trip

CASES = [("kuka_krl", "kuka_kr16_2"), ("abb_rapid", "abb_irb2400"), ("ur_script", "ur10e")]
AWAY_M = 0.09              # the shortest lift (waypoints.RECONFIG_LIFTS_M) less the 5-10 mm transition lift


@functools.lru_cache(maxsize=None)
def flipped_job(robot_name: str, n_points: int = 1500):
    """(job, robot): the synthetic dome job with the passes from the middle one on wrist-flipped."""
    from helmetcam.bench.post import synthetic_stages
    from helmetcam.robot.models import load_robot
    from helmetcam.types import JointTrajectory
    from postprocessors.base import PostJob
    robot = load_robot(robot_name)
    tp, traj, cell = synthetic_stages(robot_name, n_points)
    T_flange = robot.fk(traj.q_rad)
    qs, ok = robot.ik_all(T_flange)
    cfg = robot.config_bits(traj.q_rad)
    mid = int(np.median(tp.pass_index))
    q = np.array(traj.q_rad)
    rows = np.flatnonzero(tp.pass_index >= mid)
    want = cfg[rows[0]] ^ 4
    b = next(b for b in range(qs.shape[1]) if ok[rows, b].all() and (robot.config_bits(qs[rows, b]) == want).all())
    q[rows] = np.unwrap(qs[rows, b], axis=0)
    q[rows] -= 2 * np.pi * np.round(q[rows].mean(axis=0) / (2 * np.pi))      # the turn nearest zero
    inside = (q[rows] >= robot.q_min_rad).all(axis=1) & (q[rows] <= robot.q_max_rad).all(axis=1)
    assert inside.all(), "the flipped branch leaves the joint limits"
    tr = JointTrajectory(traj.t_s, q, traj.pass_index, traj.kind, traj.joint_names, traj.robot,
                         traj.tcp_speed_mps, robot.config_bits(q), traj.T_base_scan, traj.T_flange_tcp)
    return PostJob.from_stages(tp, tr, cell, robot_model=robot), robot


@functools.lru_cache(maxsize=None)
def rendered(post_name: str, robot_name: str):
    job, robot = flipped_job(robot_name)
    post = load(post_name)
    return post, job, robot, post.render(job)


@pytest.mark.parametrize("post_name,robot_name", CASES, ids=[c[0] for c in CASES])
def test_no_configuration_change_inside_a_linear_move(post_name, robot_name):
    post, job, robot, pf = rendered(post_name, robot_name)
    assert len(np.unique(job.config)) == 2                 # the job does change the configuration
    parsed = post.read(dict(pf.files), pf.main)
    run = follow(robot, parsed, job.T_flange_tcp)
    assert run["linear_config_changes"] == []
    plan = plan_motions(job)
    assert len(parsed.motions) == len(plan)
    rows = plan.row >= 0
    # the controller ends up in the planned joints at every path row (float32 targets: ~1e-5 rad)
    assert np.abs(run["q"][rows] - job.q_rad[plan.row[rows]]).max() < 1e-3
    # every configuration change is a joint move with both ends away from the part
    contact = job.T_base_tcp[job.kind == 0, :3, 3]
    changes = run["joint_config_changes"][1:] if run["joint_config_changes"][:1] == [0] else run["joint_config_changes"]
    assert changes, "the branch change is not written as a joint move"
    from scipy.spatial import cKDTree
    tree = cKDTree(contact)
    for i in changes:
        ends = np.stack([parsed.motions[i - 1], parsed.motions[i]])
        p = [m.T_base_tcp[:3, 3] if m.kind == "linear" else (robot.fk(m.q_rad[None])[0] @ job.T_flange_tcp)[:3, 3]
             for m in ends]
        assert tree.query(np.array(p))[0].min() >= AWAY_M, f"motion {i} changes the configuration near the part"
    rt = round_trip(post, job, pf, robot=robot, fk_all=True)
    assert rt.ok, rt.problems


@pytest.mark.parametrize("post_name,robot_name", CASES, ids=[c[0] for c in CASES])
def test_the_check_finds_a_configuration_change_in_a_linear_move(post_name, robot_name):
    """The old way (every step a linear move) is caught by the same check."""
    from helmetcam.types import ProgramFiles
    post, job, robot, pf = rendered(post_name, robot_name)
    parsed = post.read(dict(pf.files), pf.main)
    plan = plan_motions(job)
    keep = [m for m, r in zip(parsed.motions, plan.reason) if r not in ("lift", "swing")]
    from postprocessors.readers import Motion
    lin = [m if k == 0 or m.kind == "linear" else Motion("linear", T_base_tcp=robot.fk(m.q_rad[None])[0] @ job.T_flange_tcp)
           for k, m in enumerate(keep)]
    parsed.motions[:] = lin
    assert follow(robot, parsed, job.T_flange_tcp)["linear_config_changes"]
    assert isinstance(pf, ProgramFiles)


def test_lift_matches_the_timed_trajectory():
    """The program's lifted points are the ones the robot stage times (waypoints.reconfiguration_lifts)."""
    from helmetcam.robot import waypoints as W
    job, robot = flipped_job("abb_irb2400")
    plan = plan_motions(job)
    lifts = np.flatnonzero(plan.reason == "lift")
    assert len(lifts) == 1
    i = lifts[0]
    row = plan.row[i + 2]                     # lift, swing, lower to the row
    assert plan.reason[i + 1] == "swing" and plan.joint[i + 1] and not plan.joint[i] and not plan.joint[i + 2]
    d = plan.T_base_tcp[i, :3, 3] - job.T_base_tcp[row - 1, :3, 3]
    assert min(abs(np.linalg.norm(d) - h) for h in W.RECONFIG_LIFTS_M) < 1e-6
    assert np.dot(d, job.T_base_tcp[row - 1, :3, 2]) < 0       # back along the tool axis, away from the part
    assert plan.config[i] == job.config[row - 1] and plan.config[i + 1] == job.config[row]


def test_zero_length_moves_are_not_written():
    from postprocessors.examples import example_job
    base = example_job()
    keep = np.r_[0, 1, 2, 3, 3, 4, 5, 6]                     # row 3 twice
    job = example_job(T_base_tcp=base.T_base_tcp[keep], kind=base.kind[keep], pass_index=base.pass_index[keep],
                      q_rad=base.q_rad[keep], config=base.config[keep], tcp_speed_mps=base.tcp_speed_mps[keep],
                      t_s=np.r_[base.t_s[:4], base.t_s[3] + 0.1, base.t_s[4:] + 0.1])
    plan = plan_motions(job)
    assert plan.skipped.tolist() == [4] and 4 not in plan.row.tolist()
    for name in ("kuka_krl", "abb_rapid", "ur_script"):
        post = load(name)
        parsed = post.read(dict(post.render(job).files), post.render(job).main)
        assert len(parsed.motions) == len(plan) == len(job) - 1
        p = [m.T_base_tcp[:3, 3] for m in parsed.motions if m.kind == "linear"]
        assert (np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-6).all()


# ----------------------------------------------------------------------------- each brand its robot
@pytest.mark.parametrize("name", sorted(available()))
def test_every_post_writes_only_for_robots_of_its_controller(name):
    """Over all registered posts: a robot of the post's family gets a program naming that robot,
    a robot of another family is refused (InputError) before anything is rendered."""
    from helmetcam.errors import InputError
    from helmetcam.robot.models import load_robot
    cls = load_class(name)
    for _, robot_name in CASES:
        job, _ = flipped_job(robot_name, 400)
        ctrl = load_robot(robot_name).controller
        assert job.controller == ctrl
        if cls.writes_for(ctrl):
            pf = load(name).render(job)
            assert robot_name in "".join(pf.files.values())
        else:
            with pytest.raises(InputError, match=f"robot {robot_name} has a"):
                load(name).render(job)
    if cls.controller_keywords:      # a brand post writes for exactly one of the three controllers
        assert sum(cls.writes_for(load_robot(r).controller) for _, r in CASES) == 1


def test_a_zero_length_move_is_measured_from_the_last_row_written():
    # rows 4 and 5 creep 0.6 um each from row 3: row 4 is within 1 um of row 3 (left out), row 5
    # is 0.6 um from row 4 but 1.2 um from row 3, the row last written, so it is written
    from postprocessors.examples import example_job
    base = example_job()
    keep = np.r_[0, 1, 2, 3, 3, 3, 4, 5, 6]
    T = base.T_base_tcp[keep].copy()
    T[4, :3, 3] += [0.6e-6, 0, 0]
    T[5, :3, 3] += [1.2e-6, 0, 0]
    job = example_job(T_base_tcp=T, kind=base.kind[keep], pass_index=base.pass_index[keep], q_rad=base.q_rad[keep],
                      config=base.config[keep], tcp_speed_mps=base.tcp_speed_mps[keep],
                      t_s=np.r_[base.t_s[:4], base.t_s[3] + 0.1, base.t_s[3] + 0.2, base.t_s[4:] + 0.2])
    plan = plan_motions(job)
    assert plan.skipped.tolist() == [4]
    rows = plan.row[plan.row >= 0].tolist()
    assert rows == [0, 1, 2, 3, 5, 6, 7, 8]
    assert np.array_equal(plan.T_base_tcp[plan.row == 5][0], T[5])
