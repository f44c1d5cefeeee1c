"""Baseline planner ``section``: parallel plane slices at a fixed spacing, as the plane-slicer
raster planner of ROS-Industrial noether does (paper IV-C, "section method").

Planes x = x_c + k d_w of the work frame (k = 0, +-1, ...); each section polyline is sampled every
d_s of arc length from its start (no step correction).  The spacing is measured along X, not on
the surface, so the line width grows where the surface turns away from X.
"""

from __future__ import annotations

import numpy as np

from .meshquery import MeshQuery
from .passes import Pass, nearest_pass
from .polyline import plane_section, resample_fixed


def plan_passes(mq: MeshQuery, extent_m: np.ndarray, step_m: float, d_w: float) -> list[Pass]:
    """Passes of the section planner (work frame); ``ref`` is the nearest pass of the neighbouring
    plane towards E1."""
    xc = 0.5 * extent_m[0]
    x_lo, x_hi = mq.vertices[:, 0].min(), mq.vertices[:, 0].max()
    passes: list[Pass] = []
    prev: dict[int, list[int]] = {1: [], -1: []}
    k_max = int(np.ceil(max(x_hi - xc, xc - x_lo) / d_w))
    for k in range(0, k_max + 1):
        for side in ((1,) if k == 0 else (1, -1)):
            x = xc + side * k * d_w
            chains = plane_section(mq.vertices, mq.faces, np.array([x, 0, 0.0]), np.array([1.0, 0, 0]))
            ids = []
            for C in chains:
                P = resample_fixed(C, step_m)
                if len(P) < 2:
                    continue
                pr = mq.project(P)
                ref = nearest_pass(passes, prev[side], pr.points)
                passes.append(Pass(pr.points, pr.normals, region=0 if side > 0 else 1, k=k, ref=ref,
                                   neighbours=tuple(prev[side])))
                ids.append(len(passes) - 1)
            if k == 0:
                prev[1] = prev[-1] = ids
            else:
                prev[side] = ids
    return passes
