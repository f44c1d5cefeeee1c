"""The robot stage: tool path (scan frame) + cell -> timed joint trajectory, or a clear refusal.

Steps: placement (given, or searched: ``placement``), IK candidates for every point, tool angle and
branch, the dynamic programme choosing one branch per pass and smooth tool angles
(``feasibility``), collision checks of the motion (``collision``; waypoints between the rows:
``waypoints``) with re-planning around collisions, approach/retract, TOPP-RA timing (``timing``).

``JointTrajectory.config`` bit field (int16 per row), for post-processors:

* bit0 (1): shoulder "back" -- the wrist centre lies behind axis 1 (negative x in the frame turned
  by axis 1); for the UR: the second (-acos) solution of axis 1.
* bit1 (2): elbow down -- the relative elbow angle beta = theta3 + atan2(a2, c3) is negative (the
  wrist centre is below the line of the lower arm); for the UR: elbow joint negative.
* bit2 (4): wrist flipped -- axis 5 negative in the controller convention.

KUKA: S bit 0 = config bit0, S bit 1 = config bit1 (A3 < phi), S bit 2 = config bit2 (A5 < 0); T
bits follow from the sign of each joint value.  ABB: cf1/cf4/cf6 are the quadrants of axes 1, 4
and 6 (floor(q / 90 deg)), cfx = bit0 + 2 * bit1 + 4 * bit2 in ABB's own order (front/back,
wrist relative to the lower arm, axis 5 sign).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import InfeasibleError, InputError
from ..progress import QUIET
from ..types import CONTACT, JointTrajectory
from . import feasibility as F
from .waypoints import (N_SUB, coarse_rows, off_part_points, segment_subdivisions,
                        smooth_cartesian_points)

DEG = np.pi / 180
MAX_FAILURES = 50
MAX_ROW_STEP_RAD = 0.25    # largest joint step between neighbouring points of a pass (~2 mm apart)
COLLISION_TRIES = 6        # plans tried per placement, each avoiding the postures that collided before
GRID_DQ_RAD = 0.03         # TOPP-RA grid off the part: at most this joint motion per interval ...
GRID_CHORD_M = 0.02        # ... and this TCP travel
SMOOTHING_ROWS = (40.0, 20.0, 10.0, 4.0)   # Gaussian sigmas (rows) tried for the tool angle, strongest first


@dataclass(frozen=True, eq=False)
class RobotResult:
    """trajectory: the timed JointTrajectory (one row per tool-path row); summary: dict with
    "feasibility", "timing", "cell"; timing: the ``timing.Timing`` object (fine sampling; its
    t_s starts at the approach row, so trajectory.t_s = timing.row_t[row_index] - timing.row_t[row_index[0]])."""

    trajectory: JointTrajectory
    summary: dict
    timing: object = None
    row_index: np.ndarray = None    # (N,) index of each trajectory row in ``timing.row_s`` / ``row_t``


@dataclass
class JointPlan:
    q: np.ndarray            # (N, J) rad
    branch: np.ndarray       # (N,)
    gamma: np.ndarray        # (N,) tool angle about the tool axis, rad (relative to the transported frame)
    T_flange: np.ndarray     # (N, 4, 4)
    cost: float
    tilt: np.ndarray = None        # (N,) tool tilt from the normal, rad (constant per pass; None: no tilt)
    tilt_index: np.ndarray = None  # (N,) its index in ``cell.tilt_angles_rad()``
    n_ik: int = 0                  # IK branches of the robot (with a tilt)

    def state(self, rows) -> np.ndarray:
        """The candidate index on the programme's third axis (tilt x IK branch) at ``rows``."""
        if self.tilt_index is None:
            return self.branch[rows]
        return self.tilt_index[rows] * self.n_ik + self.branch[rows]


def _failures_from_candidates(robot, cand: F.Candidates, toolpath, rows=None) -> list[dict]:
    idx_in_pass = toolpath.index_in_pass()
    feasible = np.isfinite(cand.node_cost).any(axis=(1, 2))
    bad = np.flatnonzero(~feasible) if rows is None else rows
    out = []
    for i in bad:
        codes = cand.reason[i].ravel()
        codes = codes[codes > 0]
        if len(codes) == 0:
            continue
        # the grinder body is checked only on postures the arm reaches: when some were dropped
        # for it, that is what failed (the other postures' most common reason after it)
        hit = (codes == F.Failure.COLLISION).any()
        rest = codes[codes != F.Failure.COLLISION]
        why = "the grinder body hits the part in every posture the robot can take there" if hit else ""
        if len(rest):
            code = np.bincount(rest).argmax()
            other = F.REASONS[int(code)]
            if code == F.Failure.JOINT_LIMIT:
                lj = cand.limit_joint[i].ravel()
                lj = lj[lj >= 0]
                if len(lj):
                    other += f" ({robot.joint_names[np.bincount(lj).argmax()]})"
            why = f"{why}; the other postures: {other}" if hit else other
        out.append({"pass": int(toolpath.pass_index[i]), "index": int(idx_in_pass[i]), "row": int(i), "reason": why})
    return out


def _decimate(toolpath, step: int) -> np.ndarray:
    """Rows kept for the dynamic programme: every ``step``-th row of each pass plus its ends and
    every transition row."""
    n = len(toolpath)
    if step <= 1:
        return np.arange(n)
    ip = toolpath.index_in_pass()
    pi = np.asarray(toolpath.pass_index)
    last = np.r_[np.diff(pi) != 0, True]
    keep = (ip % step == 0) | last | (np.asarray(toolpath.kind) != CONTACT)
    return np.flatnonzero(keep)


def _spread_angles(g_rows: np.ndarray, rows: np.ndarray, pass_index: np.ndarray, n: int, circular: bool,
                   u: np.ndarray | None = None) -> np.ndarray:
    """Tool angles at all n rows from the angles at ``rows`` (linear in the unwrapped angle per pass,
    over the row index, or over ``u`` (n,), the path length along the pass, ``F.row_coordinate``)."""
    out = np.empty(n)
    pr = pass_index[rows]
    for p in np.unique(pass_index):
        m_rows = pr == p
        r, g = rows[m_rows], g_rows[m_rows]
        if circular:
            g = np.unwrap(g)
        idx = np.flatnonzero(pass_index == p)
        out[idx] = np.interp(idx, r, g) if u is None else np.interp(u[idx], u[r], g)
    return out


def _subpath(toolpath, rows):
    from ..types import ToolPath
    return ToolPath(toolpath.positions_m[rows], toolpath.normals[rows], toolpath.feeds[rows],
                    toolpath.pass_index[rows], toolpath.kind[rows], toolpath.feed_mps)


def broken_pass_rows(cand: F.Candidates, pass_index: np.ndarray, forbid, free=None) -> np.ndarray:
    """Every pass the dynamic programme (``feasibility.choose``) cannot run, at the row (of the
    candidates' rows) where the pass loses its last chain: one branch, the tool angle moving at
    most one step per row (any step onto a ``free`` row), through feasible (and not forbidden)
    candidates from the pass start.  The passes are independent inside the programme, so one
    check lists them all (``viterbi.broken_passes``).  pass_index: (n,) of the candidates' rows;
    forbid: (n, K, B) bool or None; free: (n,) bool or None.  Returns (F,) int64 rows, in path order."""
    from .viterbi import broken_passes
    ok = _ok_candidates(cand, forbid)
    new_pass = np.r_[True, np.diff(pass_index) != 0]
    free = np.zeros(len(ok), bool) if free is None else np.asarray(free, bool)
    return broken_passes(ok, new_pass, free, bool(cand.circular))


def _ok_candidates(cand: F.Candidates, forbid) -> np.ndarray:
    ok = np.isfinite(cand.node_cost)
    if forbid is not None:
        ok &= ~forbid
    return np.ascontiguousarray(ok)


def broken_pass_gaps(cand: F.Candidates, pass_index: np.ndarray, forbid, free=None) -> np.ndarray:
    """The stretch of every pass without a chain (``broken_pass_rows``) that no chain crosses:
    (F, 2) int64 rows [a, b] of the candidates' rows, in path order.

    a: the last row a chain from the pass start reaches; b: the first row a chain from the pass
    end reaches (the same check run backwards).  When b > a, no chain reaches the rows between
    them from either side: leaving out a..b (the rows strictly between, or, when a and b are
    neighbours, the step between them) leaves two runnable pieces.  When b <= a both sides reach
    every row of a..b but never in a common state: a cut at any one of them splits the pass into
    two runnable pieces, and the gap is [a, a]."""
    from .viterbi import broken_passes
    ok = _ok_candidates(cand, forbid)
    n = len(ok)
    pi = np.asarray(pass_index)
    free = np.zeros(n, bool) if free is None else np.asarray(free, bool)
    new_pass = np.r_[True, np.diff(pi) != 0]
    fwd = broken_passes(ok, new_pass, free, bool(cand.circular))
    if len(fwd) == 0:
        return np.zeros((0, 2), np.int64)
    last = np.r_[np.diff(pi) != 0, True]            # a pass's last row starts it backwards
    free_rev = np.r_[False, free[:0:-1]]            # step j-1 -> j backwards is i+1 -> i forwards
    bwd = (n - 1 - broken_passes(np.ascontiguousarray(ok[::-1]), np.ascontiguousarray(last[::-1]),
                                 np.ascontiguousarray(free_rev), bool(cand.circular)))[::-1]
    b_of = dict(zip(pi[bwd].tolist(), bwd.tolist()))
    out = np.empty((len(fwd), 2), np.int64)
    for j, a in enumerate(fwd):
        b = b_of.get(int(pi[a]), int(a))
        out[j] = (a, b) if b > a else (a, a)
    return out


def gap_rows(rows: np.ndarray, gaps: np.ndarray) -> np.ndarray:
    """Rows of the full path to leave out for the gaps (``broken_pass_gaps``, (F, 2) indices into
    ``rows``, the programme's rows of the full path): for a gap [a, b] with b > a the rows
    strictly between rows[a] and rows[b] (the programme did not see those between its rows), or
    both when there are none; for [a, a] the row rows[a].  (M,) int64, ascending."""
    out = []
    for a, b in gaps:
        ra, rb = int(rows[a]), int(rows[b])
        out.append(np.arange(ra + 1, rb) if rb - ra > 1 else np.unique([ra, rb]))
    return np.unique(np.concatenate(out)).astype(np.int64) if out else np.zeros(0, np.int64)


def forbid_array(forbid, n: int, gammas: np.ndarray, n_branches: int) -> np.ndarray | None:
    """Forbidden postures as an (n, K, B) bool array over rows x tool angles ``gammas`` (K,) x
    branches, from such an array (returned as is) or from a dict {row: {(branch, gamma or None)}}
    (gamma None: every tool angle of the branch).  None when nothing is forbidden."""
    if forbid is None:
        return None
    if isinstance(forbid, np.ndarray):
        return forbid if forbid.any() else None
    if not forbid:
        return None
    fa = np.zeros((n, len(gammas), n_branches), bool)
    for r, keys in forbid.items():
        for (b, gam) in keys:
            if gam is None:
                fa[r, :, b] = True
            else:
                fa[r, np.abs(F._wrap(gammas - gam)) < 1e-6, b] = True
    return fa


def plan_joints(robot, cell, toolpath, T_base_scan, forbid=None, sigma_rows: float = 3.0,
                R_ref=None, decimate: int | None = None, cache: dict | None = None,
                part=None) -> tuple[JointPlan | None, list[dict]]:
    """IK + branch/angle choice over the whole path.  Returns (plan, failures); plan None when infeasible.

    The dynamic programme runs on every ``decimate``-th row (auto: ~3000 rows); the chosen tool
    angles are interpolated and smoothed (Gaussian, ``sigma_rows``) over all rows and the IK
    re-solved on the chosen branch at every row (light smoothing only on passes with ``forbid`` rows); if
    a row then fails, the programme is re-run on all rows.  ``forbid``: postures to avoid after
    collisions, an (N, K, B) bool array over rows x the cell's tool angles x branches, or
    {row: {(branch, gamma or None)}} (gamma None: the whole branch at that row; else the candidate
    tool angle gamma, rad; see ``forbid_array``).  ``cache``: a dict kept by the caller across re-plans
    of the same path and placement; the IK candidates of the rows the programme sees (which do not
    depend on ``forbid``) are computed once per ``decimate`` and kept there.  ``part``: the
    ``feasibility.PartProximity`` the grinder body is checked against (default: the path's contact rows).
    """
    if R_ref is None:
        R_ref = F.reference_rotations(toolpath)
    n = len(toolpath)
    pi_all = np.asarray(toolpath.pass_index)
    if decimate is None:
        decimate = max(1, n // 3000)
    hit = None if cache is None else cache.get(("candidates", decimate))
    if hit is None:
        rows = _decimate(toolpath, decimate)
        sub = _subpath(toolpath, rows)
        from dataclasses import replace
        dp_cell = cell if decimate == 1 else replace(   # a little stricter on the rows the DP sees
            cell, joint_margin_rad=cell.joint_margin_rad + 2 * DEG,
            wrist_singularity_rad=cell.wrist_singularity_rad + 2 * DEG,
            elbow_singularity_rad=cell.elbow_singularity_rad + 2 * DEG)
        contact = np.asarray(toolpath.kind) == CONTACT
        src = contact if contact.any() else np.ones(n, bool)
        if part is None:
            part = F.PartProximity(toolpath.positions_m[src], toolpath.normals[src])
        cand = F.candidates(robot, sub, dp_cell, T_base_scan, R_ref=R_ref[rows], part=part)
        if cache is not None:
            cache[("candidates", decimate)] = (rows, sub, cand)
    else:
        rows, sub, cand = hit
    pi = pi_all[rows]
    if not np.isfinite(cand.node_cost).any(axis=(1, 2)).all():
        fails = _failures_from_candidates(robot, cand, sub)
        ip = toolpath.index_in_pass()
        for f in fails:                       # report rows of the full path
            f["row"] = int(rows[f["row"]])
            f["index"] = int(ip[f["row"]])
        return None, fails
    fa = forbid_array(forbid, n, cand.gammas, cand.q.shape[2])
    fb = fa[rows] if fa is not None else None
    choice, fail = F.choose(robot, cand, pi, forbid=fb)
    free = None
    if choice is None:
        # the passes without a chain may turn the tool freely on their long off-part moves (a
        # retract over the part turning it from the normal to straight down and back)
        free = F.free_turn_rows(toolpath.positions_m, toolpath.kind, pi_all)[rows] & np.r_[False, np.diff(rows) == 1]
        free &= np.isin(pi, pi[broken_pass_rows(cand, pi, fb)])
        if free.any():
            choice, fail = F.choose(robot, cand, pi, forbid=fb, free=free)
    if choice is None:                        # every pass without a chain, in one go
        ip = toolpath.index_in_pass()
        why = ("no single IK branch and tool angle reach the whole pass (a flip or collision-free posture is "
               "missing)")
        return None, [{"pass": int(pi_all[r]), "index": int(ip[r]), "row": int(r), "reason": why}
                      for r in gap_rows(rows, broken_pass_gaps(cand, pi, fb, free))] or [
            {"pass": int(pi_all[rows[max(fail, 0)]]), "index": int(ip[rows[max(fail, 0)]]), "row": int(rows[max(fail, 0)]),
             "reason": "no single IK branch and tool angle reach the whole pass"}]
    branch = np.empty(n, np.int64)
    for p in np.unique(pi_all):               # one branch per pass (constant by construction)
        branch[pi_all == p] = choice.b[pi == p][0]
    tilt = tilt_index = None
    n_ik = robot.n_branches
    if cand.tilts is not None:                # the third axis is tilt x IK branch: split it
        tilt_index, branch = branch // n_ik, branch % n_ik
        tilt = cand.tilts[tilt_index]
    g_rows = F.smooth_angles(cand, choice, pi, 0.0)
    u = F.row_coordinate(toolpath.positions_m, pi_all, toolpath.kind)   # steady turn per mm, not per row
    g = _spread_angles(g_rows, rows, pi_all, n, cand.circular, u)
    # per pass: the strongest smoothing of the tool angle that keeps every row feasible
    q = reason = lj = Tf = g_s = None
    pending = np.ones(n, bool)
    # passes with forbidden postures keep close to the programme's angles (strong smoothing could
    # bring a collision back): only the lightest smoothing there
    exact = np.isin(pi_all, np.unique(pi_all[fa.any(axis=(1, 2))])) if fa is not None else np.zeros(n, bool)
    for sig in SMOOTHING_ROWS + (0.0,):
        g_try = F.smooth_angles_raw(g, pi_all, sig, u)
        q_t, _, r_t, lj_t, Tf_t = F.resolve(robot, cell, toolpath, T_base_scan, R_ref, g_try, branch, tilt)
        if q is None:
            q, reason, lj, Tf, g_s = q_t, r_t, lj_t, Tf_t, g_try
        for p in np.unique(pi_all[pending]):
            m = pi_all == p
            if (not (r_t[m] > 0).any() and (sig <= SMOOTHING_ROWS[-1] or not exact[m].any())) or sig == 0.0:
                q[m], reason[m], lj[m], Tf[m], g_s[m] = q_t[m], r_t[m], lj_t[m], Tf_t[m], g_try[m]
                pending[m] = False
        if not pending.any():
            break
    if (reason > 0).any():
        if decimate > 1:
            sub_rows = np.flatnonzero(np.isin(pi_all, np.unique(pi_all[reason > 0])))
            if 2 * len(sub_rows) > n:
                return plan_joints(robot, cell, toolpath, T_base_scan, fa, sigma_rows, R_ref, decimate=1, cache=cache,
                                   part=part)
            # the programme again on every row of the failing passes only (the passes are independent
            # inside it; the others keep their plan)
            sub_plan, fails = _replan_passes(robot, cell, toolpath, T_base_scan, fa, sigma_rows, R_ref, cache, part,
                                             sub_rows)
            if sub_plan is None:
                return None, fails
            q[sub_rows], g_s[sub_rows], Tf[sub_rows], branch[sub_rows] = (sub_plan.q, sub_plan.gamma, sub_plan.T_flange,
                                                                          sub_plan.branch)
            if tilt is not None:
                tilt[sub_rows], tilt_index[sub_rows] = sub_plan.tilt, sub_plan.tilt_index
            q = F.unwind(robot, q, pi_all, cell.joint_margin_rad)
            return JointPlan(q=q, branch=branch, gamma=g_s, T_flange=Tf, cost=choice.cost + sub_plan.cost, tilt=tilt,
                             tilt_index=tilt_index, n_ik=n_ik), []
        bad = np.flatnonzero(reason > 0)
        ip = toolpath.index_in_pass()
        return None, [{"pass": int(pi_all[i]), "index": int(ip[i]), "row": int(i),
                       "reason": F.REASONS[int(reason[i])]
                       + (f" ({robot.joint_names[lj[i]]})" if reason[i] == F.Failure.JOINT_LIMIT else "")}
                      for i in bad]
    q = F.unwind(robot, q, pi_all, cell.joint_margin_rad)
    return JointPlan(q=q, branch=branch, gamma=g_s, T_flange=Tf, cost=choice.cost, tilt=tilt,
                     tilt_index=tilt_index, n_ik=n_ik), []


def _replan_passes(robot, cell, toolpath, T_base_scan, fa, sigma_rows, R_ref, cache, part, sub_rows):
    """``plan_joints`` on every row (no decimation) of the sub-path ``sub_rows`` (whole passes):
    (its plan, failures on the rows of ``toolpath``).  Its candidates are kept in ``cache`` under
    the rows (the last two such sub-paths: collision re-plans come back to the same passes)."""
    if part is None:                        # the grinder body against the whole path's contact rows
        c = np.asarray(toolpath.kind) == CONTACT
        c = c if c.any() else np.ones(len(c), bool)
        part = F.PartProximity(toolpath.positions_m[c], toolpath.normals[c])
    sub_cache = None
    if cache is not None:
        key = ("passes", sub_rows.tobytes())
        if key not in cache:
            for old in [k for k in cache if isinstance(k, tuple) and k[0] == "passes"][:-1]:
                del cache[old]
        sub_cache = cache.setdefault(key, {})
    plan, fails = plan_joints(robot, cell, _subpath(toolpath, sub_rows), T_base_scan,
                              None if fa is None else fa[sub_rows], sigma_rows, R_ref[sub_rows], decimate=1,
                              cache=sub_cache, part=part)
    ip = toolpath.index_in_pass()
    for f in fails:
        f["row"] = int(sub_rows[f["row"]])
        f["pass"], f["index"] = int(toolpath.pass_index[f["row"]]), int(ip[f["row"]])
    return plan, fails


LIMIT_TRIES = 8             # re-plans avoiding the branches whose joints wind past their range (one per IK branch)


def limit_free_plan(robot, cell, toolpath, T_base_scan, R_ref, plan: JointPlan, cache: dict | None = None,
                    part=None):
    """Joint limits after unwinding (``limit_failures``: a joint with more than one turn of range,
    e.g. KUKA A1 at +-185 deg, can be inside its range at every row and still not fit one pass
    in one turn), re-planned around: the plan's branch is forbidden on the failing passes (every tool
    angle and tilt; one branch per pass, so the pass takes another) and the path planned again, up
    to ``LIMIT_TRIES`` times.  Returns (plan or None, failures, forbid (N, K, tilts x B) bool or None, for the
    re-plans after it)."""
    failures = limit_failures(robot, cell, plan.q, toolpath)
    forbid = None
    pi = np.asarray(toolpath.pass_index)
    for _ in range(LIMIT_TRIES):
        if not failures:
            break
        if forbid is None:
            grid, _ = cell.tool_angles_rad()
            forbid = np.zeros((len(toolpath), len(grid), robot.n_branches * len(cell.tilt_angles_rad())), bool)
        rows = np.array([f["row"] for f in failures], np.int64)
        # the pass's IK branch over the whole pass (one branch per pass: the same for the programme,
        # and seen by it however sparse its rows) at every tilt (a tilt moves the joints a little)
        n_ik = plan.n_ik or forbid.shape[2]
        for p in np.unique(pi[rows]):
            js = np.flatnonzero(pi == p)
            for t in range(forbid.shape[2] // n_ik):
                forbid[js, :, t * n_ik + plan.branch[js[0]]] = True
        plan2, _ = plan_joints(robot, cell, toolpath, T_base_scan, forbid=forbid, R_ref=R_ref, cache=cache, part=part)
        if plan2 is None:
            break
        plan = plan2
        failures = limit_failures(robot, cell, plan.q, toolpath)
    return plan, failures, forbid


def collision_free_plan(robot, cell, toolpath, T_base_scan, R_ref, plan: JointPlan, scene, cache: dict | None = None,
                        forbid=None, part=None):
    """Check the motion of ``plan`` (rows and transition points) for collisions and joint jumps
    inside passes (``jump_failures``) and re-plan around them.

    On the first collision every candidate posture at the programme's rows is checked with coal
    and the colliding ones are forbidden; after that the postures used where the motion still
    collides (between rows, e.g. a reconfiguration at a pass start) are forbidden, and before the
    last try the whole branch around those rows.  Returns (plan, failures); failures name the
    colliding rows when ``COLLISION_TRIES`` plans all collide.  ``cache``: see ``plan_joints``;
    ``forbid``: postures already forbidden (``limit_free_plan``), kept in the re-plans; ``part``: as
    in ``plan_joints``.
    """
    from . import collision as CO
    kind, pi = np.asarray(toolpath.kind), np.asarray(toolpath.pass_index)
    ip = toolpath.index_in_pass()
    off_part = ~((kind[:-1] == CONTACT) & (kind[1:] == CONTACT) & (np.diff(pi) == 0))
    grid, _ = cell.tool_angles_rad()
    n = len(toolpath)
    forbid = np.zeros((n, len(grid), robot.n_branches * len(cell.tilt_angles_rad())), bool) if forbid is None \
        else np.array(forbid, bool)

    step = max(1, n // 3000)                # the rows the dynamic programme sees (``plan_joints``)

    def around(i, w, k):
        """Forbid tool angle k (None: every angle) on the plan's branch (and tilt) at rows i-w..i+w of
        i's pass, w at least the programme's row step (else a forbid between two of its rows would
        not change the next plan)."""
        w = max(w, step)
        js = np.arange(max(0, i - w), min(n, i + w + 1))
        js = js[pi[js] == pi[i]]
        forbid[js, slice(None) if k is None else k, plan.state(js)] = True

    for attempt in range(COLLISION_TRIES):
        # the motion as timed: rows plus the points off the part (transitions, reconfigurations)
        seg_t, f_t, q_t = off_part_points(robot, cell.T_flange_tcp, plan.T_flange, plan.q, plan.branch, off_part,
                                          cell.joint_margin_rad)
        order = np.argsort(np.r_[np.arange(len(plan.q), dtype=float), seg_t + f_t], kind="stable")
        qc, k = CO.rows_to_check(np.vstack([plan.q, q_t])[order])
        rows = np.r_[np.arange(len(plan.q)), seg_t + 1][order][k]
        hits = _row_hits(scene, qc, rows)
        jumps = jump_failures(plan.q, toolpath)     # re-planning around collisions can force these
        if not hits and not jumps:
            return plan, []
        why = {int(rows[h[0]]): h[1] for h in hits}
        for f in jumps:
            why.setdefault(f["row"], f["reason"])
            why.setdefault(f["row"] + 1, f["reason"])
        hit_rows = np.array(sorted(why), dtype=np.int64)
        failures = [{"pass": int(pi[i]), "index": int(ip[i]), "row": int(i), "reason": why[int(i)]}
                    for i in hit_rows]
        if attempt == COLLISION_TRIES - 1:
            break
        if attempt == 0:
            forbid |= colliding_candidates(robot, cell, toolpath, T_base_scan, R_ref, scene)
        for i in hit_rows:
            around(int(i), 2, int(np.argmin(np.abs(F._wrap(grid - plan.gamma[i])))))
            if attempt == COLLISION_TRIES - 2:
                around(int(i), 6, None)
        plan2, dp_failures = plan_joints(robot, cell, toolpath, T_base_scan, forbid=forbid, R_ref=R_ref, cache=cache,
                                         part=part)
        if plan2 is None:
            # some passes have no chain left through the postures that do not collide: those
            # stretches are what fails (the collisions elsewhere have collision-free postures)
            return None, _collision_gaps(dp_failures, failures, pi)
        plan = plan2
    return None, failures


def _row_hits(scene, qc: np.ndarray, rows: np.ndarray) -> list[tuple[int, str]]:
    """Collisions of the checked configurations qc (M, J) (``rows`` (M,): the row each belongs
    to), one per colliding row: [(index into qc of the row's first colliding configuration,
    "link vs part|table")], every colliding row of the path (not only the first few hundred
    configurations, so that a failing plan names all its collisions at once)."""
    from . import collision as CO
    idx = CO.colliding(scene, qc)
    if len(idx) == 0:
        return []
    _, first = np.unique(rows[idx], return_index=True)
    sel = idx[first]
    return [(int(sel[j]), why) for j, why in CO.check(scene, qc[sel], max_hits=len(sel))]


def _collision_gaps(dp_failures: list[dict], hits: list[dict], pass_index: np.ndarray) -> list[dict]:
    """The programme's failures after the colliding postures were forbidden (the rows of the
    passes without a chain, ``plan_joints``), each reason naming the collision of the last plan
    nearest it in its pass (or the programme's reason when its pass had none)."""
    out = []
    for f in dp_failures:
        same = [h for h in hits if pass_index[h["row"]] == pass_index[f["row"]]]
        if same:
            h = min(same, key=lambda h: abs(h["row"] - f["row"]))
            why = f"no collision-free posture carries the pass through here ({h['reason']})"
        else:
            why = f["reason"]
        out.append(dict(f, reason=why))
    return out


def colliding_candidates(robot, cell, toolpath, T_base_scan, R_ref, scene, every: int = 2) -> np.ndarray:
    """Candidate postures that collide (coal, ``scene``): (N, K, B) bool over rows x the cell's
    tool angles x branches.

    Checks every feasible (tool angle, branch) candidate at every ``every``-th row the dynamic
    programme sees (the posture changes little between them: 2 mm steps); a colliding candidate
    is marked at its row and at the rows up to the next checked row either side, in the same pass.
    """
    from . import collision as CO
    n = len(toolpath)
    pi = np.asarray(toolpath.pass_index)
    step = max(1, n // 3000)
    sel = _decimate(toolpath, step)[::every]
    spread = step * every
    cand = F.candidates(robot, _subpath(toolpath, sel), cell, T_base_scan, R_ref=R_ref[sel])
    i, k, b = np.nonzero(np.isfinite(cand.node_cost))
    out = np.zeros((n, len(cand.gammas), cand.q.shape[2]), bool)
    h = CO.colliding(scene, cand.q[i, k, b])
    r, k, b = sel[i[h]], k[h], b[h]
    for o in range(-spread, spread + 1):
        j = r + o
        ok = (j >= 0) & (j < n)
        ok[ok] &= pi[j[ok]] == pi[r[ok]]
        out[j[ok], k[ok], b[ok]] = True
    return out


LIMIT_SLACK_RAD = 2 * DEG   # rows this near the limit of a joint that winds past it in their pass fail too


def limit_failures(robot, cell, q, toolpath, slack_rad: float = LIMIT_SLACK_RAD) -> list[dict]:
    """Rows where a joint (after unwinding) is outside its limits minus the margin, and the rows of
    the same pass within ``slack_rad`` more of that limit (a pass cut just at the limit winds past
    it again in the next plan, whose tool angles differ a little: a partial program would creep)."""
    m = cell.joint_margin_rad
    bad = (q < robot.q_min_rad + m - 1e-9) | (q > robot.q_max_rad - m + 1e-9)
    if bad.any() and slack_rad > 0:
        pi = np.asarray(toolpath.pass_index)
        lo_bad = q < robot.q_min_rad + m - 1e-9
        hi_bad = q > robot.q_max_rad - m + 1e-9
        for p in np.unique(pi[bad.any(axis=1)]):
            js = np.flatnonzero(pi == p)
            lo_j, hi_j = lo_bad[js].any(axis=0), hi_bad[js].any(axis=0)
            bad[js] |= (lo_j & (q[js] < robot.q_min_rad + m + slack_rad)) | (hi_j & (q[js] > robot.q_max_rad - m - slack_rad))
    rows = np.flatnonzero(bad.any(axis=1))
    ip = toolpath.index_in_pass()
    return [{"pass": int(toolpath.pass_index[i]), "index": int(ip[i]), "row": int(i),
             "reason": f"joint limit ({robot.joint_names[int(np.argmax(bad[i]))]} winds past its range)"}
            for i in rows]


def jump_failures(q, toolpath) -> list[dict]:
    """Rows inside a pass where some joint moves more than ``MAX_ROW_STEP_RAD`` to the next row: a
    jump of the tool angle or the wrist that the TCP cannot follow along the pass (the joint
    spline would swing the tool off the line between the rows)."""
    kind, pi = np.asarray(toolpath.kind), np.asarray(toolpath.pass_index)
    seg = (kind[:-1] == CONTACT) & (kind[1:] == CONTACT) & (np.diff(pi) == 0)
    step = np.abs(np.diff(q, axis=0)).max(axis=1)
    rows = np.flatnonzero(seg & (step > MAX_ROW_STEP_RAD))
    ip = toolpath.index_in_pass()
    return [{"pass": int(pi[i]), "index": int(ip[i]), "row": int(i),
             "reason": f"joint jump inside the pass ({np.rad2deg(step[i]):.0f} deg to the next point)"}
            for i in rows]


def _approach_row(robot, cell, T_flange, q_ref, branch, lift_m, normal_base):
    """Joint vector of the flange pose T_flange moved by lift_m along normal_base, on ``branch``."""
    T = T_flange.copy()
    T[:3, 3] = T[:3, 3] + lift_m * normal_base
    qs, ok = robot.ik_all(T[None])
    b = branch if qs.shape[1] > branch else 0
    if not ok[0, b]:
        return None
    q = qs[0, b]
    q = q_ref + F._wrap(q - q_ref)
    lo, hi = robot.q_min_rad, robot.q_max_rad
    if (q < lo).any() or (q > hi).any():
        return None
    return q


LIFT_SCALES = (1.0, 0.5, 0.25)   # approach / retract lifts tried: the cell's, then shorter ones


def checked_lift(robot, cell, plan: JointPlan, row: int, lift_m: float, normal_base, scene):
    """The approach (row 0) or retract (last row) move: the flange lifted along the surface normal
    ``normal_base`` (3,) (base frame) by the cell's ``lift_m``, or a shorter lift (``LIFT_SCALES``)
    where that one collides, on the plan's branch at ``row``.  The straight TCP line between the
    row and the lifted pose (the points the timing and the programs use: ``waypoints.transition_points``)
    and the lifted pose itself are checked against the part and the table (``collision.check``).

    Returns (q_lifted (J,) rad or None, lift used (m; 0 without a lift), failure or None): no
    lifted pose within reach and the joint limits gives (None, 0.0, None) (the program then starts
    or ends at the row, as without a lift); a lift that collides at every length gives a failure
    {"row", "reason"} naming the colliding pair."""
    from . import collision as CO
    from .waypoints import transition_points
    if not lift_m > 0:
        return None, 0.0, None
    hit = None
    for scale in LIFT_SCALES:
        qx = _approach_row(robot, cell, plan.T_flange[row], plan.q[row], int(plan.branch[row]), scale * lift_m,
                           normal_base)
        if qx is None:
            continue
        if scene is None:
            return qx, scale * lift_m, None
        pair = np.stack([plan.q[row], qx])
        Tf = np.asarray(robot.fk(pair)).reshape(-1, 4, 4)
        b = np.full(2, int(plan.branch[row]))
        _, f, qm = transition_points(robot, Tf, pair, b, np.ones(1, bool), cell.joint_margin_rad)
        qc, _ = CO.rows_to_check(np.vstack([pair[0], qm[np.argsort(f)], pair[1]]))
        hits = CO.check(scene, qc, max_hits=1)
        if not hits:
            return qx, scale * lift_m, None
        hit = hits[0][1]
    if hit is None:
        return None, 0.0, None
    what = "approach" if row == 0 else "retract"
    return None, 0.0, {"row": int(row), "reason": f"{what} move off the part: {hit} (lifts of "
                                                   f"{', '.join(f'{s * lift_m * 1e3:g}' for s in LIFT_SCALES)} mm tried)"}


def solve(toolpath, cell, progress=None, part=None) -> RobotResult:
    """Joint trajectory for ``toolpath`` (scan frame, metres) in ``cell``.

    part: (points (M, 3), outward normals (M, 3)) of the whole part, scan frame, metres, for the
    collision checks (part shell, grinder body) and the table height; default the path's contact
    rows.  A path that grinds only some of the part (a partial program) passes the planned contact
    rows, so the surface it leaves out is still an obstacle.

    Raises InfeasibleError (with failures [{"pass", "index", "row", "reason"}]) when the path
    cannot be run, InputError for an empty or malformed tool path.
    """
    from . import placement as PL
    progress = progress or QUIET
    robot = cell.robot
    if len(toolpath) == 0:
        raise InputError("the tool path is empty; plan a path with at least one pass first")
    if not np.isfinite(toolpath.positions_m).all() or not np.isfinite(toolpath.normals).all():
        raise InputError("the tool path has NaN/inf values; plan it again")
    feed = float(cell.feed_mps or toolpath.feed_mps)
    t_start = time.perf_counter()
    placement_info = {"automatic": False}
    R_ref = F.reference_rotations(toolpath)
    if cell.T_base_scan is None:
        with progress.stage("robot.placement"):
            ranked = PL.auto_place(robot, cell, toolpath, R_ref, progress)
        best_error = None
        for T_base_scan, info in ranked[:3]:
            try:
                res = _solve_at(toolpath, cell.with_placement(T_base_scan), progress, R_ref, feed, info, part)
            except InfeasibleError as exc:
                # all infeasible: the placement with the fewest failing rows (a partial program
                # goes on from it), the better ranked one on a tie
                if best_error is None or len(exc.all_failures) < len(best_error.all_failures):
                    best_error = exc
                continue
            res.summary["timing"]["solve_s"] = time.perf_counter() - t_start
            return res
        raise best_error
    res = _solve_at(toolpath, cell, progress, R_ref, feed, placement_info, part)
    res.summary["timing"]["solve_s"] = time.perf_counter() - t_start
    return res


def _solve_at(toolpath, cell, progress, R_ref, feed, placement_info, part=None) -> RobotResult:
    """Solve with the placement of ``cell`` (T_base_scan set)."""
    from . import collision as CO
    from . import timing as TM
    robot = cell.robot
    T_base_scan = np.asarray(cell.T_base_scan, np.float64)
    contact = np.asarray(toolpath.kind) == CONTACT
    P_base = toolpath.positions_m @ T_base_scan[:3, :3].T + T_base_scan[:3, 3]
    N_base = toolpath.normals @ T_base_scan[:3, :3].T
    if part is None:                        # the part: the path's contact rows, else the whole given part
        src = contact if contact.any() else np.ones(len(contact), bool)
        part = (toolpath.positions_m[src], toolpath.normals[src])
    part_P, part_N = (np.asarray(a, np.float64) for a in part)
    part_base = part_P @ T_base_scan[:3, :3].T + T_base_scan[:3, 3]
    prox = F.PartProximity(part_P, part_N)
    table_z = cell.table_top_z_m if cell.table_top_z_m is not None else \
        float(part_base[:, 2].min()) - cell.table_clearance_m
    with progress.stage("robot.ik"):
        replans: dict = {}                  # IK candidates kept across the re-plans below
        plan, failures = plan_joints(robot, cell, toolpath, T_base_scan, R_ref=R_ref, cache=replans, part=prox)
        forbid = None
        if plan is not None:
            plan, failures, forbid = limit_free_plan(robot, cell, toolpath, T_base_scan, R_ref, plan, cache=replans,
                                                     part=prox)
    scene = None
    if plan is not None and not failures:
        with progress.stage("robot.collision"):
            scene = CO.build_scene(robot, cell, part_base, part_N @ T_base_scan[:3, :3].T, table_z)
            plan, failures = collision_free_plan(robot, cell, toolpath, T_base_scan, R_ref, plan, scene, cache=replans,
                                                 forbid=forbid, part=prox)
        if plan is not None and not failures:
            failures = limit_failures(robot, cell, plan.q, toolpath)
    if plan is None or failures:
        first = failures[:3]
        desc = "; ".join(f"pass {f['pass']} point {f['index']}: {f['reason']}" for f in first)
        more = f" (+{len(failures) - 3} more)" if len(failures) > 3 else ""
        where = "automatic placement" if placement_info.get("automatic") else "the given placement"
        raise InfeasibleError(f"path not feasible on {robot.name} with {where}: {desc}{more}; "
                              "move the part (cell [placement]) or change the tool/robot", failures[:MAX_FAILURES],
                              cell=dict(cell.summary(), T_base_scan=T_base_scan.tolist(), placement=placement_info),
                              all_failures=failures)
    # --- approach and retract rows (timed, not part of the output rows), collision-checked
    q = plan.q
    ends = [checked_lift(robot, cell, plan, row, lift, N_base[row], scene)
            for row, lift in ((0, cell.approach_m), (len(q) - 1, cell.retract_m))]
    bad = [f for _, _, f in ends if f is not None]
    if bad:
        ip = toolpath.index_in_pass()
        failures = [dict(f, **{"pass": int(toolpath.pass_index[f["row"]]), "index": int(ip[f["row"]])}) for f in bad]
        raise InfeasibleError(f"path not feasible on {robot.name}: " + "; ".join(
            f"pass {f['pass']} point {f['index']}: {f['reason']}" for f in failures)
            + "; move the part (cell [placement]) or change the tool/robot", failures,
            cell=dict(cell.summary(), T_base_scan=T_base_scan.tolist(), placement=placement_info))
    (qa, approach_used, _), (qr, retract_used, _) = ends
    q_all = np.vstack([x for x in (qa[None] if qa is not None else None, q, qr[None] if qr is not None else None)
                       if x is not None])
    off = 1 if qa is not None else 0
    v = np.where(contact, feed, cell.transition_speed_mps)
    v_all = np.r_[[cell.transition_speed_mps] * off, v, [cell.transition_speed_mps] * (1 if qr is not None else 0)]
    kind_all = np.r_[[1] * off, toolpath.kind, [1] * (1 if qr is not None else 0)]
    with progress.stage("robot.timing"):
        n_all = len(q_all)
        T_all = robot.fk(q_all)
        branch_all = np.r_[[plan.branch[0]] * off, plan.branch, [plan.branch[-1]] * (1 if qr is not None else 0)]
        pass_all = np.r_[[toolpath.pass_index[0]] * off, toolpath.pass_index,
                         [toolpath.pass_index[-1]] * (1 if qr is not None else 0)]
        seg_contact = (kind_all[:-1] == 0) & (kind_all[1:] == 0) & (np.diff(pass_all) == 0)
        # waypoints: rows, with Cartesian points inside contact segments so that the joint
        # spline follows the straight TCP line (the TOPP-RA grid stays at the rows)
        n_seg = segment_subdivisions(T_all, cell.T_flange_tcp, seg_contact)
        seg_i, f, q_in = smooth_cartesian_points(robot, cell.T_flange_tcp, T_all, q_all, branch_all,
                                                 seg_contact & (n_seg > 1), n_seg)
        seg_t, f_t, q_t = off_part_points(robot, cell.T_flange_tcp, T_all, q_all, branch_all, ~seg_contact,
                                          cell.joint_margin_rad)
        keys = np.r_[np.arange(n_all, dtype=float), seg_i + f, seg_t + f_t]
        order = np.argsort(keys, kind="stable")
        n_in, n_t = len(seg_i), len(seg_t)
        is_row = np.r_[np.ones(n_all, bool), np.zeros(n_in + n_t, bool)][order]
        q_way = np.vstack([q_all, q_in, q_t])[order]
        v_way = np.r_[v_all, np.full(n_in, feed), np.full(n_t, cell.transition_speed_mps)][order]
        k_way = np.r_[kind_all, np.zeros(n_in, int), np.ones(n_t, int)][order]
        chord = np.linalg.norm(np.diff(TM.tcp_positions(robot, q_way, cell.T_flange_tcp), axis=0), axis=1)
        dq_way = np.abs(np.diff(q_way, axis=0)).max(axis=1)
        dense = (k_way[:-1] != 0) | (k_way[1:] != 0) | (0.05 * dq_way > 2 * chord)
        # off-part pieces: grid intervals of at most GRID_DQ_RAD joint motion and GRID_CHORD_M TCP
        # travel (2 to N_SUB per piece); time_path refines the grid where the limits need it
        n_int = np.maximum(np.ceil(dq_way / GRID_DQ_RAD), np.ceil(chord / GRID_CHORD_M))
        dense = np.where(dense, np.clip(n_int, 2, N_SUB), 1).astype(int)
        coarse_row = coarse_rows(kind_all, pass_all)
        coarse_way = np.r_[coarse_row, np.zeros(n_in + n_t, bool)][order]
        timing = TM.time_path(robot, q_way, cell.T_flange_tcp, v_way, dense=dense, is_grid=is_row, coarse=coarse_way,
                              track=k_way == 0)
    rows = np.arange(off, off + len(q))
    t_rows = timing.row_t[rows] - timing.row_t[rows[0]]
    speed = timing.tcp_speed_mps[off:off + len(q)]
    config = robot.config_bits(q)
    traj = JointTrajectory(t_s=t_rows, q_rad=q, pass_index=toolpath.pass_index, kind=toolpath.kind,
                           joint_names=robot.joint_names, robot=robot.name, tcp_speed_mps=speed, config=config,
                           T_base_scan=T_base_scan, T_flange_tcp=cell.T_flange_tcp)
    summary = {"feasibility": feasibility_summary(robot, cell, toolpath, plan, config, scene),
               "timing": timing_summary(robot, timing, toolpath, speed, t_rows, feed, off),
               "cell": dict(cell.summary(), T_base_scan=T_base_scan.tolist(), feed_mps=feed,
                            table_top_z_m=table_z, placement=placement_info,
                            approach_m=approach_used, retract_m=retract_used)}
    progress.say(f"robot {robot.name}: feasible, {toolpath.n_passes} passes, cycle {timing.duration_s:.1f} s "
                 f"(grinding at {feed * 1000:.0f} mm/s)")
    return RobotResult(trajectory=traj, summary=summary, timing=timing, row_index=rows)


def feasibility_summary(robot, cell, toolpath, plan: JointPlan, config, scene) -> dict:
    q = plan.q
    pi = np.asarray(toolpath.pass_index)
    changes = int(sum(len(np.unique(config[pi == p])) > 1 for p in np.unique(pi)))
    br_changes = int(sum(len(np.unique(plan.branch[pi == p])) > 1 for p in np.unique(pi)))
    margin = np.minimum(q - robot.q_min_rad, robot.q_max_rad - q).min(axis=0)
    sing = robot.singularity_measures(q)
    return {"feasible": True, "n_points": int(len(q)), "n_contact": int(toolpath.is_contact.sum()),
            "n_passes": int(toolpath.n_passes), "failures": [],
            "branch_changes_inside_passes": br_changes, "config_changes_inside_passes": changes,
            "configs": {int(k): int(v) for k, v in zip(*np.unique(config, return_counts=True))},
            "min_joint_margin_deg": dict(zip(robot.joint_names, np.round(np.rad2deg(margin), 2).tolist())),
            "min_wrist_singularity_deg": float(np.rad2deg(np.arcsin(np.clip(sing[:, 0].min(), 0, 1)))),
            "min_elbow_singularity_deg": float(np.rad2deg(np.arcsin(np.clip(sing[:, 1].min(), 0, 1)))),
            "min_shoulder_distance_m": float(sing[:, 2].min()),
            "tool_angle_deg": {"min": float(np.rad2deg(plan.gamma.min())), "max": float(np.rad2deg(plan.gamma.max()))},
            **({} if plan.tilt is None else {"tilt_deg": tilt_summary(plan.tilt, pi)}),
            "collision_checked": scene is not None, "collision_margin_m": cell.collision_margin_m,
            "checks": ["reach", "joint limits", "wrist/elbow/shoulder singularity", "collision part/table",
                       "approach/retract collision part/table",
                       "no joint jump inside passes",
                       "one branch per pass"]}


def tilt_summary(tilt_rad: np.ndarray, pass_index: np.ndarray) -> dict:
    """The chosen tool tilt: min, max and per pass (pass -> degrees; constant inside a pass)."""
    passes, first = np.unique(pass_index, return_index=True)
    deg = np.rad2deg(tilt_rad)
    return {"min": float(deg.min()), "max": float(deg.max()),
            "per_pass": {str(int(p)): round(float(deg[i]), 6) for p, i in zip(passes, first)}}


def timing_summary(robot, timing, toolpath, speed, t_rows, feed, off) -> dict:
    contact = toolpath.is_contact
    sp = speed[contact]
    qs = timing.path(timing.s, 1)
    qss = timing.path(timing.s, 2)
    vel = np.abs(qs * timing.sd[:, None]) / robot.qd_max_rad_s
    acc = np.abs(qss * (timing.sd ** 2)[:, None] + qs * timing.sdd[:, None]) / robot.qdd_max_rad_s2
    dt = np.diff(t_rows)
    both = contact[1:] & contact[:-1] & (np.diff(toolpath.pass_index) == 0)
    return {"cycle_time_s": timing.duration_s, "path_time_s": float(t_rows[-1]),
            "grinding_time_s": float(dt[both].sum()), "feed_mps": feed,
            "tcp_speed_contact_mps": {"min": float(sp.min()) if len(sp) else 0.0,
                                      "max": float(sp.max()) if len(sp) else 0.0,
                                      "mean": float(sp.mean()) if len(sp) else 0.0},
            "max_velocity_ratio_grid": float(vel.max()), "max_acceleration_ratio_grid": float(acc.max()),
            "n_grid": int(len(timing.s)), "compute_s": timing.compute_s, "solver": "toppra seidel"}
