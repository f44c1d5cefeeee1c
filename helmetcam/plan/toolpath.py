"""Tool posture and transitions (paper III-D): the passes become one ToolPath in execution order.

* posture: tool axis along the surface normal (z_tool = -n), feed x along the pass tangent;
* order: "serpentine" orients every pass to start next to the end of the previous one;
  "oneway" gives every pass a tangent with positive projection on Y (the paper's rule);
* lead-in and lead-out: every pass is entered and left along its own tangent, ``LEAD_ROWS``
  transition rows up to ``LEAD_M`` before its first and after its last contact point, the tool
  frame turning on at the rate of the pass's end segment, so the robot is at the feed when the
  disc touches down and until it lifts off.  The lead-out rows carry the pass they leave (the
  other transition rows the pass they lead into), so a posture change falls on the lift;
* transitions p_A, p_B: the lead-out of a pass and the lead-in of the next lifted by ``lift_m`` (along the
  surface normal, or +Z of the work frame as in the paper), orientations at 1/3 and 2/3 of the
  rotation between the two tool frames.  When the straight move p_A -> p_B would come closer to
  the part than half the lift, lifted points above the surface are inserted between them.
* retracts: a transition longer than ``retract_span_m`` (passes far apart, e.g. on two sides of the
  shell) leaves along +Z to a safe plane ``retract_clearance_m`` above the highest contact point
  with the tool still normal to the part, turns there and crosses with the tool pointing down (-Z),
  and descends onto the next pass normal to it: no blended orientations close to the part.
"""

from __future__ import annotations

import numpy as np

from ..types import CONTACT, TRANSITION, ToolPath
from .jit import njit
from .meshquery import MeshQuery
from .polyline import ranks, split_rows, tangents

RETRACT_SPAN_M = 0.02   # transitions whose lifted ends lie farther apart than this become retracts
LEAD_M = 4.5e-3         # lead-in / lead-out: the pass's tangent line this far beyond its ends,
LEAD_ROWS = 3           # in this many equal steps (the joint spline's ringing from the turn at the lift
                        # decays by about 4 per row, so the contact rows run at the feed)


def feeds_along(passes: list[tuple[np.ndarray, np.ndarray]]) -> list[np.ndarray]:
    """Unit feed directions of every pass (P (K, 3), N (K, 3)): (K, 3) pass tangents (central
    differences, one-sided at the ends, as ``polyline.gradients``; +X for a one-point pass),
    orthogonal to the normals N.  One compiled loop over the stacked passes."""
    lens = [len(p) for p, _ in passes]
    P = np.ascontiguousarray(np.concatenate([p for p, _ in passes]), np.float64)
    N = np.ascontiguousarray(np.concatenate([n for _, n in passes]), np.float64)
    return split_rows(_feeds(P, N, np.cumsum(np.r_[0, lens])), lens)


@njit
def _feeds(P, N, starts):
    """``feeds_along`` of the passes stacked in P, N (sum K_i, 3), pass i rows starts[i]:starts[i + 1]."""
    t = tangents(P, starts)
    for i in range(starts.shape[0] - 1):
        a, b = starts[i], starts[i + 1]
        for j in range(a, b):
            tx, ty, tz = (1.0, 0.0, 0.0) if b - a == 1 else (t[j, 0], t[j, 1], t[j, 2])
            d = tx * N[j, 0] + ty * N[j, 1] + tz * N[j, 2]
            tx, ty, tz = tx - d * N[j, 0], ty - d * N[j, 1], tz - d * N[j, 2]
            n = max(np.sqrt(tx * tx + ty * ty + tz * tz), 1e-15)
            t[j, 0], t[j, 1], t[j, 2] = tx / n, ty / n, tz / n
    return t


def orient(passes: list[tuple[np.ndarray, np.ndarray]], order: str, y_axis: np.ndarray):
    """Reverse passes as the order asks; returns (list of (P, N), list of reversed flags)."""
    if not passes:
        return [], []
    S = np.array([P[0] for P, _ in passes], np.float64)
    E = np.array([P[-1] for P, _ in passes], np.float64)
    flips = _flips(S, E, np.asarray(y_axis, np.float64), order == "oneway")
    out = [(P[::-1], N[::-1]) if f else (P, N) for (P, N), f in zip(passes, flips)]
    return out, [bool(f) for f in flips]


@njit
def _flips(S, E, y, oneway):
    """Which passes (first points S, last points E (n, 3)) to reverse: "oneway", the ones running
    against y; else the first one running against y, and each next one whose end lies nearer to
    the previous pass's (oriented) end than its start ("serpentine")."""
    n = S.shape[0]
    flips = np.zeros(n, np.bool_)
    px, py, pz = 0.0, 0.0, 0.0
    for i in range(n):
        if oneway or i == 0:
            f = ((E[i, 0] - S[i, 0]) * y[0] + (E[i, 1] - S[i, 1]) * y[1] + (E[i, 2] - S[i, 2]) * y[2]) < 0
        else:
            de = (E[i, 0] - px) ** 2 + (E[i, 1] - py) ** 2 + (E[i, 2] - pz) ** 2
            ds = (S[i, 0] - px) ** 2 + (S[i, 1] - py) ** 2 + (S[i, 2] - pz) ** 2
            f = de < ds
        flips[i] = f
        if f:
            px, py, pz = S[i, 0], S[i, 1], S[i, 2]
        else:
            px, py, pz = E[i, 0], E[i, 1], E[i, 2]
    return flips


def _frames(n: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Tool frames (T, 3, 3) (columns x, y, z) from normals (T, 3) and feeds (T, 3): z = -n,
    x = the feed made orthogonal to z, y = z x x."""
    z = -n
    x = f - np.sum(f * z, axis=1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return np.ascontiguousarray(np.stack([x, np.cross(z, x), z], axis=2))


@njit(leaf=True)
def _quat(m, t):
    """Unit quaternion (x, y, z, w), w >= 0, of the rotation matrix m[t] (Shepperd's method)."""
    m00, m11, m22 = m[t, 0, 0], m[t, 1, 1], m[t, 2, 2]
    tr = m00 + m11 + m22
    if tr >= m00 and tr >= m11 and tr >= m22:
        w = np.sqrt(1.0 + tr) * 0.5
        x, y, z = (m[t, 2, 1] - m[t, 1, 2]) / (4 * w), (m[t, 0, 2] - m[t, 2, 0]) / (4 * w), (m[t, 1, 0] - m[t, 0, 1]) / (4 * w)
    elif m00 >= m11 and m00 >= m22:
        x = np.sqrt(1.0 + 2 * m00 - tr) * 0.5
        w, y, z = (m[t, 2, 1] - m[t, 1, 2]) / (4 * x), (m[t, 0, 1] + m[t, 1, 0]) / (4 * x), (m[t, 0, 2] + m[t, 2, 0]) / (4 * x)
    elif m11 >= m22:
        y = np.sqrt(1.0 + 2 * m11 - tr) * 0.5
        w, x, z = (m[t, 0, 2] - m[t, 2, 0]) / (4 * y), (m[t, 0, 1] + m[t, 1, 0]) / (4 * y), (m[t, 1, 2] + m[t, 2, 1]) / (4 * y)
    else:
        z = np.sqrt(1.0 + 2 * m22 - tr) * 0.5
        w, x, y = (m[t, 1, 0] - m[t, 0, 1]) / (4 * z), (m[t, 0, 2] + m[t, 2, 0]) / (4 * z), (m[t, 1, 2] + m[t, 2, 1]) / (4 * z)
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    n = np.sqrt(x * x + y * y + z * z + w * w)
    return x / n, y / n, z / n, w / n


@njit
def relative_rotvecs(r0, r1):
    """Rotation vectors (T, 3) of r0[t]^T r1[t] (T, 3, 3 each): theta of the move from one tool
    frame to the next, in the first frame (as scipy's ``(R0.inv() * R1).as_rotvec()``)."""
    T = r0.shape[0]
    rel = np.empty((T, 3, 3))
    for t in range(T):
        for i in range(3):
            for j in range(3):
                rel[t, i, j] = r0[t, 0, i] * r1[t, 0, j] + r0[t, 1, i] * r1[t, 1, j] + r0[t, 2, i] * r1[t, 2, j]
    out = np.empty((T, 3))
    for t in range(T):
        x, y, z, w = _quat(rel, t)
        vn = np.sqrt(x * x + y * y + z * z)
        angle = 2.0 * np.arctan2(vn, w)
        if angle <= 1e-3:                               # (series of angle / sin(angle / 2))
            scale = 2.0 + angle * angle / 12.0 + 7.0 * angle ** 4 / 2880.0
        else:
            scale = angle / np.sin(angle / 2.0)
        out[t, 0], out[t, 1], out[t, 2] = scale * x, scale * y, scale * z
    return out


@njit
def turned(r0, rv, s):
    """The frames r0[t] (T, 3, 3) turned by s[t] (T,) times their rotation vector rv[t] (T, 3),
    about axes in the frame (as scipy's ``R0 * Rotation.from_rotvec(s * rv)``): (T, 3, 3)."""
    T = r0.shape[0]
    out = np.empty((T, 3, 3))
    for t in range(T):
        vx, vy, vz = s[t] * rv[t, 0], s[t] * rv[t, 1], s[t] * rv[t, 2]
        th = np.sqrt(vx * vx + vy * vy + vz * vz)
        if th < 1e-8:                                   # (first terms of sin(th) / th, (1 - cos) / th^2)
            a, b = 1.0 - th * th / 6.0, 0.5 - th * th / 24.0
        else:
            a, b = np.sin(th) / th, (1.0 - np.cos(th)) / (th * th)
        # Rodrigues: E = I + a K + b K^2, K the cross-product matrix of v
        E = np.empty((3, 3))
        E[0, 0] = 1.0 - b * (vy * vy + vz * vz)
        E[1, 1] = 1.0 - b * (vx * vx + vz * vz)
        E[2, 2] = 1.0 - b * (vx * vx + vy * vy)
        E[0, 1], E[1, 0] = -a * vz + b * vx * vy, a * vz + b * vx * vy
        E[0, 2], E[2, 0] = a * vy + b * vx * vz, -a * vy + b * vx * vz
        E[1, 2], E[2, 1] = -a * vx + b * vy * vz, a * vx + b * vy * vz
        for i in range(3):
            for j in range(3):
                out[t, i, j] = r0[t, i, 0] * E[0, j] + r0[t, i, 1] * E[1, j] + r0[t, i, 2] * E[2, j]
    return out


def _retracts(pA, pB, r0: np.ndarray, r1: np.ndarray, z_axis, z_safe_m, step_m, away_m) -> list:
    """Transition rows over the part at height z_safe_m for R retracts at once: a list of
    (positions (M_i, 3), normals (M_i, 3), feeds (M_i, 3)).

    pA, pB: (R, 3) lifted end/start points; r0, r1: (R, 3, 3) tool frames (columns x, y, z) at the
    end of one pass and the start of the next.  The tool backs off ``away_m`` along its own axis
    keeping r0 (near the part it must not tilt), rises to the safe plane while it turns to point
    along -z_axis (x along the crossing), crosses in steps of at most ``step_m``, and comes down the
    same way onto the next pass.
    """
    far_a = pA - away_m * r0[:, :, 2]
    far_b = pB - away_m * r1[:, :, 2]
    up_a = far_a + (z_safe_m - far_a @ z_axis)[:, None] * z_axis
    up_b = far_b + (z_safe_m - far_b @ z_axis)[:, None] * z_axis
    across = up_b - up_a
    x = across - (across @ z_axis)[:, None] * z_axis
    flat = np.linalg.norm(x, axis=1) < 1e-9                    # straight up: keep the pass's x
    x[flat] = r0[flat, :, 0] - (r0[flat, :, 0] @ z_axis)[:, None] * z_axis
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    z = np.broadcast_to(-z_axis, x.shape)
    top = np.stack([x, np.cross(z, x), z], axis=2)
    n = np.maximum(2, np.ceil(np.linalg.norm(across, axis=1) / step_m).astype(np.int64))
    m = n + 5                                                  # pA, far_a, up_a, n - 1 steps, up_b, far_b, pB
    own = np.repeat(np.arange(len(n)), m)
    j = ranks(m)
    nj = n[own]
    pos = up_a[own] + ((j - 2) / nj)[:, None] * across[own]    # rows 3 .. n + 1: the crossing
    for row, P in ((0, pA), (1, far_a), (2, up_a)):
        pos[j == row] = P
    for row, P in ((2, up_b), (3, far_b), (4, pB)):
        pos[j == nj + row] = P
    mats = np.where((j <= 1)[:, None, None], r0[own], np.where((j >= nj + 3)[:, None, None], r1[own], top[own]))
    ends = np.cumsum(m)
    return [(pos[e - k:e], -mats[e - k:e, :, 2], mats[e - k:e, :, 0]) for e, k in zip(ends, m)]


def _leads(passes, feeds, lead_m: float):
    """Lead-in and lead-out rows of every pass: ``LEAD_ROWS`` points on its tangent line up to
    ``lead_m`` before its first / after its last contact point, the tool frame turning on at the
    rate of the pass's end segment (so the joints keep their motion through the end of the pass:
    no kink in the joint path where the disc touches down or lifts off).  Returns two lists of
    (positions (LEAD_ROWS, 3), normals, feeds), in execution order."""
    u = np.arange(1, LEAD_ROWS + 1) * (lead_m / LEAD_ROWS)
    K = len(passes)
    P0 = np.array([P[0] for P, _ in passes]); P1 = np.array([P[min(1, len(P) - 1)] for P, _ in passes])
    Pn = np.array([P[-1] for P, _ in passes]); Pm = np.array([P[max(len(P) - 2, 0)] for P, _ in passes])
    R0 = _frames(np.array([N[0] for _, N in passes]), np.array([F[0] for F in feeds]))
    R1 = _frames(np.array([N[min(1, len(N) - 1)] for _, N in passes]), np.array([F[min(1, len(F) - 1)] for F in feeds]))
    Rn = _frames(np.array([N[-1] for _, N in passes]), np.array([F[-1] for F in feeds]))
    Rm = _frames(np.array([N[max(len(N) - 2, 0)] for _, N in passes]), np.array([F[max(len(F) - 2, 0)] for F in feeds]))
    L0 = np.maximum(np.linalg.norm(P1 - P0, axis=1), 1e-9)
    Ln = np.maximum(np.linalg.norm(Pn - Pm, axis=1), 1e-9)
    back = relative_rotvecs(R1, R0)                  # the turn per end segment, backwards / onwards
    on = relative_rotvecs(Rm, Rn)
    rep = lambda a: np.repeat(a, LEAD_ROWS, axis=0)   # noqa: E731
    frac_in = (np.tile(u, K) / np.repeat(L0, LEAD_ROWS))
    frac_out = (np.tile(u, K) / np.repeat(Ln, LEAD_ROWS))
    Rin = turned(rep(R0), rep(back), frac_in).reshape(K, LEAD_ROWS, 3, 3)[:, ::-1]
    Rout = turned(rep(Rn), rep(on), frac_out).reshape(K, LEAD_ROWS, 3, 3)
    f0 = R0[:, :, 0]
    fn = Rn[:, :, 0]
    pin = P0[:, None, :] - u[::-1][None, :, None] * f0[:, None, :]
    pout = Pn[:, None, :] + u[None, :, None] * fn[:, None, :]
    lead_in = [(pin[i], -Rin[i, :, :, 2], Rin[i, :, :, 0]) for i in range(K)]
    lead_out = [(pout[i], -Rout[i, :, :, 2], Rout[i, :, :, 0]) for i in range(K)]
    return lead_in, lead_out


def assemble(passes: list[tuple[np.ndarray, np.ndarray]], lift_m: float, lift_along: str,
             z_axis: np.ndarray, feed_mps: float, mq: MeshQuery | None = None, n_check: int = 8,
             retract_span_m: float = RETRACT_SPAN_M, retract_clearance_m: float = 0.02,
             retract_step_m: float = 0.05, retract_away_m: float = 0.05, lead_m: float = LEAD_M,
             feeds: list | None = None) -> ToolPath:
    """One ToolPath from oriented passes (P (K, 3), N (K, 3)) in execution order (same frame).

    z_axis: (3,) unit "up" of the frame (the shell's axis, rim towards crown).  Transitions longer
    than ``retract_span_m`` become retracts over the part (see the module docstring).  lead_m:
    the lead-in / lead-out rows along the pass tangent (0: none).  feeds: the passes' unit feed
    directions (K, 3) when already known (a clipped path keeps its own), else ``feeds_along``.
    """
    if not passes:
        z = np.zeros((0, 3))
        return ToolPath(z, z, z, np.zeros(0, np.int32), np.zeros(0, np.int8), feed_mps)
    feeds = feeds_along(passes) if feeds is None else [np.asarray(F, np.float64) for F in feeds]
    T = len(passes) - 1
    trans = [None] * T
    # lead-in / lead-out rows: each pass's tangent line beyond its ends, with its end postures
    lead_in, lead_out = _leads(passes, feeds, lead_m)
    if T > 0:
        Pe = np.array([L[0][-1] for L in lead_out[:-1]])
        Ne = np.array([L[1][-1] for L in lead_out[:-1]])
        Fe = np.array([L[2][-1] for L in lead_out[:-1]])
        Ps = np.array([L[0][0] for L in lead_in[1:]])
        Ns = np.array([L[1][0] for L in lead_in[1:]])
        Fs = np.array([L[2][0] for L in lead_in[1:]])
        la = Ne if lift_along == "normal" else np.tile(z_axis, (T, 1))
        lb = Ns if lift_along == "normal" else np.tile(z_axis, (T, 1))
        pA, pB = Pe + lift_m * la, Ps + lift_m * lb
        retract = np.linalg.norm(pB - pA, axis=1) > retract_span_m
        r0, r1 = _frames(Ne, Fe), _frames(Ns, Fs)
        rv = relative_rotvecs(r0, r1)                           # theta(alpha, beta, gamma)
        # clearance of the straight moves pA -> pB (retracts leave along their own axis instead)
        plain = np.flatnonzero(~retract)
        mids = [[] for _ in range(T)]
        if mq is not None and lift_m > 0 and len(plain):
            frac = np.linspace(0, 1, n_check + 2)[1:-1]
            S = (pA[plain, None, :] + frac[None, :, None] * (pB - pA)[plain, None, :]).reshape(-1, 3)
            # searched only within half the lift, or the spacing of the checked points where that
            # is more (a move that dips into the part has a point past the crossing at most one
            # spacing from the surface, found with h < 0; a point with no face that near is clear);
            # the moves that come nearer are projected in full for their lifted points
            gap = float(np.max(np.linalg.norm(pB[plain] - pA[plain], axis=1))) / (n_check + 1)
            pr = mq.project(S, max_m=max(0.5 * lift_m, gap))
            h = np.sum((S - pr.points) * pr.normals, axis=1)
            clear = ((pr.residual_m >= 0.5 * lift_m) & ((h > 0) | pr.outside)).reshape(len(plain), n_check)
            low = np.flatnonzero(~clear.all(axis=1))
            if len(low):
                pr = mq.project(S.reshape(len(plain), n_check, 3)[low].reshape(-1, 3))
                lifted = (pr.points + lift_m * pr.normals).reshape(len(low), n_check, 3)
                for j, L in zip(low, lifted):
                    mids[plain[j]] = list(L)
        # orientations at 1/3 and 2/3 of theta (all transitions at once), between them for mids
        Ra = turned(r0, rv, np.full(T, 1 / 3))
        Rb = turned(r0, rv, np.full(T, 2 / 3))
        z_safe = (float(np.max(np.concatenate([P for P, _ in passes]) @ z_axis)) + lift_m + retract_away_m
                  + retract_clearance_m)
        ret = np.flatnonzero(retract)
        if len(ret):
            for t, rows in zip(ret, _retracts(pA[ret], pB[ret], r0[ret], r1[ret], z_axis, z_safe,
                                              retract_step_m, retract_away_m)):
                trans[t] = rows
        two_p = np.stack([pA, pB], axis=1)                        # (T, 2, 3): p_A, p_B of every move
        two_R = np.stack([Ra, Rb], axis=1)                        # (T, 2, 3, 3)
        two_n, two_f = -two_R[..., 2], two_R[..., 0]
        for t in np.flatnonzero(~retract):
            m = len(mids[t])
            if m:
                fr = 1 / 3 + np.arange(1, m + 1) / (m + 1) / 3
                Rm = turned(np.repeat(r0[t][None], m, 0), np.repeat(rv[t][None], m, 0), fr)
                R = np.concatenate([Ra[t][None], Rm, Rb[t][None]])
                trans[t] = (np.array([pA[t], *mids[t], pB[t]]), -R[:, :, 2], R[:, :, 0])
            else:
                trans[t] = (two_p[t], two_n[t], two_f[t])
    # rows in order: lead-in 0, pass 0, lead-out 0, move 0 -> 1 (p_A, ..., p_B, lead-in 1), pass 1,
    # ..., lead-out of the last pass; a move has the index of the pass it leads to, a lead-out that
    # of the pass it leaves (so a posture change between passes falls on the lift, off the part)
    blocks = [(P, N, F) for (P, N), F in zip(passes, feeds)]
    if T > 0 and lead_m > 0:
        trans = [tuple(np.concatenate([b, c]) for b, c in zip(trans[t], lead_in[t + 1])) for t in range(T)]
    order, pids, kinds = [], [], []
    for i in range(len(passes)):
        if i == 0 and lead_m > 0:
            order.append(lead_in[0]); pids.append(0); kinds.append(TRANSITION)
        elif i > 0:
            order.append(trans[i - 1]); pids.append(i); kinds.append(TRANSITION)
        order.append(blocks[i]); pids.append(i); kinds.append(CONTACT)
        if lead_m > 0:
            order.append(lead_out[i]); pids.append(i); kinds.append(TRANSITION)
    lens = np.array([len(b[0]) for b in order])
    pid = np.repeat(np.array(pids), lens).astype(np.int32)
    kind = np.repeat(np.array(kinds), lens).astype(np.int8)
    return ToolPath(np.concatenate([b[0] for b in order]), np.concatenate([b[1] for b in order]),
                    np.concatenate([b[2] for b in order]), pid, kind, feed_mps)
