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
CHECK_FRACTIONS = np.array([0.1, 0.2, 0.35, 0.5, 0.65, 0.8, 0.9, 0.999])   # where the limits are checked inside grid intervals
REFINE_ABOVE = 1.005     # ... and the grid refined where |qd| or |qdd| exceeds this share of its limit
MIN_INTERVAL = 1e-8      # least grid interval (path parameter units, ~m)
LOCAL_HALO = 12          # grid refinement: TOPP-RA re-run on windows this many intervals either side of the new points
END_SPEED_SHARE = 1 - 1e-6   # a window's end speeds, a hair under the old ones (toppra's tolerance)
WINDOW_GROWTH = (0, 3, 15)   # ... grown by these multiples of the halo when its end speeds cannot be kept
MAX_WINDOWS = 400        # ... unless there are more windows than this (then on the whole path)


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


class _LazyModule:
    """Stands in for a module during an import that does not use it yet: the first attribute
    looked up imports the real module (by then out of the way in ``sys.modules``)."""

    def __init__(self, name: str):
        self.__name__ = name

    def __getattr__(self, attr):
        import importlib
        return getattr(importlib.import_module(self.__name__), attr)


def load_toppra() -> None:
    """Import toppra without the matplotlib.pyplot that two of its modules import at load time for
    their plotting helpers only (1-4 s, most of toppra's import): a lazy stand-in is in
    ``sys.modules`` during the import and removed after it, so any later use (toppra's plots,
    the report) loads the real pyplot."""
    import sys
    if "toppra.algorithm" in sys.modules:
        return
    stand_in = {}
    if "matplotlib.pyplot" not in sys.modules:
        stand_in["matplotlib.pyplot"] = _LazyModule("matplotlib.pyplot")
        if "matplotlib" not in sys.modules:
            stand_in["matplotlib"] = _LazyModule("matplotlib")
            stand_in["matplotlib"].__dict__["pyplot"] = stand_in["matplotlib.pyplot"]
    sys.modules.update(stand_in)
    try:
        import toppra  # noqa: F401
        import toppra.algorithm  # noqa: F401
        import toppra.constraint  # noqa: F401
    finally:
        for name, mod in stand_in.items():
            if sys.modules.get(name) is mod:
                del sys.modules[name]


def _make_tcp_constraint(robot, T_flange_tcp, v_max, rate=None):
    """The TCP speed cap as a toppra constraint; rate: optional |dp/ds| (G,) at the grid points,
    already known (``_tcp_rate``), else computed from the FK."""
    from toppra.constraint import LinearConstraint

    class TcpSpeedConstraint(LinearConstraint):
        """x = sd^2 <= v(s)^2 / |dp/ds|^2 at every grid point (v given per grid point)."""

        def __init__(self):
            super().__init__()
            self.dof = robot.n_joints
            self._format_string = "    TCP speed limit\n"

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            r = _tcp_rate(robot, path, gridpoints, T_flange_tcp) if rate is None else rate
            speed2 = np.maximum(r * r, 1e-12)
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
    n_solves: int = 1             # TOPP-RA solves over the whole path
    n_local_solves: int = 0       # ... and over windows of it (grid refinement)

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


class _Window:
    """The part [s_a, s_b] of a toppra path (same spline, so that a window re-solved with the
    speeds of its ends kept fits the rest of the parametrisation)."""

    def __init__(self, path, s_a: float, s_b: float):
        self.path, self.path_interval, self.dof = path, np.array([s_a, s_b]), path.dof

    def __call__(self, s, order=0):
        return self.path(s, order)


def joint_constraints(robot) -> list:
    """toppra's joint velocity and acceleration constraints at VEL_SCALE / ACC_SCALE of the limits
    (made once per path: their constructors format the limits into strings)."""
    load_toppra()
    from toppra.constraint import JointAccelerationConstraint, JointVelocityConstraint
    return [JointVelocityConstraint(VEL_SCALE * robot.qd_max_rad_s),
            JointAccelerationConstraint(ACC_SCALE * robot.qdd_max_rad_s2)]


def _toppra(robot, T_flange_tcp, path, grid, vg, joint_cons, sd_start: float = 0.0, sd_end: float = 0.0, rate=None):
    """sd (G,) at the grid points from TOPP-RA (seidel) with the joint limits ``joint_cons`` and
    the TCP speed caps vg (G,); None when toppra finds no parametrisation with these end speeds
    (raises for the whole path); rate: optional |dp/ds| (G,) at the grid points."""
    import toppra.algorithm as algo
    cons = joint_cons + [_make_tcp_constraint(robot, T_flange_tcp, vg, rate)]
    inst = algo.TOPPRA(cons, path, gridpoints=grid, solver_wrapper="seidel")
    sdd, sd, _, _ = inst.compute_parameterization(sd_start, sd_end, return_data=True)
    if sd is None or sdd is None or not np.isfinite(sd).all():
        if isinstance(path, _Window):
            return None
        raise RuntimeError("toppra found no time parametrisation")
    return np.maximum(np.asarray(sd, np.float64), 0.0)


def _times(grid, sd):
    """(t (G,) s, sdd (G-1,)) for constant sdd per grid interval: dt_i = 2 ds_i / (sd_i + sd_i+1)."""
    dt = 2 * np.diff(grid) / np.maximum(sd[:-1] + sd[1:], 1e-12)
    return np.r_[0.0, np.cumsum(dt)], (sd[1:] - sd[:-1]) / np.maximum(dt, 1e-12)


def _between_failures(robot, path, grid, sd, sdd_seg, s_way, ranges=None) -> np.ndarray:
    """Path parameters to add to the grid: TOPP-RA holds the limits at the start of every grid
    interval (s_i, with its sdd_i); they are checked inside the intervals (``CHECK_FRACTIONS``), at
    their ends (s_i+1 with sdd_i) and at the waypoints s_way, and a point is added at each
    failure, a tenth of its interval away from the interval's ends (a point next to a grid point
    would make a tiny, ill-conditioned interval).  ranges: optional (R, 2) path-parameter ranges,
    the only parts checked (the windows re-solved since the last check)."""
    ds_g = np.diff(grid)
    s_chk = np.r_[(grid[:-1, None] + CHECK_FRACTIONS * ds_g[:, None]).ravel(), s_way]
    if ranges is not None:
        s_chk = s_chk[_in_ranges(s_chk, ranges)]
        if len(s_chk) == 0:
            return s_chk
    j = np.clip(np.searchsorted(grid, s_chk, side="right") - 1, 0, len(grid) - 2)
    x_chk = np.maximum(np.interp(s_chk, grid, sd ** 2), 0.0)     # sd^2 is linear in s per interval
    qs_c = path(s_chk, 1)
    acc_c = np.abs(path(s_chk, 2) * x_chk[:, None] + qs_c * sdd_seg[j][:, None]) / robot.qdd_max_rad_s2
    vel_c = np.abs(qs_c * np.sqrt(x_chk)[:, None]) / robot.qd_max_rad_s
    fail = (acc_c.max(axis=1) > REFINE_ABOVE) | (vel_c.max(axis=1) > REFINE_ABOVE)
    return _off_grid_points(grid, j[fail], s_chk[fail])


def _in_ranges(s: np.ndarray, ranges) -> np.ndarray:
    """(K,) bool: the path parameters s (K,) inside one of the (R, 2) ``ranges``."""
    r = np.asarray(ranges, np.float64).reshape(-1, 2)
    r = r[np.argsort(r[:, 0])]
    k = np.searchsorted(r[:, 0], s, side="right") - 1
    return (k >= 0) & (s <= np.maximum.accumulate(r[:, 1])[np.maximum(k, 0)])


def _off_grid_points(grid: np.ndarray, j: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The new grid points for the misses s (K,) in grid intervals j (K,): each held a tenth of
    its interval away from the interval's ends (a point next to a grid point would make a tiny,
    ill-conditioned interval), sorted, without repeats."""
    lo, hi = grid[j], grid[j + 1]
    return np.unique(np.clip(s, lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo)))


SPEED_BAND = (0.997, 1.003)   # grinding stretches: grid refined where the speed between grid points leaves this share of the cap
TRACK_MIN_INTERVAL = 5e-5     # ... in grid intervals longer than twice this (m of path parameter)


def _speed_misses(robot, T_flange_tcp, path, grid, sd, t, s_way, v_way, track, ranges=None) -> np.ndarray:
    """Path parameters to add to the grid on the tracked stretches (waypoint segments with both
    ends in ``track``, the grinding rows): TOPP-RA caps the TCP speed only at the grid points, and
    between them |dp/ds| can differ from its value there (a joint spline bending through a winding
    pass), so the speed drifts above or below the cap; it is checked at ``CHECK_FRACTIONS`` of
    every grid interval longer than 2 ``TRACK_MIN_INTERVAL`` and a point added at each miss
    (outside ``SPEED_BAND``), as in ``_between_failures``.  ranges: optional (R, 2) path-parameter
    ranges, the only parts checked."""
    seg_ok = track[:-1] & track[1:]
    if not seg_ok.any():
        return np.zeros(0)
    ds_g = np.diff(grid)
    s_chk = (grid[:-1, None] + CHECK_FRACTIONS[:-1] * ds_g[:, None]).ravel()
    seg = np.clip(np.searchsorted(s_way, s_chk, side="right") - 1, 0, len(s_way) - 2)
    keep = seg_ok[seg]
    if ranges is not None:
        keep &= _in_ranges(s_chk, ranges)
    s_chk, seg = s_chk[keep], seg[keep]
    if len(s_chk) == 0:
        return s_chk
    sd_c, _ = _at(grid, sd, t, s_chk)
    ratio = _tcp_rate(robot, path, s_chk, T_flange_tcp) * sd_c / np.minimum(v_way[seg], v_way[seg + 1])
    j = np.clip(np.searchsorted(grid, s_chk, side="right") - 1, 0, len(grid) - 2)
    miss = ((ratio < SPEED_BAND[0]) | (ratio > SPEED_BAND[1])) & (ds_g[j] > 2 * TRACK_MIN_INTERVAL)
    if not miss.any():
        return np.zeros(0)
    return _off_grid_points(grid, j[miss], s_chk[miss])


def _merge(grid, vg, add, v_add):
    """The grid with the points ``add`` (speed caps v_add) joined, without near-duplicates."""
    g = np.r_[grid, add]
    v = np.r_[vg, v_add]
    g, first = np.unique(g, return_index=True)
    v = v[first]
    apart = np.r_[True, np.diff(g) > MIN_INTERVAL]
    if not apart[-1]:                       # the path's end stays; its near-duplicate goes
        apart[-1], apart[-2] = True, False
    return g[apart], v[apart]


def _local_resolve(robot, T_flange_tcp, path, grid, sd, grid2, vg2, add, joint_cons, halo: int = LOCAL_HALO):
    """sd on grid2 (grid plus the points ``add``): TOPP-RA re-run only on windows of grid2 around
    the added points (``halo`` old grid intervals either side, overlapping windows merged), each
    keeping the old speeds at its ends; outside the windows the old solution stands (grid2
    contains every old grid point).  Returns (sd2 (G2,), windows solved, their (R, 2) path-parameter
    ranges), or (None, n, None) when a window found no parametrisation with its end speeds."""
    j = np.clip(np.searchsorted(grid, add, side="right") - 1, 0, len(grid) - 2)
    a = np.clip(np.unique(j) - halo, 0, len(grid) - 1)
    b = np.clip(np.unique(j) + 1 + halo, 0, len(grid) - 1)
    # merge overlapping windows [a, b] (old grid indices)
    starts, ends = [a[0]], [b[0]]
    for lo, hi in zip(a[1:], b[1:]):
        if lo <= ends[-1]:
            ends[-1] = max(ends[-1], hi)
        else:
            starts.append(lo)
            ends.append(hi)
    if len(starts) > MAX_WINDOWS:
        return None, 0, None
    sd2 = np.sqrt(np.maximum(np.interp(grid2, grid, sd ** 2), 0.0))
    old = np.searchsorted(grid2, grid)
    old = np.minimum(old, len(grid2) - 1)
    exact = np.abs(grid2[old] - grid) <= MIN_INTERVAL
    if not exact.all():
        return None, 0, None
    n, solved = 0, []
    rate = _tcp_rate(robot, path, grid2, T_flange_tcp)     # one batched FK for every window
    for lo, hi in zip(starts, ends):
        for grow in WINDOW_GROWTH:            # a window whose old end speeds cannot be kept grows
            ia, ib = old[max(lo - grow * halo, 0)], old[min(hi + grow * halo, len(grid) - 1)]
            w = _toppra(robot, T_flange_tcp, _Window(path, grid2[ia], grid2[ib]), grid2[ia:ib + 1], vg2[ia:ib + 1],
                        joint_cons, sd_start=float(sd2[ia]) * END_SPEED_SHARE, sd_end=float(sd2[ib]) * END_SPEED_SHARE,
                        rate=rate[ia:ib + 1])
            n += 1
            if w is not None:
                sd2[ia:ib + 1] = w
                solved.append((grid2[ia], grid2[ib]))
                break
        else:
            return None, n, None
    return sd2, n, np.array(solved)


def time_path(robot, q: np.ndarray, T_flange_tcp: np.ndarray, v_max_mps: np.ndarray,
              dense: np.ndarray | None = None, n_sub: int = 20, is_grid: np.ndarray | None = None,
              coarse: np.ndarray | None = None, max_refine: int = 6, track: np.ndarray | None = None) -> Timing:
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
    the grid points).  TOPP-RA then runs again only on windows around the new points, keeping the
    speeds at the windows' ends (``_local_resolve``; the whole path only if a window cannot), at
    most ``max_refine`` times.  track: (W,) bool waypoints (the grinding rows and the points between
    them) where the TCP should run at its cap: the grid is refined there also where the speed
    between grid points leaves ``SPEED_BAND`` of the cap (``_speed_misses``).
    Raises RuntimeError when toppra finds no parametrisation.
    """
    import time
    load_toppra()
    import toppra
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
    cm = coarse[row_idx]
    qs_r, qss_r = path(s_rows, 1), path(s_rows, 2)
    rate_r = _tcp_rate(robot, path, s_rows, T_flange_tcp)
    grid, vg, _ = _gridpoints(s, v_all, dense, n_sub, is_grid & ~coarse)
    joint_cons = joint_constraints(robot)
    sd = _toppra(robot, T_flange_tcp, path, grid, vg, joint_cons)
    n_solves, n_local, changed = 1, 0, None
    for it in range(max_refine + 1):
        t, sdd_seg = _times(grid, sd)
        sd_r, _ = _at(grid, sd, t, s_rows)
        add = _between_failures(robot, path, grid, sd, sdd_seg, s, changed)
        if track is not None:
            add = np.r_[add, _speed_misses(robot, T_flange_tcp, path, grid, sd, t, s, v_all,
                                           np.asarray(track, bool), changed)]
        if cm.any():
            # left-out rows that break a limit or the TCP speed cap join the grid with their neighbours
            i = np.clip(np.searchsorted(grid, s_rows, side="right") - 1, 0, len(grid) - 2)
            vel = np.abs(qs_r * sd_r[:, None]) / robot.qd_max_rad_s
            acc = np.abs(qss_r * (sd_r ** 2)[:, None] + qs_r * sdd_seg[i][:, None]) / robot.qdd_max_rad_s2
            over = cm & ((vel.max(axis=1) > VEL_SCALE + 0.002) | (acc.max(axis=1) > ACC_SCALE + 0.01)
                         | (rate_r * sd_r > v_all[row_idx] * 1.002))
            near = np.unique(np.clip((np.flatnonzero(over)[:, None] + np.arange(-3, 4)).ravel(), 0, len(row_idx) - 1))
            near = near[cm[near]]
            cm[near] = False
            add = np.r_[add, s_rows[near]]
        if len(add) == 0 or it == max_refine:
            break
        seg = np.clip(np.searchsorted(s, add, side="right") - 1, 0, len(s) - 2)
        grid2, vg2 = _merge(grid, vg, add, np.maximum(v_all[seg], v_all[seg + 1]))
        sd2, n, changed = _local_resolve(robot, T_flange_tcp, path, grid, sd, grid2, vg2, add, joint_cons)
        n_local += n
        if sd2 is None:                          # a window could not keep its end speeds: solve it all
            sd2 = _toppra(robot, T_flange_tcp, path, grid2, vg2, joint_cons)
            n_solves += 1
        grid, vg, sd = grid2, vg2, sd2
    t, sdd_seg = _times(grid, sd)
    sdd_grid = np.r_[sdd_seg, 0.0]
    sd_r, t_r = _at(grid, sd, t, s_rows)
    speed = rate_r * sd_r
    return Timing(s=grid, sd=sd, sdd=sdd_grid, t_s=t, tcp_speed_mps=speed, path=path,
                  compute_s=time.perf_counter() - t0, row_s=s_rows, row_t=t_r, n_solves=n_solves,
                  n_local_solves=n_local)
