"""Time-optimal path parametrisation with TOPP-RA (toppra, seidel solver).

The joint path q(s) is a cubic spline through the rows (path parameter s: TCP arc length, or a
scaled joint distance where the TCP hardly moves).  Constraints:

* joint velocity |q'(s) sd| <= qd_max and acceleration |q''(s) sd^2 + q'(s) sdd| <= qdd_max,
* TCP speed |p'(s)| sd <= v(s) with v = the grinding feed on contact rows and the transition
  speed cap elsewhere.  toppra 0.6.10 has no Cartesian constraint; ``TcpSpeedConstraint`` bounds
  the squared path velocity x = sd^2 <= v^2 / |p'(s)|^2, with p'(s) = J_p(q(s)) q'(s) taken as the
  directional derivative of the TCP position along q'(s) (central differences of the FK).

TOPP-RA maximises sd at every grid point, so on grinding passes the TCP runs exactly at the
feed wherever the joint limits allow it.  Time stamps follow from constant sdd per segment:
dt_i = 2 ds_i / (sd_i + sd_{i+1}).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

VEL_SCALE = 0.995    # use 99.5 % of the velocity limits and 99 % of the accelerations inside,
ACC_SCALE = 0.985    # so the sampled trajectory stays within them between grid points


def tcp_positions(robot, q, T_flange_tcp) -> np.ndarray:
    T = robot.fk(q)
    return T[:, :3, 3] + T[:, :3, :3] @ T_flange_tcp[:3, 3]


PATH_PARAMETER = "tcp"


def path_parameter(robot, q, T_flange_tcp, joint_scale_m: float = 0.05) -> np.ndarray:
    """(N,) strictly increasing path parameter s.

    "joint": cumulative Euclidean joint-space distance (rad), so dq/ds has unit length
    and the cubic spline q(s) follows the joint motion without ripples; the TCP speed
    constraint converts with |dp/ds| at every grid point.  "tcp": cumulative max(TCP chord,
    joint_scale_m * max |dq|) (default).
    """
    dq = np.diff(q, axis=0)
    if PATH_PARAMETER == "joint":
        ds = np.linalg.norm(dq, axis=1)
    else:
        p = tcp_positions(robot, q, T_flange_tcp)
        ds = np.maximum(np.linalg.norm(np.diff(p, axis=0), axis=1), joint_scale_m * np.abs(dq).max(axis=1))
    ds = np.maximum(ds, 1e-7)
    return np.r_[0.0, np.cumsum(ds)]


def _make_tcp_constraint(robot, T_flange_tcp, v_max):
    from toppra.constraint import LinearConstraint

    class TcpSpeedConstraint(LinearConstraint):
        """x = sd^2 <= v(s)^2 / |dp/ds|^2 at every grid point (v given per grid point)."""

        def __init__(self):
            super().__init__()
            self.dof = robot.n_joints
            self._format_string = "    TCP speed limit\n"

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            q = path(gridpoints)
            qs = path(gridpoints, 1)
            h = 1e-4 / max(np.abs(qs).max(), 1e-9)
            dp = (tcp_positions(robot, q + h * qs, T_flange_tcp) - tcp_positions(robot, q - h * qs, T_flange_tcp)) / (2 * h)
            speed2 = np.maximum(np.sum(dp * dp, axis=1), 1e-12)
            xbound = np.zeros((len(gridpoints), 2))
            xbound[:, 1] = v_max ** 2 / speed2
            return None, None, None, None, None, None, xbound

    return TcpSpeedConstraint()


@dataclass(frozen=True, eq=False)
class Timing:
    """Result of the time parametrisation: per row t_s (N,), sd (N,), s (N,), tcp_speed_mps (N,),
    plus what is needed to sample it finely (``sample``)."""

    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    t_s: np.ndarray
    tcp_speed_mps: np.ndarray
    path: object                  # toppra SplineInterpolator q(s)
    compute_s: float
    rows: np.ndarray = None

    @property
    def row_t_s(self) -> np.ndarray:
        return self.t_s[self.rows]

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    def sample(self, dt_s: float = 0.002):
        """Fine samples of the timed trajectory: (t (M,), q (M, J), qd (M, J), qdd (M, J), s (M,))."""
        t = np.arange(0.0, self.t_s[-1], dt_s)
        i = np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.s) - 2)
        tau = t - self.t_s[i]
        s = self.s[i] + self.sd[i] * tau + 0.5 * self.sdd[i] * tau ** 2
        s = np.minimum(s, self.s[i + 1])
        sd = self.sd[i] + self.sdd[i] * tau
        q = self.path(s)
        qs = self.path(s, 1)
        qss = self.path(s, 2)
        return t, q, qs * sd[:, None], qss * (sd ** 2)[:, None] + qs * self.sdd[i][:, None], s


def _gridpoints(s: np.ndarray, v: np.ndarray, dense: np.ndarray, n_sub: int, is_grid: np.ndarray):
    """Grid: the waypoints flagged ``is_grid`` (N,), plus ``n_sub`` - 1 points inside the segments
    flagged ``dense`` (N-1,).  Returns (grid (G,), v per grid point (G,), grid index of every
    waypoint flagged is_grid)."""
    pts, vs, idx = [], [], []
    reps = np.where(dense, n_sub, 1)
    for i in range(len(s)):
        if is_grid[i]:
            idx.append(len(pts))
            pts.append(s[i])
            vs.append(v[i])
        if i < len(s) - 1 and reps[i] > 1:
            f = np.arange(1, reps[i]) / reps[i]
            pts.extend(s[i] + f * (s[i + 1] - s[i]))
            vs.extend([max(v[i], v[i + 1])] * (reps[i] - 1))
    return np.array(pts), np.array(vs), np.array(idx)


def time_path(robot, q: np.ndarray, T_flange_tcp: np.ndarray, v_max_mps: np.ndarray,
              dense: np.ndarray | None = None, n_sub: int = 20, is_grid: np.ndarray | None = None) -> Timing:
    """Time-optimal timing of the joint path through waypoints q (W, J) rad with TCP speed caps
    v_max_mps (W,) m/s.

    dense: (W-1,) segments that get ``n_sub`` - 1 extra grid points (sharp turns: transitions);
    is_grid: (W,) waypoints that are grid points (default all; interpolation-only waypoints, such
    as Cartesian midpoints that keep the joint spline on the straight TCP path, are not).
    ``Timing.rows`` then indexes the grid points of the is_grid waypoints, in order.
    Raises RuntimeError when toppra finds no parametrisation.
    """
    import time
    import toppra
    import toppra.algorithm as algo
    from toppra.constraint import JointAccelerationConstraint, JointVelocityConstraint
    t0 = time.perf_counter()
    s = path_parameter(robot, q, T_flange_tcp)
    path = toppra.SplineInterpolator(s, q)
    if dense is None:
        dense = np.zeros(len(s) - 1, bool)
    if is_grid is None:
        is_grid = np.ones(len(s), bool)
    grid, vg, rows = _gridpoints(s, np.asarray(v_max_mps, np.float64), dense, n_sub, is_grid)
    cons = [JointVelocityConstraint(VEL_SCALE * robot.qd_max_rad_s),
            JointAccelerationConstraint(ACC_SCALE * robot.qdd_max_rad_s2),
            _make_tcp_constraint(robot, T_flange_tcp, vg)]
    inst = algo.TOPPRA(cons, path, gridpoints=grid, solver_wrapper="seidel")
    sdd, sd, _, _ = inst.compute_parameterization(0, 0, return_data=True)
    if sd is None or sdd is None:
        raise RuntimeError("toppra found no time parametrisation")
    sd = np.maximum(np.asarray(sd, np.float64), 0.0)
    s_rows = s[is_grid]
    q_rows = q[is_grid]
    s = grid
    ds = np.diff(s)
    dt = 2 * ds / np.maximum(sd[:-1] + sd[1:], 1e-12)
    t = np.r_[0.0, np.cumsum(dt)]
    # constant sdd per segment consistent with the time stamps
    sdd_seg = (sd[1:] - sd[:-1]) / np.maximum(dt, 1e-12)
    sdd_grid = np.r_[sdd_seg, 0.0]
    qs = path(s_rows, 1)
    h = 1e-4 / max(np.abs(qs).max(), 1e-9)
    dp = (tcp_positions(robot, q_rows + h * qs, T_flange_tcp) - tcp_positions(robot, q_rows - h * qs, T_flange_tcp)) / (2 * h)
    speed = np.linalg.norm(dp, axis=1) * sd[rows]
    return Timing(s=s, sd=sd, sdd=sdd_grid, t_s=t, tcp_speed_mps=speed, path=path,
                  compute_s=time.perf_counter() - t0, rows=rows)
