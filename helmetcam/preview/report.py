"""The run report: PNG plots beside report.json and one ``OUT/report.html`` with the key numbers.

Kept light, as it runs at the end of every ``helmetcam run``: the run hands its data over in
memory (``ReportInputs``), long series are drawn as their min/max envelope, many points as one
collection, layouts are fixed (no tight_layout) and the PNGs are written with fast compression.

Plots (matplotlib, Agg canvas, no pyplot state), each only when its inputs exist:

* ``report_step_linewidth.png`` - step and line-width deviation along each pass, as the paper's
  figures 19-20: step = Euclidean distance between consecutive contact points of a pass; line
  width = distance from each contact point to the polyline of the nearest near-parallel
  neighbouring pass (``helmetcam.plan.metrics.nearest_line_widths``, the definition report.json
  and the benches use; points whose nearest point is an end of that polyline are left out: they
  measure the pass ends, not the spacing).  Deviations from the set values in report.json ``plan`` (else from the mean).
* ``report_hole_fill.png`` - signed distance of the hole-fill points to the fitted surface
  (surface.ply; without it, to a plane fitted to the 16 nearest kept points of the repaired cloud).
* ``report_joints.png`` - joint positions, velocities and accelerations (finite differences of
  trajectory.csv) as shares of the robot's limits, one line per joint on three axes; report.html
  lists each joint's range and peaks in its own units beside the limits.
* ``report_stages.png`` - wall time of each stage (report.json ``stages``).
* ``report_removal.png`` - the removal map (removal.ply): depth / nominal seen from above the
  work frame, and its histogram over the surface at least d_w/2 from the rim.
* ``report_accessibility.png`` - the surface left out for the tool (inaccessible.ply, red gouge,
  blue body) over the surface, seen from above the work frame; report.html lists the largest
  regions (report.json ``accessibility``).
"""

from __future__ import annotations

import html as _html
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import MM, atomic_write_bytes, atomic_write_text, read_cloud_ply, read_report, read_surface_ply, \
    read_toolpath_csv, read_trajectory_csv
from ..progress import QUIET, Progress
from ..types import ToolPath

DPI = 110
PNG_COMPRESS_LEVEL = 1        # zlib level of the plots: 6 (matplotlib's) takes 3x longer for ~15% smaller files
TITLE_Y = 1.0                 # axes titles at a fixed height (an automatic one measures every tick label)
ENVELOPE_BINS = 1000          # a long time series is drawn as its min/max per bin (sub-pixel at the plots' width)


@dataclass(frozen=True)
class ReportInputs:
    """A run's data in memory, so that ``write_report`` does not read back what the run has just
    written (every field optional: what is None is read from OUT).

    toolpath: ToolPath; trajectory: JointTrajectory (or io.TrajectoryTable); surface: Surface;
    hole_fill_m: (K, 3) float64 hole-fill points, metres; removal: ``removal.RemovalResult`` of
    that surface; robot: the robot model (limits), all in the scan frame, SI units.
    """

    toolpath: object = None
    trajectory: object = None
    surface: object = None
    hole_fill_m: np.ndarray | None = None
    removal: object = None
    robot: object = None


# ----------------------------------------------------------------------------- measurements
def point_polyline_distance(points: np.ndarray, polyline: np.ndarray, block: int = 512):
    """Distance of each point (N, 3) to a polyline (M, 3), metres, and whether the nearest point
    is an end of the polyline: ``(dist (N,), at_end (N,) bool)``."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-30)
    dist = np.empty(len(points))
    at_end = np.empty(len(points), bool)
    for s in range(0, len(points), block):
        p = points[s:s + block, None, :]
        t = np.clip(np.einsum("nmj,mj->nm", p - a[None], ab) / L2[None], 0.0, 1.0)
        d = np.linalg.norm(a[None] + t[..., None] * ab[None] - p, axis=2)
        k = np.argmin(d, axis=1)
        r = np.arange(len(k))
        dist[s:s + block] = d[r, k]
        at_end[s:s + block] = ((k == 0) & (t[r, k] <= 0)) | ((k == len(ab) - 1) & (t[r, k] >= 1))
    return dist, at_end


@dataclass(frozen=True)
class PassMetrics:
    """Step and line width along each pass (metres); index p is pass p.

    steps: per pass (n_p - 1,) distances between consecutive contact points.
    widths: per pass (n_p,) distance to the nearest neighbouring pass polyline, NaN where not
        measured (no pass within reach, or every nearest point is a polyline end).
    neighbour: per pass the neighbour most of its widths were measured against (-1: none).
    """

    steps: list
    widths: list
    neighbour: list


def pass_metrics(tp: ToolPath, line_width_m: float | None = None) -> PassMetrics:
    """Step and line width of every pass of ``tp`` (see ``PassMetrics``).  The line width is the
    one definition of ``helmetcam.plan.metrics.nearest_line_widths``: the distance to the nearest
    near-parallel neighbouring pass, within 2.5 x the set line width (without a set width, 2.5 x
    the median nearest spacing of contact points of different passes)."""
    from ..plan.metrics import nearest_line_widths
    passes = [tp.positions_m[i] for i in tp.contact_passes()]
    steps = [np.linalg.norm(np.diff(p, axis=0), axis=1) if len(p) > 1 else np.zeros(0) for p in passes]
    if sum(len(p) > 0 for p in passes) < 2:
        return PassMetrics(steps, [np.full(len(p), np.nan) for p in passes], [-1] * len(passes))
    if line_width_m is None:
        from scipy.spatial import cKDTree
        pts = np.concatenate(passes)
        labels = np.concatenate([np.full(len(p), i) for i, p in enumerate(passes)])
        dist, idx = cKDTree(pts).query(pts, k=min(24, len(pts)))
        nearest = np.where(labels[idx] != labels[:, None], dist, np.inf).min(axis=1)
        line_width_m = float(np.median(nearest[np.isfinite(nearest)])) if np.isfinite(nearest).any() else 0.0
    widths, who = nearest_line_widths(passes, line_width_m)
    neighbour = [int(np.bincount(w[w >= 0]).argmax()) if (w >= 0).any() else -1 for w in who]
    return PassMetrics(steps, widths, neighbour)


def hole_fill_distances(fill_m: np.ndarray, surface=None, cloud_m: np.ndarray | None = None) -> np.ndarray:
    """(N,) signed distance (m, + outside) of hole-fill points to ``surface`` (a Surface), or to a
    plane through the 16 nearest repaired-cloud points that are not fill points."""
    fill_m = np.asarray(fill_m, np.float64)
    if surface is not None:
        import open3d as o3d
        from scipy.spatial import cKDTree
        V, F = surface.vertices_m, surface.faces
        # only the faces near the fill points go into the scene (the closest point of a point that
        # lies on the surface is within ``near`` of it); a point farther off gets the whole mesh
        near = 10 * MM
        d_v, _ = cKDTree(fill_m).query(V, distance_upper_bound=near) if len(fill_m) else (np.full(len(V), np.inf), None)
        close_v = np.isfinite(d_v)
        sub = np.flatnonzero(close_v[F].any(axis=1))
        if len(sub) == 0 or cKDTree(V[close_v]).query(fill_m)[0].max() > 0.5 * near:
            sub = np.arange(len(F))
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(V.astype(np.float32)), o3d.core.Tensor(F[sub].astype(np.uint32)))
        q = scene.compute_closest_points(o3d.core.Tensor(fill_m.astype(np.float32)))
        closest = q["points"].numpy().astype(np.float64)
        tri = sub[q["primitive_ids"].numpy()]
        # side from the mesh's vertex normals at the closest triangle
        n = surface.vertex_normals[F[tri]].sum(axis=1)
        d = np.linalg.norm(fill_m - closest, axis=1)
        return d * np.where(np.einsum("ij,ij->i", fill_m - closest, n) < 0, -1.0, 1.0)
    from scipy.spatial import cKDTree
    if cloud_m is None or len(cloud_m) < 16:
        raise InputError("no surface.ply and no repaired cloud to measure the hole fill against")
    is_fill = cKDTree(fill_m).query(cloud_m, k=1)[0] < 1e-9
    kept = cloud_m[~is_fill]
    _, idx = cKDTree(kept).query(fill_m, k=16)
    nb = kept[idx]
    c = nb.mean(axis=1)
    _, _, vt = np.linalg.svd(nb - c[:, None, :])
    normal = vt[:, 2, :]
    return np.einsum("ij,ij->i", fill_m - c, normal)


def finite_differences(t_s: np.ndarray, q: np.ndarray):
    """Velocity and acceleration of a sampled trajectory.

    Returns ``(t_v (K-1,), v (K-1, J), t_a (K-2,), a (K-2, J))``: v at interval midpoints
    (dq/dt), a at the inner samples (dv / half the two intervals).  Repeated stamps are merged.
    """
    t = np.asarray(t_s, np.float64)
    keep = np.r_[True, np.diff(t) > 1e-9]
    t, q = t[keep], np.asarray(q, np.float64)[keep]
    if len(t) < 3:
        return t[:0], q[:0], t[:0], q[:0]
    dt = np.diff(t)
    v = np.diff(q, axis=0) / dt[:, None]
    tv = t[:-1] + dt / 2
    a = np.diff(v, axis=0) / ((dt[:-1] + dt[1:]) / 2)[:, None]
    return tv, v, t[1:-1], a


def _set_value(section: dict, names: tuple[str, ...]) -> float | None:
    """A set value in mm from a report section (top level or ``options``/``settings``)."""
    for d in (section, section.get("options") or {}, section.get("settings") or {}):
        if isinstance(d, dict):
            for n in names:
                v = d.get(n)
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    return float(v)
    return None


# ----------------------------------------------------------------------------- plotting
def figure(w_in: float, h_in: float, dpi: int = DPI):
    """A matplotlib Figure on its own Agg canvas (no pyplot state), inches."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(w_in, h_in), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def png_bytes(fig, dpi: int = DPI) -> bytes:
    """The figure as PNG (fast compression, ``PNG_COMPRESS_LEVEL``)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    return buf.getvalue()


def _save(fig, path: Path) -> Path:
    atomic_write_bytes(path, png_bytes(fig))
    return path


def _pass_colors(n: int):
    from .scene import pass_color
    return [tuple(c / 255 for c in pass_color(p)) for p in range(n)]


def plot_pass_metrics(m: PassMetrics, step_set_mm: float, width_set_mm: float | None, path: Path) -> dict:
    """Figure 19-20 style plot; returns the key numbers (mm).  Each row's points are one scatter
    collection (coloured by pass), not one line per pass."""
    fig = figure(11, 7)
    axes = fig.subplots(2, 2, gridspec_kw={"width_ratios": [2.2, 1]})
    cols = np.asarray(_pass_colors(len(m.steps)), np.float64).reshape(-1, 3)
    numbers = {"step_set_mm": step_set_mm, "line_width_set_mm": width_set_mm}
    for row, (vals, set_mm, what) in enumerate(((m.steps, step_set_mm, "step"),
                                                (m.widths, width_set_mm, "line width"))):
        ax, axp = axes[row]
        lens = np.array([len(v) for v in vals], np.int64)
        unit = "mm" if set_mm is not None else "mm (no set value)"
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xlabel("contact point along the passes (coloured by pass)")
        ax.set_ylabel(f"{what} - set [{unit}]" if set_mm is not None else f"{what} [mm]")
        key = "step" if row == 0 else "line_width"
        dev = (np.concatenate(vals) if lens.sum() else np.zeros(0)) / MM - (set_mm if set_mm is not None else 0.0)
        ok = np.isfinite(dev)
        if ok.any():
            who = np.repeat(np.arange(len(vals)), lens)
            x = np.arange(len(dev)) + who                       # one blank slot between passes
            for c in np.unique(cols, axis=0):        # one marker line per colour (Agg stamps one marker)
                sel = ok & (cols[who] == c).all(axis=1)
                ax.plot(x[sel], dev[sel], ls="none", marker="o", ms=1.4, mew=0, color=tuple(c))
            ids = np.unique(who[ok])
            per_max = np.zeros(len(vals))
            np.maximum.at(per_max, who[ok], np.abs(dev[ok]))
            per_max = per_max[ids]
            cnt = np.bincount(who[ok], minlength=len(vals))[ids]
            per_mean = np.bincount(who[ok], weights=dev[ok], minlength=len(vals))[ids] / cnt
            dv = dev[ok]
            title = (f"{what}: set {set_mm:g} mm, max |dev| {np.max(np.abs(dv)):.4f} mm, mean dev {np.mean(dv):+.4f} mm"
                     if set_mm is not None else f"{what}: mean {np.mean(dv):.4f} mm")
            numbers[f"{key}_max_dev_mm"] = float(np.max(np.abs(dv))) if set_mm is not None else None
            numbers[f"{key}_mean_mm"] = float(np.mean(dv) + (set_mm or 0.0))
            numbers[f"{key}_n"] = int(len(dv))
            axp.vlines(ids, 0, per_max, colors=cols[ids], lw=2.5, label="max |dev|")
            axp.plot(ids, np.abs(per_mean), "k.", ms=4, label="|mean dev|")
            axp.legend(fontsize=8, loc="upper right")
        else:
            title = f"{what}: nothing to measure"
        ax.set_title(title, fontsize=10, y=TITLE_Y)
        axp.set_xlabel("pass (curve ID)")
        axp.set_ylabel(f"{what} deviation [mm]")
        ax.grid(alpha=0.3)
        axp.grid(alpha=0.3)
    fig.suptitle("Step and line-width deviation along each pass (cf. paper figs. 19-20)", fontsize=11)
    fig.subplots_adjust(left=0.07, right=0.985, top=0.92, bottom=0.08, wspace=0.22, hspace=0.32)
    _save(fig, path)
    return numbers


def plot_hole_fill(d_m: np.ndarray, against: str, path: Path) -> dict:
    d = d_m / MM
    fig = figure(7, 4.2)
    ax = fig.subplots()
    counts, edges = np.histogram(d, bins=min(60, max(10, len(d) // 10)))
    ax.stairs(counts, edges, fill=True, color=(0.1, 0.7, 0.2))           # one patch, not one per bin
    ax.stairs(counts, edges, color="k", lw=0.3)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel(f"signed distance to {against} [mm] (+ outside)")
    ax.set_ylabel("hole-fill points")
    numbers = {"n": int(len(d)), "mean_mm": float(np.mean(d)), "mean_abs_mm": float(np.mean(np.abs(d))),
               "p95_abs_mm": float(np.percentile(np.abs(d), 95)), "max_abs_mm": float(np.max(np.abs(d))),
               "against": against}
    ax.set_title(f"{len(d)} filled points: mean |d| {numbers['mean_abs_mm']:.4f} mm, "
                 f"95% {numbers['p95_abs_mm']:.4f} mm, max {numbers['max_abs_mm']:.4f} mm", fontsize=10, y=TITLE_Y)
    ax.grid(alpha=0.3)
    fig.subplots_adjust(left=0.11, right=0.97, top=0.91, bottom=0.13)
    _save(fig, path)
    return numbers


def face_raster(xy: np.ndarray, faces: np.ndarray, face_value: np.ndarray, max_px: int = 700):
    """A top-view image of per-face values: face centroids binned into square pixels of about the
    mesh's edge length (at most ``max_px`` pixels a side), the mean value per pixel, single empty
    pixels filled from their neighbours.  xy: (V, 2) vertex positions (any length unit).
    Returns ``(image (H, W) float64 with NaN where no face, extent (x0, x1, y0, y1))``."""
    c = xy[faces].mean(axis=1)
    lo, hi = c.min(axis=0), c.max(axis=0)
    edge = float(np.median(np.linalg.norm(xy[faces[:, 1]] - xy[faces[:, 0]], axis=1))) if len(faces) else 1.0
    px = max(0.8 * edge, float(np.max(hi - lo)) / max_px, 1e-12)
    nx, ny = (np.floor((hi - lo) / px).astype(int) + 1)
    ix = np.minimum(((c[:, 0] - lo[0]) / px).astype(int), nx - 1)
    iy = np.minimum(((c[:, 1] - lo[1]) / px).astype(int), ny - 1)
    k = iy * nx + ix
    total = np.bincount(k, weights=face_value, minlength=nx * ny).reshape(ny, nx)
    count = np.bincount(k, minlength=nx * ny).reshape(ny, nx).astype(np.float64)
    # a pixel no centroid fell into, with at least 5 of its 8 neighbours filled, takes their mean
    pt, pc = np.pad(total, 1), np.pad(count, 1)
    nt = sum(pt[1 + a:ny + 1 + a, 1 + b:nx + 1 + b] for a in (-1, 0, 1) for b in (-1, 0, 1))
    nn = sum((pc[1 + a:ny + 1 + a, 1 + b:nx + 1 + b] > 0).astype(np.float64) for a in (-1, 0, 1) for b in (-1, 0, 1))
    nc = sum(pc[1 + a:ny + 1 + a, 1 + b:nx + 1 + b] for a in (-1, 0, 1) for b in (-1, 0, 1))
    gap = (count == 0) & (nn >= 5)
    img = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    img[gap] = nt[gap] / nc[gap]
    return img, (lo[0] - px / 2, lo[0] + (nx - 0.5) * px, lo[1] - px / 2, lo[1] + (ny - 0.5) * px)


def plot_removal(removal_ply: Path | None, report: dict, path: Path, surface=None, result=None) -> dict:
    """Depth map (top view in the plan's work frame, depth / nominal per face) and the histogram of
    depth / nominal over the surface at least d_w/2 from the rim (area-weighted); returns the key
    numbers of report.json ``removal``.  ``surface`` and ``result`` (a ``removal.RemovalResult``
    of it) in memory, else read from ``removal_ply``."""
    rem = report.get("removal") or {}
    if surface is not None and result is not None:
        V, F = surface.vertices_m, surface.faces
        ratio = result.depth_m / result.nominal_m
        inside, area = result.interior, result.vertex_area_m2
    else:
        from ..removal import rim_distance, vertex_areas
        from ..removal.run import read_removal_ply
        from ..types import Surface
        V, F, _, ratio = read_removal_ply(removal_ply)
        surf = Surface(V, F, np.tile([0.0, 0.0, 1.0], (len(V), 1)))
        lw = float((report.get("plan") or {}).get("line_width_mm") or rem.get("line_width_mm") or 0.0) * MM
        inside = rim_distance(surf, lw) >= 0.5 * lw
        area = vertex_areas(surf)
    T = np.array((report.get("plan") or {}).get("T_scan_work") or np.eye(4), np.float64)
    W = (V - T[:3, 3]) @ T[:3, :3]                         # scan -> work frame (T_scan_work: work -> scan)
    fig = figure(12, 5.2)
    ax, axh = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.25, 1]})
    img, extent = face_raster(W[:, :2] / MM, F, np.clip(ratio[F].mean(axis=1), 0, 2))
    pc = ax.imshow(img, origin="lower", extent=extent, cmap="coolwarm", vmin=0, vmax=2, interpolation="nearest")
    fig.colorbar(pc, ax=ax, label="depth / nominal")
    ax.set_aspect("equal")
    ax.set_xlabel("work x [mm]")
    ax.set_ylabel("work y [mm]")
    ax.set_title(f"removal depth (nominal {rem.get('nominal_mm', float('nan')) * 1e3:.3g} um, {rem.get('times', '?')})",
                 fontsize=10, y=TITLE_Y)
    r = np.clip(ratio[inside], 0, 3)
    share, edges = np.histogram(r, bins=120, range=(0, 3), weights=area[inside] / max(area[inside].sum(), 1e-30) * 100)
    pos = share[share > 0]
    axh.stairs(share, edges, fill=True, color=(0.3, 0.45, 0.8),           # one patch, not one per bin
               baseline=float(pos.min()) / 2 if len(pos) else 1e-3)
    for x in (0.5, 0.9, 1.1, 1.5):
        axh.axvline(x, color="k", lw=0.6, ls=":" if x in (0.9, 1.1) else "--")
    axh.set_yscale("log")
    axh.set_xlabel("depth / nominal (surface >= d_w/2 from the rim)")
    axh.set_ylabel("share of the area [%]")
    pct = lambda k: 100 * rem[k] if isinstance(rem.get(k), (int, float)) else float("nan")  # noqa: E731
    axh.set_title(f"within +-10%: {pct('within_10pct'):.2f}%, > 1.5x: {pct('above_1_5x'):.2f}%, "
                  f"< 0.5x: {pct('below_0_5x'):.2f}%", fontsize=10, y=TITLE_Y)
    axh.grid(alpha=0.3)
    fig.subplots_adjust(left=0.06, right=0.98, top=0.92, bottom=0.11, wspace=0.18)
    _save(fig, path)
    return {k: rem.get(k) for k in ("nominal_mm", "mean_mm", "p1_mm", "p99_mm", "within_10pct", "above_1_5x",
                                    "below_0_5x", "times")}


MAX_PLOT_POINTS = 40_000       # surface points drawn under the left-out ones (subsampled)


def robot_left_out_m(out: Path) -> np.ndarray:
    """(E, 3) positions (scan frame, m) of the rows of OUT/excluded.csv the robot stage left out
    (every reason but the access stage's ``accessibility (...)``); empty without the file."""
    import csv
    p = out / "excluded.csv"
    if not p.is_file():
        return np.zeros((0, 3))
    with p.open(newline="") as fh:
        P = [[float(r["x_mm"]), float(r["y_mm"]), float(r["z_mm"])] for r in csv.DictReader(fh)
             if not str(r.get("reason", "")).startswith("accessibility")]
    return np.array(P, np.float64).reshape(-1, 3) * MM


def plot_accessibility(out: Path, report: dict, path: Path) -> dict:
    """Top view (the plan's work frame) of the surface (grey), the inaccessible vertices of
    inaccessible.ply in their reason's colour and the rows the robot left out (excluded.csv,
    black); returns the key numbers of report.json ``accessibility`` (share, area per reason,
    regions)."""
    from .scene import _read_ply_colors
    acc = report.get("accessibility") or {}
    T = np.array((report.get("plan") or {}).get("T_scan_work") or np.eye(4), np.float64)
    V = read_surface_ply(out / "surface.ply").vertices_m
    if len(V) > MAX_PLOT_POINTS:
        V = V[np.random.default_rng(0).choice(len(V), MAX_PLOT_POINTS, replace=False)]
    has_ply = (out / "inaccessible.ply").is_file()
    bad = read_cloud_ply(out / "inaccessible.ply").points_m if has_ply else np.zeros((0, 3))
    rgb = _read_ply_colors(out / "inaccessible.ply") if has_ply else None
    rgb = np.tile([230, 20, 20], (len(bad), 1)) if rgb is None or len(rgb) != len(bad) else rgb
    W, B, E = ((X - T[:3, 3]) @ T[:3, :3] / MM for X in (V, bad, robot_left_out_m(out)))
    fig = figure(7.5, 6)
    ax = fig.subplots()
    ax.scatter(W[:, 0], W[:, 1], s=0.3, c=[(0.75, 0.75, 0.75)], linewidths=0, rasterized=True)
    ax.scatter(B[:, 0], B[:, 1], s=1.0, c=rgb / 255.0, linewidths=0, rasterized=True)
    if len(E):
        ax.scatter(E[:, 0], E[:, 1], s=1.5, c="k", linewidths=0, rasterized=True,
                   label=f"left out by the robot: {len(E)} rows (excluded.csv)")
        ax.legend(loc="upper right", fontsize=8, markerscale=4)
    ax.set_aspect("equal")
    ax.set_xlabel("work x [mm]")
    ax.set_ylabel("work y [mm]")
    share = acc.get("accessible_share")
    by = acc.get("inaccessible_area_mm2") or {}
    ax.set_title(f"left out for the tool: {100 * (1 - share) if isinstance(share, (int, float)) else float('nan'):.2f}% "
                 f"of the surface (red gouge {by.get('gouge', 0):.0f} mm^2, blue body {by.get('body', 0):.0f} mm^2)",
                 fontsize=10, y=TITLE_Y)
    fig.subplots_adjust(left=0.12, right=0.97, top=0.93, bottom=0.09)
    _save(fig, path)
    return {"accessible_share": share, "inaccessible_area_mm2": by, "regions": acc.get("regions") or [],
            "n_regions": acc.get("n_regions", 0), "tilt_deg": acc.get("tilt_deg")}


def _regions_table(regions: list, limit: int = 10) -> str:
    """The largest left-out regions as an HTML table (reason, area, vertices, bounding box)."""
    rows = "".join(f"<tr><td>{_html.escape(str(r.get('reason')))}</td><td>{r.get('area_mm2', 0):.1f}</td>"
                   f"<td>{r.get('n_vertices', 0)}</td><td>{_html.escape(_fmt_box(r))}</td></tr>"
                   for r in regions[:limit])
    return ("<table><tr><th>reason</th><th>area [mm^2]</th><th>vertices</th><th>bounding box [mm] (scan frame)</th></tr>"
            f"{rows}</table>")


def _fmt_box(r: dict) -> str:
    lo, hi = r.get("bbox_min_mm") or [], r.get("bbox_max_mm") or []
    return " .. ".join("(" + ", ".join(f"{v:.1f}" for v in b) + ")" for b in (lo, hi))


@dataclass(frozen=True)
class RobotLimits:
    """What the joints plot needs of a robot model, small enough to hand to the plot worker:
    joint names, (J,) limits (rad, rad/s, rad/s^2; metres for a prismatic joint) and which joints
    are prismatic."""

    joint_names: tuple
    q_min_rad: np.ndarray
    q_max_rad: np.ndarray
    qd_max_rad_s: np.ndarray
    qdd_max_rad_s2: np.ndarray
    prismatic: tuple

    @classmethod
    def of(cls, robot, n: int) -> "RobotLimits | None":
        """The limits of a robot model with ``n`` joints (None stays None)."""
        if robot is None or isinstance(robot, RobotLimits):
            return robot
        lim = robot_limits(robot, n)
        names = tuple(getattr(robot, "joint_names", None) or ())
        return cls(names, lim["q_min"], lim["q_max"], lim["qd_max"], lim["qdd_max"], tuple(_joint_kinds(robot, n)))


def _joint_kinds(robot, n: int) -> list[bool]:
    """True for a prismatic joint (metres), from the pinocchio model when there is one."""
    if isinstance(getattr(robot, "prismatic", None), tuple) and len(robot.prismatic) == n:
        return list(robot.prismatic)
    try:
        kinds = [robot.pin_model.joints[j + 1].shortname() for j in range(n)]
        return [k.startswith("JointModelP") and not k.startswith("JointModelPlanar") for k in kinds]
    except Exception:
        return [False] * n


def robot_limits(robot, n: int) -> dict:
    """q_min, q_max, qd_max, qdd_max (J,) of a robot model (NaN when unknown)."""
    nan = np.full(n, np.nan)
    out = {}
    for key, names in (("q_min", ("q_min_rad",)), ("q_max", ("q_max_rad",)),
                       ("qd_max", ("qd_max_rad_s",)), ("qdd_max", ("qdd_max_rad_s2",))):
        v = None
        for nm in names:
            if getattr(robot, nm, None) is not None:
                v = np.asarray(getattr(robot, nm), np.float64).reshape(-1)
        out[key] = v if v is not None and len(v) == n else nan
    return out


def envelope(t: np.ndarray, y: np.ndarray, n_bins: int = ENVELOPE_BINS):
    """A long series as few points that draw the same line at plot resolution: per time bin its
    minimum and maximum (at the bin's first and last time).  t: (K,) non-decreasing; y: (K,) or
    (K, J).  Returns ``(t2, y2)`` (2 x bins rows); the series itself when it is short."""
    if len(t) <= 2 * n_bins:
        return t, y
    b = np.minimum(((t - t[0]) / max(t[-1] - t[0], 1e-30) * n_bins).astype(np.int64), n_bins - 1)
    start = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
    stop = np.r_[start[1:], len(t)] - 1
    lo, hi = np.minimum.reduceat(y, start, axis=0), np.maximum.reduceat(y, start, axis=0)
    t2 = np.stack([t[start], t[stop]], axis=1).reshape(-1)
    y2 = np.stack([lo, hi], axis=1).reshape((-1,) + y.shape[1:])
    return t2, y2


def plot_joints(traj, robot, robot_name: str | None, path: Path) -> dict:
    """Joint positions, velocities and accelerations as shares of their limits (three axes, one
    line per joint; 1 = at the limit, red dashed); returns the key numbers and, per joint, the
    range of its position (deg or mm) and its peak velocity and acceleration (per second).
    Without limits a joint's curves are scaled by their own peak and the legend says so."""
    q = traj.q_rad
    n = q.shape[1]
    lim = robot_limits(robot, n) if robot is not None else {k: np.full(n, np.nan) for k in ("q_min", "q_max", "qd_max", "qdd_max")}
    prism = _joint_kinds(robot, n) if robot is not None else [False] * n
    tv, v, ta, a = finite_differences(traj.t_s, q)
    names = list(getattr(robot, "joint_names", None) or [f"q{j + 1}" for j in range(n)])
    mid, half = (lim["q_max"] + lim["q_min"]) / 2, (lim["q_max"] - lim["q_min"]) / 2
    shares = (("position", traj.t_s, (q - mid) / half, "q"),
              ("velocity (finite diff.)", tv, v / lim["qd_max"], "qd"),
              ("acceleration (finite diff.)", ta, a / lim["qdd_max"], "qdd"))
    fig = figure(12, 8)
    axes = fig.subplots(3, 1, sharex=True)
    numbers = {"duration_s": float(traj.t_s[-1] - traj.t_s[0]), "robot": robot_name}
    unlimited = set()
    for ax, (title, t, y, key) in zip(axes, shares):
        y = np.array(y, np.float64)
        for j in range(n):                    # no limit known: the joint's own peak is 1
            if not np.isfinite(y[:, j]).all():
                raw = {"q": q[:, j], "qd": v[:, j], "qdd": a[:, j]}[key]
                peak = float(np.max(np.abs(raw))) if len(raw) else 0.0
                y[:, j] = raw / peak if peak > 0 else 0.0
                unlimited.add(names[j])
        if len(t):
            te, ye = envelope(t, y)
            for j in range(n):
                ax.plot(te, ye[:, j], lw=0.7, color=f"C{j % 10}", label=names[j])
        for bound in (-1.0, 1.0):
            ax.axhline(bound, color="r", ls="--", lw=0.8)
        finite = [float(np.max(np.abs(y[:, j]))) for j in range(n) if names[j] not in unlimited and len(y)]
        numbers[{"q": "position_use", "qd": "velocity_max_ratio", "qdd": "acceleration_max_ratio"}[key]] = \
            max(finite) if finite else None
        ax.set_ylim(-1.15, 1.15)
        ax.set_ylabel(f"{title.split()[0]} / limit", fontsize=9)
        ax.set_title(title, fontsize=10, loc="left", y=TITLE_Y)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
    contact = traj.kind == 0
    if len(traj.t_s) > 1 and contact.any():
        grind = (contact[1:] & contact[:-1]).astype(np.int8)  # intervals between two contact rows
        edges = np.diff(np.r_[0, grind, 0])
        t0, t1 = traj.t_s[:-1][edges[:-1] == 1], traj.t_s[1:][edges[1:] == -1]
        spans = list(zip(t0, t1 - t0))
        for ax in axes:                       # shade the grinding (contact) stretches: one bar collection
            ax.broken_barh(spans, (0, 1), color="0.92", lw=0, zorder=0, transform=ax.get_xaxis_transform())
    axes[0].legend(fontsize=8, ncol=n, loc="upper right", framealpha=0.8)
    axes[-1].set_xlabel("t [s]")
    note = f"; scaled by their own peak (no limit known): {', '.join(sorted(unlimited))}" if unlimited else ""
    fig.suptitle(f"Joints of {robot_name or 'the robot'} along trajectory.csv as shares of their limits "
                 f"(position: of the half range about its middle); red dashed: limits; grey: grinding{note}",
                 fontsize=10)
    fig.subplots_adjust(left=0.07, right=0.99, top=0.92, bottom=0.07, hspace=0.22)
    _save(fig, path)
    per_joint = []
    for j in range(n):
        s, unit = (1 / MM, "mm") if prism[j] else (180 / np.pi, "deg")
        per_joint.append({"joint": names[j], "unit": unit,
                          "min": float(q[:, j].min() * s), "max": float(q[:, j].max() * s),
                          "limit_min": float(lim["q_min"][j] * s), "limit_max": float(lim["q_max"][j] * s),
                          "velocity_peak": float(np.max(np.abs(v[:, j])) * s) if len(v) else 0.0,
                          "velocity_limit": float(lim["qd_max"][j] * s),
                          "acceleration_peak": float(np.max(np.abs(a[:, j])) * s) if len(a) else 0.0,
                          "acceleration_limit": float(lim["qdd_max"][j] * s)})
    numbers["per_joint"] = per_joint
    return numbers


def plot_stages(stages: dict, path: Path) -> dict:
    items = [(k, float(v)) for k, v in stages.items() if k != "total" and isinstance(v, (int, float))]
    total = stages.get("total")
    fig = figure(7, 0.32 * len(items) + 1.4)
    ax = fig.subplots()
    names = [k for k, _ in items][::-1]
    vals = [v for _, v in items][::-1]
    ax.barh(names, vals, color="C0")
    for y, v in enumerate(vals):
        ax.text(v, y, f" {v:.3g} s", va="center", fontsize=8)
    ax.set_xlabel("wall time [s]")
    ax.set_title(f"Stage times (total {total:.3g} s)" if isinstance(total, (int, float)) else "Stage times", fontsize=10, y=TITLE_Y)
    ax.set_xlim(0, max(vals) * 1.25 if vals else 1)
    ax.tick_params(labelsize=8)
    h = fig.get_figheight()
    fig.subplots_adjust(left=0.25, right=0.97, top=1 - 0.45 / h, bottom=0.55 / h)
    _save(fig, path)
    return {"total_s": total, "n_stages": len(items)}


# ----------------------------------------------------------------------------- report.html
def _flat(d, prefix: str = "", depth: int = 0, limit: int = 40) -> list[tuple[str, str]]:
    rows = []
    if not isinstance(d, dict):
        return rows
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict) and depth < 1:
            rows += _flat(v, name + ".", depth + 1, limit)
        elif isinstance(v, bool) or isinstance(v, (int, str)):
            rows.append((name, str(v)))
        elif isinstance(v, float):
            rows.append((name, f"{v:.6g}"))
        elif isinstance(v, list) and len(v) <= 6 and all(isinstance(x, (int, float)) for x in v):
            rows.append((name, ", ".join(f"{x:.4g}" for x in v)))
        if len(rows) >= limit:
            break
    return rows


def _table(rows) -> str:
    return "<table>" + "".join(f"<tr><th>{_html.escape(k)}</th><td>{_html.escape(v)}</td></tr>" for k, v in rows) + "</table>"


def report_html(out: Path, report: dict, numbers: dict, plots: list[tuple[str, Path]], notes: dict,
                files: Path | None = None) -> str:
    """The page of the output folder ``out`` (as named to the reader); ``files``: where its files
    are now (default ``out``; a run's staging folder)."""
    files = out if files is None else files
    inp = report.get("input") or {}
    key = []
    if inp:
        key.append(("input", f"{inp.get('path')} ({inp.get('n_points', '?')} points, {inp.get('units', '?')})"))
    m = numbers.get("pass_metrics") or {}
    if m:
        for k in ("step_set_mm", "step_mean_mm", "step_max_dev_mm", "line_width_set_mm", "line_width_mean_mm",
                  "line_width_max_dev_mm"):
            if m.get(k) is not None:
                key.append((k.replace("_", " "), f"{m[k]:.4f}"))
    rm = numbers.get("removal") or {}
    if isinstance(rm.get("within_10pct"), (int, float)):
        key.append(("removal (surface >= d_w/2 from the rim)",
                    f"{100 * rm['within_10pct']:.2f}% within +-10% of nominal, {100 * rm['above_1_5x']:.2f}% above 1.5x, "
                    f"{100 * rm['below_0_5x']:.2f}% below 0.5x ({rm.get('times')})"))
    ac = numbers.get("accessibility") or {}
    if isinstance(ac.get("accessible_share"), (int, float)):
        key.append(("accessible for the tool", f"{100 * ac['accessible_share']:.2f}% of the surface "
                    f"({ac.get('n_regions', 0)} regions left out, tilt {ac.get('tilt_deg')} deg)"))
    h = numbers.get("hole_fill") or {}
    if h:
        key.append(("hole fill", f"{h['n']} points; mean |d| {h['mean_abs_mm']:.4f} mm, max {h['max_abs_mm']:.4f} mm "
                                 f"to the {h['against']}"))
    j = numbers.get("joints") or {}
    if j:
        key.append(("motion", f"{j['duration_s']:.2f} s on {j.get('robot')}"))
        for k, label in (("velocity_max_ratio", "max |joint velocity| / limit (finite diff. of the rows)"),
                         ("acceleration_max_ratio", "max |joint acceleration| / limit (finite diff. of the rows)")):
            if j.get(k) is not None:
                key.append((label, f"{j[k]:.3f}"))
    timing = report.get("timing") or {}
    for k, label, fmt in (("cycle_time_s", "cycle time [s]", "{:.2f}"),
                          ("max_velocity_ratio_grid", "max joint velocity / limit (robot stage, fine grid)", "{:.3f}"),
                          ("max_acceleration_ratio_grid", "max joint acceleration / limit (robot stage, fine grid)",
                           "{:.3f}")):
        if isinstance(timing.get(k), (int, float)):
            key.append((label, fmt.format(timing[k])))
    feas = report.get("feasibility") or {}
    if "feasible" in feas:
        key.append(("feasible", f"{feas['feasible']} ({len(feas.get('failures') or [])} failures listed)"))
    st = report.get("stages") or {}
    if isinstance(st.get("total"), (int, float)):
        key.append(("total time", f"{st['total']:.3f} s"))
    links = ['3D preview: <a href="preview.html">preview.html</a> (written by <code>--html OUT/preview.html</code>, '
             f"or <code>helmetcam preview {_html.escape(str(out))}</code> to serve it)"]
    for name in ( "report.json", "toolpath.csv", "trajectory.csv", "surface.ply", "cloud_repaired.ply"):
        if (files / name).is_file():
            links.append(f'<a href="{name}">{name}</a>')
    for post, info in (report.get("programs") or {}).items():
        if isinstance(info, dict) and info.get("main"):
            links.append(f'<a href="programs/{_html.escape(post)}/{_html.escape(info["main"])}">{_html.escape(post)}: '
                         f'{_html.escape(info["main"])}</a>')
    sections = []
    for title in ("repair", "plan", "accessibility", "feasibility", "timing", "cell", "removal"):
        rows = _flat(report.get(title) or {})
        if rows:
            sections.append(f"<details><summary>{title}</summary>{_table(rows)}</details>")
    joints = ""
    if j.get("per_joint"):
        head = ("joint", "position min / max", "limits", "peak velocity / limit", "peak acceleration / limit")
        body = "".join(
            "<tr>" + "".join(f"<td>{_html.escape(c)}</td>" for c in (
                r["joint"], f"{r['min']:.1f} / {r['max']:.1f} {r['unit']}",
                f"{r['limit_min']:.0f} / {r['limit_max']:.0f} {r['unit']}",
                f"{r['velocity_peak']:.1f} / {r['velocity_limit']:.0f} {r['unit']}/s",
                f"{r['acceleration_peak']:.0f} / {r['acceleration_limit']:.0f} {r['unit']}/s²")) + "</tr>"
            for r in j["per_joint"])
        joints = ("<h2>Joints</h2><table><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"
                  + body + "</table>")
    figs = "".join(f'<figure><a href="{p.name}"><img src="{p.name}" alt="{_html.escape(t)}"></a>'
                   f"<figcaption>{_html.escape(t)}</figcaption></figure>" for t, p in plots)
    if ac.get("regions"):
        figs += f"<h3>Regions left out for the tool (largest first)</h3>{_regions_table(ac['regions'])}"
    missing = "".join(f"<li><b>{_html.escape(k)}</b>: {_html.escape(v)}</li>" for k, v in notes.items())
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>helmetcam report: {_html.escape(out.name)}</title>
<style>
body {{ font: 14px/1.4 sans-serif; margin: 1.5em auto; max-width: 1200px; padding: 0 1em; color: #222; }}
table {{ border-collapse: collapse; margin: 0.4em 0; }}
th, td {{ border: 1px solid #ccc; padding: 3px 8px; text-align: left; }}
th {{ background: #f3f3f3; font-weight: normal; }}
img {{ max-width: 100%; height: auto; box-sizing: border-box; border: 1px solid #ddd; }}
figure {{ margin: 1em 0; }}
</style></head><body>
<h1>helmetcam report: {_html.escape(str(out))}</h1>
<h2>Key numbers</h2>
{_table(key)}
<p>{' &middot; '.join(links)}</p>
{joints}
{f'<h2>Not plotted</h2><ul>{missing}</ul>' if missing else ''}
<h2>Plots</h2>
{figs}
<h2>Report sections</h2>
{''.join(sections)}
</body></html>
"""


# ----------------------------------------------------------------------------- drawing, here or in a worker
def _plot_passes(tp, step_mm, width_mm, path: Path) -> dict:
    """Step and line width of ``tp`` measured and drawn (report_step_linewidth.png)."""
    m = pass_metrics(tp, None if width_mm is None else width_mm * MM)
    return plot_pass_metrics(m, step_mm, width_mm, path)


def _plot_hole_fill_of(fill_m, surface, cloud_m, path: Path) -> dict:
    """The hole-fill points measured (against ``surface``, else the cloud ``cloud_m``) and drawn."""
    return plot_hole_fill(*_hole_fill_args(fill_m, surface, cloud_m), path)


def _plot_removal(removal_ply, report: dict, surface, result, path: Path) -> dict:
    return plot_removal(removal_ply, report, path, surface, result)


PLOTS = {"passes": _plot_passes, "hole_fill": _plot_hole_fill_of, "joints": plot_joints, "removal": _plot_removal,
         "accessibility": plot_accessibility, "stages": plot_stages}


def draw_png(kind: str, args: tuple) -> tuple[bytes, dict]:
    """Plot ``kind`` of ``PLOTS`` drawn from ``args``: ``(PNG bytes, its key numbers)``."""
    import tempfile
    with tempfile.TemporaryDirectory(prefix="helmetcam-plot-") as d:
        path = Path(d) / "plot.png"
        numbers = PLOTS[kind](*args, path)
        return path.read_bytes(), numbers


def _warm_up() -> None:
    """The worker's first task: the imports the plots need, while the run still computes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401
    from scipy.spatial import cKDTree  # noqa: F401

    from ..plan import metrics  # noqa: F401
    from . import scene  # noqa: F401
    figure(1, 1)
    import open3d  # noqa: F401  (the hole-fill distances)


class PlotWorker:
    """One background process (spawn) that draws the report's plots while the run goes on.

    ``submit(name, kind, args_of)`` hands plot ``kind`` over (``args_of()`` gives its arguments,
    called only the first time a name is submitted, so the run can submit a plot early and
    ``write_report`` later finds it given); ``result(name)`` waits for ``(PNG bytes, numbers)``.
    A plot the worker could not draw is drawn in this process (a real error then raises here).
    The process ends with ``close()`` or when the worker is dropped.
    """

    def __init__(self):
        import multiprocessing
        import weakref
        from concurrent.futures import ProcessPoolExecutor
        self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
        self._jobs: dict = {}
        self._pool.submit(_warm_up)
        weakref.finalize(self, self._pool.shutdown, wait=False, cancel_futures=True)

    @classmethod
    def start(cls) -> "PlotWorker | None":
        """A worker, or None where this process may not start one (a daemonic process, e.g. a
        batch worker) or starting it fails."""
        import multiprocessing
        if multiprocessing.current_process().daemon:
            return None
        try:
            return cls()
        except (OSError, RuntimeError, AssertionError):
            return None

    def __contains__(self, name: str) -> bool:
        return name in self._jobs

    def submit(self, name: str, kind: str, args_of) -> None:
        if name not in self._jobs:
            args = tuple(args_of())
            try:
                fut = self._pool.submit(draw_png, kind, args)
            except RuntimeError:           # the process is gone (BrokenProcessPool): drawn here later
                fut = None
            self._jobs[name] = (kind, args, fut)

    def result(self, name: str) -> tuple[bytes, dict]:
        kind, args, fut = self._jobs[name]
        if fut is None:
            return draw_png(kind, args)
        try:
            return fut.result()
        except Exception:                  # noqa: BLE001 (the worker died or failed: draw it here)
            return draw_png(kind, args)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def _passes_args(plan: dict, tp) -> tuple:
    return (tp, _set_value(plan, ("step_mm", "step_set_mm", "d_mm")),
            _set_value(plan, ("line_width_mm", "line_width_set_mm", "dw_mm")))


def _joints_args(traj, robot, name) -> tuple:
    return traj, RobotLimits.of(robot, traj.q_rad.shape[1]), name


def _hole_fill_args(fill, surface=None, cloud_m=None) -> tuple:
    """(signed distances (K,) m, what they were measured against) of the hole-fill points."""
    if surface is not None:
        return hole_fill_distances(fill, surface=surface), "fitted surface"
    return hole_fill_distances(fill, cloud_m=cloud_m), "local plane of the repaired cloud"


def submit_run_plots(worker: PlotWorker, report: dict, inputs: ReportInputs, robot_name: str | None) -> None:
    """Hand the worker the plots of a run that need only its data in memory (step and line width,
    hole fill, joints, removal map), as soon as the run has it (a plot already given is not given again);
    ``write_report(..., worker=worker)`` then uses them.  report: the run's report so far (``plan``)."""
    if inputs.toolpath is not None and report.get("plan") is not None:
        worker.submit("report_step_linewidth.png", "passes", lambda: _passes_args(report["plan"], inputs.toolpath))
    if inputs.hole_fill_m is not None and len(inputs.hole_fill_m) and inputs.surface is not None:
        worker.submit("report_hole_fill.png", "hole_fill", lambda: (inputs.hole_fill_m, inputs.surface, None))
    if inputs.trajectory is not None and inputs.robot is not None:
        worker.submit("report_joints.png", "joints", lambda: _joints_args(inputs.trajectory, inputs.robot, robot_name))
    if inputs.removal is not None and inputs.surface is not None and report.get("removal") is not None:
        worker.submit("report_removal.png", "removal", lambda: (None, dict(report), inputs.surface, inputs.removal))


def write_report(out_dir, progress: Progress = QUIET, robot_loader=None,
                 inputs: ReportInputs | None = None, worker: PlotWorker | None = None,
                 shown_as=None) -> list[Path]:
    """Write the plots and ``OUT/report.html`` for an output folder; returns the files written.

    Each plot is made when its inputs exist; what could not be plotted is listed in report.html.
    robot_loader: name -> robot model (default ``helmetcam.robot.models.load_robot``), for tests.
    inputs: the run's data in memory (``ReportInputs``; what it holds is not read from OUT).
    worker: a ``PlotWorker`` that draws the plots (those the run submitted early are taken as
    they are); without one they are drawn here.  shown_as: the folder named on the page (default
    ``out_dir``; a run writes its report into its staging folder).
    Raises InputError when ``out_dir`` is not a folder.
    """
    import contextlib
    inputs = inputs or ReportInputs()
    out = Path(out_dir)
    if not out.is_dir():
        raise InputError(f"{out}: no such folder; give the output folder of `helmetcam run`")
    report = read_report(out)
    numbers: dict = {}
    notes: dict = {}
    plots: list[tuple[str, Path]] = []
    plan = report.get("plan") or {}
    pending: dict = {}

    def timed(name):
        return progress.stage(name) if worker is None else contextlib.nullcontext()

    def draw(key: str, path: Path, kind: str, args_of) -> None:
        """numbers[key] from plot ``kind`` drawn into ``path``: here, or by the worker."""
        if worker is None:
            numbers[key] = PLOTS[kind](*args_of(), path)
        else:
            worker.submit(path.name, kind, args_of)
            pending[key] = path

    if (out / "toolpath.csv").is_file():
        with timed("report.passes"):
            tp = inputs.toolpath if inputs.toolpath is not None else read_toolpath_csv(out / "toolpath.csv")
            p = out / "report_step_linewidth.png"
            draw("pass_metrics", p, "passes", lambda: _passes_args(plan, tp))
            plots.append(("step and line-width deviation along each pass", p))
    else:
        notes["step and line width"] = "no toolpath.csv"

    fill_p = out / "hole_fill.ply"
    if inputs.hole_fill_m is not None or fill_p.is_file():
        fill = inputs.hole_fill_m
        if fill is None:
            try:
                fill = read_cloud_ply(fill_p).points_m
            except InputError:
                fill = np.zeros((0, 3))
        if len(fill):
            with timed("report.hole_fill"):
                if inputs.surface is not None or (out / "surface.ply").is_file():
                    def args_of():
                        surf = inputs.surface if inputs.surface is not None else read_surface_ply(out / "surface.ply")
                        return fill, surf, None
                else:
                    def args_of():
                        return fill, None, read_cloud_ply(out / "cloud_repaired.ply").points_m
                p = out / "report_hole_fill.png"
                draw("hole_fill", p, "hole_fill", args_of)
                plots.append(("distance of the hole-fill points to the fitted surface", p))
        else:
            notes["hole fill"] = "no holes were filled (hole_fill.ply holds no points)"
    else:
        notes["hole fill"] = "no hole_fill.ply"

    if inputs.trajectory is not None or (out / "trajectory.csv").is_file():
        with timed("report.joints"):
            traj = inputs.trajectory if inputs.trajectory is not None else read_trajectory_csv(out / "trajectory.csv")
            name = (report.get("cell") or {}).get("robot")
            robot = inputs.robot
            if robot is None and name:
                try:
                    loader = robot_loader
                    if loader is None:
                        from ..robot.models import load_robot as loader
                    robot = loader(name)
                except (ImportError, InputError) as exc:
                    notes["joint limits"] = f"robot {name!r} not available ({exc}); limits not drawn"
            elif robot is None:
                notes["joint limits"] = "report.json names no robot; limits not drawn"
            p = out / "report_joints.png"
            draw("joints", p, "joints", lambda: _joints_args(traj, robot, name))
            plots.append(("joint positions, velocities and accelerations against their limits", p))
    else:
        notes["joints"] = "no trajectory.csv"

    if (out / "removal.ply").is_file():
        with timed("report.removal"):
            p = out / "report_removal.png"
            draw("removal", p, "removal", lambda: (out / "removal.ply", report, inputs.surface, inputs.removal))
            plots.append(("material removal: depth map and histogram (depth / nominal)", p))
    else:
        notes["removal"] = "no removal.ply (`helmetcam removal OUT` makes it)"

    if ((out / "inaccessible.ply").is_file() or (out / "excluded.csv").is_file()) and (out / "surface.ply").is_file():
        with timed("report.accessibility"):
            p = out / "report_accessibility.png"
            draw("accessibility", p, "accessibility", lambda: (out, report))
            plots.append(("surface left out (red: the disc would gouge, blue: the grinder body hits, black: rows "
                          "the robot cannot run, excluded.csv)", p))
    elif report.get("accessibility"):
        numbers["accessibility"] = report["accessibility"]

    stages = report.get("stages") or {}
    if any(k != "total" for k in stages):
        p = out / "report_stages.png"
        draw("stages", p, "stages", lambda: (stages,))
        plots.append(("stage times", p))
    else:
        notes["stage times"] = "report.json has no stages"

    if pending:
        with progress.stage("report.wait"):         # the worker's plots (mostly drawn while the run went on)
            for key, path in pending.items():
                png, numbers[key] = worker.result(path.name)
                atomic_write_bytes(path, png)
    html_p = out / "report.html"
    atomic_write_text(html_p, report_html(Path(shown_as) if shown_as is not None else out, report, numbers, plots,
                                          notes, files=out))
    progress.say(f"wrote {Path(shown_as) / html_p.name if shown_as is not None else html_p} ({len(plots)} plots)")
    return [p for _, p in plots] + [html_p]
