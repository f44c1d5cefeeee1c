"""The removal map of a run folder: ``OUT/removal.ply`` and report.json ``removal``.

``removal_step`` is the step ``helmetcam run`` calls once the trajectory is timed;
``removal_command`` is ``helmetcam removal OUT``, which recomputes it for a saved run (from
trajectory.csv's times, or from the planned feed when the folder has no trajectory, with a note).
``OUT/removal.ply``: the surface (scan frame, mm, normals, faces) with the per-vertex properties
``depth_mm`` and ``depth_ratio`` (depth / nominal depth).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..progress import QUIET, Progress
from .model import MM, RemovalResult, compute, options_from_args

DEFAULT_FEED_MPS = 0.02


def removal_ply_bytes(surface, result: RemovalResult) -> bytes:
    """The removal map as binary PLY (mm), depth and depth ratio per vertex."""
    from ..io import ply_bytes
    return ply_bytes(surface.vertices_m, surface.vertex_normals, faces=surface.faces,
                     comments=("units mm", f"nominal_depth_mm {result.nominal_m / MM:.9g}"),
                     scalars={"depth_mm": result.depth_m / MM, "depth_ratio": result.depth_m / result.nominal_m})


def write_removal_ply(path: str | os.PathLike, surface, result: RemovalResult) -> None:
    from ..io import atomic_write_bytes
    atomic_write_bytes(path, removal_ply_bytes(surface, result))


def read_removal_ply(path: str | os.PathLike):
    """``(vertices_m (V, 3), faces (F, 3), depth_m (V,), ratio (V,))`` from ``removal.ply``."""
    import trimesh
    m = trimesh.load(str(path), process=False)
    vd = m.metadata.get("_ply_raw", {}).get("vertex", {}).get("data")
    if vd is None or "depth_mm" not in vd.dtype.names:
        raise InputError(f"{path}: not a helmetcam removal map (no depth_mm vertex property)")
    return (np.asarray(m.vertices) * MM, np.asarray(m.faces), np.asarray(vd["depth_mm"], np.float64).ravel() * MM,
            np.asarray(vd["depth_ratio"], np.float64).ravel())


def _line_width_m(report: dict) -> float:
    lw = (report.get("plan") or {}).get("line_width_mm")
    if not isinstance(lw, (int, float)):
        raise InputError("report.json has no plan.line_width_mm; run `helmetcam plan` or `run` into this folder")
    return float(lw) * MM


def _feed_mps(report: dict) -> float:
    for sec, key in (("timing", "feed_mps"), ("cell", "feed_mps")):
        v = (report.get(sec) or {}).get(key)
        if isinstance(v, (int, float)) and v > 0:
            return float(v)
    v = (report.get("plan") or {}).get("feed_mm_s")
    return float(v) * MM if isinstance(v, (int, float)) and v > 0 else DEFAULT_FEED_MPS


def removal_step(tmp: Path, surface, toolpath, t_s, report: dict, args, progress: Progress = QUIET) -> RemovalResult:
    """Compute the removal map of a run (surface and tool path in one frame, metres; ``t_s`` the
    trajectory's times or None), write ``tmp/removal.ply``, set ``report["removal"]`` and return
    the map (the report draws it without reading the file back)."""
    opts = options_from_args(args, getattr(args, "cell", None))
    res = compute(surface, toolpath, opts, _line_width_m(report), t_s=t_s, feed_mps=_feed_mps(report))
    write_removal_ply(Path(tmp) / "removal.ply", surface, res)
    report["removal"] = res.summary
    s = res.summary
    if s.get("within_10pct") is not None:
        progress.say(f"removal: {100 * s['within_10pct']:.2f}% of the surface within +-10% of nominal, "
                     f"{100 * s['above_1_5x']:.2f}% above 1.5x, {100 * s['below_0_5x']:.2f}% below 0.5x "
                     f"({s['times']})")
    return res


def removal_command(args, progress: Progress = QUIET) -> dict:
    """``helmetcam removal OUT``: recompute OUT/removal.ply and report.json ``removal``."""
    from ..io import atomic_write_text, json_text, read_report, read_surface_ply, read_toolpath_csv, \
        read_trajectory_csv, staged_output
    out = Path(args.output)
    if not out.is_dir():
        raise InputError(f"{out}: no such folder; give an output folder of `helmetcam run` or `plan`")
    for name in ("surface.ply", "toolpath.csv"):
        if not (out / name).is_file():
            raise InputError(f"{out}: no {name}; run `helmetcam plan` or `helmetcam run` into this folder first")
    report = read_report(out)
    cell_src = (report.get("cell") or {}).get("source")
    cell_path = getattr(args, "cell", None) or (cell_src if cell_src and Path(cell_src).is_file() else None)
    opts = options_from_args(args, cell_path)
    lw = _line_width_m(report)
    feed = _feed_mps(report)
    surface = read_surface_ply(out / "surface.ply")
    tp = read_toolpath_csv(out / "toolpath.csv", feed_mps=feed)
    t_s = None
    if (out / "trajectory.csv").is_file():
        tr = read_trajectory_csv(out / "trajectory.csv")
        if len(tr.t_s) == len(tp):
            t_s = tr.t_s
        else:
            progress.say(f"trajectory.csv has {len(tr.t_s)} rows for {len(tp)} tool-path rows: not used")
    res = compute(surface, tp, opts, lw, t_s=t_s, feed_mps=feed)
    if t_s is None:
        progress.say(f"note: {out} has no usable trajectory.csv; the contact segments are timed at the planned "
                     f"feed ({feed / MM:g} mm/s)")
    report["removal"] = res.summary
    with staged_output(out) as tmp:
        write_removal_ply(tmp / "removal.ply", surface, res)
        atomic_write_text(tmp / "report.json", json_text(report))
    s = res.summary
    progress.say(f"wrote {out}/removal.ply: {100 * (s['within_10pct'] or 0):.2f}% within +-10% of nominal, "
                 f"{100 * (s['above_1_5x'] or 0):.2f}% above 1.5x, {100 * (s['below_0_5x'] or 0):.2f}% below 0.5x")
    return {"removal": res.summary}
