"""Paper II-D and II-E: B-spline hole patches and the density sync.

For each hole (its boundary points after marker removal):

1. the ring S_h: the kept points within (hole radius + ring width) of the hole centre, from the
   shared KD-tree (II-D-1);
2. a local frame by PCA of the ring; in it the ring is a height field z(x, y);
3. a cubic B-spline surface p(u, v) = sum P_ij F_i,3(u) F_j,3(v) (eqs. 2-6) fitted to the ring by
   least squares (``scipy.interpolate.LSQBivariateSpline``, no interior knots over the empty
   hole, so the fit stays well posed), refitted once without the residual outliers;
4. the hole's mean boundary: a closed cubic B-spline curve P(t) (eq. 7, ``splprep`` periodic)
   through the boundary points in the PCA plane, ordered by angle around their centroid;
5. the patch sampled on a dense grid, the samples inside the mean boundary kept (II-D-3), and
   past it the samples over the region the marker removal deleted (the removed strip reaches
   past the mean boundary, which runs through the kept points next to it); "loose" samples
   too: the hole's empty region (circles free of ring points, which find a sticker whose
   boundary merged with the rim's) and a band just past the removed strip, both clipped at
   the rim's tangent line and later kept only where a loose surround test passes;
6. density sync (II-E): the dense samples voxel down-sampled so the filled region has the point
   density of the ring around it; samples on top of kept points are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .boundary import largest_angular_gap, tangent_basis

# ---- thresholds (lengths in metres; "_SPACINGS" factors multiply the median point spacing)
# mean boundary (eq. 7)
BOUNDARY_BIN_POINTS = 3            # boundary points per angular bin ...
MIN_BINS, MAX_BINS = 12, 90        # ... with 12 to 90 bins
MIN_SPLINE_BINS = 6                # fewer occupied bins: the binned polygon itself, no spline
CURVE_OVERSAMPLE = 4               # the closed spline is evaluated at 4x the output angles
# empty region
EMPTY_SURROUND_K = 16              # a circle centre must be surrounded by its 16 nearest ring points ...
EMPTY_SURROUND_GAP_DEG = 120.0     # ... leaving no angular gap over 120 deg
EMPTY_SEARCH_STEP_MIN_M = 0.3e-3   # candidate centres at least 0.3 mm apart (else one spacing)
EMPTY_MIN_RADIUS_SPACINGS = 2.0    # an empty circle is at least 2 spacings in radius
# rim clipping
MIN_RIM_POINTS = 3                 # fewer rim points near a hole: no clipping
RIM_LINE_MAX_SPREAD = 0.2          # rim points spread across their line over 0.2 of along it: no line
RIM_CLEAR_SPACINGS = 4.0           # rim points within max(4 spacings, ...
RIM_CLEAR_MIN_M = 1.5e-3           # ... 1.5 mm) of the empty disc are the sticker's, not the rim's
# patch fit (II-D)
MIN_RING_POINTS = 40               # fewer ring points: the hole is not patched
MIN_BOUNDARY_POINTS = 6            # fewer boundary points: the hole is not patched
SPLINE_DEGREE = 3                  # the patch: bicubic (eqs. 2-6)
CHECK_DEGREE = 2                   # the biquadratic fit that checks the cubic's extrapolation
FIT_ROUNDS = 3                     # at most 3 fits, each without the previous one's outliers
MAD_TO_SIGMA = 1.4826              # median absolute deviation -> standard deviation (normal noise)
FIT_INLIER_SIGMAS = 3.0            # a ring point within 3 sigma ...
FIT_INLIER_MIN_M = 1e-6            # ... (at least 1 um) of the fit is an inlier
PATCH_OUTLIER_SIGMAS = 6.0         # a ring point off by 6 sigma ...
PATCH_OUTLIER_MIN_M = 0.1e-3       # ... and 0.1 mm is reported as an outlier
DOMAIN_PAD_M = 1e-4                # the spline's domain reaches 0.1 mm past every sampled place
MAX_BOUNDARY_GAP_DEG = 150         # a boundary open over 150 deg is a notch in the rim, not a hole
MEAN_BOUNDARY_SMOOTH_SPACINGS = 0.5   # smoothing of the mean boundary curve (splprep s per point)
MIN_RING_AREA_M2 = 1e-12           # floor of the ring's area (density of a degenerate ring)
SAMPLE_STEP_VOXELS = 0.4           # dense samples 0.4 density-sync voxels apart
RING_SUPPORT_SPACINGS = 3.0        # a sample within 3 spacings of a ring point is supported by it
EXTRAPOLATION_AGREE_RMS = 3.0      # an extrapolated sample is kept when cubic and quadratic agree
EXTRAPOLATION_AGREE_MIN_M = 0.02e-3   # within max(3 fit rms, 0.02 mm)
# density sync (II-E)
FULL_CELL_FRACTION = 0.6           # a voxel with 0.6 of the median sample count is a full cell
MAJORITY = 0.5                     # a cell is "past the boundary" / "removed" when over half its samples are
SEAM_SPACINGS = 0.5                # fill samples closer than half a spacing to a kept point are dropped
MIN_NORMAL_NORM = 1e-12            # floor of a summed normal's length before normalising


@dataclass
class HolePatch:
    """One hole's repair.  Lengths in metres; ``dense``/``points`` (M,3) in the scan frame."""

    hole: int
    centre_m: np.ndarray
    diameter_m: float
    status: str                       # "filled", "skipped: ..."
    n_boundary: int = 0
    n_ring: int = 0
    fit_rms_m: float = float("nan")
    ring_density_per_m2: float = float("nan")
    voxel_m: float = float("nan")
    dense: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    dense_normals: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    outliers: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    points: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    normals: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    dense_local: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    dense_outer: np.ndarray = field(default_factory=lambda: np.empty(0, bool))
    dense_removed: np.ndarray = field(default_factory=lambda: np.empty(0, bool))
    dense_loose: np.ndarray = field(default_factory=lambda: np.empty(0, bool))
    removed_region: np.ndarray = field(default_factory=lambda: np.empty(0, bool))   # per ``points``
    loose_region: np.ndarray = field(default_factory=lambda: np.empty(0, bool))      # per ``points``

    def summary(self) -> dict:
        return {"hole": self.hole, "centre_mm": (self.centre_m * 1e3).round(3).tolist(),
                "diameter_mm": round(self.diameter_m * 1e3, 3), "status": self.status,
                "boundary_points": self.n_boundary, "ring_points": self.n_ring,
                "fit_rms_mm": None if not np.isfinite(self.fit_rms_m) else round(self.fit_rms_m * 1e3, 5),
                "filled_points": int(len(self.points))}


def mean_boundary(xy: np.ndarray, smooth_m: float, n_out: int = 360):
    """Closed cubic B-spline fit (eq. 7) of the hole boundary points xy (B,2) in the PCA plane.

    The boundary band is a few points wide; ordered by angle around its centroid and averaged in
    angular bins it gives the mean boundary, fitted by a periodic cubic smoothing spline
    (``splprep``, per=1).  Returns (centre (2,), radius function r(angle) on a uniform table of
    n_out angles (n_out,), polygon (n_out,2)); the hole is star-shaped about the centre.
    """
    from scipy.interpolate import splev, splprep
    c = xy.mean(0)
    ang = np.arctan2(xy[:, 1] - c[1], xy[:, 0] - c[0])
    nb = int(np.clip(len(xy) // BOUNDARY_BIN_POINTS, MIN_BINS, MAX_BINS))
    b = np.floor((ang + np.pi) / (2 * np.pi) * nb).astype(int) % nb
    cnt = np.bincount(b, minlength=nb)
    sx = np.bincount(b, xy[:, 0], nb)
    sy = np.bincount(b, xy[:, 1], nb)
    okb = cnt > 0
    pts = np.stack([sx[okb] / cnt[okb], sy[okb] / cnt[okb]], 1)
    curve = pts
    if len(pts) >= MIN_SPLINE_BINS:
        try:
            tck, _ = splprep([np.r_[pts[:, 0], pts[0, 0]], np.r_[pts[:, 1], pts[0, 1]]], k=3, per=1,
                             s=len(pts) * smooth_m ** 2)
            curve = np.stack(splev(np.linspace(0, 1, CURVE_OVERSAMPLE * n_out, endpoint=False), tck), 1)
        except Exception:  # degenerate ordering: the binned polygon itself
            curve = pts
    # radius as a function of angle (star-shaped about c), on a uniform table
    a = np.arctan2(curve[:, 1] - c[1], curve[:, 0] - c[0])
    r = np.hypot(curve[:, 0] - c[0], curve[:, 1] - c[1])
    o = np.argsort(a)
    a, r = a[o], r[o]
    table = np.linspace(-np.pi, np.pi, n_out, endpoint=False)
    r_tab = np.interp(table, np.r_[a - 2 * np.pi, a, a + 2 * np.pi], np.r_[r, r, r])
    poly = c + r_tab[:, None] * np.stack([np.cos(table), np.sin(table)], 1)
    return c, r_tab, poly


def inside_star(xy: np.ndarray, c: np.ndarray, r_tab: np.ndarray) -> np.ndarray:
    """(N,) bool: points xy (N,2) inside the star-shaped curve r(angle) about c."""
    n = len(r_tab)
    d = xy - c
    a = np.arctan2(d[:, 1], d[:, 0])
    f = (a + np.pi) / (2 * np.pi) * n
    i0 = np.floor(f).astype(int) % n
    t = f - np.floor(f)
    r = (1 - t) * r_tab[i0] + t * r_tab[(i0 + 1) % n]
    return np.hypot(d[:, 0], d[:, 1]) < r


@dataclass(frozen=True)
class EmptyRegion:
    """The empty part of a hole: a union of circles free of ring points (PCA plane, metres)."""

    centres_xy: np.ndarray       # (C,2)
    radii_m: np.ndarray          # (C,)

    def contains(self, xy: np.ndarray, chunk: int = 256, direct_max: int = 5_000_000) -> np.ndarray:
        """(N,) bool: points xy (N,2) inside one of the circles.  A direct test in blocks of
        ``chunk`` circles while N x circles stays under ``direct_max``, else a KD-tree search."""
        out = np.zeros(len(xy), bool)
        if len(xy) * len(self.radii_m) > direct_max:
            from scipy.spatial import cKDTree
            hits = cKDTree(xy).query_ball_point(self.centres_xy, self.radii_m)
            if len(hits):
                out[np.concatenate([np.asarray(h, np.int64) for h in hits])] = True
            return out
        for i in range(0, len(self.radii_m), chunk):
            c, r = self.centres_xy[i:i + chunk], self.radii_m[i:i + chunk]
            d2 = (xy[:, None, 0] - c[:, 0]) ** 2 + (xy[:, None, 1] - c[:, 1]) ** 2
            out |= (d2 <= r * r).any(1)
        return out


def empty_region(ring_xy: np.ndarray, around_xy: np.ndarray, search_m: float, step_m: float,
                 min_radius_m: float, frac: float = 0.75) -> EmptyRegion | None:
    """The hole's empty region: circles centred within ``search_m`` of ``around_xy`` (2,), as
    large as the distance to the nearest ring point (ring_xy (R,2), PCA plane), kept when their
    radius is at least ``frac`` of the largest and ``min_radius_m``, and when the ring points
    surround the centre (the ``EMPTY_SURROUND_K`` nearest leave no angular gap over
    ``EMPTY_SURROUND_GAP_DEG``, so no circle is
    centred beyond the rim).  On a thinly scanned skirt a sticker whose boundary merged with the
    rim's gives a mean boundary centred off the sticker, and the sticker's disc is as empty as
    the scanner's largest gaps there: the union covers it without relying on that boundary.
    None when no candidate qualifies.
    """
    from scipy.spatial import cKDTree
    n = int(np.ceil(search_m / step_m))
    ax = np.arange(-n, n + 1) * step_m
    off = np.stack(np.meshgrid(ax, ax), -1).reshape(-1, 2)
    cand = around_xy + off[np.hypot(off[:, 0], off[:, 1]) <= search_m]
    tree = cKDTree(ring_xy)
    e = tree.query(cand, k=1)[0]
    cand, e = cand[e >= min_radius_m], e[e >= min_radius_m]      # only these can qualify
    if len(cand) == 0:
        return None
    k = int(min(EMPTY_SURROUND_K, len(ring_xy)))

    def surround(idx):
        _, ii = tree.query(cand[idx], k=k)
        q = ring_xy[ii] - cand[idx, None, :]
        ang = np.sort(np.arctan2(q[..., 1], q[..., 0]), axis=1)
        return largest_angular_gap(ang) < np.deg2rad(EMPTY_SURROUND_GAP_DEG)

    # the surround test only where it decides: from the largest radii down.  The candidates
    # within frac of the largest radius first; when one of them is surrounded, the largest
    # surrounded radius is among them and only the rest above frac of it can still qualify
    ok = np.zeros(len(cand), bool)
    first = e >= frac * e.max()
    ok[first] = surround(first)
    rest = ~first & (e >= frac * e[ok].max()) if ok.any() else ~first
    ok[rest] = surround(rest)
    if not ok.any():
        return None
    big = ok & (e >= max(frac * e[ok].max(), min_radius_m))
    return EmptyRegion(cand[big], e[big]) if big.any() else None


def clip_by_rim(xy: np.ndarray, inside_xy: np.ndarray, rim_xy: np.ndarray) -> np.ndarray:
    """(N,) bool: points xy (N,2) on the part's side of the rim's local tangent line.

    rim_xy (M,2): the real rim's boundary points near the hole (PCA plane); the line is their
    principal direction through their mean, the part's side the one holding inside_xy (2,).
    All True when fewer than 3 rim points are given or they do not lie along a line (spread
    across it over 0.2 of that along it: edges round the hole, not one rim).
    """
    if len(rim_xy) < MIN_RIM_POINTS:
        return np.ones(len(xy), bool)
    m = rim_xy.mean(0)
    _, sv, Vt = np.linalg.svd(rim_xy - m, full_matrices=False)
    if sv[1] > RIM_LINE_MAX_SPREAD * sv[0]:
        return np.ones(len(xy), bool)
    nrm = Vt[1] if np.dot(inside_xy - m, Vt[1]) >= 0 else -Vt[1]
    return (xy - m) @ nrm > 0.0


def _pca_frame(ring_p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 2: the ring's centroid c (3,) m, its PCA frame R (3,3) (rows e1, e2, n) and the ring
    in that frame, loc (R,3) m (a height field z(x, y))."""
    c = ring_p.mean(0)
    _, _, Vt = np.linalg.svd(ring_p - c, full_matrices=False)
    return c, Vt, (ring_p - c) @ Vt.T


def _robust_spline(x: np.ndarray, y: np.ndarray, z: np.ndarray, bbox: list):
    """Step 3: the bicubic least-squares spline z(x, y) over ``bbox`` (no interior knots), refitted
    without the points off it by more than ``FIT_INLIER_SIGMAS`` sigma, up to ``FIT_ROUNDS`` fits.
    Returns (spline, keep (R,) bool inliers, residuals (R,) m, sigma m); raises what FITPACK raises."""
    from scipy.interpolate import LSQBivariateSpline
    keep = np.ones(len(x), bool)
    for _ in range(FIT_ROUNDS):
        spl = LSQBivariateSpline(x[keep], y[keep], z[keep], [], [], bbox=bbox, kx=SPLINE_DEGREE, ky=SPLINE_DEGREE)
        res = z - spl.ev(x, y)
        sig = MAD_TO_SIGMA * np.median(np.abs(res[keep] - np.median(res[keep])))
        new = np.abs(res) < max(FIT_INLIER_SIGMAS * sig, FIT_INLIER_MIN_M)
        if np.array_equal(new, keep):
            break
        keep = new
    return spl, keep, res, sig


def _sample_grid(poly: np.ndarray, rxy: np.ndarray, reach_m: float, reach_loose_m: float,
                 empty: EmptyRegion | None, step: float) -> np.ndarray:
    """Step 5: the square sampling grid (G,2) m, ``step`` apart, over the mean boundary ``poly``,
    the removed region ``rxy`` with its reach and, grown by whole steps (so the samples of the
    region above stay where they are), the loose band and the empty region."""
    lo = np.minimum(poly.min(0), rxy.min(0) - reach_m if len(rxy) else np.inf)
    hi = np.maximum(poly.max(0), rxy.max(0) + reach_m if len(rxy) else -np.inf)
    lo_x, hi_x = lo.copy(), hi.copy()
    if len(rxy) and reach_loose_m > reach_m:
        lo_x, hi_x = np.minimum(lo_x, rxy.min(0) - reach_loose_m), np.maximum(hi_x, rxy.max(0) + reach_loose_m)
    if empty is not None:
        lo_x = np.minimum(lo_x, (empty.centres_xy - empty.radii_m[:, None]).min(0))
        hi_x = np.maximum(hi_x, (empty.centres_xy + empty.radii_m[:, None]).max(0))
    lo, hi = lo - np.ceil((lo - lo_x) / step) * step, hi_x
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0] + step, step), np.arange(lo[1], hi[1] + step, step))
    return np.stack([gx.ravel(), gy.ravel()], 1)


def _sample_regions(g: np.ndarray, c2: np.ndarray, r_tab: np.ndarray, rxy: np.ndarray, reach_m: float,
                    reach_loose_m: float, empty: EmptyRegion | None, rim_xy: np.ndarray | None,
                    spacing_m: float):
    """Step 5: (inner, over, loose) (G,) bool for the grid samples g (G,2): inside the mean boundary
    (c2, r_tab), within ``reach_m`` of the removed region, and loose (the band out to
    ``reach_loose_m`` and the empty region, on the part's side of the rim's tangent line).

    The region the fill is responsible for: the hole inside its mean boundary plus everything the
    marker removal deleted (the mean boundary runs through the band of kept points next to the
    removed ones, so the removed strip reaches past it, most of all near the rim).
    """
    from scipy.spatial import cKDTree
    inner = inside_star(g, c2, r_tab)
    over = np.zeros(len(g), bool)
    loose = np.zeros(len(g), bool)
    if len(rxy):
        d_rm = cKDTree(rxy).query(g, k=1, distance_upper_bound=max(reach_m, reach_loose_m))[0]
        over, loose = d_rm <= reach_m, (d_rm > reach_m) & np.isfinite(d_rm)
    if empty is not None:
        loose |= empty.contains(g)
    if rim_xy is not None:
        # the loose samples stay on the part's side of the rim's tangent line, fitted to the
        # rim beside the hole (a sticker edge merged with the rim's set would bend it)
        c_in, e_in = (c2, 0.0) if empty is None else (empty.centres_xy[np.argmax(empty.radii_m)], empty.radii_m.max())
        rim_xy = rim_xy[np.hypot(*(rim_xy - c_in).T) > e_in + max(RIM_CLEAR_SPACINGS * spacing_m, RIM_CLEAR_MIN_M)]
        loose &= clip_by_rim(g, c_in, rim_xy)
    return inner, over, loose


def _untrusted(g: np.ndarray, sel: np.ndarray, inner: np.ndarray, ring_xy: np.ndarray, spacing_m: float) -> np.ndarray:
    """Step 5: (G,) bool, the selected samples past the mean boundary where the patch is not
    supported by the ring: outside the ring's convex hull in the PCA plane (so not interpolation)
    and farther than ``RING_SUPPORT_SPACINGS`` spacings from a ring point (ring_xy (R,2))."""
    from scipy.spatial import ConvexHull, cKDTree
    far = sel & ~inner
    hull = ConvexHull(ring_xy).equations          # rows (a, b, c): a x + b y + c <= 0 inside
    far[far] = (g[far] @ hull[:, :2].T + hull[:, 2]).max(1) > 0
    reach = RING_SUPPORT_SPACINGS * spacing_m
    far[far] = cKDTree(ring_xy).query(g[far], k=1, distance_upper_bound=reach)[0] > reach
    return far


def _ring_density(loc: np.ndarray, poly: np.ndarray) -> float:
    """Step 4: the ring's density, points per m^2 in the PCA plane: its points loc (R,3) over the
    disc they span less the hole inside the mean boundary polygon poly (P,2) (shoelace area)."""
    area_hole = 0.5 * abs(np.dot(poly[:, 0], np.roll(poly[:, 1], -1)) - np.dot(poly[:, 1], np.roll(poly[:, 0], -1)))
    r_out = float(np.linalg.norm(loc[:, :2], axis=1).max())
    area_ring = max(np.pi * r_out ** 2 - area_hole, MIN_RING_AREA_M2)
    return len(loc) / area_ring


def _agrees_with_quadratic(spl, loc_in: np.ndarray, bbox: list, g: np.ndarray, fit_rms_m: float) -> np.ndarray:
    """Step 5: (G,) bool, where the cubic patch ``spl`` agrees at the samples g (G,2) with a
    biquadratic fit to the same inlier ring points loc_in (R,3), within
    max(``EXTRAPOLATION_AGREE_RMS`` fit rms, ``EXTRAPOLATION_AGREE_MIN_M``)."""
    from scipy.interpolate import LSQBivariateSpline
    quad = LSQBivariateSpline(loc_in[:, 0], loc_in[:, 1], loc_in[:, 2], [], [], bbox=bbox, kx=CHECK_DEGREE,
                              ky=CHECK_DEGREE)
    return np.abs(spl.ev(g[:, 0], g[:, 1]) - quad.ev(g[:, 0], g[:, 1])) <= max(
        EXTRAPOLATION_AGREE_RMS * fit_rms_m, EXTRAPOLATION_AGREE_MIN_M)


def _store_samples(patch: HolePatch, spl, g: np.ndarray, c: np.ndarray, R: np.ndarray, inner: np.ndarray,
                   over: np.ndarray, loose: np.ndarray) -> None:
    """Step 5: the samples g (G,2) lifted onto the spline, with normals, into ``patch`` (scan frame)."""
    gz = spl.ev(g[:, 0], g[:, 1])
    zx = spl.ev(g[:, 0], g[:, 1], dx=1)
    zy = spl.ev(g[:, 0], g[:, 1], dy=1)
    patch.dense = c + np.column_stack([g, gz]) @ R
    patch.dense_local = np.column_stack([g, gz])
    patch.dense_outer = ~inner
    patch.dense_removed = over
    patch.dense_loose = loose & ~inner & ~over
    nl = np.column_stack([-zx, -zy, np.ones_like(zx)])
    nl /= np.linalg.norm(nl, axis=1, keepdims=True)
    patch.dense_normals = nl @ R


def fit_patch(hole: int, ring_p: np.ndarray, ring_ids: np.ndarray, boundary_p: np.ndarray,
              spacing_m: float, max_hole_m: float, ring_m: float, removed_p: np.ndarray | None = None,
              reach_m: float = 0.0, max_voxel_m: float | None = None,
              rim_p: np.ndarray | None = None, reach_loose_m: float = 0.0) -> HolePatch:
    """Fit and sample one hole patch (steps 2-5 of the module docstring).

    ring_p: (R,3) ring points (smoothed), ring_ids: (R,) their indices; boundary_p: (B,3) the
    hole's boundary points; removed_p: (Q,3) the scan points the marker removal deleted around
    this hole: the patch is sampled inside the mean boundary and, past it, over the removed
    region only (within ``reach_m`` of a removed point in the PCA plane: surface that was
    scanned, so it stays on the part; the removal keeps clear of the real rim);
    max_voxel_m: the density-sync voxel cap (the dense samples are 0.4 of the voxel apart);
    rim_p: (M,3) the real rim's boundary points near the hole; reach_loose_m: the loose band,
    samples from ``reach_m`` to this far from a removed point, and the hole's empty region
    (``empty_region``) are sampled too, on the part's side of the rim's tangent line only
    (the density sync then checks them with a loose surround test).
    Returns a ``HolePatch`` with the dense samples (before II-E); ``dense_outer`` marks the
    samples outside the mean boundary, ``dense_removed`` those over the removed region,
    ``dense_loose`` those only in the loose band or the empty region.
    """
    c_b = boundary_p.mean(0)
    diam = 2.0 * float(np.linalg.norm(boundary_p - c_b, axis=1).max())
    patch = HolePatch(hole, c_b, diam, "filled", n_boundary=len(boundary_p), n_ring=len(ring_p))
    if diam > max_hole_m:
        patch.status = f"skipped: {diam * 1e3:.1f} mm wider than --max-hole-mm {max_hole_m * 1e3:.1f}"
        return patch
    if len(ring_p) < MIN_RING_POINTS:
        patch.status = "skipped: too few ring points"
        return patch
    c, R, loc = _pca_frame(ring_p)
    bl = (boundary_p - c) @ R.T
    x, y, z = loc[:, 0], loc[:, 1], loc[:, 2]
    # the spline's domain covers every place it may be sampled (FITPACK does not extrapolate
    # past it): the ring, the boundary and the removed region with its reach
    rxy = np.empty((0, 2)) if removed_p is None or reach_m <= 0 else ((removed_p - c) @ R[:2].T)
    reach = max(reach_m, reach_loose_m) + DOMAIN_PAD_M
    span = np.vstack([loc[:, :2], bl[:, :2], rxy - reach, rxy + reach])
    bbox = [span[:, 0].min(), span[:, 0].max(), span[:, 1].min(), span[:, 1].max()]
    try:
        spl, keep, res, sig = _robust_spline(x, y, z, bbox)
    except Exception as exc:
        patch.status = f"skipped: B-spline fit failed ({type(exc).__name__})"
        return patch
    patch.fit_rms_m = float(np.sqrt(np.mean(res[keep] ** 2)))
    patch.outliers = ring_ids[np.abs(res) > max(PATCH_OUTLIER_SIGMAS * sig, PATCH_OUTLIER_MIN_M)]
    if len(bl) < MIN_BOUNDARY_POINTS:
        patch.status = "skipped: hole boundary too short"
        return patch
    # a hole open to the rim (its boundary does not go round) is not closed over the rim
    cb = bl[:, :2].mean(0)
    gap = float(largest_angular_gap(np.sort(np.arctan2(bl[:, 1] - cb[1], bl[:, 0] - cb[0]))))
    if gap > np.deg2rad(MAX_BOUNDARY_GAP_DEG):
        patch.status = f"skipped: boundary open over {np.rad2deg(gap):.0f} deg (a notch in the rim, not a hole)"
        return patch
    # step 4, the mean boundary; the ring's density
    c2, r_tab, poly = mean_boundary(bl[:, :2], MEAN_BOUNDARY_SMOOTH_SPACINGS * spacing_m)
    patch.ring_density_per_m2 = _ring_density(loc, poly)
    # step 5, the dense samples
    step = SAMPLE_STEP_VOXELS * min(1.0 / np.sqrt(patch.ring_density_per_m2), max_voxel_m or np.inf)
    empty = empty_region(loc[keep, :2], c2, float(np.max(r_tab)), max(spacing_m, EMPTY_SEARCH_STEP_MIN_M),
                         min_radius_m=EMPTY_MIN_RADIUS_SPACINGS * spacing_m)
    g = _sample_grid(poly, rxy, reach_m, reach_loose_m, empty, step)
    rim_xy = (rim_p - c) @ R[:2].T if rim_p is not None and len(rim_p) else None
    inner, over, loose = _sample_regions(g, c2, r_tab, rxy, reach_m, reach_loose_m, empty, rim_xy, spacing_m)
    sel = inner | over | loose
    # past the mean boundary the patch is trusted where the ring supports it (``_untrusted``).
    # Farther out (a one-sided ring next to the rim) the cubic extrapolates; keep such samples
    # only where a quadratic fit to the same ring agrees with it, so the cubic is not following
    # the rim's curvature out of the data
    far = _untrusted(g, sel, inner, loc[keep, :2], spacing_m)
    sel &= (g[:, 0] >= bbox[0]) & (g[:, 0] <= bbox[1]) & (g[:, 1] >= bbox[2]) & (g[:, 1] <= bbox[3])
    far &= sel
    if far.any():
        sel[np.flatnonzero(far)[~_agrees_with_quadratic(spl, loc[keep], bbox, g[far], patch.fit_rms_m)]] = False
    if not sel.any():
        patch.status = "skipped: empty patch"
        return patch
    _store_samples(patch, spl, g[sel], c, R, inner[sel], over[sel], loose[sel])
    return patch


def density_sync(patch: HolePatch, nearest_kept_m, kept_spacing_m: float,
                 max_voxel_m: float | None = None) -> None:
    """II-E: voxel down-sample ``patch.dense`` to the ring's density; drop samples closer than
    half a spacing to a kept point (the seam).  Sets ``patch.points``/``patch.normals``.

    The voxels have their axes along the patch's PCA frame and edge v = 1 / sqrt(ring density),
    so the filled region gets the ring's density as a regular lattice (the patch is thinner than
    a voxel along the frame normal, so one layer of voxels covers it).
    nearest_kept_m: function (M,3) -> (M,) distance to the nearest kept point, metres;
    max_voxel_m: cap of v (a ring in a thinly scanned patch of the surface would otherwise give
    a fill sparser than the scan's median spacing allows: the lattice leaves empty circles of
    radius v / sqrt(2)).
    """
    if len(patch.dense) == 0:
        return
    v = float(1.0 / np.sqrt(patch.ring_density_per_m2))
    if max_voxel_m is not None:
        v = min(v, max_voxel_m)
    patch.voxel_m = v
    key = np.floor(patch.dense_local[:, :2] / v).astype(np.int64)     # one voxel layer across the thin patch
    key -= key.min(0)
    _, inv = np.unique(key[:, 0] * (key[:, 1].max() + 1) + key[:, 1], return_inverse=True)
    m = int(inv.max()) + 1
    cnt = np.bincount(inv, minlength=m)[:, None]
    p = np.stack([np.bincount(inv, patch.dense[:, j], m) for j in range(3)], 1) / cnt
    n = np.stack([np.bincount(inv, patch.dense_normals[:, j], m) for j in range(3)], 1)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), MIN_NORMAL_NORM)
    # a cell cut by the trimming curve has its centroid off the lattice: keep full cells only,
    # except past the mean boundary (the removed strip and the loose band are about a voxel
    # wide: their cut cells are most of them); a cell mostly past it but not mostly over the
    # removed region gets the loose surround test
    past = np.bincount(inv, (patch.dense_removed | patch.dense_loose).astype(np.float64), m) > MAJORITY * cnt[:, 0]
    over = np.bincount(inv, patch.dense_removed.astype(np.float64), m) > MAJORITY * cnt[:, 0]
    full = (cnt[:, 0] >= FULL_CELL_FRACTION * np.median(cnt)) | past
    loose = past & ~over
    p, n, over, loose = p[full], n[full], over[full], loose[full]
    far = nearest_kept_m(p) > SEAM_SPACINGS * kept_spacing_m
    patch.points, patch.normals, patch.removed_region, patch.loose_region = p[far], n[far], over[far], loose[far]


def surrounded(fill_p: np.ndarray, fill_n: np.ndarray, kept_smoothed: np.ndarray, ptree, keep: np.ndarray,
               k: int = 12, max_gap_rad: float = np.deg2rad(150), radius_m: float | None = None,
               which: np.ndarray | None = None) -> np.ndarray:
    """(M,) bool: fill points whose k nearest kept-or-filled points surround them (largest angular
    gap in the tangent plane below ``max_gap_rad``).  Drops the fill that would reach past the rim.

    fill_p / fill_n: (M,3) fill points and normals; kept_smoothed: (K,3) kept output points;
    ptree: the part's point tree (``query(p, k)``, indices into the part); keep: (N,) bool of the
    part's kept points (``kept_smoothed`` are the part points ``keep`` in order); radius_m: when
    given, all of the k nearest kept and the k nearest fill points within it count (instead of
    the k nearest of both together); max_gap_rad: a scalar or one per tested point;
    which: indices of the fill points to test (default all);
    the result then has len(which) entries.
    """
    from scipy.spatial import cKDTree
    pos = np.cumsum(keep) - 1                                  # part index -> kept index
    fill_all = fill_p
    if which is not None:
        fill_p, fill_n = fill_p[which], fill_n[which]
    dk, ik = ptree.query(fill_p, k=k)
    dk = np.where(keep[ik], dk, np.inf)
    qk = kept_smoothed[np.where(keep[ik], pos[ik], 0)]
    df, jf = cKDTree(fill_all).query(fill_p, k=min(k + 1, len(fill_all)))
    df, jf = np.atleast_2d(df)[:, 1:], np.atleast_2d(jf)[:, 1:]
    qf = fill_all[jf]
    d_all = np.concatenate([dk, df], 1)
    q_all = np.concatenate([qk, qf], 1)
    if radius_m is None:
        o = np.argsort(d_all, axis=1)[:, :k]
        d_all = np.take_along_axis(d_all, o, 1)
        q_all = np.take_along_axis(q_all, o[..., None], 1)
    else:   # every neighbour within the radius (a dense fill must not hide the kept points)
        d_all = np.where(d_all <= radius_m, d_all, np.inf)
    q = q_all - fill_p[:, None, :]
    ok = np.isfinite(d_all)
    e1, e2 = tangent_basis(fill_n)
    ang = np.arctan2(np.einsum("mkj,mj->mk", q, e2), np.einsum("mkj,mj->mk", q, e1))
    # the missing neighbours repeat the nearest one's angle: they add no gap
    first = np.take_along_axis(ang, np.argmin(d_all, 1)[:, None], 1)
    return largest_angular_gap(np.sort(np.where(ok, ang, first), axis=1)) < max_gap_rad
