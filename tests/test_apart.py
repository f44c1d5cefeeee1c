"""Passes kept a line width apart (helmetcam.plan.apart): the index answers as the line-width
measure does, and new passes are cut where they would run over ground already ground."""

from __future__ import annotations

import numpy as np

from helmetcam.plan import metrics
from helmetcam.plan.apart import APART_TOL_M, Keeper, SegmentIndex, stacked, stacked_tangents

MM = 1e-3
D_W = 5 * MM
STEP = 2 * MM
BOX = (np.full(3, -0.1), np.full(3, 0.1))


def line(x0, y0, x1, y1, step=STEP):
    """A straight pass in the plane z = 0 from (x0, y0) to (x1, y1) m, points every ``step``."""
    n = max(int(round(np.hypot(x1 - x0, y1 - y0) / step)), 1)
    t = np.linspace(0.0, 1.0, n + 1)
    return np.c_[x0 + t * (x1 - x0), y0 + t * (y1 - y0), np.zeros(n + 1)]


def test_segment_index_answers_as_the_line_width_measure(rng):
    passes = []
    for _ in range(25):                                   # gently curved passes, some near-parallel
        x0, y0 = rng.uniform(-0.03, 0.03, 2)
        ang = rng.choice([0.0, 0.2, 1.2]) + rng.normal(0, 0.05)
        s = np.arange(int(rng.integers(3, 20))) * STEP
        P = np.c_[x0 + s * np.cos(ang), y0 + s * np.sin(ang), 1e-3 * np.sin(30 * s)]
        passes.append(P)
    ix = SegmentIndex(D_W, 1.5 * STEP, BOX)
    ix.add_many(passes)
    w, _ = metrics.nearest_line_widths(passes, D_W, reach_factor=1.0)
    for i, P in enumerate(passes):
        d = ix.nearest(P, ix.tangents_of(i), i)
        np.testing.assert_allclose(np.where(np.isfinite(d), d, np.nan), w[i], atol=1e-12, equal_nan=True)


def test_stacked_tangents_are_the_unit_gradients_of_each_polyline(rng):
    polys = [rng.normal(size=(int(n), 3)) * 0.01 for n in rng.integers(0, 40, 30)] + [np.zeros((1, 3))]
    P, starts = stacked(polys)
    T = stacked_tangents(P, starts)
    for Q, a, b in zip(polys, starts[:-1], starts[1:]):
        if len(Q) < 2:
            assert np.all(T[a:b] == 0.0)
            continue
        G = np.gradient(Q, axis=0)
        np.testing.assert_allclose(T[a:b], G / np.linalg.norm(G, axis=1)[:, None], rtol=0, atol=1e-15)


def test_two_passes_meeting_at_a_slant_keep_the_line_width_and_a_continuation_keeps_its_end():
    k = Keeper(D_W, BOX, 1.5 * STEP)
    k.add_whole(line(0.0, 0.0, 0.04, 0.0))                       # a seed
    B = line(0.0, 0.004, 0.04, 0.004 + 0.04 * np.tan(np.radians(10)))   # from 4 mm beside it, opening
    kept = k.add(B)
    assert len(kept.pieces) == 1
    a, b = kept.pieces[0]
    assert a > 0 and b == len(B)                                  # cut where it ran within d_w
    d = np.abs(B[a:, 1] - 0.0)
    assert d.min() >= D_W - APART_TOL_M - 1e-12
    assert B[a - 1, 1] < D_W - APART_TOL_M                        # ... and no further
    C = line(0.04, 0.0, 0.07, 0.0)                                # continues the seed end to end
    assert k.add(C).pieces == [(0, len(C))]


def test_passes_added_one_after_the_other_never_come_nearer_than_the_line_width(rng):
    """Random fans of slanted passes (as shards meet near the rim), added one after the other:
    what is kept of each, measured as the line width is against what is kept of those before it,
    never lies nearer than d_w - tol to them (their ends cut back where the measure sees the new
    pass from there); the seed (fixed) is never cut."""
    for _ in range(20):
        k = Keeper(D_W, BOX, 1.5 * STEP, fixed=1)
        seed = line(-0.04, 0.0, 0.04, 0.0)
        k.add_whole(seed)
        kept = [[(0, len(seed))]]
        passes = [seed]
        for _ in range(6):
            x0, y0 = rng.uniform(-0.03, 0.03), rng.uniform(-0.01, 0.01)
            ang = rng.normal(0.0, 0.3)
            L = rng.uniform(0.01, 0.04)
            P = line(x0, y0, x0 + L * np.cos(ang), y0 + L * np.sin(ang))
            out = k.add(P)
            for j, (a, b) in out.cut.items():
                assert j >= 1                                        # (the seed stays whole)
                kept[j] = [(max(a0, a), min(b0, b)) for a0, b0 in kept[j] if min(b0, b) - max(a0, a) >= 2]
            kept.append(out.pieces)
            passes.append(P)
            before = [passes[i][a:b] for i, rr in enumerate(kept[:-1]) for a, b in rr]
            new = [P[a:b] for a, b in out.pieces]
            w, _ = metrics.nearest_line_widths(new + before, D_W, reach_factor=1.0)
            w = np.concatenate(w[:len(new)]) if new else np.zeros(0)
            assert np.all(np.isnan(w) | (w >= D_W - APART_TOL_M - 1e-9))


def test_fill_mode_counts_ends_and_leaves_the_others_whole():
    k = Keeper(D_W, BOX, 1.5 * STEP, cut_others=False)
    A = line(0.0, 0.0, 0.02, 0.0)
    k.add_all([A])
    F = line(0.019, 0.002, 0.04, 0.002)                          # a fill whose start lies 2 mm beside A's end
    kept = k.add(F)
    assert not kept.cut
    a, b = kept.pieces[0]
    assert a > 0 and b == len(F)
    assert np.min(np.linalg.norm(F[a:, None, :] - A[None], axis=2)) >= D_W - APART_TOL_M
    assert k.add(line(0.0, 0.001, 0.02, 0.001)).pieces == []     # lying on A: nothing is kept


def test_add_all_within_a_box_adds_only_the_passes_whose_box_meets_it():
    k = Keeper(D_W, BOX, 1.5 * STEP, cut_others=False)
    near, far = line(0.0, 0.0, 0.02, 0.0), line(0.0, 0.05, 0.02, 0.05)
    k.add_all([far, np.zeros((0, 3)), near], within_m=(np.array([-0.01, -0.01, -0.01]), np.array([0.03, 0.01, 0.01])))
    assert k.index.n == 1
    np.testing.assert_array_equal(k.index.points_of(0), near)
    F = line(0.0, 0.001, 0.02, 0.001)                            # on the pass added: nothing is kept
    assert k.add(F).pieces == []
    G = line(0.0, 0.051, 0.02, 0.051)                            # on the one left out: kept whole
    assert k.add(G).pieces == [(0, len(G))]
