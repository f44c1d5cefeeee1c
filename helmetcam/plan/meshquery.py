"""Closest points on a triangle mesh with interpolated normals (open3d RaycastingScene).

``MeshQuery.project(points)`` is the paper's "triangular mesh nearest point" correction: the
closest point on the mesh, the normal n_z there by barycentric (area-coordinate) interpolation of
the vertex normals, and whether the point lies beyond the mesh boundary (the closest point is
on the rim or a hole edge and the residual is tangential).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Projection:
    """points: (N, 3) closest points on the mesh (m); normals: (N, 3) unit interpolated vertex
    normals; face: (N,) int64 triangle index; residual_m: (N,) distance from the query;
    outside: (N,) bool, the query lies beyond the mesh boundary (tangential residual)."""

    points: np.ndarray
    normals: np.ndarray
    face: np.ndarray
    residual_m: np.ndarray
    outside: np.ndarray


class MeshQuery:
    """Closest-point queries on a mesh.  vertices (V, 3) metres, faces (F, 3), normals (V, 3)."""

    def __init__(self, vertices_m: np.ndarray, faces: np.ndarray, vertex_normals: np.ndarray):
        import open3d as o3d
        self._o3d = o3d
        self.vertices = np.asarray(vertices_m, np.float64)
        self.faces = np.asarray(faces, np.int64)
        self.vertex_normals = np.asarray(vertex_normals, np.float64)
        self._face_normals = self.vertex_normals[self.faces]     # (F, 3 corners, 3): one gather a query
        used = np.zeros(len(self.vertices), bool)
        used[self.faces.ravel()] = True
        # surface samples (vertices in a face, then face centroids), for coverage checks
        self.samples = np.concatenate([self.vertices[used], self.vertices[self.faces].mean(axis=1)])
        self._thinned: dict[int, np.ndarray] = {}
        self.origin = self.vertices.mean(axis=0)                  # float32 precision: query near 0
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor((self.vertices - self.origin).astype(np.float32)),
                                 o3d.core.Tensor(self.faces.astype(np.uint32)))

    def thinned_samples(self, n: int) -> np.ndarray:
        """About n (at least 1, at most all) of ``samples``, evenly spread over their order,
        (n', 3) m; cached per n (a plan asks for the same set at every call)."""
        n = int(min(len(self.samples), max(n, 1)))
        if n not in self._thinned:
            self._thinned[n] = self.samples[(np.arange(n) * (len(self.samples) / n)).astype(np.int64)]
        return self._thinned[n]

    def project(self, points: np.ndarray, outside_ratio: float = 0.3, outside_min_m: float = 2e-5) -> Projection:
        """Project (N, 3) points (m) onto the mesh."""
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        o3d = self._o3d
        r = self.scene.compute_closest_points(o3d.core.Tensor((pts - self.origin).astype(np.float32)))
        face = r["primitive_ids"].numpy().astype(np.int64)
        if len(face) and face.max() >= len(self.faces):
            raise ValueError("closest-point query failed (non-finite query points)")
        uv = r["primitive_uvs"].numpy()
        cp = r["points"].numpy() + self.origin                     # float32 near 0: ~1e-8 m
        w = np.column_stack((1.0 - uv[:, 0] - uv[:, 1], uv))        # area coordinates of the corners
        n = np.einsum("nk,nkj->nj", w, self._face_normals[face])
        n /= np.sqrt(np.einsum("ij,ij->i", n, n))[:, None]
        res = pts - cp
        dist = np.sqrt(np.einsum("ij,ij->i", res, res))
        rn = np.einsum("ij,ij->i", res, n)
        tang2 = np.maximum(dist * dist - rn * rn, 0.0)
        outside = (tang2 > (outside_ratio * dist) ** 2) & (dist > outside_min_m)
        return Projection(cp, n, face, dist, outside)
