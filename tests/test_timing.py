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
