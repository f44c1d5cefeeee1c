"""Tool accessibility: which surface the cell's disc grinder can grind, before the robot stage.

For every surface vertex p (outward normal n) the tool is put on the part in a few poses (below)
and two things are checked:

* **gouge** (``Reason.GOUGE``): no other surface may lie above the disc's face (radius R,
  ``Tool.disc_radius_m``) by more than ``gouge_tol_m`` within its radius.  This is what a flat
  disc cannot do on concave curvature tighter than R^2 / (2 tol) (the surface rises into the disc
  at its edge) and next to a steep wall or step (whose wall the scan may not even hold: the
  surface above it counts).  It is tested with rays (open3d ``RaycastingScene``) from
  ``DISC_RINGS`` rings of points on the face, lifted by the tolerance, along the face normal out
  of the part; any hit is a gouge.  A disc that overhangs the part's rim casts those rays into the
  void: that is not a gouge.
* **body** (``Reason.BODY``): the grinder body (motor and spindle cylinders of the cell's tool,
  the robot stage's own model) must stay ``margin_m`` clear of the part for at least one rotation
  about the tool axis (the cell's ``tool_angles_rad()``, free for the robot), measured as the
  robot stage does (``robot.feasibility.tool_clearance`` against ``PartProximity`` of the
  surface, one vertex per 2 mm).  A pose with no part higher above its face than the body's
  lowest point minus the margin (support function of the part's convex hull) needs no test.

**Tilt model** (as the robot stage's, ``robot.feasibility``).  Tilt 0: the disc lies flat, its
face centre on p, tool axis -n (the planner's TCP).  Tilt alpha > 0: the disc's edge is in
contact at p and the tool axis is tilted by alpha from the normal towards the tool frame's x:
for the tangent direction d of that x the face centre is c = p + R (cos alpha d + sin alpha n)
and the face normal a = cos alpha n - sin alpha d, so the disc rises from p at alpha and lies on
the d side.  The directions d tried are the cell's tool angles; each also fixes the rotation of
the grinder body about the axis.  A point is accessible when one pose is free of gouge and of
body contact; the tilts (``n_tilt`` samples from tilt_min_rad to tilt_max_rad, or the cell's
grid ``tilt_angles_rad()``) are tried from the smallest up, and only the points still failing try the next pose.  The reason of an
inaccessible point is GOUGE when every pose gouges, else BODY.

The frame of the tool angles is arbitrary per vertex (the robot's depends on the feed), so a
tool-angle range narrower than a full turn is tested as its span, not at its absolute angles.

The test runs on one vertex per ``SAMPLE_VOXEL_M`` voxel first; every vertex takes its nearest
sample's answer when its 4 nearest samples agree and is tested itself where they do not.

``accessibility(surface, tool, ...) -> Accessibility`` (per-vertex ok and reason, the connected
inaccessible regions); ``toolpath_access(acc, toolpath) -> RowAccess`` (contact rows on an
inaccessible vertex: nearest vertex); ``access_stage`` is the pipeline's ``access`` stage.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from .types import CONTACT, Surface, ToolPath

MM = 1e-3
GOUGE_TOL_M = 0.5 * MM           # surface this far into the disc (above its face) is a gouge
DISC_RINGS = ((0.5, 8), (1.0, 16))   # (radius / R, points) of the ray origins on the disc face
TILT_SAMPLES = 3                 # tilts tried in [tilt_min, tilt_max]
PART_VOXEL_M = 2 * MM            # the part's points for the body clearance: one per voxel
HULL_VOXEL_M = 4 * MM            # the body pre-test's convex hull: one vertex per voxel
SUPPORT_DIRECTIONS = 512        # directions whose hull maximiser is tabled (start of each walk)
SAMPLE_VOXEL_M = 5 * MM          # the test runs on one vertex per voxel first (see ``accessibility``)
MAX_REGIONS = 50                 # regions listed in report.json (largest first)


class Reason(enum.IntEnum):
    """Why a vertex is inaccessible (int8 codes in ``Accessibility.reason``)."""

    OK = 0
    GOUGE = 1        # the disc cannot lie on the point without other surface inside it
    BODY = 2         # the grinder body hits the part at every rotation about the tool axis

    @property
    def label(self) -> str:
        return self.name.lower()


@dataclass(frozen=True, eq=False)
class Region:
    """A connected piece of inaccessible surface with one reason.

    vertices: (K,) int64 surface vertex indices; area_m2: the vertices' share of the face areas
    (a third of each adjacent face); bbox_min_m, bbox_max_m: (3,) scan frame, metres."""

    reason: Reason
    vertices: np.ndarray
    area_m2: float
    bbox_min_m: np.ndarray
    bbox_max_m: np.ndarray

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    def summary(self) -> dict:
        return {"reason": self.reason.label, "area_mm2": round(self.area_m2 * 1e6, 2),
                "n_vertices": self.n_vertices,
                "bbox_min_mm": np.round(self.bbox_min_m / MM, 2).tolist(),
                "bbox_max_mm": np.round(self.bbox_max_m / MM, 2).tolist()}


@dataclass(frozen=True, eq=False)
class Accessibility:
    """Per-vertex accessibility of a Surface for a tool.

    ok:       (V,) bool, the disc can grind the vertex in some pose.
    reason:   (V,) int8 ``Reason`` codes (OK where ok).
    tilt_rad: (V,) float64 the smallest tilt that works (NaN where none).
    vertex_area_m2: (V,) float64 area per vertex (a third of the adjacent faces).
    regions:  connected inaccessible regions, largest area first.
    tilt_min_rad, tilt_max_rad, disc_radius_m, gouge_tol_m: the test's values.
    time_s:   wall time of the test.
    """

    ok: np.ndarray
    reason: np.ndarray
    tilt_rad: np.ndarray
    vertex_area_m2: np.ndarray
    regions: tuple
    tilt_min_rad: float
    tilt_max_rad: float
    disc_radius_m: float
    gouge_tol_m: float
    time_s: float = 0.0
    points_m: np.ndarray | None = None      # (V, 3) the surface's vertices (scan frame), for drawing
    normals: np.ndarray | None = None

    @property
    def accessible_share(self) -> float:
        """Accessible area / surface area (1.0 for an empty surface)."""
        total = float(self.vertex_area_m2.sum())
        return float(self.vertex_area_m2[self.ok].sum()) / total if total > 0 else 1.0

    def summary(self) -> dict:
        """report.json ``accessibility`` (millimetres, degrees)."""
        area = float(self.vertex_area_m2.sum())
        by = {r.label: round(float(self.vertex_area_m2[self.reason == r].sum()) * 1e6, 2)
              for r in (Reason.GOUGE, Reason.BODY)}
        return {"accessible_share": round(self.accessible_share, 6),
                "accessible_vertices": int(self.ok.sum()), "vertices": int(len(self.ok)),
                "area_mm2": round(area * 1e6, 2), "inaccessible_area_mm2": by,
                "tilt_deg": [round(float(np.degrees(self.tilt_min_rad)), 3),
                             round(float(np.degrees(self.tilt_max_rad)), 3)],
                "disc_radius_mm": round(self.disc_radius_m / MM, 3), "gouge_tol_mm": round(self.gouge_tol_m / MM, 3),
                "n_regions": len(self.regions),
                "regions": [r.summary() for r in self.regions[:MAX_REGIONS]],
                "time_s": round(self.time_s, 4)}


@dataclass(frozen=True, eq=False)
class RowAccess:
    """keep: (N,) bool per tool-path row (transitions True); reason: (N,) int8 ``Reason`` codes;
    vertex: (N,) int64 nearest surface vertex of each contact row (-1 on transitions)."""

    keep: np.ndarray
    reason: np.ndarray
    vertex: np.ndarray


# ----------------------------------------------------------------------------- geometry helpers
def _tangent_basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (n, 3) orthogonal to the unit vectors a (n, 3) and to each other."""
    helper = np.where(np.abs(a[:, 0:1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(a, e1)


def _disc_offsets() -> np.ndarray:
    """(S, 2) ray origins on the unit disc (polar rings of ``DISC_RINGS``, staggered)."""
    pts = []
    for j, (rho, k) in enumerate(DISC_RINGS):
        th = (np.arange(k) + 0.5 * (j % 2)) * (2 * np.pi / k)
        pts.append(np.stack([rho * np.cos(th), rho * np.sin(th)], axis=1))
    return np.concatenate(pts)


def _voxel_subset(P: np.ndarray, h: float) -> np.ndarray:
    """Indices of one point per voxel of side h (the first one), ascending."""
    if len(P) == 0:
        return np.zeros(0, np.int64)
    key = np.floor((P - P.min(axis=0)) / h).astype(np.int64)
    dims = key.max(axis=0) + 1
    _, idx = np.unique((key[:, 0] * dims[1] + key[:, 1]) * dims[2] + key[:, 2], return_index=True)
    return np.sort(idx)


def _sphere_directions(m: int) -> np.ndarray:
    """(m, 3) unit vectors spread evenly over the sphere (Fibonacci lattice)."""
    i = np.arange(m) + 0.5
    z = 1 - 2 * i / m
    phi = np.pi * (3 - np.sqrt(5)) * i
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


class _Support:
    """Support function of a point set: h(a) = max_x x . a, by a greedy walk on its convex hull's
    vertex graph (a linear function's local maximum on a convex polytope is the global one)."""

    def __init__(self, X: np.ndarray):
        from scipy.spatial import ConvexHull
        self.brute = False
        try:
            hull = ConvexHull(X)
        except Exception:              # noqa: BLE001 (flat input: a joggled hull has the same vertices)
            try:
                hull = ConvexHull(X, qhull_options="QJ")
            except Exception:          # noqa: BLE001 (fewer than 4 points: every point, no walk)
                self.X, self.adj, self.table, self.brute = X, None, None, True
                return
        ids = hull.vertices
        remap = np.full(len(X), -1, np.int64)
        remap[ids] = np.arange(len(ids))
        t = remap[hull.simplices]
        e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
        e = np.concatenate([e, e[:, ::-1]])
        key = np.unique(e[:, 0] * len(ids) + e[:, 1])
        e = np.stack([key // len(ids), key % len(ids)], axis=1)
        deg = np.bincount(e[:, 0], minlength=len(ids))
        adj = np.repeat(np.arange(len(ids))[:, None], deg.max() + 1, axis=1)    # padded with the vertex itself
        start = np.concatenate([[0], np.cumsum(deg)[:-1]])
        adj[e[:, 0], np.arange(len(e)) - start[e[:, 0]] + 1] = e[:, 1]
        self.X, self.adj, self.table = X[ids], adj, None

    def __call__(self, a: np.ndarray) -> np.ndarray:
        """(n,) h(a) for directions a (n, 3)."""
        X, adj = self.X, self.adj
        if self.brute:
            return (a @ X.T).max(axis=1) if len(X) else np.full(len(a), -np.inf)
        if self.table is None:               # the maximiser for a fixed set of directions: walks start there
            from scipy.spatial import cKDTree
            D = _sphere_directions(SUPPORT_DIRECTIONS)
            # (float32: only a start; a float64 product with 3 columns is slow in multi-threaded BLAS)
            self.table = (cKDTree(D), np.argmax(D.astype(np.float32) @ X.T.astype(np.float32), axis=1))
        _, k = self.table[0].query(a)
        cur = self.table[1][k]
        val = np.sum(X[cur] * a, axis=1)
        live = np.arange(len(a))
        for _ in range(len(X)):
            cand = adj[cur[live]]                                   # (m, D)
            v = np.einsum("mdk,mk->md", X[cand], a[live])
            j = np.argmax(v, axis=1)
            best = v[np.arange(len(live)), j]
            up = best > val[live] + 1e-12
            if not up.any():
                break
            live = live[up]
            cur[live], val[live] = cand[up, j[up]], best[up]
        return val


def body_floor_m(tool) -> float:
    """Lowest point of the grinder body above the disc face (m), from the body model's spheres."""
    from .robot.feasibility import tool_body_points
    P, r = tool_body_points(tool)
    if len(P) == 0:
        return np.inf
    T_tcp_flange = np.linalg.inv(tool.T_flange_tcp)
    z = P @ T_tcp_flange[:3, :3].T + T_tcp_flange[:3, 3]
    return float((-z[:, 2] - r).min())          # TCP z points into the part: height = -z


class _Part:
    """The surface as the tests need it: ray scene, body proximity, support-function hull."""

    def __init__(self, surface: Surface):
        import open3d as o3d
        from .robot.feasibility import PartProximity
        V = surface.vertices_m
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(V.astype(np.float32)),
                                 o3d.core.Tensor(surface.faces.astype(np.uint32)))
        sub = _voxel_subset(V, PART_VOXEL_M)
        self.proximity = PartProximity(V[sub], surface.vertex_normals[sub])
        self.support = _Support(V[_voxel_subset(V, HULL_VOXEL_M)])
        self.hull_slack_m = np.sqrt(3) * HULL_VOXEL_M      # every vertex is this close to its voxel's sample

    def height_above(self, p: np.ndarray, a: np.ndarray) -> np.ndarray:
        """(n,) upper bound of max_x (x - p) . a over the part (m), per plane (p, a) (n, 3)."""
        return self.support(a) - np.sum(p * a, axis=1) + self.hull_slack_m

    def blocked(self, origins: np.ndarray, a: np.ndarray, length_m: float) -> np.ndarray:
        """(n, S) bool: rays from origins (n, S, 3) along a (n, 3) hit the part within length_m."""
        import open3d as o3d
        n, S = origins.shape[:2]
        rays = np.empty((n, S, 6), np.float32)
        rays[..., :3] = origins
        rays[..., 3:] = a[:, None, :]
        hit = self.scene.test_occlusions(o3d.core.Tensor(rays.reshape(-1, 6)), tnear=0.0, tfar=float(length_m))
        return hit.numpy().reshape(n, S)


def _poses(p: np.ndarray, n: np.ndarray, R: float, tilt: float, azimuth: float):
    """The disc at contact points p (n, 3) with normals n for one tilt (rad) and tilt direction
    (azimuth in the vertex's tangent basis, rad): face centre c (n, 3), face normal a (n, 3) and
    the disc frame's x (n, 3) (towards the tilt, in the face; None for tilt 0, where the rotation
    about the axis is free)."""
    if tilt == 0.0:
        return p, n, None
    e1, e2 = _tangent_basis(n)
    d = np.cos(azimuth) * e1 + np.sin(azimuth) * e2
    c = p + R * (np.cos(tilt) * d + np.sin(tilt) * n)
    a = np.cos(tilt) * n - np.sin(tilt) * d
    return c, a, np.cos(tilt) * d + np.sin(tilt) * n


def _gouge_free(part: _Part, c: np.ndarray, a: np.ndarray, R: float, tol: float, offsets: np.ndarray) -> np.ndarray:
    """(n,) bool: no surface above the disc face (by more than tol) within its radius R."""
    out = np.empty(len(c), bool)
    e1, e2 = _tangent_basis(a)
    for s in range(0, len(c), 4096):
        sl = slice(s, s + 4096)
        o = (c[sl, None, :] + R * (offsets[None, :, 0:1] * e1[sl, None, :] + offsets[None, :, 1:2] * e2[sl, None, :])
             + tol * a[sl, None, :])
        out[sl] = ~part.blocked(o, a[sl], np.inf).any(axis=1)
    return out


def _body_free(part: _Part, tool, c: np.ndarray, a: np.ndarray, gammas: np.ndarray, margin: float,
               h_b: float, x: np.ndarray | None = None) -> np.ndarray:
    """(n,) bool: some rotation gamma about the tool axis keeps the body ``margin`` off the part;
    with the disc frame's x (n, 3) given (a tilted disc), that one frame only."""
    from .robot.feasibility import _rot_z, tool_clearance
    out = part.height_above(c, a) < h_b - margin          # nothing high enough to reach the body
    todo = np.flatnonzero(~out)
    if len(todo) == 0:
        return out
    T_tcp_flange = np.linalg.inv(tool.T_flange_tcp)
    z = -a[todo]
    if x is None:
        x, _ = _tangent_basis(z)
    else:
        x, gammas = x[todo], np.zeros(1)
    R0 = np.stack([x, np.cross(z, x), z], axis=2)          # (n, 3, 3) columns x, y, z of the TCP frame
    T = np.zeros((len(todo), 4, 4))
    T[:, :3, 3] = c[todo]
    T[:, 3, 3] = 1
    g = np.asarray(gammas, np.float64)
    for k in _spread_order(len(g)):                         # one angle at a time, for the points still hit
        T[:, :3, :3] = R0 @ _rot_z(g[k:k + 1])[0]
        free = tool_clearance(T @ T_tcp_flange, tool, part.proximity, margin) >= margin
        out[todo[free]] = True
        todo, R0, T = todo[~free], R0[~free], T[~free]
        if len(todo) == 0:
            break
    return out


def _spread_order(k: int) -> list[int]:
    """0..k-1 in an order that halves the gaps (0, k/2, k/4, 3k/4, ...): a free angle is found early."""
    order, step = [0], k
    while len(order) < k and step > 1:
        step = max(1, step // 2)
        order += [i for i in range(0, k, step) if i not in order]
    return order + [i for i in range(k) if i not in order]


def _evaluate(part: _Part, tool, P: np.ndarray, N: np.ndarray, tilts, gammas, margin: float,
              tol: float, h_b: float, offsets: np.ndarray):
    """Per contact point (n, 3) with normals N: (ok (n,) bool, some pose gouge-free (n,) bool,
    smallest working tilt (n,) rad or NaN), trying the poses from the smallest tilt up.  A tilt
    leans towards the tool frame's x: its direction is the tool angle, which then also sets the
    grinder body's rotation (as in the robot stage)."""
    R = tool.disc_radius_m
    g = np.asarray(gammas, np.float64)
    n = len(P)
    ok, free, tilt_used = np.zeros(n, bool), np.zeros(n, bool), np.full(n, np.nan)
    for tilt in tilts:
        for az in ([0.0] if tilt == 0.0 else g[_spread_order(len(g))]):
            todo = np.flatnonzero(~ok)
            if len(todo) == 0:
                return ok, free, tilt_used
            c, a, x = _poses(P[todo], N[todo], R, float(tilt), float(az))
            gf = _gouge_free(part, c, a, R, tol, offsets)
            free[todo[gf]] = True
            sel = np.flatnonzero(gf)
            if len(sel):
                good = todo[sel[_body_free(part, tool, c[sel], a[sel], g, margin, h_b,
                                           None if x is None else x[sel])]]
                ok[good] = True
                tilt_used[good] = tilt
    return ok, free, tilt_used


# ----------------------------------------------------------------------------- the test
def accessibility(surface: Surface, tool, tool_angles_rad=None, tilt_min_rad: float = 0.0,
                  tilt_max_rad: float = 0.0, margin_m: float = 0.005, gouge_tol_m: float = GOUGE_TOL_M,
                  n_tilt: int = TILT_SAMPLES, tilts_rad=None) -> Accessibility:
    """Which vertices of ``surface`` (scan frame, m) the disc of ``tool`` (robot.cell.Tool) can
    grind (module docstring).  tool_angles_rad: (K,) rotations about the tool axis tried for the
    body (default: every 30 degrees of a full turn); margin_m: the body's clearance (the cell's
    ``collision_margin_m``); tilt range in radians, 0 <= min <= max < pi/2, sampled at ``n_tilt``
    tilts, or at the tilts ``tilts_rad`` (within the range) when given."""
    import time
    t0 = time.perf_counter()
    if not 0 <= tilt_min_rad <= tilt_max_rad < np.pi / 2:
        raise ValueError(f"tilt range [{tilt_min_rad}, {tilt_max_rad}] rad must satisfy 0 <= min <= max < pi/2")
    if tool_angles_rad is None:
        tool_angles_rad = np.arange(12) * (np.pi / 6)
    P, N = surface.vertices_m, surface.vertex_normals
    V = len(P)
    R, h_b = tool.disc_radius_m, body_floor_m(tool)
    part = _Part(surface)
    offsets = _disc_offsets()
    if tilts_rad is not None:
        tilts = sorted({float(np.clip(t, tilt_min_rad, tilt_max_rad)) for t in np.atleast_1d(tilts_rad)})
    elif tilt_max_rad - tilt_min_rad < 1e-9:
        tilts = [float(tilt_min_rad)]
    else:
        tilts = [float(t) for t in np.linspace(tilt_min_rad, tilt_max_rad, max(2, n_tilt))]

    def evaluate(idx):
        return _evaluate(part, tool, P[idx], N[idx], tilts, tool_angles_rad, margin_m, gouge_tol_m, h_b, offsets)

    # one vertex per voxel first; a vertex takes its nearest sample's answer when its samples
    # around it agree, and is tested itself where they do not (the edges of the regions)
    from scipy.spatial import cKDTree
    sub = _voxel_subset(P, SAMPLE_VOXEL_M) if V else np.zeros(0, np.int64)
    s_ok, s_free, s_tilt = evaluate(sub)
    ok, any_gouge_free, tilt_used = np.zeros(V, bool), np.zeros(V, bool), np.full(V, np.nan)
    if len(sub):
        _, nb = cKDTree(P[sub]).query(P, k=min(4, len(sub)))
        nb = nb.reshape(V, -1)
        code = s_ok.astype(np.int8) * 2 + s_free
        mixed = (code[nb] != code[nb[:, :1]]).any(axis=1)
        ok, any_gouge_free, tilt_used = s_ok[nb[:, 0]], s_free[nb[:, 0]], s_tilt[nb[:, 0]]
        redo = np.flatnonzero(mixed)
        redo = redo[~np.isin(redo, sub)]
        if len(redo):
            ok[redo], any_gouge_free[redo], tilt_used[redo] = evaluate(redo)
        ok[sub], any_gouge_free[sub], tilt_used[sub] = s_ok, s_free, s_tilt
    reason = np.full(V, Reason.OK, np.int8)
    reason[~ok & ~any_gouge_free] = Reason.GOUGE
    reason[~ok & any_gouge_free] = Reason.BODY
    from .removal.model import vertex_areas
    areas = vertex_areas(surface)
    return Accessibility(ok=ok, reason=reason, tilt_rad=tilt_used, vertex_area_m2=areas,
                         regions=tuple(regions_of(surface, reason, areas)), tilt_min_rad=float(tilt_min_rad),
                         tilt_max_rad=float(tilt_max_rad), disc_radius_m=float(R), gouge_tol_m=float(gouge_tol_m),
                         time_s=time.perf_counter() - t0, points_m=P, normals=N)


def regions_of(surface: Surface, reason: np.ndarray, areas: np.ndarray) -> list[Region]:
    """Connected components (over mesh edges) of the vertices with the same non-OK reason,
    largest area first."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    bad = np.flatnonzero(reason != Reason.OK)
    if len(bad) == 0:
        return []
    F = surface.faces
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    e = e[(reason[e[:, 0]] == reason[e[:, 1]]) & (reason[e[:, 0]] != Reason.OK)]
    V = len(reason)
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(V, V))
    _, label = connected_components(g, directed=False)
    lb = label[bad]
    order = np.argsort(lb, kind="stable")
    lb, members = lb[order], bad[order]
    cuts = np.flatnonzero(np.diff(lb)) + 1
    out = []
    for m in np.split(members, cuts):
        X = surface.vertices_m[m]
        out.append(Region(reason=Reason(int(reason[m[0]])), vertices=m, area_m2=float(areas[m].sum()),
                          bbox_min_m=X.min(axis=0), bbox_max_m=X.max(axis=0)))
    out.sort(key=lambda r: -r.area_m2)
    return out


def toolpath_access(acc: Accessibility, surface: Surface, toolpath: ToolPath) -> RowAccess:
    """Per tool-path row: a contact row takes the accessibility of its nearest surface vertex;
    transition rows are kept (they are made again around the gaps)."""
    from scipy.spatial import cKDTree
    n = len(toolpath)
    keep = np.ones(n, bool)
    reason = np.zeros(n, np.int8)
    vertex = np.full(n, -1, np.int64)
    c = np.flatnonzero(np.asarray(toolpath.kind) == CONTACT)
    if len(c) and len(surface.vertices_m):
        _, vi = cKDTree(surface.vertices_m).query(toolpath.positions_m[c], workers=-1)
        vertex[c] = vi
        keep[c] = acc.ok[vi]
        reason[c] = acc.reason[vi]
    return RowAccess(keep=keep, reason=reason, vertex=vertex)


def cell_accessibility(surface: Surface, cell, tilt_min_rad: float | None = None,
                       tilt_max_rad: float | None = None) -> Accessibility:
    """``accessibility`` with the cell's tool, tool angles, collision margin and tilt range
    (``tilt_min_rad`` / ``tilt_max_rad`` attributes when the cell has them, else 0; the tilts of
    its ``tilt_angles_rad()`` grid, the robot stage's, when it has one and the range is its own)."""
    angles, _ = cell.tool_angles_rad()
    lo = getattr(cell, "tilt_min_rad", 0.0) if tilt_min_rad is None else tilt_min_rad
    hi = getattr(cell, "tilt_max_rad", 0.0) if tilt_max_rad is None else tilt_max_rad
    grid = cell.tilt_angles_rad() if hasattr(cell, "tilt_angles_rad") and tilt_min_rad is None \
        and tilt_max_rad is None else None
    return accessibility(surface, cell.tool, angles, float(lo), float(hi), margin_m=cell.collision_margin_m,
                         tilts_rad=grid)


# ----------------------------------------------------------------------------- the pipeline stage
ROW_REASONS = {Reason.GOUGE: "accessibility (gouge)", Reason.BODY: "accessibility (body)"}


@dataclass(frozen=True, eq=False)
class AccessStep:
    """The ``access`` stage of a run.

    accessibility: the per-vertex test.  planned: the planned tool path.  toolpath: the path to
    give the robot (``planned`` clipped to the accessible contact rows, with new transitions; the
    planned one itself when nothing is left out).  source_row: (N_new,) int64 row of ``planned``
    of every row of ``toolpath`` (-1 for re-made transitions).  excluded_rows: (E,) int64 planned
    contact rows left out, ascending; excluded_reason: (E,) str (``ROW_REASONS``, or the clip's
    reason for a piece too short to keep)."""

    accessibility: Accessibility
    planned: ToolPath
    toolpath: ToolPath
    source_row: np.ndarray
    excluded_rows: np.ndarray
    excluded_reason: np.ndarray

    def summary(self) -> dict:
        """report.json ``accessibility``: the test's summary and the planned rows left out."""
        out = self.accessibility.summary()
        n = int((np.asarray(self.planned.kind) == CONTACT).sum())
        reasons, counts = np.unique(self.excluded_reason.astype(str), return_counts=True)
        out["rows"] = {"planned": n, "left_out": int(len(self.excluded_rows)),
                       "per_reason": {str(r): int(c) for r, c in zip(reasons, counts)}}
        return out

    def excluded(self, rows, reasons) -> tuple[np.ndarray, np.ndarray]:
        """The rows left out here together with ``rows`` (E2,) of ``toolpath`` left out later (by
        the robot stage) with their ``reasons``: (rows of ``planned`` ascending, their reasons)."""
        later = self.source_row[np.asarray(rows, np.int64)]
        r = np.concatenate([self.excluded_rows, later]).astype(np.int64)
        why = np.concatenate([self.excluded_reason.astype(object), np.asarray(reasons, dtype=object)])
        order = np.argsort(r, kind="stable")
        return r[order], why[order]

    def write(self, folder) -> None:
        """OUT/inaccessible.ply: the inaccessible vertices, coloured by reason (``REASON_COLORS``),
        with their normals (scan frame, mm); not written when everything is accessible."""
        from pathlib import Path
        from .io import atomic_write_bytes, ply_bytes
        acc = self.accessibility
        bad = np.flatnonzero(~acc.ok)
        if len(bad) and acc.points_m is not None:
            atomic_write_bytes(Path(folder) / "inaccessible.ply", ply_bytes(
                acc.points_m[bad], acc.normals[bad], colors=REASON_COLORS[acc.reason[bad]]))


REASON_COLORS = np.array([[170, 170, 170], [230, 20, 20], [20, 60, 230]], np.uint8)   # ok, gouge (red), body (blue)


def run_access(surface: Surface, toolpath: ToolPath, cell, opts=None, prepared=None) -> AccessStep:
    """The ``access`` stage: the accessibility of ``surface`` for the cell's tool, and the planned
    ``toolpath`` without its inaccessible contact rows (``plan.clip.clip_toolpath``, transitions
    made again across the gaps with the plan's options ``opts``; ``prepared``: the plan's
    ``plan.prepared.Prepared``, else made from ``surface``).  Raises InfeasibleError when no
    contact row is accessible."""
    from .errors import InfeasibleError
    acc = cell_accessibility(surface, cell)
    rows = toolpath_access(acc, surface, toolpath)
    drop = ~rows.keep
    if not drop.any():
        return AccessStep(acc, toolpath, toolpath, np.arange(len(toolpath), dtype=np.int64),
                          np.zeros(0, np.int64), np.zeros(0, object))
    contact = np.asarray(toolpath.kind) == CONTACT
    if drop[contact].all():
        share = {r.label: float(np.mean(rows.reason[contact] == r)) for r in (Reason.GOUGE, Reason.BODY)}
        raise InfeasibleError(f"no planned point is accessible for the {cell.tool.name} (disc radius "
                              f"{cell.tool.disc_radius_m / MM:g} mm): "
                              + ", ".join(f"{k} {v:.0%}" for k, v in share.items() if v > 0)
                              + "; use a smaller disc or allow a tool tilt ([process] tilt_deg)")
    from .plan.clip import clip_toolpath
    why = np.array([ROW_REASONS.get(Reason(int(r)), "") for r in rows.reason], dtype=object)
    clipped = clip_toolpath(toolpath, drop, why, surface=surface, prepared=prepared, opts=opts)
    return AccessStep(acc, toolpath, clipped.toolpath, clipped.source_row, clipped.excluded_rows,
                      np.asarray(clipped.excluded_reason, dtype=object))


def access_stage(surface: Surface, planned, cell, args, progress=None, prepared=None):
    """``run_access`` for the pipeline: (the PlanResult with the clipped tool path, AccessStep).
    args: the run's namespace (the plan options for the new transitions); progress: where the
    warning about the rows left out goes."""
    from dataclasses import replace
    from .plan.options import plan_options
    step = run_access(surface, planned.toolpath, cell, plan_options(args), prepared)
    if len(step.excluded_rows):
        sm = step.accessibility.summary()
        areas = ', '.join(f'{k} {v:.0f} mm^2' for k, v in sm['inaccessible_area_mm2'].items() if v)
        n = int(np.sum(np.asarray(planned.toolpath.kind) == CONTACT))
        kept = 1.0 - len(step.excluded_rows) / n
        least = getattr(args, "min_coverage", 90.0) / 100.0
        if kept < least:     # --min-coverage counts the plan's contact points, these rows included
            from .errors import InfeasibleError
            raise InfeasibleError(f"the {cell.tool.name} reaches only {100 * kept:.1f}% of the plan's {n} contact "
                                  f"points ({areas} not accessible), less than --min-coverage {100 * least:g}%; "
                                  "allow a tool tilt ([process] tilt_deg), use a smaller disc or lower --min-coverage")
        if progress is not None:
            print(f"warning: {100 * (1 - sm['accessible_share']):.1f}% of the surface is not accessible for the "
                  f"{cell.tool.name} ({areas}); {len(step.excluded_rows)} of the plan's {n} contact points left out "
                  "(report.json accessibility)", file=progress.stream)
    return (planned if step.toolpath is planned.toolpath else replace(planned, toolpath=step.toolpath)), step
