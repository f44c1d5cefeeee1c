"""Clipping a planned tool path: leave out contact rows and re-join what is left into passes.

``clip_toolpath(toolpath, drop, reason, ...) -> Clipped``.  A stage that finds some contact rows
unusable (the tool cannot reach them without gouging, the robot cannot take the posture, the
grinder body hits the part) marks them in ``drop``; the rest is re-assembled into a runnable path:

* the kept contact rows of each pass form pieces (runs of consecutive kept rows); each piece
  becomes a pass of its own, in the old execution order, pass_index renumbered 0..P-1;
* a piece shorter than ``min_rows`` contact rows or ``min_length_m`` along its rows is left out
  too (reason ``short_reason``): the robot would lift off as soon as it touched down.  A pass
  that loses no row stays whole, however short the planner made it;
* the transitions are made again by the planner's own code (``toolpath.assemble``: lead-in and
  lead-out along each piece's tangent, lift p_A / p_B, the clearance check of the straight move
  against the mesh, retracts over the part for long jumps), in the work frame of the plan, with
  the plan's lift.  The old transition rows are not carried over (their passes changed);
* every kept contact row is the old row unchanged (positions, normals and feeds bit for bit);
  the excluded rows are the old contact rows left out, each with its reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import CONTACT, ToolPath

MIN_PIECE_ROWS = 3       # a kept piece of a pass needs at least this many contact rows ...
MIN_PIECE_M = 4e-3       # ... and this length along its rows (two steps of 2 mm)
SHORT_REASON = "piece too short"   # reason of the rows of a piece left out for its length
SHORT_CODE = -1                    # the same, when the reasons are integer codes


@dataclass(frozen=True, eq=False)
class Clipped:
    """A clipped tool path.

    toolpath:        the new ToolPath (same frame and feed as the old one).
    kept_rows:       (M,) int64 old row of every contact row carried over, in the new order
                     (the new contact rows are ``toolpath.positions_m[toolpath.is_contact]``).
    source_row:      (N_new,) int64 old row of every new row; -1 for the (re-made) transition rows.
    excluded_rows:   (E,) int64 old contact rows left out, ascending.
    excluded_reason: (E,) their reasons (str, or the int codes given, ``SHORT_CODE`` for a short piece).
    n_planned:       contact rows of the old path.
    """

    toolpath: ToolPath
    kept_rows: np.ndarray
    source_row: np.ndarray
    excluded_rows: np.ndarray
    excluded_reason: np.ndarray
    n_planned: int

    @property
    def kept_share(self) -> float:
        """Contact rows kept / contact rows planned (1.0 for a path without contact rows)."""
        return len(self.kept_rows) / self.n_planned if self.n_planned else 1.0


def pieces(toolpath: ToolPath, keep: np.ndarray) -> list[np.ndarray]:
    """The runs of consecutive kept contact rows of each pass: a list of (K_i,) int64 old rows,
    in execution order.  keep: (N,) bool."""
    c = np.flatnonzero(toolpath.is_contact & np.asarray(keep, bool))
    if len(c) == 0:
        return []
    pi = np.asarray(toolpath.pass_index)[c]
    cut = np.flatnonzero((np.diff(c) != 1) | (np.diff(pi) != 0)) + 1
    return np.split(c, cut)


def clip_toolpath(toolpath: ToolPath, drop, reason, *, surface=None, prepared=None, T_scan_work=None, opts=None,
                  mq=None,
                  min_rows: int = MIN_PIECE_ROWS, min_length_m: float = MIN_PIECE_M,
                  short_reason=None) -> Clipped:
    """Leave out the contact rows marked in ``drop`` and re-make the transitions (module docstring).

    toolpath: the planned path (``frame`` the scan frame of the plan).
    drop:     (N,) bool, rows to leave out (set on transition rows it has no effect: transitions are
              made again).
    reason:   (N,) str or integer codes, the reason of each dropped row (other rows' are unused).
    prepared: the plan's ``prepared.Prepared`` (``PlanContext.prepared``): its work frame
              (T_scan_work) and closest-point index for the clearance check of the transitions;
    surface:  without ``prepared``, the plan's Surface, prepared here (slower).  Without either,
              ``T_scan_work`` (4, 4) (identity when None: +Z of the scan frame is "up") and ``mq``
              (a work-frame ``MeshQuery``, or None: no clearance check).
    opts:     the plan's ``PlanOptions`` (lift_m, lift_along); defaults when None.
    min_rows, min_length_m: shortest piece kept (contact rows, metres along them).
    short_reason: reason of the rows of a short piece (default ``SHORT_REASON``, or ``SHORT_CODE``
              for integer reasons).
    """
    from .options import PlanOptions
    from .toolpath import assemble
    n = len(toolpath)
    drop = np.asarray(drop, bool)
    reason = np.asarray(reason)
    if drop.shape != (n,) or reason.shape != (n,):
        raise ValueError(f"clip_toolpath: drop {drop.shape} and reason {reason.shape} need one value per row ({n})")
    integer = reason.dtype.kind in "iu"
    if short_reason is None:
        short_reason = SHORT_CODE if integer else SHORT_REASON
    opts = opts or PlanOptions()
    if prepared is None and surface is not None:
        from .prepared import prepare
        prepared = prepare(surface)
    if prepared is not None:
        T_scan_work, mq = prepared.pose.T_scan_work, prepared.mq
    T_scan_work = np.eye(4) if T_scan_work is None else np.asarray(T_scan_work, np.float64)
    contact = toolpath.is_contact
    runs = pieces(toolpath, ~drop)
    P = toolpath.positions_m
    pi = np.asarray(toolpath.pass_index)
    whole = np.bincount(pi[contact], minlength=int(pi.max()) + 1 if len(pi) else 0)   # contact rows per pass
    long_enough = [len(r) == whole[pi[r[0]]]            # an untouched pass stays, however short
                   or (len(r) >= min_rows and float(np.linalg.norm(np.diff(P[r], axis=0), axis=1).sum()) >= min_length_m)
                   for r in runs]
    kept = [r for r, ok in zip(runs, long_enough) if ok]
    short = np.concatenate([r for r, ok in zip(runs, long_enough) if not ok] or [np.zeros(0, np.int64)])
    out_rows = np.flatnonzero(contact & drop)
    excluded = np.sort(np.r_[out_rows, short]).astype(np.int64)
    why = np.empty(len(excluded), dtype=reason.dtype if integer else object)
    is_short = np.isin(excluded, short)
    why[~is_short] = reason[excluded[~is_short]]
    why[is_short] = short_reason
    # the planner's transitions between the pieces, in the work frame of the plan
    T_work_scan = np.linalg.inv(T_scan_work)
    R, t = T_work_scan[:3, :3], T_work_scan[:3, 3]
    work = [(P[r] @ R.T + t, toolpath.normals[r] @ R.T) for r in kept]
    feeds = [toolpath.feeds[r] @ R.T for r in kept]
    new = assemble(work, opts.lift_m, opts.lift_along, np.array([0, 0, 1.0]), toolpath.feed_mps, mq,
                   feeds=feeds).transformed(T_scan_work, toolpath.frame)
    kept_rows = np.concatenate(kept).astype(np.int64) if kept else np.zeros(0, np.int64)
    source = np.full(len(new), -1, np.int64)
    c_new = new.is_contact
    if c_new.sum() != len(kept_rows):          # (assemble keeps every contact row of its passes)
        raise AssertionError("clip_toolpath: the re-assembled path lost contact rows")
    source[c_new] = kept_rows
    # the contact rows exactly as planned (the frame round trip is off in the last bits)
    pos, nor, fee = (np.array(a) for a in (new.positions_m, new.normals, new.feeds))
    pos[c_new], nor[c_new], fee[c_new] = P[kept_rows], toolpath.normals[kept_rows], toolpath.feeds[kept_rows]
    clipped = ToolPath(pos, nor, fee, new.pass_index, new.kind, toolpath.feed_mps, toolpath.frame)
    return Clipped(clipped, kept_rows, source, excluded, why, int(contact.sum()))
