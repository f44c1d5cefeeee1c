"""Stage data: shapes validated, arrays read-only, tool frames right-handed."""

import numpy as np
import pytest

from helmetcam.types import CONTACT, TRANSITION, Cloud, ProgramFiles, Surface, ToolPath


def test_cloud_is_frozen_and_validated(rng):
    c = Cloud(rng.normal(size=(10, 3)))
    with pytest.raises(ValueError):
        c.points_m[0, 0] = 1.0
    with pytest.raises(ValueError):
        Cloud(np.zeros((4, 2)))
    with pytest.raises(ValueError):
        Cloud(np.zeros((4, 3)), normals=np.zeros((3, 3)))
    T = np.eye(4)
    T[:3, 3] = [1, 2, 3]
    assert np.allclose(c.transformed(T, "base").points_m - c.points_m, [1, 2, 3])


def test_surface_rejects_bad_faces():
    v = np.zeros((3, 3))
    with pytest.raises(ValueError):
        Surface(v, np.array([[0, 1, 3]]), np.tile([0, 0, 1.0], (3, 1)))


def test_toolpath_frames_and_indices(rng):
    n = 6
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    feeds = np.cross(normals, rng.normal(size=(n, 3)))
    feeds /= np.linalg.norm(feeds, axis=1, keepdims=True)
    tp = ToolPath(np.zeros((n, 3)), normals, feeds, [0, 0, 1, 1, 1, 2], [CONTACT, CONTACT, TRANSITION,
                  CONTACT, CONTACT, CONTACT])
    R = tp.tool_rotations()
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(R[:, :, 2], -normals, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nij,nik->njk", R, R), np.broadcast_to(np.eye(3), (n, 3, 3)), atol=1e-12)
    assert tp.index_in_pass().tolist() == [0, 1, 0, 1, 2, 0]
    assert [p.tolist() for p in tp.contact_passes()] == [[0, 1], [3, 4], [5]]
    assert tp.n_passes == 3
    with pytest.raises(ValueError):
        ToolPath(np.zeros((2, 3)), normals[:2], feeds[:2], [0, 0], [0, 5])


def test_program_files_need_relative_names_and_a_main():
    ProgramFiles({"a.src": "x"}, "kuka_krl", "a.src")
    with pytest.raises(ValueError):
        ProgramFiles({"a.src": "x"}, "kuka_krl", "b.src")
    with pytest.raises(ValueError):
        ProgramFiles({"../a.src": "x"}, "kuka_krl", "../a.src")
