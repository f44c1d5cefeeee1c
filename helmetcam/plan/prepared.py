"""Work that depends on the surface only: done once per ``planner.PlanContext``.

``prepare(surface) -> Prepared``: input checks that need the mesh (size, area), pose
normalisation (paper III-A), the mesh in the work frame, vertex normals with better boundary
normals, the closest-point queries (``meshquery.mesh_query``: the compiled triangle grid and walk,
or the reference backend), and the section of the mesh with E1 (the seed's source, paper III-C-1).
None of it depends on the step, the line width or the planner.  ``planner.prepare_planner`` calls
it and owns the result (with the sample grids, the kernel warm-up and the worker process).

Boundary normals: a boundary vertex's face-average normal belongs to a point inside the surface,
and an extrapolated one is off where the boundary is jagged (a cut-out crossing the mesh grid).
Here the normal of each vertex within two rings of the boundary is the gradient of a quadratic
height field w = a u + b v + c u^2 + d u v + e v^2 fitted through the vertex to its k = 12 nearest
vertices (local frame of the old normal): exact to second order on a smooth surface.  Measured on
the bench meshes (220 x 660), worst vertex within two rings of the boundary: pasgt 1.61 -> 0.09
deg, stahlhelm 1.43 -> 0.10 deg, m1 0.17 -> 0.24 deg (k = 20: 0.16 / 0.14 / 0.45 deg).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..types import Surface


@dataclass(frozen=True)
class Prepared:
    """pose: ``pose.Pose``; mq: the closest-point queries in the work frame (normals refined;
    ``meshquery.MeshQuery`` or ``reference.ReferenceMeshQuery``);
    size_m: second-largest box extent (m); area_m2; e1_chains: section of the work-frame mesh
    with E1 (x = x_c), list of (K, 3); prepare_s: time spent preparing (s)."""

    pose: object
    mq: object
    size_m: float
    area_m2: float
    e1_chains: list
    prepare_s: float


def prepare(surface: Surface, backend: str | None = None) -> Prepared:
    """The surface-only part of planning (see the module docstring); backend: the closest-point
    backend (``meshquery.mesh_query``; None: ``HELMETCAM_PLAN_BACKEND`` or the compiled one).
    Raises InputError for an empty or degenerate surface."""
    from .meshquery import mesh_query
    from .polyline import plane_section
    from .pose import apply, normalise_pose, rotate
    t0 = time.perf_counter()
    V, F = np.asarray(surface.vertices_m, np.float64), np.asarray(surface.faces)
    if len(F) < 2 or len(V) < 3:
        raise InputError(f"the surface has {len(V)} vertices and {len(F)} faces; give a scan or mesh of the part")
    if not np.isfinite(V).all():
        raise InputError("the surface has NaN or inf vertices; repair or export the mesh again")
    F = F.astype(np.int64)
    ext = V.max(axis=0) - V.min(axis=0)
    size = float(np.sort(ext)[1])
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    area = 0.5 * float(np.linalg.norm(fn, axis=1).sum())
    if size <= 0 or area < (0.01 * ext.max()) ** 2:
        raise InputError("the surface is degenerate (no area or flat in two directions); give a scan of the part")
    vector_area = fn.sum(axis=0)                                  # normal to the rim, towards the crown
    axis = vector_area if np.linalg.norm(vector_area) > 0.2 * np.linalg.norm(fn, axis=1).sum() else None
    edges = boundary_edges(F, len(V))
    rim = np.unique(edges.ravel())
    pose = normalise_pose(V, V[rim] if (axis is None and len(rim)) else None, axis)
    Vw = apply(pose.T_work_scan, V)
    Nw = rotate(pose.T_work_scan, np.asarray(surface.vertex_normals, np.float64))
    if len(rim):
        Nw = refine_boundary_normals(Vw, F, Nw, rim)
    mq = mesh_query(Vw, F, Nw, backend)
    xc = 0.5 * pose.extent_m[0]
    chains = plane_section(Vw, F, np.array([xc, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    return Prepared(pose, mq, size, area, chains, time.perf_counter() - t0)


def boundary_edges(F: np.ndarray, n: int) -> np.ndarray:
    """(B, 2) vertex pairs of edges used by one face."""
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    key = e[:, 0] * n + e[:, 1]
    u, c = np.unique(key, return_counts=True)
    b = u[c == 1]
    return np.stack([b // n, b % n], axis=1)


def refine_boundary_normals(V: np.ndarray, F: np.ndarray, N: np.ndarray, rim: np.ndarray,
                            rings: int = 2, k: int = 12) -> np.ndarray:
    """Vertex normals (V, 3) with those within ``rings`` of the boundary vertices ``rim`` replaced
    by the normal of a quadratic height field fitted to the k nearest vertices (metres)."""
    from scipy.spatial import cKDTree
    sel = np.zeros(len(V), bool)
    sel[rim] = True
    for _ in range(rings):
        sel[F[sel[F].any(axis=1)].ravel()] = True
    idx_v = np.flatnonzero(sel)
    if not len(idx_v):
        return N
    used = np.zeros(len(V), bool)
    used[F.ravel()] = True
    cand = np.flatnonzero(used)
    tree = cKDTree(V[cand])
    k = min(k, len(cand))
    _, nb = tree.query(V[idx_v], k=k)
    nb = cand[nb]                                                 # (M, k), the vertex itself first
    n0 = N[idx_v] / np.maximum(np.linalg.norm(N[idx_v], axis=1, keepdims=True), 1e-15)
    a = np.where(np.abs(n0[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    t1 = np.cross(n0, a)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n0, t1)
    D = V[nb] - V[idx_v][:, None, :]                              # (M, k, 3)
    h = np.maximum(np.sqrt(np.mean(np.sum(D * D, axis=2), axis=1)), 1e-12)[:, None]
    u = np.einsum("mkj,mj->mk", D, t1) / h
    v = np.einsum("mkj,mj->mk", D, t2) / h
    w = np.einsum("mkj,mj->mk", D, n0) / h
    A = np.stack([u, v, u * u, u * v, v * v], axis=2)             # (M, k, 5)
    AtA = np.einsum("mki,mkj->mij", A, A) + 1e-9 * np.eye(5)
    Atw = np.einsum("mki,mk->mi", A, w)
    ok = np.linalg.cond(AtA) < 1e8
    coef = np.zeros((len(idx_v), 5))
    coef[ok] = np.linalg.solve(AtA[ok], Atw[ok][..., None])[..., 0]
    n_new = n0 - coef[:, :1] * t1 - coef[:, 1:2] * t2            # gradient of w (scaled units cancel)
    n_new /= np.linalg.norm(n_new, axis=1, keepdims=True)
    good = ok & (np.sum(n_new * n0, axis=1) > np.cos(np.radians(20)))
    out = N.copy()
    out[idx_v[good]] = n_new[good]
    return out
