"""The planner's stage: ``prepare_planner(surface, opts) -> PlanContext``, then
``ctx.plan(opts) -> PlanResult``: the chosen planner (bspline, section or geodesic), fill passes
(bspline), posture and transitions, statistics; output in the scan frame.

``PlanContext`` owns what a plan needs of the surface and keeps it for the plans to come: the
surface-only work (``prepared.prepare``: pose, work-frame mesh, boundary normals, closest-point
queries, section with E1), the fill's sample grids (built for the line width of the options it was
prepared with, cached in the queries for others), the compiled kernels (``warmup.warm``) and the
planner's worker process (``worker.PlanWorker``, bspline planner).  It is a context manager;
``close()`` ends the worker (so does dropping an unclosed context).  ``plan(surface, opts)`` is
the one-shot form: a context for one plan (its preparation is reported in
``summary["surface_prepared_s"]``, not in the planning time).
"""

from __future__ import annotations

import functools
import time
import weakref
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


def check_inputs(opts: PlanOptions, prepared) -> float:
    """Raise InputError for bad options or options that do not fit the surface (its
    ``prepared.Prepared``); returns the part size (m)."""
    check_options(opts)
    size = prepared.size_m
    if opts.line_width_m > size or opts.step_m > size:
        raise InputError(f"step {opts.step_m / MM:g} mm / line width {opts.line_width_m / MM:g} mm is larger than "
                         f"the part ({size / MM:.1f} mm across); use millimetre values smaller than the part")
    return size


class PlanContext:
    """The planner's state for one surface (see the module docstring).  ``prepared``: the
    ``prepared.Prepared``; ``worker``: the ``worker.PlanWorker`` (None until a bspline plan needs
    it, or after ``close``)."""

    def __init__(self, surface: Surface, opts: PlanOptions | None = None, backend: str | None = None):
        from .prepared import prepare
        from .warmup import warm
        if opts is not None:
            check_options(opts)
        t0 = time.perf_counter()
        self.surface = surface
        self.prepared = prepare(surface, backend)
        self.backend = self.prepared.mq.backend
        self.worker = None
        self._closed = False
        self._plans = 0
        warm(self.prepared.mq)                             # the kernels, before the worker forks
        if opts is not None and opts.planner == "bspline":
            lw = opts.line_width_m
            if opts.fill and np.isfinite(lw) and 0 < lw <= self.prepared.size_m:
                from .fill import covered                  # the fill's sample grid for this line width
                covered(self.prepared.mq, [], lw, area_m2=self.prepared.area_m2)
            self._start_worker()
        self.prepare_s = time.perf_counter() - t0

    def _start_worker(self):
        from .worker import PlanWorker
        if self.worker is None:
            self.worker = PlanWorker(self.prepared.mq)
            weakref.finalize(self, self.worker.close)      # (a context dropped unclosed ends it too)
        return self.worker

    def __enter__(self) -> "PlanContext":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """End the worker process; the context plans no more."""
        self._closed = True
        if self.worker is not None:
            self.worker.close()
            self.worker = None

    def plan(self, opts: PlanOptions, progress=None) -> PlanResult:
        """Plan grinding passes on the surface (scan frame, metres).  (The garbage collector stays
        on: pausing it during a plan, as the planner once did, measured no faster: interleaved
        same-session runs of the four bench shapes, sum of the median plan times 0.478 s with it
        on against 0.501 s paused, fastest plans 0.417 against 0.430 s.)"""
        from .toolpath import assemble, orient
        from . import metrics

        if self._closed:
            raise RuntimeError("this PlanContext is closed; make a new one with prepare_planner")
        progress = progress or QUIET
        prep = self.prepared
        worker = self._start_worker() if opts.planner == "bspline" else None
        t0 = time.perf_counter()
        c0 = _cpu_s(worker)
        check_inputs(opts, prep)
        pose, mq = prep.pose, prep.mq
        t_mesh = time.perf_counter()
        fills = []
        if opts.planner == "bspline":
            from .bspline import plan_passes
            cover = None
            if opts.fill:                                 # each group marks the samples its passes cover
                from .fill import covered                 # (the sample grid: made by the context, or by each group)
                cover = functools.partial(covered, d_w=opts.line_width_m, area_m2=prep.area_m2)
            grown = plan_passes(mq, pose.extent_m, opts.step_m, opts.line_width_m, opts.shards, opts.step_tolerance_m,
                                chains=prep.e1_chains, cover=cover, worker=worker)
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
        planning_cpu = _cpu_s(worker) - c0                 # CPU (with the worker's): less load-dependent
        pos_of = {old: new for new, old in enumerate(order)}
        refs = tuple(tuple(sorted(pos_of[j] for j in (passes[i].neighbours or (passes[i].ref,)) if j in pos_of))
                     for i in order)
        P = [p for p, _ in oriented]
        st = metrics.step_stats(P, opts.step_m)
        lw = metrics.line_width_stats(P, opts.line_width_m)
        summary = {"planner": opts.planner, "passes": toolpath.n_passes,
                   "contact_points": int(toolpath.is_contact.sum()),
                   "transition_points": int((~toolpath.is_contact).sum()),
                   "step_mm": opts.step_m / MM, "line_width_mm": opts.line_width_m / MM,
                   "feed_mm_s": opts.feed_mps / MM,
                   "step": st, "line_width": lw, "planning_time_s": planning_time, "planning_cpu_s": planning_cpu,
                   "surface_prepared_s": self.prepare_s, "surface_prepared_cached": self._plans > 0,
                   "backend": self.backend,
                   "planning_parts_s": {"pose_and_index": t_mesh - t0, "passes": t_passes - t_mesh,
                                        "posture_and_transitions": t0 + planning_time - t_passes},
                   "fill_passes": len(fills), "fill_contact_points": int(sum(len(p.points) for p in fills)),
                   "shards": opts.shards, "order": opts.order, "lift_mm": opts.lift_m / MM,
                   "lift_along": opts.lift_along,
                   "T_scan_work": pose.T_scan_work.tolist(), "work_extent_mm": (pose.extent_m / MM).tolist()}
        self._plans += 1
        progress.say(f"planned {summary['passes']} passes, {summary['contact_points']} contact points "
                     f"({opts.planner}, {planning_time:.3f} s)")
        return PlanResult(toolpath, summary, refs)


def prepare_planner(surface: Surface, opts: PlanOptions | None = None, backend: str | None = None) -> PlanContext:
    """The ``PlanContext`` of the surface (scan frame, metres), prepared for plans with ``opts``
    (its line width's sample grid and, for the bspline planner, the worker process; None: neither
    until a plan needs it).  backend: "compiled" or "reference" closest-point queries (None:
    ``HELMETCAM_PLAN_BACKEND``, else compiled).  Raises InputError for bad options or an unusable
    surface."""
    return PlanContext(surface, opts, backend)


def plan(surface: Surface, opts: PlanOptions, progress=None) -> PlanResult:
    """One plan of the surface: ``prepare_planner`` then ``PlanContext.plan``, the context closed
    after it."""
    with prepare_planner(surface, opts) as ctx:
        return ctx.plan(opts, progress)


def _cpu_s(worker) -> float:
    """CPU seconds of this process and of the planner's worker process's jobs."""
    return time.process_time() + (worker.cpu_s if worker is not None else 0.0)


def _execution_order(passes) -> list[int]:
    """Regions in the order of ``bspline.regions_for`` (a sweep +X -> -X); inside a region the
    offset index runs inwards (towards E1) in regions 0 and 2 and outwards in 1 and 3."""
    keys = []
    for i, p in enumerate(passes):
        inward = p.region % 2 == 0
        keys.append((p.region, -p.k if inward else p.k, i))
    return [k[2] for k in sorted(keys)]

