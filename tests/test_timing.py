"""TOPP-RA timing: the sampled trajectory keeps the joint limits between grid points after the
grid refinement, which re-solves windows of the path only."""

from __future__ import annotations

import numpy as np
import pytest

from helmetcam.robot import timing as TM
from helmetcam.robot.models import load_robot


def _kinked_path(robot, n_leg: int = 40) -> np.ndarray:
    """(W, J) joint waypoints: straight joint-space legs between three postures (two corners)."""
    mid = 0.5 * (robot.q_min_rad + robot.q_max_rad)
    span = 0.15 * (robot.q_max_rad - robot.q_min_rad)
    keys = np.stack([mid - span, mid + span * np.r_[1, -1, 1, -1, 1, -1][:robot.n_joints], mid + 0.5 * span])
    f = np.linspace(0, 1, n_leg, endpoint=False)[:, None]
    legs = [a + f * (b - a) for a, b in zip(keys[:-1], keys[1:])]
    return np.vstack(legs + [keys[-1:]])


@pytest.mark.parametrize("name", ["kuka_kr16_2", "ur10e"])
def test_limits_hold_between_grid_points_after_local_refinement(name):
    robot = load_robot(name)
    q = _kinked_path(robot)
    T_ft = np.eye(4)
    T_ft[2, 3] = 0.2
    tm = TM.time_path(robot, q, T_ft, np.full(len(q), 2.0))
    _, qs, qd, qdd, _ = tm.sample(0.001)
    assert (np.abs(qd) / robot.qd_max_rad_s).max() <= 1.01
    assert (np.abs(qdd) / robot.qdd_max_rad_s2).max() <= 1.01
    assert len(tm.s) > len(q)                      # the corners needed extra grid points ...
    assert tm.n_local_solves > 0 and tm.n_solves == 1   # ... found by windows, not whole re-solves
    assert np.all(np.diff(tm.t_s) > 0) and tm.sd[0] == 0 and tm.sd[-1] == 0


def test_local_resolve_keeps_the_solution_outside_its_windows():
    robot = load_robot("kuka_kr16_2")
    q = _kinked_path(robot)
    import toppra
    s = TM.path_parameter(robot, q, np.eye(4))
    path = toppra.SplineInterpolator(s, q)
    cons = TM.joint_constraints(robot)
    vg = np.full(len(s), 2.0)
    sd = TM._toppra(robot, np.eye(4), path, s, vg, cons)
    add = np.array([0.5 * (s[40] + s[41])])              # one point next to the first corner
    grid2, vg2 = TM._merge(s, vg, add, np.array([2.0]))
    sd2, n, ranges = TM._local_resolve(robot, np.eye(4), path, s, sd, grid2, vg2, add, cons, halo=5)
    assert sd2 is not None and n >= 1 and len(ranges) == 1 and ranges[0, 0] < add[0] < ranges[0, 1]
    old = np.searchsorted(grid2, s)
    far = (s < ranges[0, 0]) | (s > ranges[0, 1])
    assert far.sum() > len(s) // 2                       # the window is local
    assert np.allclose(sd2[old][far], sd[far])           # untouched outside the (grown) window
    assert np.isfinite(sd2).all() and (sd2 >= 0).all()


def test_tcp_speed_stays_at_the_feed_between_grid_points_on_a_winding_stretch():
    """A TCP path winding +-1 mm sideways every 4 mm (a jagged rim pass), rows every 2 mm, the
    tool pointing down: TOPP-RA caps the speed at the rows only, and between them the joint
    spline's |dp/ds| drifts; with the grinding stretch tracked the fine-sampled TCP speed stays
    within 1 % of the feed there."""
    from scipy.spatial.transform import Rotation
    robot = load_robot("kuka_kr16_2")
    T_ft = np.eye(4)
    T_ft[:3, 3] = [0.06, 0.0, 0.22]
    n = 60
    x = np.arange(n) * 0.002
    y = 0.001 * np.sin(2 * np.pi * x / 0.004 + 0.3) * (np.arange(n) % 3 != 1)   # uneven wiggle
    R = Rotation.from_euler("y", 180, degrees=True).as_matrix()
    T_tcp = np.tile(np.eye(4), (n, 1, 1))
    T_tcp[:, :3, :3] = R
    T_tcp[:, :3, 3] = np.stack([0.9 + x, y - 0.06, np.full(n, 0.5)], axis=1)
    q_all, ok = robot.ik_all(T_tcp @ np.linalg.inv(T_ft))
    b = int(np.argmax(ok.all(axis=0)))
    assert ok[:, b].all()
    q = np.unwrap(q_all[:, b], axis=0)
    feed = 0.02
    v = np.where((np.arange(n) >= 5) & (np.arange(n) < n - 5), feed, 0.5)
    track = v == feed
    tm = TM.time_path(robot, q, T_ft, v, track=track)
    t, qs, _, _, s = tm.sample(0.002)
    p = TM.tcp_positions(robot, qs, T_ft)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t)
    s_rows = TM.path_parameter(robot, q, T_ft)
    inside = (s[:-1] >= s_rows[6]) & (s[1:] <= s_rows[n - 7])
    assert inside.sum() > 100
    dev = np.abs(speed[inside] / feed - 1)
    assert dev.max() <= 0.01
    _, _, qd, qdd, _ = tm.sample(0.001)
    assert (np.abs(qd) / robot.qd_max_rad_s).max() <= 1.01
    assert (np.abs(qdd) / robot.qdd_max_rad_s2).max() <= 1.01
