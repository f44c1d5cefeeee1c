"""The repair stage in the paper's order (section II, FIGURE 2), on one shared neighbour structure.

    input Cloud -> (voxel, optional) -> neighbours: the working grid (voxel centroids at about
      1 mm, one KD-tree and one k-NN query) and one KD-tree over the scan points
    -> segment (support plane, Euclidean clusters on the grid graph, fixture plates on the table)
    -> boundary (normals, maximum angle, sets L_b; largest = real rim, enclosing sets = holes)
    -> markers (eq. 1 removal around each hole) -> smooth (Gaussian-weighted MLS, along normals)
    -> holes (B-spline patches on the raw ring points, eqs. 2-7) -> density (II-E)

The grid graph does the neighbourhood work once at the scale the paper's tests need (1.5 mm
clustering, 3 mm boundary radius); the point tree answers the radius searches on the points.
Three independent pieces run on one worker thread beside the main one (cKDTree builds and
numpy's large loops mostly run without the GIL): the point tree while the grid voxels are made, the
offsets and normals while the part is clustered, and the smoothing (fits and projection)
while the boundary and the markers are found.  The results do not depend on the timing.
"""

from __future__ import annotations

import contextlib
import functools
import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..errors import InputError
from ..progress import QUIET, Progress
from ..types import Cloud
from .boundary import boundary_sets, classify_sets, max_angle_boundary, neighbour_offsets, pca_normals
from .graph import Neighbours, ball, members_by_label, voxel_grid
from .holes import density_sync, fit_patch, surrounded
from .markers import dynamic_radii, remove_marker_damage
from .options import RepairOptions
from .result import CLUTTER, MARKER, OTHER, RepairResult
from .segment import (attach_continuations, attach_sparse, check_not_planar, fixture_plates, largest_cluster,
                      support_plane, voxel_down_sample)
from .smooth import fit_local_quadratics, project

MIN_POINTS = 100
MM = 1e-3


def _check_input(cloud: Cloud) -> np.ndarray:
    P = np.asarray(cloud.points_m, np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise InputError("the scan holds no points; export the scan again")
    if not np.isfinite(P).all():
        bad = int((~np.isfinite(P)).any(1).sum())
        raise InputError(f"the scan has {bad} points with NaN or infinite coordinates; "
                         "remove them or export the scan again")
    if len(P) < MIN_POINTS:
        raise InputError(f"the scan has only {len(P)} points, at least {MIN_POINTS} are needed; "
                         "give the full scan")
    check_not_planar(P)
    return P


def _spacing(P: np.ndarray, tree) -> float:
    """Median nearest-neighbour distance (m) from a subsample."""
    sub = P[:: max(1, len(P) // 5000)]
    d, _ = tree.query(sub, k=2)
    return float(np.median(d[:, 1]))


class _PartTree:
    """The point tree over all input points, answering for the part's points only (local indices)."""

    def __init__(self, tree, local: np.ndarray, points_m: np.ndarray):
        self.tree, self.local, self.points = tree, local, points_m

    def query_ball_point(self, q, r, return_sorted=False):
        hits = self.tree.query_ball_point(q, r, return_sorted=False)
        if np.ndim(q) == 1:
            cur = self.local[np.asarray(hits, np.int64)]
            return cur[cur >= 0]
        out = []
        for h in hits:
            cur = self.local[np.asarray(h, np.int64)]
            out.append(cur[cur >= 0])
        return out

    def query(self, p, k=8):
        d, i = self.tree.query(p, k=k + 4)
        n = len(self.local)
        cur = self.local[np.minimum(i, n - 1)]
        d = np.where((cur >= 0) & (i < n), d, np.inf)
        return d, np.maximum(cur, 0)


@functools.cache
def _worker() -> ThreadPoolExecutor:
    """The repair's one worker thread, beside the calling one (the machine has two cores).
    Its tasks never wait on each other, so concurrent repairs only queue.  A forked child gets
    a new one (the parent's thread does not exist there)."""
    return ThreadPoolExecutor(1, thread_name_prefix="helmetcam-repair")


os.register_at_fork(after_in_child=_worker.cache_clear)


def _offsets_normals(G: np.ndarray, nb: Neighbours) -> tuple[np.ndarray, np.ndarray]:
    """The neighbour offsets (G,k,3) float32 of the grid points G (G,3) m and their PCA
    normals (G,3)."""
    D = neighbour_offsets(G, nb)
    return D, pca_normals(G, D, nb.valid)


def _smooth(P: np.ndarray, cell: np.ndarray, G: np.ndarray, D: np.ndarray, valid: np.ndarray,
            normals: np.ndarray, grid_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """II-C on the working grid: the MLS fits (sigma = grid_m) and the points P (N,3) projected
    on the fit of their cell (N,).  Returns ``project``'s (points, normals, residuals)."""
    return project(P, cell, fit_local_quadratics(G, D, valid, normals, sigma_m=grid_m))


def _grid_voxels(P: np.ndarray, grid_m: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Voxel centroids of P (N,3) m at ``grid_m`` or coarser: (voxel m, centroids (G,3) m,
    grid index (N,) of each point).  A grid of single scanner points would keep their noise and
    random gaps: with fewer than 2.2 points per occupied voxel the voxel grows to hold about 3."""
    G, cell = voxel_grid(P, grid_m)
    per_voxel = len(P) / len(G)
    if per_voxel < 2.2:
        grid_m *= float(np.sqrt(3.0 / per_voxel))
        G, cell = voxel_grid(P, grid_m)
    return grid_m, G, cell


def repair(cloud: Cloud, opts: RepairOptions | None = None, progress: Progress | None = None) -> RepairResult:
    """Repair a raw scan (paper section II).

    cloud: input ``Cloud`` (N,3) metres, scan frame.  Returns ``RepairResult`` (see result.py).
    Raises ``InputError`` for empty / non-finite / too small / planar scans or when no cluster
    is left.
    """
    from scipy.spatial import cKDTree
    opts = opts or RepairOptions()
    progress = progress or QUIET
    times: dict[str, float] = {}

    @contextlib.contextmanager
    def stage(name):
        t0 = time.perf_counter()
        with progress.stage(f"repair.{name}"):
            yield
        times[name] = time.perf_counter() - t0

    t_all = time.perf_counter()
    pool = _worker()
    worker_times: dict[str, float] = {}

    def on_worker(name, fn, *args):
        """Run fn(*args) on the worker thread; its own wall time goes to ``worker_times``."""
        def job():
            t0 = time.perf_counter()
            try:
                return fn(*args)
            finally:
                worker_times[name] = time.perf_counter() - t0
        return pool.submit(job)
    P_in = _check_input(cloud)
    counts: dict[str, int] = {"input": len(P_in)}

    with stage("voxel"):
        P = voxel_down_sample(P_in, opts.voxel_m) if opts.voxel_m > 0 else P_in
        counts["after_voxel"] = len(P)

    with stage("neighbours"):
        # working grid: voxels of at least 2 spacings.  The spacing needs the point tree, which
        # is built on the worker thread (cKDTree builds without the GIL) while the voxels at
        # opts.grid_m are made here; a scan sparser than that (2 spacings > grid_m) gets them
        # redone.  Then the one k-NN graph over the voxel centroids, in the tree's leaf order.
        future = on_worker("point_tree", cKDTree, P)
        grid_m, G, cell = _grid_voxels(P, opts.grid_m)
        tree = future.result()
        spacing = _spacing(P, tree)
        if 2.0 * spacing > opts.grid_m:
            grid_m, G, cell = _grid_voxels(P, 2.0 * spacing)
        radius = max(opts.boundary_radius_m, 2.6 * grid_m)
        nb, order = Neighbours.build(G, opts.neighbours, radius_m=radius)
        inv_order = np.empty(len(order), np.int64)
        inv_order[order] = np.arange(len(order))
        G, cell = G[order], inv_order[cell]                 # graph numbering

    with stage("segment"):
        thr = max(opts.cluster_m, 2.0 * grid_m, opts.cluster_spacing_factor * spacing)
        # the neighbour offsets and PCA normals on the worker thread, the clustering here
        offsets_normals = on_worker("offsets_normals", _offsets_normals, G, nb)
        drop, plane_info = (support_plane(G, grid_m) if opts.remove_support_plane else (None, {"found": False}))
        part_g, seg_info, lab = largest_cluster(nb, thr, members=None if drop is None else ~drop,
                                                min_points=max(10, MIN_POINTS // 10))
        D_all, N_all = offsets_normals.result()
        seg_info.update(fixture_points=0, fixture_plates=0)
        if drop is not None and opts.remove_fixture_plates:
            # fixture plates standing on the table and touching the part: drop, re-cluster
            n_t = np.asarray(plane_info["normal"])
            plates, n_plates = fixture_plates(G, N_all, part_g, nb, thr, grid_m, n_t, plane_info["offset_mm"] * MM,
                                              touch_m=plane_info["band_mm"] * MM + 2.0 * grid_m)
            if n_plates:
                drop = drop | plates
                part_g, cluster_info, lab = largest_cluster(nb, thr, members=~drop,
                                                            min_points=max(10, MIN_POINTS // 10))
                seg_info.update(cluster_info)
                seg_info.update(fixture_points=int(plates[cell].sum()), fixture_plates=n_plates)
        part_g, n_att = attach_continuations(G, N_all, lab, part_g, thr)
        seg_info["attached_clusters"] = n_att
        sizes = np.bincount(lab[lab >= 0])
        small = (lab >= 0) & (sizes[np.maximum(lab, 0)] < opts.sparse_cluster_max)
        part_g, n_sp, N_all = attach_sparse(G, N_all, part_g, small, thr)
        seg_info["attached_sparse_points"] = n_sp
        part = part_g[cell]
        if part.sum() < MIN_POINTS:
            raise InputError(f"only {int(part.sum())} points are left after segmentation; raise --cluster-mm "
                             "or check the units (--units)")
        gmap = np.full(len(G), -1, np.int64)
        gmap[part_g] = np.arange(int(part_g.sum()))
        nb = nb.subset(part_g)
        G = G[part_g]
        Pp, cell_p = P[part], gmap[cell[part]]
        removed = [P[~part]]
        kinds = [np.full(int((~part).sum()), CLUTTER, np.uint8)]
        counts["removed_segment"] = int((~part).sum())
        check_not_planar(Pp, "the part left after segmentation")
        part_idx = np.flatnonzero(part)
        local = np.full(len(P), -1, np.int64)
        local[part_idx] = np.arange(len(part_idx))
        ptree = _PartTree(tree, local, Pp)

    with stage("boundary"):
        D = D_all[part_g]
        D[~nb.valid] = 0.0
        Ng = N_all[part_g]
        # the smoothing surface needs only the grid, its graph and normals: it is fitted and
        # the points projected on a worker thread while the boundary and the markers are found
        # (its large numpy loops run without the GIL)
        smoothing = on_worker("smoothing", _smooth, Pp, cell_p, G, D, nb.valid, Ng, grid_m)
        isb = max_angle_boundary(D, nb.dist, Ng, np.deg2rad(opts.boundary_angle_deg), radius)
        thr_b = max(opts.cluster_m, 2.5 * grid_m)
        sets = boundary_sets(G, isb, thr_b)
        hs = classify_sets(G, Ng, D, nb, isb, sets, grid_m, opts.max_hole_m)
        holes, centres, empties, rim = hs.holes, hs.centres, hs.empties, hs.rim
        edges_p = np.concatenate([G[rim], hs.edge_points])       # the fill's clipping lines

    with stage("markers"):
        n_i = np.array([len(s) for s in holes])
        radii = dynamic_radii(n_i, opts.marker_k_m, opts.marker_min_m, opts.marker_max_m)
        owner, used, hole_bnd = remove_marker_damage(Pp, ptree, G, holes, radii, centres, empties,
                                                     hs.edge_points, grid_m, n_regular=len(holes) - hs.n_joined,
                                                     rim_pts=G[rim])
        kept = owner < 0
        removed.append(Pp[~kept])
        kinds.append(np.full(int((~kept).sum()), MARKER, np.uint8))
        counts["removed_markers"] = int((~kept).sum())

    with stage("smooth"):
        S, Ns, res = smoothing.result()
        sig = 1.4826 * float(np.median(np.abs(res[kept])))
        outlier = kept & (np.abs(res) > max(6 * sig, 0.15 * MM, 0.1 * grid_m))
        keep2 = kept & ~outlier
        removed.append(Pp[outlier])
        kinds.append(np.full(int(outlier.sum()), OTHER, np.uint8))
        counts["removed_outliers"] = int(outlier.sum())
        rim_p = ball(ptree, G[rim], grid_m)
        rim_p = rim_p[keep2[rim_p]]
        rim_moved = np.linalg.norm(S[rim_p] - Pp[rim_p], axis=1)

    patches = []
    with stage("holes"):
        reach = opts.fill_reach_spacings * spacing
        deleted = members_by_label(owner, len(hole_bnd))            # removed points grouped by hole
        for h, b in enumerate(hole_bnd):
            joined = h >= len(holes) - hs.n_joined
            b = b[keep2[b]]
            if len(b) < 6:
                continue
            c = Pp[b].mean(0)
            rho = float(np.linalg.norm(Pp[b] - c, axis=1).max())
            ring = (np.asarray(ptree.query_ball_point(c, rho + opts.ring_m, return_sorted=False), np.int64)
                    if 2 * rho <= opts.max_hole_m else np.empty(0, np.int64))
            ring = ring[keep2[ring]]
            if 0 < len(ring) < 60 and 2 * rho <= opts.max_hole_m:   # a sparse scan: a wider ring
                ring = np.asarray(ptree.query_ball_point(c, rho + 2 * opts.ring_m, return_sorted=False), np.int64)
                ring = ring[keep2[ring]]
            patch = fit_patch(h, Pp[ring], ring, Pp[b], spacing, opts.max_hole_m, opts.ring_m,
                              removed_p=Pp[deleted[h]], reach_m=reach, reach_loose_m=opts.fill_loose_reach_spacings * spacing,
                              max_voxel_m=opts.fill_max_voxel_spacings * spacing,
                              rim_p=edges_p[np.linalg.norm(edges_p - c, axis=1) < rho + opts.ring_m])
            if len(patch.dense) and joined:
                # a hole cut out of the rim's set: inside its mean boundary only its empty disc
                # and the ring its removal deleted (r_i past boundary points up to 1.5 grid
                # steps out), never the notch's mouth over the rim
                dc = np.linalg.norm(patch.dense - centres[h], axis=1)
                inside = (((dc <= empties[h] + used[h] + 2.0 * grid_m) & ~patch.dense_outer) | patch.dense_removed
                          | patch.dense_loose)
                for name in ("dense", "dense_normals", "dense_local", "dense_outer", "dense_removed", "dense_loose"):
                    setattr(patch, name, getattr(patch, name)[inside])
            if len(patch.dense):
                if np.einsum("ij,j->i", patch.dense_normals, Ns[b].mean(0)).mean() < 0:
                    patch.dense_normals = -patch.dense_normals
            patches.append(patch)

    with stage("density"):
        kept_idx = np.flatnonzero(keep2)
        S_kept = S[kept_idx]

        def nearest_kept(p):
            d, i = ptree.query(p, k=8)
            return np.where(keep2[i], d, np.inf).min(1)

        for patch in patches:
            density_sync(patch, nearest_kept, spacing, max_voxel_m=opts.fill_max_voxel_spacings * spacing)
        fill_p = np.concatenate([p.points for p in patches] + [np.empty((0, 3))])
        fill_n = np.concatenate([p.normals for p in patches] + [np.empty((0, 3))])
        # over the removed region the fill restores scanned surface; elsewhere (inside a mean
        # boundary) a fill point must be surrounded by kept or filled points (not past the rim)
        scanned = np.concatenate([p.removed_region for p in patches] + [np.empty(0, bool)])
        # a sample of the loose band or an empty region (clipped at the rim's tangent line) is
        # dropped only when its neighbours leave a half plane open (170 deg: at most
        # r_sur sin(5 deg) ~ 0.26 mm inside an edge); elsewhere 135 deg
        loose = np.concatenate([p.loose_region for p in patches] + [np.empty(0, bool)])
        gap_max = np.where(loose, np.deg2rad(170), np.deg2rad(135))
        r_sur = 3.0 * max(spacing, grid_m)
        if (~scanned).any():
            n0 = len(fill_p)
            alive = np.ones(n0, bool)
            test = np.flatnonzero(~scanned)
            for _ in range(10):   # peel the unsupported outer layers until the rest is supported
                cur = np.flatnonzero(alive)
                pos = np.full(n0, -1, np.int64)
                pos[cur] = np.arange(len(cur))
                ok = surrounded(fill_p[cur], fill_n[cur], S_kept, ptree, keep2, k=16,
                                max_gap_rad=gap_max[test], radius_m=r_sur, which=pos[test])
                gone = test[~ok]
                if len(gone) == 0 or len(cur) - len(gone) < 2:
                    break
                alive[gone] = False
                # only the neighbours of what was peeled can lose their support
                left = np.flatnonzero(alive)
                near = ball(cKDTree(fill_p[left]), fill_p[gone], r_sur)
                test = left[near]
                test = test[~scanned[test]]
                if len(test) == 0:
                    break
            fill_p, fill_n = fill_p[alive], fill_n[alive]
            counts["fill_dropped_outside"] = int(n0 - len(fill_p))

    out_p = np.concatenate([S_kept, fill_p])
    out_n = np.concatenate([Ns[kept_idx], fill_n])
    removed_all = np.concatenate(removed)
    kinds_all = np.concatenate(kinds)
    filled = [p for p in patches if p.status == "filled" and len(p.points)]
    skipped = [p for p in patches if p.status != "filled"]
    counts.update({"output": len(out_p), "filled": len(fill_p), "grid_points": len(G)})
    summary = {
        "units": "mm",
        "spacing_mm": spacing / MM,
        "grid_mm": grid_m / MM,
        "cluster_threshold_mm": thr / MM,
        "support_plane": plane_info,
        "segmentation": seg_info,
        "points": counts,
        "removed_per_stage": {"segment": counts["removed_segment"], "markers": counts["removed_markers"],
                              "outliers": counts["removed_outliers"]},
        "rim": {"grid_points": int(len(rim)), "boundary_sets": len(sets), "edge_sets": hs.n_edges, "holes_joined_to_rim": hs.n_joined,
                "points": int(len(rim_p)),
                "smoothing_move_max_mm": float(rim_moved.max() / MM) if len(rim_moved) else 0.0,
                "smoothing_move_mean_mm": float(rim_moved.mean() / MM) if len(rim_moved) else 0.0},
        "holes": {"found": len(holes), "filled": len(filled), "skipped": len(skipped),
                  "filled_sizes_mm": [round(p.diameter_m / MM, 2) for p in filled],
                  "skipped_sizes_mm": [round(p.diameter_m / MM, 2) for p in skipped],
                  "removal_radius_mm": [round(float(r) / MM, 3) for r in used],
                  "list": [p.summary() for p in patches]},
        "noise_sigma_mm": sig / MM,
        # stage wall times on the calling thread; the work done meanwhile on the worker thread
        # (its wall time, overlapping those stages) is listed apart
        "times_s": dict(times, total=time.perf_counter() - t_all),
        "worker_times_s": dict(worker_times),
    }
    return RepairResult(cloud=Cloud(out_p, out_n, cloud.frame), filled=Cloud(fill_p, fill_n, cloud.frame),
                        removed=Cloud(removed_all, None, cloud.frame), removed_kind=kinds_all, summary=summary)
