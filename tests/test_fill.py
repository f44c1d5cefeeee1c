"""The fill's flat-array stages (``plan.fill``): strips of samples -> centre lines -> pieces on the
surface -> dense polylines, each stage for all strips at once."""

from __future__ import annotations

import numpy as np

from helmetcam.plan.fill import _centre_lines, _densify, _good_pieces

MM = 1e-3


def _strip(rng, c, axis, length, width, n):
    """n samples (n, 3) uniform in a flat strip centred at c along the unit axis (in z = 0)."""
    across = np.cross([0, 0, 1.0], axis)
    u, v = rng.uniform(-0.5, 0.5, (2, n))
    return c + length * u[:, None] * axis + width * v[:, None] * across


def test_centre_lines_run_along_each_strip_and_split_wide_strips_into_bands():
    rng = np.random.default_rng(0)
    d_w, step = 5 * MM, 2 * MM
    a = _strip(rng, np.zeros(3), np.array([1.0, 0, 0]), 40 * MM, 1.5 * MM, 400)     # narrow: one line
    b = _strip(rng, np.array([0, 60 * MM, 0]), np.array([0.6, 0.8, 0]), 50 * MM, 2.6 * d_w, 1500)   # 3 bands
    tiny = np.array([[0.2, 0.2, 0], [0.2001, 0.2, 0]])                              # under min_points
    U = np.concatenate([a, b, tiny])
    lab = np.r_[np.zeros(len(a), int), np.ones(len(b), int), [2, 2]]
    L, line = _centre_lines(U, lab, d_w, step, 3)
    assert np.all(np.diff(line) >= 0) and line.max() == 3                          # 1 + 3 lines
    A = L[line == 0]
    assert np.abs(A[:, 1]).max() < 0.5 * MM                                         # on the strip's axis
    assert abs(np.ptp(A[:, 0]) - 40 * MM) < 1.5 * MM                                # end to end
    gaps = np.abs(np.diff(A[:, 0]))
    assert np.all(gaps[1:-1] <= step + 0.3 * MM) and np.all(gaps <= 1.6 * step)       # a bin mean every step
    across = np.array([-0.8, 0.6, 0])
    off = sorted(float(np.mean((L[line == k] - [0, 60 * MM, 0]) @ across)) for k in (1, 2, 3))
    np.testing.assert_allclose(np.diff(off), 2.6 * d_w / 3, atol=0.6 * MM)           # the bands' centres


def test_good_pieces_cut_at_bad_points_jumps_and_line_ends():
    step = 2 * MM
    x = np.arange(10) * step
    P = np.stack([x, 0 * x, 0 * x], axis=1)
    P[6:, 0] += 10 * step                                                           # a jump after point 5
    line = np.r_[np.zeros(8, int), np.ones(2, int)]                                 # a second line: points 8, 9
    good = np.ones(10, bool)
    good[2] = False
    Q, piece, face = _good_pieces(P, line, good, step, np.arange(10) * 10)
    groups = [Q[piece == k] for k in np.unique(piece)]
    np.testing.assert_array_equal(face, [0, 10, 30, 40, 50, 60, 70, 80, 90])       # each kept point's own
    # pieces: [0, 1], [3, 4, 5], [6, 7], [8, 9] (point 2 bad, the jump, the line end)
    np.testing.assert_array_equal([len(g) for g in groups], [2, 3, 2, 2])
    np.testing.assert_array_equal(groups[1], P[3:6])
    good[7] = False                                                                  # [6] alone: dropped
    Q, piece, _ = _good_pieces(P, line, good, step, np.zeros(10, int))
    assert [int(np.sum(piece == k)) for k in np.unique(piece)] == [2, 3, 2]


def test_densify_keeps_each_piece_its_ends_and_spaces_points_under_an_eighth_step():
    rng = np.random.default_rng(1)
    step = 2 * MM
    pieces = [np.cumsum(rng.normal(0, 1.5 * MM, (int(rng.integers(2, 7)), 3)), axis=0) for _ in range(5)]
    P = np.concatenate(pieces)
    piece = np.repeat(np.arange(5), [len(p) for p in pieces])
    D, dp, j = _densify(P, piece, step)
    assert np.all(np.diff(dp) >= 0) and np.array_equal(piece[j], dp)
    # each new point lies on the segment from the point it follows to the next one
    t = np.einsum("ij,ij->i", D - P[j], P[j + 1] - P[j]) / np.einsum("ij,ij->i", P[j + 1] - P[j], P[j + 1] - P[j])
    assert np.all((t >= -1e-12) & (t <= 1 + 1e-12))
    np.testing.assert_allclose(P[j] + t[:, None] * (P[j + 1] - P[j]), D, atol=1e-15)
    for k, Pk in enumerate(pieces):
        Dk = D[dp == k]
        np.testing.assert_allclose(Dk[[0, -1]], Pk[[0, -1]], atol=1e-15)
        assert np.linalg.norm(np.diff(Dk, axis=0), axis=1).max() <= step / 8 + 1e-12
        # every dense point lies on the piece's polyline, and the polyline's points are kept
        for p in Pk:
            assert np.linalg.norm(Dk - p, axis=1).min() < 1e-12
        seg_d = [np.linalg.norm(np.cross(Dk - a, b - a), axis=1) / np.linalg.norm(b - a) for a, b in zip(Pk[:-1], Pk[1:])]
        assert np.min(seg_d, axis=0).max() < 1e-12


def test_on_surface_pieces_keep_passes_apart_and_cut_where_a_chord_leaves_the_mesh(plane_mq):
    """Passes on the plane |x|, |y| <= 50 mm, stacked: the pieces never join two passes (even when
    the first's end and the next's start lie a step apart), a chord whose midpoint lies beyond the
    mesh edge cuts its pass, and only pieces with even chords at the step come back."""
    from helmetcam.plan.fill import _on_surface_pieces
    mq = plane_mq()
    step = 2 * MM
    x = np.arange(10) * step
    a = np.stack([x - 0.03, np.zeros(10), np.zeros(10)], axis=1)            # x -30 .. -12 mm
    b = a + [10 * step, 0, 0]                                               # goes on where a ends
    c = np.stack([np.full(6, 0.049), 0.049 - np.arange(6) * step, np.zeros(6)], axis=1)
    c[:3, 0] = 0.051 + 0.0005                                              # its first chords beyond x = 50 mm
    P = np.concatenate([a, b, c])
    own = np.repeat([0, 1, 2], [10, 10, 6])
    # c: two chords with midpoints beyond the edge, a 3.2 mm chord back onto the mesh, two on it
    assert _on_surface_pieces(P, own, mq, step, 0.05 * MM) == [(0, 10), (10, 20), (23, 26)]


def test_components_label_like_scipy():
    """fill.components (union-find) gives scipy's connected_components labels, numbered alike."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from helmetcam.plan.fill import components
    rng = np.random.default_rng(5)
    for n, e in ((1, 0), (10, 0), (50, 30), (400, 350), (400, 1200)):
        pairs = rng.integers(0, n, (e, 2)).astype(np.int64)
        _, want = connected_components(coo_matrix((np.ones(e), (pairs[:, 0], pairs[:, 1])), shape=(n, n)),
                                       directed=False)
        assert np.array_equal(components(n, pairs), want)
