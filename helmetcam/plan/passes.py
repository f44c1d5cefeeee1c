"""Pass geometry shared by the planners: contact points on the mesh at an exact step (paper
III-C-1, eq. 14-18) and, for offset passes, at an exact distance d_w from the neighbouring pass
(III-C-2, corrected by Newton steps on the exact distance instead of the tangent approximation).

All arrays in metres, work frame.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .meshquery import OUTSIDE_MIN_M, OUTSIDE_RATIO, MeshQuery
from .polyline import PolylineData, PolylineSet, resample_fixed


@dataclass
class Pass:
    """One grinding pass: contact points (K, 3) and outward normals (K, 3), work frame.

    region: index of the shard/side region; k: offset count from the seed in that region;
    ref: index of the pass it was offset from (-1 for a seed); neighbours: the passes of the
    front it was offset from (its neighbouring pass when that one is split by a gap)."""

    points: np.ndarray
    normals: np.ndarray
    region: int = 0
    k: int = 0
    ref: int = -1
    neighbours: tuple = ()      # all passes of the front it was offset from (split passes)


def finalize_many(curves: list[np.ndarray], step_m: float, tolerance_m: float, mq: MeshQuery,
                  ref: PolylineSet | None = None, d_w: float = 0.0, groups: list[int] | None = None,
                  redo_tol_m: float = 2e-6, end_tol_m: float = 5e-6, plain: np.ndarray | None = None):
    """Contact points of several dense curves (M_i, 3) on the mesh at once.  Returns a list of
    (points (K_i, 3), normals (K_i, 3)), one per curve (K_i may be 0).

    * with ``ref``, the two end points of each curve are first brought to d_w from it (a run's end
      is a region crossing or a rim point, off the line width);
    * the points at the exact step along each curve (``kernels.step_many``), then onto the mesh: with
      ``ref`` by one Newton step to distance d_w from it (the dense curve already lies at d_w at
      its vertices, only the chord sagitta is corrected; groups: the group of each curve in
      ``ref``), else projected;
    * passes whose chords came out uneven (an end point moved onto the mesh boundary) are
      resampled once more on their own contact points (twice at most);
    * with ``ref``: an end point off the line width by more than ``end_tol_m``, measured to the
      neighbours without their extensions (``plain``: (n points of ref,) bool, the points that are
      the neighbours' own; all of them when None), is trimmed, and again while the new end is off
      too (an end clamped onto an oblique rim, the end of a piece next to a gap, a piece offset
      from the extension of a short neighbour);
    * a chord within 3 of an end uneven (against the pass's median chord, or for a pass of under
      6 points against the step and its tolerance) is trimmed (a pass left with under 2 points
      comes back empty).
    One compiled call (``roundkernels.finalize_many``)."""
    if not curves:
        return []
    lens = np.array([len(D) for D in curves], np.int64)
    P, N, K = finalize_flat(np.concatenate(curves), lens, step_m, tolerance_m, mq, ref, d_w, groups,
                            redo_tol_m, end_tol_m, plain)
    ends = np.cumsum(K)
    return [(P[e - k:e], N[e - k:e]) for e, k in zip(ends, K)]


def finalize_flat(D_all: np.ndarray, lens: np.ndarray, step_m: float, tolerance_m: float, mq: MeshQuery,
                  ref: PolylineSet | None = None, d_w: float = 0.0, groups=None, redo_tol_m: float = 2e-6,
                  end_tol_m: float = 5e-6, plain: np.ndarray | None = None):
    """``finalize_many`` of the dense curves stacked in D_all (sum lens, 3), curve i its next
    lens[i] rows (groups: (n curves,) or a list, with ``ref``).  Returns the contact points
    stacked: (points (R, 3), normals (R, 3), K (n,) int64 points per curve)."""
    from . import roundkernels
    lens = np.asarray(lens, np.int64)
    D_all = np.ascontiguousarray(D_all, np.float64)
    starts = np.concatenate(([0], np.cumsum(lens)))
    has_ref = ref is not None
    if has_ref:
        cg = ref.group_index(len(lens), groups)
        grid, pseg = ref.grid, ref.segment_start
        if plain is None:
            plain = np.ones(len(ref.points), bool)
        plain = np.asarray(plain, bool)
        if plain.shape != (len(ref.points),):
            raise ValueError("finalize_many: plain needs one flag per point of ref")
        # the segments of the neighbours' own points, and the ends of the runs of own points
        accept, pfirst, plast = roundkernels.own_segments(plain, ref.first, ref.last, pseg)
    else:
        grid = _dummy_grid()
        cg = np.zeros(len(lens), np.int64)
        pseg, pfirst, plast = np.zeros(0, np.int64), np.zeros(0, bool), np.zeros(0, bool)
        accept = np.ones(1, bool)
    job = roundkernels.FinalizeJob(D_all, starts, cg, has_ref, PolylineData(grid.kernel_data, pseg, pfirst, plast),
                                   accept, float(step_m), float(tolerance_m), float(d_w), float(redo_tol_m),
                                   float(end_tol_m), OUTSIDE_RATIO, OUTSIDE_MIN_M)
    return roundkernels.finalize_many(mq.kernel_data, job)


@functools.lru_cache(maxsize=1)
def _dummy_grid():
    """A one-segment ``cellgrid.SegmentGrid``: stands in for the reference polylines of a call
    without them (the compiled kernel takes one of the same type)."""
    from .cellgrid import SegmentGrid
    return SegmentGrid(np.zeros((1, 3)), np.ones((1, 3)), np.zeros(1, np.int64), 1.0)


def nearest_pass(passes: list[Pass], ids: list[int], P: np.ndarray) -> int:
    """The pass among ``ids`` whose points are nearest to P's centre (-1 when none)."""
    if not ids:
        return -1
    c = P.mean(axis=0)
    d = [np.min(np.linalg.norm(passes[i].points - c, axis=1)) for i in ids]
    return ids[int(np.argmin(d))]


def passes_from_levels(mq, k_max: int, chains_at, step_m: float) -> list[Pass]:
    """Passes of a level-by-level baseline planner (section, geodesic), in the work frame.

    chains_at(k, side) -> list of (M, 3) polylines of level k on side +1/-1 (level 0 is the seed
    and is asked once, with side +1).  Each chain is sampled every ``step_m`` from its start and
    projected onto the mesh; ``ref`` is the nearest pass of the previous level on the same side.
    """
    passes: list[Pass] = []
    prev: dict[int, list[int]] = {1: [], -1: []}
    for k in range(0, k_max + 1):
        for side in ((1,) if k == 0 else (1, -1)):
            ids = []
            for C in chains_at(k, side):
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
