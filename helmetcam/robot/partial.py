"""Partial programs: leave out the points the robot cannot run, re-solve, and say what was left out.

``solve_partial(toolpath, cells, clip, solve_one, ...) -> Partial``.  When the robot stage
(``solver.solve``) finds planned points infeasible (reach, joint limits, singularities, the arm
or the grinder body hitting the part or the table, the approach or retract), those contact rows
and ``NEIGHBOUR_ROWS`` either side of them in their pass are left out (so that the pieces stay
runnable: the lead-in / lead-out of a new piece end lies on ground the robot could reach), the
planned path is clipped (``helmetcam.plan.clip``: the pieces become passes with the planner's
transitions) and solved again, until every robot runs it.  A row that fails next to rows left out
before, or within ``AGAIN_M`` of an earlier round's failure (a piece end or a transition failing
again), takes a wider neighbourhood (``WIDEN`` times its pass's last,
up to ``WIDEN``^3: 81 rows either side).
A failure on a transition row (a lift, a retract over the part, the approach) is put on the
nearer of the contact rows on either side of it (the end of the pass it leaves, the start of the
next).

Several robots share one programmed path: the rows any robot leaves out are left out for all
(each robot's trajectory is then row for row with the one toolpath.csv; the reason names the robot).
A planned pass that fails in ``STUCK_ROUNDS`` rounds (its re-made ends or transitions failing
again, a few rows at a time) is left out whole.

The ground share is contact rows programmed / the plan's contact points (``n_planned``: the
plan's, before the access stage left its inaccessible rows out; those rows, ``left_before``, count
as left out too, so report.json ``excluded``, ``--min-coverage``, the warning and ``bench real``
share one denominator); at the planner's uniform step and line width every contact row stands for
the same area (step x line width), so it is the share of the planned area that is ground.  Below
``min_share`` (``--min-coverage``), or when the rounds run out, the run is infeasible
(``InfeasibleError``, exit 3) with the failures on the rows of the path given.  ``strict``: the
first infeasible point fails the run, as without partial programs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InfeasibleError, StageError

NEIGHBOUR_ROWS = 3        # contact rows left out either side of a failing one (6 mm at a 2 mm step; the
                          # lead-in / lead-out of the new piece end is 4.5 mm long)
WIDEN = 3                 # a piece end failing again: WIDEN x as many (WIDEN^2 the next time ...)
AGAIN_M = 0.01            # a failure this near an earlier round's: the same place failing again
MAX_ROUNDS_PER_ROBOT = 24  # re-solves per robot before the run is given up as infeasible
STUCK_ROUNDS = 4          # a planned pass failing in this many rounds is left out whole
CATEGORIES = (("accessibility", "accessibility"), ("grinder body", "grinder body hits the part"), ("approach move", "approach/retract collision"),
              ("retract move", "approach/retract collision"), ("single ik branch", "no single branch per pass"),
              ("collision", "collision"),
              ("out of reach", "out of reach"), ("joint limit", "joint limit"), ("singularity", "singularity"),
              ("joint jump", "joint jump"), ("too short", "piece too short"))


@dataclass(frozen=True, eq=False)
class Partial:
    """toolpath: the programmed path (the given one when nothing is left out).
    results: one ``RobotResult`` per cell, each on ``toolpath``.
    excluded_rows: (E,) int64 rows of the path given to ``solve_partial`` left out by the robot
    stage; excluded_reason: (E,) str.  n_planned: the plan's contact points (the denominator of the
    shares); left_before: (E0,) str reasons of the contact rows left out before the robot stage
    (the access stage's); rounds: solves run (all robots)."""

    toolpath: object
    results: list
    excluded_rows: np.ndarray
    excluded_reason: np.ndarray
    n_planned: int
    rounds: int
    left_before: tuple = ()

    @property
    def n_left_out(self) -> int:
        """Contact rows of the plan not programmed: the access stage's and the robot stage's."""
        return len(self.left_before) + len(self.excluded_rows)

    @property
    def ground_share(self) -> float:
        """Contact rows programmed / the plan's contact points (the area share; module docstring)."""
        return 1.0 - self.n_left_out / self.n_planned if self.n_planned else 1.0

    def summary(self) -> dict:
        """report.json ``excluded``: rows left out (access and robot), their share of the plan's
        contact points, the ground share, rows per reason category."""
        per = {}
        for r in list(self.left_before) + list(self.excluded_reason):
            c = category(str(r))
            per[c] = per.get(c, 0) + 1
        return {"rows": int(self.n_left_out), "contact_rows_planned": int(self.n_planned),
                "rows_robot": int(len(self.excluded_rows)), "rows_access": int(len(self.left_before)),
                "share": 1.0 - self.ground_share, "ground_share": self.ground_share,
                "per_reason": dict(sorted(per.items(), key=lambda kv: -kv[1])), "rounds": int(self.rounds),
                "file": "excluded.csv" if self.n_left_out else None,
                "rule": "shares of the plan's contact points (before the access stage); left out: the rows the "
                        "tool cannot reach (accessibility) and the rows the robot cannot run, with their "
                        "neighbours, shared by all robots"}


def category(reason: str) -> str:
    """The short category of a failure reason (for the per-reason counts)."""
    low = reason.lower()
    for key, name in CATEGORIES:
        if key in low:
            return name
    return "other"


def _infeasible(exc):
    """The InfeasibleError inside a stage error, or None."""
    inner = exc.error if isinstance(exc, StageError) else exc
    return inner if isinstance(inner, InfeasibleError) else None


def _failing_points(failures, tp) -> np.ndarray:
    """(F, 3) positions (scan frame) of the failing rows of the path ``tp``."""
    r = np.array([int(f["row"]) for f in failures if 0 <= int(f["row"]) < len(tp)], np.int64)
    return tp.positions_m[r] if len(r) else np.zeros((0, 3))


def _planned_rows(failures, tp, source_row) -> tuple[np.ndarray, list[str]]:
    """Failures (rows of the path ``tp`` solved) on contact rows of the planned path: a failing
    transition row goes to the nearer (in space) of the contact rows before and after it (the end
    of the pass it leaves, the start of the one it leads to).  Returns (rows (F,), reasons)."""
    contact = np.flatnonzero(tp.is_contact)
    P = tp.positions_m
    rows, why = [], []
    if len(contact) == 0:
        return np.array(rows, np.int64), why
    for f in failures:
        r = int(f["row"])
        if not 0 <= r < len(tp):
            continue
        if not tp.is_contact[r]:
            k = np.searchsorted(contact, r)
            near = [contact[j] for j in (k - 1, k) if 0 <= j < len(contact)]
            r = int(min(near, key=lambda c: float(np.linalg.norm(P[c] - P[r]))))
        rows.append(int(source_row[r]))
        why.append(str(f["reason"]))
    return np.array(rows, np.int64), why


def _widen(planned, drop, reason, rows, why, label, fail_count, repeated=None):
    """Mark ``rows`` (planned contact rows) and their neighbours in the same pass in ``drop`` /
    ``reason`` (in place): ``NEIGHBOUR_ROWS`` either side, or, for a row within the last
    neighbourhood of rows already left out in its pass (a piece end failing again), ``WIDEN`` times
    as many as that pass's last (up to ``WIDEN``^3; ``fail_count``: planned pass -> times widened,
    updated once per round).  ``repeated``: (F,) bool, the failures found where an earlier round's
    were (within ``AGAIN_M``: a transition or a pass end failing again), widened the same way.
    Returns how many rows were newly marked."""
    pi = np.asarray(planned.pass_index)
    contact = planned.is_contact
    n = len(planned)
    before = int(drop.sum())
    left = drop.copy()                              # the rows left out before this round
    grown = set()
    repeated = np.zeros(len(rows), bool) if repeated is None else repeated
    for r, w, rep in zip(rows, why, repeated):
        p = int(pi[r])
        c = fail_count.get(p, 0)
        reach = NEIGHBOUR_ROWS * WIDEN ** c + 1
        near = np.arange(max(0, r - reach), min(n, r + reach + 1))
        again = bool(rep) or bool((left[near] & (pi[near] == p)).any())
        if again and p not in grown and c < 3:
            fail_count[p] = c = c + 1
            grown.add(p)
        k = NEIGHBOUR_ROWS * WIDEN ** c if again else NEIGHBOUR_ROWS
        js = np.arange(max(0, r - k), min(n, r + k + 1))
        js = js[(pi[js] == pi[r]) & contact[js] & ~drop[js]]
        drop[js] = True
        reason[js] = f"{label}{w}"
    return int(drop.sum()) - before


def _drop_stuck(planned, drop, reason, rows, why, label, stuck) -> int:
    """Leave out the rest of every planned pass that failed in ``STUCK_ROUNDS`` rounds (``stuck``:
    pass -> rounds, updated in place; a pass failing at its re-made ends or transitions round
    after round, a few rows at a time, or every other round with its neighbour, whose transition
    row's failure goes to the nearer pass).  Returns how many rows were newly marked."""
    pi = np.asarray(planned.pass_index)
    now = {}
    for r, w in zip(rows, why):
        now.setdefault(int(pi[r]), w)
    added = 0
    for p, w in now.items():
        stuck[p] = stuck.get(p, 0) + 1
        if stuck[p] >= STUCK_ROUNDS:
            js = np.flatnonzero((pi == p) & planned.is_contact & ~drop)
            drop[js] = True
            reason[js] = f"{label}{w}"
            added += len(js)
    return added


def solve_partial(planned, cells, clip, solve_one, progress, strict: bool = False, min_share: float = 0.9,
                  n_planned: int | None = None, left_before=()):
    """Solve ``planned`` (a ToolPath, scan frame) on every cell, leaving out what they cannot run.

    clip(toolpath, drop (N,) bool, reason (N,) str) -> ``plan.clip.Clipped`` (the plan's surface and
    options bound); solve_one(toolpath, cell, name) -> RobotResult (raises a StageError or an
    InfeasibleError).  min_share: lowest ground share accepted (0..1], of ``n_planned`` (the plan's
    contact points; default the contact rows of ``planned``); left_before: the reasons (E0,) of the
    plan's contact rows left out before (the access stage's), which count as left out.  Returns
    ``Partial``; raises the InfeasibleError (failures on the rows of ``planned``) when the share
    falls below ``min_share``, the rounds run out, or (``strict``) at the first infeasible point.
    See the module docstring."""
    n = len(planned)
    left_before = tuple(str(r) for r in left_before)
    n_planned = int(planned.is_contact.sum()) + len(left_before) if n_planned is None else int(n_planned)
    drop = np.zeros(n, bool)
    reason = np.full(n, "", dtype=object)
    tp, source, clipped = planned, np.arange(n, dtype=np.int64), None
    cells = list(cells)
    placed = [None] * len(cells)                    # placement info of a cell fixed after its first failure
    several = len(cells) > 1
    rounds = 0
    fail_count: dict = {}
    stuck: dict = {}                                # planned pass -> rounds it failed in
    seen: list = []                                 # positions of the failures of the rounds so far
    while True:
        results, failed = [], None
        for i, cell in enumerate(cells):
            name = f"robot.{cell.robot.name}" if several else "robot"
            rounds += 1
            try:
                res = solve_one(tp, cell, name)
            except (StageError, InfeasibleError) as exc:
                inf = _infeasible(exc)
                if inf is None or strict:
                    raise
                failed = (i, cell, exc, inf)
                break
            if placed[i] is not None:
                res.summary["cell"]["placement"] = placed[i]
            results.append(res)
        if failed is None:
            break
        i, cell, exc, inf = failed
        if placed[i] is None and cell.T_base_scan is None and inf.cell and inf.cell.get("T_base_scan"):
            # an automatic placement: keep the one the failures were found at for the next rounds
            placed[i] = dict(inf.cell.get("placement") or {}, kept_for_partial_program=True)
            cells[i] = cell.with_placement(np.asarray(inf.cell["T_base_scan"], np.float64))
        rows, why = _planned_rows(inf.all_failures, tp, source)
        here = _failing_points(inf.all_failures, tp)
        repeated = np.zeros(len(rows), bool)
        if len(seen) and len(here) == len(rows):
            from scipy.spatial import cKDTree
            repeated = cKDTree(np.vstack(seen)).query(here, distance_upper_bound=AGAIN_M)[0] <= AGAIN_M
        seen.append(here)
        label = f"{cell.robot.name}: " if several else ""
        added = _widen(planned, drop, reason, rows, why, label, fail_count, repeated)
        added += _drop_stuck(planned, drop, reason, rows, why, label, stuck)
        planned_failures = _on_planned(inf.failures, tp, source, planned)
        share = 0.0
        if added and rounds < MAX_ROUNDS_PER_ROBOT * len(cells):
            clipped = clip(planned, drop, reason)
            share = len(clipped.kept_rows) / n_planned if n_planned else 1.0
            if share >= min_share and len(clipped.toolpath):
                cats = {}
                for w in why:
                    cats[category(w)] = cats.get(category(w), 0) + 1
                progress.say(f"{cell.robot.name}: {len(rows)} infeasible point(s) ("
                             + ", ".join(f"{k} {v}" for k, v in cats.items())
                             + f" in {len(np.unique(planned.pass_index[rows]))} planned passes; first: {why[0]}): "
                             "leaving out "
                             f"{added} more contact rows, solving again ({100 * share:.1f}% of the plan's contact "
                             "points left)")
                tp, source = clipped.toolpath, clipped.source_row
                continue
            why_stop = (f"{100 * share:.1f}% of the plan's {n_planned} contact points would be ground"
                        + (f" ({len(left_before)} not accessible)" if left_before else "")
                        + f", less than --min-coverage {100 * min_share:g}%")
        elif added:
            why_stop = (f"still infeasible after {rounds} solves ({MAX_ROUNDS_PER_ROBOT} per robot): the failures "
                        "keep moving; try another placement (cell [placement])")
        else:
            why_stop = "leaving out the failing points did not make the path feasible"
        cell_info = dict(inf.cell or {})
        if placed[i] is not None:
            cell_info["placement"] = placed[i]
        err = InfeasibleError(f"{inf} [partial program: {why_stop}]", planned_failures, cell=cell_info or None,
                              all_failures=planned_failures)
        raise (StageError(exc.stage, err) if isinstance(exc, StageError) else err) from exc
    if clipped is None:
        ex, er = np.zeros(0, np.int64), np.zeros(0, dtype=object)
    else:
        ex, er = clipped.excluded_rows, np.asarray(clipped.excluded_reason, dtype=object)
    return Partial(tp, results, ex, er, n_planned, rounds, left_before)


def _on_planned(failures, tp, source, planned) -> list[dict]:
    """Failure dicts with row, pass and index of the planned path (a transition row of a clipped
    path: the nearest contact row of its pass), one per planned row."""
    rows, why = _planned_rows(failures, tp, source)
    ip = planned.index_in_pass()
    out, seen = [], set()
    for r, w in zip(rows, why):
        if int(r) not in seen:
            seen.add(int(r))
            out.append({"pass": int(planned.pass_index[r]), "index": int(ip[r]), "row": int(r), "reason": w})
    return out
