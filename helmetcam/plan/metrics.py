"""Measures of a tool path (paper IV-B): step, line width and coverage.

Step: Euclidean distance between consecutive contact points of a pass.  Line width (one
definition, used by report.json, report.html and the benches): distance from each contact point
to the nearest near-parallel neighbouring pass, whatever its shard or order (a pass lying on
another has width 0), points whose closest point is an end of that polyline left out.  Coverage: the share of
surface samples within d_w / 2 + 0.1 mm of some pass.  Lengths in metres, reported in mm.
"""

from __future__ import annotations

import numpy as np

from ..types import ToolPath

MM = 1e-3
MAX_ANGLE_DEG = 30.0        # a neighbour's segment is near-parallel within this angle of the feed
END_TOL_M = 0.1 * MM        # a nearest point this close to a polyline end does not count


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


def nearest_line_widths(passes: list[np.ndarray], d_w: float, max_angle_deg: float = MAX_ANGLE_DEG,
                        reach_factor: float = 2.5, end_tol_m: float = END_TOL_M):
    """The line width at every contact point: the distance (m) to the nearest near-parallel
    neighbouring pass, whatever its shard or order.

    passes: contact points (K, 3) per pass, metres.  A neighbour's segment counts when its
    direction is within ``max_angle_deg`` of the point's feed (either sense) and lies within
    ``reach_factor * d_w``; a nearest point at an end of the neighbour's polyline (or within
    ``end_tol_m`` of it) does not count (it measures the pass end, or a pass that continues this
    one).  A pass lying on another has width 0 there.  Compiled: ``widthkernel``.
    Returns ``(widths, neighbour)``: per pass (K,) float64 widths (NaN: no neighbour measured) and
    (K,) int the pass measured against (-1: none)."""
    from .widthkernel import nearest_parallel
    widths = [np.full(len(P), np.nan) for P in passes]
    neighbour = [np.full(len(P), -1, np.int64) for P in passes]
    segs = [(i, P) for i, P in enumerate(passes) if len(P) >= 2]
    if len(passes) < 2 or not segs:
        return widths, neighbour
    A = np.concatenate([P[:-1] for _, P in segs])
    B = np.concatenate([P[1:] for _, P in segs])
    sp = np.concatenate([np.full(len(P) - 1, i) for i, P in segs])
    first = np.concatenate([np.arange(len(P) - 1) == 0 for _, P in segs])
    last = np.concatenate([np.arange(len(P) - 1) == len(P) - 2 for _, P in segs])
    ids = [i for i, P in enumerate(passes) if len(P)]
    X = np.concatenate([passes[i] for i in ids])
    xp = np.concatenate([np.full(len(passes[i]), i) for i in ids])
    T = np.concatenate([np.gradient(passes[i], axis=0) if len(passes[i]) >= 2 else np.zeros((1, 3)) for i in ids])
    T /= np.maximum(np.linalg.norm(T, axis=1), 1e-30)[:, None]
    d, who = nearest_parallel(X, T, xp, A, B, sp, first, last, reach_factor * d_w,
                              float(np.cos(np.radians(max_angle_deg))), end_tol_m)
    at = 0
    for i in ids:
        k = len(passes[i])
        widths[i] = np.where(np.isfinite(d[at:at + k]), d[at:at + k], np.nan)
        neighbour[i] = who[at:at + k]
        at += k
    return widths, neighbour


def line_widths(passes: list[np.ndarray], d_w: float) -> np.ndarray:
    """Line widths (m) of all contact points that have a near-parallel neighbouring pass
    (``nearest_line_widths``), flat."""
    w, _ = nearest_line_widths(passes, d_w)
    w = np.concatenate(w) if w else np.zeros(0)
    return w[np.isfinite(w)]


def line_width_stats(passes: list[np.ndarray], d_w: float) -> dict:
    w = line_widths(passes, d_w)
    if not len(w):
        return {"n": 0}
    return {"n": int(len(w)), "mean_mm": float(w.mean() / MM), "max_dev_mm": float(np.max(np.abs(w - d_w)) / MM),
            "mean_dev_mm": float(abs(w.mean() - d_w) / MM),
            "share_within_0_05mm": float(np.mean(np.abs(w - d_w) <= 0.05 * MM)),
            "share_below_half": float(np.mean(w < 0.5 * d_w))}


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
