"""Compiled dynamic programme of ``feasibility.choose`` (numba): the same recursion, costs and tie
rules as the numpy version it replaces (step costs inside a pass rounded to float32 as there,
numpy's argmin rule: the first NaN, else the first minimum), without the (N, K, B, 3) arrays.
Exact arithmetic flags (no fast-math), so the choice is the same.

``free`` rows (off-part moves, ``feasibility.free_turn_rows``): inside a pass the tool angle may
take any value there (the branch stays), at ``w_gamma`` per angle step, as at a pass start."""

from __future__ import annotations

import numpy as np

from ..plan.jit import njit


@njit(fastmath=False)
def _step(qa, qb, inv_v):
    """max_j |qb_j - qa_j| * inv_v_j, NaN when any difference is NaN (numpy's max)."""
    m = 0.0
    for j in range(qa.shape[0]):
        v = abs(qb[j] - qa[j]) * inv_v[j]
        if np.isnan(v):
            return np.nan
        if v > m:
            m = v
    return m


@njit(fastmath=False)
def _any_finite(C):
    for x in C.ravel():
        if np.isfinite(x):
            return True
    return False


@njit(fastmath=False)
def viterbi(q, node, new_pass, free, circular, inv_v, w_gamma, w_flip):
    """q (N, K, B, J), node (N, K, B) float64 (inf: infeasible), new_pass (N,) bool, free (N,) bool
    (row i may turn the tool angle freely from row i - 1, on the same branch).
    Returns (ks (N,), bs (N,), total, fail): fail = -1 on success, else the row where no chain
    goes on (ks, bs then undefined)."""
    N, K, B, J = q.shape
    D = 3 if K > 1 else 1
    C = node[0].copy()
    Cn = np.empty((K, B))
    back_d = np.zeros((N, K, B), np.int8)
    back_full = np.full((N, K, B), -1, np.int64)
    ks = np.zeros(N, np.int64)
    bs = np.zeros(N, np.int64)
    opts = np.empty(3)
    wg32 = np.float32(w_gamma)
    for i in range(1, N):
        if new_pass[i] or free[i]:
            if new_pass[i] and not _any_finite(C):
                return ks, bs, np.inf, i - 1
            only_b = not new_pass[i]            # a free row keeps the branch
            for kc in range(K):
                for bc in range(B):
                    best = 0.0
                    arg = -1
                    for ka in range(K):
                        dk = abs(kc - ka)
                        if circular:
                            dk = min(dk, K - dk)
                        for ba in range(B):
                            if only_b and ba != bc:
                                continue
                            pen = w_gamma * dk + w_flip * (1.0 if ba != bc else 0.0)
                            v = C[ka, ba] + _step(q[i - 1, ka, ba], q[i, kc, bc], inv_v) + pen
                            if arg < 0:
                                best, arg = v, ka * B + ba
                                if np.isnan(v):
                                    break
                            elif np.isnan(v):
                                best, arg = v, ka * B + ba
                                break
                            elif v < best:
                                best, arg = v, ka * B + ba
                        if np.isnan(best):
                            break
                    Cn[kc, bc] = best + node[i, kc, bc]
                    back_full[i, kc, bc] = arg
        else:
            for k in range(K):
                for b in range(B):
                    for t in range(D):
                        d = t - 1 if D == 3 else 0
                        kp = (k - d) % K
                        if i == 0 or ((not circular) and d != 0 and k == (0 if d == 1 else K - 1)):
                            s = np.float32(np.inf)
                        else:
                            s = np.float32(_step(q[i - 1, kp, b], q[i, k, b], inv_v))
                        s = np.float32(s + wg32 * np.float32(abs(d)))
                        opts[t] = C[kp, b] + np.float64(s)
                    a = 0
                    best = opts[0]
                    if not np.isnan(best):
                        for t in range(1, D):
                            if np.isnan(opts[t]):
                                a = t
                                best = opts[t]
                                break
                            if opts[t] < best:
                                a = t
                                best = opts[t]
                    Cn[k, b] = best + node[i, k, b]
                    back_d[i, k, b] = a
        C[:, :] = Cn
        if (not new_pass[i]) and i % 256 == 0 and not _any_finite(C):
            return ks, bs, np.inf, i - 1
    if not _any_finite(C):
        return ks, bs, np.inf, N - 1
    s_best = 0
    for s in range(K * B):                  # numpy argmin over the flat (K, B) costs
        v = C[s // B, s % B]
        if np.isnan(v):
            s_best = s
            break
        if v < C[s_best // B, s_best % B]:
            s_best = s
    ks[N - 1], bs[N - 1] = s_best // B, s_best % B
    total = C[ks[N - 1], bs[N - 1]]
    for i in range(N - 1, 0, -1):
        k, b = ks[i], bs[i]
        if back_full[i, k, b] >= 0:
            ks[i - 1], bs[i - 1] = back_full[i, k, b] // B, back_full[i, k, b] % B
        else:
            d = back_d[i, k, b] - 1 if D == 3 else 0
            ks[i - 1], bs[i - 1] = (k - d) % K, b
    return ks, bs, total, -1


@njit(fastmath=False)
def broken_passes(ok, new_pass, free, circular):
    """The passes without a chain, each at the row where its last chain ends.

    ok (N, K, B) bool: feasible (and not forbidden) candidates; new_pass, free (N,) bool.  A chain
    keeps the branch b and moves the tool angle k by at most one step per row (circularly when
    ``circular``; any step onto a ``free`` row), through ok candidates from the pass's first row,
    as inside a pass of ``viterbi``:
    the programme has no solution exactly when some pass has no chain, and the passes are
    independent of each other there.  Returns (F,) int64 rows: for each pass without a chain, the
    last row some chain reaches (its first row when none of its candidates is ok), in path order."""
    N, K, B = ok.shape
    out = np.empty(N, np.int64)
    n_out = 0
    reach = np.zeros((K, B), np.bool_)
    grow = np.zeros((K, B), np.bool_)
    broken = False
    for i in range(N):
        if i == 0 or new_pass[i]:
            broken = False
            alive = False
            for k in range(K):
                for b in range(B):
                    reach[k, b] = ok[i, k, b]
                    alive = alive or reach[k, b]
            if not alive:
                out[n_out] = i
                n_out += 1
                broken = True
            continue
        if broken:
            continue
        alive = False
        for k in range(K):
            km, kp = k - 1, k + 1
            for b in range(B):
                g = reach[k, b]
                if free[i]:                     # any angle of the branch reached before
                    for kk in range(K):
                        g = g or reach[kk, b]
                if not g:
                    if km >= 0:
                        g = reach[km, b]
                    elif circular:
                        g = reach[K - 1, b]
                if not g:
                    if kp < K:
                        g = reach[kp, b]
                    elif circular:
                        g = reach[0, b]
                grow[k, b] = g and ok[i, k, b]
                alive = alive or grow[k, b]
        if not alive:
            out[n_out] = i - 1
            n_out += 1
            broken = True
            continue
        reach[:, :] = grow
    return out[:n_out]
