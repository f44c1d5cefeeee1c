"""The clip / re-solve loop of partial programs (helmetcam.robot.partial), with a robot stage that
refuses a known region of the part, so the rows it must leave out are known exactly."""

from __future__ import annotations

import functools
from types import SimpleNamespace

import numpy as np
import pytest

from helmetcam.errors import InfeasibleError, StageError
from helmetcam.plan.clip import clip_toolpath
from helmetcam.progress import QUIET
from helmetcam.robot.partial import NEIGHBOUR_ROWS, category, solve_partial



@pytest.fixture(scope="module")
def planned(sparse_hemisphere_plan):
    _, surf, opts, tp = sparse_hemisphere_plan
    return surf, opts, tp, functools.partial(clip_toolpath, surface=surf, opts=opts)


def _cell(name="fake_robot"):
    return SimpleNamespace(robot=SimpleNamespace(name=name), T_base_scan=np.eye(4))


def _refusing(x_min_m, reason="out of reach", calls=None, transition=False, below=False):
    """A robot stage that cannot run contact rows with x > x_min_m (x < x_min_m with ``below``; all failures listed, the first 50
    in ``failures`` as the solver does); with ``transition`` it also names the transition row
    before each failing pass's first contact row.  Returns a result with the path it ran."""
    def solve_one(tp, cell, name):
        if calls is not None:
            calls.append((cell.robot.name, len(tp)))
        x = tp.positions_m[:, 0]
        bad = np.flatnonzero(tp.is_contact & ((x < x_min_m) if below else (x > x_min_m)))
        if len(bad):
            fails = [{"pass": int(tp.pass_index[r]), "index": 0, "row": int(r), "reason": reason} for r in bad]
            if transition:
                first = [np.flatnonzero((tp.pass_index == p) & tp.is_contact)[0] for p in np.unique(tp.pass_index[bad])]
                fails = [{"pass": 0, "index": 0, "row": int(r - 1), "reason": "approach move off the part: x"}
                         for r in first]
            raise StageError(name, InfeasibleError(f"{len(bad)} rows", fails[:50], all_failures=fails))
        return SimpleNamespace(path=tp, summary={"cell": {}})
    return solve_one


def test_leaves_out_the_refused_rows_and_their_neighbours(planned):
    surf, opts, tp, clip = planned
    x_min = 0.085                                       # the flank beyond x = 85 mm of a 100 mm hemisphere
    res = solve_partial(tp, [_cell()], clip, _refusing(x_min), QUIET, min_share=0.5)
    new = res.toolpath
    assert res.results[0].path is new and res.rounds >= 2
    c = new.is_contact
    assert (new.positions_m[c, 0] <= x_min).all()
    bad = np.flatnonzero(tp.is_contact & (tp.positions_m[:, 0] > x_min))
    assert np.isin(bad, res.excluded_rows).all()
    # the neighbours in the same pass went with them (unless a pass end or a too-short piece)
    pi = tp.pass_index
    for r in bad[::7]:
        for j in range(r - NEIGHBOUR_ROWS, r + NEIGHBOUR_ROWS + 1):
            if 0 <= j < len(tp) and tp.is_contact[j] and pi[j] == pi[r]:
                assert j in res.excluded_rows
    assert res.ground_share == pytest.approx(c.sum() / tp.is_contact.sum())
    s = res.summary()
    assert s["rows"] == len(res.excluded_rows) and s["share"] == pytest.approx(1 - res.ground_share)
    assert sum(s["per_reason"].values()) == s["rows"] and s["per_reason"]["out of reach"] >= len(bad)


def test_transition_failures_go_to_the_nearest_contact_row(planned):
    surf, opts, tp, clip = planned
    res = solve_partial(tp, [_cell()], clip, _refusing(0.09, transition=True), QUIET, min_share=0.5)
    assert (res.toolpath.positions_m[res.toolpath.is_contact, 0] <= 0.09).all()
    assert set(res.excluded_reason) >= {"approach move off the part: x"}


def test_strict_and_min_coverage_fail_with_the_planned_rows(planned):
    surf, opts, tp, clip = planned
    calls = []
    with pytest.raises(StageError) as e:
        solve_partial(tp, [_cell()], clip, _refusing(0.085, calls=calls), QUIET, strict=True)
    assert len(calls) == 1 and isinstance(e.value.error, InfeasibleError)
    with pytest.raises(StageError) as e:                # a third of the part is more than 10% left out
        solve_partial(tp, [_cell()], clip, _refusing(0.03), QUIET, min_share=0.9)
    err = e.value.error
    assert "--min-coverage 90%" in str(err) and err.failures
    assert all(tp.is_contact[f["row"]] and tp.positions_m[f["row"], 0] > 0.03 for f in err.failures)
    assert all(f["pass"] == tp.pass_index[f["row"]] for f in err.failures)


def test_shares_count_the_plans_contact_points_with_the_rows_left_out_before(planned):
    # the access stage left 40 of the plan's contact rows out before: they count as left out, in the
    # share, the per-reason counts and --min-coverage (one denominator: the plan's contact points)
    surf, opts, tp, clip = planned
    n_tp = int(tp.is_contact.sum())
    before = ["accessibility (gouge)"] * 40
    res = solve_partial(tp, [_cell()], clip, _refusing(0.085), QUIET, min_share=0.5, n_planned=n_tp + 40,
                        left_before=before)
    kept = int(res.toolpath.is_contact.sum())
    assert res.ground_share == pytest.approx(kept / (n_tp + 40))
    s = res.summary()
    assert s["rows"] == 40 + len(res.excluded_rows) == n_tp + 40 - kept and s["contact_rows_planned"] == n_tp + 40
    assert s["rows_access"] == 40 and s["per_reason"]["accessibility"] == 40
    assert sum(s["per_reason"].values()) == s["rows"] and s["share"] == pytest.approx(1 - res.ground_share)
    # a robot share the path given would allow fails with the rows left out before counted
    robot_only = kept / n_tp
    many = ["accessibility (body)"] * int(0.3 * n_tp)
    with pytest.raises(StageError) as e:
        solve_partial(tp, [_cell()], clip, _refusing(0.085), QUIET, min_share=robot_only - 0.01,
                      n_planned=n_tp + len(many), left_before=many)
    msg = str(e.value.error)
    assert "--min-coverage" in msg and f"of the plan's {n_tp + len(many)} contact points" in msg and "not accessible" in msg


def test_a_pass_failing_round_after_round_is_left_out_whole(planned):
    # a robot stage that always refuses the last contact row left of one planned pass (its end keeps
    # failing however much is cut): after STUCK_ROUNDS rounds the rest of the pass goes, and the run ends
    from helmetcam.robot.partial import STUCK_ROUNDS
    surf, opts, tp, clip = planned
    # the longest pass: its widening cuts (NEIGHBOUR_ROWS x WIDEN^k) do not use it up before STUCK_ROUNDS
    target = int(np.argmax(np.bincount(tp.pass_index[tp.is_contact])))
    mine = tp.is_contact & (tp.pass_index == target)
    key = {tuple(np.round(p, 9)) for p in tp.positions_m[mine]}
    key -= {tuple(np.round(p, 9)) for p in tp.positions_m[tp.is_contact & ~mine]}   # (an end shared with a pass it meets)
    rounds = []

    def solve_one(path, cell, name):
        rounds.append(1)
        ours = np.flatnonzero(path.is_contact & np.array([tuple(np.round(p, 9)) in key for p in path.positions_m]))
        if len(ours):
            r = int(ours[-1])
            f = [{"pass": int(path.pass_index[r]), "index": 0, "row": r, "reason": "joint limit (a1 winds past its range)"}]
            raise StageError(name, InfeasibleError("end", f, all_failures=f))
        return SimpleNamespace(path=path, summary={"cell": {}})
    res = solve_partial(tp, [_cell()], clip, solve_one, QUIET, min_share=0.5)
    assert len(rounds) == STUCK_ROUNDS + 1
    assert set(np.flatnonzero(mine)) <= set(res.excluded_rows.tolist())
    gone = np.isin(np.flatnonzero(tp.is_contact), res.excluded_rows)
    assert gone.sum() == mine.sum()                                       # nothing else went with it


def test_several_robots_share_one_path(planned):
    surf, opts, tp, clip = planned
    left, right = _refusing(0.085), _refusing(-0.06, reason="joint limit (a1)", below=True)

    def solve_one(path, cell, name):
        return (left if cell.robot.name == "left" else right)(path, cell, name)

    res = solve_partial(tp, [_cell("left"), _cell("right")], clip, solve_one, QUIET, min_share=0.5)
    x = res.toolpath.positions_m[res.toolpath.is_contact, 0]
    assert (x <= 0.085).all() and (x >= -0.06).all()
    assert len(res.results) == 2 and all(r.path is res.toolpath for r in res.results)
    assert any(str(w).startswith("left: out of reach") for w in res.excluded_reason)
    assert any(str(w).startswith("right: joint limit") for w in res.excluded_reason)
    assert category("right: joint limit (a1)") == "joint limit"
