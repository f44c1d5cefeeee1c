"""Baseline planner ``section``: parallel plane slices at a fixed spacing, as the plane-slicer
raster planner of ROS-Industrial noether does (paper IV-C, "section method").

Planes x = x_c + k d_w of the work frame (k = 0, +-1, ...); each section polyline is sampled every
d_s of arc length from its start (no step correction).  The spacing is measured along X, not on
the surface, so the line width grows where the surface turns away from X.
"""

from __future__ import annotations

import numpy as np

from .meshquery import MeshQuery
from .passes import Pass, passes_from_levels
from .polyline import plane_section


def plan_passes(mq: MeshQuery, extent_m: np.ndarray, step_m: float, d_w: float) -> list[Pass]:
    """Passes of the section planner (work frame); ``ref`` is the nearest pass of the neighbouring
    plane towards E1."""
    xc = 0.5 * extent_m[0]
    x_lo, x_hi = mq.vertices[:, 0].min(), mq.vertices[:, 0].max()
    k_max = int(np.ceil(max(x_hi - xc, xc - x_lo) / d_w))

    def chains_at(k, side):
        x = xc + side * k * d_w
        return plane_section(mq.vertices, mq.faces, np.array([x, 0, 0.0]), np.array([1.0, 0, 0]))

    return passes_from_levels(mq, k_max, chains_at, step_m)
