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


def plan_motions(job) -> MotionPlan:
    """The motions of ``job`` (a ``PostJob``); see the module docstring."""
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
        T_flange = np.asarray(model.fk(q)).reshape(-1, 4, 4)
        branch = _branches(model, T_flange, q)
        mask = ~seg_contact
        seg, f, qv = W.transition_points(model, T_flange, q, branch, mask)
        idx, q_up = W.reconfiguration_lifts(model, job.T_flange_tcp, T_flange, q, branch, mask, seg)
        lifts = {int(i): qu for i, qu in zip(idx, q_up)}
        for s in np.unique(seg):
            if reconfig[s]:
                k = seg == s
                chains[int(s)] = qv[k][np.argsort(f[k])]
    fk = (lambda qq: np.asarray(model.fk(qq)).reshape(-1, 4, 4) @ job.T_flange_tcp) if model is not None else None

    rows, joint, Ts, qs, cs, ks, ps, vs, reasons, skipped = [], [], [], [], [], [], [], [], [], []

    def add(r, jnt, Tm, qm, c, k, p, v, why):
        rows.append(r); joint.append(jnt); Ts.append(Tm); qs.append(qm); cs.append(c)
        ks.append(k); ps.append(p); vs.append(v); reasons.append(why)

    lifted = _lifted_ends(model, job) if model is not None else (None, None)
    if lifted[0] is not None:                          # approach: joint move above point 0, then down
        Ta, qa = lifted[0]
        add(-1, True, Ta, qa, model.config_bits(qa[None])[0], TRANSITION, pi[0], job.feed_mps, "approach")
        add(0, False, T[0], q[0], cfg[0], kind[0], pi[0], job.feed_mps, "")
    else:
        add(0, True, T[0], q[0], cfg[0], kind[0], pi[0], job.tcp_speed_mps[0], "")
    last = 0                                           # the last row written
    for i in range(1, n):
        s = i - 1
        v = job.tcp_speed_mps[i]
        if not reconfig[s]:
            dp = np.linalg.norm(T[i, :3, 3] - T[last, :3, 3])
            Rrel = T[last, :3, :3].T @ T[i, :3, :3]
            ang = np.arccos(np.clip((np.trace(Rrel) - 1.0) / 2.0, -1.0, 1.0))
            if dp < SAME_POS_M and ang < SAME_ROT_RAD and np.abs(q[i] - q[last]).max() < 1e-6 and i < n - 1:
                skipped.append(i)
                continue
            add(i, False, T[i], q[i], cfg[i], kind[i], pi[i], v, "")
            last = i
            continue
        if s in lifts:
            qa, qb = lifts[s]
            Ta, Tb = fk(np.stack([qa, qb]))
            ca, cb = model.config_bits(np.stack([qa, qb]))
            add(-1, False, Ta, qa, ca, TRANSITION, pi[i], v, "lift")
            add(-1, True, Tb, qb, cb, TRANSITION, pi[i], v, "swing")
            add(i, False, T[i], q[i], cfg[i], kind[i], pi[i], v, "lower")
        elif s in chains:
            qc = chains[s]
            Tc, cc = fk(qc), model.config_bits(qc)
            for m in range(len(qc)):
                add(-1, True, Tc[m], qc[m], cc[m], TRANSITION, pi[i], v, "chain")
            add(i, True, T[i], q[i], cfg[i], kind[i], pi[i], v, "chain")
        else:
            add(i, True, T[i], q[i], cfg[i], kind[i], pi[i], v, "jump")
        last = i
    if lifted[1] is not None:                          # retract off the last point
        Tr, qr = lifted[1]
        add(-1, False, Tr, qr, model.config_bits(qr[None])[0], TRANSITION, pi[-1], job.feed_mps, "retract")
    return MotionPlan(row=np.array(rows, np.int64), joint=np.array(joint, bool),
                      T_base_tcp=np.array(Ts, np.float64).reshape(-1, 4, 4),
                      q_rad=np.array(qs, np.float64).reshape(-1, J), config=np.array(cs, np.int16),
                      kind=np.array(ks, np.int8), pass_index=np.array(ps, np.int32),
                      tcp_speed_mps=np.array(vs, np.float64), skipped=np.array(skipped, np.int64),
                      reason=np.array(reasons, dtype=object))
