"""``helmetcam bench surface``: the scan -> repair -> surface -> plan route against the exact truth.

For each shape (m1, pasgt, stahlhelm; ``--quick``: m1 and pasgt) a synthetic scan
(``helmetcam.synth.simulate``) is repaired (``helmetcam.repair.repair``), meshed from the
repaired cloud (``helmetcam.plan.make_surface(cloud, None, ...)``) and planned
(``helmetcam.plan.plan``).  Measured against the exact ``TrueSurface`` of the scan:

* mesh: vertex distance to the true surface (p99, max), vertex-normal angle to the true normal
  (p99, max), boundary edges used by one face only (manifold: no edge shared by 3+ faces), the
  rim recession (true rim samples: distance to the nearest mesh vertex, p95);
* plan: contact-point distance to the true surface (p99, max), tool-axis angle to the true
  normal (max), line-width and step deviations (``helmetcam.plan.metrics``), coverage of the true
  surface (samples within d_w / 2 + 0.1 mm of a pass);
* times: repair, surface reconstruction, planning (wall clock, same run).

The route with an exact-surface mesh is the reference the targets come from (issue 4: contacts
<= 0.02 mm, tool axis <= 0.5 deg, line width max deviation <= 0.03 mm, coverage >= 99.5 %).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .common import Check, finish

MM = 1e-3


def mesh_measures(ts, surf) -> dict:
    """Distances (mm) and angles (deg) of a Surface's vertices and normals against TrueSurface ts."""
    V, F, N = np.asarray(surf.vertices_m), np.asarray(surf.faces), np.asarray(surf.vertex_normals)
    _, n_true, d, _, on_rim = ts.closest(V)
    ang = np.degrees(np.arccos(np.clip(np.sum(n_true * N, axis=1), -1, 1)))
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    _, cnt = np.unique(e[:, 0] * len(V) + e[:, 1], return_counts=True)
    from scipy.spatial import cKDTree
    rim = ts.rim_points() if hasattr(ts, "rim_points") else None
    rec = float("nan")
    if rim is not None and len(rim):
        rim = np.asarray(rim)
        rec = float(np.percentile(cKDTree(V).query(rim)[0], 95) / MM)
    return {"vertices": int(len(V)), "faces": int(len(F)),
            "vertex_dist_p99_mm": float(np.percentile(d, 99) / MM), "vertex_dist_max_mm": float(d.max() / MM),
            "vertex_dist_rms_mm": float(np.sqrt(np.mean(d ** 2)) / MM),
            "normal_err_p99_deg": float(np.percentile(ang, 99)), "normal_err_max_deg": float(ang.max()),
            "nonmanifold_edges": int(np.sum(cnt > 2)), "rim_nearest_vertex_p95_mm": rec}


def route(ts, cloud, rng, n_samples: int = 30_000) -> dict:
    """Surface from ``cloud`` (a repaired Cloud), plan, and measure everything against ``ts``."""
    from ..plan import make_surface, plan
    from ..plan.options import PlanOptions
    from .plan import evaluate
    opts = PlanOptions()
    t0 = time.perf_counter()
    surf = make_surface(cloud, None, opts, None)
    t_surf = time.perf_counter() - t0
    out = {"surface_time_s": t_surf, "mesh": mesh_measures(ts, surf)}
    t0 = time.perf_counter()
    r = plan(surf, opts)
    out["plan_wall_s"] = time.perf_counter() - t0
    e = evaluate(ts, r, opts, ts.sample(n_samples, rng)[0])
    c = r.toolpath.positions_m[r.toolpath.is_contact]
    d = ts.distance(c)
    e["contact_dist_p99_mm"] = float(np.percentile(d, 99) / MM)
    out["plan"] = e
    return out


def run(args, progress) -> dict:
    from ..repair import repair
    from ..synth import SynthOptions, simulate
    from ..types import Cloud
    out_dir = Path(args.out)
    quick = bool(getattr(args, "quick", False))
    seed = int(getattr(args, "seed", 0) or 7)
    rng = np.random.default_rng(seed)
    shapes = ("m1", "pasgt") if quick else ("m1", "pasgt", "stahlhelm")
    results: dict = {"shapes": {}}
    for name in shapes:
        with progress.stage(f"bench.surface.{name}"):
            scan = simulate(SynthOptions(shape=name, seed=seed))
            t0 = time.perf_counter()
            cloud = repair(Cloud(scan.points_m), None, None).cloud
            t_rep = time.perf_counter() - t0
            res = route(scan.surface, cloud, rng)
            res["repair_time_s"] = t_rep
            res["cloud_points"] = int(len(cloud.points_m))
            results["shapes"][name] = res
        m, p = res["mesh"], res["plan"]
        progress.say(f"{name}: {m['vertices']} vertices, vertex dist p99 {m['vertex_dist_p99_mm']:.4f} max "
                     f"{m['vertex_dist_max_mm']:.4f} mm, normal p99 {m['normal_err_p99_deg']:.3f} max "
                     f"{m['normal_err_max_deg']:.3f} deg; contacts max {p['contact_dist_max_mm']:.4f} mm, "
                     f"line width max dev {p['lw_max_dev_mm']:.4f} mm, axis max {p['axis_angle_max_deg']:.3f} deg, "
                     f"coverage {p['coverage']:.4f}; surface {res['surface_time_s']:.2f} s")
    S = [results["shapes"][n] for n in shapes]
    case = "/".join(shapes)
    checks = []

    def add(metric, target, value, unit, ok):
        checks.append(Check(case, metric, target, float(value), unit, bool(ok)))
    v = max(x["mesh"]["vertex_dist_p99_mm"] for x in S)
    add("mesh vertex to true surface p99", "<= 0.02", v, "mm", v <= 0.02)
    v = max(x["mesh"]["normal_err_p99_deg"] for x in S)
    add("vertex normal error p99", "<= 0.5", v, "deg", v <= 0.5)
    v = max(x["mesh"]["nonmanifold_edges"] for x in S)
    add("non-manifold edges", "== 0", v, "", v == 0)
    v = max(x["plan"]["contact_dist_max_mm"] for x in S)
    add("contact to true surface max", "<= 0.02", v, "mm", v <= 0.02)
    v = max(x["plan"]["axis_angle_max_deg"] for x in S)
    add("tool axis to true normal max", "<= 0.5", v, "deg", v <= 0.5)
    v = max(x["plan"]["lw_max_dev_mm"] for x in S)
    add("line width 5: max deviation", "<= 0.03", v, "mm", v <= 0.03)
    v = max(x["plan"]["step"]["max_dev_mm"] for x in S)
    add("step: max |step - 2 mm|", "<= 0.05", v, "mm", v <= 0.05)
    v = min(x["plan"]["coverage"] for x in S)
    add("coverage (d_w/2 + 0.1 mm)", ">= 0.995", v, "", v >= 0.995)
    v = max(x["surface_time_s"] for x in S)
    add("surface reconstruction time", "<= 1.5", v, "s", v <= 1.5)
    return finish("surface", out_dir, checks, results, quiet=getattr(args, "json", False))
