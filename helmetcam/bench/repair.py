"""``helmetcam bench repair``: the scan repair against the targets of issue 3, on synthetic scans
with exact ground truth, side by side with Open3D's mesh hole filling on the same data.

Cases: the paper's hemisphere (R 100 mm, 0.05 mm noise, 20 markers of 5-10 mm) and the three
helmet styles (m1, pasgt, stahlhelm, with markers near the real rim); ``--quick``: hemisphere
only.  Plus the real scan ``shared/data/real/dac_scan.ply`` when the shared folder is present.

Measures (all distances to the exact true surface, ``TrueSurface.distance``):

* filled points: mean and 99th percentile distance (all holes, and the near-rim markers alone);
* holes: each true marker matched by a filled hole (centre within radius + 4 mm); the largest gap
  inside every marker region: the radius of the largest empty circle there, i.e. the largest
  distance from a true-surface probe (300k uniform samples of the exact surface) in the region
  to the nearest output point, against 2 x the median point spacing s (a global number: the
  median nearest-neighbour distance of the part's input points, label 0).  The region is what
  the repair is responsible for: the sticker disc (true radius) plus the surface the input
  covered and the repair deleted (probes whose nearest input point was removed as marker
  damage and lies within 2 s).  The scanner's own gaps are not counted, there or elsewhere:
  with random sampling about 10 % of the input surface is farther than 2 s from any input
  point (``scanner_gap_fraction``, measured away from the markers), so a probe with no input
  point within 2 s was a gap before the repair touched it;
* clutter: the largest distance of any output point to the true surface;
* rim: filled points beyond the real rim, and how far the output's rim receded from the input's
  (for true rim samples: distance to the output minus distance to the input part points, p95);
* smoothing: RMS distance of the output (kept + filled) to the true surface, vs 0.6 x noise;
* speed: the wall time of ``repair`` per scan (after one warm-up run, the best of
  ``TIMED_RUNS`` runs, with its process CPU time), against 1.5 s;
* Open3D baseline: the marker-free cloud triangulated (2-D Delaunay in the shape's polar chart,
  long edges cut so the holes stay open), ``o3d.t.geometry.TriangleMesh.fill_holes``, the new
  triangles sampled and measured the same way; its time beside ours.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

MM = 1e-3
SHAPES_FULL = ("hemisphere", "m1", "pasgt", "stahlhelm")
TIMED_RUNS = 3


def _o3d_baseline(kept_pts: np.ndarray, ts, spacing_m: float, max_hole_m: float, rng) -> dict:
    """Triangulate the kept (marker-free) points, fill holes with Open3D, measure the new triangles."""
    import open3d as o3d
    from scipy.spatial import Delaunay
    t0 = time.perf_counter()
    R, tr = ts.T_frame_shape[:3, :3], ts.T_frame_shape[:3, 3]
    q = (kept_pts - tr) @ R
    sh = ts.shape
    th = np.arccos(np.clip(q[:, 2] / sh.c_m / np.maximum(np.linalg.norm(q / [sh.a_m, sh.b_m, sh.c_m], axis=1), 1e-12), -1, 1))
    ph = np.arctan2(q[:, 1] / sh.b_m, q[:, 0] / sh.a_m)
    uv = np.stack([th * np.cos(ph), th * np.sin(ph)], 1)
    tri = Delaunay(uv).simplices
    e = np.stack([np.linalg.norm(kept_pts[tri[:, i]] - kept_pts[tri[:, (i + 1) % 3]], axis=1) for i in range(3)], 1)
    tri = tri[e.max(1) < max(3.0 * MM, 8 * spacing_m)]
    t_mesh = time.perf_counter() - t0
    mesh = o3d.t.geometry.TriangleMesh()
    mesh.vertex.positions = o3d.core.Tensor(kept_pts.astype(np.float64))
    mesh.triangle.indices = o3d.core.Tensor(tri.astype(np.int64))
    t1 = time.perf_counter()
    filled = mesh.fill_holes(hole_size=max_hole_m / 2)
    t_fill = time.perf_counter() - t1
    ftri = filled.triangle.indices.numpy()[len(tri):]
    V = filled.vertex.positions.numpy()
    out = {"mesh_s": t_mesh, "fill_holes_s": t_fill, "new_triangles": int(len(ftri))}
    if len(ftri):
        a, b, c = V[ftri[:, 0]], V[ftri[:, 1]], V[ftri[:, 2]]
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        n_s = np.maximum(1, np.round(area / max(area.sum(), 1e-18) * 20000)).astype(int)
        fi = np.repeat(np.arange(len(ftri)), n_s)
        r1, r2 = rng.random(len(fi)), rng.random(len(fi))
        s1 = np.sqrt(r1)
        p = (1 - s1)[:, None] * a[fi] + (s1 * (1 - r2))[:, None] * b[fi] + (s1 * r2)[:, None] * c[fi]
        d = ts.distance(p) / MM
        out.update({"mean_mm": float(d.mean()), "p99_mm": float(np.percentile(d, 99)), "max_mm": float(d.max())})
    return out


def measure_case(shape: str, seed: int, progress, warm: bool = True) -> dict:
    """Simulate one scan, repair it, measure every target.  Returns a dict of numbers."""
    from scipy.spatial import cKDTree

    from ..repair import repair
    from ..repair.options import RepairOptions
    from ..synth import SynthOptions, simulate
    from ..types import Cloud
    opt = SynthOptions(shape=shape, seed=seed)
    scan = simulate(opt)
    ts = scan.surface
    cloud = Cloud(scan.points_m)
    ropts = RepairOptions()
    if warm:
        repair(cloud, ropts)
    # the machine is shared: the best of a few runs is the time of the code, not of the load
    t_ours, cpu_ours = np.inf, np.inf
    for _ in range(TIMED_RUNS):
        t0, c0 = time.perf_counter(), time.process_time()
        res = repair(cloud, ropts)
        t, c = time.perf_counter() - t0, time.process_time() - c0
        if t < t_ours:
            t_ours, cpu_ours, stage_times = t, c, res.summary["times_s"]
            worker_times = res.summary.get("worker_times_s", {})
    # same-run baseline of the machine's speed: one KD-tree and one 16-NN query of all points
    t0 = time.perf_counter()
    cKDTree(scan.points_m).query(scan.points_m, k=16, workers=-1)
    t_ref = time.perf_counter() - t0
    out_p = res.cloud.points_m
    fill = res.filled.points_m
    n_fill = len(fill)
    kept = out_p[: len(out_p) - n_fill]
    rng = np.random.default_rng(seed)

    d_fill = ts.distance(fill) / MM if n_fill else np.zeros(0)
    _, _, d_out_m, _, on_rim_out = ts.closest(out_p)
    d_out = d_out_m / MM
    part_in = scan.points_m[scan.labels <= 1]
    d_in = ts.distance(scan.points_m[scan.labels == 0]) / MM

    # holes: match markers to filled holes
    holes = [h for h in res.summary["holes"]["list"] if h["status"] == "filled"]
    centres = np.array([h["centre_mm"] for h in holes]) * MM if holes else np.empty((0, 3))
    out_tree = cKDTree(out_p)
    part0 = scan.points_m[scan.labels == 0]
    med_spacing = float(np.median(cKDTree(part0).query(part0[:: max(1, len(part0) // 20000)], k=2)[0][:, 1]))
    fill_tree = cKDTree(fill) if n_fill else None
    probes, _, _, _ = ts.sample(300_000, rng)
    # the area the repair is responsible for: the sticker discs and where it deleted scan points
    from ..repair.result import MARKER
    all_tree = cKDTree(scan.points_m)
    deleted = np.zeros(len(scan.points_m), bool)
    rm = res.removed.points_m[res.removed_kind == MARKER]
    if len(rm):
        dd, ii = all_tree.query(rm)
        deleted[ii[dd < 1e-9]] = True
    markers = scan.truth["markers"]
    found, gaps, gap_ok, near_rim_d = 0, [], [], []
    for m in markers:
        c = np.array(m["centre_mm"]) * MM
        r = m["radius_mm"] * MM
        if len(centres) and np.linalg.norm(centres - c, axis=1).min() < r + 4 * MM:
            found += 1
        pr = probes[np.linalg.norm(probes - c, axis=1) < r + 6 * MM]
        if len(pr):
            in_disc = np.linalg.norm(pr - c, axis=1) < r
            g_in, q_in = all_tree.query(pr)
            pr = pr[in_disc | (deleted[q_in] & (g_in <= 2 * med_spacing))]
        if len(pr):
            g = out_tree.query(pr)[0].max()
            gaps.append(g / MM)
            gap_ok.append(g <= 2 * med_spacing)
        if m["near_rim"] and fill_tree is not None:
            ii = fill_tree.query_ball_point(c, r + 4 * MM)
            near_rim_d.extend(d_fill[ii].tolist())

    # the scanner's own gaps, away from the markers (the same 2 s criterion, on the input)
    away = np.ones(len(probes), bool)
    for m in markers:
        away &= np.linalg.norm(probes - np.array(m["centre_mm"]) * MM, axis=1) > (m["radius_mm"] + 10) * MM
    scanner_gaps = float((cKDTree(part_in).query(probes[away])[0] > 2 * med_spacing).mean())

    # rim: filled beyond the rim, and recession of the output's rim vs the input's
    on_rim_fill = on_rim_out[len(kept):] & (d_out[len(kept):] > 0.1)
    rim_s = ts.rim_points(2000)
    rec = cKDTree(out_p).query(rim_s)[0] - cKDTree(part_in).query(rim_s)[0]

    # Open3D baseline on the same kept points
    spacing = res.summary["spacing_mm"] * MM
    base = _o3d_baseline(kept, ts, spacing, ropts.max_hole_m, rng)
    noise = scan.truth["noise_mm"]
    return {
        "shape": shape, "seed": seed, "n_points": int(len(scan.points_m)), "time_s": t_ours,
        "cpu_s": cpu_ours, "timed_runs": TIMED_RUNS,
        "reference_knn16_s": t_ref,
        "stage_times_s": stage_times,
        "worker_times_s": worker_times,          # overlapping the stages above (one worker thread)
        "filled_points": int(n_fill),
        "fill_mean_mm": float(d_fill.mean()) if n_fill else float("nan"),
        "fill_p99_mm": float(np.percentile(d_fill, 99)) if n_fill else float("nan"),
        "fill_max_mm": float(d_fill.max()) if n_fill else float("nan"),
        "near_rim_fill_mean_mm": float(np.mean(near_rim_d)) if near_rim_d else float("nan"),
        "markers": len(markers), "markers_found_filled": found,
        "holes_found": res.summary["holes"]["found"], "holes_filled": res.summary["holes"]["filled"],
        "holes_skipped": res.summary["holes"]["skipped"],
        "max_gap_mm": float(max(gaps)) if gaps else float("nan"),
        "median_spacing_mm": med_spacing / MM, "marker_gaps_mm": [round(g, 3) for g in gaps],
        "gap_regions_ok": int(sum(gap_ok)), "gap_regions": len(gap_ok),
        "scanner_gap_fraction": scanner_gaps,
        "output_max_dist_mm": float(d_out.max()),
        "clutter_left": int((d_out > 1.0).sum()),
        "rim_filled_over": int(on_rim_fill.sum()),
        "rim_recession_p95_mm": float(np.percentile(rec, 95) / MM),
        "rim_smoothing_move_max_mm": res.summary["rim"]["smoothing_move_max_mm"],
        "input_rms_mm": float(np.sqrt(np.mean(d_in ** 2))), "output_rms_mm": float(np.sqrt(np.mean(d_out ** 2))),
        "noise_mm": noise,
        "marker_edge_left": None,
        "open3d": base,
    }


def _targets(case: dict) -> list[tuple[str, str, str, bool]]:
    """(name, target, measured, pass) lines of one case."""
    hemi = case["shape"] == "hemisphere"
    lim_mean = 0.02 if hemi else 0.04
    rows = [
        ("filled mean", f"<= {lim_mean} mm", f"{case['fill_mean_mm']:.4f} mm", case["fill_mean_mm"] <= lim_mean),
    ]
    if hemi:
        rows.append(("filled p99", "<= 0.06 mm", f"{case['fill_p99_mm']:.4f} mm", case["fill_p99_mm"] <= 0.06))
    else:
        nr = case["near_rim_fill_mean_mm"]
        rows.append(("near-rim filled mean", "<= 0.04 mm", f"{nr:.4f} mm", bool(nr <= 0.04)))
    rows += [
        ("markers found+filled", f"{case['markers']}/{case['markers']}",
         f"{case['markers_found_filled']}/{case['markers']} (holes {case['holes_filled']} filled, "
         f"{case['holes_skipped']} skipped)", case["markers_found_filled"] == case["markers"]),
        ("gap in marker regions (empty-circle radius)", f"<= 2 x median spacing = {2 * case['median_spacing_mm']:.2f} mm",
         f"{case['gap_regions_ok']}/{case['gap_regions']} ok, "
         f"max {case['max_gap_mm']:.2f} mm (input elsewhere: {100 * case['scanner_gap_fraction']:.0f} % "
         f"of the surface in such gaps)", case["gap_regions_ok"] == case["gap_regions"]),
        ("clutter: max dist", "<= 1 mm", f"{case['output_max_dist_mm']:.3f} mm", case["output_max_dist_mm"] <= 1.0),
        ("rim filled over", "0 points", f"{case['rim_filled_over']}", case["rim_filled_over"] == 0),
        ("rim moved (p95 recession)", "<= 0.2 mm", f"{case['rim_recession_p95_mm']:.3f} mm "
         f"(smoothing max {case['rim_smoothing_move_max_mm']:.3f})",
         case["rim_recession_p95_mm"] <= 0.2 and case["rim_smoothing_move_max_mm"] <= 0.2),
        ("smoothing RMS", f"<= {0.6 * case['noise_mm']:.3f} mm", f"{case['output_rms_mm']:.4f} mm "
         f"(input {case['input_rms_mm']:.4f})", case["output_rms_mm"] <= 0.6 * case["noise_mm"]),
        ("speed", "<= 1.5 s", f"{case['time_s']:.3f} s, cpu {case['cpu_s']:.3f} s (best of {case['timed_runs']}; "
         f"{case['n_points'] // 1000}k pts; one cKDTree 16-NN query {case['reference_knn16_s']:.3f} s)",
         case["time_s"] <= 1.5),
    ]
    b = case["open3d"]
    if "mean_mm" in b:
        rows.append(("Open3D fill_holes (same data)", "reference",
                     f"mean {b['mean_mm']:.4f} p99 {b['p99_mm']:.4f} mm, {b['fill_holes_s']:.3f} s "
                     f"(+ mesh {b['mesh_s']:.2f} s)", True))
    return rows


def real_case(shared: Path, progress) -> dict | None:
    """The real scan: repairs with --units auto and m; part kept, fixture and table dropped."""
    from ..io import load_scan
    from ..repair import repair
    p = shared / "data" / "real" / "dac_scan.ply"
    if not p.is_file():
        return None
    out = {}
    for units in ("auto", "m"):
        loaded = load_scan(p, units=units)
        t0 = time.perf_counter()
        res = repair(loaded.cloud)
        dt = time.perf_counter() - t0
        s = res.summary
        q = res.cloud.points_m
        out[units] = {"units": loaded.units, "reason": loaded.units_reason, "time_s": dt,
                      "input_points": len(loaded.cloud), "kept_points": len(q),
                      "removed_segment": s["removed_per_stage"]["segment"],
                      "fixture_points": s["segmentation"].get("fixture_points", 0),
                      "fixture_plates": s["segmentation"].get("fixture_plates", 0),
                      "support_plane": s["support_plane"].get("found", False),
                      "kept_extent_mm": ((q.max(0) - q.min(0)) / MM).round(1).tolist(),
                      "lowest_kept_above_table_mm": None,
                      "holes": {k: v for k, v in s["holes"].items() if k != "list"}}
        if s["support_plane"].get("found"):
            nrm = np.array(s["support_plane"]["normal"])
            lo = np.percentile(loaded.cloud.points_m @ nrm, 1)
            out[units]["lowest_kept_above_table_mm"] = float(((q @ nrm).min() - lo) / MM)
    return out


def _find_shared() -> Path | None:
    here = Path(__file__).resolve().parents[2]
    for cand in (here.parent / "shared", here.parent.parent / "shared", Path("/work/shared")):
        if (cand / "data").is_dir():
            return cand
    return None


def run(args, progress) -> dict:
    from ..io import atomic_write_text, json_text
    shapes = ("hemisphere",) if args.quick else SHAPES_FULL
    cases, table = [], []
    for i, shape in enumerate(shapes):
        with progress.stage(f"bench.repair.{shape}"):
            case = measure_case(shape, args.seed, progress, warm=(i == 0))
        rows = _targets(case)
        case["targets"] = [{"name": n, "target": t, "measured": m, "pass": bool(ok)} for n, t, m, ok in rows]
        cases.append(case)
        table += [(shape, *r) for r in rows]
    shared = _find_shared()
    real = real_case(shared, progress) if shared else None
    if real:
        for units, r in real.items():
            ok = r["kept_points"] > 0.3 * r["input_points"] and r["support_plane"] and r["fixture_plates"] > 0
            table.append(("dac_scan (real)", f"--units {units}", "repairs; part kept, table + fixture dropped",
                          f"{r['units']}, kept {r['kept_points']}/{r['input_points']}, dropped {r['removed_segment']} "
                          f"(fixture {r['fixture_points']} in {r['fixture_plates']} plates), "
                          f"extent {r['kept_extent_mm']} mm, {r['time_s']:.2f} s", ok))
    w = [max(len(str(row[k])) for row in table) for k in range(4)]
    lines = [f"{'case':<{w[0]}}  {'measure':<{w[1]}}  {'target':<{w[2]}}  {'measured':<{w[3]}}  pass"]
    for row in table:
        lines.append(f"{row[0]:<{w[0]}}  {row[1]:<{w[1]}}  {row[2]:<{w[2]}}  {row[3]:<{w[3]}}  "
                     f"{'PASS' if row[4] else 'FAIL'}")
    text = "\n".join(lines)
    print(text)
    result = {"cases": cases, "real_scan": real, "table": [list(r) for r in table],
              "all_pass": all(bool(r[4]) for r in table)}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "repair.json", json_text(result))
    return result
