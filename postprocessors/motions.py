"""Which motion instruction each step of the path becomes: linear, joint, or a lifted reconfiguration.

A controller keeps the arm configuration along a linear move (KRL LIN ignores S/T, RAPID MoveL
under ``ConfL \\On`` stops when the configuration cannot be kept, URScript movel/movep follow the
nearest joint solution).  Where the robot stage changes the joint branch, or a joint moves a lot,
between two rows, the program must move in joint space instead, the same way the timed trajectory
does (``helmetcam.robot.waypoints``):

* a step off the part (not between two contact rows of one pass) whose joints move more than
  ``RECONFIG_MIN_RAD`` (or whose configuration bits change) and that the robot stage lifted
  (``reconfiguration_lifts``): a linear move ``RECONFIG_LIFT_M`` back along the tool axis on the old
  posture, a joint move to the lifted pose on the new posture, a linear move down to the row;
* such a step that the robot stage followed on its straight Cartesian line (``transition_points``,
  a long retract turning the wrist): joint moves through those same Cartesian points (small joint
  steps, the same path the timing and the collision check used) and a joint move to the row;
* any other step that changes the configuration or jumps (no robot model, or IK failed where the
  stage would lift): a joint move straight to the row;
* every other step: a linear move.  A row at the same pose as the one before (a zero-length move)
  is not written;
* with a robot model and the cell's approach / retract (``job.approach_m``, ``retract_m``), the
  program starts with a joint move to the first point lifted along its normal, moves down to it,
  and ends lifted off the last point, as the timed trajectory does (else it starts with a joint
  move to the first point).

``plan_motions(job) -> MotionPlan`` does this once per render; the post-processors write one
instruction per motion, and the round trip compares what it reads back with the same plan.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from helmetcam.types import CONTACT, TRANSITION

SAME_POS_M = 1e-6          # a move shorter than this ...
SAME_ROT_RAD = 1e-4        # ... turning less than this is zero-length: not written

LINEAR, JOINT = 0, 1


@dataclass(frozen=True, eq=False)
class MotionPlan:
    """The motions of a program, in execution order (M motions, the first a joint move).

    row:        (M,) int64 the path row a motion goes to; -1 for an inserted (via) motion.
    joint:      (M,) bool joint move (True) or linear move.
    T_base_tcp: (M, 4, 4) target poses in the robot base frame, m.
    q_rad:      (M, J) joint values at the target, rad (controller convention).
    config:     (M,) int16 configuration bits at the target.
    kind:       (M,) int8 CONTACT / TRANSITION (via motions: TRANSITION).
    pass_index: (M,) int32; tcp_speed_mps: (M,) speed arriving, m/s.
    skipped:    (K,) rows not written (zero-length moves).
    reason:     (M,) str: "" (a row), "lift", "swing", "lower", "chain" (through the stage's
                Cartesian points), "jump" (a joint move straight to a row), "approach", "retract".
    """

    row: np.ndarray
    joint: np.ndarray
    T_base_tcp: np.ndarray
    q_rad: np.ndarray
    config: np.ndarray
    kind: np.ndarray
    pass_index: np.ndarray
    tcp_speed_mps: np.ndarray
    skipped: np.ndarray
    reason: np.ndarray

    def __len__(self) -> int:
        return len(self.row)


def _model(job):
    """The job's robot model (``job.robot_model``) when its joints are the job's, else None."""
    model = job.robot_model
    return model if model is not None and model.n_joints == job.n_joints else None


def _branches(model, T_flange: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N,) the IK branch index of every row's joints (the solution equal to q up to turns)."""
    from helmetcam.robot.feasibility import _wrap
    qs, ok = model.ik_all(T_flange)
    d = np.abs(_wrap(qs - q[:, None, :])).max(axis=2)
    d[~ok] = np.inf
    return d.argmin(axis=1)


def _lifted_ends(model, job):
    """((T_base_tcp, q) above the first point, (T, q) above the last) lifted by ``job.approach_m`` /
    ``retract_m`` along the surface normal (back along the tool axis) on the row's own branch, or
    None where there is no lift or no IK near the row's joints within the limits."""
    from helmetcam.robot.feasibility import _wrap
    out = []
    for row, lift in ((0, job.approach_m), (len(job) - 1, job.retract_m)):
        if not lift > 0:
            out.append(None)
            continue
        T = np.array(job.T_base_tcp[row])
        T[:3, 3] -= lift * T[:3, 2]
        qs, ok = model.ik_all((T @ np.linalg.inv(job.T_flange_tcp))[None])
        q0 = job.q_rad[row]
        cand = q0 + _wrap(qs[0] - q0)
        d = np.abs(cand - q0).max(axis=1)
        d[~ok[0]] = np.inf
        b = int(np.argmin(d))
        qb = cand[b]
        good = d[b] < 0.5 and (qb >= model.q_min_rad).all() and (qb <= model.q_max_rad).all() \
            and model.config_bits(qb[None])[0] == model.config_bits(q0[None])[0]
        out.append((T, qb) if good else None)
    return out[0], out[1]


def _same_pose_rows(job, rows_ok: np.ndarray) -> np.ndarray:
    """(N,) bool: the rows not written because they repeat the pose of the last row written (a
    zero-length move: closer than ``SAME_POS_M``, turned less than ``SAME_ROT_RAD``, joints within
    1e-6 rad).  rows_ok: (N,) bool, the rows that may be left out (a linear step, not the last row).
    A row is compared with the last row written before it, which is the row before unless that one
    was left out: the exact test runs only where a vectorised bound lets it through."""
    T, q = job.T_base_tcp, job.q_rad
    n = len(T)
    skip = np.zeros(n, bool)
    if n < 2:
        return skip
    near = np.r_[False, np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1) < 2 * SAME_POS_M] & rows_ok

    def same(i: int, last: int) -> bool:
        dp = np.linalg.norm(T[i, :3, 3] - T[last, :3, 3])
        Rrel = T[last, :3, :3].T @ T[i, :3, :3]
        ang = np.arccos(np.clip((np.trace(Rrel) - 1.0) / 2.0, -1.0, 1.0))
        return bool(dp < SAME_POS_M and ang < SAME_ROT_RAD and np.abs(q[i] - q[last]).max() < 1e-6)

    heap = np.flatnonzero(near).tolist()        # sorted: a valid heap
    seen = set()
    while heap:
        i = heapq.heappop(heap)
        if i in seen:
            continue
        seen.add(i)
        last = i - 1
        while skip[last]:
            last -= 1
        if rows_ok[i] and same(i, last):
            skip[i] = True
            if i + 1 < n:                       # the next row compares with an earlier row now
                heapq.heappush(heap, i + 1)
    return skip


def plan_motions(job) -> MotionPlan:
    """The motions of ``job`` (a ``PostJob``); see the module docstring.

    Built with array operations: each row contributes its own motion (none when it is a
    zero-length move), preceded by the motions inserted before it (the approach before row 0,
    the lift and swing or the chain of a reconfiguration), the retract comes last."""
    from helmetcam.robot import waypoints as W
    n, J = len(job), job.n_joints
    q, cfg, kind, pi = job.q_rad, np.asarray(job.config, np.int64), job.kind, job.pass_index
    T = job.T_base_tcp
    model = _model(job)
    seg_contact = (kind[:-1] == CONTACT) & (kind[1:] == CONTACT) & (np.diff(pi) == 0)
    step = np.abs(np.diff(q, axis=0)).max(axis=1) if n > 1 else np.zeros(0)
    reconfig = (step > W.RECONFIG_MIN_RAD) | (np.diff(cfg) != 0)
    lifts: dict = {}
    chains: dict = {}
    if model is not None and n > 1 and (reconfig & ~seg_contact).any():
        mask = ~seg_contact
        ends = np.zeros(n, bool)                # the rows of the segments off the part: only their flange
        ends[:-1] |= mask                       # pose and branch are used
        ends[1:] |= mask
        T_flange = np.tile(np.eye(4), (n, 1, 1))
        T_flange[ends] = np.asarray(model.fk(q[ends])).reshape(-1, 4, 4)
        branch = np.zeros(n, np.int64)
        branch[ends] = _branches(model, T_flange[ends], q[ends])
        seg, f, qv = W.transition_points(model, T_flange, q, branch, mask)
        idx, q_up = W.reconfiguration_lifts(model, job.T_flange_tcp, T_flange, q, branch, mask, seg)
        lifts = {int(i): qu for i, qu in zip(idx, q_up)}
        for s in np.unique(seg):
            if reconfig[s]:
                k = seg == s
                chains[int(s)] = qv[k][np.argsort(f[k])]
    fk = (lambda qq: np.asarray(model.fk(qq)).reshape(-1, 4, 4) @ job.T_flange_tcp) if model is not None else None

    # each row's own motion: linear, except row 0 (a joint move unless the program approaches it) and
    # the reconfigurations (joint moves, or the linear lowering after a lift)
    rc = np.r_[False, reconfig] if n > 1 else np.zeros(n, bool)
    own_joint = rc.copy()
    own_reason = np.full(n, "", dtype=object)
    speed = np.array(job.tcp_speed_mps, np.float64)
    inserted: dict = {}                         # row -> [(T, q, config, joint, reason)] before its own motion
    lifted = _lifted_ends(model, job) if model is not None else (None, None)
    if lifted[0] is not None:                   # approach: joint move above point 0, then down
        Ta, qa = lifted[0]
        inserted[0] = [(Ta, qa, model.config_bits(qa[None])[0], True, "approach")]
        speed[0] = job.feed_mps
    else:
        own_joint[0] = True
    vias = []                                   # (row, joints (K, J), joint moves (K,), reasons) inserted
    for i in np.flatnonzero(rc).tolist():
        s = i - 1
        if s in lifts:
            vias.append((i, np.stack(lifts[s]), (False, True), ("lift", "swing")))
            own_joint[i], own_reason[i] = False, "lower"
        elif s in chains:
            vias.append((i, chains[s], (True,) * len(chains[s]), ("chain",) * len(chains[s])))
            own_reason[i] = "chain"
        else:
            own_reason[i] = "jump"
    if vias:                                    # their poses and configurations in one go
        q_via = np.vstack([v[1] for v in vias])
        T_via, c_via = fk(q_via), model.config_bits(q_via)
        k = 0
        for i, qv, joints, why in vias:
            inserted[i] = [(T_via[k + m], qv[m], c_via[k + m], joints[m], why[m]) for m in range(len(qv))]
            k += len(qv)
    rows_ok = ~rc
    rows_ok[0] = rows_ok[-1] = False
    skip = _same_pose_rows(job, rows_ok)
    own = ~skip

    n_before = np.zeros(n, np.int64)
    for i, extra in inserted.items():
        n_before[i] = len(extra)
    count = n_before + own
    first = np.cumsum(count) - count            # the first motion of each row's group
    retract = lifted[1] is not None
    M = int(count.sum()) + int(retract)
    row = np.full(M, -1, np.int64)
    joint = np.zeros(M, bool)
    T_out = np.empty((M, 4, 4))
    q_out = np.empty((M, J))
    c_out = np.empty(M, np.int16)
    k_out = np.full(M, TRANSITION, np.int8)
    p_out = np.empty(M, np.int32)
    v_out = np.empty(M, np.float64)
    reason = np.full(M, "", dtype=object)
    at = (first + n_before)[own]                # the rows' own motions
    r = np.flatnonzero(own)
    row[at], joint[at], T_out[at], q_out[at], c_out[at] = r, own_joint[r], T[r], q[r], cfg[r]
    k_out[at], p_out[at], v_out[at], reason[at] = kind[r], pi[r], speed[r], own_reason[r]
    for i, extra in inserted.items():           # inserted motions: transitions of the row's pass at its speed
        for m, (Tm, qm, cm, jm, why) in enumerate(extra):
            a = first[i] + m
            T_out[a], q_out[a], c_out[a], joint[a], reason[a] = Tm, qm, cm, jm, why
            p_out[a], v_out[a] = pi[i], speed[i]
    if retract:                                 # retract off the last point
        Tr, qr = lifted[1]
        T_out[-1], q_out[-1], c_out[-1], reason[-1] = Tr, qr, model.config_bits(qr[None])[0], "retract"
        p_out[-1], v_out[-1] = pi[-1], job.feed_mps
    return MotionPlan(row=row, joint=joint, T_base_tcp=T_out, q_rad=q_out, config=c_out, kind=k_out,
                      pass_index=p_out, tcp_speed_mps=v_out, skipped=np.flatnonzero(skip).astype(np.int64),
                      reason=reason)
