"""Pose normalisation (paper III-A): PCA oriented bounding box and the work frame of the part.

The work frame: Y along the largest principal axis, X along the second, Z along the smallest,
right-handed (eq. 8, R_l = [X_l, Y_l, Z_l]); Z points from the rim (mesh boundary) towards the
centroid; -Y points from the centroid towards the farther bounding-box face (the paper's
centroid-to-face distance test); the origin is the box corner with the smallest coordinates
(eq. 10: P_out = R_l^-1 P_in - P_O3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pose:
    """T_work_scan: (4, 4) rigid transform scan -> work frame, metres.
    extent_m: (3,) bounding-box size along X, Y, Z of the work frame."""

    T_work_scan: np.ndarray
    extent_m: np.ndarray

    @property
    def T_scan_work(self) -> np.ndarray:
        R, t = self.T_work_scan[:3, :3], self.T_work_scan[:3, 3]
        T = np.eye(4)
        T[:3, :3] = R.T
        T[:3, 3] = -R.T @ t
        return T


def normalise_pose(points_m: np.ndarray, rim_points_m: np.ndarray | None = None,
                   z_axis: np.ndarray | None = None) -> Pose:
    """PCA pose of a point set (N, 3) metres; ``rim_points_m`` (M, 3) decide the sign of Z.

    z_axis: (3,) the shell's axis when known (the vector area of the outward normals, normal to the
    rim): a deep helmet is taller than wide, and the smallest eigenvalue then lies across, not
    along, its axis.  X and Y are then the principal axes in the plane normal to it.
    """
    c = points_m.mean(axis=0)                                     # P_c, eq. (9)
    q = points_m - c
    if z_axis is not None and np.linalg.norm(z_axis) > 0:
        Z = np.asarray(z_axis, np.float64) / np.linalg.norm(z_axis)
        qp = q - np.outer(q @ Z, Z)
        w, V = np.linalg.eigh(qp.T @ qp / len(q))
        Y = V[:, 2]
        X = np.cross(Y, Z)
        rim_points_m = None
    else:
        w, V = np.linalg.eigh(q.T @ q / len(q))                   # ascending eigenvalues
        Z, X, Y = V[:, 0], V[:, 1], V[:, 2]
    if rim_points_m is not None and len(rim_points_m):
        if np.dot(c - rim_points_m.mean(axis=0), Z) < 0:          # Z: rim -> centroid
            Z = -Z
    elif np.mean((q @ Z) ** 3) > 0:                               # no rim: thin side is the top
        Z = -Z
    y = q @ Y
    if y.max() > -y.min():                                        # -Y towards the farther face
        Y = -Y
    X = np.cross(Y, Z)                                            # right-handed
    R_l = np.stack([X, Y, Z], axis=1)                             # eq. (8)
    p = q @ R_l
    lo, hi = p.min(axis=0), p.max(axis=0)
    T = np.eye(4)
    T[:3, :3] = R_l.T
    T[:3, 3] = -R_l.T @ c - lo                                    # eq. (10)
    return Pose(T, hi - lo)


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (N, 3) transformed by the 4x4 T."""
    return points @ T[:3, :3].T + T[:3, 3]


def rotate(T: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Directions (N, 3) rotated by the rotation part of T."""
    return vectors @ T[:3, :3].T
