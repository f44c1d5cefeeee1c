"""Shared fixtures: the repository root, the shared/ material (skipped when absent), small scans."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def _find_shared() -> Path | None:
    env = os.environ.get("HELMETCAM_SHARED")
    for cand in ([Path(env)] if env else []) + [REPO.parent / "shared", REPO.parent.parent / "shared"]:
        if (cand / "README.md").is_file():
            return cand
    return None


@pytest.fixture(scope="session")
def repo_dir() -> Path:
    return REPO


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The read-only shared/ folder beside the repo; tests using it skip when it is absent."""
    d = _find_shared()
    if d is None:
        pytest.skip("shared/ material (real scan, reference programs, URDFs) is not beside this checkout")
    return d


@pytest.fixture(scope="session")
def small_hemisphere_scan():
    """A small synthetic hemisphere scan (60k points) with ground truth, simulated once per session."""
    from helmetcam.synth import SynthOptions, simulate
    return simulate(SynthOptions(shape="hemisphere", seed=3, n_points=60_000, n_markers=8))


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def _grid_mesh(V: np.ndarray):
    """A height-field mesh from a grid of vertices V (nx, ny, 3): (vertices (nx ny, 3), faces, two
    triangles per grid cell, counter-clockwise seen from +z for an x-then-y grid)."""
    nx, ny = V.shape[:2]
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
    a = (i * ny + j).ravel()
    F = np.concatenate([np.column_stack((a, a + ny, a + ny + 1)), np.column_stack((a, a + ny + 1, a + 1))])
    return V.reshape(-1, 3), F


@pytest.fixture(scope="session")
def grid_mesh():
    """``grid_mesh(V)``: vertices and faces of the grid of vertices V (nx, ny, 3)."""
    return _grid_mesh


@pytest.fixture(scope="session")
def plane_mq():
    """``plane_mq(half_m=0.05, n=51, height=None)``: a ``MeshQuery`` of the square |x|, |y| <=
    half_m in an n x n grid of vertices, z = height(x, y) (0 when None; normals then +z, else from
    the faces)."""
    def make(half_m: float = 0.05, n: int = 51, height=None):
        from helmetcam.plan.meshquery import MeshQuery
        g = np.linspace(-half_m, half_m, n)
        X, Y = np.meshgrid(g, g, indexing="ij")
        Z = np.zeros_like(X) if height is None else height(X, Y)
        V, F = _grid_mesh(np.stack((X, Y, Z), axis=2))
        if height is None:
            N = np.tile([0, 0, 1.0], (len(V), 1))
        else:
            import trimesh
            N = trimesh.Trimesh(V, F, process=False).vertex_normals
        return MeshQuery(V, F, N)
    return make


@pytest.fixture(scope="session")
def sparse_hemisphere_plan():
    """(true surface, Surface, PlanOptions, ToolPath): the exact hemisphere (80 x 240 mesh) planned at
    2 mm / 10 mm, for the tests that clip a planned path."""
    from helmetcam.plan import make_surface, plan
    from helmetcam.plan.options import PlanOptions
    from helmetcam.shapes import true_surface
    ts = true_surface("hemisphere")
    V, F = ts.mesh(80, 240)
    opts = PlanOptions(step_m=2e-3, line_width_m=10e-3)
    surf = make_surface(None, (V, F), opts, None)
    return ts, surf, opts, plan(surf, opts).toolpath
