"""Analytic forward and inverse kinematics of ortho-parallel arms with a spherical wrist (OPW).

KUKA KR 16-2 and ABB IRB 2400 are OPW arms.  Everything is vectorised over N poses (numpy only).

Canonical convention (angles theta, before the controller's signs and offsets)::

    theta = sign * q_controller + offset          q_controller = sign * (theta - offset)

* joint 1 turns about the base z axis; the shoulder (joint 2 axis, along y of the turned frame)
  sits at (a1, b, c1).
* theta2 = theta3 = 0: upper arm (length c2) and forearm (length c3) point straight up; joints 2
  and 3 turn about +y, so a positive angle leans the arm forward (+x).
* a2 is the perpendicular offset of the wrist centre from the forearm line, along
  n = Ry(theta2 + theta3) x (forward in the upright pose).
* the wrist is spherical: R_36 = Rz(theta4) Ry(theta5) Rz(theta6) in the forearm frame
  R_03 = Rz(theta1) Ry(theta2 + theta3); the flange (tool0, z out of the flange) lies c4 along its z
  from the wrist centre.

The eight branches are indexed ``b = 4 * shoulder + 2 * elbow + wrist``:
shoulder 1 = wrist centre behind axis 1 (radial distance r < 0 in the arm plane),
elbow 1 = relative elbow angle beta = theta3 + atan2(a2, c3) negative ("elbow down" for a front
shoulder), wrist 1 = theta5 negative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_BRANCHES = 8


@dataclass(frozen=True)
class OPWParams:
    """OPW parameters (metres) and the controller mapping (sign (6,), offset_rad (6,))."""

    a1: float
    a2: float
    b: float
    c1: float
    c2: float
    c3: float
    c4: float
    sign: tuple
    offset_rad: tuple


def _rz(t):
    c, s = np.cos(t), np.sin(t)
    R = np.zeros(t.shape + (3, 3))
    R[..., 0, 0] = c; R[..., 0, 1] = -s; R[..., 1, 0] = s; R[..., 1, 1] = c; R[..., 2, 2] = 1
    return R


def _ry(t):
    c, s = np.cos(t), np.sin(t)
    R = np.zeros(t.shape + (3, 3))
    R[..., 0, 0] = c; R[..., 0, 2] = s; R[..., 2, 0] = -s; R[..., 2, 2] = c; R[..., 1, 1] = 1
    return R


def to_theta(p: OPWParams, q):
    return np.asarray(q, np.float64) * np.asarray(p.sign, np.float64) + np.asarray(p.offset_rad)


def to_q(p: OPWParams, theta):
    return (theta - np.asarray(p.offset_rad)) * np.asarray(p.sign, np.float64)


def wrap(a):
    """Angles wrapped to [-pi, pi]."""
    return a - (2 * np.pi) * np.round(a * (1 / (2 * np.pi)))


def fk(p: OPWParams, q) -> np.ndarray:
    """(N, 6) controller joints (rad) -> (N, 4, 4) T_base_flange (metres)."""
    th = to_theta(p, np.atleast_2d(q))
    t1, t2, t3 = th[:, 0], th[:, 1], th[:, 2]
    phi = t2 + t3
    u = p.c2 * np.sin(t2) + p.c3 * np.sin(phi) + p.a2 * np.cos(phi)
    w = p.c2 * np.cos(t2) + p.c3 * np.cos(phi) - p.a2 * np.sin(phi)
    c1, s1 = np.cos(t1), np.sin(t1)
    r = p.a1 + u
    C = np.stack([r * c1 - p.b * s1, r * s1 + p.b * c1, p.c1 + w], axis=1)
    R = _rz(t1) @ _ry(phi) @ _rz(th[:, 3]) @ _ry(th[:, 4]) @ _rz(th[:, 5])
    T = np.zeros((len(th), 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = C + p.c4 * R[:, :, 2]
    T[:, 3, 3] = 1
    return T


def ik(p: OPWParams, T_base_flange: np.ndarray):
    """All eight branches of the inverse kinematics.

    T_base_flange: (N, 4, 4) metres.  Returns ``(q, ok)``: q (N, 8, 6) controller joints (rad,
    wrapped to (-pi, pi]), ok (N, 8) bool (pose reachable on that branch).  Branch index as in the
    module docstring.  Near theta5 = 0 (wrist singular) theta4 is set to 0.
    """
    T = np.asarray(T_base_flange, np.float64).reshape(-1, 4, 4)
    n = len(T)
    R = T[:, :3, :3]
    C = T[:, :3, 3] - p.c4 * R[:, :, 2]
    rho2 = C[:, 0] ** 2 + C[:, 1] ** 2
    rr = np.sqrt(np.maximum(rho2 - p.b ** 2, 0.0))
    base_ang = np.arctan2(C[:, 1], C[:, 0])
    k2 = p.c3 ** 2 + p.a2 ** 2
    k = np.sqrt(k2)
    psi = np.arctan2(p.a2, p.c3)
    th = np.zeros((n, 8, 6))
    ok = np.ones((n, 8), bool)
    ok &= (rho2 >= p.b ** 2)[:, None]
    Rr0, Rr1, Rr2 = R[:, 0, :], R[:, 1, :], R[:, 2, :]          # rows of R
    for s in (0, 1):
        r = rr if s == 0 else -rr
        t1 = base_ang - np.arctan2(p.b, r)
        c1, s1 = np.cos(t1)[:, None], np.sin(t1)[:, None]
        a0 = c1 * Rr0 + s1 * Rr1                                # rows of Rz(-t1) R
        a1 = -s1 * Rr0 + c1 * Rr1
        u = r - p.a1
        w = C[:, 2] - p.c1
        cb = (u * u + w * w - p.c2 ** 2 - k2) / (2 * p.c2 * k)
        reach = np.abs(cb) <= 1.0
        beta0 = np.arccos(np.clip(cb, -1.0, 1.0))
        for e in (0, 1):
            beta = beta0 if e == 0 else -beta0
            t2 = np.arctan2(u, w) - np.arctan2(k * np.sin(beta), p.c2 + k * np.cos(beta))
            t3 = beta - psi
            cphi, sphi = np.cos(t2 + t3)[:, None], np.sin(t2 + t3)[:, None]
            # R36 = Ry(-phi) Rz(-t1) R, row by row
            m0 = cphi * a0 - sphi * Rr2
            m2 = sphi * a0 + cphi * Rr2
            s5 = np.hypot(m0[:, 2], a1[:, 2])
            t5 = np.arctan2(s5, m2[:, 2])
            sing = s5 < 1e-9
            t4 = np.where(sing, 0.0, np.arctan2(a1[:, 2], m0[:, 2]))
            t6 = np.where(sing, np.arctan2(a1[:, 0], m0[:, 0]), np.arctan2(m2[:, 1], -m2[:, 0]))
            for wf in (0, 1):
                b = 4 * s + 2 * e + wf
                sgn = 1.0 if wf == 0 else -1.0
                shift = 0.0 if wf == 0 else np.pi
                th[:, b, 0] = t1
                th[:, b, 1] = t2
                th[:, b, 2] = t3
                th[:, b, 3] = t4 + shift
                th[:, b, 4] = sgn * t5
                th[:, b, 5] = t6 + shift
                ok[:, b] &= reach
    q = wrap(to_q(p, th))
    return q, ok


def singularity_measures(p: OPWParams, q) -> np.ndarray:
    """(N, 3) distances to the wrist, elbow and shoulder singularities for controller joints q (N, 6).

    wrist: |sin theta5| (0 = axes 4 and 6 aligned); elbow: |sin beta| (0 = arm stretched or folded);
    shoulder: distance (m) of the wrist centre from the axis-1 line.
    """
    th = to_theta(p, np.atleast_2d(q))
    psi = np.arctan2(p.a2, p.c3)
    t2, phi = th[:, 1], th[:, 1] + th[:, 2]
    u = p.c2 * np.sin(t2) + p.c3 * np.sin(phi) + p.a2 * np.cos(phi)
    return np.stack([np.abs(np.sin(th[:, 4])), np.abs(np.sin(th[:, 2] + psi)), np.hypot(p.a1 + u, p.b)], axis=1)


def config_bits(p: OPWParams, q) -> np.ndarray:
    """(N,) int16 configuration bits for controller joints q (N, 6).

    bit0 = wrist centre behind axis 1, bit1 = elbow down (beta < 0), bit2 = axis 5 negative
    (controller convention).
    """
    th = to_theta(p, np.atleast_2d(q))
    qq = np.atleast_2d(q)
    psi = np.arctan2(p.a2, p.c3)
    t2, phi = th[:, 1], th[:, 1] + th[:, 2]
    u = p.c2 * np.sin(t2) + p.c3 * np.sin(phi) + p.a2 * np.cos(phi)
    back = (p.a1 + u) < 0
    down = np.sin(th[:, 2] + psi) < 0
    flip = qq[:, 4] < 0
    return (back.astype(np.int16) | (down.astype(np.int16) << 1) | (flip.astype(np.int16) << 2)).astype(np.int16)
