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
from dataclasses import dataclass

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

# ---- thresholds of the stage order (lengths in metres; "_GRID" factors multiply the working
# grid step, "_SPACINGS" factors the median point spacing)
MIN_CLUSTER_POINTS = max(10, MIN_POINTS // 10)   # the smallest cluster kept as the part, grid points
SPACING_SAMPLE = 5000              # points sampled for the median nearest-neighbour spacing
MIN_POINTS_PER_VOXEL = 2.2         # a working grid with fewer scan points per occupied voxel ...
TARGET_POINTS_PER_VOXEL = 3.0      # ... is coarsened to hold about this many
GRID_MIN_SPACINGS = 2.0            # the working grid step is at least 2 median spacings
BOUNDARY_RADIUS_MIN_GRID = 2.6     # the boundary search radius is at least 2.6 grid steps
CLUSTER_MIN_GRID = 2.0             # the clustering threshold is at least 2 grid steps
PLATE_TOUCH_GRID = 2.0             # a fixture plate touches the part within the table band + 2 grid steps
BOUNDARY_SET_MIN_GRID = 2.5        # boundary points closer than max(cluster_m, 2.5 grid steps) form one set
MAD_TO_SIGMA = 1.4826              # median absolute deviation -> standard deviation (normal noise)
OUTLIER_SIGMAS = 6                 # a smoothed point off its fit by more than 6 noise sigmas ...
OUTLIER_MIN_M = 0.15 * MM          # ... and more than 0.15 mm ...
OUTLIER_MIN_GRID = 0.1             # ... and more than 0.1 grid step is an outlier
MIN_HOLE_BOUNDARY_POINTS = 6       # a hole with fewer kept boundary points is not patched
SPARSE_RING_POINTS = 60            # a ring with fewer points (a sparse scan) ...
SPARSE_RING_WIDTH_FACTOR = 2       # ... is searched again this many ring widths wide
JOINED_HOLE_MARGIN_GRID = 2.0      # a hole joined to the rim keeps samples within its empty disc + this
LOOSE_GAP_MAX_DEG = 170.0          # loose / empty-region fill: dropped when its neighbours leave a gap
                                   # over 170 deg (at most r_sur sin(5 deg) ~ 0.26 mm inside an edge)
FILL_GAP_MAX_DEG = 135.0           # other fill off the removed region: dropped over 135 deg
SURROUND_RADIUS_SPACINGS = 3.0     # the surround test counts neighbours within 3 max(spacing, grid)
SURROUND_K = 16                    # ... among the 16 nearest kept and the 16 nearest fill points
MAX_PEEL_ROUNDS = 10               # rounds of peeling unsupported fill off the outer layers
PART_TREE_EXTRA = 4                # the part tree asks the full tree for k + 4 neighbours (others dropped)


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
    sub = P[:: max(1, len(P) // SPACING_SAMPLE)]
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
        d, i = self.tree.query(p, k=k + PART_TREE_EXTRA)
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
    random gaps: with fewer than ``MIN_POINTS_PER_VOXEL`` points per occupied voxel the voxel grows
    to hold about ``TARGET_POINTS_PER_VOXEL``."""
    G, cell = voxel_grid(P, grid_m)
    per_voxel = len(P) / len(G)
    if per_voxel < MIN_POINTS_PER_VOXEL:
        grid_m *= float(np.sqrt(TARGET_POINTS_PER_VOXEL / per_voxel))
        G, cell = voxel_grid(P, grid_m)
    return grid_m, G, cell


class _Clock:
    """The stage timer and the worker thread of one repair: ``stage(name)`` times a stage on the
    calling thread (``times``), ``on_worker(name, fn, *args)`` runs fn on the worker thread and
    times it apart (``worker_times``, overlapping the stages)."""

    def __init__(self, progress: Progress):
        self.progress, self.pool = progress, _worker()
        self.times: dict[str, float] = {}
        self.worker_times: dict[str, float] = {}
        self.t0 = time.perf_counter()

    @contextlib.contextmanager
    def stage(self, name: str):
        t0 = time.perf_counter()
        with self.progress.stage(f"repair.{name}"):
            yield
        self.times[name] = time.perf_counter() - t0

    def on_worker(self, name: str, fn, *args):
        def job():
            t0 = time.perf_counter()
            try:
                return fn(*args)
            finally:
                self.worker_times[name] = time.perf_counter() - t0
        return self.pool.submit(job)


@dataclass
class _Grid:
    """The working grid (step ``grid_m``, m): centroids G (G,3) m in graph order, the grid index
    cell (N,) of every point, the k-NN graph ``nb``, the point tree, the median spacing (m) and
    the boundary search radius (m)."""

    grid_m: float
    G: np.ndarray
    cell: np.ndarray
    nb: Neighbours
    tree: object
    spacing: float
    radius: float


@dataclass
class _Part:
    """The part left by segmentation: its points Pp (M,3) m, their grid index cell_p (M,), its
    grid points G and graph nb, the point tree over it, the offsets D and normals Ng of its grid
    points, the clustering threshold thr (m) and the support-plane / segmentation summaries."""

    Pp: np.ndarray
    cell_p: np.ndarray
    G: np.ndarray
    nb: Neighbours
    ptree: _PartTree
    D: np.ndarray
    Ng: np.ndarray
    thr: float
    plane_info: dict
    seg_info: dict


@dataclass
class _Smoothed:
    """II-C: smoothed points S and normals Ns (M,3) of the part, the noise sigma (m), the points
    kept after the outliers (``keep2`` (M,) bool), the rim's points and how far smoothing moved them."""

    S: np.ndarray
    Ns: np.ndarray
    sig: float
    keep2: np.ndarray
    rim_p: np.ndarray
    rim_moved: np.ndarray


def _neighbours(P: np.ndarray, opts: RepairOptions, clock: _Clock) -> _Grid:
    """The working grid: voxels of at least ``GRID_MIN_SPACINGS`` spacings, and one k-NN graph
    over their centroids in the tree's leaf order.  The spacing needs the point tree, which is
    built on the worker thread (cKDTree builds without the GIL) while the voxels at
    ``opts.grid_m`` are made here; a scan sparser than that gets them redone."""
    from scipy.spatial import cKDTree
    future = clock.on_worker("point_tree", cKDTree, P)
    grid_m, G, cell = _grid_voxels(P, opts.grid_m)
    tree = future.result()
    spacing = _spacing(P, tree)
    if GRID_MIN_SPACINGS * spacing > opts.grid_m:
        grid_m, G, cell = _grid_voxels(P, GRID_MIN_SPACINGS * spacing)
    radius = max(opts.boundary_radius_m, BOUNDARY_RADIUS_MIN_GRID * grid_m)
    nb, order = Neighbours.build(G, opts.neighbours, radius_m=radius)
    inv_order = np.empty(len(order), np.int64)
    inv_order[order] = np.arange(len(order))
    return _Grid(grid_m, G[order], inv_order[cell], nb, tree, spacing, radius)     # graph numbering


def _segment(P: np.ndarray, grid: _Grid, opts: RepairOptions, clock: _Clock, counts: dict,
             removed: list, kinds: list) -> _Part:
    """II-A: support plane, the largest Euclidean cluster on the grid graph, fixture plates on the
    table, continuations and sparse points re-attached.  The points left out go to ``removed``
    (kind CLUTTER).  The neighbour offsets and PCA normals are computed on the worker thread
    while the part is clustered here."""
    G, cell, nb, grid_m = grid.G, grid.cell, grid.nb, grid.grid_m
    thr = max(opts.cluster_m, CLUSTER_MIN_GRID * grid_m, opts.cluster_spacing_factor * grid.spacing)
    offsets_normals = clock.on_worker("offsets_normals", _offsets_normals, G, nb)
    drop, plane_info = (support_plane(G, grid_m) if opts.remove_support_plane else (None, {"found": False}))
    part_g, seg_info, lab = largest_cluster(nb, thr, members=None if drop is None else ~drop,
                                            min_points=MIN_CLUSTER_POINTS)
    D_all, N_all = offsets_normals.result()
    seg_info.update(fixture_points=0, fixture_plates=0)
    if drop is not None and opts.remove_fixture_plates:
        # fixture plates standing on the table and touching the part: drop, re-cluster
        n_t = np.asarray(plane_info["normal"])
        plates, n_plates = fixture_plates(G, N_all, part_g, nb, thr, grid_m, n_t, plane_info["offset_mm"] * MM,
                                          touch_m=plane_info["band_mm"] * MM + PLATE_TOUCH_GRID * grid_m)
        if n_plates:
            drop = drop | plates
            part_g, cluster_info, lab = largest_cluster(nb, thr, members=~drop, min_points=MIN_CLUSTER_POINTS)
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
    nb_part = nb.subset(part_g)
    Pp, cell_p = P[part], gmap[cell[part]]
    removed.append(P[~part])
    kinds.append(np.full(int((~part).sum()), CLUTTER, np.uint8))
    counts["removed_segment"] = int((~part).sum())
    check_not_planar(Pp, "the part left after segmentation")
    part_idx = np.flatnonzero(part)
    local = np.full(len(P), -1, np.int64)
    local[part_idx] = np.arange(len(part_idx))
    D = D_all[part_g]
    D[~nb_part.valid] = 0.0
    return _Part(Pp, cell_p, G[part_g], nb_part, _PartTree(grid.tree, local, Pp), D, N_all[part_g], thr,
                 plane_info, seg_info)


def _smooth_and_drop_outliers(smoothing, part: _Part, kept: np.ndarray, rim: np.ndarray, grid_m: float,
                              counts: dict, removed: list, kinds: list) -> _Smoothed:
    """II-C: the smoothing done on the worker thread (``smoothing``, a future); the kept points off
    their fit by more than max(``OUTLIER_SIGMAS`` sigma, ``OUTLIER_MIN_M``, ``OUTLIER_MIN_GRID``
    grid steps) go to ``removed`` (kind OTHER).  Also how far smoothing moved the rim's points."""
    S, Ns, res = smoothing.result()
    sig = MAD_TO_SIGMA * float(np.median(np.abs(res[kept])))
    outlier = kept & (np.abs(res) > max(OUTLIER_SIGMAS * sig, OUTLIER_MIN_M, OUTLIER_MIN_GRID * grid_m))
    keep2 = kept & ~outlier
    removed.append(part.Pp[outlier])
    kinds.append(np.full(int(outlier.sum()), OTHER, np.uint8))
    counts["removed_outliers"] = int(outlier.sum())
    rim_p = ball(part.ptree, part.G[rim], grid_m)
    rim_p = rim_p[keep2[rim_p]]
    rim_moved = np.linalg.norm(S[rim_p] - part.Pp[rim_p], axis=1)
    return _Smoothed(S, Ns, sig, keep2, rim_p, rim_moved)


def _hole_ring(part: _Part, keep2: np.ndarray, c: np.ndarray, rho: float, opts: RepairOptions) -> np.ndarray:
    """II-D-1: the kept points within rho + ring width of the hole centre c (3,) m (none for a hole
    wider than ``max_hole_m``); a sparse ring (under ``SPARSE_RING_POINTS``) is searched again wider."""
    fits = 2 * rho <= opts.max_hole_m
    ring = (np.asarray(part.ptree.query_ball_point(c, rho + opts.ring_m, return_sorted=False), np.int64)
            if fits else np.empty(0, np.int64))
    ring = ring[keep2[ring]]
    if 0 < len(ring) < SPARSE_RING_POINTS and fits:
        ring = np.asarray(part.ptree.query_ball_point(c, rho + SPARSE_RING_WIDTH_FACTOR * opts.ring_m,
                                                      return_sorted=False), np.int64)
        ring = ring[keep2[ring]]
    return ring


def _trim_joined_hole(patch, centre: np.ndarray, empty_m: float, used_m: float, grid_m: float) -> None:
    """A hole cut out of the rim's set: inside its mean boundary only its empty disc and the ring
    its removal deleted (r_i past boundary points up to 1.5 grid steps out), never the notch's
    mouth over the rim (the patch's dense samples are cut in place)."""
    dc = np.linalg.norm(patch.dense - centre, axis=1)
    inside = (((dc <= empty_m + used_m + JOINED_HOLE_MARGIN_GRID * grid_m) & ~patch.dense_outer)
              | patch.dense_removed | patch.dense_loose)
    for name in ("dense", "dense_normals", "dense_local", "dense_outer", "dense_removed", "dense_loose"):
        setattr(patch, name, getattr(patch, name)[inside])


def _fill_holes(part: _Part, sm: _Smoothed, hs, hole_bnd: list, owner: np.ndarray, used: np.ndarray,
                edges_p: np.ndarray, grid: _Grid, opts: RepairOptions) -> list:
    """II-D: one B-spline patch per hole (``holes.fit_patch``) on its ring of kept points, the
    removed points of its marker removal and the rim's edge points near it; normals turned to
    the boundary's side.  Returns the ``HolePatch`` list (dense samples, before II-E)."""
    Pp, keep2, spacing = part.Pp, sm.keep2, grid.spacing
    holes = hs.holes
    reach = opts.fill_reach_spacings * spacing
    deleted = members_by_label(owner, len(hole_bnd))            # removed points grouped by hole
    patches = []
    for h, b in enumerate(hole_bnd):
        joined = h >= len(holes) - hs.n_joined
        b = b[keep2[b]]
        if len(b) < MIN_HOLE_BOUNDARY_POINTS:
            continue
        c = Pp[b].mean(0)
        rho = float(np.linalg.norm(Pp[b] - c, axis=1).max())
        ring = _hole_ring(part, keep2, c, rho, opts)
        patch = fit_patch(h, Pp[ring], ring, Pp[b], spacing, opts.max_hole_m, opts.ring_m,
                          removed_p=Pp[deleted[h]], reach_m=reach, reach_loose_m=opts.fill_loose_reach_spacings * spacing,
                          max_voxel_m=opts.fill_max_voxel_spacings * spacing,
                          rim_p=edges_p[np.linalg.norm(edges_p - c, axis=1) < rho + opts.ring_m])
        if len(patch.dense) and joined:
            _trim_joined_hole(patch, hs.centres[h], hs.empties[h], used[h], grid.grid_m)
        if len(patch.dense):
            if np.einsum("ij,j->i", patch.dense_normals, sm.Ns[b].mean(0)).mean() < 0:
                patch.dense_normals = -patch.dense_normals
        patches.append(patch)
    return patches


def _peel_unsupported(fill_p: np.ndarray, fill_n: np.ndarray, scanned: np.ndarray, gap_max: np.ndarray,
                      r_sur: float, S_kept: np.ndarray, part: _Part, keep2: np.ndarray) -> np.ndarray:
    """(F,) bool: the fill points kept after peeling, for up to ``MAX_PEEL_ROUNDS`` rounds, the
    outer layer of those off the removed region (``~scanned``) that kept and fill points within
    r_sur (m) do not surround (an angular gap over ``gap_max`` (F,) rad).  After a round only the
    neighbours of what was peeled are tested again (only they can lose their support)."""
    from scipy.spatial import cKDTree
    n0 = len(fill_p)
    alive = np.ones(n0, bool)
    test = np.flatnonzero(~scanned)
    for _ in range(MAX_PEEL_ROUNDS):
        cur = np.flatnonzero(alive)
        pos = np.full(n0, -1, np.int64)
        pos[cur] = np.arange(len(cur))
        ok = surrounded(fill_p[cur], fill_n[cur], S_kept, part.ptree, keep2, k=SURROUND_K,
                        max_gap_rad=gap_max[test], radius_m=r_sur, which=pos[test])
        gone = test[~ok]
        if len(gone) == 0 or len(cur) - len(gone) < 2:
            break
        alive[gone] = False
        left = np.flatnonzero(alive)
        near = ball(cKDTree(fill_p[left]), fill_p[gone], r_sur)
        test = left[near]
        test = test[~scanned[test]]
        if len(test) == 0:
            break
    return alive


def _density(patches: list, part: _Part, sm: _Smoothed, grid: _Grid, opts: RepairOptions,
             counts: dict) -> tuple[np.ndarray, np.ndarray]:
    """II-E: each patch down-sampled to its ring's density (``holes.density_sync``), then the fill
    off the removed region peeled where it is not surrounded (``_peel_unsupported``).  Returns the
    fill points and normals (F,3)."""
    keep2, spacing = sm.keep2, grid.spacing
    S_kept = sm.S[np.flatnonzero(keep2)]

    def nearest_kept(p):
        d, i = part.ptree.query(p, k=8)
        return np.where(keep2[i], d, np.inf).min(1)

    for patch in patches:
        density_sync(patch, nearest_kept, spacing, max_voxel_m=opts.fill_max_voxel_spacings * spacing)
    fill_p = np.concatenate([p.points for p in patches] + [np.empty((0, 3))])
    fill_n = np.concatenate([p.normals for p in patches] + [np.empty((0, 3))])
    # over the removed region the fill restores scanned surface; elsewhere (inside a mean
    # boundary) a fill point must be surrounded by kept or filled points (not past the rim).
    # A sample of the loose band or an empty region (clipped at the rim's tangent line) is
    # dropped only when its neighbours leave a half plane open (LOOSE_GAP_MAX_DEG)
    scanned = np.concatenate([p.removed_region for p in patches] + [np.empty(0, bool)])
    loose = np.concatenate([p.loose_region for p in patches] + [np.empty(0, bool)])
    gap_max = np.where(loose, np.deg2rad(LOOSE_GAP_MAX_DEG), np.deg2rad(FILL_GAP_MAX_DEG))
    r_sur = SURROUND_RADIUS_SPACINGS * max(spacing, grid.grid_m)
    if (~scanned).any():
        n0 = len(fill_p)
        alive = _peel_unsupported(fill_p, fill_n, scanned, gap_max, r_sur, S_kept, part, keep2)
        fill_p, fill_n = fill_p[alive], fill_n[alive]
        counts["fill_dropped_outside"] = int(n0 - len(fill_p))
    return fill_p, fill_n


def repair(cloud: Cloud, opts: RepairOptions | None = None, progress: Progress | None = None) -> RepairResult:
    """Repair a raw scan (paper section II), in the stage order of the module docstring.

    cloud: input ``Cloud`` (N,3) metres, scan frame.  Returns ``RepairResult`` (see result.py).
    Raises ``InputError`` for empty / non-finite / too small / planar scans or when no cluster
    is left.
    """
    opts = opts or RepairOptions()
    clock = _Clock(progress or QUIET)
    P_in = _check_input(cloud)
    counts: dict[str, int] = {"input": len(P_in)}
    removed: list[np.ndarray] = []          # the removed points of each step, and their kinds
    kinds: list[np.ndarray] = []

    with clock.stage("voxel"):
        P = voxel_down_sample(P_in, opts.voxel_m) if opts.voxel_m > 0 else P_in
        counts["after_voxel"] = len(P)

    with clock.stage("neighbours"):
        grid = _neighbours(P, opts, clock)

    with clock.stage("segment"):
        part = _segment(P, grid, opts, clock, counts, removed, kinds)

    with clock.stage("boundary"):
        # the smoothing surface needs only the grid, its graph and normals: it is fitted and
        # the points projected on a worker thread while the boundary and the markers are found
        # (its large numpy loops run without the GIL)
        smoothing = clock.on_worker("smoothing", _smooth, part.Pp, part.cell_p, part.G, part.D, part.nb.valid,
                                    part.Ng, grid.grid_m)
        isb = max_angle_boundary(part.D, part.nb.dist, part.Ng, np.deg2rad(opts.boundary_angle_deg), grid.radius)
        sets = boundary_sets(part.G, isb, max(opts.cluster_m, BOUNDARY_SET_MIN_GRID * grid.grid_m))
        hs = classify_sets(part.G, part.Ng, part.D, part.nb, isb, sets, grid.grid_m, opts.max_hole_m)
        edges_p = np.concatenate([part.G[hs.rim], hs.edge_points])       # the fill's clipping lines

    with clock.stage("markers"):
        radii = dynamic_radii(np.array([len(s) for s in hs.holes]), opts.marker_k_m, opts.marker_min_m,
                              opts.marker_max_m)
        owner, used, hole_bnd = remove_marker_damage(part.Pp, part.ptree, part.G, hs.holes, radii, hs.centres,
                                                     hs.empties, hs.edge_points, grid.grid_m,
                                                     n_regular=len(hs.holes) - hs.n_joined, rim_pts=part.G[hs.rim])
        kept = owner < 0
        removed.append(part.Pp[~kept])
        kinds.append(np.full(int((~kept).sum()), MARKER, np.uint8))
        counts["removed_markers"] = int((~kept).sum())

    with clock.stage("smooth"):
        sm = _smooth_and_drop_outliers(smoothing, part, kept, hs.rim, grid.grid_m, counts, removed, kinds)

    with clock.stage("holes"):
        patches = _fill_holes(part, sm, hs, hole_bnd, owner, used, edges_p, grid, opts)

    with clock.stage("density"):
        fill_p, fill_n = _density(patches, part, sm, grid, opts, counts)

    kept_idx = np.flatnonzero(sm.keep2)
    out_p = np.concatenate([sm.S[kept_idx], fill_p])
    out_n = np.concatenate([sm.Ns[kept_idx], fill_n])
    counts.update({"output": len(out_p), "filled": len(fill_p), "grid_points": len(part.G)})
    summary = _summary(grid, part, hs, sets, sm, patches, used, counts, clock)
    return RepairResult(cloud=Cloud(out_p, out_n, cloud.frame), filled=Cloud(fill_p, fill_n, cloud.frame),
                        removed=Cloud(np.concatenate(removed), None, cloud.frame), removed_kind=np.concatenate(kinds),
                        summary=summary)


def _summary(grid: _Grid, part: _Part, hs, sets: list, sm: _Smoothed, patches: list, used: np.ndarray,
             counts: dict, clock: _Clock) -> dict:
    """report.json ``repair`` (lengths in mm)."""
    filled = [p for p in patches if p.status == "filled" and len(p.points)]
    skipped = [p for p in patches if p.status != "filled"]
    rim_moved = sm.rim_moved
    return {
        "units": "mm",
        "spacing_mm": grid.spacing / MM,
        "grid_mm": grid.grid_m / MM,
        "cluster_threshold_mm": part.thr / MM,
        "support_plane": part.plane_info,
        "segmentation": part.seg_info,
        "points": counts,
        "removed_per_stage": {"segment": counts["removed_segment"], "markers": counts["removed_markers"],
                              "outliers": counts["removed_outliers"]},
        "rim": {"grid_points": int(len(hs.rim)), "boundary_sets": len(sets), "edge_sets": hs.n_edges,
                "holes_joined_to_rim": hs.n_joined, "points": int(len(sm.rim_p)),
                "smoothing_move_max_mm": float(rim_moved.max() / MM) if len(rim_moved) else 0.0,
                "smoothing_move_mean_mm": float(rim_moved.mean() / MM) if len(rim_moved) else 0.0},
        "holes": {"found": len(hs.holes), "filled": len(filled), "skipped": len(skipped),
                  "filled_sizes_mm": [round(p.diameter_m / MM, 2) for p in filled],
                  "skipped_sizes_mm": [round(p.diameter_m / MM, 2) for p in skipped],
                  "removal_radius_mm": [round(float(r) / MM, 3) for r in used],
                  "list": [p.summary() for p in patches]},
        "noise_sigma_mm": sm.sig / MM,
        # stage wall times on the calling thread; the work done meanwhile on the worker thread
        # (its wall time, overlapping those stages) is listed apart
        "times_s": dict(clock.times, total=time.perf_counter() - clock.t0),
        "worker_times_s": dict(clock.worker_times),
    }
