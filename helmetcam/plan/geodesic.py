"""Baseline planner ``geodesic``: passes as iso-lines of a geodesic distance field from the seed
curve (paper IV-C, "geodesic method").

The distance field is computed with the heat method (Crane, Weischedel, Wardetzky 2013) on the
mesh with scipy: heat u from the seed for a short time t = h^2 ((A - t L_c) u = u_0), the
normalised negative gradient X = -grad u / |grad u| per face, and the distance phi from the
Poisson equation L_c phi = div X.  The field is signed by the side of E1; pass k is the level
phi = k d_w, sampled every d_s of arc length from its start (no step correction).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .meshquery import MeshQuery
from .passes import Pass, passes_from_levels
from .polyline import level_set, plane_section


def cotan_laplacian(V: np.ndarray, F: np.ndarray):
    """Cotangent Laplacian L (V x V, negative semi-definite) and lumped vertex areas A (V,)."""
    n = len(V)
    Lrows, Lcols, Lvals = [], [], []
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        a = V[F[:, j]] - V[F[:, i]]
        b = V[F[:, k]] - V[F[:, i]]
        cot = np.sum(a * b, axis=1) / np.maximum(np.linalg.norm(np.cross(a, b), axis=1), 1e-30)
        # the angle at i is opposite edge (j, k)
        Lrows += [F[:, j], F[:, k]]
        Lcols += [F[:, k], F[:, j]]
        Lvals += [0.5 * cot, 0.5 * cot]
    L = sp.coo_matrix((np.concatenate(Lvals), (np.concatenate(Lrows), np.concatenate(Lcols))), shape=(n, n)).tocsr()
    L = L - sp.diags(np.asarray(L.sum(axis=1)).ravel())
    A = np.bincount(F.ravel(), weights=np.repeat(area / 3, 3), minlength=n)
    return L, A, area


def heat_distance(V: np.ndarray, F: np.ndarray, source: np.ndarray) -> np.ndarray:
    """Geodesic distance (V,) metres from the vertices where ``source`` (V,) bool is set."""
    L, A, area = cotan_laplacian(V, F)
    h = np.mean(np.linalg.norm(V[F[:, 1]] - V[F[:, 0]], axis=1))
    t = h * h
    u = splu((sp.diags(A) - t * L).tocsc()).solve(source.astype(np.float64))
    # per-face gradient of u
    N = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N /= np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-30)
    g = np.zeros((len(F), 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        g += u[F[:, i], None] * np.cross(N, V[F[:, k]] - V[F[:, j]])
    g /= (2 * area)[:, None]
    X = -g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-30)
    # divergence per vertex
    div = np.zeros(len(V))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        a = V[F[:, j]] - V[F[:, i]]
        b = V[F[:, k]] - V[F[:, i]]
        c = V[F[:, k]] - V[F[:, j]]
        cot_k = np.sum(-b * -c, axis=1) / np.maximum(np.linalg.norm(np.cross(b, c), axis=1), 1e-30)  # angle at k
        cot_j = np.sum(-a * c, axis=1) / np.maximum(np.linalg.norm(np.cross(a, c), axis=1), 1e-30)    # angle at j
        d = 0.5 * (cot_k * np.sum(a * X, axis=1) + cot_j * np.sum(b * X, axis=1))
        div += np.bincount(F[:, i], weights=d, minlength=len(V))
    eps = 1e-10 * sp.diags(A)
    phi = splu((L - eps).tocsc()).solve(div)
    phi = phi - phi[source].mean() if source.any() else phi - phi.min()
    if np.mean(phi) < 0:
        phi = -phi
    return phi - phi[source].min()


def plan_passes(mq: MeshQuery, extent_m: np.ndarray, step_m: float, d_w: float) -> list[Pass]:
    """Passes of the geodesic planner (work frame); pass k refers to the level k -+ 1."""
    V, F = mq.vertices, mq.faces
    xc = 0.5 * extent_m[0]
    s = V[:, 0] - xc
    sf = s[F]
    crossing = (sf.min(axis=1) <= 0) & (sf.max(axis=1) >= 0)
    source = np.zeros(len(V), bool)
    source[np.unique(F[crossing])] = True
    phi = heat_distance(V, F, source)
    # distance to the seed curve itself: subtract the offset of the source ring (~half an edge)
    phi_signed = np.where(s >= 0, 1.0, -1.0) * phi
    k_max = int(np.ceil(np.max(phi) / d_w))

    def chains_at(k, side):
        if k == 0:
            return plane_section(V, F, np.array([xc, 0, 0.0]), np.array([1.0, 0, 0]))
        return level_set(V, F, phi_signed - side * k * d_w)

    return passes_from_levels(mq, k_max, chains_at, step_m)
