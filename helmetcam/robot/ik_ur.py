"""Closed-form forward and inverse kinematics of the Universal Robots arms (standard DH).

Frame 0 is the controller's base frame (URScript ``p[...]`` poses), frame 6 the tool flange
(tool0, z out).  A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i), alpha = (pi/2, 0, 0, pi/2, -pi/2, 0).
The joint angles equal the teach pendant's.  Vectorised over N poses.

Branches ``b = 4 * shoulder + 2 * elbow + wrist``: shoulder selects the sign of the acos term of
q1, elbow 1 = q3 negative (the -acos solution), wrist 1 = the -acos solution of q5 (q5 < 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_BRANCHES = 8
ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])


@dataclass(frozen=True)
class URParams:
    """UR DH lengths in metres."""

    d1: float
    a2: float
    a3: float
    d4: float
    d5: float
    d6: float

    @property
    def a(self):
        return np.array([0.0, self.a2, self.a3, 0.0, 0.0, 0.0])

    @property
    def d(self):
        return np.array([self.d1, 0.0, 0.0, self.d4, self.d5, self.d6])


def _dh(theta, d, a, alpha):
    """(N, 4, 4) Rz(theta) Tz(d) Tx(a) Rx(alpha) for theta (N,)."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    T = np.zeros(theta.shape + (4, 4))
    T[..., 0, 0] = ct; T[..., 0, 1] = -st * ca; T[..., 0, 2] = st * sa; T[..., 0, 3] = a * ct
    T[..., 1, 0] = st; T[..., 1, 1] = ct * ca; T[..., 1, 2] = -ct * sa; T[..., 1, 3] = a * st
    T[..., 2, 1] = sa; T[..., 2, 2] = ca; T[..., 2, 3] = d
    T[..., 3, 3] = 1.0
    return T


def _inv(T):
    R = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = R
    out[..., :3, 3] = -(R @ T[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def wrap(a):
    """Angles wrapped to [-pi, pi]."""
    return a - (2 * np.pi) * np.round(a * (1 / (2 * np.pi)))


def fk(p: URParams, q) -> np.ndarray:
    """(N, 6) joints (rad) -> (N, 4, 4) T_base_flange (controller base, metres)."""
    q = np.atleast_2d(np.asarray(q, np.float64))
    a, d = p.a, p.d
    T = _dh(q[:, 0], d[0], a[0], ALPHA[0])
    for i in range(1, 6):
        T = T @ _dh(q[:, i], d[i], a[i], ALPHA[i])
    return T


def ik(p: URParams, T_base_flange: np.ndarray):
    """All eight branches: returns ``(q (N, 8, 6) rad wrapped to (-pi, pi], ok (N, 8) bool)``."""
    T = np.asarray(T_base_flange, np.float64).reshape(-1, 4, 4)
    n = len(T)
    R = T[:, :3, :3]
    pos = T[:, :3, 3]
    p05 = pos - p.d6 * R[:, :, 2]
    rho = np.hypot(p05[:, 0], p05[:, 1])
    ok_1 = rho >= abs(p.d4)
    ac = np.arccos(np.clip(p.d4 / np.maximum(rho, 1e-12), -1, 1))
    ang = np.arctan2(p05[:, 1], p05[:, 0])
    q = np.zeros((n, 8, 6))
    ok = np.zeros((n, 8), bool)
    for s in (0, 1):
        q1 = ang + (ac if s == 0 else -ac) + np.pi / 2
        s1, c1 = np.sin(q1), np.cos(q1)
        c5 = (pos[:, 0] * s1 - pos[:, 1] * c1 - p.d4) / p.d6
        ok5 = ok_1 & (np.abs(c5) <= 1.0)
        a5 = np.arccos(np.clip(c5, -1, 1))
        for wf in (0, 1):
            q5 = a5 if wf == 0 else -a5
            s5 = np.sin(q5)
            s5s = np.where(np.abs(s5) < 1e-12, 1e-12, s5)
            # q6 from the x and y axes of the flange seen from frame 1
            q6 = np.arctan2((-R[:, 0, 1] * s1 + R[:, 1, 1] * c1) / s5s,
                            (R[:, 0, 0] * s1 - R[:, 1, 0] * c1) / s5s)
            q6 = np.where(np.abs(s5) < 1e-9, 0.0, q6)
            # T14 = T01^-1 T06 T46^-1 in closed form (only its planar part is needed):
            # R46 = Rz(q5) Rx(-pi/2) Rz(q6), p46 = (-s5 d6, c5 d6, d5), R01 = Rz(q1) Rx(pi/2)
            c5, c6, s6 = np.cos(q5), np.cos(q6), np.sin(q6)
            r0 = np.stack([c5 * c6, -c5 * s6, -s5], axis=1)     # rows of R46
            r1 = np.stack([s5 * c6, -s5 * s6, c5], axis=1)
            r2 = np.stack([-s6, -c6, np.zeros_like(s6)], axis=1)
            w = r0                                               # R46^T e1
            m = r0 * (-s5 * p.d6)[:, None] + r1 * (c5 * p.d6)[:, None] + r2 * p.d5   # R46^T p46
            v = np.einsum("nij,nj->ni", R, w)
            u = pos - np.einsum("nij,nj->ni", R, m)
            u[:, 2] -= p.d1
            px = c1 * u[:, 0] + s1 * u[:, 1]
            py = u[:, 2]
            q234 = np.arctan2(v[:, 2], c1 * v[:, 0] + s1 * v[:, 1])
            L = np.hypot(px, py)
            c3 = (L * L - p.a2 ** 2 - p.a3 ** 2) / (2 * p.a2 * p.a3)
            ok3 = ok5 & (np.abs(c3) <= 1.0)
            a3 = np.arccos(np.clip(c3, -1, 1))
            for e in (0, 1):
                q3 = a3 if e == 0 else -a3
                q2 = np.arctan2(py, px) - np.arctan2(p.a3 * np.sin(q3), p.a2 + p.a3 * np.cos(q3))
                q4 = q234 - q2 - q3
                b = 4 * s + 2 * e + wf
                q[:, b] = np.stack([q1, q2, q3, q4, q5, q6], axis=1)
                ok[:, b] = ok3
    return wrap(q), ok


def singularity_measures(p: URParams, q) -> np.ndarray:
    """(N, 3): wrist |sin q5|, elbow |sin q3|, shoulder: distance (m) of the wrist point (origin of
    frame 5 projected) from the axis-1 line minus |d4| (0 = shoulder singular)."""
    q = np.atleast_2d(q)
    T = fk(p, q)
    p05 = T[:, :3, 3] - p.d6 * T[:, :3, 2]
    rho = np.hypot(p05[:, 0], p05[:, 1])
    return np.stack([np.abs(np.sin(q[:, 4])), np.abs(np.sin(q[:, 2])), np.abs(rho - abs(p.d4))], axis=1)


def config_bits(p: URParams, q) -> np.ndarray:
    """(N,) int16: bit0 = shoulder branch (wrist point on the -acos side of axis 1, "left"),
    bit1 = elbow negative (q3 < 0), bit2 = axis 5 negative (q5 < 0)."""
    q = np.atleast_2d(q)
    T = fk(p, q)
    p05 = T[:, :3, 3] - p.d6 * T[:, :3, 2]
    ang = np.arctan2(p05[:, 1], p05[:, 0])
    # q1 = ang +- acos(d4/rho) + pi/2: the sign tells the branch
    rel = wrap(q[:, 0] - ang - np.pi / 2)
    back = rel < 0
    return (back.astype(np.int16) | ((q[:, 2] < 0).astype(np.int16) << 1)
            | ((q[:, 4] < 0).astype(np.int16) << 2)).astype(np.int16)
