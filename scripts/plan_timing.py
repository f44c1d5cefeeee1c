"""Planning time as ``bench plan`` measures it (bspline, default options, 220 x 660 meshes of the
four bench shapes, one warm-up plan, then K timed plans per shape: summary planning_time_s).
usage: python scripts/plan_timing.py LABEL K [gc-on]  -> prints one JSON line (wall "times" and
"cpu" seconds, the worker's included, per shape); gc-on: with the
planner's garbage-collector switch-off (where a revision has one) made a no-op.  Run two
revisions' code in turn (PYTHONPATH) several times, interleaved, and compare the medians."""
import json, sys, types
import numpy as np
label, K = sys.argv[1], int(sys.argv[2])
gc_on = len(sys.argv) > 3 and sys.argv[3] == "gc-on"
import helmetcam.plan as hp
from helmetcam.plan.options import PlanOptions
from helmetcam.shapes import true_surface
if gc_on:                                   # the planner's gc switch-off made a no-op
    import gc
    shim = types.SimpleNamespace(isenabled=gc.isenabled, enable=gc.enable, disable=lambda: None)
    from helmetcam.plan import planner
    planner.gc = shim
    try:
        from helmetcam.plan import worker
        worker.gc = shim
    except ImportError:
        from helmetcam.plan import forkjoin
        forkjoin.gc = shim
opts = PlanOptions()
out = {"label": label + (" gc-on" if gc_on else ""), "times": {}, "cpu": {}}
for name in ("hemisphere", "m1", "pasgt", "stahlhelm"):
    V, F = true_surface(name).mesh(220, 660)
    surf = hp.make_surface(None, (V, F), opts, None)
    if hasattr(hp, "prepare_planner"):
        ctx = hp.prepare_planner(surf, opts)
        run = ctx.plan
    else:
        run = lambda o: hp.plan(surf, o)
    run(opts)
    sums = [run(opts).summary for _ in range(K)]
    out["times"][name] = [s["planning_time_s"] for s in sums]
    out["cpu"][name] = [s["planning_cpu_s"] for s in sums]
    if hasattr(hp, "prepare_planner"):
        ctx.close()
print(json.dumps(out))
