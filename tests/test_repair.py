"""Tests of the scan repair stage (paper section II) on small synthetic scans with exact truth."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from helmetcam.errors import InputError
from helmetcam.types import Cloud

MM = 1e-3


@pytest.fixture(scope="module")
def repaired(small_hemisphere_scan):
    from helmetcam.repair import repair
    scan = small_hemisphere_scan
    return scan, repair(Cloud(scan.points_m))


def test_filled_points_lie_on_the_true_surface(repaired):
    scan, res = repaired
    assert len(res.filled) > 100
    d = scan.surface.distance(res.filled.points_m)
    assert d.mean() < 0.02 * MM
    assert np.percentile(d, 99) < 0.06 * MM


def test_every_marker_hole_is_filled(repaired):
    scan, res = repaired
    holes = [h for h in res.summary["holes"]["list"] if h["status"] == "filled"]
    centres = np.array([h["centre_mm"] for h in holes]) * MM
    found = []
    for m in scan.truth["markers"]:
        c = np.array(m["centre_mm"]) * MM
        found.append(np.linalg.norm(centres - c, axis=1).min() < m["radius_mm"] * MM + 4 * MM)
        if not m["near_rim"]:      # markers away from the rim: every one is found
            assert found[-1], m
    # markers 3.5-7 mm from the rim in this sparse 60k-point scan: most are found (bench: all, at 200k)
    assert np.mean(found) >= 0.85
    # the sticker's own area is covered: every true-surface point under it has an output point near
    from scipy.spatial import cKDTree
    tree = cKDTree(res.cloud.points_m)
    rng = np.random.default_rng(0)
    probes, _, _, _ = scan.surface.sample(100_000, rng)
    for m, ok in zip(scan.truth["markers"], found):
        if not ok:
            continue
        c = np.array(m["centre_mm"]) * MM
        pr = probes[np.linalg.norm(probes - c, axis=1) < m["radius_mm"] * MM]
        if len(pr):   # no gap over ~2 spacings (0.55 mm here); near the sparse rim a little more
            assert tree.query(pr)[0].max() < (2.0 if m["near_rim"] else 1.2) * MM


def test_clutter_is_gone_and_output_is_smooth(repaired):
    scan, res = repaired
    d = scan.surface.distance(res.cloud.points_m)
    assert d.max() < 1.0 * MM                      # no bracket, table or outlier left
    assert np.sqrt(np.mean(d ** 2)) < 0.6 * scan.truth["noise_mm"] * MM
    # the raised marker edges are removed: the removed layer holds marker damage
    assert (res.removed_kind == 1).sum() > 0
    assert len(res.removed) + len(res.cloud) - len(res.filled) == len(scan.points_m)


def test_rim_is_not_moved_or_filled_over(repaired):
    scan, res = repaired
    from scipy.spatial import cKDTree
    rim = scan.surface.rim_points(1000)
    part_in = scan.points_m[scan.labels <= 1]
    recession = cKDTree(res.cloud.points_m).query(rim)[0] - cKDTree(part_in).query(rim)[0]
    assert np.percentile(recession, 95) < 0.2 * MM
    _, _, dist, _, on_rim = scan.surface.closest(res.filled.points_m)
    assert not (on_rim & (dist > 0.1 * MM)).any()


def test_result_contract(repaired):
    _, res = repaired
    assert res.removed_kind.dtype == np.uint8 and len(res.removed_kind) == len(res.removed)
    cols = res.removed_colors()
    assert cols.shape == (len(res.removed), 3) and cols.dtype == np.uint8
    assert res.cloud.normals is not None and np.allclose(np.linalg.norm(res.cloud.normals, axis=1), 1, atol=1e-6)
    s = res.summary
    json.dumps(s)                                  # JSON-able
    assert s["units"] == "mm"
    for k in ("segment", "boundary", "markers", "smooth", "holes", "density"):
        assert k in s["times_s"]
    # the work of the worker thread is timed apart (it overlaps the stages above)
    assert set(s["worker_times_s"]) == {"point_tree", "offsets_normals", "smoothing"}
    assert all(0 < t < s["times_s"]["total"] for t in s["worker_times_s"].values())
    assert s["holes"]["found"] >= s["holes"]["filled"] > 0


def test_worker_thread_does_not_change_the_result(repaired, monkeypatch):
    # the worker thread's pieces (point tree, normals, smoothing) give the same output as
    # when they run in turn on the calling thread
    from concurrent.futures import Future
    from helmetcam.repair import core, repair
    scan, res = repaired

    class InTurn:
        def submit(self, fn, *args, **kw):
            f = Future()
            f.set_result(fn(*args, **kw))
            return f

    monkeypatch.setattr(core, "_worker", lambda: InTurn())
    res2 = repair(Cloud(scan.points_m))
    assert np.array_equal(res.cloud.points_m, res2.cloud.points_m)
    assert np.array_equal(res.filled.points_m, res2.filled.points_m)
    assert np.array_equal(res.removed_kind, res2.removed_kind)


def test_dynamic_radius_follows_eq1():
    from helmetcam.repair.markers import dynamic_radii
    r = dynamic_radii(np.array([10, 20, 40]), k_m=2 * MM, r_min_m=0.0, r_max_m=1.0)
    mean = np.mean([10, 20, 40])
    assert np.allclose(r, 2 * MM * mean / np.array([10, 20, 40]))
    assert np.allclose(dynamic_radii(np.array([1, 1000]), 2 * MM, 1.5 * MM, 3 * MM), [3 * MM, 1.5 * MM])


def test_max_angle_boundary_finds_the_edge_of_a_disc():
    from helmetcam.repair.boundary import max_angle_boundary, neighbour_offsets, pca_normals
    from helmetcam.repair.graph import Neighbours
    g = np.arange(-20, 21) * MM
    x, y = np.meshgrid(g, g)
    P = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    P = P[np.hypot(P[:, 0], P[:, 1]) <= 20 * MM]
    P[:, 2] = 1e-3 * (P[:, 0] ** 2)                # slightly curved, not planar
    nb, order = Neighbours.build(P, 16, 3 * MM)
    P = P[order]
    D = neighbour_offsets(P, nb)
    n = pca_normals(P, D, nb.valid)
    isb = max_angle_boundary(D, nb.dist, n, np.deg2rad(90), 3 * MM)
    r = np.hypot(P[:, 0], P[:, 1])
    assert isb[r > 19.5 * MM].mean() > 0.9
    assert not isb[r < 17 * MM].any()


def test_pca_normals_are_the_smallest_eigenvectors_of_the_neighbour_covariance():
    from helmetcam.repair.boundary import pca_normals, smallest_eigenvector
    rng = np.random.default_rng(11)
    # random symmetric 3x3 matrices, positive semi-definite, some rank-deficient
    X = rng.standard_normal((500, 6, 3))
    X[:100, :, 2] = 0.3 * X[:100, :, 0]                      # rank 2 (a flat neighbourhood)
    C = np.einsum("nki,nkj->nij", X, X)
    v = smallest_eigenvector(C[:, 0, 0], C[:, 1, 1], C[:, 2, 2], C[:, 0, 1], C[:, 1, 2], C[:, 0, 2])
    w, V = np.linalg.eigh(C)
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0)
    assert np.abs(np.einsum("ni,ni->n", v, V[:, :, 0])).min() > 1 - 1e-8
    # pca_normals: offsets with missing neighbours (zero offsets, masked) give the same normals
    # as the covariance of the valid neighbours alone
    k = 10
    D = rng.standard_normal((200, k, 3)).astype(np.float32) * np.array([1.0, 0.7, 0.05], np.float32) * MM
    valid = rng.random((200, k)) < 0.8
    valid[:, 0] = True
    D[~valid] = 0.0
    P = rng.standard_normal((200, 3))
    n = pca_normals(P, D, valid)
    for i in range(0, 200, 17):
        d = D[i][valid[i]].astype(np.float64)
        ref = np.linalg.eigh(np.cov(d.T, bias=True))[1][:, 0]
        assert abs(n[i] @ ref) > 1 - 1e-6


def test_local_quadratic_fits_are_the_weighted_least_squares_solution():
    from helmetcam.repair.boundary import tangent_basis
    from helmetcam.repair.smooth import fit_local_quadratics, project
    rng = np.random.default_rng(12)
    G, k, sigma = 300, 16, 1.0 * MM
    C = rng.standard_normal((G, 3))
    n = rng.standard_normal((G, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    e1, e2 = tangent_basis(n)
    # neighbours on a quadratic height field over each point's tangent plane, with noise
    xy = rng.uniform(-2.5, 2.5, (G, k, 2)) * MM
    xy[:, 0] = 0.0
    q = rng.standard_normal((G, 6)) * [0.01, 0.02, 0.02, 2.0, 1.0, 3.0]
    x, y = xy[..., 0], xy[..., 1]
    z = (q[:, :1] * MM + q[:, 1:2] * x + q[:, 2:3] * y + q[:, 3:4] * x * x + q[:, 4:5] * x * y + q[:, 5:6] * y * y
         + rng.normal(0, 0.01 * MM, (G, k)))
    D = (x[..., None] * e1[:, None] + y[..., None] * e2[:, None] + z[..., None] * n[:, None]).astype(np.float32)
    valid = rng.random((G, k)) < 0.9
    valid[:, 0] = True
    valid[:20, 5:] = False                                     # too few for a quadratic: a plane
    fits = fit_local_quadratics(C, D, valid, n, sigma_m=sigma)
    s = fits.scale_m
    for i in range(0, G, 7):
        m = valid[i]
        L = D[i][m].astype(np.float64) @ np.column_stack([e1[i], e2[i], n[i]])
        w = np.exp(-(L[:, 0] ** 2 + L[:, 1] ** 2) / (2 * sigma ** 2))
        if m.sum() >= 7:
            u, v = L[:, 0] / s, L[:, 1] / s
            B = np.column_stack([np.ones_like(u), u, v, u * u, u * v, v * v])
            ref = np.linalg.solve(B.T @ (w[:, None] * B) + 1e-6 * np.eye(6), B.T @ (w * L[:, 2]))
            assert np.allclose(fits.coef[i], ref, rtol=1e-3, atol=1e-4 * MM)
        else:
            assert np.allclose(fits.coef[i, 1:], 0.0)
            assert np.isclose(fits.coef[i, 0], (w * L[:, 2]).sum() / w.sum(), rtol=1e-4, atol=1e-9)
    # a point in a cell moves along the cell's normal only, onto its fit
    p = C[:5] + 0.4 * MM * e1[:5] - 0.3 * MM * e2[:5] + 0.2 * MM * n[:5]
    S, N, res = project(p, np.arange(5), fits)
    assert np.allclose(np.cross(S - p, n[:5]), 0.0, atol=1e-12)
    assert np.allclose(np.linalg.norm(N, axis=1), 1.0)


def test_empty_region_contains_is_the_union_of_its_circles():
    from helmetcam.repair.holes import EmptyRegion
    rng = np.random.default_rng(13)
    reg = EmptyRegion(rng.uniform(-5, 5, (600, 2)) * MM, rng.uniform(0.1, 0.6, 600) * MM)   # several chunks
    xy = rng.uniform(-6, 6, (3000, 2)) * MM
    brute = (np.hypot(xy[:, None, 0] - reg.centres_xy[:, 0], xy[:, None, 1] - reg.centres_xy[:, 1])
             <= reg.radii_m).any(1)
    assert brute.any() and not brute.all()
    assert np.array_equal(reg.contains(xy), brute)
    assert np.array_equal(reg.contains(xy, direct_max=0), brute)        # the KD-tree path


def test_graph_unique_is_numpys_unique():
    from helmetcam.repair.graph import unique
    rng = np.random.default_rng(3)
    for a in (rng.integers(0, 50, 1000), rng.integers(-5, 5, 7), np.zeros(0, np.int64), np.array([4])):
        assert np.array_equal(unique(a), np.unique(a))


def test_hole_patch_reproduces_a_sphere():
    from helmetcam.repair.holes import fit_patch
    rng = np.random.default_rng(2)
    R = 0.1
    # a spherical cap ring (3 points / mm^2) around an empty disc of radius 6 mm, 0.03 mm noise
    xy = rng.uniform(-12 * MM, 12 * MM, (1800, 2))
    rr = np.hypot(xy[:, 0], xy[:, 1])
    xy = xy[(rr > 6 * MM) & (rr < 11 * MM)]
    v = np.column_stack([xy, np.sqrt(R ** 2 - (xy ** 2).sum(1))]) / R
    ring = R * v + rng.normal(0, 0.03 * MM, (len(v), 1)) * v
    bnd = ring[np.hypot(ring[:, 0], ring[:, 1]) < 6.6 * MM]
    patch = fit_patch(0, ring, np.arange(len(ring)), bnd, 0.3 * MM, 30 * MM, 5 * MM)
    assert patch.status == "filled" and len(patch.dense) > 100
    d = np.abs(np.linalg.norm(patch.dense, axis=1) - R)
    assert d.mean() < 0.01 * MM and d.max() < 0.05 * MM
    assert np.hypot(patch.dense[:, 0], patch.dense[:, 1]).max() < 7 * MM


def test_hole_patch_covers_exactly_the_removed_region():
    from helmetcam.repair.holes import fit_patch
    rng = np.random.default_rng(3)
    R = 0.1

    def on_sphere(xy):
        v = np.column_stack([xy, np.sqrt(R ** 2 - (xy ** 2).sum(1))]) / R
        return R * v

    # an empty disc (r < 6 mm); the marker removal deleted a lobe reaching out to 9.5 mm around
    # angle 0 (past the hole's mean boundary, which runs at about 6.3 mm); kept points elsewhere
    xy = rng.uniform(-12 * MM, 12 * MM, (6000, 2))
    rr, aa = np.hypot(xy[:, 0], xy[:, 1]), np.arctan2(xy[:, 1], xy[:, 0])
    lobe = (rr > 6 * MM) & (rr < 9.5 * MM) & (np.abs(aa) < np.deg2rad(30))
    kept = (rr > 6 * MM) & (rr < 11 * MM) & ~lobe
    ring, removed = on_sphere(xy[kept]), on_sphere(xy[lobe])
    bnd = ring[np.hypot(ring[:, 0], ring[:, 1]) < 6.6 * MM]
    spacing = 0.3 * MM
    patch = fit_patch(0, ring, np.arange(len(ring)), bnd, spacing, 30 * MM, 5 * MM,
                      removed_p=removed, reach_m=1.5 * spacing)
    assert patch.status == "filled"
    d_xy = np.hypot(patch.dense[:, 0], patch.dense[:, 1])
    a_xy = np.arctan2(patch.dense[:, 1], patch.dense[:, 0])
    # the lobe is sampled out to its end ...
    tip = np.array([[8.8 * MM * np.cos(a), 8.8 * MM * np.sin(a)] for a in np.deg2rad([-20, 0, 20])])
    dist_tip = np.hypot(patch.dense[:, None, 0] - tip[None, :, 0], patch.dense[:, None, 1] - tip[None, :, 1])
    assert dist_tip.min(0).max() < 0.3 * MM
    assert patch.dense_removed[(d_xy > 7 * MM)].all() and patch.dense_outer[d_xy > 7 * MM].all()
    # ... and nothing is sampled past the mean boundary outside the lobe
    assert not ((d_xy > 7 * MM) & (np.abs(a_xy) > np.deg2rad(40))).any()
    assert d_xy.max() < 9.5 * MM + 2 * spacing
    # on the sphere
    assert np.abs(np.linalg.norm(patch.dense, axis=1) - R).max() < 0.05 * MM
    # the loose band: from 1.5 to 2 spacings of a removed point, flagged, nowhere else past the lobe
    wide = fit_patch(0, ring, np.arange(len(ring)), bnd, spacing, 30 * MM, 5 * MM,
                     removed_p=removed, reach_m=1.5 * spacing, reach_loose_m=2.0 * spacing)
    from scipy.spatial import cKDTree
    d_rm = cKDTree(removed[:, :2]).query(wide.dense[:, :2])[0]
    band = wide.dense_loose & (np.hypot(wide.dense[:, 0], wide.dense[:, 1]) > 7 * MM)
    assert band.any() and (d_rm[band] > 1.4 * spacing).all() and (d_rm[band] < 2.1 * spacing).all()
    assert not wide.dense_loose[wide.dense_removed].any()


def test_empty_region_covers_an_offcentre_sticker_and_stops_at_the_rim():
    from helmetcam.repair.holes import empty_region
    rng = np.random.default_rng(5)
    # a part below the rim y = 6 mm, 2 points / mm^2, with an empty sticker disc of 3 mm at 0
    xy = rng.uniform(-15 * MM, 15 * MM, (2000, 2))
    xy = xy[(xy[:, 1] < 6 * MM) & (np.hypot(xy[:, 0], xy[:, 1]) > 3 * MM)]
    # the search starts 1.5 mm off the sticker (a mean boundary merged with the rim's)
    reg = empty_region(xy, np.array([1.2, 0.9]) * MM, 5 * MM, 0.2 * MM, min_radius_m=0.8 * MM)
    assert reg is not None
    a = np.deg2rad(np.arange(0, 360, 30))
    disc = np.vstack([[0.0, 0.0], 2.6 * MM * np.column_stack([np.cos(a), np.sin(a)])])
    assert reg.contains(disc).all()
    # the scanner's small gaps, the rim and the free space past it are not in the region
    gx, gy = np.meshgrid(np.linspace(-15, 15, 121) * MM, np.linspace(-15, 15, 121) * MM)
    g = np.column_stack([gx.ravel(), gy.ravel()])
    inside = reg.contains(g)
    assert not inside[g[:, 1] > 5 * MM].any()
    assert np.hypot(g[inside, 0], g[inside, 1]).max() < 3.2 * MM


def test_empty_region_keeps_the_surrounded_circles_near_the_largest():
    from scipy.spatial import cKDTree
    from helmetcam.repair.holes import empty_region
    rng = np.random.default_rng(7)
    for trial in range(6):
        # a ring around an empty disc, part of it cut open (a rim): its definition checked on
        # every candidate (the surround test on all of them)
        xy = rng.uniform(-12 * MM, 12 * MM, (1500, 2))
        r = np.hypot(xy[:, 0], xy[:, 1])
        xy = xy[(r > rng.uniform(2, 5) * MM) & (xy[:, 1] < rng.uniform(3, 12) * MM)]
        around, search, step, r_min = np.array([0.5, -0.3]) * MM, 6 * MM, 0.3 * MM, 0.8 * MM
        reg = empty_region(xy, around, search, step, min_radius_m=r_min)
        n = int(np.ceil(search / step))
        ax = np.arange(-n, n + 1) * step
        off = np.stack(np.meshgrid(ax, ax), -1).reshape(-1, 2)
        cand = around + off[np.hypot(off[:, 0], off[:, 1]) <= search]
        tree = cKDTree(xy)
        e = tree.query(cand, k=1)[0]
        qv = xy[tree.query(cand, k=16)[1]] - cand[:, None]
        ang = np.sort(np.arctan2(qv[..., 1], qv[..., 0]), 1)
        gap = np.maximum(np.diff(ang, axis=1).max(1), 2 * np.pi - (ang[:, -1] - ang[:, 0]))
        ok = (gap < np.deg2rad(120)) & (e >= r_min)
        if not ok.any():
            assert reg is None
            continue
        big = ok & (e >= max(0.75 * e[ok].max(), r_min))
        assert reg is not None and np.array_equal(reg.centres_xy, cand[big]) and np.array_equal(reg.radii_m, e[big])


def test_clip_by_rim_keeps_the_part_side_of_a_straight_rim_only():
    from helmetcam.repair.holes import clip_by_rim
    rng = np.random.default_rng(6)
    t = rng.uniform(-8 * MM, 8 * MM, 40)
    rim = np.column_stack([t, 5 * MM + 0.05 * MM * rng.standard_normal(40)])
    q = np.array([[0.0, 0.0], [3 * MM, 4.6 * MM], [0.0, 5.4 * MM], [-6 * MM, 7 * MM]])
    assert clip_by_rim(q, np.zeros(2), rim).tolist() == [True, True, False, False]
    # edges all round the hole are not one rim: no clipping
    a = rng.uniform(0, 2 * np.pi, 40)
    ring = 6 * MM * np.column_stack([np.cos(a), np.sin(a)])
    assert clip_by_rim(q, np.zeros(2), ring).all()


def test_sparse_skirt_is_reattached_but_offset_points_are_not():
    from helmetcam.repair.segment import attach_sparse
    # a dense cylinder wall (R 100 mm) down to z = 0, then a sparse skirt strip continuing it
    # (points 4 mm apart, beyond the 2.7 mm threshold), a point 3 mm off the surface (a
    # bracket or an outlier) and a point far beyond the skirt
    R = 0.1
    th, z = np.meshgrid(np.linspace(0, 0.3, 60), np.arange(0, 30) * MM)
    dense = np.column_stack([R * np.cos(th.ravel()), R * np.sin(th.ravel()), z.ravel()])
    ts = np.linspace(0.05, 0.25, 6)
    skirt = np.column_stack([R * np.cos(ts), R * np.sin(ts), np.full(6, -4 * MM)])
    skirt2 = skirt.copy()
    skirt2[:, 2] = -8 * MM
    off = np.array([[(R + 3 * MM) * np.cos(0.15), (R + 3 * MM) * np.sin(0.15), -4 * MM]])
    far = np.array([[R * np.cos(0.15), R * np.sin(0.15), -30 * MM]])
    G = np.concatenate([dense, skirt, skirt2, off, far])
    n = np.column_stack([np.cos(np.r_[th.ravel(), ts, ts, 0.15, 0.15]),
                         np.sin(np.r_[th.ravel(), ts, ts, 0.15, 0.15]), np.zeros(len(G))])
    part = np.zeros(len(G), bool)
    part[: len(dense)] = True
    part2, count, _ = attach_sparse(G, n, part, ~part, threshold_m=2.7 * MM)
    i0 = len(dense)
    assert part2[i0:i0 + 12].all() and count == 12        # both skirt rows, the second via the first
    assert not part2[-2] and not part2[-1]                 # off the surface / too far: stay out


@pytest.mark.parametrize("make, what", [
    (lambda: np.empty((0, 3)), "no points"),
    (lambda: np.full((500, 3), np.nan), "NaN"),
    (lambda: np.random.default_rng(0).random((50, 3)), "only 50 points"),
    (lambda: np.column_stack([np.random.default_rng(0).random((2000, 2)) * 0.1, np.zeros(2000)]), "one plane"),
])
def test_bad_input_raises_one_line_input_error(make, what):
    from helmetcam.repair import repair
    with pytest.raises(InputError) as ei:
        repair(Cloud(make()))
    msg = str(ei.value)
    assert what in msg and "\n" not in msg


def test_no_cluster_left_is_an_input_error():
    from helmetcam.repair import repair
    rng = np.random.default_rng(0)
    # 600 tiny clumps of 5 points, 10 cm apart in 3-D: no cluster of a part's size anywhere
    g = np.stack(np.meshgrid(np.arange(10), np.arange(10), np.arange(6), indexing="ij"), -1).reshape(-1, 3) * 0.1
    P = (g[:, None, :] + rng.normal(0, 0.2 * MM, (len(g), 5, 3))).reshape(-1, 3)
    with pytest.raises(InputError, match="cluster|segmentation") as ei:
        repair(Cloud(P))
    assert "\n" not in str(ei.value)


def test_real_scan_keeps_the_part_and_drops_the_table(shared_dir):
    from helmetcam.io import load_scan
    from helmetcam.repair import repair
    p = shared_dir / "data" / "real" / "dac_scan.ply"
    if not p.is_file():
        pytest.skip("dac_scan.ply is not in shared/data/real")
    loaded = load_scan(p, units="auto")
    assert loaded.units == "m"
    res = repair(loaded.cloud)
    s = res.summary
    assert s["support_plane"]["found"]
    nrm = np.array(s["support_plane"]["normal"])
    h_in = loaded.cloud.points_m @ nrm
    h_out = res.cloud.points_m @ nrm
    table = np.percentile(h_in, 1)
    assert h_out.min() > table + 0.5 * s["support_plane"]["band_mm"] * MM   # the table plane is gone
    assert len(res.cloud) > 0.5 * len(loaded.cloud)                          # the part is kept
    ext = res.cloud.points_m.max(0) - res.cloud.points_m.min(0)
    assert ext.max() > 0.6                                                   # the whole 0.73 m part


@pytest.mark.slow
def test_cli_repair_end_to_end(tmp_path, repo_dir):
    out = tmp_path / "rep"
    r = subprocess.run([sys.executable, "-m", "helmetcam.cli", "repair", str(repo_dir / "samples" / "demo_helmet.ply"),
                        "-o", str(out), "-q"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rep = json.loads((out / "report.json").read_text())
    assert rep["repair"]["holes"]["filled"] > 0
    from helmetcam.io import read_cloud_ply
    from helmetcam.synth import load_truth
    _, ts = load_truth(repo_dir / "samples" / "demo_helmet.ply")
    fill = read_cloud_ply(out / "hole_fill.ply")
    assert ts.distance(fill.points_m).mean() < 0.04 * MM
    bad = tmp_path / "empty.ply"
    bad.write_bytes(b"")
    r = subprocess.run([sys.executable, "-m", "helmetcam.cli", "repair", str(bad), "-o", str(tmp_path / "x")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and not (tmp_path / "x").exists()


def _table_plates(Q, n_t, table_m):
    """Flat vertical plates among points Q (N,3) m standing on the table (n_t . x = table_m).

    Independent of the repair code: Open3D normals, repeated RANSAC on the steep points and
    DBSCAN of each plane's inliers.  A plate is a connected inlier set that starts within 20 mm
    of the table, rises >= 60 mm, covers >= 2000 mm^2 and half its in-plane box, and makes up
    >= 40 % of its steep region (a part's flange is flat only locally and continues as a wall).
    Returns a list of (rise_mm, area_mm2) per plate.
    """
    import open3d as o3d
    o3d.utility.random.seed(0)
    Q = np.array(Q, np.float64)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(Q))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=6 * MM, max_nn=30))
    h = Q @ n_t - table_m
    steep = np.flatnonzero((np.abs(np.asarray(pc.normals) @ n_t) < 0.15) & (h < 0.2))
    region = np.full(len(Q), -1)
    region[steep] = pc.select_by_index(steep.tolist()).cluster_dbscan(eps=6 * MM, min_points=3)
    size = np.bincount(region[region >= 0])
    plates, left = [], steep
    for _ in range(12):
        if len(left) < 50:
            break
        plane, inl = pc.select_by_index(left.tolist()).segment_plane(1.5 * MM, 3, 500)
        inl = left[np.asarray(inl)]
        left = np.setdiff1d(left, inl)
        n = np.asarray(plane[:3]) / np.linalg.norm(plane[:3])
        if abs(n @ n_t) > 0.15:
            continue
        u = np.cross(n, n_t)
        u /= np.linalg.norm(u)
        lab = np.asarray(pc.select_by_index(inl.tolist()).cluster_dbscan(eps=6 * MM, min_points=3))
        for c in range(lab.max() + 1):
            m = inl[lab == c]
            if len(m) < 30 or h[m].min() > 20 * MM or np.ptp(h[m]) < 60 * MM or (region[m] < 0).all():
                continue
            a, z = Q[m] @ u, h[m]
            area = len(np.unique(np.floor(np.stack([a, z], 1) / (5 * MM)).astype(int), axis=0)) * 25.0
            share = len(m) / size[np.bincount(region[m][region[m] >= 0]).argmax()]
            if area >= 2000 and area >= 0.5 * np.ptp(a) * np.ptp(z) / MM ** 2 and share >= 0.4:
                plates.append((np.ptp(z) / MM, area))
    return plates


def test_real_scan_drops_the_fixture_plate(shared_dir):
    from helmetcam.io import load_scan
    from helmetcam.repair import repair
    p = shared_dir / "data" / "real" / "dac_scan.ply"
    if not p.is_file():
        pytest.skip("dac_scan.ply is not in shared/data/real")
    P = load_scan(p, units="m").cloud.points_m
    res = repair(load_scan(p, units="m").cloud)
    s = res.summary
    n_t = np.array(s["support_plane"]["normal"])
    table = np.percentile(P @ n_t, 1)
    above = P[P @ n_t > table + s["support_plane"]["band_mm"] * MM]
    assert len(_table_plates(above, n_t, table)) >= 1            # the scan has plates standing on the table
    assert _table_plates(res.cloud.points_m, n_t, table) == []   # the kept part has none
    seg = s["segmentation"]
    assert seg["fixture_plates"] >= 1 and 300 < seg["fixture_points"] < 0.05 * len(P)
    # the part loses nothing but the plate: every point kept without the plate step is near the
    # output unless it lies in the plate's box (seen in the scan: x < 1.33 m, -60 < y < -25 mm,
    # below the part's shelf at z ~ 75 mm)
    from scipy.spatial import cKDTree
    from helmetcam.repair import RepairOptions
    before = repair(load_scan(p, units="m").cloud, RepairOptions(remove_fixture_plates=False)).cloud.points_m
    d, _ = cKDTree(res.cloud.points_m).query(before)
    lost = before[d > 5 * MM]
    assert len(lost) > 300
    in_box = (lost[:, 0] < 1.33) & (lost[:, 1] > -0.06) & (lost[:, 1] < -0.025) & (lost[:, 2] < 0.065)
    assert in_box.all(), lost[~in_box][:5]


def test_members_by_label_groups_every_labelled_entry_once():
    from helmetcam.repair.graph import members_by_label
    lab = np.array([2, -1, 0, 2, 2, 0, -1, 3])
    groups = members_by_label(lab, 4)
    assert [g.tolist() for g in groups] == [[2, 5], [], [0, 3, 4], [7]]
