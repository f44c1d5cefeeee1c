"""``helmetcam bench removal``: uniform grinding measured by the material-removal map (issue 16).

Cases: the exact hemisphere and the three helmets (``helmetcam.shapes``, meshed as ``bench plan``
does and cleaned by ``make_surface``) at line widths 5, 10 and 15 mm, with the bspline planner
and the ``section`` and ``geodesic`` baselines; the bspline plans also on the repaired-scan route
(``synth`` scan -> ``repair`` -> surface from the cloud -> plan).  Every bspline plan is timed on
the default robot (``helmetcam.robot.solve``, automatic placement), and the 5 mm exact-surface
plans on all three robots; the baselines at the planned feed.  Per case:

* removal (``helmetcam.removal``, strip footprint, the trajectory's times): the share of the
  surface at least d_w/2 from the rim within +-10% of nominal depth, above 1.5x, below 0.5x
  (the scan route's map is taken on the exact surface's mesh, the part that is really ground);
* TCP speed on every contact segment (FK every 5 ms of the timed trajectory, pass ends included)
  against the feed (``bench.robot._timing_checks``);
* tool axis against the true normal (``TrueSurface.closest``), all contact points;
* line width (``plan.metrics.nearest_line_widths``), contact points at least d_w from the rim;
* coverage (surface samples within d_w/2 + 0.1 mm of a pass), planning time.

Targets (strip footprint, 5 and 10 mm, bspline on the exact surfaces): >= 98% within +-10%,
<= 0.3% above 1.5x and <= 0.3% below 0.5x; TCP speed within 1% of the feed on every contact
segment on all three robots; tool axis within 0.5 deg everywhere; line width max deviation <=
0.03 mm at 5 mm and <= 0.06 mm at 10 and 15 mm away from the rim.  ``--quick``: hemisphere and m1,
5 and 10 mm, default robot only, no scan route.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .common import Check, finish

MM = 1e-3
SHAPES = ("hemisphere", "m1", "pasgt", "stahlhelm")
WIDTHS_MM = (5.0, 10.0, 15.0)
ROBOTS = ("kuka_kr16_2", "abb_irb2400", "ur10e")
DEFAULT_ROBOT = "kuka_kr16_2"


def _timed_on_robot(tp, robot_name: str, progress) -> dict:
    """Solve the tool path on a robot: (trajectory times or None, figures)."""
    from ..errors import HelmetcamError
    from ..robot import solve
    from ..robot.cell import load_cell
    from .robot import _timing_checks
    cell = load_cell(None, robot=robot_name)
    try:
        t0 = time.perf_counter()
        res = solve(tp, cell, None)
        dt = time.perf_counter() - t0
    except HelmetcamError as exc:
        return {"t_s": None, "ok": False, "error": f"{type(exc).__name__}: {str(exc)[:200]}"}
    feed = cell.feed_mps or tp.feed_mps
    tc = _timing_checks(cell.robot, res, tp, feed)
    # the rows' own speeds: each contact segment's length over its time
    t = res.trajectory.t_s
    k, pi = np.asarray(tp.kind), np.asarray(tp.pass_index)
    seg = (k[:-1] == 0) & (k[1:] == 0) & (pi[:-1] == pi[1:])
    L = np.linalg.norm(np.diff(tp.positions_m, axis=0), axis=1)[seg]
    v = L / np.maximum(np.diff(t)[seg], 1e-12)
    dev_rows = np.abs(v - feed) / feed
    return {"t_s": t, "ok": True, "solve_s": dt, "feed_mps": feed,
            "tcp_speed_max_dev": tc["tcp_speed_max_dev_incl_corners"],
            "tcp_speed_share_within_1pct": tc["tcp_speed_share_within_1pct_incl_corners"],
            "tcp_speed_max_dev_inner": tc["tcp_speed_max_dev"],
            "segment_speed_max_dev": float(dev_rows.max()) if len(dev_rows) else 0.0,
            "segment_speed_min_ratio": float((v / feed).min()) if len(v) else 1.0,
            "segments_off_1pct": int(np.sum(dev_rows > 0.01)), "segments": int(len(v)),
            "max_velocity_ratio": tc["max_velocity_ratio"], "max_acceleration_ratio": tc["max_acceleration_ratio"]}


def evaluate(ts, surface, result, opts, samples, removal_surface=None, t_s=None) -> dict:
    """Figures of one plan against the exact surface (mm, deg, shares)."""
    from ..plan import metrics
    from ..removal import RemovalOptions, compute
    tp = result.toolpath
    P = metrics.toolpath_passes(tp)
    d_w = opts.line_width_m
    widths, _ = metrics.nearest_line_widths(P, d_w)
    w = np.concatenate(widths) if widths else np.zeros(0)
    c = tp.positions_m[tp.is_contact]
    _, n_true, dist, _, _ = ts.closest(c)
    ang = np.degrees(np.arccos(np.clip(np.sum(n_true * tp.normals[tp.is_contact], axis=1), -1, 1)))
    rim = ts.distance_to_rim(c)
    away = (rim >= d_w) & np.isfinite(w)
    dev = np.abs(w - d_w)
    t0 = time.perf_counter()
    rm = compute(removal_surface or surface, tp, RemovalOptions(), d_w, t_s=t_s)
    removal_s = time.perf_counter() - t0
    s = rm.summary
    near_rim = rim < 2 * MM
    return {"passes": tp.n_passes, "contacts": int(len(c)),
            "within_10pct": s["within_10pct"], "above_1_5x": s["above_1_5x"], "below_0_5x": s["below_0_5x"],
            "removal_mean_ratio": s["mean_mm"] / s["nominal_mm"], "removal_p1_ratio": s["p1_mm"] / s["nominal_mm"],
            "removal_p99_ratio": s["p99_mm"] / s["nominal_mm"], "removal_times": s["times"], "removal_s": removal_s,
            "lw_max_dev_mm": float(dev[away].max() / MM) if away.any() else float("nan"),
            "lw_max_dev_all_mm": float(np.nanmax(dev) / MM) if np.isfinite(dev).any() else float("nan"),
            "lw_share_within_0_05mm": float(np.mean(dev[away] <= 0.05 * MM)) if away.any() else float("nan"),
            "lw_n": int(away.sum()),
            "axis_angle_max_deg": float(ang.max()), "axis_angle_max_near_rim_deg":
                float(ang[near_rim].max()) if near_rim.any() else 0.0,
            "contact_dist_max_mm": float(dist.max() / MM),
            "coverage": metrics.coverage(P, samples, d_w),
            "planning_time_s": result.summary["planning_time_s"],
            "fill_passes": int(result.summary.get("fill_passes", 0))}


def _exact_surface(name: str):
    from ..plan import make_surface
    from ..plan.options import PlanOptions
    from ..shapes import true_surface
    from .plan import MESH_RES
    ts = true_surface(name)
    V, F = ts.mesh(*MESH_RES)
    return ts, make_surface(None, (V, F), PlanOptions(), None)


def _scan_surface(name: str, seed: int, quick: bool):
    """(true surface in the scan frame, its exact mesh as a Surface, the surface from the repaired scan)."""
    import trimesh

    from ..plan import make_surface
    from ..plan.options import PlanOptions
    from ..repair import repair
    from ..synth import SynthOptions, simulate
    from ..types import Cloud, Surface
    from .plan import MESH_RES
    scan = simulate(SynthOptions(shape=name, seed=seed, n_points=100_000 if quick else 200_000))
    ts = scan.surface
    cloud = repair(Cloud(scan.points_m), None, None).cloud
    surf = make_surface(cloud, None, PlanOptions(), None)
    V, F = ts.mesh(*MESH_RES)
    exact = Surface(V, F, np.asarray(trimesh.Trimesh(V, F, process=False).vertex_normals))
    return ts, exact, surf


def run(args, progress) -> dict:
    from ..plan import plan
    from ..plan.options import PlanOptions
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    quick = bool(getattr(args, "quick", False))
    rng = np.random.default_rng(getattr(args, "seed", 0))
    shapes = ("hemisphere", "m1") if quick else SHAPES
    widths = (5.0, 10.0) if quick else WIDTHS_MM
    results: dict = {"cases": []}
    rows = []

    def case(shape, route, planner, d_w_mm, ts, surf, samples, removal_surface=None, robots=()):
        opts = PlanOptions(planner=planner, line_width_m=d_w_mm * MM)
        r = plan(surf, opts)
        timed = {}
        for rb in robots:
            with progress.stage(f"bench.removal.robot.{rb}"):
                timed[rb] = _timed_on_robot(r.toolpath, rb, progress)
        t_s = timed.get(DEFAULT_ROBOT, {}).get("t_s") if robots else None
        e = evaluate(ts, surf, r, opts, samples, removal_surface, t_s)
        e.update({"shape": shape, "route": route, "planner": planner, "line_width_mm": d_w_mm,
                  "robots": {k: {kk: vv for kk, vv in v.items() if kk != "t_s"} for k, v in timed.items()}})
        results["cases"].append(e)
        rows.append(e)
        spd = {k: v.get("tcp_speed_max_dev", float("nan")) for k, v in e["robots"].items()}
        progress.say(f"{shape:10s} {route:5s} {planner:8s} {d_w_mm:4.0f} mm: within 10% {100 * e['within_10pct']:6.2f}%  "
                     f">1.5x {100 * e['above_1_5x']:5.2f}%  <0.5x {100 * e['below_0_5x']:5.2f}%  "
                     f"lw dev {e['lw_max_dev_mm']:.4f} mm  axis {e['axis_angle_max_deg']:.3f} deg  "
                     f"tcp dev {', '.join(f'{k} {100 * v:.1f}%' for k, v in spd.items()) or '-'}  "
                     f"({e['removal_times']})")
        return e

    for shape in shapes:
        with progress.stage(f"bench.removal.{shape}"):
            ts, surf = _exact_surface(shape)
            samples = ts.sample(20_000 if quick else 60_000, rng)[0]
            plan(surf, PlanOptions())                         # warm-up (kernel loads)
            for d_w in widths:
                robots = (DEFAULT_ROBOT,) if quick or d_w != 5.0 else ROBOTS
                case(shape, "exact", "bspline", d_w, ts, surf, samples, robots=robots)
                for planner in ("section", "geodesic"):
                    case(shape, "exact", planner, d_w, ts, surf, samples)
            if not quick:
                ts_s, exact, surf_s = _scan_surface(shape, 5, quick)
                samples_s = ts_s.sample(60_000, rng)[0]
                for d_w in widths:
                    case(shape, "scan", "bspline", d_w, ts_s, surf_s, samples_s, removal_surface=exact,
                         robots=(DEFAULT_ROBOT,))
    checks = _checks(rows, shapes)
    _table(rows)
    return finish("removal", out_dir, checks, results, quiet=getattr(args, "json", False))


def _checks(rows: list[dict], shapes) -> list[Check]:
    checks = []
    name = "bspline " + ("/".join(shapes) if len(shapes) < 4 else "all shapes")
    for d_w in (5.0, 10.0):
        b = [r for r in rows if r["planner"] == "bspline" and r["route"] == "exact" and r["line_width_mm"] == d_w]
        if not b:
            continue
        c = f"{name} {d_w:g} mm"
        v = min(r["within_10pct"] for r in b)
        checks.append(Check(c, "removal within +-10% of nominal", ">= 0.98", v, "", v >= 0.98))
        v = max(r["above_1_5x"] for r in b)
        checks.append(Check(c, "removal above 1.5x", "<= 0.003", v, "", v <= 0.003))
        v = max(r["below_0_5x"] for r in b)
        checks.append(Check(c, "removal below 0.5x", "<= 0.003", v, "", v <= 0.003))
        robots = sorted({k for r in b for k in r["robots"]})
        for rb in robots:
            vals = [r["robots"][rb] for r in b if rb in r["robots"]]
            ok = all(x.get("ok") for x in vals)
            v = max(x.get("tcp_speed_max_dev", np.inf) for x in vals) if ok else float("inf")
            checks.append(Check(c, f"TCP speed on contact ({rb}): max |v/feed - 1|", "<= 0.01", v, "", ok and v <= 0.01))
        v = max(r["axis_angle_max_deg"] for r in b)
        checks.append(Check(c, "tool axis to true normal", "<= 0.5", v, "deg", v <= 0.5))
    for d_w, lim in ((5.0, 0.03), (10.0, 0.06), (15.0, 0.06)):
        b = [r for r in rows if r["planner"] == "bspline" and r["route"] == "exact" and r["line_width_mm"] == d_w]
        if b:
            v = max(r["lw_max_dev_mm"] for r in b)
            checks.append(Check(f"{name} {d_w:g} mm", "line width max dev (>= d_w from the rim)", f"<= {lim:g}", v,
                                "mm", v <= lim))
    return checks


def _table(rows: list[dict]) -> None:
    head = (f"{'shape':10s} {'route':5s} {'planner':8s} {'d_w':>4s} {'within10':>8s} {'>1.5x':>6s} {'<0.5x':>6s} "
            f"{'lw dev':>7s} {'axis':>6s} {'cover':>6s} {'tcp dev (robots)':>18s} {'plan s':>7s}")
    print(head)
    for r in rows:
        spd = "/".join(f"{100 * v.get('tcp_speed_max_dev', float('nan')):.1f}" for v in r["robots"].values()) or "-"
        print(f"{r['shape']:10s} {r['route']:5s} {r['planner']:8s} {r['line_width_mm']:4.0f} "
              f"{100 * r['within_10pct']:7.2f}% {100 * r['above_1_5x']:5.2f}% {100 * r['below_0_5x']:5.2f}% "
              f"{r['lw_max_dev_mm']:7.4f} {r['axis_angle_max_deg']:6.3f} {r['coverage']:6.4f} {spd:>18s} "
              f"{r['planning_time_s']:7.3f}")
