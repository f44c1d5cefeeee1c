"""The surface of the shell (paper III-B): a clean triangle mesh with outward vertex normals.

* from a mesh file: merge duplicate vertices, drop degenerate and duplicate faces, keep the
  largest connected piece (the part, not the fixture), consistent winding, outward normals;
* from a cloud: pose normalisation (``pose``), then a 2.5-D Delaunay triangulation on a
  spherical chart (stereographic projection of the directions from a centre at the rim level on
  the shell's axis: a dome or a curved sheet projects without folds, which is what the paper's
  greedy projection triangulation relies on too), triangles with an edge longer than
  ``max_edge_factor`` median edge lengths dropped (keeps cut-outs, holes and the real rim open),
  points first projected on the plane of their k nearest neighbours against scanner noise,
  largest piece, outward normals.

Outward: the side away from the centroid of the shell (the concave side holds the centroid).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..progress import QUIET
from ..types import Cloud, Surface
from .options import PlanOptions


def make_surface(cloud: Cloud, mesh, opts: PlanOptions, progress=None) -> Surface:
    """Surface (scan frame, metres) from ``mesh`` = (vertices_m (V, 3), faces (F, 3)) if given,
    else reconstructed from the cloud (N, 3)."""
    import trimesh
    progress = progress or QUIET
    if mesh is not None:
        V, F = np.asarray(mesh[0], np.float64), np.asarray(mesh[1], np.int64)
        if len(F) == 0:
            raise InputError("the mesh has no faces; give a mesh of the part or a point cloud")
        tm = trimesh.Trimesh(V, F, process=True, validate=True)
        source = "mesh"
    else:
        if cloud is None or len(cloud) < 10:
            raise InputError(f"the cloud has {0 if cloud is None else len(cloud)} points; at least 10 are "
                             "needed to build a surface")
        tm = _reconstruct(np.asarray(cloud.points_m), opts)
        source = "cloud"
    tm = _largest_piece(tm)
    if len(tm.faces) < 2:
        raise InputError("the surface is empty after cleaning (degenerate faces only); check the scan")
    if source == "mesh" and not tm.is_winding_consistent:
        trimesh.repair.fix_winding(tm)
    c = tm.vertices.mean(axis=0)
    if np.sum(tm.area_faces * np.sum(tm.face_normals * (tm.triangles_center - c), axis=1)) < 0:
        tm.invert()
    progress.say(f"surface from {source}: {len(tm.vertices)} vertices, {len(tm.faces)} faces, "
                 f"area {tm.area * 1e4:.1f} cm^2")
    N = _rim_normals(np.asarray(tm.faces), np.array(tm.vertex_normals))
    return Surface(np.asarray(tm.vertices), np.asarray(tm.faces), N)


def _rim_normals(F: np.ndarray, N: np.ndarray) -> np.ndarray:
    """Vertex normals (V, 3) with the boundary ones extrapolated to the boundary.

    A boundary vertex's face-average normal belongs to a point about a third of an edge inside
    the surface, its interior neighbours' to about one edge inside; first-order extrapolation
    n(0) = n_v + (n_v - n_nbr) / 2 removes the lag (about a degree at a curved rim otherwise).
    """
    n = len(N)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    key = e[:, 0] * n + e[:, 1]
    u, c = np.unique(key, return_counts=True)
    b = u[c == 1]
    on = np.zeros(n, bool)
    on[b // n] = True
    on[b % n] = True
    if not on.any():
        return N
    a, bb = u // n, u % n                                         # every edge once
    m = np.zeros_like(N)
    cnt = np.zeros(n)
    for s_, t_ in ((a, bb), (bb, a)):
        sel = on[s_] & ~on[t_]
        np.add.at(m, s_[sel], N[t_[sel]])
        np.add.at(cnt, s_[sel], 1)
    fix = on & (cnt > 0)
    m[fix] /= cnt[fix, None]
    N = N.copy()
    N[fix] = N[fix] + 0.5 * (N[fix] - m[fix])
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    return N


def _largest_piece(tm):
    """The connected component of largest area (faces sharing an edge)."""
    import trimesh
    if len(tm.faces) == 0:
        return tm
    labels = trimesh.graph.connected_component_labels(tm.face_adjacency, node_count=len(tm.faces))
    if labels.max() == 0:
        return tm
    area = np.bincount(labels, weights=tm.area_faces)
    keep = labels == int(np.argmax(area))
    out = tm.submesh([np.flatnonzero(keep)], append=True)
    return out


def _reconstruct(P: np.ndarray, opts: PlanOptions):
    """Triangle mesh (trimesh) of a shell sampled by the points P (N, 3), scan frame."""
    import trimesh
    from scipy.spatial import Delaunay

    from .pose import apply, normalise_pose
    pose = normalise_pose(P)
    # the shell's axis: the sum of the normals oriented away from the centroid (vector area)
    nrm = _normals(P, 16)
    nrm *= np.sign(np.sum(nrm * (P - P.mean(axis=0)), axis=1))[:, None]
    axis = nrm.sum(axis=0)
    if np.linalg.norm(axis) > 0.2 * len(P):
        pose = normalise_pose(P, z_axis=axis)
    W = apply(pose.T_work_scan, P)
    ext = pose.extent_m
    # Z of the work frame points from the rim to the centroid: the crown is at +Z
    centre = np.array([0.5 * ext[0], 0.5 * ext[1], 0.0])
    w = W - centre
    w /= np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-12)
    uv = w[:, :2] / (1.0 + np.maximum(w[:, 2:], -0.999))          # stereographic from the -Z pole
    try:
        tri = Delaunay(uv)
    except Exception as exc:
        raise InputError(f"cannot triangulate the cloud ({type(exc).__name__}); it is degenerate "
                         "(all points on a line or plane edge-on); give a scan of the part") from None
    F = tri.simplices.astype(np.int64)
    e = np.stack([np.linalg.norm(P[F[:, i]] - P[F[:, j]], axis=1) for i, j in ((0, 1), (1, 2), (2, 0))], 1)
    h = float(np.median(e))                                       # typical edge length
    F = F[e.max(axis=1) <= opts.max_edge_factor * h]
    if not len(F):
        raise InputError("no triangle is left after dropping long edges; the cloud is too sparse or scattered")
    Pd = _denoise(P, opts.denoise_neighbours) if opts.denoise_neighbours > 2 else P
    tm = trimesh.Trimesh(Pd, F, process=False)
    tm.remove_unreferenced_vertices()
    return tm


def _normals(P: np.ndarray, k: int) -> np.ndarray:
    """Unoriented PCA normals (N, 3) from k neighbours (a sparse subset is enough for the axis)."""
    from scipy.spatial import cKDTree
    sub = P[:: max(1, len(P) // 20000)]
    _, idx = cKDTree(P).query(sub, k=k, workers=-1)
    D = P[idx] - P[idx].mean(axis=1, keepdims=True)
    _, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", D, D))
    out = np.zeros_like(P)
    out[:: max(1, len(P) // 20000)] = vec[:, :, 0]
    return out


def _denoise(P: np.ndarray, k: int) -> np.ndarray:
    """Each point (N, 3) projected onto the least-squares plane of its k nearest neighbours
    (averages scanner noise over k points; bias about r^2 / 4R on a sphere of radius R)."""
    from scipy.spatial import cKDTree
    _, idx = cKDTree(P).query(P, k=k, workers=-1)
    Q = P[idx]                                                    # (N, k, 3)
    c = Q.mean(axis=1)
    D = Q - c[:, None, :]
    C = np.einsum("nki,nkj->nij", D, D)
    _, vec = np.linalg.eigh(C)
    nrm = vec[:, :, 0]                                            # smallest eigenvalue
    return P - np.sum((P - c) * nrm, axis=1, keepdims=True) * nrm
