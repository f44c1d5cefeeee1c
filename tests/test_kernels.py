"""The planner's compiled loops (``plan.kernels``) on inputs with known answers."""

from __future__ import annotations

import numpy as np

from helmetcam.plan.bspline import _clip_runs

MM = 1e-3


def test_clip_runs_closes_at_the_rim_and_the_region_boundary_and_splits_at_jumps():
    x = np.array([0, 1, 2, 3, 4, 5, 9, 10, 11, 12, 13], float) * MM         # a jump between 5 and 9 mm
    X = np.column_stack((x, np.zeros_like(x), np.zeros_like(x)))
    valid = np.ones(len(x), bool)
    valid[4] = False                                                     # off the mesh: its rim point
    rim = np.full((len(x), 3), np.nan)
    rim[4] = [3.4 * MM, 0, 0]
    g = np.ones(len(x))
    g[9:] = -1.0                                                         # the region ends between 11 and 12
    g[8] = 0.5
    runs = _clip_runs(X, valid, g, rim, min_len=0.5 * MM, split_jumps=True)
    assert len(runs) == 2                                                # [5] alone is shorter than min_len
    np.testing.assert_allclose(runs[0][:, 0] / MM, [0, 1, 2, 3, 3.4], atol=1e-9)
    # 9, 10, 11, then the crossing at g = 0 between 11 (g 0.5) and 12 (g -1): 11 + 1/3
    np.testing.assert_allclose(runs[1][:, 0] / MM, [9, 10, 11, 11 + 1 / 3], atol=1e-9)


def test_clip_runs_merges_near_duplicates_and_keeps_order():
    X = np.array([[0, 0, 0], [1, 0, 0], [1 + 1e-5, 0, 0], [2, 0, 0]], float) * MM
    runs = _clip_runs(X, np.ones(4, bool), np.ones(4))
    assert len(runs) == 1 and len(runs[0]) == 3                          # 0.01 um apart: one point
    assert np.all(np.diff(runs[0][:, 0]) > 0)
