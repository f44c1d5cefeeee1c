"""``plan(surface, opts, progress) -> PlanResult``: pose normalisation, the chosen planner
(bspline, section or geodesic), posture and transitions, statistics; output in the scan frame."""

from __future__ import annotations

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
    neighbouring pass, or its pieces when a gap splits it; empty for a seed), which the line
    width is measured against."""

    toolpath: ToolPath
    summary: dict
    reference_pass: tuple = ()


def check_inputs(surface: Surface, opts: PlanOptions) -> float:
    """Raise InputError for bad options or an unusable surface; returns the part size (m)."""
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
    V, F = surface.vertices_m, surface.faces
    if len(F) < 2 or len(V) < 3:
        raise InputError(f"the surface has {len(V)} vertices and {len(F)} faces; give a scan or mesh of the part")
    if not np.isfinite(V).all():
        raise InputError("the surface has NaN or inf vertices; repair or export the mesh again")
    ext = V.max(axis=0) - V.min(axis=0)
    size = float(np.sort(ext)[1])
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum()
    if size <= 0 or area < (0.01 * ext.max()) ** 2:
        raise InputError("the surface is degenerate (no area or flat in two directions); give a scan of the part")
    if opts.line_width_m > size or opts.step_m > size:
        raise InputError(f"step {opts.step_m / MM:g} mm / line width {opts.line_width_m / MM:g} mm is larger than "
                         f"the part ({size / MM:.1f} mm across); use millimetre values smaller than the part")
    return size


def plan(surface: Surface, opts: PlanOptions, progress=None) -> PlanResult:
    """Plan grinding passes on the surface (scan frame, metres).  See the module docstring."""
    from .meshquery import MeshQuery
    from .pose import apply, normalise_pose, rotate
    from .toolpath import assemble, orient
    from . import metrics

    progress = progress or QUIET
    check_inputs(surface, opts)
    t0 = time.perf_counter()
    V, F = np.asarray(surface.vertices_m), np.asarray(surface.faces)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    vector_area = fn.sum(axis=0)                                  # normal to the rim, towards the crown
    axis = vector_area if np.linalg.norm(vector_area) > 0.2 * np.linalg.norm(fn, axis=1).sum() else None
    rim = _boundary_vertices(F, len(V)) if axis is None else np.zeros(0, np.int64)
    pose = normalise_pose(V, V[rim] if len(rim) else None, axis)
    Vw = apply(pose.T_work_scan, V)
    Nw = rotate(pose.T_work_scan, np.asarray(surface.vertex_normals))
    mq = MeshQuery(Vw, F, Nw)
    t_mesh = time.perf_counter()
    if opts.planner == "bspline":
        from .bspline import plan_passes
        passes = plan_passes(mq, pose.extent_m, opts.step_m, opts.line_width_m, opts.shards, opts.step_tolerance_m)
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
    pos_of = {old: new for new, old in enumerate(order)}
    refs = tuple(tuple(sorted(pos_of[j] for j in (passes[i].neighbours or (passes[i].ref,)) if j in pos_of))
                 for i in order)
    P = [p for p, _ in oriented]
    st = metrics.step_stats(P, opts.step_m)
    lw = metrics.line_width_stats(P, list(refs), opts.line_width_m)
    summary = {"planner": opts.planner, "passes": toolpath.n_passes,
               "contact_points": int(toolpath.is_contact.sum()),
               "transition_points": int((~toolpath.is_contact).sum()),
               "step_mm": opts.step_m / MM, "line_width_mm": opts.line_width_m / MM,
               "step": st, "line_width": lw, "planning_time_s": planning_time,
               "planning_parts_s": {"pose_and_index": t_mesh - t0, "passes": t_passes - t_mesh,
                                    "posture_and_transitions": t0 + planning_time - t_passes},
               "shards": opts.shards, "order": opts.order, "lift_mm": opts.lift_m / MM, "lift_along": opts.lift_along,
               "T_scan_work": pose.T_scan_work.tolist(), "work_extent_mm": (pose.extent_m / MM).tolist()}
    progress.say(f"planned {summary['passes']} passes, {summary['contact_points']} contact points "
                 f"({opts.planner}, {planning_time:.3f} s)")
    return PlanResult(toolpath, summary, refs)


def _execution_order(passes) -> list[int]:
    """Regions in the order of ``bspline.regions_for`` (a sweep +X -> -X); inside a region the
    offset index runs inwards (towards E1) in regions 0 and 2 and outwards in 1 and 3."""
    keys = []
    for i, p in enumerate(passes):
        inward = p.region % 2 == 0
        keys.append((p.region, -p.k if inward else p.k, i))
    return [k[2] for k in sorted(keys)]


def _boundary_vertices(F: np.ndarray, n: int) -> np.ndarray:
    """Indices of vertices on boundary edges (edges used by one face)."""
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    key = e[:, 0] * n + e[:, 1]
    u, c = np.unique(key, return_counts=True)
    b = u[c == 1]
    return np.unique(np.r_[b // n, b % n]).astype(np.int64)
