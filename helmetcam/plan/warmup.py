"""Compile (or load from numba's disk cache) the planner's kernels and import the modules a plan
uses, once per ``planner.PlanContext``, before it forks its worker (so that the worker does not
compile them a second time, and the first plan's time is the planning, not scipy's imports:
scipy's interpolate alone takes 0.2 s the first time).

Here, not in ``kernels``: this module imports the whole planner, and a kernel module that did
would close an import cycle (fill -> passes -> roundkernels -> kernels -> fill).
"""

from __future__ import annotations

import importlib

import numpy as np

_PLAN_MODULES = (".bspline", ".fill", ".metrics", ".toolpath")


def warm(mq) -> None:
    """Compile (or load from the disk cache) the kernels of a planner round, on the three corners
    of one face of the mesh ``mq`` (a ``MeshQuery``; points close together, so the little grids
    built here stay small): done by ``planner.prepare_planner`` before it forks its
    worker, so that the worker does not compile them a second time.  Cheap once loaded (well under 1 ms)."""
    from .cellgrid import PointGrid, SegmentGrid
    from .kernels import NewtonSettings, clip_runs, offset_correct
    from .meshquery import OUTSIDE_MIN_M, OUTSIDE_RATIO
    P = np.ascontiguousarray(mq.vertices[mq.faces[0]], np.float64)      # one face's corners: a tiny patch
    h = max(float(np.ptp(P, axis=0).max()), 1e-6)                        # and lengths of its size
    g = np.zeros(len(P), np.int64)
    grid = SegmentGrid(P[:-1], P[1:], g[:-1], h)
    grid.query(P, g, np.inf, False)
    PointGrid(P, h).near([P], h)
    mq.project(P)
    newton = NewtonSettings(h, 1e-3 * h, 1, OUTSIDE_RATIO, OUTSIDE_MIN_M, 0.0)
    offset_correct(mq.kernel_data, grid.kernel_data, P, g, newton, np.full((len(P), 2), -1, np.int64))
    from .passes import finalize_many as finalize
    from .polyline import PolylineSet
    ref = PolylineSet([P], groups=[0], cell_m=h)
    ref.query(P, groups=np.zeros(len(P), np.int64))
    from .roundkernels import offset_candidates
    offset_candidates(mq.kernel_data, ref.kernel_data, P, g, P, newton, np.ones(len(P), np.bool_))
    finalize([P], h, 1e-2 * h, mq, ref, h, [0], plain=np.r_[False, np.ones(len(P) - 1, bool)])   # (its end trims)
    finalize([P], h, 1e-2 * h, mq)
    from .toolpath import feeds_along, orient
    feeds_along([(P, P)])
    from .toolpath import relative_rotvecs, turned
    I3 = np.tile(np.eye(3), (2, 1, 1))
    turned(I3, relative_rotvecs(I3, I3), np.ones(2))
    orient([(P, P), (P[::-1], P)], "serpentine", P[0])
    from .fill import components
    components(3, np.array([[0, 2]], np.int64))
    from .roundkernels import near_rows, offset_sources, own_points, select_runs
    near_rows(np.ones(len(P), np.bool_), np.array([0, len(P)], np.int64), 1)
    offset_sources(mq.kernel_data, P, P, np.array([0, len(P)], np.int64), np.ones(1), 2 * h, h, h, 0.5 * h,
                   OUTSIDE_RATIO, OUTSIDE_MIN_M)
    own_points(np.array([0, len(P)], np.int64), np.zeros(1, np.int64), np.array([0, len(P)], np.int64))
    from .growing import GrowingIndex
    from .passes import Pass
    GrowingIndex(h).grow_to([Pass(P, P)], 1).near(P, 0, h)
    one = np.ones(len(P), np.bool_)
    select_runs(P, one, P, one, np.array([0, len(P)], np.int64), np.zeros(1, np.int64), np.ones(1), np.ones(1), 0.0,
                0.0, P, np.zeros(len(P), np.int64), h, h)
    clip_runs(P, np.ones(len(P), np.bool_), np.ones(len(P)), P, True, 0.0, True)
    from .bspline import rim_walk
    rim_walk(mq.kernel_data, P[:1], P[1:2] - P[:1], np.full(1, h), 1, h, h, OUTSIDE_RATIO, OUTSIDE_MIN_M)
    from .apart import Keeper
    box = (P.min(axis=0), P.max(axis=0))
    for cut_others in (True, False):                            # (index, queries, end cuts)
        keeper = Keeper(h, box, h, cut_others=cut_others, fixed=1)
        keeper.add_all([P])
        keeper.add(P + h)
        keeper.add(P[::-1] + 2 * h)

    for name in _PLAN_MODULES:
        importlib.import_module(name, __package__)
