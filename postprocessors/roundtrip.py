"""Round trip: read rendered programs back and compare every target with the planned path.

``round_trip(post, job, programs, robot=None) -> RoundTrip``:

* one motion instruction per path point (a joint move to point 0, then one Cartesian move per point);
* Cartesian targets (read back and mapped to the robot base frame) against ``job.T_base_tcp``;
* joint targets through forward kinematics, ``FK(q) @ T_flange_tcp`` (when a robot model is given):
  pinocchio on the robot's URDF (``robot.fk_pin``) when the model has it, else ``robot.fk``; both map
  (M, J) joints to (M, 4, 4) flange poses, against ``job.T_base_tcp``, and against the planned joint values;
* the configuration numbers of every Cartesian target (KUKA S/T, ABB confdata) against the joint
  values of that point (``post.status_problems``);
* optionally the Cartesian targets against FK of the planned joints (``fk_all=True``), which shows
  that the chosen joint solution really reaches the written target.
Errors are in mm and degrees.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RoundTrip:
    n_points: int
    n_motions: int
    max_pos_err_mm: float
    max_ori_err_deg: float
    max_joint_err_deg: float
    max_fk_pos_err_mm: float | None
    max_fk_ori_err_deg: float | None
    n_status_problems: int
    problems: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["ok"] = self.ok
        d["problems"] = self.problems[:20]
        return d


def pose_errors(T_a: np.ndarray, T_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (mm) and rotation-angle (deg) differences of two (N, 4, 4) pose stacks."""
    dp = np.linalg.norm(T_a[:, :3, 3] - T_b[:, :3, 3], axis=1) / 1e-3
    Rrel = np.einsum("nji,njk->nik", T_a[:, :3, :3], T_b[:, :3, :3])
    c = np.clip((np.trace(Rrel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    # small angles: the skew part is more accurate than arccos near 1
    s = 0.5 * np.linalg.norm(np.stack([Rrel[:, 2, 1] - Rrel[:, 1, 2], Rrel[:, 0, 2] - Rrel[:, 2, 0],
                                       Rrel[:, 1, 0] - Rrel[:, 0, 1]], axis=1), axis=1)
    return dp, np.degrees(np.arctan2(s, c))


def _fk(robot, q: np.ndarray) -> np.ndarray:
    fk = getattr(robot, "fk_pin", None) or robot.fk
    return np.asarray(fk(q)).reshape(-1, 4, 4)


def round_trip(post, job, programs, robot=None, pos_tol_mm: float = 0.01, ori_tol_deg: float = 0.01,
               fk_all: bool = False) -> RoundTrip:
    """Compare the programs ``programs`` (ProgramFiles) rendered by ``post`` for ``job`` with the job.

    The instructions are compared one by one with the job's motion plan (``motions.plan_motions``:
    the path rows, zero-length moves left out, reconfiguration lifts and joint moves inserted); every
    path row must be written, or be a zero-length repeat of the row before.
    """
    from .motions import plan_motions
    plan = plan_motions(job)
    parsed = post.read(dict(programs.files), programs.main)
    motions = parsed.motions
    problems = []
    n = len(plan)
    written = np.zeros(len(job), bool)
    written[plan.row[plan.row >= 0]] = True
    for r in plan.skipped:
        if r < 1 or np.linalg.norm(job.T_base_tcp[r, :3, 3] - job.T_base_tcp[r - 1, :3, 3]) > 1e-6:
            problems.append(f"row {r} is left out but is not a zero-length move")
    written[plan.skipped] = True
    if not written.all():
        problems.append(f"{int((~written).sum())} path rows are not written")
    if len(motions) != n:
        problems.append(f"{len(motions)} motion instructions for {n} planned motions ({len(job)} path points)")
    kinds = ["joint" if j else "linear" for j in plan.joint]
    wrong = [i for i, m in enumerate(motions[:n]) if m.kind != kinds[i]]
    if wrong:
        problems.append(f"{len(wrong)} motions of the wrong kind (first motion {wrong[0]}: {motions[wrong[0]].kind}, "
                        f"planned {kinds[wrong[0]]})")
    lin = [(i, m) for i, m in enumerate(motions[:n]) if m.kind == "linear" and kinds[i] == "linear"]
    jnt = [(i, m) for i, m in enumerate(motions[:n]) if m.kind == "joint" and kinds[i] == "joint"]
    if motions and motions[0].kind != "joint":
        problems.append("the first motion is not a joint move")
    pos_err = ori_err = 0.0
    if lin:
        idx = np.array([i for i, _ in lin])
        T = np.stack([m.T_base_tcp for _, m in lin])
        dp, da = pose_errors(T, plan.T_base_tcp[idx])
        pos_err, ori_err = float(dp.max()), float(da.max())
    joint_err = 0.0
    fk_pos = fk_ori = None
    if jnt:
        idx = np.array([i for i, _ in jnt])
        q = np.stack([m.q_rad for _, m in jnt])
        joint_err = float(np.degrees(np.abs(q - plan.q_rad[idx])).max())
        if robot is not None:
            T = _fk(robot, q) @ job.T_flange_tcp
            dp, da = pose_errors(T, plan.T_base_tcp[idx])
            fk_pos, fk_ori = float(dp.max()), float(da.max())
    if robot is not None and fk_all and lin:
        idx = np.array([i for i, _ in lin])
        T = _fk(robot, plan.q_rad[idx]) @ job.T_flange_tcp
        Tw = np.stack([m.T_base_tcp for _, m in lin])
        dp, da = pose_errors(T, Tw)
        fk_pos = max(fk_pos or 0.0, float(dp.max()))
        fk_ori = max(fk_ori or 0.0, float(da.max()))
    n_status = 0
    # configuration bits recomputed from the joint values by the robot model when there is one
    cfg = plan.config if robot is None else np.asarray(robot.config_bits(plan.q_rad), np.int64)
    for i, m in lin:
        bad = post.status_problems(m.status, plan.q_rad[i], int(cfg[i]))
        if bad:
            n_status += 1
            if n_status <= 5:
                problems.append(f"motion {i} (row {plan.row[i]}): " + "; ".join(bad))
    if pos_err > pos_tol_mm or ori_err > ori_tol_deg:
        problems.append(f"targets differ from the plan by up to {pos_err:.4g} mm / {ori_err:.4g} deg")
    if joint_err > ori_tol_deg:
        problems.append(f"joint targets differ from the plan by up to {joint_err:.4g} deg")
    if fk_pos is not None and (fk_pos > pos_tol_mm or fk_ori > ori_tol_deg):
        problems.append(f"FK of the joint values differs from the targets by up to {fk_pos:.4g} mm / {fk_ori:.4g} deg")
    return RoundTrip(len(job), len(motions), pos_err, ori_err, joint_err, fk_pos, fk_ori, n_status, problems)


def follow(robot, parsed, T_flange_tcp) -> dict:
    """Follow a program read back as a controller would, and report its configuration changes.

    Joint moves go to their joint values.  A linear move keeps the arm configuration: the joints
    after it are the IK solution of its target nearest the joints before it (the unwrapped
    continuation, as KRL LIN, RAPID MoveL and URScript movel/movep do).  Returns
    ``{"q": (M, J) joints after each motion, "linear_config_changes": [motion indices whose linear
    move changes the configuration bits or moves a joint more than 30 deg], "joint_config_changes":
    [motion indices of joint moves that change the configuration bits or move a joint more than
    30 deg]}``.
    """
    from helmetcam.robot.feasibility import _wrap
    ms = parsed.motions
    J = robot.n_joints
    q = np.zeros((len(ms), J))
    lin_bad, jnt_big = [], []
    cur = None
    lin_idx = [i for i, m in enumerate(ms) if m.kind == "linear"]
    sols = ok = None
    if lin_idx:
        Tf = np.stack([ms[i].T_base_tcp for i in lin_idx]) @ np.linalg.inv(T_flange_tcp)
        sols, ok = robot.ik_all(Tf)
    where = {i: k for k, i in enumerate(lin_idx)}
    limit = np.radians(30.0)
    for i, m in enumerate(ms):
        if m.kind == "joint":
            new = np.asarray(m.q_rad, float)
            if cur is not None and (np.abs(new - cur).max() > limit
                                    or robot.config_bits(new[None])[0] != robot.config_bits(cur[None])[0]):
                jnt_big.append(i)
        else:
            if cur is None:
                raise ValueError("the program starts with a linear move")
            k = where[i]
            cand = cur + _wrap(sols[k] - cur)
            d = np.abs(cand - cur).max(axis=1)
            d[~ok[k]] = np.inf
            new = cand[int(np.argmin(d))]
            if not np.isfinite(d.min()) or d.min() > limit \
                    or robot.config_bits(new[None])[0] != robot.config_bits(cur[None])[0]:
                lin_bad.append(i)
        q[i] = new
        cur = new
    return {"q": q, "linear_config_changes": lin_bad, "joint_config_changes": jnt_big}
