"""The project's planner (paper III-B/C, improved): shards by E1/E2, a B-spline seed curve on
E1 resampled equidistantly, then passes offset by exactly d_w from the previous one.

Improvements over the paper, each measured by ``helmetcam bench plan``:
* the offset p' = p + d_w n_x (III-C-2) is only the first guess; Newton steps on the exact
  Euclidean distance to the previous pass's contact polyline, each projected onto the mesh, put
  the candidates within OFFSET_TOL_M of d_w and every contact point at d_w (no tangent
  approximation, so large line widths stay accurate);
* the step is made exact per chord (``passes.finalize_many``) instead of per arc length;
* error points (eq. 21) are removed by a distance band and an order test on the new curve;
* the seed is ground once (the -X regions' shadow rounds see it as their own ground);
* the removal map's defects (issue 16): a pass end on E2 keeps its crossing point unless it
  lies on the other half's pass (``_Apart``); two runs of one source a fraction of a step apart
  (error points round a sharp bend) are joined (``_joined_runs``); a pass end short of an oblique
  rim is carried on to it along the surface (``_to_rim``, ``rim_walk``);
* a new pass is cut where it comes nearer than d_w to a near-parallel pass (``apart``: the
  passes of E2's two halves meeting at a slant near the rim, an offset folding onto older
  ground).

Work frame (``pose``): E1 is the plane x = x_c, E2 the plane y = y_c through the box centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import splev, splprep

from .growing import GrowingIndex
from .jit import njit
from .kernels import NewtonSettings
from .meshquery import OUTSIDE_MIN_M, OUTSIDE_RATIO, MeshQuery, project_one
from .passes import Pass, finalize_flat, finalize_many
from .polyline import PolylineSet, arc_length, plane_section, split_rows

OFFSET_TOL_M = 2e-5     # offset candidates: distance to the neighbouring pass within this of d_w
FIRST_TRUST = 0.1       # a first guess (about d_w^2 / 2R off the mesh) takes a walk's answer within 0.1 d_w
SHADOW_MARGIN = 2       # shadow rounds: candidates worked out this many points round a guess on new ground
RIM_REACH = 2.0         # a pass end up to this many d_w short of the rim (ahead, along the surface) is carried on to it
RIM_OFF_M = 0.5e-3      # (its points: on the mesh within the paper's 0.5 mm)
RIM_CHORD_TOL_M = 1e-6  # (and at the pass's own chord within this)
CROSSING_TOL_M = 1e-5   # a pass end this near E2 (y = y_c) is its crossing point into the other half
CROSSING_APART = 0.5    # a crossing point keeps only this share of d_w from the near-parallel passes


@dataclass(frozen=True)
class Region:
    """A shard side: offsets move towards side * X; half (+1/-1/0) keeps y on one side of E2
    (a point is inside where side (x - x_c) >= 0 and half (y - y_c) >= 0: ``roundkernels.select_runs``)."""

    side: int
    half: int


def regions_for(shards: int) -> list[Region]:
    """Regions in execution order (a continuous sweep from +X to -X, E2 halves alternating)."""
    if shards == 4:
        return [Region(1, 1), Region(-1, 1), Region(-1, -1), Region(1, -1)]
    return [Region(1, 0), Region(-1, 0)]


def _clip_runs(X: np.ndarray, valid: np.ndarray, g: np.ndarray, rim: np.ndarray | None = None,
               min_len: float = 0.0, split_jumps: bool = False) -> list[np.ndarray]:
    """Split the ordered candidates X (N, 3) into runs of valid points inside (g >= 0); a run is
    closed at a region boundary by the linear crossing point and at the rim by the boundary point
    ``rim`` of the first outside candidate (compiled: ``kernels.clip_runs``)."""
    from .kernels import clip_runs
    if not np.any(valid & (g >= 0)):
        return []
    X = np.ascontiguousarray(X, np.float64)
    has_rim = rim is not None
    P, lens = clip_runs(X, np.ascontiguousarray(valid, np.bool_), np.ascontiguousarray(g, np.float64),
                        np.ascontiguousarray(rim, np.float64) if has_rim else X, has_rim, float(min_len),
                        bool(split_jumps))
    return split_rows(P, lens)


def seed_curves(chains: list[np.ndarray], yc: float, region: Region, step_m: float) -> list[np.ndarray]:
    """The section of the region's shard with E1 (``chains``: section of the mesh with x = x_c),
    fitted with a cubic B-spline (eq. 11-13) and evaluated densely; ordered with increasing y.
    List of dense (M, 3) curves."""
    out = []
    for C in chains:
        if len(C) > 2 and np.allclose(C[0], C[-1]):
            C = C[:-1]
        if C[-1, 1] < C[0, 1]:
            C = C[::-1]
        g = np.full(len(C), 1.0) if not region.half else region.half * (C[:, 1] - yc)
        for run in _clip_runs(C, np.ones(len(C), bool), g, min_len=0.5 * step_m):
            out.append(_bspline_dense(run, step_m))
    return out


def _bspline_dense(C: np.ndarray, step_m: float) -> np.ndarray:
    """Interpolating cubic B-spline through C (K, 3), evaluated at ~step/8 spacing."""
    keep = np.r_[True, np.linalg.norm(np.diff(C, axis=0), axis=1) > 1e-7]
    C = C[keep]
    if len(C) < 4:
        return C
    s = arc_length(C)
    tck, _ = splprep(C.T, u=s / s[-1], k=3, s=0)
    m = max(8, int(np.ceil(s[-1] / (step_m / 8))))
    return np.stack(splev(np.linspace(0, 1, m + 1), tck), axis=1)


@dataclass(frozen=True)
class Grown:
    """passes: all passes of the bspline planner (seeds first); covered: ``plan_passes``'s cover
    of all of them (None without one)."""

    passes: list[Pass]
    covered: np.ndarray | None


def plan_passes(mq: MeshQuery, extent_m: np.ndarray, step_m: float, d_w: float, shards: int,
                tolerance_m: float, max_passes: int = 5000, chains: list | None = None, cover=None,
                worker=None) -> Grown:
    """All passes of the bspline planner: the seeds, then the passes of every region, offset
    round after round (``_grow``).  The regions grow independently, so two groups of them (the
    two sides of E1) grow at once, one in the worker process ``worker`` (a ``worker.PlanWorker``
    of mq; None: one after the other here); the result does not depend on it.
    Each pass records its region, offset count k and the pass it was offset from.  cover: None,
    or a picklable function of (mq, list of (K_i, 3) polylines) returning a bool mask whose OR over
    several lists is that of their union (``fill.covered``): each group applies it to its own
    passes."""
    xc, yc = 0.5 * extent_m[0], 0.5 * extent_m[1]
    passes: list[Pass] = []
    regions = regions_for(shards)
    seed_ids: dict[int, list[int]] = {}
    if chains is None:                                       # the section with E1 (``prepared`` has it)
        chains = plane_section(mq.vertices, mq.faces, np.array([xc, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    for half in sorted({r.half for r in regions}, reverse=True):
        seeds = seed_curves(chains, yc, Region(1, half), step_m)
        ids = []
        for X, N in finalize_many(seeds, step_m, tolerance_m, mq):
            if len(X) >= 2:
                passes.append(Pass(X, N, region=-1, k=0, ref=-1))
                ids.append(len(passes) - 1)
        seed_ids[half] = ids
    current, sigma = {}, {}
    for ri, region in enumerate(regions):
        current[ri] = list(seed_ids[region.half])
        if region.side > 0:                                  # the seed is ground on the +X side
            for i in current[ri]:
                passes[i].region = ri
        # offset direction sign: n_x = sigma * (n_y x n_z) points to side * X
        tot = 0.0
        for i in current[ri]:
            P, N = passes[i].points, passes[i].normals
            tot += np.sum(np.cross(np.gradient(P, axis=0), N)[:, 0])
        sigma[ri] = float(np.sign(tot) or 1.0) * region.side
    n0 = len(passes)

    # the two groups: the regions on the +X side and on the -X side of E1 (a shell's two sides
    # are much alike; its front and back halves, across E2, are not always: pasgt); the second in
    # the worker process (max_passes: shared by the two groups)
    ga = [i for i, r in enumerate(regions) if r.side > 0]
    gb = [i for i, r in enumerate(regions) if r.side < 0]
    growth = Growth(passes, regions, current, sigma, xc, yc, step_m, d_w, tolerance_m, n0 + (max_passes - n0) // 2,
                    cover)
    job_a, job_b = GroupJob(tuple(ga), True, growth), GroupJob(tuple(gb), False, growth)
    if worker is None:
        (new_a, mask_a), (new_b, mask_b) = grow_group(mq, job_a), grow_group(mq, job_b)
    else:
        (new_a, mask_a), (new_b, mask_b) = worker.pair(lambda: grow_group(mq, job_a), grow_group, (job_b,))
    new_a, new_b = _unpacked(new_a), _unpacked(new_b)
    shift = len(new_a)                                       # b's passes follow a's
    for p in new_b:
        p.ref = p.ref + shift if p.ref >= n0 else p.ref
        p.neighbours = tuple(i + shift if i >= n0 else i for i in p.neighbours)
    return Grown(passes + new_a + new_b, None if cover is None else mask_a | mask_b)


@dataclass(frozen=True)
class Growth:
    """What the regions grow from (``plan_passes``): the passes so far (the seeds), the regions,
    each region's current front ``current[ri]`` (pass ids) and offset sign ``sigma[ri]``, the
    work frame's centre (xc, yc) m, the step, line width and step tolerance (m), the pass budget of
    one group and the cover (see ``plan_passes``)."""

    passes: list
    regions: list
    current: dict
    sigma: dict
    xc: float
    yc: float
    step_m: float
    d_w: float
    tolerance_m: float
    max_passes: int
    cover: object


@dataclass(frozen=True)
class GroupJob:
    """One process group's share of a ``Growth``: the regions ``ris`` (indices into its regions)
    and whether its cover mask takes in the seeds (``with_seeds``)."""

    ris: tuple
    with_seeds: bool
    growth: Growth


def grow_group(mq, job: GroupJob):
    """One process group's work: the passes of the regions ``job.ris`` (``_grow``) and, with a
    cover, its mask of their samples (and of the seeds', ``job.with_seeds``).  Returns (new passes
    ``_packed``, mask or None).  Module level, so that ``PlanWorker.pair`` can send it to its worker."""
    g = job.growth
    new = _grow(mq, list(g.passes), g, job.ris)
    mask = None if g.cover is None else g.cover(mq, [p.points for p in (g.passes if job.with_seeds else []) + new])
    return _packed(new), mask


def _packed(passes: list[Pass]) -> tuple:
    """The passes as a few flat arrays (they pickle 3x faster than the Pass objects): stacked
    points and normals (sum K_i, 3), K_i, (region, k, ref) per pass, the neighbour tuples."""
    if not passes:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros((0, 3), np.int64), []
    meta = np.array([(p.region, p.k, p.ref) for p in passes], np.int64).reshape(-1, 3)
    return (np.concatenate([p.points for p in passes]), np.concatenate([p.normals for p in passes]),
            np.array([len(p.points) for p in passes], np.int64), meta, [p.neighbours for p in passes])


def _unpacked(packed: tuple) -> list[Pass]:
    """``_packed``'s passes again."""
    P, N, lens, meta, nbrs = packed
    ends = np.cumsum(lens)
    return [Pass(P[e - k:e], N[e - k:e], region=int(m[0]), k=int(m[1]), ref=int(m[2]), neighbours=tuple(nb))
            for e, k, m, nb in zip(ends, lens, meta, nbrs)]


def _grow(mq, passes: list[Pass], growth: Growth, ris) -> list[Pass]:
    """The offset passes of the regions ``ris`` (indices into ``growth.regions``), grown from their
    seeds ``growth.current[ri]`` (pass ids in ``passes``, the seeds) with offset sign
    ``growth.sigma[ri]``; ``passes`` (a copy of ``growth.passes``) is extended here, and its new
    passes are returned (their ref / neighbours index into the extended list)."""
    regions, current, sigma = growth.regions, growth.current, growth.sigma
    xc, yc, step_m, d_w = growth.xc, growth.yc, growth.step_m, growth.d_w
    tolerance_m, max_passes = growth.tolerance_m, growth.max_passes
    n0 = len(passes)
    # fronts: (region, sigma, pass ids, shadow); forward fronts first, then the shadow phase:
    # offsets backwards from every pass into ground no pass has reached (behind a hole, where the
    # forward offsets were cut off), continued until they die out.
    fronts = [(ri, regions[ri], sigma[ri], list(current[ri]), False) for ri in ris if current[ri]]
    k = 0
    k_shadow0 = -1
    indexes = {False: GrowingIndex(1.5 * d_w, mq.box_m), True: GrowingIndex(0.75 * d_w, mq.box_m)}   # by phase
    n_after = [n0]                                            # len(passes) after each round (0: the seeds)
    halves = {ri for ri in ris if regions[ri].half}
    apart = _Apart(passes, mq.box_m, step_m, d_w, yc, halves)   # (the passes so far: the seeds)
    rim_tree = _rim_points(mq)
    phase_shadow = False
    while len(passes) < max_passes:
        if not fronts:
            if phase_shadow:
                break
            phase_shadow = True
            k_shadow0 = k
            fronts = [(ri, regions[ri], -sigma[ri], [i for i, p in enumerate(passes) if p.region == ri], True)
                      for ri in ris]
            fronts = [f for f in fronts if f[3]]
            if not fronts:
                break
        k += 1
        # the passes a new point must keep away from, in its own region (one front per region):
        # shadow phase, all passes; forward, passes two or more rounds back
        shadow = fronts[0][4]
        n_old = len(passes) if shadow else (n_after[k - 2] if k >= 2 else 0)   # (passes[:n] have p.k <= k - 2)
        older = indexes[shadow].grow_to(passes, n_old) if n_old else None
        if shadow and k == k_shadow0 + 1:
            # the seed is ground once, as a pass of the +X side: the shadow offsets of the -X
            # regions (back from their first passes) must see it as their own ground too
            for ri in ris:
                if regions[ri].side < 0:
                    for pid in current[ri]:
                        older.add(passes[pid].points, ri)
            fronts = _shadow_sources(passes, fronts, older, d_w)
            if not fronts:
                break
        new = apart.round(passes, _offset_round(mq, passes, fronts, xc, yc, step_m, d_w, tolerance_m, older, shadow,
                                                rim_tree))
        nxt: dict[int, list[int]] = {}
        for ji, p in new:
            p.k = k
            passes.append(p)
            if len(p.points) >= 2:                            # (a piece cut away entirely: no front)
                nxt.setdefault(ji, []).append(len(passes) - 1)
        fronts = [(f[0], f[1], f[2], nxt[ji], f[4]) for ji, f in enumerate(fronts) if ji in nxt]
        n_after.append(len(passes))
    return passes[n0:]


class _Apart:
    """The group's passes kept a line width apart (``apart.Keeper``), in step with its list of
    passes: each keeper pass is one new pass of a round, which may have become several passes of
    the list (pieces).

    A pass end on E2 (y = yc, within CROSSING_TOL_M) of a region of the ``halves`` (E2's halves:
    region ids) is the point where it meets its continuation in the other half; it keeps only
    CROSSING_APART d_w from the passes beside it.  The two halves' passes meet there at a slant on
    an unsymmetric shell (up to ~25 degrees on a stahlhelm's flanks), so the other half's pass
    before comes a little nearer than d_w to the crossing point; cutting that point would leave
    both halves' passes a step short of E2 (removal about 0.6x across the gap) where keeping it
    overlaps by d_w minus that distance.  The keeper takes that limit per point
    (``apart.Keeper.add_each``): it keeps the crossing point of a new pass, and of an earlier pass
    whose end a new pass would cut back by that one point only."""

    def __init__(self, passes: list[Pass], box_m, step_m: float, d_w: float, yc: float = 0.0,
                 halves: set | frozenset = frozenset()):
        from .apart import Keeper
        self.keeper = Keeper(d_w, box_m, 1.5 * step_m, fixed=len(passes))
        self.yc, self.halves, self.crossing_lim_m = float(yc), set(halves), CROSSING_APART * d_w
        self.keeper.add_all([p.points for p in passes])            # the seeds, never cut
        # keeper id -> [(list index, a, b)]: its pieces in the list, as points [a, b) of it
        self.pieces: list[list[tuple[int, int, int]]] = [[(i, 0, len(p.points))] for i, p in enumerate(passes)]

    def round(self, passes: list[Pass], new: list) -> list:
        """The round's new passes ``new`` (list of (front index, Pass)) cut where they come nearer
        than the line width to a near-parallel pass (one of the group's so far, or a new one before
        it), in list order; the passes whose ends come that near to a new one are cut back, in
        place.  Two shards' passes meeting at a slant near the rim (the regions of E2's two halves
        on one side of E1), or an offset folding onto older ground.  Returns the kept pieces as
        (front index, Pass), in order; the caller appends them to ``passes`` in that order."""
        if not new:
            return []
        kept = self.keeper.add_each([p.points for _, p in new], [self._limits(p) for _, p in new])   # (one call)
        out = []
        n = len(passes)
        for (ji, p), pieces in zip(new, kept.pieces):
            ids = []
            for a, b in pieces:
                q = p if (a, b) == (0, len(p.points)) else Pass(p.points[a:b], p.normals[a:b], region=p.region,
                                                                 k=p.k, ref=p.ref, neighbours=p.neighbours)
                ids.append((n + len(out), a, b))
                out.append((ji, q))
            self.pieces.append(ids)
        for j, (a, b) in kept.cut.items():           # (what they keep at the end of the round: the cuts nest)
            self._cut(passes, out, j, a, b)
        return out

    def _limits(self, p: Pass) -> np.ndarray | None:
        """(K,) how far each point of the new pass p keeps from the passes beside it (the
        keeper's limit, CROSSING_APART d_w at a crossing end); None: the keeper's everywhere."""
        if p.region not in self.halves or len(p.points) < 2:
            return None
        y0, y1 = float(p.points[0, 1]), float(p.points[-1, 1])
        c0, c1 = abs(y0 - self.yc) <= CROSSING_TOL_M, abs(y1 - self.yc) <= CROSSING_TOL_M
        if not (c0 or c1):
            return None
        lim = np.full(len(p.points), self.keeper.lim_m)
        if c0:
            lim[0] = self.crossing_lim_m
        if c1:
            lim[-1] = self.crossing_lim_m
        return lim

    def _cut(self, passes: list[Pass], this_round: list, j: int, a: int, b: int) -> None:
        """Keeper pass j keeps its points [a, b): so do its pieces (in ``passes``, or of this
        round's ``this_round``, which follow them); a piece left with under 2 points is emptied."""
        out = []
        for i, pa, pb in self.pieces[j]:
            lo, hi = max(pa, a), min(pb, b)
            if hi - lo < 2:
                lo = hi = pa
            p = passes[i] if i < len(passes) else this_round[i - len(passes)][1]
            p.points, p.normals = p.points[lo - pa:hi - pa], p.normals[lo - pa:hi - pa]
            out.append((i, lo, hi))
        self.pieces[j] = out


def _shadow_sources(passes, fronts, older, d_w):
    """Keep, of the shadow fronts, only passes whose backward first guess lands away from every
    pass of the region (cheap test, ``older``: the ``growing.GrowingIndex``, before the projected
    offset; most passes have their neighbour there)."""
    cand = [(fi, pid) for fi, f in enumerate(fronts) for pid in f[3] if len(passes[pid].points) >= 2]
    if older is None or not cand:
        return []
    from .roundkernels import offset_directions
    P = np.concatenate([passes[pid].points for _, pid in cand])
    N = np.concatenate([passes[pid].normals for _, pid in cand])
    lens = np.array([len(passes[pid].points) for _, pid in cand])
    _, _, guess = offset_directions(P, N, np.concatenate(([0], np.cumsum(lens))),
                                    np.array([fronts[fi][2] for fi, _ in cand], np.float64), float(d_w))
    away = ~older.near(guess, np.repeat([fronts[fi][0] for fi, _ in cand], lens), 0.5 * d_w)   # one query
    ends = np.cumsum(lens)
    keep: dict[int, list[int]] = {}
    for (fi, pid), a, b in zip(cand, ends - lens, ends):
        if away[a:b].any():
            keep.setdefault(fi, []).append(pid)
    return [(f[0], f[1], f[2], keep[fi], f[4]) for fi, f in enumerate(fronts) if fi in keep]


def _offset_round(mq, passes: list[Pass], jobs, xc, yc, step_m, d_w, tolerance_m, older=None, shadow=False,
                  rim_tree=None):
    """The passes at d_w beyond the passes of every front (paper III-C-2, 3); returns a list of
    (front index, Pass).  ``older``: a ``growing.GrowingIndex`` or None: a new point nearer to the
    passes of its region there than its ``lim_m`` would run over ground already covered (an offset
    folding round an end, or a shadow offset running back over the forward passes).  ``shadow``
    (with ``older``): only the candidates within SHADOW_MARGIN points of a first guess farther
    than d_w / 2 from every pass of its region are worked out (as ``_shadow_sources`` picks the
    passes: a shadow offset mostly lands on covered ground, and a guess that close to a pass
    stays nearer than ``lim_m`` once on the mesh at d_w)."""
    from .roundkernels import near_rows, offset_candidates, offset_sources, own_points, select_runs
    owner = [(ri, region, pid, ji) for ji, (ri, region, sigma, ids, _) in enumerate(jobs) for pid in ids]
    sig = np.array([jobs[ji][2] for ji, (ri, region, sigma, ids, _) in enumerate(jobs) for _ in ids], np.float64)
    P_all = np.concatenate([passes[o[2]].points for o in owner])
    N_all = np.concatenate([passes[o[2]].normals for o in owner])
    p_starts = np.concatenate(([0], np.cumsum([len(passes[o[2]].points) for o in owner])))
    # each pass with its extensions (d_w + 2 steps at both ends, following the surface, stopped at
    # its boundary by the paper's 0.5 mm rule), its tangents n_y and offset directions n_x
    src = offset_sources(mq.kernel_data, P_all, N_all, p_starts, sig, d_w + 2 * step_m, step_m, d_w, 0.5e-3,
                         OUTSIDE_RATIO, OUTSIDE_MIN_M)
    S, Ny, Nx, X0, lens, heads = src.points, src.tangents, src.directions, src.guesses, src.lens, src.heads
    starts = np.concatenate(([0], np.cumsum(lens)))
    grp = np.array([o[0] for o in owner], np.int64)            # the region of each source
    G = np.repeat(grp, lens)
    ref = PolylineSet.from_concatenated(S, lens, grp, cell_m=1.5 * d_w)   # the neighbouring passes (+ extensions)
    # the candidates and their validity (on the mesh, at d_w, on the offset side, foot inside its
    # polyline), the boundary points of off-mesh guesses, the foot's point on the source.  They
    # only have to fall in the distance band; the contact points resampled from them get their own
    # Newton step (``finalize_flat``), which takes an error of OFFSET_TOL_M to below 0.1 um
    # (quadratic), so a first guess that good is not corrected here
    compute = np.ones(len(X0), bool)
    if shadow and older is not None:
        compute = near_rows(~older.near(X0, G, 0.5 * d_w), starts, SHADOW_MARGIN)
        if not compute.any():
            return []
    newton = NewtonSettings(float(d_w), OFFSET_TOL_M, 3, OUTSIDE_RATIO, OUTSIDE_MIN_M, FIRST_TRUST * d_w)
    cand = offset_candidates(mq.kernel_data, ref.kernel_data, X0, G, Nx, newton, compute)
    X, valid, rim, src_point = cand.points, cand.valid, cand.rim, cand.source_point
    clear_of_older = ~older.near(X, G, older.lim_m, ask=valid) if older is not None else np.ones(len(X), bool)
    # (only the valid ones are looked at, and only they matter)
    # error points (order test), overlaps, the region and the rim: the runs of each source, and the
    # source most of its candidates were brought to d_w from (its neighbouring pass)
    R, run_lens, run_src, run_near = select_runs(
        X, valid, Ny, clear_of_older, starts, grp,
        np.array([o[1].side for o in owner], np.float64), np.array([o[1].half for o in owner], np.float64),
        float(xc), float(yc), rim, src_point, float(step_m), 0.5 * d_w)
    R, run_lens, run_src, run_near = _joined_runs(R, run_lens, run_src, run_near, step_m)
    plain = own_points(starts, heads, p_starts)   # (the end trims measure to them, not to the extensions)
    P, NN, K = finalize_flat(R, run_lens, step_m, tolerance_m, mq, ref, d_w, grp[run_src], plain=plain)
    P, NN, K = _to_rim(mq, P, NN, K, grp[run_src], np.array([owner[j][1].side for j in run_src.tolist()]),
                       np.array([owner[j][1].half for j in run_src.tolist()]), xc, yc, older, RIM_REACH * d_w,
                       rim_tree)
    out = []
    e = 0
    for k, j, nb in zip(K.tolist(), run_src.tolist(), run_near.tolist()):
        e += k
        if k >= 2:
            ri, ji = owner[j][0], owner[j][3]
            out.append((ji, Pass(P[e - k:e], NN[e - k:e], region=ri, ref=owner[nb][2], neighbours=tuple(jobs[ji][3]))))
    return out


def _joined_runs(R: np.ndarray, lens: np.ndarray, src: np.ndarray, near: np.ndarray, gap_m: float):
    """The runs of ``select_runs`` (points R stacked, lens (n,), source and neighbouring source of
    each) with two runs of one source joined where the second starts within ``gap_m`` of the
    first's end: the error points (eq. 21) of an offset round a sharp bend of its pass (the
    stahlhelm's skirt crease) split it into two runs a fraction of a step apart, whose ends are
    then trimmed off the line width; the gap grows round by round behind them (a strip of ~0.4x
    across the crease).  Joined, the offset turns the corner.  Returns (R, lens, src, near)."""
    if len(lens) < 2:
        return R, lens, src, near
    e = np.cumsum(lens)
    gap = np.linalg.norm(R[e[:-1]] - R[e[:-1] - 1], axis=1)
    join = (src[1:] == src[:-1]) & (gap < gap_m)
    if not join.any():
        return R, lens, src, near
    group = np.r_[0, np.cumsum(~join)]
    first = np.r_[True, ~join]
    drop = np.zeros(len(R), bool)
    # the two runs' ends cross (the swallowtail's branches): the points round the join that turn
    # back (or coincide) are dropped, so that the joined run does not zigzag (its arc length,
    # which sets the step, would run out before its far end)
    for j in e[:-1][join].tolist():
        idx = np.arange(max(j - 3, 0), min(j + 3, len(R)))
        idx = idx[group[np.searchsorted(e, idx, side="right")] == group[np.searchsorted(e, j, side="right")]]
        for _ in range(4):
            if len(idx) < 3:
                break
            d = np.diff(R[idx], axis=0)
            back = np.einsum("ij,ij->i", d[:-1], d[1:]) <= 0.0
            back |= np.linalg.norm(d[1:], axis=1) < 1e-7
            if not back.any():
                break
            k = idx[1:-1][np.flatnonzero(back)[0]]
            drop[k] = True
            idx = idx[idx != k]
    L = np.bincount(group, lens - np.bincount(np.searchsorted(e, np.flatnonzero(drop), side="right"),
                                              minlength=len(lens))).astype(np.int64)
    return R[~drop], L, src[first], near[first]


def _rim_points(mq):
    """A KD-tree (``scipy.spatial.cKDTree``) of the mesh's boundary vertices (the walk's
    ``on_boundary``), or None (no walk data, or no boundary)."""
    from scipy.spatial import cKDTree
    walk = getattr(mq, "walk", None)
    on = getattr(walk, "on_boundary", None)
    if on is None or not np.any(on):
        return None
    return cKDTree(np.asarray(mq.vertices)[on])


def _to_rim(mq, P, NN, K, region, side, half, xc: float, yc: float, older, reach_m: float, rim_tree=None):
    """The new passes (contact points P, normals NN stacked, K (n,) points each; of regions
    ``region`` (n,) with shard sides ``side`` and E2 halves ``half``) carried on to the rim where
    an end stops short of it: an offset ends where its foot leaves the pass it is offset from,
    and on a rim oblique to the passes that is up to d_w tan(angle) short of the rim, a strip no
    pass grinds (the strip's end ramp leaves it under half depth; the fill does not see it, being
    within d_w / 2 of the pass end).  From each end a chord or more from the nearest boundary
    vertex and within ``reach_m`` of it (``rim_tree``: ``_rim_points``; None: every end), points
    at the pass's own chord onward along the surface (``rim_walk``), up to ``reach_m``; kept when
    the walk reached the rim, up to the first point outside the region (``select_runs``' test)
    or not clear of the older passes of its region (``older``: a ``growing.GrowingIndex`` or
    None, at its lim_m).  A pass end on E2 (a crossing point) is not carried on.  Returns (P, NN,
    K) again."""
    n = len(K)
    ends_at = np.cumsum(K)
    two = np.flatnonzero(K >= 2)
    if not len(two):
        return P, NN, K
    e1 = ends_at[two] - 1                                    # tail end rows, and the head ends
    s0 = ends_at[two] - K[two]
    row = np.concatenate((e1, s0))
    back = np.concatenate((e1 - 1, s0 + 1))
    L = np.linalg.norm(P[e1] - P[e1 - 1], axis=1)             # each pass's chord (all equal in a pass)
    c = np.concatenate((L, L))
    which = np.concatenate((two, two))
    is_tail = np.arange(len(row)) < len(two)
    go = (half[which] == 0) | (np.abs(P[row, 1] - yc) > CROSSING_TOL_M)   # (a crossing point stays)
    if rim_tree is not None and go.any():                    # (a chord or more from the rim, within reach)
        dist = rim_tree.query(P[row[go]], distance_upper_bound=reach_m)[0]
        go[go] = np.isfinite(dist) & (dist >= c[go])
    sel = np.flatnonzero(go)
    if not len(sel):
        return P, NN, K
    row, back, c, which, is_tail = row[sel], back[sel], c[sel], which[sel], is_tail[sel]
    u = P[row] - P[back]
    u /= np.maximum(np.linalg.norm(u, axis=1), 1e-15)[:, None]
    m = int(np.ceil(reach_m / max(float(c.min()), 1e-9)))
    Q, QN, cnt, reached = rim_walk(mq.kernel_data, np.ascontiguousarray(P[row]), np.ascontiguousarray(u),
                                   np.ascontiguousarray(c), m, RIM_OFF_M, RIM_CHORD_TOL_M, OUTSIDE_RATIO,
                                   OUTSIDE_MIN_M)
    E = len(row)
    ok = (np.arange(m)[None, :] < cnt[:, None]) & reached[:, None]          # (E, m): row j of end e
    if not ok.any():
        return P, NN, K
    e_of = np.repeat(np.arange(E), m)
    r = np.flatnonzero(ok.ravel())
    q, ri = Q[r], region[which[e_of[r]]]
    g = side[which[e_of[r]]] * (q[:, 0] - xc) + 1e-9
    hf = half[which[e_of[r]]]
    g = np.where(hf != 0, np.minimum(g, hf * (q[:, 1] - yc)), g)
    good = g >= 0
    if older is not None and good.any():
        good[good] = ~older.near(q[good], ri[good], older.lim_m)
    ok2 = np.zeros(E * m, bool)
    ok2[r] = good
    keep = np.cumprod(ok2.reshape(E, m), axis=1).astype(bool).ravel()    # up to the first that fails
    if not keep.any():
        return P, NN, K
    kr = np.flatnonzero(keep)
    Q, QN, ke, step = Q[kr], QN[kr], e_of[kr], kr % m + 1
    # every row's pass and its place in it: the own points 0..K-1, the head's extension before
    # them (-1, -2, ...), the tail's after them (K, K + 1, ...)
    owner = which[ke]
    place = np.where(is_tail[ke], K[owner] - 1 + step, -step)
    own = np.repeat(np.arange(n), K)
    own_place = np.arange(len(P)) - np.repeat(ends_at - K, K)
    order = np.lexsort((np.concatenate((own_place, place)), np.concatenate((own, owner))))
    K2 = K + np.bincount(owner, minlength=n)
    return np.concatenate((P, Q))[order], np.concatenate((NN, QN))[order], K2


@njit
def rim_walk(M, X0, U0, C, m, off_m, chord_tol, outside_ratio, outside_min_m):
    """From each point X0[e] (E, 3) on the mesh M (``meshquery.MeshData``), up to m points onward
    along the surface at the chord C[e] (m): each the projection of the point a chord ahead (the
    first along the unit U0[e], then along the chord before), the chord made exact by a second
    projection along the first one's.  A walk ends where the point ahead lies beyond the mesh
    boundary (``reached``), farther than off_m from the mesh (or no face within 1.5 chords), or
    where the chord is off by more than chord_tol.  Returns (points (E m, 3), normals (E m, 3): end e's j-th point at row e m + j;
    count (E,) int64; reached (E,) bool)."""
    E = X0.shape[0]
    Q, NQ = np.empty((E * m, 3)), np.empty((E * m, 3))
    cnt = np.zeros(E, np.int64)
    reached = np.zeros(E, np.bool_)
    for e in range(E):
        x0, x1, x2 = X0[e, 0], X0[e, 1], X0[e, 2]
        u0, u1, u2 = U0[e, 0], U0[e, 1], U0[e, 2]
        c = C[e]
        reach = 1.5 * c + off_m                          # (the point ahead is a chord from one on the mesh)
        f = -1
        for j in range(m):
            p = project_one(M, x0 + c * u0, x1 + c * u1, x2 + c * u2, f, outside_ratio, outside_min_m, reach,
                            off_m, False)
            if p.outside:
                reached[e] = True
                break
            if p.distance > off_m:
                break
            d0, d1, d2 = p.x - x0, p.y - x1, p.z - x2
            ln = max(np.sqrt(d0 * d0 + d1 * d1 + d2 * d2), 1e-15)
            p = project_one(M, x0 + c * d0 / ln, x1 + c * d1 / ln, x2 + c * d2 / ln, p.face, outside_ratio,
                            outside_min_m, reach, off_m, False)
            if p.outside:
                reached[e] = True
                break
            d0, d1, d2 = p.x - x0, p.y - x1, p.z - x2
            ln = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if p.distance > off_m or abs(ln - c) > chord_tol or ln <= 0.0:
                break
            k = e * m + j
            Q[k, 0], Q[k, 1], Q[k, 2] = p.x, p.y, p.z
            NQ[k, 0], NQ[k, 1], NQ[k, 2] = p.nx, p.ny, p.nz
            cnt[e] = j + 1
            u0, u1, u2 = d0 / ln, d1 / ln, d2 / ln
            x0, x1, x2 = p.x, p.y, p.z
            f = p.face
    return Q, NQ, cnt, reached
