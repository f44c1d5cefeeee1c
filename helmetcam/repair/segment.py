"""Paper II-A: voxel down-sampling, the support plane (table) and Euclidean clustering.

The part is the largest Euclidean cluster of the scan: points closer than the threshold (paper
1.5 mm) are joined, on the shared k-nearest-neighbour graph (``graph.Neighbours.components``).
A part standing on a table touches it, so before clustering the dominant plane that has almost
all other points on one side of it (the support) is found by RANSAC and dropped.  A fixture
plate standing on that table and touching the part joins the part's cluster; flat vertical
plates on the table are found by RANSAC among the cluster's steep points and dropped too
(``fixture_plates``; not in the paper, whose helmet sat on a bracket that kept it away from
other objects).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError


def voxel_down_sample(points_m: np.ndarray, voxel_m: float) -> np.ndarray:
    """Open3D voxel down-sampling (centroid per voxel).  points (N,3) m -> (M,3) m."""
    import open3d as o3d
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_m))
    return np.asarray(pc.voxel_down_sample(voxel_m).points, np.float64)


def check_not_planar(points_m: np.ndarray, what: str = "the scan") -> None:
    """Raise InputError when the points lie in one plane (nothing to repair or grind)."""
    c = points_m - points_m.mean(0)
    sub = c[:: max(1, len(c) // 20000)]
    s = np.linalg.svd(sub, compute_uv=False) / np.sqrt(len(sub))
    if s[2] < max(1e-4 * s[0], 2e-5):
        raise InputError(f"{what}: all points lie in one plane (thickness {s[2] * 1e3:.3g} mm); "
                         "give a scan of the curved part, not of a flat surface")


def ransac_plane(sub_m: np.ndarray, band_m: float, rng, iterations: int) -> np.ndarray:
    """RANSAC plane of three random points, all hypotheses scored at once.

    sub_m: (S,3) m (a subsample: the score matrix is S x iterations); band_m: inlier distance.
    Returns (S,) bool, the inliers of the best plane.
    """
    tri = sub_m[rng.integers(0, len(sub_m), (iterations, 3))]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(nrm, axis=1)
    ok = ln > 1e-12
    nrm = nrm[ok] / ln[ok, None]
    d0 = np.einsum("ij,ij->i", nrm, tri[ok, 0])
    close = np.abs(sub_m @ nrm.T - d0) < band_m          # (S, I)
    return close[:, int(np.argmax(close.sum(0)))]


def support_plane(points_m: np.ndarray, spacing_m: float, rng=None, iterations: int = 300,
                  min_fraction: float = 0.04, one_side: float = 0.97):
    """RANSAC the dominant plane; keep it only when it is a support (the rest on one side).

    points_m: (N,3) m; spacing_m: median point spacing (sets the inlier band).
    Returns (mask (N,) bool of the points to drop: the plane band and anything beyond it,
    info dict) or (None, info) when there is no support plane.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    n = len(points_m)
    band = max(1.0e-3, 2.0 * spacing_m)
    sub = points_m[rng.choice(n, min(n, 6000), replace=False)]
    inl = ransac_plane(sub, band, rng, iterations)
    info = {"found": False}
    if inl.sum() < min_fraction * len(sub):
        return None, info
    # refine on the inliers (least squares plane)
    inl = sub[inl]
    c = inl.mean(0)
    nvec = np.linalg.svd(inl - c, full_matrices=False)[2][2]
    sd = (points_m - c) @ nvec
    on = np.abs(sd) < band
    off = ~on
    above = (sd[off] > 0).mean() if off.any() else 1.0
    if above < 0.5:
        nvec, sd, above = -nvec, -sd, 1 - above
    info = {"found": bool(above >= one_side), "inliers": int(on.sum()), "fraction_one_side": float(above),
            "normal": nvec.tolist(), "offset_mm": float(c @ nvec) * 1e3, "band_mm": band * 1e3}
    if above < one_side:
        return None, info
    return on | (sd < 0), info


def fixture_plates(G: np.ndarray, normals: np.ndarray, part: np.ndarray, nb, threshold_m: float, grid_m: float,
                   n_table: np.ndarray, offset_m: float, touch_m: float, band_m: float = 1.5e-3,
                   max_tilt: float = 0.15, min_height_m: float = 0.06, min_fill: float = 0.5,
                   min_share: float = 0.5, max_planes: int = 3, ransac_points: int = 400) -> tuple[np.ndarray, int]:
    """Fixture plates: flat vertical plates standing on the table and touching the part.

    The steep points of the part cluster (|n . n_table| < ``max_tilt``) are split into connected
    regions; a region whose foot is within ``touch_m`` of the table is searched by RANSAC (``ransac_plane``,
    inlier band ``band_m``, least-squares refit) for up to ``max_planes`` planes.  A plane is a plate
    when it is vertical (|n_p . n_table| < ``max_tilt``) and a connected set of its inliers stands
    on the table (foot within ``touch_m``), rises at least ``min_height_m`` and covers at least
    ``min_fill`` of its in-plane bounding box (a plane cut through a curved shell, by contrast,
    meets it along a thin curved band), and when such planes make up at least ``min_share`` of
    their steep region: a plate is a flat body of its own, whereas a steep flange or foot of the
    part is flat only locally and continues as a curved wall (it is kept).
    G: (N,3) grid points m (voxel centroids of size grid_m: one point covers about grid_m^2),
    normals (N,3) unit, part (N,) bool, nb: ``graph.Neighbours`` on G, threshold_m: join distance,
    n_table (3,) unit normal of the support plane (towards the part), offset_m its offset
    (n_table . x = offset_m on the table).
    Returns (mask (N,) bool of the plate points, number of plates: steep regions dropped).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree
    rng = np.random.default_rng(0)
    h = G @ n_table - offset_m                      # height above the table, m
    steep = part & (np.abs(normals @ n_table) < max_tilt)
    count, lab = nb.components(threshold_m, members=steep)
    plates = np.zeros(len(G), bool)
    found = 0
    for c in range(count):
        idx = np.flatnonzero(lab == c)
        if len(idx) < 30 or h[idx].min() > touch_m or np.ptp(h[idx]) < min_height_m:
            continue
        region, size = [], len(idx)
        for _ in range(max_planes):
            if len(idx) < 30 or h[idx].min() > touch_m:
                break
            # RANSAC on a thinned copy (at most ransac_points), refined by least squares,
            # inliers taken on all points
            sub = G[idx[:: max(1, len(idx) // ransac_points)]]
            q = sub[ransac_plane(sub, band_m, rng, 100)]
            if len(q) < 3:
                break
            c0 = q.mean(0)
            n_p = np.linalg.svd(q - c0, full_matrices=False)[2][2]
            on = np.abs((G[idx] - c0) @ n_p) < band_m
            inl, idx = idx[on], idx[~on]
            if len(inl) < 30:
                break
            if abs(n_p @ n_table) >= max_tilt:
                continue
            u = np.cross(n_p, n_table)
            u /= np.linalg.norm(u)
            pairs = cKDTree(G[inl]).query_pairs(threshold_m, output_type="ndarray")
            k, sub = connected_components(coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                                                     shape=(len(inl), len(inl))), directed=False)
            for j in range(k):
                m = inl[sub == j]
                if len(m) < 30 or h[m].min() > touch_m:
                    continue
                w = np.ptp(np.percentile(G[m] @ u, [2, 98]))
                z = np.ptp(np.percentile(h[m], [2, 98]))
                if z >= min_height_m and len(m) * grid_m ** 2 >= min_fill * w * z:
                    region.append(m)
        if region and sum(len(m) for m in region) >= min_share * size:
            plates[np.concatenate(region)] = True
            found += 1                              # one plate, possibly bent (several planes)
    return plates, found


def largest_cluster(nb, threshold_m: float, members=None, min_points: int = 100):
    """Euclidean clustering on the shared graph: the largest component is the part.

    nb: ``graph.Neighbours``; threshold_m: join distance; members: (N,) bool, points that may
    take part (None: all).
    Returns (mask (N,) bool of the part, info dict with the cluster count and sizes,
    labels (N,) int64 cluster of each point, -1 for non-members).
    """
    count, lab = nb.components(threshold_m, members=members)
    sizes = np.bincount(lab[lab >= 0], minlength=count)
    order = np.argsort(-sizes)
    if count == 0 or sizes[order[0]] < min_points:
        raise InputError(f"no cluster of at least {min_points} points is left after segmentation at "
                         f"{threshold_m * 1e3:.2f} mm; raise --cluster-mm or check the scan's units (--units)")
    part = lab == order[0]
    info = {"clusters": int(count), "threshold_mm": threshold_m * 1e3,
            "largest_sizes": [int(s) for s in sizes[order[:5]]], "part_points": int(part.sum())}
    return part, info, lab


def attach_continuations(G: np.ndarray, normals: np.ndarray, lab: np.ndarray, part: np.ndarray,
                         threshold_m: float, reach: float = 2.5) -> tuple[np.ndarray, int]:
    """Re-attach clusters that continue the part's surface across a sparsely scanned strip.

    A thinly scanned skirt near the rim can fall apart at the clustering threshold.  A cluster
    is a continuation when its closest point to the part is within ``reach`` x threshold, the
    normals there agree (|n_i . n_j| > 0.8) and the step between them lies in the part's tangent
    plane (normal component < 0.35 of it); a bracket under the rim or a table is offset along
    the normal or at an angle, and stays out.
    G: (N,3) grid points, normals (N,3), lab (N,) cluster labels, part (N,) bool.
    Returns (new part mask, number of clusters attached).
    """
    from scipy.spatial import cKDTree
    part = part.copy()
    others = np.flatnonzero(~part & (lab >= 0))
    if len(others) == 0 or not part.any():
        return part, 0
    pidx = np.flatnonzero(part)
    d, j = cKDTree(G[pidx]).query(G[others], k=1, distance_upper_bound=reach * threshold_m)
    close = np.isfinite(d)
    attached = 0
    sizes = np.bincount(lab[lab >= 0])
    lab_o = lab[others]
    for c in np.unique(lab_o[close]):
        sel = np.flatnonzero(close & (lab_o == c))
        if sizes[c] < 3:
            continue
        b = sel[np.argmin(d[sel])]
        i, k = others[b], pidx[j[b]]
        step = G[i] - G[k]
        ln = np.linalg.norm(step)
        if abs(normals[i] @ normals[k]) > 0.8 and abs(step @ normals[k]) < 0.35 * ln:
            part[lab == c] = True
            attached += 1
    return part, attached


def attach_sparse(G: np.ndarray, normals: np.ndarray, part: np.ndarray, candidates: np.ndarray,
                  threshold_m: float, reach: float = 2.0, tol_m: float = 0.25e-3,
                  radius_m: float = 0.05, rounds: int = 4) -> tuple[np.ndarray, int]:
    """Re-attach single sparse points that continue the part's surface (a barely scanned skirt).

    Where the scanner saw the skirt at grazing angle, its points are farther apart than the
    clustering threshold and fall off as tiny clusters.  A candidate grid point is attached when
    a part point lies within ``reach`` x threshold and the candidate is within
    ``tol_m + t^2 / (2 radius_m)`` of that point's tangent plane (t: the tangential step; the
    second term allows for the surface's curvature).  Offsets along the normal (a bracket, an
    outlier) stay out.  Repeated ``rounds`` times so a chain of fragments grows outwards; an
    attached point inherits the normal of the part point it was attached to.
    G: (N,3) grid points, normals (N,3) unit, part (N,) bool, candidates (N,) bool (points that
    may be attached: small clusters, not the support plane).
    Returns (new part mask, number of grid points attached, normals (N,3) with the inherited ones).
    """
    from scipy.spatial import cKDTree
    part = part.copy()
    nrm = normals.copy()
    cand = np.flatnonzero(candidates & ~part)
    total = 0
    if len(cand) == 0 or not part.any():
        return part, total, nrm
    # the nearest part point of each candidate; the part only grows, so after the first
    # query only the points attached in the last round can come nearer
    reach_m = reach * threshold_m
    pidx = np.flatnonzero(part)
    d, j = cKDTree(G[pidx]).query(G[cand], k=1, distance_upper_bound=reach_m)
    near = pidx[np.minimum(j, len(pidx) - 1)]
    for _ in range(rounds):
        close = np.isfinite(d)
        if not close.any():
            break
        c, k = cand[close], near[close]
        step = G[c] - G[k]
        off = np.abs(np.einsum("ij,ij->i", step, nrm[k]))
        t2 = np.maximum(np.einsum("ij,ij->i", step, step) - off ** 2, 0.0)
        ok = off < tol_m + t2 / (2.0 * radius_m)
        if not ok.any():
            break
        new = c[ok]
        part[new] = True
        nrm[new] = nrm[k[ok]]
        total += len(new)
        left = np.ones(len(cand), bool)
        left[np.flatnonzero(close)[ok]] = False
        cand, d, near = cand[left], d[left], near[left]
        if len(cand) == 0:
            break
        d_new, j_new = cKDTree(G[new]).query(G[cand], k=1, distance_upper_bound=reach_m)
        nearer = d_new < d
        d[nearer], near[nearer] = d_new[nearer], new[j_new[nearer]]
    return part, total, nrm
