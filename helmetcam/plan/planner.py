"""``plan(surface, opts, progress) -> PlanResult``: pose normalisation, the chosen planner
(bspline, section or geodesic), fill passes (bspline), posture and transitions, statistics;
output in the scan frame.

The surface-only work (pose, work-frame mesh, boundary normals, closest-point index, section with
E1) comes from ``prepared``: done by ``make_surface`` and cached on the Surface object, or here on
the first call for a Surface made elsewhere (``summary["surface_prepared_cached"]`` says which;
``planning_time_s`` then includes it)."""

from __future__ import annotations

import functools
import gc
import time
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..progress import QUIET
from ..types import Surface, ToolPath
from .options import PLANNERS, PlanOptions

MM = 1e-3


@dataclass(frozen=True)
class PlanResult:
    """toolpath: scan frame, metres, rows in execution order (contact and transition points).
    summary: JSON-able statistics (mm, s).
    reference_pass: for each pass of the tool path, the passes it was offset from (a tuple: the
    neighbouring pass, or its pieces when a gap splits it; empty for a seed).  (The line width is
    measured against the nearest near-parallel pass, ``metrics.nearest_line_widths``.)"""

    toolpath: ToolPath
    summary: dict
    reference_pass: tuple = ()


def check_options(opts: PlanOptions) -> None:
    """Raise InputError for bad options (those that need no surface)."""
    if opts.planner not in PLANNERS:
        raise InputError(f"unknown planner {opts.planner!r}; use one of {', '.join(PLANNERS)}")
    if opts.shards not in (1, 2, 4):
        raise InputError(f"--shards {opts.shards}: use 1, 2 or 4")
    for name, v in (("--step-mm", opts.step_m), ("--line-width-mm", opts.line_width_m)):
        if not np.isfinite(v) or v <= 0:
            raise InputError(f"{name} {v / MM:g}: must be a positive length in mm (e.g. 2 for the step, 5 for the line width)")
    if not np.isfinite(opts.lift_m) or opts.lift_m < 0:
        raise InputError(f"--lift-mm {opts.lift_m / MM:g}: must be zero or positive")
    if opts.step_m > opts.line_width_m:
        raise InputError(f"step {opts.step_m / MM:g} mm is larger than the line width {opts.line_width_m / MM:g} mm; "
                         "use a step no larger than the line width")


def check_inputs(surface: Surface, opts: PlanOptions, prepared=None) -> float:
    """Raise InputError for bad options or an unusable surface; returns the part size (m).
    ``prepared``: the surface's ``prepared.Prepared`` (made here, not cached, when None)."""
    check_options(opts)
    if prepared is None:
        from .prepared import prepare
        prepared = prepare(surface, store=False)
    size = prepared.size_m
    if opts.line_width_m > size or opts.step_m > size:
        raise InputError(f"step {opts.step_m / MM:g} mm / line width {opts.line_width_m / MM:g} mm is larger than "
                         f"the part ({size / MM:.1f} mm across); use millimetre values smaller than the part")
    return size


def plan(surface: Surface, opts: PlanOptions, progress=None) -> PlanResult:
    """Plan grinding passes on the surface (scan frame, metres).  See the module docstring.
    Python's cyclic garbage collector is paused meanwhile: a plan makes some 10^5 short-lived
    objects and no cycles, and a collection in the middle of it costs 1-3 ms."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        return _plan(surface, opts, progress)
    finally:
        if enabled:
            gc.enable()


def _plan(surface: Surface, opts: PlanOptions, progress) -> PlanResult:
    from .prepared import cached, prepare
    from .toolpath import assemble, orient
    from . import metrics

    progress = progress or QUIET
    t0, c0 = time.perf_counter(), _cpu_s()
    prep = cached(surface)
    from_cache = prep is not None
    if prep is None:                                  # a Surface not made by make_surface
        check_options(opts)
        prep = prepare(surface)                       # (its time is reported as surface_prepared_s)
    check_inputs(surface, opts, prep)
    pose, mq = prep.pose, prep.mq
    t_mesh = time.perf_counter()
    fills = []
    if opts.planner == "bspline":
        from .bspline import plan_passes
        cover = None
        if opts.fill:                                 # each group marks the samples its passes cover
            from .fill import covered                 # (the sample grid: made by prepare, or by each group)
            cover = functools.partial(covered, d_w=opts.line_width_m, area_m2=prep.area_m2)
        grown = plan_passes(mq, pose.extent_m, opts.step_m, opts.line_width_m, opts.shards, opts.step_tolerance_m,
                            chains=prep.e1_chains, cover=cover)
        passes = grown.passes
        if opts.fill:
            from .fill import fill_passes
            fills = fill_passes(mq, passes, opts.step_m, opts.line_width_m, opts.step_tolerance_m,
                                region=max(p.region for p in passes) + 1 if passes else 0, area_m2=prep.area_m2,
                                covered_mask=grown.covered)
            passes += fills
    elif opts.planner == "section":
        from .section import plan_passes
        passes = plan_passes(mq, pose.extent_m, opts.step_m, opts.line_width_m)
    else:
        from .geodesic import plan_passes
        passes = plan_passes(mq, pose.extent_m, opts.step_m, opts.line_width_m)
    passes = [p for p in passes if len(p.points) >= 2]
    if not passes:
        raise InputError("no pass fits on the surface; use a smaller line width or step, or check the mesh")
    t_passes = time.perf_counter()
    # execution order: by region (already in sweep order), then by offset index
    order = _execution_order(passes)
    oriented, _ = orient([(passes[i].points, passes[i].normals) for i in order], opts.order, np.array([0, 1.0, 0]))
    tp_work = assemble(oriented, opts.lift_m, opts.lift_along, np.array([0, 0, 1.0]), opts.feed_mps, mq)
    toolpath = tp_work.transformed(pose.T_scan_work, "scan")
    planning_time = time.perf_counter() - t0
    planning_cpu = _cpu_s() - c0                       # CPU (with the worker's): less load-dependent
    pos_of = {old: new for new, old in enumerate(order)}
    refs = tuple(tuple(sorted(pos_of[j] for j in (passes[i].neighbours or (passes[i].ref,)) if j in pos_of))
                 for i in order)
    P = [p for p, _ in oriented]
    st = metrics.step_stats(P, opts.step_m)
    lw = metrics.line_width_stats(P, opts.line_width_m)
    summary = {"planner": opts.planner, "passes": toolpath.n_passes,
               "contact_points": int(toolpath.is_contact.sum()),
               "transition_points": int((~toolpath.is_contact).sum()),
               "step_mm": opts.step_m / MM, "line_width_mm": opts.line_width_m / MM, "feed_mm_s": opts.feed_mps / MM,
               "step": st, "line_width": lw, "planning_time_s": planning_time, "planning_cpu_s": planning_cpu,
               "surface_prepared_s": prep.prepare_s, "surface_prepared_cached": from_cache,
               "planning_parts_s": {"pose_and_index": t_mesh - t0, "passes": t_passes - t_mesh,
                                    "posture_and_transitions": t0 + planning_time - t_passes},
               "fill_passes": len(fills), "fill_contact_points": int(sum(len(p.points) for p in fills)),
               "shards": opts.shards, "order": opts.order, "lift_mm": opts.lift_m / MM, "lift_along": opts.lift_along,
               "T_scan_work": pose.T_scan_work.tolist(), "work_extent_mm": (pose.extent_m / MM).tolist()}
    progress.say(f"planned {summary['passes']} passes, {summary['contact_points']} contact points "
                 f"({opts.planner}, {planning_time:.3f} s)")
    return PlanResult(toolpath, summary, refs)


def _cpu_s() -> float:
    """CPU seconds of this process and of the planner's worker process (``forkjoin``)."""
    from . import forkjoin
    return time.process_time() + forkjoin.child_cpu_s()


def _execution_order(passes) -> list[int]:
    """Regions in the order of ``bspline.regions_for`` (a sweep +X -> -X); inside a region the
    offset index runs inwards (towards E1) in regions 0 and 2 and outwards in 1 and 3."""
    keys = []
    for i, p in enumerate(passes):
        inward = p.region % 2 == 0
        keys.append((p.region, -p.k if inward else p.k, i))
    return [k[2] for k in sorted(keys)]

