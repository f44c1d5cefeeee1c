"""Exact true surfaces: closest points, normals and meshes agree with geometry we know."""

import numpy as np
import pytest

from helmetcam.shapes import SHAPES, true_surface


def test_hemisphere_distance_is_exact(rng):
    ts = true_surface("hemisphere")
    d = rng.normal(size=(2000, 3))
    d[:, 2] = np.abs(d[:, 2]) + 0.05
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = rng.uniform(0.08, 0.12, 2000)
    p = d * r[:, None]
    np.testing.assert_allclose(ts.distance(p), np.abs(r - 0.1), atol=1e-9)


@pytest.mark.parametrize("name", list(SHAPES))
def test_offset_points_project_back_to_their_foot(name, rng):
    T = np.eye(4)
    T[:3, :3] = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    T[:3, 3] = [0.1, -0.2, 0.05]
    ts = true_surface(name, T)
    p, n, _, _ = ts.sample(3000, rng)
    h = rng.uniform(-0.5e-3, 0.5e-3, 3000)
    cp, cn, dist, signed, on_rim = ts.closest(p + n * h[:, None])
    inner = ~on_rim
    np.testing.assert_allclose(dist[inner], np.abs(h[inner]), atol=1e-8)
    np.testing.assert_allclose(signed[inner], h[inner], atol=1e-8)
    assert np.einsum("ij,ij->i", cn, n).min() > 0.999999


@pytest.mark.parametrize("name", list(SHAPES))
def test_normals_point_outward_and_mesh_is_consistent(name):
    ts = true_surface(name)
    v, f = ts.mesh(60, 180)
    import trimesh
    m = trimesh.Trimesh(v, f, process=False)
    # face normals of the mesh agree with the exact normal at the face centre
    c = m.triangles_center
    n_exact = ts.closest(c)[1]
    ok = m.area_faces > 1e-10
    cos = np.einsum("ij,ij->i", m.face_normals[ok], n_exact[ok])
    assert np.percentile(cos, 1) > 0.99
    # outward: away from the shell's axis
    assert (np.einsum("ij,ij->i", n_exact, c - [0, 0, 0]) > 0).mean() > 0.99


def test_sampling_is_uniform_by_area(rng):
    ts = true_surface("hemisphere")
    p, _, _, _ = ts.sample(200_000, rng)
    # on a hemisphere, z is uniform in [0, R] for area-uniform points (Archimedes)
    hist, _ = np.histogram(p[:, 2], bins=10, range=(0, 0.1))
    assert hist.min() / hist.max() > 0.95
