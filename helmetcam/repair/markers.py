"""Paper II-B: removal of the distorted points around each marker hole, eq. (1).

Around each hole boundary set l_bi (n_i points) every scan point within the dynamic radius

    r_i = k * (sum_i n_i / n_boud) / n_i                                         (1)

of a boundary point is deleted (clamped to [r_min, r_max]), but kept clear of the real rim and
the scan's other edges, so the strip between a near-rim marker and the rim survives.  The new
hole boundary is the band of kept points next to the deleted ones (and to the boundary set).
"""

from __future__ import annotations

import numpy as np

from .graph import ball, members_by_label

MM = 1e-3


def dynamic_radii(n_points: np.ndarray, k_m: float, r_min_m: float, r_max_m: float) -> np.ndarray:
    """r_i of eq. (1) for boundary sets of sizes n_points (H,), clamped; metres."""
    n = np.asarray(n_points, np.float64)
    if len(n) == 0:
        return n
    r = k_m * n.mean() / n
    return np.clip(r, r_min_m, r_max_m)


def remove_marker_damage(P: np.ndarray, ptree, G: np.ndarray, holes: list[np.ndarray], radii_m: np.ndarray,
                         centres: list, empties: list, edge_pts: np.ndarray, grid_m: float,
                         n_regular: int | None = None, min_joined: int = 18, rim_pts: np.ndarray | None = None):
    """Delete the scan points within r_i of each hole's boundary points.

    P: (N,3) scan points of the part; ptree: their radius search (``query_ball_point``);
    G: (M,3) grid points; holes: H index arrays into G (boundary points of each hole);
    centres / empties: each hole's centre (3,) and empty radius (m); edge_pts: boundary points of
    the other sets (the real rim, scan borders), which the removal must not reach; rim_pts: the
    real rim's boundary points (the clearance of holes joined to the rim); n_regular: the
    holes from index n_regular on were cut out of the rim's set (``holes_joined_to_edges``):
    nothing is deleted around them unless their boundary set has ``min_joined`` grid points or
    more (a sticker's raised edge; a notch in a thinly scanned skirt has only a few boundary
    points and its points must not be eaten); then the same clearance from the rim applies.
    Returns (owner (N,) int64 hole id of each deleted point or -1, radii used (H,) m,
    hole boundaries: H index arrays into P of the kept points next to each hole).
    """
    from scipy.spatial import cKDTree
    owner = np.full(len(P), -1, np.int64)
    edge_tree = cKDTree(edge_pts) if len(edge_pts) else None
    margin = max(1.0 * MM, grid_m)
    used = []
    for h, (s, r) in enumerate(zip(holes, radii_m)):
        if n_regular is not None and h >= n_regular and len(s) < min_joined:
            r = 0.0
        q = G[s]
        # the sticker's edge: the set's points on the hole's own disc (not a chain towards the rim)
        q = q[np.linalg.norm(q - centres[h], axis=1) <= empties[h] + 1.5 * grid_m]
        if len(q) == 0:
            q = G[s]
        joined = n_regular is not None and h >= n_regular
        if joined and rim_pts is not None and len(rim_pts):
            # a sticker whose edge merged with the rim: stay clear of the rim itself (the other
            # edges near it are fragments of a sparsely scanned skirt)
            far = rim_pts[np.linalg.norm(rim_pts - centres[h], axis=1) > empties[h] + 2.0 * grid_m]
            if len(far):
                r = min(r, max(float(cKDTree(far).query(q)[0].min()) - margin, 0.0))
        elif edge_tree is not None:
            # stay clear of the rim and the other edges; fragments of this sticker's own edge
            # (within 2 grid steps of its disc) do not count
            far = edge_pts[edge_tree.query_ball_point(centres[h], empties[h] + 6.0 * grid_m + r)]
            far = far[np.linalg.norm(far - centres[h], axis=1) > empties[h] + 2.0 * grid_m]
            if len(far):
                r = min(r, max(float(cKDTree(far).query(q)[0].min()) - margin, 0.0))
        used.append(float(r))
        hit = ball(ptree, q, r) if r > 0 else np.empty(0, np.int64)
        owner[hit[owner[hit] < 0]] = h
    kept = owner < 0
    bnd = []
    for h, deleted in enumerate(members_by_label(owner, len(holes))):
        gone = np.concatenate([P[deleted], G[holes[h]]])
        near = ball(ptree, gone[:: max(1, len(gone) // 400)], 1.2 * grid_m)
        bnd.append(near[kept[near]])
    return owner, np.array(used), bnd
