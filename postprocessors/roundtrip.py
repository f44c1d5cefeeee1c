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
    """Compare the programs ``programs`` (ProgramFiles) rendered by ``post`` for ``job`` with the job."""
    parsed = post.read(dict(programs.files), programs.main)
    motions = parsed.motions
    problems = []
    n = len(job)
    if len(motions) != n:
        problems.append(f"{len(motions)} motion instructions for {n} path points")
    lin = [(i, m) for i, m in enumerate(motions[:n]) if m.kind == "linear"]
    jnt = [(i, m) for i, m in enumerate(motions[:n]) if m.kind == "joint"]
    if motions and motions[0].kind != "joint":
        problems.append("the first motion is not a joint move")
    pos_err = ori_err = 0.0
    if lin:
        idx = np.array([i for i, _ in lin])
        T = np.stack([m.T_base_tcp for _, m in lin])
        dp, da = pose_errors(T, job.T_base_tcp[idx])
        pos_err, ori_err = float(dp.max()), float(da.max())
    joint_err = 0.0
    fk_pos = fk_ori = None
    if jnt:
        idx = np.array([i for i, _ in jnt])
        q = np.stack([m.q_rad for _, m in jnt])
        joint_err = float(np.degrees(np.abs(q - job.q_rad[idx])).max())
        if robot is not None:
            T = _fk(robot, q) @ job.T_flange_tcp
            dp, da = pose_errors(T, job.T_base_tcp[idx])
            fk_pos, fk_ori = float(dp.max()), float(da.max())
    if robot is not None and fk_all and lin:
        idx = np.array([i for i, _ in lin])
        T = _fk(robot, job.q_rad[idx]) @ job.T_flange_tcp
        Tw = np.stack([m.T_base_tcp for _, m in lin])
        dp, da = pose_errors(T, Tw)
        fk_pos = max(fk_pos or 0.0, float(dp.max()))
        fk_ori = max(fk_ori or 0.0, float(da.max()))
    n_status = 0
    # configuration bits recomputed from the joint values by the robot model when there is one
    cfg = job.config if robot is None else np.asarray(robot.config_bits(job.q_rad), np.int64)
    for i, m in lin:
        bad = post.status_problems(m.status, job.q_rad[i], int(cfg[i]))
        if bad:
            n_status += 1
            if n_status <= 5:
                problems.append(f"point {i}: " + "; ".join(bad))
    if pos_err > pos_tol_mm or ori_err > ori_tol_deg:
        problems.append(f"targets differ from the plan by up to {pos_err:.4g} mm / {ori_err:.4g} deg")
    if joint_err > ori_tol_deg:
        problems.append(f"joint targets differ from the plan by up to {joint_err:.4g} deg")
    if fk_pos is not None and (fk_pos > pos_tol_mm or fk_ori > ori_tol_deg):
        problems.append(f"FK of the joint values differs from the targets by up to {fk_pos:.4g} mm / {fk_ori:.4g} deg")
    return RoundTrip(n, len(motions), pos_err, ori_err, joint_err, fk_pos, fk_ori, n_status, problems)
