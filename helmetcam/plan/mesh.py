"""The surface of the shell (paper III-B): a clean triangle mesh with outward vertex normals.

* from a mesh file: merge duplicate vertices, drop degenerate and duplicate faces, keep the
  largest connected piece (the part, not the fixture), consistent winding, outward normals
  (face averages, extrapolated at the boundary, ``_rim_normals``);
* from a cloud (``_reconstruct``): a regular vertex set (voxel centroids, spacing ``SPACING_M``)
  projected onto a local quadratic moving-least-squares fit of the cloud around each vertex
  (averages the scanner noise; the vertex normal is the fit's normal, not the noisy triangles'),
  a 2-D Delaunay triangulation in a chart of the shell (its PCA plane for a shallow part, else
  the stereographic projection of the directions from a centre at the rim level on the shell's
  axis: a dome or a curved sheet projects without folds, as the paper's greedy projection
  triangulation relies on too), triangles with an edge longer than ``MAX_EDGE_SPACINGS``
  spacings dropped (holes left open by the repair, cut-outs and the real rim stay open where the
  cloud has them), the largest piece, faces and normals turned outward.

Outward: the side away from the centroid of the shell (the concave side holds the centroid).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..progress import QUIET
from ..types import Cloud, Surface
from .options import PlanOptions

MM = 1e-3
SPACING_M = 1.5e-3          # vertex spacing of the reconstructed mesh
MLS_NEIGHBOURS = 40         # vertex-grid points in each local quadratic fit (radius about 5 mm)
MIN_POINTS_PER_CELL = 2.5   # a sparser cloud gets a coarser grid (spacing * sqrt(2.5 / points per cell))
MAX_EDGE_SPACINGS = 3.0     # triangles with a longer 3-D edge (in local vertex spacings) are dropped
FILL_EDGE_SPACINGS = 4.0    # ... unless shorter than this and closing a pin-hole (two kept neighbours)


def make_surface(cloud: Cloud, mesh, opts: PlanOptions, progress=None) -> Surface:
    """Surface (scan frame, metres) from ``mesh`` = (vertices_m (V, 3), faces (F, 3)) if given,
    else reconstructed from the cloud (N, 3) (``_reconstruct``)."""
    import trimesh
    progress = progress or QUIET
    if mesh is None:
        if cloud is None or len(cloud) < 10:
            raise InputError(f"the cloud has {0 if cloud is None else len(cloud)} points; at least 10 are "
                             "needed to build a surface")
        P = np.asarray(cloud.points_m, np.float64)
        if not np.isfinite(P).all():
            raise InputError("the cloud has NaN or inf coordinates; remove them (helmetcam repair does) and retry")
        return _surface_from_cloud(P, opts, progress)
    V, F = np.asarray(mesh[0], np.float64), np.asarray(mesh[1], np.int64)
    if len(F) == 0:
        raise InputError("the mesh has no faces; give a mesh of the part or a point cloud")
    tm = _largest_piece(trimesh.Trimesh(V, F, process=True, validate=True))
    if len(tm.faces) < 2:
        raise InputError("the surface is empty after cleaning (degenerate faces only); check the scan")
    if not tm.is_winding_consistent:
        trimesh.repair.fix_winding(tm)
    c = tm.vertices.mean(axis=0)
    if np.sum(tm.area_faces * np.sum(tm.face_normals * (tm.triangles_center - c), axis=1)) < 0:
        tm.invert()
    progress.say(f"surface from mesh: {len(tm.vertices)} vertices, {len(tm.faces)} faces, "
                 f"area {tm.area * 1e4:.1f} cm^2")
    N = _rim_normals(np.asarray(tm.faces), np.array(tm.vertex_normals))
    return Surface(np.asarray(tm.vertices), np.asarray(tm.faces), N)


def _surface_from_cloud(P: np.ndarray, opts: PlanOptions, progress) -> Surface:
    """The reconstructed mesh's largest piece, faces and MLS normals turned outward (away from
    the centroid, which the concave side holds)."""
    import trimesh
    V, F, N, info = _reconstruct(P, opts)
    tm = trimesh.Trimesh(V, F, process=False)
    labels = trimesh.graph.connected_component_labels(tm.face_adjacency, node_count=len(F))
    if labels.max() > 0:                                          # the piece of largest area
        F = F[labels == int(np.argmax(np.bincount(labels, weights=tm.area_faces)))]
    keep = np.unique(F)
    remap = np.full(len(V), -1, np.int64)
    remap[keep] = np.arange(len(keep))
    F, V, N = remap[F], V[keep], N[keep]
    if len(F) < 2:
        raise InputError("the surface is empty after cleaning (degenerate faces only); check the scan")
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])   # area-weighted, consistent winding
    if np.sum(fn * (V[F].mean(axis=1) - V.mean(axis=0))) < 0:
        F = F[:, [0, 2, 1]]
        fn = -fn
    vn = np.zeros_like(V)
    for i in range(3):
        np.add.at(vn, F[:, i], fn)
    N = N * np.where(np.sum(N * vn, axis=1) < 0, -1.0, 1.0)[:, None]
    area = 0.5 * np.linalg.norm(fn, axis=1).sum()
    progress.say(f"surface from cloud: {len(V)} vertices ({info['spacing_m'] / MM:.2f} mm grid, "
                 f"{info['chart']} chart), {len(F)} faces, area {area * 1e4:.1f} cm^2")
    return Surface(V, F, N)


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
    """Mesh (V (M, 3) m, F (K, 3) int64, N (M, 3) unit normals, sign not yet outward) of a shell
    sampled by the cloud P (N, 3) m, scan frame, and {"spacing_m", "chart"}.

    1. vertices: the centroids of a voxel grid of spacing h = SPACING_M over the cloud (regular,
       inside the cloud's support, about 1 / h^2 per unit area, each the mean of a few points;
       h grows for a cloud with fewer than MIN_POINTS_PER_CELL points per occupied cell);
    2. each vertex projected onto a local quadratic (MLS) fit of its MLS_NEIGHBOURS nearest
       centroids (``_mls_project``, radius ~5 mm): averages the noise; the normal comes from the
       fitted quadratic, not from the triangles;
    3. the shell's axis (vector area of the outward normals) and work frame (``pose``); a chart:
       the PCA plane for a shallow part (99.9 % of the normals within ~78 deg of the axis), else
       the stereographic chart of the directions from a centre at the rim level on the axis;
    4. 2-D Delaunay of the vertices in the chart; triangles with a 3-D edge longer than
       MAX_EDGE_SPACINGS local spacings (h, or more where the cloud is sparser) dropped (gaps, holes, cut-outs, concave rim stretches: no vertex there
       means no short edge across), pin-holes closed again; counter-clockwise in the chart.
    """
    from scipy.spatial import Delaunay, cKDTree

    from .pose import apply, normalise_pose, rotate
    h = SPACING_M
    V0 = _voxel_centroids(P, h)
    if len(P) < MIN_POINTS_PER_CELL * len(V0):                   # a sparse cloud: coarser cells
        h *= np.sqrt(MIN_POINTS_PER_CELL * len(V0) / len(P))
        V0 = _voxel_centroids(P, h)
    if len(V0) < 10:
        raise InputError(f"the cloud covers only {len(V0)} cells of {h / MM:g} mm; give a scan of the part")
    tree = cKDTree(V0)
    # the fit runs on the voxel centroids themselves: each already averages a few cloud points,
    # so MLS_NEIGHBOURS of them reach ~5 mm and average the repaired cloud's correlated noise
    k = min(MLS_NEIGHBOURS, len(V0))
    V, N, r_k = _mls_project(V0, tree, V0, k)
    s_loc = np.maximum(h, r_k / np.sqrt(k / np.pi))              # local vertex spacing (sparse areas)
    # the shell's axis: the vector area of the normals turned away from the centroid
    n_out = N * np.sign(np.sum(N * (V - V.mean(axis=0)), axis=1))[:, None]
    axis = n_out.sum(axis=0)
    pose = normalise_pose(V, z_axis=axis) if np.linalg.norm(axis) > 0.2 * len(V) else normalise_pose(V)
    W = apply(pose.T_work_scan, V)
    nz = rotate(pose.T_work_scan, N)[:, 2]
    if np.mean(np.abs(nz) > 0.2) > 0.999:                       # shallow: the PCA plane is a chart
        uv = W[:, :2]
        chart = "plane"
    else:
        ext = pose.extent_m
        c = np.array([0.5 * ext[0], 0.5 * ext[1], 0.0])
        if np.linalg.norm(axis) > 0.2 * len(V) and np.dot(pose.T_work_scan[2, :3], axis) < 0:
            W[:, 2] = ext[2] - W[:, 2]                            # the crown at +Z (pose may flip Z)
        w = W - c
        w /= np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-12)
        uv = w[:, :2] / (1.0 + np.maximum(w[:, 2:], -0.999))       # stereographic from the -Z pole
        chart = "stereographic"
    try:
        tri = Delaunay(uv)
    except Exception as exc:
        raise InputError(f"cannot triangulate the cloud ({type(exc).__name__}); it is degenerate "
                         "(all points on a line or plane edge-on); give a scan of the part") from None
    F, nb = tri.simplices.astype(np.int64), tri.neighbors
    e = np.stack([np.linalg.norm(V[F[:, i]] - V[F[:, j]], axis=1) for i, j in ((0, 1), (1, 2), (2, 0))], 1)
    ratio = e.max(axis=1) / s_loc[F].min(axis=1)
    keep = ratio <= MAX_EDGE_SPACINGS
    # pin-holes (sparse spots inside the surface): a dropped, not too long triangle with at least
    # two kept neighbours is put back, twice; a hole wider than a few spacings stays open
    for _ in range(2):
        k_nb = np.where(nb >= 0, keep[np.maximum(nb, 0)], False).sum(axis=1)
        keep |= (k_nb >= 2) & (ratio <= FILL_EDGE_SPACINGS) & (e.max(axis=1) <= FILL_EDGE_SPACINGS * h)
    F = F[keep]
    if not len(F):
        raise InputError("no triangle is left after dropping long edges; the cloud is too sparse or scattered")
    a = uv[F]
    cross = (a[:, 1, 0] - a[:, 0, 0]) * (a[:, 2, 1] - a[:, 0, 1]) - (a[:, 1, 1] - a[:, 0, 1]) * (a[:, 2, 0] - a[:, 0, 0])
    F[cross < 0] = F[cross < 0][:, [0, 2, 1]]
    return V, F, N, {"spacing_m": h, "chart": chart}


def _voxel_centroids(P: np.ndarray, h: float) -> np.ndarray:
    """Centroids (M, 3) of the points P (N, 3) in each occupied cube of side h."""
    key = np.floor((P - P.min(axis=0)) / h).astype(np.int64)
    k = (key[:, 0] * (key[:, 1].max() + 1) + key[:, 1]) * (key[:, 2].max() + 1) + key[:, 2]
    _, inv, cnt = np.unique(k, return_inverse=True, return_counts=True)
    S = np.zeros((len(cnt), 3))
    np.add.at(S, inv, P)
    return S / cnt[:, None]


def _mls_project(P: np.ndarray, tree, Q: np.ndarray, k: int, degree: int = 2):
    """Points Q (M, 3) projected on the local quadratic fit of their k nearest cloud points.

    Local frame: the weighted PCA of the neighbours (normal n0 = smallest axis, t1, t2); the height
    z = c0 + c1 x + c2 y + c3 x^2 + c4 x y + c5 y^2 (x, y scaled by s) fitted by Gaussian-weighted
    least squares (s = half the neighbourhood radius), the normal equations built from the
    weighted moments.  Returns (points (M, 3) = q + c0 n0, unit normals (M, 3) =
    normalise(n0 - (c1 t1 + c2 t2) / s), sign arbitrary; the neighbourhood radii (M,))."""
    d, idx = tree.query(Q, k=k, workers=-1)
    D = [(P[:, i][idx] - Q[:, i, None]).astype(np.float32) for i in range(3)]   # 3 x (M, k), metres
    s = (0.5 * d[:, -1:] + 1e-12).astype(np.float32)
    w = np.exp(-0.5 * (d.astype(np.float32) / s) ** 2)
    w /= w.sum(axis=1, keepdims=True)
    Dw = [w * a for a in D]
    c = np.stack([a.sum(axis=1) for a in Dw], axis=1).astype(np.float64)
    C = np.empty((len(Q), 3, 3))
    for a in range(3):
        for b in range(a, 3):
            C[:, a, b] = C[:, b, a] = np.einsum("mk,mk->m", Dw[a], D[b]) - c[:, a] * c[:, b]
    _, vec = np.linalg.eigh(C)
    n0, t1, t2 = vec[:, :, 0], vec[:, :, 1], vec[:, :, 2]
    v32 = (vec / s.astype(np.float64)[:, :, None]).astype(np.float32)
    x = D[0] * v32[:, None, 0, 1] + D[1] * v32[:, None, 1, 1] + D[2] * v32[:, None, 2, 1]   # / s
    y = D[0] * v32[:, None, 0, 2] + D[1] * v32[:, None, 1, 2] + D[2] * v32[:, None, 2, 2]
    z = D[0] * vec[:, None, 0, 0].astype(np.float32) + D[1] * vec[:, None, 1, 0].astype(np.float32) \
        + D[2] * vec[:, None, 2, 0].astype(np.float32)
    one = np.ones_like(x)
    mono = [one, x, y, x * x, x * y, y * y]
    if degree >= 3:
        mono += [mono[3] * x, mono[3] * y, mono[5] * x, mono[5] * y]
    n_c = len(mono)
    wm = [w * q for q in mono]
    A = np.empty((len(Q), n_c, n_c))
    for a in range(n_c):
        for b in range(a, n_c):
            A[:, a, b] = A[:, b, a] = np.einsum("mk,mk->m", wm[a], mono[b])
    rhs = np.stack([np.einsum("mk,mk->m", q, z) for q in wm], axis=1).astype(np.float64)
    coef = np.linalg.solve(A + 1e-9 * np.eye(n_c), rhs[:, :, None])[:, :, 0]
    s = s.astype(np.float64)
    V = Q + coef[:, :1] * n0
    N = n0 - (coef[:, 1:2] * t1 + coef[:, 2:3] * t2) / s
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    return V, N, d[:, -1]
