"""Waypoints of the joint path between the rows, for the collision check and TOPP-RA timing.

Inside grinding passes: points on a smooth (C2) TCP curve through the rows
(``smooth_cartesian_points``); off the part: the planner's straight Cartesian transitions
(``transition_points``) and lifted reconfigurations (``off_part_points``); which rows TOPP-RA may
leave out of its grid (``coarse_rows``).
"""

from __future__ import annotations

import numpy as np

from ..types import CONTACT
from . import feasibility as F

DEG = np.pi / 180


def smooth_cartesian_points(robot, T_flange_tcp, T_flange, q, branch, seg_contact, n_seg):
    """Joint vectors inside the contact segments on a smooth TCP curve through the rows.

    Per run of consecutive contact segments (one pass), the TCP positions of the rows are
    interpolated by a C2 cubic spline p(c) in the chord length c and the tool rotations by a
    C2 rotation spline in the curve's arc length (``_arc_lengths``); segment i gets ``n_seg[i]`` - 1 points at equal steps of c, solved by
    IK on the segment's branch (nearest the joint-space interpolation of its ends; that
    interpolation is used where the IK fails).  A polyline through the rows has a corner at
    every row, which no C2 joint spline can follow at constant TCP speed; the smooth curve can.
    Returns (seg (M,), f (M,), q (M, J)) with f the fraction of the segment's chord parameter.
    """
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import Rotation, RotationSpline
    T_tcp = T_flange @ T_flange_tcp
    P = T_tcp[:, :3, 3]
    segs, fs, poses = [], [], []
    idx = np.flatnonzero(seg_contact)
    if len(idx) == 0:
        return np.zeros(0, int), np.zeros(0), np.zeros((0, q.shape[1]))
    breaks = np.flatnonzero(np.diff(idx) != 1) + 1
    for run in np.split(idx, breaks):
        rows = np.r_[run, run[-1] + 1]
        c = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P[rows], axis=0), axis=1))]
        if (np.diff(c) <= 1e-9).any():
            c = np.r_[0.0, np.cumsum(np.maximum(np.diff(c), 1e-9))]
        k = n_seg[run]
        sg = np.repeat(run, k - 1)
        f = np.concatenate([np.arange(1, m) / m for m in k])
        cq = c[np.repeat(np.arange(len(run)), k - 1)] + f * np.diff(c)[np.repeat(np.arange(len(run)), k - 1)]
        if len(rows) >= 3:
            spl = CubicSpline(c, P[rows], bc_type="not-a-knot" if len(rows) >= 4 else "natural")
            ps = spl(cq)
            a, aq = _arc_lengths(spl, c, cq)
        else:
            ps = P[rows[0]] + (cq / c[-1])[:, None] * (P[rows[1]] - P[rows[0]])
            a, aq = c, cq
        # the rotations in the curve's own arc length: in the chord parameter c they would turn
        # unevenly per millimetre where |dp/dc| varies (+-10 % on a winding pass), a wrist-joint
        # ripple that the TCP, far from the wrist, turns into a speed ripple
        rs = RotationSpline(a, Rotation.from_matrix(T_tcp[rows, :3, :3]))(aq).as_matrix()
        Tm = np.zeros((len(cq), 4, 4))
        Tm[:, :3, :3] = rs
        Tm[:, :3, 3] = ps
        Tm[:, 3, 3] = 1
        segs.append(sg); fs.append(f); poses.append(Tm)
    seg = np.concatenate(segs)
    f = np.concatenate(fs)
    Tf = np.concatenate(poses) @ np.linalg.inv(T_flange_tcp)
    qs, ok = robot.ik_all(Tf)
    b = np.minimum(branch[seg], qs.shape[1] - 1)
    qm = qs[np.arange(len(seg)), b]
    ref = (1 - f)[:, None] * q[seg] + f[:, None] * q[seg + 1]
    qm = ref + F._wrap(qm - ref)
    bad = ~ok[np.arange(len(seg)), b] | (np.abs(qm - ref).max(axis=1) > 0.2)
    qm[bad] = ref[bad]
    return seg, f, qm


def _arc_lengths(spl, c: np.ndarray, cq: np.ndarray, n: int = 8):
    """Arc length of the spline curve spl (a scipy CubicSpline p(c), (3,) values) at its knots c
    (R,) and at the parameters cq (M,) inside [c[0], c[-1]]: Gauss-Legendre quadrature of |p'(c)|
    with ``n`` nodes per knot interval, and per point from the interval's start.
    Returns (a (R,), aq (M,)) metres."""
    x, w = np.polynomial.legendre.leggauss(n)
    d = spl.derivative()

    def piece(lo, hi):
        h = 0.5 * (hi - lo)
        t = (lo + hi)[:, None] * 0.5 + h[:, None] * x[None, :]
        return h * (np.linalg.norm(d(t.ravel()), axis=1).reshape(t.shape) @ w)

    a = np.r_[0.0, np.cumsum(piece(c[:-1], c[1:]))]
    i = np.clip(np.searchsorted(c, cq, side="right") - 1, 0, len(c) - 2)
    return a, a[i] + piece(c[i], cq)


def transition_points(robot, T_flange, q, branch, mask, margin_rad: float = 2 * DEG, step_m: float = 0.02,
                      step_rad: float = 5 * DEG, joint_step_rad: float = 5 * DEG, max_n: int = 32):
    """Joint vectors inside the ``mask`` segments (off the part) on the planner's Cartesian move.

    A transition (lift, move across, lower) is a straight TCP line with the tool rotating
    uniformly (slerp) between its rows, clear of the part by design; a joint-space
    interpolation of a long step with a large reorientation can swing the wrist through the
    part instead.  Segment i gets n_i - 1 points (at most ``step_m`` of flange travel,
    ``step_rad`` of rotation, ``joint_step_rad`` of joint motion between them), solved by IK on
    the segment's branch and unwrapped along the segment; where the IK fails, a joint comes
    closer than ``margin_rad`` to a limit, a step jumps (a singularity) or the chain does not
    arrive at q[i + 1] (another turn of a wrist joint), the segment gets no points.
    T_flange (N, 4, 4), q (N, J), branch (N,), mask (N-1,) bool.  Returns (seg (M,), f (M,), q (M, J)).
    """
    from scipy.spatial.transform import Rotation
    J = q.shape[1]
    idx = np.flatnonzero(mask & (branch[:-1] == branch[1:]))
    if len(idx) == 0:
        return np.zeros(0, int), np.zeros(0), np.zeros((0, J))
    Ra, Rb = T_flange[idx, :3, :3], T_flange[idx + 1, :3, :3]
    rv = Rotation.from_matrix(np.swapaxes(Ra, 1, 2) @ Rb).as_rotvec()
    dist = np.linalg.norm(T_flange[idx + 1, :3, 3] - T_flange[idx, :3, 3], axis=1)
    need = np.maximum.reduce([dist / step_m, np.linalg.norm(rv, axis=1) / step_rad,
                              np.abs(q[idx + 1] - q[idx]).max(axis=1) / joint_step_rad])
    n = np.clip(np.ceil(need), 1, max_n).astype(int)
    keep = n > 1
    idx, n, rv = idx[keep], n[keep], rv[keep]
    if len(idx) == 0:
        return np.zeros(0, int), np.zeros(0), np.zeros((0, J))
    sg = np.repeat(np.arange(len(idx)), n - 1)
    f = np.concatenate([np.arange(1, m) / m for m in n])
    i = idx[sg]
    Tm = np.zeros((len(sg), 4, 4))
    Tm[:, :3, :3] = T_flange[i, :3, :3] @ Rotation.from_rotvec(f[:, None] * rv[sg]).as_matrix()
    Tm[:, :3, 3] = (1 - f)[:, None] * T_flange[i, :3, 3] + f[:, None] * T_flange[i + 1, :3, 3]
    Tm[:, 3, 3] = 1
    qs, ok = robot.ik_all(Tm)
    b = np.minimum(branch[i], qs.shape[1] - 1)
    qm = qs[np.arange(len(sg)), b]
    okm = ok[np.arange(len(sg)), b]
    lo, hi = robot.q_min_rad + margin_rad, robot.q_max_rad - margin_rad
    out_s, out_f, out_q = [], [], []
    starts = np.r_[0, np.cumsum(n - 1)]
    for k, seg_i in enumerate(idx):
        a, e = starts[k], starts[k + 1]
        if not okm[a:e].all():
            continue
        chain = np.unwrap(np.vstack([q[seg_i], qm[a:e], q[seg_i + 1]]), axis=0)
        if (np.abs(chain[-1] - q[seg_i + 1]) > 1e-6).any() or (np.abs(np.diff(chain, axis=0)) > 0.5).any() \
                or (chain < lo).any() or (chain > hi).any():
            continue
        out_s.append(np.full(e - a, seg_i))
        out_f.append(f[a:e])
        out_q.append(chain[1:-1])
    if not out_s:
        return np.zeros(0, int), np.zeros(0), np.zeros((0, J))
    return np.concatenate(out_s), np.concatenate(out_f), np.vstack(out_q)


RECONFIG_LIFT_M = 0.15     # a branch change or unwinding between passes happens this far off the part ...
RECONFIG_LIFTS_M = (RECONFIG_LIFT_M, 0.12, 0.10)   # ... or, where the arm cannot lift that far, the first of these
RECONFIG_MIN_RAD = 30 * DEG  # ... when a joint moves more than this in one step
RECONFIG_STEP_RAD = 10 * DEG  # joint step between the points of the swing


def off_part_points(robot, T_flange_tcp, T_flange, q, branch, mask, margin_rad: float = 2 * DEG):
    """Joint vectors inside the ``mask`` segments (off the part): the Cartesian points of the
    transitions (``transition_points``), and for a large joint step that has none (a branch
    change or a joint unwinding by a turn, usually where a pass starts) two points lifted
    ``RECONFIG_LIFT_M`` (or less, ``RECONFIG_LIFTS_M``) back along the tool axis at both ends, so that the arm swings into the
    new posture away from the part (lift on the old posture, swing in joint space, lower on the
    new one; ``reconfiguration_lifts``).  Returns (seg (M,), f (M,), q (M, J)) as ``transition_points``."""
    seg, f, qv = transition_points(robot, T_flange, q, branch, mask, margin_rad)
    idx, q_up = reconfiguration_lifts(robot, T_flange_tcp, T_flange, q, branch, mask, seg, margin_rad)
    if len(idx) == 0:
        return seg, f, qv
    # the swing between the lifted points is a joint-space line (points every RECONFIG_STEP_RAD,
    # so the spline through the waypoints follows it instead of overshooting a long step)
    segs, fs, qs_out = [seg], [f], [qv]
    for i, (qa, qb) in zip(idx, q_up):
        m = max(1, int(np.ceil(np.abs(qb - qa).max() / RECONFIG_STEP_RAD)))
        w = np.arange(m + 1) / m
        segs.append(np.full(m + 1, i))
        fs.append(0.25 + 0.5 * w)
        qs_out.append(qa + w[:, None] * (qb - qa))
    return np.concatenate(segs), np.concatenate(fs), np.vstack(qs_out)


def reconfiguration_lifts(robot, T_flange_tcp, T_flange, q, branch, mask, cartesian_segments,
                          margin_rad: float = 2 * DEG):
    """The lifted ends of the reconfigurations: ``mask`` segments with a joint step above
    ``RECONFIG_MIN_RAD`` and no Cartesian points (``cartesian_segments``, from
    ``transition_points``), where IK on each end's branch, lifted back along the tool axis by the
    first of ``RECONFIG_LIFTS_M`` that works, stays within the limits and near the row's joints.
    The robot programs use the same points (lift on the old posture, joint move, lower on the new
    one).  Returns (idx (S,) segment indices, q_up (S, 2, J) rad: lifted joints at both ends)."""
    J = q.shape[1]
    big = mask & (np.abs(np.diff(q, axis=0)).max(axis=1) > RECONFIG_MIN_RAD)
    big[np.asarray(cartesian_segments, int)] = False
    todo = np.flatnonzero(big)
    found_i, found_q = [], []
    for lift_m in RECONFIG_LIFTS_M:
        if len(todo) == 0:
            break
        ends = np.stack([todo, todo + 1], axis=1)                 # (S, 2) rows at both ends
        T = T_flange[ends].copy()
        lift = -(T[..., :3, :3] @ T_flange_tcp[:3, 2])            # away from the part, along the tool axis
        T[..., :3, 3] += lift_m * lift
        qs, ok = robot.ik_all(T.reshape(-1, 4, 4))
        rows = ends.ravel()
        b = np.minimum(branch[rows], qs.shape[1] - 1)
        q_up = qs[np.arange(len(rows)), b]
        q_up = q[rows] + F._wrap(q_up - q[rows])                  # the turn of the row it lifts from
        good = ok[np.arange(len(rows)), b] & (np.abs(q_up - q[rows]).max(axis=1) < 0.5) \
            & (q_up >= robot.q_min_rad + margin_rad).all(axis=1) & (q_up <= robot.q_max_rad - margin_rad).all(axis=1)
        good = good.reshape(-1, 2).all(axis=1)
        found_i.append(todo[good])
        found_q.append(q_up.reshape(-1, 2, J)[good])
        todo = todo[~good]
    if not found_i:
        return np.zeros(0, int), np.zeros((0, 2, J))
    idx, q_up = np.concatenate(found_i), np.concatenate(found_q)
    order = np.argsort(idx)
    return idx[order], q_up[order]


def segment_subdivisions(T_flange, T_flange_tcp, mask, q=None, min_n: int = 4, max_n: int = 24,
                         step_rad: float = 2 * DEG, step_m: float = 0.0005, joint_step_rad: float = 0.4 * DEG) -> np.ndarray:
    """(N-1,) number of spline pieces per segment: ``mask`` segments get enough Cartesian points
    for at most ``step_rad`` of tool rotation, ``step_m`` of TCP travel and (given q)
    ``joint_step_rad`` of joint motion between them."""
    from scipy.spatial.transform import Rotation
    n = np.ones(len(T_flange) - 1, int)
    i = np.flatnonzero(mask)
    if len(i):
        Ta = T_flange[i] @ T_flange_tcp
        Tb = T_flange[i + 1] @ T_flange_tcp
        ang = np.linalg.norm(Rotation.from_matrix(np.swapaxes(Ta[:, :3, :3], 1, 2) @ Tb[:, :3, :3]).as_rotvec(), axis=1)
        d = np.linalg.norm(Tb[:, :3, 3] - Ta[:, :3, 3], axis=1)
        need = np.maximum(ang / step_rad, d / step_m)
        if q is not None:
            need = np.maximum(need, np.abs(q[i + 1] - q[i]).max(axis=1) / joint_step_rad)
        n[i] = np.clip(np.ceil(need), min_n, max_n).astype(int)
    return n


N_SUB = 20              # TOPP-RA grid intervals per off-part segment between two rows
COARSE_STEP = 4         # inner grinding rows: every COARSE_STEP-th row is a TOPP-RA grid point
COARSE_END_ROWS = 8     # ... except the first and last rows of each pass (speed ramps), all on the grid


def coarse_rows(kind, pass_index) -> np.ndarray:
    """(N,) rows that TOPP-RA may leave out of its grid: inner rows of grinding passes (constant
    feed), all but every ``COARSE_STEP``-th, keeping ``COARSE_END_ROWS`` at both ends of each run of
    contact rows.  ``timing.time_path`` adds rows back where the limits need them."""
    kind, pi = np.asarray(kind), np.asarray(pass_index)
    c = kind == CONTACT
    n = len(kind)
    start = np.r_[True, (pi[1:] != pi[:-1]) | ~c[:-1]] & c
    run_id = np.cumsum(start) - 1
    out = np.zeros(n, bool)
    if not c.any():
        return out
    idx = np.flatnonzero(c)
    first = np.flatnonzero(start)
    k = idx - first[run_id[idx]]
    length = np.bincount(run_id[idx])
    to_end = length[run_id[idx]] - 1 - k
    out[idx] = (k >= COARSE_END_ROWS) & (to_end >= COARSE_END_ROWS) & (k % COARSE_STEP != 0)
    return out
