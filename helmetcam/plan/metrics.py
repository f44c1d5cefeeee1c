"""Measures of a tool path (paper IV-B): step, line width and coverage.

Step: Euclidean distance between consecutive contact points of a pass.  Line width: distance
from each contact point to the contact polyline of its neighbouring pass (the one it was planned
from), points whose closest point is an end of that polyline left out.  Coverage: the share of
surface samples within d_w / 2 + 0.1 mm of some pass.  Lengths in metres, reported in mm.
"""

from __future__ import annotations

import numpy as np

from ..types import ToolPath
from .polyline import PolylineSet

MM = 1e-3


def step_stats(passes: list[np.ndarray], step_m: float) -> dict:
    """passes: contact points (K, 3) per pass.  Statistics in mm."""
    steps, dev_mean = [], []
    for P in passes:
        if len(P) < 2:
            continue
        c = np.linalg.norm(np.diff(P, axis=0), axis=1)
        steps.append(c)
        dev_mean.append(np.max(np.abs(c - c.mean())))
    if not steps:
        return {"n": 0}
    s = np.concatenate(steps)
    return {"n": int(len(s)), "mean_mm": float(s.mean() / MM),
            "max_dev_in_pass_mm": float(np.max(dev_mean) / MM),
            "max_dev_mm": float(np.max(np.abs(s - step_m)) / MM),
            "min_mm": float(s.min() / MM), "max_mm": float(s.max() / MM)}


def line_widths(passes: list[np.ndarray], refs: list, cell_m: float | None = None) -> np.ndarray:
    """Line widths (m) of all contact points that have an interior foot on their neighbouring
    pass.  refs: per pass the index of its neighbouring pass, or a tuple of indices when that
    pass is split into pieces (the nearest piece counts); -1 or () for none.  cell_m: the search
    grid's cell (``PolylineSet``; about the line width is fastest)."""
    out = []
    for P, r in zip(passes, refs):
        ids = [i for i in ((r,) if np.isscalar(r) else r) if i >= 0 and len(passes[i]) >= 2]
        if not ids or not len(P):
            continue
        f = PolylineSet([passes[i] for i in ids], cell_m=cell_m).query(P)
        out.append(f.distance[~f.at_end])
    return np.concatenate(out) if out else np.zeros(0)


def line_width_stats(passes: list[np.ndarray], refs: list[int], d_w: float) -> dict:
    w = line_widths(passes, refs, d_w)
    if not len(w):
        return {"n": 0}
    return {"n": int(len(w)), "mean_mm": float(w.mean() / MM), "max_dev_mm": float(np.max(np.abs(w - d_w)) / MM),
            "mean_dev_mm": float(abs(w.mean() - d_w) / MM)}


def coverage(passes: list[np.ndarray], samples_m: np.ndarray, d_w: float, margin_m: float = 0.1 * MM) -> float:
    """Share of the surface samples (N, 3) within d_w/2 + margin of a pass polyline."""
    polys = [P for P in passes if len(P)]
    if not polys or not len(samples_m):
        return 0.0
    from .cellgrid import PointGrid
    lim = 0.5 * d_w + margin_m
    return float(np.mean(PointGrid(samples_m, 1.5 * lim).near(polys, lim)))


def toolpath_passes(tp: ToolPath) -> list[np.ndarray]:
    """Contact points of each pass of a ToolPath."""
    return [tp.positions_m[i] for i in tp.contact_passes()]
