"""Surface reconstruction from a cloud (helmetcam.plan.mesh): accuracy against exact surfaces,
outward fitted normals, manifold edges, holes and the rim kept where the cloud has them."""

from __future__ import annotations

import numpy as np
import pytest

from helmetcam.errors import InputError
from helmetcam.plan import make_surface
from helmetcam.plan.options import PlanOptions
from helmetcam.shapes import true_surface
from helmetcam.types import Cloud

MM = 1e-3


def _edge_counts(F: np.ndarray, n: int) -> np.ndarray:
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    return np.unique(e[:, 0] * n + e[:, 1], return_counts=True)[1]


@pytest.fixture(scope="module")
def holed_m1():
    """An m1 helmet sampled by 200k points with 0.02 mm noise and a 12 mm round hole cut out."""
    rng = np.random.default_rng(11)
    ts = true_surface("m1")
    P, N, _, _ = ts.sample(200_000, rng)
    c = P[np.argmax(P[:, 2])]                                    # at the crown
    keep = np.linalg.norm(P - c, axis=1) > 12 * MM
    P = P[keep] + N[keep] * rng.normal(0, 0.02 * MM, (keep.sum(), 1))
    surf = make_surface(Cloud(P), None, PlanOptions(), None)
    return ts, c, surf


def test_vertices_on_the_true_surface_and_normals_fitted_outward(holed_m1):
    ts, c, surf = holed_m1
    _, n_true, d, _, _ = ts.closest(surf.vertices_m)
    assert np.percentile(d, 99) < 0.015 * MM                     # noise 0.02 mm averaged down
    assert d.max() < 0.05 * MM
    cos = np.sum(n_true * surf.vertex_normals, axis=1)
    assert cos.min() > 0                                          # all outward
    ang = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    inner = (ts.distance_to_rim(surf.vertices_m) > 4 * MM) & (np.linalg.norm(surf.vertices_m - c, axis=1) > 16 * MM)
    assert np.percentile(ang[inner], 99) < 0.5                    # one-sided fits at the boundary
    assert np.percentile(ang, 99) < 1.0
    # faces wound the same way as the normals
    V, F = surf.vertices_m, surf.faces
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    assert np.mean(np.sum(fn * surf.vertex_normals[F[:, 0]], axis=1) > 0) > 0.999


def test_manifold_regular_and_coarser_than_the_cloud(holed_m1):
    _, _, surf = holed_m1
    V, F = surf.vertices_m, surf.faces
    assert _edge_counts(F, len(V)).max() <= 2
    assert len(V) < 80_000                                         # a 1.5 mm grid, not every point
    e = np.linalg.norm(V[F[:, [1, 2, 0]]] - V[F], axis=2)
    assert np.median(e) > 1.0 * MM and e.max() < 8 * MM


def test_hole_stays_open_and_rim_stays_in_place(holed_m1):
    ts, c, surf = holed_m1
    V, F = surf.vertices_m, surf.faces
    # no face covers the hole's core (a 12 mm radius hole; 9 mm leaves room for the boundary)
    centres = V[F].mean(axis=1)
    assert np.linalg.norm(centres - c, axis=1).min() > 9 * MM
    # the rim: every true rim point has a mesh vertex within ~one spacing
    from scipy.spatial import cKDTree
    d = cKDTree(V).query(ts.rim_points())[0]
    assert np.percentile(d, 95) < 1.5 * MM
    # and the boundary vertices lie on the rim or around the hole, nowhere else
    n = len(V)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    u, cnt = np.unique(e[:, 0] * n + e[:, 1], return_counts=True)
    b = np.unique(np.r_[u[cnt == 1] // n, u[cnt == 1] % n])
    near_hole = np.linalg.norm(V[b] - c, axis=1) < 16 * MM
    near_rim = ts.distance_to_rim(V[b]) < 3 * MM
    assert np.all(near_hole | near_rim)


def test_shallow_curved_sheet_uses_a_flat_chart():
    """A shallow cap (R 400 mm, 150 x 100 mm): meshed without folds, vertices on the sphere."""
    rng = np.random.default_rng(2)
    R = 0.4
    xy = (rng.random((40_000, 2)) - 0.5) * np.array([0.15, 0.10])
    z = np.sqrt(R ** 2 - np.sum(xy ** 2, axis=1))
    P = np.c_[xy, z] + rng.normal(0, 0.01 * MM, (len(xy), 3))
    surf = make_surface(Cloud(P), None, PlanOptions(), None)
    V, F = surf.vertices_m, surf.faces
    r = np.linalg.norm(V, axis=1)
    assert np.max(np.abs(r - R)) < 0.02 * MM
    n_true = V / r[:, None]
    assert np.min(np.sum(n_true * surf.vertex_normals, axis=1)) > np.cos(np.radians(0.5))
    assert _edge_counts(F, len(V)).max() <= 2
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum()
    assert area > 0.97 * 0.15 * 0.10


def test_bad_clouds_raise_input_error():
    with pytest.raises(InputError):
        make_surface(Cloud(np.zeros((5, 3))), None, PlanOptions(), None)
    P = np.random.default_rng(0).random((100, 3))
    P[3, 1] = np.nan
    with pytest.raises(InputError):
        make_surface(Cloud(P), None, PlanOptions(), None)
