"""Tool posture and transitions (paper III-D): the passes become one ToolPath in execution order.

* posture: tool axis along the surface normal (z_tool = -n), feed x along the pass tangent;
* order: "serpentine" orients every pass to start next to the end of the previous one;
  "oneway" gives every pass a tangent with positive projection on Y (the paper's rule);
* transitions p_A, p_B: the end of a pass and the start of the next lifted by ``lift_m`` (along the
  surface normal, or +Z of the work frame as in the paper), orientations at 1/3 and 2/3 of the
  rotation between the two tool frames.  When the straight move p_A -> p_B would come closer to
  the part than half the lift, lifted points above the surface are inserted between them.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..types import CONTACT, TRANSITION, ToolPath
from .meshquery import MeshQuery


def feeds_along(P: np.ndarray, N: np.ndarray) -> np.ndarray:
    """Unit feed directions (K, 3): pass tangent, orthogonal to the normals N."""
    if len(P) < 2:
        t = np.tile([1.0, 0.0, 0.0], (len(P), 1))
    else:
        t = np.gradient(P, axis=0)
    t = t - np.sum(t * N, axis=1, keepdims=True) * N
    return t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-15)


def orient(passes: list[tuple[np.ndarray, np.ndarray]], order: str, y_axis: np.ndarray):
    """Reverse passes as the order asks; returns (list of (P, N), list of reversed flags)."""
    out, flips = [], []
    prev_end = None
    for P, N in passes:
        if order == "oneway":
            flip = np.dot(P[-1] - P[0], y_axis) < 0
        elif prev_end is None:
            flip = np.dot(P[-1] - P[0], y_axis) < 0
        else:
            flip = np.linalg.norm(P[-1] - prev_end) < np.linalg.norm(P[0] - prev_end)
        if flip:
            P, N = P[::-1], N[::-1]
        out.append((P, N))
        flips.append(bool(flip))
        prev_end = P[-1]
    return out, flips


def _frames(n: np.ndarray, f: np.ndarray) -> Rotation:
    """Tool frames (T rotations) from normals (T, 3) and feeds (T, 3): z = -n, x = feed."""
    z = -n
    x = f - np.sum(f * z, axis=1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return Rotation.from_matrix(np.stack([x, np.cross(z, x), z], axis=2))


def assemble(passes: list[tuple[np.ndarray, np.ndarray]], lift_m: float, lift_along: str,
             z_axis: np.ndarray, feed_mps: float, mq: MeshQuery | None = None, n_check: int = 8) -> ToolPath:
    """One ToolPath from oriented passes (P (K, 3), N (K, 3)) in execution order (same frame)."""
    if not passes:
        z = np.zeros((0, 3))
        return ToolPath(z, z, z, np.zeros(0, np.int32), np.zeros(0, np.int8), feed_mps)
    feeds = [feeds_along(P, N) for P, N in passes]
    T = len(passes) - 1
    trans = [None] * T
    if T > 0:
        Pe = np.array([P[-1] for P, _ in passes[:-1]])
        Ne = np.array([N[-1] for _, N in passes[:-1]])
        Fe = np.array([F[-1] for F in feeds[:-1]])
        Ps = np.array([P[0] for P, _ in passes[1:]])
        Ns = np.array([N[0] for _, N in passes[1:]])
        Fs = np.array([F[0] for F in feeds[1:]])
        la = Ne if lift_along == "normal" else np.tile(z_axis, (T, 1))
        lb = Ns if lift_along == "normal" else np.tile(z_axis, (T, 1))
        pA, pB = Pe + lift_m * la, Ps + lift_m * lb
        R0, R1 = _frames(Ne, Fe), _frames(Ns, Fs)
        rv = (R0.inv() * R1).as_rotvec()                         # theta(alpha, beta, gamma)
        # clearance of the straight moves pA -> pB
        frac = np.linspace(0, 1, n_check + 2)[1:-1]
        S = pA[:, None, :] + frac[None, :, None] * (pB - pA)[:, None, :]
        mids = [[] for _ in range(T)]
        if mq is not None and lift_m > 0:
            pr = mq.project(S.reshape(-1, 3))
            h = np.sum((S.reshape(-1, 3) - pr.points) * pr.normals, axis=1)
            clear = ((pr.residual_m >= 0.5 * lift_m) & ((h > 0) | pr.outside)).reshape(T, n_check)
            lifted = (pr.points + lift_m * pr.normals).reshape(T, n_check, 3)
            for t in np.flatnonzero(~clear.all(axis=1)):
                mids[t] = list(lifted[t])
        # orientations at 1/3 and 2/3 of theta (all transitions at once), between them for mids
        Ra = (R0 * Rotation.from_rotvec(rv / 3)).as_matrix()
        Rb = (R0 * Rotation.from_rotvec(2 * rv / 3)).as_matrix()
        for t in range(T):
            m = len(mids[t])
            if m:
                fr = 1 / 3 + np.arange(1, m + 1) / (m + 1) / 3
                Rm = (Rotation.from_rotvec(np.repeat(R0[t].as_rotvec()[None], m, 0)) *
                      Rotation.from_rotvec(fr[:, None] * rv[t])).as_matrix()
                R = np.concatenate([Ra[t][None], Rm, Rb[t][None]])
            else:
                R = np.stack([Ra[t], Rb[t]])
            trans[t] = (np.array([pA[t], *mids[t], pB[t]]), -R[:, :, 2], R[:, :, 0])
    pos, nrm, fed, pid, kind = [], [], [], [], []
    for i, (P, N) in enumerate(passes):
        if i > 0:
            tp, tn, tf = trans[i - 1]
            pos.append(tp)
            nrm.append(tn)
            fed.append(tf)
            pid.append(np.full(len(tp), i))
            kind.append(np.full(len(tp), TRANSITION))
        pos.append(P)
        nrm.append(N)
        fed.append(feeds[i])
        pid.append(np.full(len(P), i))
        kind.append(np.full(len(P), CONTACT))
    return ToolPath(np.concatenate(pos), np.concatenate(nrm), np.concatenate(fed),
                    np.concatenate(pid).astype(np.int32), np.concatenate(kind).astype(np.int8), feed_mps)
