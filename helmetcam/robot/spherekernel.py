"""Compiled loop of the sphere pre-test (numba, see ``spheres``): joint frames, sphere centres and
their distance bounds to the table box and the part grid, one configuration after the other:
covering spheres that all stay clear prove "no collision", an inscribed sphere closer than the
margin proves "collision".  Exact arithmetic flags (no fast-math): the bounds
must stay on the safe side."""

from __future__ import annotations

import numpy as np

from ..plan.jit import njit


@njit(fastmath=False)
def may_collide(q, parent, Mj, axis, s_joint, s_c, s_lim, s_part, s_table, i_joint, i_c, i_lim, i_part, i_table,
                E, origin, h, box_lo, box_hi, delta, Rinv, tinv, t_c, t_half, out):
    """out[m] = 0 when configuration q[m] cannot collide, 2 when it surely collides, 1 when the
    bounds do not decide.

    q (M, J) rad; parent (J + 1,) int; Mj (J + 1, 4, 4) joint placements; axis (J, 3) unit axes;
    spheres: s_joint (S,) int, s_c (S, 3) centres in their joint frame, s_lim (S,) radius plus
    margin, s_part / s_table (S,) bool; part grid E (nx, ny, nz) float32 with origin (3,) and step
    h; inscribed spheres i_* (the same layout; i_lim = radius + margin - a safety epsilon);
    box_lo / box_hi (3,) the part samples' box; delta the sampling's covering radius; Rinv (3, 3),
    tinv (3,) base frame -> part frame; t_c, t_half (3,) the table box (base frame)."""
    M, J = q.shape
    nj = J + 1
    F = np.zeros((nj, 3, 4))
    A = np.zeros((3, 4))
    R = np.zeros((3, 3))
    S = s_c.shape[0]
    nx, ny, nz = E.shape
    half_diag = h * np.sqrt(3.0) / 2
    for m in range(M):
        F[0, 0, 0] = 1.0
        F[0, 1, 1] = 1.0
        F[0, 2, 2] = 1.0
        for j in range(1, nj):
            p = parent[j]
            for r in range(3):
                for c in range(4):
                    v = F[p, r, 3] if c == 3 else 0.0
                    for k in range(3):
                        v += F[p, r, k] * Mj[j, k, c]
                    A[r, c] = v
            th = q[m, j - 1]
            ct, st = np.cos(th), np.sin(th)
            x, y, z = axis[j - 1, 0], axis[j - 1, 1], axis[j - 1, 2]
            vt = 1.0 - ct
            R[0, 0] = ct + x * x * vt
            R[0, 1] = x * y * vt - z * st
            R[0, 2] = x * z * vt + y * st
            R[1, 0] = y * x * vt + z * st
            R[1, 1] = ct + y * y * vt
            R[1, 2] = y * z * vt - x * st
            R[2, 0] = z * x * vt - y * st
            R[2, 1] = z * y * vt + x * st
            R[2, 2] = ct + z * z * vt
            for r in range(3):
                for c in range(3):
                    F[j, r, c] = A[r, 0] * R[0, c] + A[r, 1] * R[1, c] + A[r, 2] * R[2, c]
                F[j, r, 3] = A[r, 3]
        state = 0
        for s in range(S - 1, -1, -1):          # the tool's spheres (last) are the likeliest
            lb_t, lb_p, _ = _bounds(F, s_joint[s], s_c[s], s_table[s], s_part[s], E, origin, h, half_diag,
                                    box_lo, box_hi, delta, Rinv, tinv, t_c, t_half)
            if lb_t <= s_lim[s] or lb_p <= s_lim[s]:
                state = 1
                break
        if state == 1:
            for s in range(i_c.shape[0] - 1, -1, -1):
                d_t, _, ub_p = _bounds(F, i_joint[s], i_c[s], i_table[s], i_part[s], E, origin, h, half_diag,
                                       box_lo, box_hi, delta, Rinv, tinv, t_c, t_half)
                if d_t < i_lim[s] or ub_p < i_lim[s]:
                    state = 2
                    break
        out[m] = state


@njit(fastmath=False)
def _bounds(F, j, c, vs_table, vs_part, E, origin, h, half_diag, box_lo, box_hi, delta, Rinv, tinv, t_c, t_half):
    """For the point c (3,) of joint frame j: (distance to the table box (exact; inf when not
    checked against it), lower and upper bound of the distance to the part (-inf/inf when not
    checked or not known))."""
    px = F[j, 0, 3] + F[j, 0, 0] * c[0] + F[j, 0, 1] * c[1] + F[j, 0, 2] * c[2]
    py = F[j, 1, 3] + F[j, 1, 0] * c[0] + F[j, 1, 1] * c[1] + F[j, 1, 2] * c[2]
    pz = F[j, 2, 3] + F[j, 2, 0] * c[0] + F[j, 2, 1] * c[1] + F[j, 2, 2] * c[2]
    d_t = np.inf
    if vs_table:
        dx = max(abs(px - t_c[0]) - t_half[0], 0.0)
        dy = max(abs(py - t_c[1]) - t_half[1], 0.0)
        dz = max(abs(pz - t_c[2]) - t_half[2], 0.0)
        d_t = np.sqrt(dx * dx + dy * dy + dz * dz)
    lb, ub = np.inf, np.inf
    if vs_part:
        nx, ny, nz = E.shape
        u0 = Rinv[0, 0] * px + Rinv[0, 1] * py + Rinv[0, 2] * pz + tinv[0]
        u1 = Rinv[1, 0] * px + Rinv[1, 1] * py + Rinv[1, 2] * pz + tinv[1]
        u2 = Rinv[2, 0] * px + Rinv[2, 1] * py + Rinv[2, 2] * pz + tinv[2]
        i0 = int(np.floor((u0 - origin[0]) / h))
        i1 = int(np.floor((u1 - origin[1]) / h))
        i2 = int(np.floor((u2 - origin[2]) / h))
        if 0 <= i0 < nx and 0 <= i1 < ny and 0 <= i2 < nz:
            c0 = origin[0] + (i0 + 0.5) * h - u0
            c1 = origin[1] + (i1 + 0.5) * h - u1
            c2 = origin[2] + (i2 + 0.5) * h - u2
            off = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            e = E[i0, i1, i2]
            lb = e - off - half_diag - delta
            ub = e + off + half_diag
        else:
            dx = max(box_lo[0] - u0, u0 - box_hi[0], 0.0)
            dy = max(box_lo[1] - u1, u1 - box_hi[1], 0.0)
            dz = max(box_lo[2] - u2, u2 - box_hi[2], 0.0)
            lb = np.sqrt(dx * dx + dy * dy + dz * dz) - delta
    return d_t, lb, ub


@njit(fastmath=False)
def rows_to_check_kernel(q, max_step_rad, max_inserted):
    """The loop of ``collision.rows_to_check`` (same arithmetic): (q_check (M, J), row (M,))."""
    n, J = q.shape
    out_q = np.empty((n * max(max_inserted, 1) + 1, J))
    out_r = np.empty(n * max(max_inserted, 1) + 1, np.int64)
    out_q[0] = q[0]
    out_r[0] = 0
    m_out = 1
    last = 0
    for i in range(1, n):
        d = 0.0
        for j in range(J):
            d = max(d, abs(q[i, j] - q[last, j]))
        if d < max_step_rad and i < n - 1:
            continue
        dj = 0.0
        for j in range(J):
            dj = max(dj, abs(q[i, j] - q[i - 1, j]))
        m = min(int(np.ceil(dj / max_step_rad)), max_inserted)
        if m > 1:
            for k in range(1, m):
                f = k / m
                for j in range(J):
                    out_q[m_out, j] = q[i - 1, j] + f * (q[i, j] - q[i - 1, j])
                out_r[m_out] = i
                m_out += 1
        out_q[m_out] = q[i]
        out_r[m_out] = i
        m_out += 1
        last = i
    return out_q[:m_out].copy(), out_r[:m_out].copy()
