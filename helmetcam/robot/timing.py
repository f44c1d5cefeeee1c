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
CHECK_FRACTIONS = np.array([0.25, 0.5, 0.75, 0.9, 0.999])   # where the limits are checked inside grid intervals
REFINE_ABOVE = 1.005     # ... and the grid refined where |qd| or |qdd| exceeds this share of its limit


def tcp_positions(robot, q, T_flange_tcp) -> np.ndarray:
    T = robot.fk(q)
    return T[:, :3, 3] + T[:, :3, :3] @ T_flange_tcp[:3, 3]


PATH_PARAMETER = "tcp"


def path_parameter(robot, q, T_flange_tcp, joint_scale_m: float = 0.01) -> np.ndarray:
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
    """Result of the time parametrisation: on the TOPP-RA grid s (G,), sd (G,), sdd (G,) (constant
    per grid segment), t_s (G,); per row (the ``is_grid`` waypoints, R) row_s (R,), row_t (R,) s
    and tcp_speed_mps (R,) m/s; plus what is needed to sample it finely (``sample``)."""

    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    t_s: np.ndarray
    tcp_speed_mps: np.ndarray
    path: object                  # toppra SplineInterpolator q(s)
    compute_s: float
    row_s: np.ndarray = None
    row_t: np.ndarray = None
    n_solves: int = 1

    @property
    def row_t_s(self) -> np.ndarray:
        return self.row_t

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
    flagged ``dense`` (N-1,) (bool), or dense[i] - 1 points (int).  Returns (grid (G,), v per grid
    point (G,), grid index of every waypoint flagged is_grid)."""
    pts, vs, idx = [], [], []
    reps = np.where(dense, n_sub, 1) if dense.dtype == bool else np.maximum(dense, 1)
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


def _at(s_grid, sd, t, s_q):
    """sd and t at path parameters s_q (Q,) inside the grid: constant sdd per grid segment makes
    sd^2 linear in s, and t = t_i + 2 (s - s_i) / (sd_i + sd)."""
    i = np.clip(np.searchsorted(s_grid, s_q, side="right") - 1, 0, len(s_grid) - 2)
    sd_q = np.sqrt(np.maximum(np.interp(s_q, s_grid, sd ** 2), 0.0))
    t_q = t[i] + 2 * (s_q - s_grid[i]) / np.maximum(sd[i] + sd_q, 1e-12)
    exact = np.isclose(s_q, s_grid[i], rtol=0, atol=1e-12)
    t_q[exact] = t[i][exact]
    return sd_q, t_q


def _tcp_rate(robot, path, s_q, T_flange_tcp):
    """|dp/ds| (Q,) at path parameters s_q: directional derivative of the TCP position along q'(s)."""
    q = path(s_q)
    qs = path(s_q, 1)
    h = 1e-4 / max(np.abs(qs).max(), 1e-9)
    dp = (tcp_positions(robot, q + h * qs, T_flange_tcp) - tcp_positions(robot, q - h * qs, T_flange_tcp)) / (2 * h)
    return np.linalg.norm(dp, axis=1)


def time_path(robot, q: np.ndarray, T_flange_tcp: np.ndarray, v_max_mps: np.ndarray,
              dense: np.ndarray | None = None, n_sub: int = 20, is_grid: np.ndarray | None = None,
              coarse: np.ndarray | None = None, max_refine: int = 3) -> Timing:
    """Time-optimal timing of the joint path through waypoints q (W, J) rad with TCP speed caps
    v_max_mps (W,) m/s.

    dense: (W-1,) segments that get ``n_sub`` - 1 extra grid points (sharp turns: transitions),
    or (int) the number of grid intervals of each segment;
    is_grid: (W,) row waypoints (default all; interpolation-only waypoints, such as the points
    that keep the joint spline on the smooth TCP curve, are not);
    coarse: (W,) rows that may be left out of the TOPP-RA grid (inner rows of grinding passes,
    where the speed is the constant feed): they are timed from the grid (``_at``).  Where a left-out
    row would then break a joint velocity/acceleration limit or the TCP speed cap, it and its
    neighbours join the grid; so do the points inside grid intervals (``CHECK_FRACTIONS``, and the
    waypoints) where the sampled motion breaks a joint limit (TOPP-RA enforces the limits only at
    the grid points); then TOPP-RA runs again (at most ``max_refine`` times).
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
    coarse = np.zeros(len(s), bool) if coarse is None else (np.asarray(coarse, bool) & is_grid)
    v_all = np.asarray(v_max_mps, np.float64)
    row_idx = np.flatnonzero(is_grid)
    s_rows = s[row_idx]
    qs_r, qss_r = path(s_rows, 1), path(s_rows, 2)
    rate_r = _tcp_rate(robot, path, s_rows, T_flange_tcp)
    n_solves = 0
    extra = np.zeros(0)                        # grid points added where the limits were exceeded between points
    while True:
        keep = is_grid & ~coarse
        grid, vg, _ = _gridpoints(s, v_all, dense, n_sub, keep)
        if len(extra):
            seg = np.clip(np.searchsorted(s, extra, side="right") - 1, 0, len(s) - 2)
            grid = np.r_[grid, extra]
            vg = np.r_[vg, np.maximum(v_all[seg], v_all[seg + 1])]
            grid, first = np.unique(grid, return_index=True)
            vg = vg[first]
        cons = [JointVelocityConstraint(VEL_SCALE * robot.qd_max_rad_s),
                JointAccelerationConstraint(ACC_SCALE * robot.qdd_max_rad_s2),
                _make_tcp_constraint(robot, T_flange_tcp, vg)]
        inst = algo.TOPPRA(cons, path, gridpoints=grid, solver_wrapper="seidel")
        sdd, sd, _, _ = inst.compute_parameterization(0, 0, return_data=True)
        n_solves += 1
        if sd is None or sdd is None:
            raise RuntimeError("toppra found no time parametrisation")
        sd = np.maximum(np.asarray(sd, np.float64), 0.0)
        ds = np.diff(grid)
        dt = 2 * ds / np.maximum(sd[:-1] + sd[1:], 1e-12)
        t = np.r_[0.0, np.cumsum(dt)]
        sdd_seg = (sd[1:] - sd[:-1]) / np.maximum(dt, 1e-12)   # constant sdd per segment, consistent with t
        sdd_grid = np.r_[sdd_seg, 0.0]
        sd_r, t_r = _at(grid, sd, t, s_rows)
        # TOPP-RA holds the limits at the start of every grid interval (s_i, with its sdd_i); check
        # them inside the intervals and at their ends too (s_i+1 with sdd_i) and the waypoints inside
        # intervals, and add the points where they fail to the grid
        ds_g = np.diff(grid)
        s_chk = np.r_[(grid[:-1, None] + CHECK_FRACTIONS * ds_g[:, None]).ravel(), s]
        j = np.clip(np.searchsorted(grid, s_chk, side="right") - 1, 0, len(grid) - 2)
        x_chk = np.maximum(np.interp(s_chk, grid, sd ** 2), 0.0)     # sd^2 is linear in s per interval
        qs_c = path(s_chk, 1)
        acc_c = np.abs(path(s_chk, 2) * x_chk[:, None] + qs_c * sdd_seg[j][:, None]) / robot.qdd_max_rad_s2
        vel_c = np.abs(qs_c * np.sqrt(x_chk)[:, None]) / robot.qd_max_rad_s
        fail = (acc_c.max(axis=1) > REFINE_ABOVE) | (vel_c.max(axis=1) > REFINE_ABOVE)
        add = np.unique(np.minimum(s_chk[fail], grid[j[fail] + 1] - 1e-9))
        between = len(add) > 0
        cm = coarse[row_idx]
        if (not cm.any() and not between) or n_solves > max_refine:
            break
        extra = np.r_[extra, add]
        if not cm.any():
            continue
        i = np.clip(np.searchsorted(grid, s_rows, side="right") - 1, 0, len(grid) - 2)
        vel = np.abs(qs_r * sd_r[:, None]) / robot.qd_max_rad_s
        acc = np.abs(qss_r * (sd_r ** 2)[:, None] + qs_r * sdd_seg[i][:, None]) / robot.qdd_max_rad_s2
        over = cm & ((vel.max(axis=1) > VEL_SCALE + 0.002) | (acc.max(axis=1) > ACC_SCALE + 0.01)
                     | (rate_r * sd_r > v_all[row_idx] * 1.002))
        if not over.any():
            if between:
                continue
            break
        bad = np.flatnonzero(over)
        near = np.unique(np.clip((bad[:, None] + np.arange(-3, 4)).ravel(), 0, len(row_idx) - 1))
        coarse[row_idx[near]] = False
    speed = rate_r * sd_r
    return Timing(s=grid, sd=sd, sdd=sdd_grid, t_s=t, tcp_speed_mps=speed, path=path,
                  compute_s=time.perf_counter() - t0, row_s=s_rows, row_t=t_r, n_solves=n_solves)
