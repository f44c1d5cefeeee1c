"""Scanner simulation with ground truth: ``helmetcam synth SHAPE -o scan.ply``.

Simulates a structured-light scan of a shell on a bracket on a turntable, like the paper's
(0.05 mm single-frame accuracy, 210 x 130 mm field of view at 150-400 mm, three turns):

* the part's outer surface seen from ``n_views`` camera poses on three turntable turns at
  different elevations; each view samples the surface points it sees (in its field of view and
  facing it), so overlaps give a non-uniform density; points merged from all views;
* Gaussian noise (``noise_mm``, mostly along the line of sight);
* round marker stickers (diameter ``marker_min_mm``..``marker_max_mm``): no points under a
  sticker, a messy noisy raised ring around it; some stickers near the part's real rim;
* the support bracket (four posts and a frame under the rim, with a gap to the part) and the
  turntable top, and sparse outliers.

Beside ``scan.ply`` (binary PLY, millimetres) it writes ``scan.truth.json`` (shape, placement,
markers, noise, counts; enough to rebuild the exact surface with ``truth_surface``) and
``scan.labels.npy`` (uint8 per point: see ``LABELS``).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .io import MM, atomic_write_bytes, atomic_write_text, ply_bytes
from .progress import QUIET, Progress
from .shapes import SHAPES, TrueSurface, shape_from_params, true_surface

LABELS = {"part": 0, "marker_edge": 1, "bracket": 2, "table": 3, "outlier": 4}


@dataclass(frozen=True)
class SynthOptions:
    """Scanner simulation settings (lengths in mm at this edge; converted to metres inside)."""

    shape: str = "hemisphere"
    seed: int = 0
    n_points: int = 200_000          # about this many points in the whole scan
    noise_mm: float = 0.05           # single-frame accuracy (1 sigma)
    n_markers: int = 20
    marker_min_mm: float = 5.0       # sticker diameters
    marker_max_mm: float = 10.0
    near_rim_markers: int = 3        # of n_markers, placed 6-12 mm from the real rim
    n_views: int = 36                # three turntable turns x 12 stops
    clutter: bool = True             # bracket and table
    bracket_gap_mm: float = 4.0      # gap between bracket tops and the part's rim
    outlier_fraction: float = 0.002
    pose: str = "turntable"          # "turntable": upright, random yaw and offset; "identity"


@dataclass(frozen=True)
class SynthScan:
    """The simulated scan in memory: points (N,3) metres, labels (N,) uint8, truth dict, surface."""

    points_m: np.ndarray
    labels: np.ndarray
    truth: dict
    surface: TrueSurface


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _place_markers(ts: TrueSurface, opt: SynthOptions, rng) -> list[dict]:
    """Marker centres (frame, m), normals and radii: non-overlapping; some near the real rim."""
    pool_p, pool_n, _, _ = ts.sample(20000, rng)
    d_rim = ts.distance_to_rim(pool_p)
    markers: list[dict] = []
    n_near = min(opt.near_rim_markers, opt.n_markers)
    tries = 0
    while len(markers) < opt.n_markers and tries < 20000:
        tries += 1
        r = rng.uniform(opt.marker_min_mm, opt.marker_max_mm) / 2 * MM
        near = len(markers) < n_near
        lo, hi = ((r + 3.5 * MM, r + 7.0 * MM) if near else (r + 12 * MM, np.inf))
        cand = np.flatnonzero((d_rim > lo) & (d_rim < hi))
        if not len(cand):
            continue
        i = rng.choice(cand)
        c = pool_p[i]
        if any(np.linalg.norm(c - m["c"]) < r + m["r"] + 6 * MM for m in markers):
            continue
        # a wobbly outline: the sticker edge is not a perfect circle in the scan
        harmonics = rng.normal(0, 0.04, 4)
        markers.append({"c": c, "n": pool_n[i], "r": r, "harm": harmonics, "phase": rng.uniform(0, 2 * np.pi, 4),
                        "near_rim": near})
    if len(markers) < opt.n_markers:
        raise InputError(f"cannot place {opt.n_markers} markers of {opt.marker_min_mm}-{opt.marker_max_mm} mm "
                         f"on {opt.shape}; ask for fewer markers (--markers)")
    return markers


def _marker_radius_at(m, p):
    """Local sticker radius (m) in the direction of each point p around marker m."""
    d = p - m["c"]
    n = m["n"]
    e1 = np.cross(n, [0.3, 0.5, 0.8])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    ang = np.arctan2(d @ e2, d @ e1)
    k = np.arange(1, 5)
    wob = (m["harm"][None, :] * np.cos(k[None, :] * ang[:, None] + m["phase"][None, :])).sum(1)
    return m["r"] * (1 + wob), np.linalg.norm(d, axis=1)


def _views(ts: TrueSurface, opt: SynthOptions, rng, centre, size):
    """Camera positions (V,3) and viewing directions (V,3) on three turntable turns."""
    per_turn = max(1, opt.n_views // 3)
    elev = np.deg2rad([20.0, 42.0, 68.0])
    cams, dirs = [], []
    dist = 0.30 + 0.5 * size  # stand off so the field of view covers a good part of the shell
    for k, e in enumerate(elev):
        for j in range(per_turn):
            az = 2 * np.pi * (j + 0.5 * k) / per_turn + rng.normal(0, 0.05)
            look = centre + np.array([0, 0, 0.25 * size * (k - 1)])
            cam = look + dist * np.array([np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.sin(e)])
            cams.append(cam)
            dd = look - cam
            dirs.append(dd / np.linalg.norm(dd))
    return np.array(cams), np.array(dirs), dist


def _visible(points, normals, cam, view_dir, dist):
    """Points a camera sees: inside a 210 x 130 mm field of view (at the stand-off, scaled) and facing it."""
    to_cam = cam - points
    rng_ = np.linalg.norm(to_cam, axis=1)
    facing = np.einsum("ij,ij->i", normals, to_cam) / rng_ > np.cos(np.deg2rad(72))
    # angular field: half-angles from 210 x 130 mm at 300 mm, widened with the stand-off ratio
    up = np.array([0, 0, 1.0]) - view_dir[2] * view_dir
    up /= np.linalg.norm(up)
    side = np.cross(view_dir, up)
    rel = points - cam
    depth = rel @ view_dir
    half_w = np.tan(np.arctan(0.105 / 0.30)) * 1.8
    half_h = np.tan(np.arctan(0.065 / 0.30)) * 2.4
    inside = (np.abs(rel @ side) < half_w * depth) & (np.abs(rel @ up) < half_h * depth)
    return facing & inside & (depth > 0)


def simulate(opt: SynthOptions, progress: Progress = QUIET) -> SynthScan:
    """Simulate one scan (see the module docstring).  Deterministic for a given ``opt.seed``."""
    if opt.shape not in SHAPES:
        raise InputError(f"unknown shape {opt.shape!r}; choose one of {', '.join(SHAPES)}")
    if not (0 < opt.marker_min_mm <= opt.marker_max_mm):
        raise InputError("marker sizes must satisfy 0 < --marker-min-mm <= --marker-max-mm")
    if opt.n_points < 1000:
        raise InputError("--points must be at least 1000")
    rng = np.random.default_rng(opt.seed)
    if opt.pose == "turntable":
        T = np.eye(4)
        T[:3, :3] = _rot_z(rng.uniform(0, 2 * np.pi))
        T[:3, 3] = [rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.08]
    elif opt.pose == "identity":
        T = np.eye(4)
    else:
        raise InputError(f"unknown pose {opt.pose!r}; use turntable or identity")
    ts = true_surface(opt.shape, T)
    with progress.stage("synth.surface"):
        verts, _ = ts.mesh(40, 120)
        lo, hi = verts.min(0), verts.max(0)
        size = float(np.linalg.norm(hi - lo))
        centre = (lo + hi) / 2
        markers = _place_markers(ts, opt, rng)
        cams, dirs, dist = _views(ts, opt, rng, centre, size)

    n_clutter_target = int(0.12 * opt.n_points) if opt.clutter else 0
    n_part_target = opt.n_points - n_clutter_target - int(opt.outlier_fraction * opt.n_points)

    with progress.stage("synth.views"):
        # calibrate the per-view sample count so the merged part has about n_part_target points
        pilot_p, pilot_n, _, _ = ts.sample(20000, rng)
        cover = sum(_visible(pilot_p, pilot_n, c, d, dist).mean() for c, d in zip(cams, dirs))
        per_view = int(np.ceil(n_part_target / max(cover, 1e-6) * 1.08))  # markers remove some
        chunks_p, chunks_lab = [], []
        for c, d in progress.iter(list(zip(cams, dirs)), "synth.views"):
            p, n, _, _ = ts.sample(per_view, rng)
            vis = _visible(p, n, c, d, dist)
            p, n = p[vis], n[vis]
            sight = p - c
            sight /= np.linalg.norm(sight, axis=1, keepdims=True)
            # noise: mostly along the line of sight, a little across
            e = rng.normal(0, opt.noise_mm * MM, (len(p), 1)) * sight \
                + rng.normal(0, 0.3 * opt.noise_mm * MM, (len(p), 3))
            lab = np.zeros(len(p), np.uint8)
            keep = np.ones(len(p), bool)
            for m in markers:
                near = np.linalg.norm(p - m["c"], axis=1) < 2.5 * m["r"] + 2 * MM
                if not near.any():
                    continue
                r_loc, d_c = _marker_radius_at(m, p[near])
                idx = np.flatnonzero(near)
                keep[idx[d_c < r_loc]] = False
                ring_w = 0.8 * MM + 0.25 * m["r"]
                ring = (d_c >= r_loc) & (d_c < r_loc + ring_w)
                ri = idx[ring]
                # raised, noisy sticker edge: lifted along the normal, extra scatter, a few spikes
                fall = 1 - (d_c[ring] - r_loc[ring]) / ring_w
                lift = (0.08 + 0.12 * fall) * MM * rng.uniform(0.6, 1.4, len(ri))
                e[ri] += n[ri] * lift[:, None] + rng.normal(0, 1.5 * opt.noise_mm * MM, (len(ri), 3))
                spikes = ri[rng.random(len(ri)) < 0.04]
                e[spikes] += n[spikes] * rng.uniform(0.2, 0.6, (len(spikes), 1)) * MM
                lab[ri] = LABELS["marker_edge"]
            chunks_p.append((p + e)[keep])
            chunks_lab.append(lab[keep])
        part = np.concatenate(chunks_p)
        part_lab = np.concatenate(chunks_lab)

    pts = [part]
    labs = [part_lab]
    with progress.stage("synth.clutter"):
        if opt.clutter:
            bp, tp = _bracket_and_table(ts, opt, rng, n_clutter_target)
            pts += [bp, tp]
            labs += [np.full(len(bp), LABELS["bracket"], np.uint8), np.full(len(tp), LABELS["table"], np.uint8)]
        n_out = int(opt.outlier_fraction * opt.n_points)
        if n_out:
            lo_b = np.r_[lo[:2] - 0.05, lo[2] - 0.03]
            hi_b = hi + 0.05
            cand = rng.uniform(lo_b, hi_b, (n_out * 3, 3))
            cand = cand[ts.distance(cand) > 5 * MM][:n_out]
            pts.append(cand)
            labs.append(np.full(len(cand), LABELS["outlier"], np.uint8))
    points = np.concatenate(pts)
    labels = np.concatenate(labs)
    order = rng.permutation(len(points))
    points, labels = points[order], labels[order]

    truth = {
        "shape": opt.shape,
        "shape_params": SHAPES[opt.shape].params(),
        "units": "mm",
        "T_scan_shape": _T_mm(T),
        "noise_mm": opt.noise_mm,
        "seed": opt.seed,
        "options": asdict(opt),
        "markers": [{"centre_mm": (m["c"] / MM).tolist(), "normal": m["n"].tolist(),
                     "radius_mm": float(m["r"] / MM), "near_rim": bool(m["near_rim"])} for m in markers],
        "counts": {k: int((labels == v).sum()) for k, v in LABELS.items()},
        "n_points": int(len(points)),
        "area_mm2": ts.area_m2() / MM ** 2,
        "labels_file": "scan.labels.npy (uint8 per point: " + ", ".join(f"{v}={k}" for k, v in LABELS.items()) + ")",
    }
    return SynthScan(points, labels, truth, ts)


def _T_mm(T):
    Tm = np.array(T, float).copy()
    Tm[:3, 3] /= MM
    return Tm.tolist()


def _sample_box_surface(lo, hi, density_per_m2, rng):
    """Points on the side faces and top of an axis-aligned box (lo, hi: (3,) metres)."""
    ext = hi - lo
    faces = [(0, lo[0]), (0, hi[0]), (1, lo[1]), (1, hi[1]), (2, hi[2])]
    out = []
    for axis, val in faces:
        o = [i for i in range(3) if i != axis]
        area = ext[o[0]] * ext[o[1]]
        n = rng.poisson(area * density_per_m2)
        q = np.empty((n, 3))
        q[:, axis] = val
        q[:, o[0]] = rng.uniform(lo[o[0]], hi[o[0]], n)
        q[:, o[1]] = rng.uniform(lo[o[1]], hi[o[1]], n)
        out.append(q)
    return np.concatenate(out)


def _bracket_and_table(ts: TrueSurface, opt: SynthOptions, rng, n_target):
    """Bracket posts under the rim (gap ``bracket_gap_mm`` to the part) and the turntable top."""
    R = ts.T_frame_shape[:3, :3]
    tr = ts.T_frame_shape[:3, 3]
    rim = (ts.rim_points(720) - tr) @ R  # shape frame
    z_low = rim[:, 2].min()
    table_z = z_low - 0.06
    gap = opt.bracket_gap_mm * MM
    posts = []
    for ang in np.deg2rad([45, 135, 225, 315]):
        # the rim point in that direction; the post top sits ``gap`` below it
        k = np.argmin(np.abs(((np.arctan2(rim[:, 1], rim[:, 0]) - ang) + np.pi) % (2 * np.pi) - np.pi))
        c = rim[k] * np.array([0.97, 0.97, 1])
        top = rim[k, 2] - gap
        posts.append((np.r_[c[:2] - 0.006, table_z], np.r_[c[:2] + 0.006, top]))
    # a frame joining the posts well below the rim
    frame_z = table_z + 0.02
    body = []
    dens = 4.0e5  # points per m^2 on clutter (coarser than the part)
    for lo, hi in posts:
        body.append(_sample_box_surface(lo, hi, dens, rng))
    xs = [p[0][0] for p in posts] + [p[1][0] for p in posts]
    ys = [p[0][1] for p in posts] + [p[1][1] for p in posts]
    body.append(_sample_box_surface(np.array([min(xs), min(ys), frame_z - 0.008]),
                                    np.array([max(xs), min(ys) + 0.012, frame_z]), dens, rng))
    body.append(_sample_box_surface(np.array([min(xs), max(ys) - 0.012, frame_z - 0.008]),
                                    np.array([max(xs), max(ys), frame_z]), dens, rng))
    bracket = np.concatenate(body)
    # keep bracket points clear of the part: the gap must exist everywhere
    bracket_frame = bracket @ R.T + tr
    bracket = bracket_frame[ts.distance(bracket_frame) > gap]
    # turntable top: a disc, sampled to fill the rest of the clutter budget
    radius = 1.25 * np.abs(rim[:, :2]).max()
    n_table = max(n_target - len(bracket), 1000)
    rr = radius * np.sqrt(rng.random(n_table))
    aa = rng.uniform(0, 2 * np.pi, n_table)
    table = np.stack([rr * np.cos(aa), rr * np.sin(aa), table_z + rng.normal(0, opt.noise_mm * MM, n_table)], 1)
    return bracket, table @ R.T + tr


def truth_surface(truth: dict) -> TrueSurface:
    """Rebuild the exact surface (in the scan frame, metres) from a ``scan.truth.json`` dict."""
    T = np.array(truth["T_scan_shape"], float)
    T[:3, 3] *= MM
    return TrueSurface(shape_from_params(truth["shape_params"]), T)


def load_truth(scan_path: str | Path) -> tuple[dict, TrueSurface]:
    """Read ``<scan>.truth.json`` beside a synthetic scan: (truth dict, exact surface)."""
    p = Path(scan_path)
    tp = p.with_name(p.stem + ".truth.json")
    if not tp.is_file():
        raise InputError(f"{tp}: no ground truth beside the scan; make the scan with `helmetcam synth`")
    truth = json.loads(tp.read_text())
    return truth, truth_surface(truth)


def write_scan(scan: SynthScan, path: str | Path) -> list[Path]:
    """Write scan.ply (mm), scan.truth.json and scan.labels.npy; returns the written paths."""
    import io as _io

    p = Path(path)
    if p.suffix.lower() != ".ply":
        raise InputError(f"{p}: synth writes PLY; give an output name ending in .ply")
    atomic_write_bytes(p, ply_bytes(scan.points_m, single=True, comments=(
        "units mm", f"helmetcam synth {scan.truth['shape']} seed {scan.truth['seed']}")))
    tj = p.with_name(p.stem + ".truth.json")
    atomic_write_text(tj, json.dumps(scan.truth, indent=1) + "\n")
    buf = _io.BytesIO()
    np.save(buf, scan.labels)
    tl = p.with_name(p.stem + ".labels.npy")
    atomic_write_bytes(tl, buf.getvalue())
    return [p, tj, tl]
