"""Plan the demo helmet and the bench shapes; save (make) or compare (check) the ToolPath arrays.

usage: python scripts/plan_golden.py make OUT.npz | check OUT.npz [WIDTHS_MM]
(WIDTHS_MM: line widths to plan the bench shapes at, comma-separated, e.g. 5,10,15; default the
default line width; the demo is planned at the default; keys of other widths end in @<mm>)
(make with one revision's code, e.g. PYTHONPATH=<an export of main>, check with another's; passes
when every position agrees within 1e-9 m)
The demo helmet's repaired cloud is stored by 'make' and re-used by 'check', so that only the
planner is compared (the repair stage may change independently).
"""
import sys
import time
import numpy as np

FIELDS = ("positions_m", "normals", "feeds", "pass_index", "kind")


def planned(surface, opts):
    import helmetcam.plan as hp
    if hasattr(hp, "prepare_planner"):
        with hp.prepare_planner(surface, opts) as ctx:
            return ctx.plan(opts)
    return hp.plan(surface, opts)


def main(mode, path, widths_mm=None):
    import helmetcam
    print("helmetcam from", helmetcam.__file__)
    from helmetcam.plan import make_surface
    from helmetcam.plan.options import PlanOptions
    from helmetcam.shapes import true_surface
    from helmetcam.types import Cloud
    from dataclasses import replace
    opts = PlanOptions()
    widths = [float(w) for w in widths_mm.split(",")] if widths_mm else [opts.line_width_m * 1e3]
    out = {}
    old = dict(np.load(path)) if mode == "check" else None
    if mode == "make":
        from pathlib import Path
        from helmetcam.cli import build_parser
        from helmetcam.io import load_scan
        from helmetcam.repair import repair
        from helmetcam.repair.options import repair_options
        scan = Path(helmetcam.__file__).resolve().parents[1] / "samples" / "demo_helmet.ply"
        args = build_parser().parse_args(["run", str(scan), "-o", "/tmp/planner_golden_run"])
        rep = repair(load_scan(scan, units=args.units).cloud, repair_options(args), None).cloud
        out["demo_cloud_points"] = rep.points_m
        out["demo_cloud_normals"] = rep.normals
        cloud = rep
    else:
        cloud = Cloud(old["demo_cloud_points"], old["demo_cloud_normals"])
    cases = [("demo", lambda: make_surface(cloud, None, opts, None), opts)]
    for name in ("hemisphere", "m1", "pasgt", "stahlhelm"):
        def mk(name=name):
            V, F = true_surface(name).mesh(220, 660)
            return make_surface(None, (V, F), opts, None)
        for w in widths:
            o = replace(opts, line_width_m=w * 1e-3)
            cases.append((name if o == opts else f"{name}@{w:g}", mk, o))
    worst = 0.0
    for name, mk, o in cases:
        t0 = time.perf_counter()
        r = planned(mk(), o)
        tp = r.toolpath
        for f in FIELDS:
            out[f"{name}.{f}"] = np.asarray(getattr(tp, f))
        print(f"{name}: {tp.n_passes} passes, {len(tp)} rows, {time.perf_counter() - t0:.2f} s")
        if old is not None:
            for f in FIELDS:
                a, b = old[f"{name}.{f}"], out[f"{name}.{f}"]
                if a.shape != b.shape:
                    print(f"  {f}: SHAPE {a.shape} != {b.shape}")
                    worst = np.inf
                    continue
                d = float(np.max(np.abs(a.astype(np.float64) - b.astype(np.float64)))) if a.size else 0.0
                worst = max(worst, d) if f == "positions_m" else worst
                if d > 0:
                    print(f"  {f}: max |diff| {d:.3e}")
    if mode == "make":
        np.savez_compressed(path, **out)
        print("saved", path)
    else:
        print(f"largest position difference {worst:.3e} m:", "OK (<= 1e-9)" if worst <= 1e-9 else "DIFFERENT")
        return 0 if worst <= 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:4]))
