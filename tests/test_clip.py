"""Clipping a tool path (helmetcam.plan.clip): kept rows unchanged, pieces re-joined by the planner's
transitions, excluded rows one to one with the rows left out."""

from __future__ import annotations

import numpy as np
import pytest

from helmetcam.plan.clip import MIN_PIECE_ROWS, SHORT_CODE, SHORT_REASON, clip_toolpath, pieces
from helmetcam.plan.toolpath import LEAD_ROWS
from helmetcam.types import CONTACT

MM = 1e-3


@pytest.fixture(scope="module")
def hemi_plan(sparse_hemisphere_plan):
    return sparse_hemisphere_plan


def _band_drop(tp, lo_m, hi_m):
    """Drop the contact rows with lo_m <= x < hi_m (a band across many passes)."""
    x = tp.positions_m[:, 0]
    return tp.is_contact & (x >= lo_m) & (x < hi_m)


def test_nothing_dropped_gives_the_planned_path(hemi_plan):
    _, surf, opts, tp = hemi_plan
    c = clip_toolpath(tp, np.zeros(len(tp), bool), np.full(len(tp), ""), surface=surf, opts=opts)
    assert len(c.excluded_rows) == 0 and c.kept_share == 1.0
    assert len(c.toolpath) == len(tp)
    np.testing.assert_array_equal(c.toolpath.pass_index, tp.pass_index)
    np.testing.assert_array_equal(c.toolpath.kind, tp.kind)
    # the transitions are the planner's own (made again from the same passes, same lift and mesh)
    np.testing.assert_allclose(c.toolpath.positions_m, tp.positions_m, atol=1e-12)
    np.testing.assert_allclose(c.toolpath.normals, tp.normals, atol=1e-12)
    np.testing.assert_array_equal(c.source_row[c.toolpath.is_contact], np.flatnonzero(tp.is_contact))


def test_band_clip_properties(hemi_plan):
    ts, surf, opts, tp = hemi_plan
    drop = _band_drop(tp, -0.012, 0.008)
    rng = np.random.default_rng(5)
    drop |= tp.is_contact & (rng.random(len(tp)) < 0.01)          # and some single rows elsewhere
    reason = np.where(drop, "collision grinder vs part", "")
    c = clip_toolpath(tp, drop, reason, surface=surf, opts=opts)
    new = c.toolpath
    cn = new.is_contact
    # every kept contact row is an old row, bit for bit
    k = c.kept_rows
    assert np.array_equal(new.positions_m[cn], tp.positions_m[k])
    assert np.array_equal(new.normals[cn], tp.normals[k])
    assert np.array_equal(new.feeds[cn], tp.feeds[k])
    assert not drop[k].any()
    # passes renumbered 0..P-1 in order, contiguous, each a gap-free run of one old pass
    pi = new.pass_index
    assert pi[0] == 0 and set(np.diff(pi)) <= {0, 1} and new.n_passes == len(np.unique(pi))
    assert new.n_passes > tp.n_passes                            # the band split passes in two
    for p in range(new.n_passes):
        rows = np.flatnonzero((pi == p) & cn)
        assert len(rows) >= MIN_PIECE_ROWS
        assert np.all(np.diff(rows) == 1)                         # contact rows together ...
        old = c.source_row[rows]
        assert np.all(np.diff(old) == 1)                          # ... and consecutive old rows
        assert len(np.unique(tp.pass_index[old])) == 1
    # excluded rows one to one with the contact rows left out
    old_c = np.flatnonzero(tp.is_contact)
    assert np.array_equal(np.sort(np.r_[k, c.excluded_rows]), old_c)
    assert len(np.intersect1d(k, c.excluded_rows)) == 0
    dropped_c = np.flatnonzero(drop & tp.is_contact)
    assert np.isin(dropped_c, c.excluded_rows).all()
    extra = ~np.isin(c.excluded_rows, dropped_c)
    assert (c.excluded_reason[extra] == SHORT_REASON).all()
    assert (c.excluded_reason[~extra] == "collision grinder vs part").all()
    assert c.kept_share == pytest.approx(len(k) / len(old_c))
    # transitions lift off the surface: every move between two passes rises to the lift, and its
    # rows other than the lead-in / lead-out along the pass tangents stay at least half the lift off
    d = ts.distance(new.positions_m)
    for p in range(1, new.n_passes):
        a = np.flatnonzero((pi == p - 1) & cn)[-1]
        b = np.flatnonzero((pi == p) & cn)[0]
        between = np.arange(a + 1, b)
        assert (new.kind[between] != CONTACT).all()
        assert d[between].max() >= 0.99 * opts.lift_m
        lifted = between[LEAD_ROWS:len(between) - LEAD_ROWS]
        assert len(lifted) >= 2 and d[lifted].min() >= 0.5 * opts.lift_m
    assert d[cn].max() < 0.2 * MM                                 # (contact rows on the surface)


def test_short_pieces_go_with_their_reason_and_integer_codes(hemi_plan):
    _, surf, opts, tp = hemi_plan
    rows = tp.contact_passes()[3]
    drop = np.zeros(len(tp), bool)
    drop[rows[2:]] = True                                         # two rows of pass 3 left: too short
    codes = np.where(drop, np.int8(4), np.int8(0)).astype(np.int8)
    c = clip_toolpath(tp, drop, codes, surface=surf, opts=opts)
    assert c.toolpath.n_passes == tp.n_passes - 1
    assert np.array_equal(c.excluded_rows, rows)
    assert c.excluded_reason.dtype == np.int8
    assert list(c.excluded_reason[:2]) == [SHORT_CODE] * 2 and (c.excluded_reason[2:] == 4).all()


def test_everything_dropped_and_bad_shapes(hemi_plan):
    _, surf, opts, tp = hemi_plan
    c = clip_toolpath(tp, tp.is_contact.copy(), np.full(len(tp), "reach"), surface=surf, opts=opts)
    assert len(c.toolpath) == 0 and c.kept_share == 0.0 and len(c.excluded_rows) == int(tp.is_contact.sum())
    with pytest.raises(ValueError, match="one value per row"):
        clip_toolpath(tp, np.zeros(3, bool), np.full(len(tp), ""))


def test_pieces_split_at_dropped_rows_and_pass_ends(hemi_plan):
    _, _, _, tp = hemi_plan
    keep = np.ones(len(tp), bool)
    passes = tp.contact_passes()
    p = int(np.argmax([len(r) for r in passes]))
    r0 = passes[p]
    m = len(r0) // 2
    keep[r0[m]] = False
    runs = pieces(tp, keep)
    assert len(runs) == tp.n_passes + 1
    assert np.array_equal(runs[p], r0[:m]) and np.array_equal(runs[p + 1], r0[m + 1:])
    assert all(np.array_equal(a, b) for a, b in zip(runs[:p], passes[:p]))


def test_a_short_pass_the_clip_does_not_touch_stays_whole(hemi_plan):
    _, surf, opts, tp = hemi_plan
    counts = np.bincount(tp.pass_index[tp.is_contact])
    short = int(np.argmin(counts))
    # a planned pass cut down to two rows (a pass the planner made that short): clip another pass
    drop = tp.is_contact & (tp.pass_index == short)
    keep2 = np.flatnonzero(drop)[:2]
    drop[keep2] = False
    cut = clip_toolpath(tp, drop, np.where(drop, "reach", ""), surface=surf, opts=opts)
    assert cut.excluded_reason[np.isin(cut.excluded_rows, keep2)].tolist() == [SHORT_REASON] * 2
    first = clip_toolpath(tp, drop, np.where(drop, "reach", ""), surface=surf, opts=opts, min_rows=1, min_length_m=0)
    tp2 = first.toolpath
    two = int(tp2.pass_index[np.flatnonzero(tp2.is_contact & np.isin(first.source_row, keep2))[0]])
    assert np.sum(tp2.is_contact & (tp2.pass_index == two)) == 2
    # on a path that has a two-row pass, a clip elsewhere leaves that pass as it is
    other = int(np.argmax(np.bincount(tp2.pass_index[tp2.is_contact])))
    drop2 = tp2.is_contact & (tp2.pass_index == other)
    drop2[np.flatnonzero(drop2)[len(np.flatnonzero(drop2)) // 2:]] = False
    c = clip_toolpath(tp2, drop2, np.where(drop2, "reach", ""), surface=surf, opts=opts)
    assert not np.isin(np.flatnonzero(tp2.is_contact & (tp2.pass_index == two)), c.excluded_rows).any()
    assert (c.excluded_reason != SHORT_REASON).all()
