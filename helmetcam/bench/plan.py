"""``helmetcam bench plan``: the toolpath planning targets of issue 4.

Inputs: the exact hemisphere and three helmets (``helmetcam.shapes``), meshed with exact vertices
(``TrueSurface.mesh``) and cleaned by ``make_surface``; the same surface for the three planners.
Measured against the exact TrueSurface: steps, line widths (``metrics.nearest_line_widths``: the
distance of each contact point to the nearest near-parallel pass, at the points at least d_w from
the rim; ``lw_max_dev_all_mm`` all points), coverage (surface samples within d_w/2 + 0.1 mm of a
pass), contact distance, tool-axis angle, transition lift and orientation, hole bridging, planning
time (inside ``plan``, after one warm-up call; the fastest of ``TIME_REPEATS`` plans, half of them
before the baselines and half after, the median printed beside it) against the geodesic baseline in
the same run.
Also: a sweep of line widths 1-15 mm and steps 1-6 mm (table and plots), the real scan
``dac_scan.ply`` (largest piece of the mesh), and the synthetic-scan-then-repair route.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .common import Check, finish

MM = 1e-3
SHAPES = ("hemisphere", "m1", "pasgt", "stahlhelm")
PAPER = {"section": (5.404, 1.202, 0.183), "geodesic": (0.164, 1.556, 1.229), "bspline": (0.121, 0.087, 0.141)}
MESH_RES = (220, 660)
TIME_REPEATS = 10        # bspline plans per shape for its planning time (the fastest counts)


def _surface(name: str):
    from ..plan import make_surface
    from ..plan.options import PlanOptions
    from ..shapes import true_surface
    ts = true_surface(name)
    V, F = ts.mesh(*MESH_RES)
    return ts, make_surface(None, (V, F), PlanOptions(), None)


def evaluate(ts, result, opts, samples=None) -> dict:
    """Measures of one PlanResult against the exact surface ``ts`` (mm, deg, share)."""
    from ..plan import metrics
    tp = result.toolpath
    P = metrics.toolpath_passes(tp)
    st = metrics.step_stats(P, opts.step_m)
    # line width (one definition: the nearest near-parallel pass) at the contact points at least
    # d_w from the rim; all points beside it
    wp = np.concatenate(metrics.nearest_line_widths(P, opts.line_width_m)[0])
    w_all = wp[np.isfinite(wp)]
    w = wp[np.isfinite(wp) & (ts.distance_to_rim(np.concatenate(P)) >= opts.line_width_m)]
    c = tp.positions_m[tp.is_contact]
    cl, n_true, dist, _, on_rim = ts.closest(c)
    ang = np.degrees(np.arccos(np.clip(np.sum(n_true * tp.normals[tp.is_contact], axis=1), -1, 1)))
    out = {"passes": tp.n_passes, "contacts": int(len(c)), "step": st,
           "lw_mean_mm": float(w.mean() / MM) if len(w) else float("nan"),
           "lw_max_dev_mm": float(np.max(np.abs(w - opts.line_width_m)) / MM) if len(w) else float("nan"),
           "lw_n": int(len(w)),
           "lw_max_dev_all_mm": float(np.max(np.abs(w_all - opts.line_width_m)) / MM) if len(w_all) else float("nan"),
           "contact_dist_max_mm": float(dist.max() / MM), "axis_angle_max_deg": float(ang.max()),
           "time_s": result.summary["planning_time_s"], "cpu_s": result.summary.get("planning_cpu_s", float("nan")),
           "prepare_s": result.summary.get("surface_prepared_s", float("nan")),
           "prepared_cached": bool(result.summary.get("surface_prepared_cached", False)),
           "fill_passes": int(result.summary.get("fill_passes", 0)),
           "fill_contacts": int(result.summary.get("fill_contact_points", 0))}
    if samples is not None:
        out["coverage"] = metrics.coverage(P, samples, opts.line_width_m)
    # bridging: a segment between consecutive contacts whose midpoint is off the surface
    mids = np.concatenate([0.5 * (p[1:] + p[:-1]) for p in P if len(p) > 1])
    d_mid = ts.distance(mids)
    out["bridging_segments"] = int(np.sum(d_mid > 0.2 * MM))
    # transitions: clearance and orientation fractions (the lead-in / lead-out rows on the passes'
    # tangents, just off the part, are left out of the clearance)
    tr = ~tp.is_contact & ~_lead_rows(tp)
    if tr.any():
        out["transition_clearance_min_mm"] = float(ts.distance(tp.positions_m[tr]).min() / MM)
        out["transition_orientation_error_deg"] = _orientation_fraction_error(tp)
    return out


def _lead_rows(tp) -> np.ndarray:
    """(N,) bool: the lead-in / lead-out rows (``toolpath.LEAD_ROWS`` transition rows right before
    and after the contact rows of each pass)."""
    from ..plan.toolpath import LEAD_ROWS
    lead = np.zeros(len(tp), bool)
    for idx in tp.contact_passes():
        if len(idx):
            for r in (np.arange(idx[0] - LEAD_ROWS, idx[0]), np.arange(idx[-1] + 1, idx[-1] + 1 + LEAD_ROWS)):
                r = r[(r >= 0) & (r < len(tp))]
                lead[r[tp.kind[r] == 1]] = True
    return lead


def _orientation_fraction_error(tp) -> float:
    """Max error (deg) of p_A / p_B orientations against 1/3 and 2/3 of the rotation between the
    lead ends of two passes.  A retract (p_A, p_B farther apart than ``toolpath.RETRACT_SPAN_M``)
    keeps the lead-end orientations at p_A and p_B instead (the tool leaves and reaches the part
    normal to it)."""
    from scipy.spatial.transform import Rotation

    from ..plan.toolpath import RETRACT_SPAN_M
    R = Rotation.from_matrix(tp.tool_rotations())
    kind = np.where(_lead_rows(tp), 0, tp.kind)          # (the lead rows as the ends of the moves)
    err = 0.0
    i = 0
    n = len(tp)
    while i < n:
        if kind[i] == 1:
            j = i
            while j < n and kind[j] == 1:
                j += 1
            if i > 0 and j < n:
                R0, R1 = R[i - 1], R[j]
                rel = (R0.inv() * R1).as_rotvec()
                retract = np.linalg.norm(tp.positions_m[j - 1] - tp.positions_m[i]) > RETRACT_SPAN_M
                for idx, f in ((i, 1 / 3), (j - 1, 2 / 3)):
                    want = (R0 if f < 0.5 else R1) if retract else R0 * Rotation.from_rotvec(f * rel)
                    err = max(err, np.degrees((want.inv() * R[idx]).magnitude()))
            i = j
        else:
            i += 1
    return float(err)


def run(args, progress) -> dict:
    import matplotlib
    matplotlib.use("Agg")
    from ..plan import prepare_planner
    from ..plan.options import PlanOptions
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    quick = bool(getattr(args, "quick", False))
    rng = np.random.default_rng(getattr(args, "seed", 0))
    shapes = ("hemisphere", "pasgt") if quick else SHAPES
    base = PlanOptions()
    results: dict = {"shapes": {}, "mesh_resolution": list(MESH_RES)}
    checks: list[Check] = []
    warmed = False
    for name in shapes:
        with progress.stage(f"bench.plan.{name}"):
            ts, surf = _surface(name)
            ctx = prepare_planner(surf, base)
            samples = ts.sample(20_000 if quick else 60_000, rng)[0]
            if not warmed:                                   # start-up (library and compiled-kernel loads) not timed
                ctx.plan(base)
                warmed = True
            # the planning time: the fastest of TIME_REPEATS plans (a shared machine's load only
            # ever adds to a run's time), the median beside it; half of them before the baselines
            # and half after (some 10 s apart: the load of a shared host comes in spells)
            runs = _timed(ctx, base, TIME_REPEATS // 2)
            res = {}
            for planner in ("section", "geodesic", "bspline"):
                opts = PlanOptions(planner=planner)
                r = ctx.plan(opts)
                res[planner] = evaluate(ts, r, opts, samples)
            runs.append((res["bspline"]["time_s"], res["bspline"]["cpu_s"]))
            runs += _timed(ctx, base, TIME_REPEATS - len(runs))
            res["bspline"]["time_s"], res["bspline"]["cpu_s"] = min(runs)
            res["bspline"]["time_median_s"] = float(np.median([t for t, _ in runs]))
            for dw in (10.0, 15.0):
                opts = PlanOptions(line_width_m=dw * MM)
                res[f"bspline_lw{dw:g}"] = evaluate(ts, ctx.plan(opts), opts, samples)
            ctx.close()
            results["shapes"][name] = res
        _print_paper_table(name, res)
    # targets: worst case over the shapes
    S = results["shapes"]
    b = [S[n]["bspline"] for n in shapes]

    def add(metric, target, value, unit, ok):
        checks.append(Check("bspline " + ("/".join(shapes) if len(shapes) < 4 else "all shapes"), metric, target,
                            float(value), unit, bool(ok)))
    v = max(x["step"]["max_dev_in_pass_mm"] for x in b)
    add("step: max |step - pass mean|", "<= 0.005", v, "mm", v <= 0.005)
    v = max(x["step"]["max_dev_mm"] for x in b)
    add("step: max |step - 2 mm|", "<= 0.05", v, "mm", v <= 0.05)
    v = max(abs(x["lw_mean_mm"] - 5.0) for x in b)
    add("line width 5: |mean - 5|", "<= 0.01", v, "mm", v <= 0.01)
    v = max(x["lw_max_dev_mm"] for x in b)
    add("line width 5: max deviation", "<= 0.03", v, "mm", v <= 0.03)
    for dw in (10, 15):
        v = max(S[n][f"bspline_lw{dw}"]["lw_max_dev_mm"] for n in shapes)
        add(f"line width {dw}: max deviation", "<= 0.06", v, "mm", v <= 0.06)
    v = min(x["coverage"] for x in b)
    add("coverage (d_w/2 + 0.1 mm)", ">= 0.995", v, "", v >= 0.995)
    v = max(x["contact_dist_max_mm"] for x in b)
    add("contact to true surface", "<= 0.02", v, "mm", v <= 0.02)
    v = max(x["axis_angle_max_deg"] for x in b)
    add("tool axis to true normal", "<= 0.5", v, "deg", v <= 0.5)
    v = max(x["time_s"] for x in b)
    add("planning time", "<= 0.1", v, "s", v <= 0.1)
    # (one geodesic plan against the median bspline plan: the fastest of several would favour it)
    v = min(S[n]["geodesic"]["time_s"] / S[n]["bspline"]["time_median_s"] for n in shapes)
    add("speed-up vs geodesic (same run)", ">= 8", v, "x", v >= 8)
    v = sum(x["bridging_segments"] for x in b)
    add("segments bridging a gap", "== 0", v, "", v == 0)
    v = min(x.get("transition_clearance_min_mm", np.inf) for x in b)
    add("transition clearance", f">= {0.99 * base.lift_m / MM:g}", v, "mm", v >= 0.99 * base.lift_m / MM)
    v = max(x.get("transition_orientation_error_deg", 0.0) for x in b)
    add("p_A/p_B orientation at 1/3, 2/3", "<= 0.01", v, "deg", v <= 0.01)
    # sweeps
    with progress.stage("bench.plan.sweep"):
        results["sweep"] = _sweep(quick, rng, out_dir)
    # real scan
    with progress.stage("bench.plan.dac"):
        dac = _real_scan(args, base, rng)
    results["dac"] = dac
    if dac.get("skipped"):
        progress.say(f"dac_scan: skipped ({dac['skipped']})")
    else:
        checks.append(Check("dac_scan", "plans without error", "yes", 1.0 if dac["ok"] else 0.0, "", dac["ok"]))
        checks.append(Check("dac_scan", "coverage of main surface", ">= 0.99", dac["coverage_main"], "",
                            dac["coverage_main"] >= 0.99))
    # the synthetic-scan route (reported, the targets above are on the exact surfaces)
    with progress.stage("bench.plan.scan_route"):
        results["scan_route"] = _scan_route(rng, quick)
    sr = results["scan_route"]
    if not sr.get("skipped"):
        print(f"scan route ({sr['shape']}, {sr['cloud']}): contact to true surface max {sr['contact_dist_max_mm']:.4f} mm "
              f"(p99 {sr['contact_dist_p99_mm']:.4f}), line width max dev {sr['lw_max_dev_mm']:.4f} mm, "
              f"axis max {sr['axis_angle_max_deg']:.3f} deg, coverage {sr['coverage']:.4f}")
    return finish("plan", out_dir, checks, results, quiet=getattr(args, "json", False))


def _timed(ctx, opts, k: int) -> list[tuple[float, float]]:
    """(wall, CPU) seconds inside ``PlanContext.plan`` of k plans of its surface."""
    return [(s["planning_time_s"], s["planning_cpu_s"]) for s in (ctx.plan(opts).summary for _ in range(k))]


def _print_paper_table(name: str, res: dict) -> None:
    rows = [("max line-width deviation (mm)", lambda r: r["lw_max_dev_mm"], 0),
            ("max step deviation (mm)", lambda r: r["step"]["max_dev_mm"], 1),
            ("running time (s)", lambda r: r["time_s"], 2)]
    b = res["bspline"]
    print(f"paper TABLE 2 on {name} (step 2 mm, line width 5 mm); paper values in brackets; surface preparation "
          f"{b['prepare_s']:.3f} s (in prepare_planner, not counted); "
          f"bspline fill passes {b['fill_passes']} ({b['fill_contacts']} of {b['contacts']} contacts); running time = "
          f"wall clock inside plan (bspline: best of {TIME_REPEATS}, median {b['time_median_s']:.3f} s; CPU of the "
          f"process {b['cpu_s']:.3f} s, load {_load()})")
    print(f"{'':<32}{'section':>20}{'geodesic':>20}{'bspline':>20}")
    for label, f, k in rows:
        cells = "".join(f"{f(res[p]):>11.4f} ({PAPER[p][k]:>6.3f})" for p in ("section", "geodesic", "bspline"))
        print(f"{label:<32}{cells}")


def _load() -> str:
    """The 1-minute load average (timings on a shared machine depend on it)."""
    try:
        import os
        return f"{os.getloadavg()[0]:.2f}"
    except (OSError, AttributeError):
        return "n/a"


def _sweep(quick: bool, rng, out_dir: Path) -> dict:
    """Line widths 1-15 mm (step min(2, d_w)) and steps 1-6 mm (line width max(5, step)) on the
    hemisphere and m1 (hemisphere only with --quick), bspline and section planners."""
    import matplotlib.pyplot as plt

    from ..plan import prepare_planner
    from ..plan.options import PlanOptions
    shapes = ("hemisphere",) if quick else ("hemisphere", "m1")
    widths = (1, 3, 5, 7, 10, 15) if quick else tuple(range(1, 16))
    steps = (1, 2, 4, 6) if quick else (1, 2, 3, 4, 5, 6)
    out = {"line_width": {}, "step": {}}
    for name in shapes:
        ts, surf = _surface(name)
        ctx = prepare_planner(surf)
        lw_rows, st_rows = [], []
        for dw in widths:
            d = min(2.0, float(dw))
            opts = PlanOptions(step_m=d * MM, line_width_m=dw * MM)
            e = evaluate(ts, ctx.plan(opts), opts)
            lw_rows.append({"line_width_mm": dw, "step_mm": d, "lw_max_dev_mm": e["lw_max_dev_mm"],
                            "lw_mean_mm": e["lw_mean_mm"], "step_max_dev_mm": e["step"]["max_dev_mm"],
                            "time_s": e["time_s"], "passes": e["passes"]})
        for d in steps:
            dw = max(5.0, float(d))
            opts = PlanOptions(step_m=d * MM, line_width_m=dw * MM)
            e = evaluate(ts, ctx.plan(opts), opts)
            st_rows.append({"step_mm": d, "line_width_mm": dw, "step_max_dev_mm": e["step"]["max_dev_mm"],
                            "step_max_dev_in_pass_mm": e["step"]["max_dev_in_pass_mm"],
                            "lw_max_dev_mm": e["lw_max_dev_mm"], "time_s": e["time_s"]})
        ctx.close()
        out["line_width"][name] = lw_rows
        out["step"][name] = st_rows
        print(f"sweep on {name} (bspline): line width")
        print(f"{'d_w mm':>8}{'d mm':>6}{'lw max dev mm':>15}{'lw mean mm':>12}{'step max dev mm':>17}{'time s':>8}")
        for r in lw_rows:
            print(f"{r['line_width_mm']:>8g}{r['step_mm']:>6g}{r['lw_max_dev_mm']:>15.5f}{r['lw_mean_mm']:>12.5f}"
                  f"{r['step_max_dev_mm']:>17.5f}{r['time_s']:>8.3f}")
        print(f"sweep on {name} (bspline): step")
        print(f"{'d mm':>6}{'d_w mm':>8}{'step max dev mm':>17}{'in-pass dev mm':>16}{'lw max dev mm':>15}")
        for r in st_rows:
            print(f"{r['step_mm']:>6g}{r['line_width_mm']:>8g}{r['step_max_dev_mm']:>17.5f}"
                  f"{r['step_max_dev_in_pass_mm']:>16.5f}{r['lw_max_dev_mm']:>15.5f}")
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for name in shapes:
        lw = out["line_width"][name]
        ax[0].plot([r["line_width_mm"] for r in lw], [r["lw_max_dev_mm"] for r in lw], "o-", label=name)
        st = out["step"][name]
        ax[1].plot([r["step_mm"] for r in st], [r["step_max_dev_mm"] for r in st], "o-", label=name)
    ax[0].axhline(0.03, ls=":", c="g", label="target at 5 mm")
    ax[0].axhline(0.06, ls="--", c="g", label="target at 10-15 mm")
    ax[0].set(xlabel="line width d_w (mm)", ylabel="max line-width deviation (mm)", yscale="log",
              title="line width sweep (bspline)")
    ax[1].axhline(0.05, ls="--", c="g", label="target at 2 mm")
    ax[1].set(xlabel="step d_s (mm)", ylabel="max step deviation (mm)", yscale="log", title="step sweep (bspline)")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
        a.legend()
    fig.tight_layout()
    fig.savefig(out_dir / "plan_sweep.png", dpi=100)
    plt.close(fig)
    out["plot"] = str(out_dir / "plan_sweep.png")
    return out


def _real_scan(args, base, rng) -> dict:
    """Plan on the real scan's largest mesh piece; coverage of its main (upward) surface."""
    import trimesh

    from ..io import load_scan
    from ..plan import make_surface, metrics, plan
    from ..plan.pose import rotate
    path = None
    here = Path(__file__).resolve().parents[2]
    for cand in (here.parent / "shared" / "data" / "real" / "dac_scan.ply", Path("/work/shared/data/real/dac_scan.ply")):
        if cand.is_file():
            path = cand
            break
    if path is None:
        return {"skipped": "shared/data/real/dac_scan.ply not found"}
    try:
        loaded = load_scan(path)
        surf = make_surface(loaded.cloud, loaded.mesh, base, None)
        t0 = time.perf_counter()
        r = plan(surf, base)
        dt = time.perf_counter() - t0
    except Exception as exc:  # the bench reports the failure instead of stopping
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}", "coverage_main": 0.0}
    tm = surf.to_trimesh()
    pts, fidx = trimesh.sample.sample_surface_even(tm, 60_000, seed=0)
    T_work_scan = np.linalg.inv(np.array(r.summary["T_scan_work"]))
    up = rotate(T_work_scan, tm.face_normals[fidx])[:, 2] > 0.5
    P = metrics.toolpath_passes(r.toolpath)
    cov_all = metrics.coverage(P, pts, base.line_width_m)
    cov_main = metrics.coverage(P, pts[up], base.line_width_m)
    print(f"dac_scan: {r.summary['passes']} passes, {r.summary['contact_points']} contact points, "
          f"coverage {cov_all:.4f} (whole piece), {cov_main:.4f} (main surface, normal within 60 deg of +Z), "
          f"plan {dt:.2f} s")
    return {"ok": True, "passes": r.summary["passes"], "contacts": r.summary["contact_points"],
            "coverage_all": cov_all, "coverage_main": cov_main, "time_s": dt,
            "area_m2": float(tm.area), "main_share": float(np.mean(up)), "input_note": "mesh, largest piece"}


def _scan_route(rng, quick: bool) -> dict:
    """Synthetic scan -> repair (if available) -> surface from the cloud -> plan, against the truth."""
    from ..plan import make_surface, plan
    from ..plan.options import PlanOptions
    from ..synth import SynthOptions, simulate
    from ..types import Cloud
    name = "m1"
    scan = simulate(SynthOptions(shape=name, seed=5, n_points=100_000 if quick else 200_000))
    ts = scan.surface
    cloud_note = "repaired"
    try:
        from ..repair import repair
        cloud = repair(Cloud(scan.points_m), None, None).cloud
    except Exception as exc:  # repair not ready: use the part points of the simulation
        cloud = Cloud(scan.points_m[scan.labels == 0])
        cloud_note = f"part points (repair unavailable: {type(exc).__name__})"
    opts = PlanOptions()
    surf = make_surface(cloud, None, opts, None)
    r = plan(surf, opts)
    e = evaluate(ts, r, opts, ts.sample(30_000, rng)[0])
    c = r.toolpath.positions_m[r.toolpath.is_contact]
    d = ts.distance(c)
    return {"shape": name, "cloud": cloud_note, "contact_dist_max_mm": float(d.max() / MM),
            "contact_dist_p99_mm": float(np.percentile(d, 99) / MM), "lw_max_dev_mm": e["lw_max_dev_mm"],
            "lw_mean_mm": e["lw_mean_mm"], "axis_angle_max_deg": e["axis_angle_max_deg"],
            "coverage": e["coverage"], "passes": e["passes"], "step": e["step"]}
