"""IK candidates over the whole path, per-point checks, and the choice of branch and tool angle.

For every tool-path point i, every candidate rotation gamma_k about the tool axis (a disc grinder
is symmetric about it) and every IK branch b, the analytic IK gives a joint vector
q[i, k, b].  Each candidate is checked (reach, joint limits with margin, distance to the wrist,
elbow and shoulder singularities) and scored; then a dynamic programme (Viterbi) over the path
picks one candidate per point so that

* the branch b is constant inside a pass (no elbow/wrist/shoulder flip while grinding),
* gamma changes by at most one step between neighbouring points (a pass without such a chain
  may turn it freely on the long off-part moves of its transition, ``free_turn_rows``: a retract
  over the part turns the tool from the normal to straight down and back),
* the sum of node costs (closeness to limits and singularities) and step costs (the least time
  a joint step needs at the velocity limits, max_j |dq_j| / qd_max_j) is minimal.

The chosen tool angle is then smoothed along each pass and the IK re-solved on the chosen branch,
joints with more than one turn of range are unwound (2 pi shifts) along the path.

Tool tilt (cell ``[process] tilt_deg = [lo, hi]``, hi > 0).  Model: a disc grinder with the disc's
working edge on the path point.  Frames: the contact frame C at the point is R_ref Rz(gamma)
(z_C = -normal into the part, x_C along the transported feed frame turned by gamma); the disc frame
D (z_D the disc axis, origin at the disc centre on its face) is C Ry(alpha) translated by R along
x_D, so the disc axis is tilted by alpha from the normal, the disc rises from the point at alpha
above the tangent plane towards +x_C and the point is the disc rim point (-R, 0, 0) in D.  The TCP
of a tilted cell is that rim point with D's orientation (``Cell.T_flange_tcp`` =
T_flange_disc @ Trans(-R, 0, 0)), so TCP positions stay on the path (the feed is the contact
point's) and the TCP orientation is the tilted one.  The tilt is a per-pass freedom: candidates
for every tilt on the cell's grid are folded into the branch axis, which the programme keeps
constant inside a pass.  Tilt [0, 0] (the default) is the face-contact model: TCP at the disc centre,
tool axis along -normal, computed exactly as without this feature.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

W_NODE = 0.02       # weight of the node cost (dimensionless closeness to limits/singularities)
W_GAMMA = 0.02      # cost of one tool-angle step between neighbouring points
W_FLIP = 5.0        # cost of a branch change at a pass boundary
W_DIR = 0.02        # preference for the tool body (flange) pointing back towards the robot
SOFT_LIMIT_RAD = 20 * np.pi / 180
SOFT_SING = np.sin(20 * np.pi / 180)
SOFT_SHOULDER_M = 0.15
FREE_TURN_STEP_M = 0.01   # a move between two transition rows longer than this is off the part (the
                          # lead rows are 1.5 mm apart, the lift 5 mm): the tool angle turns freely there


def _wrap(a):
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def reference_rotations(toolpath) -> np.ndarray:
    """(N, 3, 3) tool frames (scan frame) with z = -normal and x transported along the path.

    x is carried from point to point by projecting the previous x onto the next tangent plane
    (a discrete rotation-minimising frame), so a constant tool angle gamma means "no twist about
    the tool axis"; it starts along the first feed direction.  The free angle gamma is added on
    top of this frame.
    """
    z = -np.asarray(toolpath.normals, np.float64)
    f = np.asarray(toolpath.feeds, np.float64)
    n = len(z)
    x = np.empty_like(z)
    xi = f[0] - (f[0] @ z[0]) * z[0] if n else np.zeros(3)
    for i in range(n):
        zi = z[i]
        v = xi - (xi @ zi) * zi
        nv = np.sqrt(v @ v)
        if nv < 1e-6:                      # tool axis turned onto x: restart from the feed
            v = f[i] - (f[i] @ zi) * zi
            nv = np.sqrt(v @ v)
        xi = v / nv
        x[i] = xi
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


def _rot_z(gammas: np.ndarray) -> np.ndarray:
    """(K, 3, 3) rotations about z by the angles gammas (K,), radians."""
    c, s = np.cos(gammas), np.sin(gammas)
    Rz = np.zeros((len(gammas), 3, 3))
    Rz[:, 0, 0] = c
    Rz[:, 0, 1] = -s
    Rz[:, 1, 0] = s
    Rz[:, 1, 1] = c
    Rz[:, 2, 2] = 1
    return Rz


def _rot_y(alphas: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotations about y by the angles alphas (T,), radians."""
    c, s = np.cos(alphas), np.sin(alphas)
    Ry = np.zeros((len(alphas), 3, 3))
    Ry[:, 0, 0] = c
    Ry[:, 0, 2] = s
    Ry[:, 2, 0] = -s
    Ry[:, 2, 2] = c
    Ry[:, 1, 1] = 1
    return Ry


def flange_targets(toolpath, T_base_scan, T_flange_tcp, R_ref, gammas, per_point: bool = False,
                   tilts=None) -> np.ndarray:
    """(N, K, 4, 4) T_base_flange for every point and tool angle gamma_k (radians).

    per_point: ``gammas`` is (N,), one angle per point; returns (N, 1, 4, 4).
    tilts: None (no tilt: the TCP frame is the contact frame R_ref Rz(gamma)), or the tool tilts
    alpha (T,) radians (per_point: (N,)): the TCP frame is R_ref Rz(gamma) Ry(alpha), its z axis
    (the disc axis) tilted by alpha from -normal towards the frame's x; the TCP stays on the path
    point (for a tilted cell it is the disc's working edge, ``Cell.T_flange_tcp``).  Without
    per_point the targets are (N, K * T, 4, 4), tool angle major (index k * T + t)."""
    Rbs, tbs = T_base_scan[:3, :3], T_base_scan[:3, 3]
    Rft, tft = T_flange_tcp[:3, :3], T_flange_tcp[:3, 3]
    p = np.asarray(toolpath.positions_m) @ Rbs.T + tbs
    Rz = _rot_z(np.asarray(gammas, np.float64))
    if tilts is not None:
        Ry = _rot_y(np.asarray(tilts, np.float64))
        Rz = Rz @ Ry if per_point else np.einsum("kij,tjl->ktil", Rz, Ry).reshape(-1, 3, 3)
    if per_point:
        R_bf = (Rbs @ R_ref @ Rz @ Rft.T)[:, None]
    else:
        R_bf = np.einsum("ij,njk,mkl->nmil", Rbs, R_ref, Rz, optimize=True) @ Rft.T
    T = np.zeros(R_bf.shape[:2] + (4, 4))
    T[..., :3, :3] = R_bf
    T[..., :3, 3] = p[:, None, :] - R_bf @ tft
    T[..., 3, 3] = 1
    return T


@dataclass
class Candidates:
    """IK candidates: q (N, K, B, J) rad, node_cost (N, K, B) (inf = infeasible), reason codes."""

    q: np.ndarray
    node_cost: np.ndarray
    reason: np.ndarray          # (N, K, B) int8: a ``Failure`` (0 ok, 1 reach, 2 limit, 3 wrist, 4 elbow, 5 shoulder)
    limit_joint: np.ndarray     # (N, K, B) int8 joint index violating a limit (or -1)
    gammas: np.ndarray
    circular: bool
    T_flange: np.ndarray        # (N, K, 4, 4); a tilted cell: (N, K, T, 4, 4)
    tilts: np.ndarray = None    # (T,) tool tilts, rad: the third axis is tilt-major, index t * B_ik + b


class Failure(IntEnum):
    """Why an IK candidate is infeasible (``Candidates.reason``, stored as int8; 0: feasible)."""

    OK = 0
    OUT_OF_REACH = 1
    JOINT_LIMIT = 2
    WRIST_SINGULARITY = 3
    ELBOW_SINGULARITY = 4
    SHOULDER_SINGULARITY = 5
    COLLISION = 6


REASONS = {Failure.OUT_OF_REACH: "out of reach", Failure.JOINT_LIMIT: "joint limit",
           Failure.WRIST_SINGULARITY: "wrist singularity", Failure.ELBOW_SINGULARITY: "elbow singularity",
           Failure.SHOULDER_SINGULARITY: "shoulder singularity", Failure.COLLISION: "collision"}


class PartProximity:
    """Signed clearance of points from the part, from its contact points and outward normals
    (scan frame): s(x) = (x - p_near) . n_near, negative just inside the shell; points farther
    than the query's ``within_m`` from every contact point (deep in the cavity) get +inf.  The
    KD-tree is built once per planning call and reused for every placement (queries are moved
    into the scan frame)."""

    def __init__(self, points_scan: np.ndarray, normals_scan: np.ndarray):
        from scipy.spatial import cKDTree
        self.p, self.n = np.asarray(points_scan), np.asarray(normals_scan)
        self.tree = cKDTree(self.p)

    def signed(self, x: np.ndarray, within_m: float = np.inf) -> np.ndarray:
        """(...) s(x) for points x (..., 3), metres.  Points with no contact point within
        ``within_m`` get +inf: only clearances below ``within_m`` are exact (a far point could only
        be "inside" deep in the cavity, which the grinder body cannot reach without a body point
        near the shell)."""
        shp = x.shape[:-1]
        x = x.reshape(-1, 3)
        d, i = self.tree.query(x, distance_upper_bound=within_m)
        out = np.full(len(x), np.inf)
        near = np.isfinite(d)
        out[near] = np.sum((x[near] - self.p[i[near]]) * self.n[i[near]], axis=1)
        return out.reshape(shp)


def tool_body_points(tool, n_per_segment: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) points on the axes of the grinder body cylinders (flange frame) and their radii (M,)."""
    from .collision import tool_segments
    pts, rad = [], []
    segs = tool_segments(tool)
    for j, (a, b, r) in enumerate(segs):
        # spheres of radius r along the axis; the segment towards the disc stops one radius short
        # of its end cap (a sphere there would bulge past the flat end of the cylinder)
        L = np.linalg.norm(b - a)
        end = max(0.0, 1 - r / L) if j == len(segs) - 1 and L > 0 else 1.0
        f = np.linspace(0, end, n_per_segment)[:, None]
        pts.append(a + f * (b - a))
        rad.append(np.full(n_per_segment, r))
    if not pts:
        return np.zeros((0, 3)), np.zeros(0)
    return np.concatenate(pts), np.concatenate(rad)


def tool_clearance(T_scan_flange: np.ndarray, tool, part: PartProximity, within_m: float = np.inf) -> np.ndarray:
    """(...) smallest clearance (m) of the grinder body from the part for flange poses
    T_scan_flange (..., 4, 4) in the part's (scan) frame; exact below ``within_m``, else >= within_m."""
    P, r = tool_body_points(tool)
    if len(P) == 0:
        return np.full(T_scan_flange.shape[:-2], np.inf)
    X = np.einsum("...ij,mj->...mi", T_scan_flange[..., :3, :3], P) + T_scan_flange[..., None, :3, 3]
    return (part.signed(X, within_m + r.max()) - r).min(axis=-1)


def candidates(robot, toolpath, cell, T_base_scan, gammas=None, circular=None, R_ref=None,
               part: PartProximity | None = None) -> Candidates:
    """IK of every point x tool angle x (tilt x) branch, checked and scored (see module docstring).

    part: the part's contact points (scan frame); when given, tool angles whose grinder body
    comes closer to the part than the collision margin are excluded (reason "collision").
    A cell with a tilt range (``cell.tilt_angles_rad()``, more than the one tilt 0) has candidates
    for every tilt: the third axis then runs over tilt x IK branch (index t * B_ik + b), so the
    programme's "one branch per pass" keeps the tilt constant inside a pass too."""
    if gammas is None:
        gammas, circular = cell.tool_angles_rad()
    if R_ref is None:
        R_ref = reference_rotations(toolpath)
    tilts = cell.tilt_angles_rad() if getattr(cell, "tilted", False) else None
    n_t = 1 if tilts is None else len(tilts)
    T = flange_targets(toolpath, T_base_scan, cell.T_flange_tcp, R_ref, gammas, tilts=tilts)
    N, KT = T.shape[:2]
    q, ok = robot.ik_all(T.reshape(-1, 4, 4))
    B, J = q.shape[1], q.shape[2]
    q = q.reshape(N, KT, B, J)
    ok = ok.reshape(N, KT, B)
    c = evaluate(robot, cell, q, ok, T, gammas, bool(circular))
    c.node_cost += direction_cost(T, cell.T_flange_tcp)[:, :, None]
    if part is not None:
        # the grinder body's clearance, only where some branch is otherwise feasible
        lim = cell.collision_margin_m + 0.002
        ok_nk = (c.reason == 0).any(axis=-1)
        clear = np.zeros(ok_nk.shape, bool)
        if ok_nk.any():
            clear[ok_nk] = tool_clearance(np.linalg.inv(T_base_scan) @ T[ok_nk], cell.tool, part, lim) < lim
        hit = clear[:, :, None] & (c.reason == 0)
        c.reason[hit] = Failure.COLLISION
        c.node_cost[hit] = np.inf
    if tilts is not None:   # (N, K * T, B) -> (N, K, T * B): tilt folded into the branch axis
        K = KT // n_t
        c = Candidates(q=c.q.reshape(N, K, n_t * B, J), node_cost=c.node_cost.reshape(N, K, n_t * B),
                       reason=c.reason.reshape(N, K, n_t * B), limit_joint=c.limit_joint.reshape(N, K, n_t * B),
                       gammas=c.gammas, circular=c.circular, T_flange=T.reshape(N, K, n_t, 4, 4), tilts=tilts)
    return c


def direction_cost(T_flange: np.ndarray, T_flange_tcp: np.ndarray) -> np.ndarray:
    """(N, K) preference cost for the tool body pointing back towards the robot base.

    u: direction TCP -> flange, d: TCP -> base origin, both projected onto the tangent plane;
    cost = W_DIR * (|d_t| - u_t . d_t/|d|), zero for a tool coaxial with the flange.  It makes the
    posture a function of the point, so closed passes (rings) come back without winding joints.
    """
    R = T_flange[..., :3, :3]
    tcp = T_flange[..., :3, 3] + R @ T_flange_tcp[:3, 3]
    z = R @ T_flange_tcp[:3, 2]
    u = T_flange[..., :3, 3] - tcp
    d = -tcp
    u = u - np.sum(u * z, axis=-1, keepdims=True) * z
    d = d - np.sum(d * z, axis=-1, keepdims=True) * z
    nu = np.linalg.norm(u, axis=-1)
    nd = np.linalg.norm(d, axis=-1)
    nref = np.linalg.norm(tcp, axis=-1)
    cos_term = np.sum(u * d, axis=-1) / np.maximum(nu * nref, 1e-12)
    return W_DIR * np.where(nu > 1e-6, nd / np.maximum(nref, 1e-12) - cos_term, 0.0)


def fit_range(robot, q):
    """Put joints whose range is under one turn at the representation inside their range (2 pi
    shifts); returns (q, inside bool (..., J))."""
    lo, hi = robot.q_min_rad, robot.q_max_rad
    short = (hi - lo) < 2 * np.pi - 1e-9
    q2 = q.copy()
    q2[..., short] = lo[short] + np.mod(q[..., short] - lo[short], 2 * np.pi)
    return q2, short


def evaluate(robot, cell, q, ok, T, gammas, circular) -> Candidates:
    lo, hi = robot.q_min_rad, robot.q_max_rad
    q, short = fit_range(robot, q)
    m = cell.joint_margin_rad
    d_lo, d_hi = q - lo, hi - q
    dist = np.minimum(d_lo, d_hi)
    dist[..., ~short] = np.inf                        # long-range joints: checked after unwinding
    viol = dist < m
    lim_bad = viol.any(axis=-1)
    limit_joint = np.where(lim_bad, np.argmax(viol, axis=-1), -1).astype(np.int8)
    flat = q.reshape(-1, q.shape[-1])
    if robot.ik_kind == "ur":
        p05 = T[..., :3, 3] - robot.ik_params.d6 * T[..., :3, 2]
        sh = np.abs(np.hypot(p05[..., 0], p05[..., 1]) - abs(robot.ik_params.d4))
        sing = np.stack([np.abs(np.sin(q[..., 4])), np.abs(np.sin(q[..., 2])),
                         np.broadcast_to(sh[..., None], q.shape[:-1])], axis=-1)
    else:
        sing = robot.singularity_measures(flat).reshape(q.shape[:-1] + (3,))
    wrist_bad = sing[..., 0] < np.sin(cell.wrist_singularity_rad)
    elbow_bad = sing[..., 1] < np.sin(cell.elbow_singularity_rad)
    sh_bad = sing[..., 2] < cell.shoulder_singularity_m
    reason = np.zeros(ok.shape, np.int8)
    for code, bad in ((Failure.SHOULDER_SINGULARITY, sh_bad), (Failure.ELBOW_SINGULARITY, elbow_bad),
                      (Failure.WRIST_SINGULARITY, wrist_bad), (Failure.JOINT_LIMIT, lim_bad),
                      (Failure.OUT_OF_REACH, ~ok)):
        reason[bad] = code
    soft = np.clip(1 - dist / SOFT_LIMIT_RAD, 0, None)
    soft[~np.isfinite(soft)] = 0
    cost = (soft ** 2).sum(axis=-1)
    cost += np.clip(1 - sing[..., 0] / SOFT_SING, 0, None) ** 2 + np.clip(1 - sing[..., 1] / SOFT_SING, 0, None) ** 2
    cost += np.clip(1 - sing[..., 2] / SOFT_SHOULDER_M, 0, None) ** 2
    cost = W_NODE * cost
    cost[reason > 0] = np.inf
    return Candidates(q=q, node_cost=cost, reason=reason, limit_joint=limit_joint, gammas=np.asarray(gammas),
                      circular=circular, T_flange=T)


@dataclass
class Choice:
    k: np.ndarray       # (N,) tool-angle index
    b: np.ndarray       # (N,) branch
    cost: float


def free_turn_rows(positions_m: np.ndarray, kind: np.ndarray, pass_index: np.ndarray,
                   min_step_m: float = FREE_TURN_STEP_M) -> np.ndarray:
    """(N,) bool: row i and the row before it are transition rows of the same pass more than
    ``min_step_m`` apart (an off-part move: a retract over the part, a long transition), so the
    tool angle may turn freely from row i - 1 to row i (``choose``).  positions_m (N, 3), kind,
    pass_index (N,)."""
    P = np.asarray(positions_m, np.float64)
    k = np.asarray(kind)
    pi = np.asarray(pass_index)
    out = np.zeros(len(P), bool)
    if len(P) > 1:
        out[1:] = (k[1:] != 0) & (k[:-1] != 0) & (pi[1:] == pi[:-1]) & \
            (np.linalg.norm(np.diff(P, axis=0), axis=1) > min_step_m)
    return out


def choose(robot, cand: Candidates, pass_index: np.ndarray, forbid=None, free=None) -> tuple[Choice | None, int]:
    """Viterbi over (k, b) states.  Returns (choice, -1) or (None, i) with the first row i where no
    feasible chain exists.  ``forbid``: optional (N, K, B) bool of candidates to exclude; ``free``:
    optional (N,) bool, the rows onto which the tool angle may turn freely (``free_turn_rows``).

    Inside a pass a state (k, b) follows (k - d, b), d in {-1, 0, 1} (no wrap-around of a
    non-circular angle range), at the cost of the joint step time (float32) plus W_GAMMA |d|, or on
    a ``free`` row any (k', b) at the joint step time plus W_GAMMA per angle step; at a pass start
    any state follows any, with W_GAMMA per angle step and W_FLIP for a branch change.
    The recursion runs compiled (``viterbi``)."""
    from .viterbi import viterbi
    node = np.array(cand.node_cost, np.float64)
    if forbid is not None:
        node[forbid] = np.inf
    new_pass = np.r_[False, np.diff(pass_index) != 0]
    free = np.zeros(len(node), bool) if free is None else np.asarray(free, bool)
    ks, bs, total, fail = viterbi(np.ascontiguousarray(cand.q, np.float64), node, new_pass, free, bool(cand.circular),
                                  np.ascontiguousarray(1.0 / robot.qd_max_rad_s, np.float64), W_GAMMA, W_FLIP)
    if fail >= 0:
        return None, int(fail)
    return Choice(ks, bs, float(total)), -1


def unwind(robot, q: np.ndarray, pass_index: np.ndarray, margin_rad: float = 0.0) -> np.ndarray:
    """Continuous joint values along the path for joints with more than one turn of range.

    Unwraps along the path, then shifts each pass by whole turns (per joint) so that the pass
    stays ``margin_rad`` inside the limits: the previous pass's turn where that fits (no unwinding
    at the transition), else the turn that puts the pass nearest the middle of the range (the
    transition before it unwinds the joint).  The turns are counted from each pass's own place
    (the unwrapped angle of a long path can drift by many turns: a wrist turning once per pass).
    """
    lo, hi = robot.q_min_rad + margin_rad, robot.q_max_rad - margin_rad
    long_ = np.flatnonzero((robot.q_max_rad - robot.q_min_rad) >= 2 * np.pi - 1e-9)
    out = q.copy()
    if len(long_) == 0 or len(q) == 0:
        return out
    v = np.unwrap(q[:, long_], axis=0)
    starts = np.r_[0, np.flatnonzero(np.diff(pass_index)) + 1]
    vmin, vmax = np.minimum.reduceat(v, starts, axis=0), np.maximum.reduceat(v, starts, axis=0)
    vmid = 0.5 * (vmin + vmax)
    two_pi = 2 * np.pi
    shift = np.zeros_like(vmin)
    prev = np.zeros(len(long_))
    for p in range(len(starts)):
        for jj, j in enumerate(long_):
            mid = 0.5 * (lo[j] + hi[j])
            turns = two_pi * (np.round((mid - vmid[p, jj]) / two_pi) + np.arange(-2, 3))
            fits = (vmin[p, jj] + turns >= lo[j]) & (vmax[p, jj] + turns <= hi[j])
            centre = np.abs(vmid[p, jj] + turns - mid)
            if p > 0 and vmin[p, jj] + prev[jj] >= lo[j] and vmax[p, jj] + prev[jj] <= hi[j]:
                o = prev[jj]
            elif fits.any():
                o = turns[fits][np.argmin(centre[fits])]
            else:
                o = turns[np.argmin(centre)]
            shift[p, jj] = prev[jj] = o
    counts = np.diff(np.r_[starts, len(q)])
    out[:, long_] = v + np.repeat(shift, counts, axis=0)
    return out


def smooth_angles(cand: Candidates, choice: Choice, pass_index: np.ndarray, sigma_rows: float) -> np.ndarray:
    """(N,) tool angles of the choice, unwrapped and Gaussian-smoothed inside each pass (rad)."""
    from scipy.ndimage import gaussian_filter1d
    g = cand.gammas[choice.k]
    out = g.copy()
    starts = np.r_[0, np.flatnonzero(np.diff(pass_index)) + 1, len(g)]
    for a, b in zip(starts[:-1], starts[1:]):
        seg = np.unwrap(g[a:b]) if cand.circular else g[a:b]
        if b - a > 2 and sigma_rows > 0:
            seg = gaussian_filter1d(seg, sigma_rows, mode="nearest")
        out[a:b] = seg
    return out


def row_coordinate(positions_m: np.ndarray, pass_index: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """(N,) float64 position of every row along its pass in units of the typical row step: the
    path length from the pass's first row (m) over the median step between neighbouring contact
    rows (the row index on evenly spaced rows).  The tool angle is spread and smoothed in it
    (``smooth_angles_raw``), so that it turns at a steady rate per millimetre where the row
    spacing changes (the 1.5 mm lead rows beside 2 mm contact rows, a short fill pass): a rate
    steady per row would kink the joint path there and TOPP-RA would slow the TCP below the feed
    at the touch-down to follow the kink within the acceleration limits."""
    P = np.asarray(positions_m, np.float64)
    pi = np.asarray(pass_index)
    if len(P) == 0:
        return np.zeros(0)
    d = np.linalg.norm(np.diff(P, axis=0), axis=1)
    same = pi[1:] == pi[:-1]
    c = np.asarray(kind) == 0
    step = d[same & c[1:] & c[:-1]]
    step = float(np.median(step)) if len(step) and np.median(step) > 0 else max(float(np.median(d)) if len(d) else 1.0, 1e-6)
    inc = np.where(same, np.maximum(d / step, 1e-6), 0.0)
    u = np.r_[0.0, np.cumsum(inc)]
    starts = np.r_[0, np.flatnonzero(~same) + 1]
    return u - np.repeat(u[starts], np.diff(np.r_[starts, len(P)]))


def smooth_angles_raw(g: np.ndarray, pass_index: np.ndarray, sigma_rows: float, u: np.ndarray | None = None) -> np.ndarray:
    """Gaussian smoothing of continuous angles g (N,) inside each pass; sigma_rows in rows, or,
    given ``u`` (N,) (``row_coordinate``), in its units of the path length along the pass (the
    angles resampled at unit steps of u, smoothed, and read back at the rows)."""
    from scipy.ndimage import gaussian_filter1d
    out = g.copy()
    if sigma_rows <= 0:
        return out
    starts = np.r_[0, np.flatnonzero(np.diff(pass_index)) + 1, len(g)]
    for a, b in zip(starts[:-1], starts[1:]):
        if b - a <= 2:
            continue
        if u is None:
            out[a:b] = gaussian_filter1d(g[a:b], sigma_rows, mode="nearest")
        else:
            x = u[a:b]
            grid = np.linspace(x[0], x[-1], max(int(np.ceil(x[-1] - x[0])) + 1, b - a))
            sm = gaussian_filter1d(np.interp(grid, x, g[a:b]), sigma_rows * (len(grid) - 1) / max(x[-1] - x[0], 1e-12),
                                   mode="nearest")
            out[a:b] = np.interp(x, grid, sm)
    return out


def resolve(robot, cell, toolpath, T_base_scan, R_ref, gamma: np.ndarray, branch: np.ndarray, tilt=None):
    """IK on the given branch at per-point tool angles (and tilts, (N,) rad, for a tilted cell):
    returns (q (N, J), node_cost (N,), reason (N,), limit_joint (N,), T_flange (N, 4, 4))."""
    T = flange_targets(toolpath, T_base_scan, cell.T_flange_tcp, R_ref, gamma, per_point=True, tilts=tilt)
    q, ok = robot.ik_all(T.reshape(-1, 4, 4))
    n = len(gamma)
    idx = np.arange(n)
    qb = q[idx, branch][:, None, None, :]
    okb = ok[idx, branch][:, None, None]
    c = evaluate(robot, cell, qb, okb, T, np.zeros(1), False)
    return c.q[:, 0, 0], c.node_cost[:, 0, 0], c.reason[:, 0, 0], c.limit_joint[:, 0, 0], T[:, 0]
