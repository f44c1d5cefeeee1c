"""Numeric inverse kinematics with pinocchio (damped least squares), for any URDF arm.

Used for robots without an analytic solver (``[ik] kind = "numeric"`` in robot.toml) and as the
speed baseline of ``helmetcam bench robot``.  Each pose is seeded from the previous solution, so a
smooth path converges in a few iterations per point.
"""

from __future__ import annotations

import numpy as np


def ik_point(model, data, fid, T_target, q0, q_min, q_max, iters: int = 60, tol: float = 1e-12,
             damping: float = 1e-6):
    """One pose: returns ``(q (J,), ok)``; error measured as the 6-vector log(T_cur^-1 T_target)."""
    import pinocchio as pin
    oMdes = pin.SE3(T_target[:3, :3].copy(), T_target[:3, 3].copy())
    q = np.array(q0, np.float64)
    for _ in range(iters):
        pin.framesForwardKinematics(model, data, q)
        iMd = data.oMf[fid].actInv(oMdes)
        err = pin.log6(iMd).vector
        if err @ err < tol:
            return q, True
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
        J = -pin.Jlog6(iMd.inverse()) @ J
        dq = -J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)
        q = np.clip(pin.integrate(model, q, dq), q_min, q_max)
    return q, False


def ik_path(robot, T_base_flange: np.ndarray, q_seed) -> tuple[np.ndarray, np.ndarray]:
    """Numeric IK along a path: (N, 4, 4) -> ``(q (N, J) rad, ok (N,) bool)``, seeded point to point."""
    m = robot.pin_model
    d = m.createData()
    fid = robot.flange_frame_id
    q = np.array(q_seed, np.float64)
    out = np.zeros((len(T_base_flange), robot.n_joints))
    ok = np.zeros(len(T_base_flange), bool)
    for i, T in enumerate(T_base_flange):
        q, ok[i] = ik_point(m, d, fid, T, q, robot.q_min_rad, robot.q_max_rad)
        out[i] = q
    return out, ok


def manipulability(robot, q_rad) -> np.ndarray:
    """(N,) Yoshikawa manipulability sqrt(det(J J^T)) of the flange Jacobian (a singularity measure)."""
    import pinocchio as pin
    m = robot.pin_model
    d = m.createData()
    q = np.atleast_2d(q_rad)
    out = np.empty(len(q))
    for i, qi in enumerate(q):
        J = pin.computeFrameJacobian(m, d, qi, robot.flange_frame_id, pin.LOCAL_WORLD_ALIGNED)
        out[i] = np.sqrt(max(np.linalg.det(J @ J.T), 0.0))
    return out
