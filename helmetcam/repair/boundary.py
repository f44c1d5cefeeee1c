"""Paper II-B: normals, the maximum-angle boundary test and the boundary sets L_b.

All on the shared k-nearest-neighbour graph (vectorised numpy; Open3D's
``compute_boundary_points`` does the same test but rebuilds its own neighbour search).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MM = 1e-3


def neighbour_offsets(points_m: np.ndarray, nb) -> np.ndarray:
    """(N,k,3) float32 offsets p_j - p_i to the graph neighbours (0 where missing).

    float32 is exact enough for offsets of a few mm (1e-5 mm) and halves the memory traffic.
    A missing neighbour is gathered as the point itself (a zero offset, no masking pass).
    """
    P = (points_m - points_m.mean(0)).astype(np.float32)
    own = np.arange(len(P))[:, None]
    return P[np.where(nb.idx >= 0, nb.idx, own)] - P[:, None, :]


def _row_sums(a: np.ndarray) -> np.ndarray:
    """(N,) sums over the neighbours of a (N,k) array (one pass, no BLAS threads)."""
    return np.einsum("nk->n", a)


def smallest_eigenvector(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, e: np.ndarray,
                         f: np.ndarray) -> np.ndarray:
    """Unit eigenvector (N,3) of the smallest eigenvalue of the symmetric 3x3 matrices
    [[a, d, f], [d, b, e], [f, e, c]], given by their six distinct entries (N,) each.

    Closed form: the trigonometric eigenvalues, then the longest cross product of two rows
    of C - lambda I.
    """
    q = (a + b + c) / 3
    p = np.sqrt(np.maximum(((a - q) ** 2 + (b - q) ** 2 + (c - q) ** 2 + 2 * (d * d + e * e + f * f)) / 6, 1e-300))
    A, B, Cq, D, E, F = (a - q) / p, (b - q) / p, (c - q) / p, d / p, e / p, f / p
    det = A * (B * Cq - E * E) - D * (D * Cq - E * F) + F * (D * E - B * F)       # det((C - q I) / p)
    lam = q + 2 * p * np.cos(np.arccos(np.clip(det / 2, -1, 1)) / 3 + 2 * np.pi / 3)
    a, b, c = a - lam, b - lam, c - lam
    # rows of C - lam I: r0 = (a, d, f), r1 = (d, b, e), r2 = (f, e, c)
    cs = np.stack([np.stack([d * e - f * b, f * d - a * e, a * b - d * d], 1),      # r0 x r1
                   np.stack([d * c - f * e, f * f - a * c, a * e - d * f], 1),      # r0 x r2
                   np.stack([b * c - e * e, e * f - d * c, d * e - b * f], 1)], 1)  # r1 x r2
    v = cs[np.arange(len(a)), np.argmax(np.einsum("nij,nij->ni", cs, cs), 1)]
    ln = np.linalg.norm(v, axis=1, keepdims=True)
    return np.where(ln < 1e-30, [0.0, 0.0, 1.0], v / np.maximum(ln, 1e-300))


def pca_normals(points_m: np.ndarray, D: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Unit normals (N,3) by PCA of each point's neighbours (offsets D (N,k,3), mask valid (N,k)).

    The covariance's six entries are neighbour sums of products of the offset components.
    Oriented away from the cloud's centroid (outward on a shell).
    """
    n_v = np.maximum(_row_sums(valid.astype(np.float32)), 1.0).astype(np.float64)
    x, y, z = (np.where(valid, D[..., i], np.float32(0)) for i in range(3))
    mean = [_row_sums(u) / n_v for u in (x, y, z)]

    def cov(i, j, u, v):
        return _row_sums(u * v) / n_v - mean[i] * mean[j]

    n = smallest_eigenvector(cov(0, 0, x, x), cov(1, 1, y, y), cov(2, 2, z, z),
                             cov(0, 1, x, y), cov(1, 2, y, z), cov(0, 2, x, z))
    out = points_m - points_m.mean(0)
    return np.where((np.einsum("ij,ij->i", n, out) < 0)[:, None], -n, n)


def tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangent vectors (N,3) orthogonal to the unit normals n (N,3):
    e1 = n x a / |n x a| with a = x (or y where |n_x| >= 0.9), e2 = n x e1."""
    x, y, z = n[:, 0], n[:, 1], n[:, 2]
    use_x = np.abs(x) < 0.9
    e1 = np.stack([np.where(use_x, 0.0, -z), np.where(use_x, z, 0.0), np.where(use_x, -y, x)], 1)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    a, b, c = e1[:, 0], e1[:, 1], e1[:, 2]
    return e1, np.stack([y * c - z * b, z * a - x * c, x * b - y * a], 1)


def largest_angular_gap(ang: np.ndarray) -> np.ndarray:
    """(...) the largest gap (rad) between neighbouring angles of each row of ``ang`` (..., n),
    sorted ascending along the last axis, the gap across +-pi included (2 pi for one angle)."""
    a = np.ascontiguousarray(np.moveaxis(ang, -1, 0))           # (a row-wise max of short rows is slow)
    wrap = 2 * np.pi - (a[-1] - a[0])
    return np.maximum((a[1:] - a[:-1]).max(0), wrap) if len(a) > 1 else np.full(a.shape[1:], 2 * np.pi)


def max_angle_boundary(D: np.ndarray, dist: np.ndarray, normals: np.ndarray, angle_rad: float,
                       radius_m: float) -> np.ndarray:
    """The maximum-angle criterion: (N,) bool, True where the largest angular gap between the
    neighbours (offsets D (N,k,3), distances dist (N,k), within ``radius_m``, projected on the
    tangent plane) exceeds ``angle_rad``.  A boundary point has all its neighbours on one side."""
    ok = dist[:, 1:] < radius_m
    d = D[:, 1:]
    e1, e2 = tangent_basis(normals)

    def along(e):   # (N,k-1) tangential coordinates of the offsets
        e = e.astype(np.float32)
        return d[..., 0] * e[:, None, 0] + d[..., 1] * e[:, None, 1] + d[..., 2] * e[:, None, 2]

    ang = np.arctan2(along(e2), along(e1))
    # missing neighbours repeat the first valid angle: they add no gap
    first = np.take_along_axis(ang, np.argmax(ok, axis=1)[:, None], 1)
    ang = np.where(ok, ang, first)
    ang.sort(axis=1)
    return (largest_angular_gap(ang) > angle_rad) | (ok.sum(1) < 3)


def boundary_sets(points_m: np.ndarray, is_boundary: np.ndarray, threshold_m: float,
                  min_points: int = 6) -> list[np.ndarray]:
    """Euclidean clustering of the boundary points (L_b), largest first.

    Boundary points are sparse along a curve, so they are joined by a radius search among
    themselves (a small KD-tree over the boundary points only), not by the k-NN lists.
    Returns a list of index arrays (current indices); sets smaller than ``min_points`` dropped.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree
    b = np.flatnonzero(is_boundary)
    if len(b) == 0:
        return []
    pairs = cKDTree(points_m[b]).query_pairs(threshold_m, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(b), len(b)))
    count, lab = connected_components(g, directed=False)
    sizes = np.bincount(lab, minlength=count)
    order = np.argsort(lab, kind="stable")
    starts = np.r_[0, np.cumsum(sizes)]
    return [b[order[starts[c]:starts[c + 1]]] for c in np.argsort(-sizes) if sizes[c] >= min_points]


def is_hole(points_m: np.ndarray, members: np.ndarray, nb, spacing_m: float,
            max_radius_m: float = 0.03, n_candidates: int = 11) -> tuple[bool, dict]:
    """Is a boundary set the rim of a hole?  Its points surround an empty disc.

    Candidate centres on an n x n grid over the set's extent in its PCA plane (n from
    ``n_candidates`` up to 31, about 2 spacings apart); a candidate counts
    when the set's points surround it (no angular gap over 120 degrees seen from it); the best is
    the one farthest from any surface point.  A hole: that empty radius is at least 1.5 grid
    spacings and the set's median radius about it at most ``max_radius_m``.  A boundary set that
    is only partly detected or has a chain attached still gets its centre this way.
    Returns (bool, info with centre_m / radius_m / empty_m).
    """
    q = points_m[members]
    c0 = q.mean(0)
    _, _, Vt = np.linalg.svd(q - c0, full_matrices=False)
    xy = (q - c0) @ Vt[:2].T
    lo, hi = xy.min(0), xy.max(0)
    # candidates about 2 spacings apart (a long set with a sticker on it must not miss its disc)
    n_c = int(np.clip(np.ceil((hi - lo).max() / (2.0 * spacing_m)), n_candidates, 31))
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], n_c), np.linspace(lo[1], hi[1], n_c))
    cand = np.stack([gx.ravel(), gy.ravel()], 1)
    # the surround test on every few points of a long set (the gaps it looks for are wide)
    sub = xy[:: max(1, len(xy) // 48)]
    d = sub[None, :, :] - cand[:, None, :]                    # (C,B',2)
    ang = np.sort(np.arctan2(d[..., 1], d[..., 0]), axis=1)
    surrounded = largest_angular_gap(ang) < np.deg2rad(120)
    info = {"centre_m": c0, "radius_m": 0.0, "empty_m": 0.0}
    if not surrounded.any():
        return False, info
    cand3 = c0 + cand[surrounded] @ Vt[:2]
    empty, _ = nb.tree.query(cand3, k=1)
    # prefer a candidate that the set's points right at its empty disc surround on their own
    # (a sticker on a long chain), over one only the far chain goes round
    dd = xy[None, :, :] - cand[surrounded][:, None, :]
    dist = np.hypot(dd[..., 0], dd[..., 1])
    near = dist < empty[:, None] + 2.5 * spacing_m
    a = np.arctan2(dd[..., 1], dd[..., 0])
    first = a[np.arange(len(a)), np.argmax(near, 1)]
    a = np.sort(np.where(near, a, first[:, None]), axis=1)
    tight = (largest_angular_gap(a) < np.deg2rad(120)) & (near.sum(1) >= 8) & (empty >= 1.5 * spacing_m)
    best = int(np.argmax(np.where(tight, empty, -1.0))) if tight.any() else int(np.argmax(empty))
    c = cand3[best]
    rho = float(np.median(np.linalg.norm(q - c, axis=1)))
    info = {"centre_m": c, "radius_m": rho, "empty_m": float(empty[best])}
    return bool(empty[best] >= 1.5 * spacing_m and rho <= max_radius_m), info


def holes_joined_to_edges(points_m: np.ndarray, normals: np.ndarray, D: np.ndarray, nb, is_boundary: np.ndarray,
                          edge_points: np.ndarray, known_centres: list, grid_m: float,
                          max_radius_m: float) -> list[tuple[np.ndarray, dict]]:
    """Holes whose boundary set was joined to the rim (a marker close to the real rim).

    From each edge point, candidate centres are stepped into the empty side (against the mean
    tangential offset of its neighbours); a candidate is a hole when it is at least 2 grid steps
    from every surface point and the surface points around it surround it (no angular gap over
    120 degrees), which a point beyond the rim never is.  Best candidates first, each hole once.
    Returns a list of (boundary members (M,), info).
    """
    if len(edge_points) == 0:
        return []
    E = edge_points
    w = nb.valid[E].astype(np.float32)
    m = (D[E] * w[..., None]).sum(1) / np.maximum(w.sum(1), 1)[:, None]
    n = normals[E]
    m = m - (m * n).sum(1, keepdims=True) * n
    u = -m / np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-12)
    steps = grid_m * np.array([1.5, 2.5, 3.5, 5.0])
    cand = (points_m[E][None] + steps[:, None, None] * u[None]).reshape(-1, 3)
    cn = np.tile(n, (len(steps), 1))
    empty, _ = nb.tree.query(cand, k=1)
    ok = np.flatnonzero((empty >= max(2.0 * grid_m, 2.0e-3)) & (empty <= max_radius_m / 2))
    if len(ok) == 0:
        return []
    # surround test, vectorised: the 24 nearest surface points seen from the candidate
    kk = int(min(24, len(nb.tree.data)))
    _, ii = nb.tree.query(cand[ok], k=kk)
    d = nb.tree.data[ii] - cand[ok][:, None, :]
    e1, e2 = tangent_basis(cn[ok])
    ang = np.sort(np.arctan2(np.einsum("ckj,cj->ck", d, e2), np.einsum("ckj,cj->ck", d, e1)), axis=1)
    ok = ok[largest_angular_gap(ang) < np.deg2rad(120)]
    order = ok[np.argsort(-empty[ok])]
    found: list[tuple[np.ndarray, dict]] = []
    centres = np.empty((len(known_centres) + len(order), 3))      # the known ones, then the found ones
    centres[:len(known_centres)] = np.reshape(known_centres, (-1, 3))
    n_c = len(known_centres)
    for i in order:
        c, r = cand[i], empty[i]
        if (np.linalg.norm(centres[:n_c] - c, axis=1) < max(r, 3 * grid_m)).any():
            continue
        around = nb.ball(c, r + 1.5 * grid_m)
        members = around[is_boundary[around]]
        if len(members) < 6:
            continue
        centres[n_c] = c
        n_c += 1
        found.append((members, {"centre_m": c, "radius_m": float(r), "empty_m": float(r)}))
    return found


@dataclass
class HoleSets:
    """The boundary sets sorted out: holes (index arrays into the grid, with centre (3,) m and
    empty radius m each), the real rim (the largest other set), the long edges' points (rim and
    scan borders, >= 20 mm), counts."""

    holes: list = field(default_factory=list)
    centres: list = field(default_factory=list)
    empties: list = field(default_factory=list)
    rim: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    edge_points: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    n_edges: int = 0
    n_joined: int = 0


def classify_sets(G: np.ndarray, normals: np.ndarray, D: np.ndarray, nb, is_boundary: np.ndarray,
                  sets: list[np.ndarray], grid_m: float, max_hole_m: float) -> HoleSets:
    """Split L_b into hole rims and edges (paper II-B: the largest set is the real rim).

    A set that surrounds an empty disc (``is_hole``) is a hole; a long chain joined to it (part of
    the rim) is cut off and stays an edge.  Holes whose set merged with the rim are then found
    from the edges (``holes_joined_to_edges``).
    """
    out = HoleSets()
    edges = []
    queue = [(s, 0) for s in sets]
    while queue:
        s, depth = queue.pop(0)
        ok, info = is_hole(G, s, nb, grid_m, max_radius_m=max_hole_m)
        if ok:
            near = np.linalg.norm(G[s] - info["centre_m"], axis=1) < info["empty_m"] + 2.5 * grid_m
            if near.sum() >= 8:
                out.holes.append(s[near])
                out.centres.append(info["centre_m"])
                out.empties.append(info["empty_m"])
                rest = s[~near]
                if len(rest) >= 8 and depth < 2:
                    # the rest of the set may hold another hole (two stickers joined by a chain)
                    queue.append((rest, depth + 1))
                elif len(rest) >= 6 and np.ptp(G[rest], axis=0).max() >= 20 * MM:
                    edges.append(rest)
                continue
        if depth == 0 or (len(s) >= 6 and np.ptp(G[s], axis=0).max() >= 20 * MM):
            edges.append(s)
    edge_idx = np.concatenate(edges) if edges else np.empty(0, np.int64)
    joined = holes_joined_to_edges(G, normals, D, nb, is_boundary, edge_idx, out.centres, grid_m, max_hole_m)
    in_joined = np.zeros(len(G), bool)
    for members, info in joined:
        out.holes.append(members)
        out.centres.append(info["centre_m"])
        out.empties.append(info["empty_m"])
        in_joined[members] = True
    out.n_joined = len(joined)
    out.n_edges = len(edges)
    if edges:
        out.rim = max(edges, key=len)
        out.edge_points = G[edge_idx[~in_joined[edge_idx]]]
    return out
