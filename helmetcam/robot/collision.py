"""Collision checks of the robot (and the grinder body) with the part and the table (coal via pinocchio).

Shapes: the URDF's collision cylinders/boxes for the robot links; the grinder as two cylinders on
the flange (motor along the flange axis, the head towards the disc, ending ``body_clearance``
behind the contact face; the disc itself touches the part by design and is not checked); the part
as its real surface, a thin shell triangulated from the contact points (``part_shell``: the
opening of a helmet stays open, so a grinder outside the rim is not flagged for the cavity, while
any link crossing the shell is); the table as a box under the part.  A pair collides when the
shapes come closer than ``collision_margin_m``.  Self-collision of the arm is not checked (the joint limits
keep the simple shapes of these arms apart).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SKIP_TABLE = 2       # the first links (base, axis 1) stand beside the table, not above it
MAX_EDGE_M = 0.02    # longest triangle edge of the part shell (4x the pass spacing of 5 mm);
                     # wider gaps (missing passes, around the outline) are left open


@dataclass
class CollisionScene:
    model: object
    data: object
    geom_model: object
    geom_data: object
    pair_names: list
    table_top_z_m: float
    part_id: int = -1
    table_id: int = -1
    T_base_part0: np.ndarray = None     # pose the part hull was built in
    table_size: np.ndarray = None
    _pool: object = None                # pinocchio GeometryPool for batched checks (``pool``)
    pre: object = None                  # spheres.SpherePreTest (None: every configuration goes to coal)

    def move(self, T_base_scan_new: np.ndarray, T_base_scan_built: np.ndarray, table_top_z_m: float,
             part_centre_xy: np.ndarray) -> None:
        """Re-place the part (rigidly, from the pose it was built in) and the table."""
        import pinocchio as pin
        M = T_base_scan_new @ np.linalg.inv(T_base_scan_built)
        self.geom_model.geometryObjects[self.part_id].placement = pin.SE3(M[:3, :3].copy(), M[:3, 3].copy())
        th = self.table_size[2]
        c = np.r_[part_centre_xy, table_top_z_m - th / 2]
        self.geom_model.geometryObjects[self.table_id].placement = pin.SE3(np.eye(3), c)
        self.table_top_z_m = table_top_z_m
        if self._pool is not None:
            self._pool.sync(self.geom_model, pin.StdVec_Index([self.part_id, self.table_id]))

    def pool(self, threads: int):
        """Copies of the scene for ``threads`` threads (pinocchio GeometryPool), made once and
        kept in step with ``move``; the collision margin as in ``geom_data``."""
        import pinocchio as pin
        if self._pool is None or self._pool.size() < threads:
            self._pool = pin.GeometryPool(self.model, self.geom_model, threads)
            for gd in self._pool.getGeometryDatas():
                for req, ref in zip(gd.collisionRequests, self.geom_data.collisionRequests):
                    req.security_margin = ref.security_margin
        return self._pool


def _cyl_between(a, b):
    """Placement (4x4) and length of a z-axis cylinder from point a to point b (flange frame)."""
    d = np.asarray(b, float) - np.asarray(a, float)
    L = float(np.linalg.norm(d))
    z = d / L
    x = np.cross([0, 1.0, 0], z) if abs(z[1]) < 0.9 else np.cross([1.0, 0, 0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = 0.5 * (np.asarray(a, float) + np.asarray(b, float))
    return T, L


def tool_segments(tool) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Grinder body as cylinders (start, end, radius) in the flange frame."""
    T = tool.T_flange_tcp
    tcp, z = T[:3, 3], T[:3, 2]
    end = tcp - (tool.body_clearance_m + 0.01) * z
    elbow = np.array([0.0, 0.0, end[2]])
    segs = []
    if np.linalg.norm(elbow) > 1e-3:
        segs.append((np.zeros(3), elbow, tool.body_radius_m))
    if np.linalg.norm(end - elbow) > 1e-3:
        segs.append((elbow, end, 0.6 * tool.body_radius_m))
    return segs


def part_shell(points: np.ndarray, normals: np.ndarray, max_edge_m: float = MAX_EDGE_M) -> tuple[np.ndarray, np.ndarray]:
    """The part surface as triangles through its contact points: (vertices (V, 3) m, triangles (T, 3) int).

    points, normals: (M, 3) contact points and outward unit normals (any frame).  The points are
    seen from a centre c on the axis a of the shell (a = mean normal, the dome axis; c at the
    level of the lowest point along a, i.e. in the opening's plane): a dome is star-shaped from
    there, so the convex hull of the directions (p - c)/|p - c| (plus the pole -a, which closes
    the opening and is dropped) is a spherical Delaunay triangulation of the shell.  Triangles
    with an edge over ``max_edge_m`` (gaps between passes, the outline) or whose normal differs
    from their vertices' normals by more than 60 deg (a fold where the shell is not star-shaped
    from c) are left out.
    """
    from scipy.spatial import ConvexHull
    P = np.asarray(points, np.float64)
    Nn = np.asarray(normals, np.float64)
    a = Nn.mean(axis=0)
    a = a / np.linalg.norm(a) if np.linalg.norm(a) > 1e-9 else np.array([0.0, 0.0, 1.0])
    m = P.mean(axis=0)
    c = m + (float((P @ a).min()) - m @ a) * a
    U = P - c
    U /= np.maximum(np.linalg.norm(U, axis=1), 1e-12)[:, None]
    tri = ConvexHull(np.vstack([U, -a]), qhull_options="Qt").simplices
    tri = tri[(tri < len(P)).all(axis=1)]
    A, B, C = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
    edge = np.maximum.reduce([np.linalg.norm(A - B, axis=1), np.linalg.norm(B - C, axis=1),
                              np.linalg.norm(C - A, axis=1)])
    nt = np.cross(B - A, C - A)
    nv = Nn[tri].sum(axis=1)
    cos = np.abs(np.sum(nt * nv, axis=1)) / np.maximum(np.linalg.norm(nt, axis=1) * np.linalg.norm(nv, axis=1), 1e-30)
    tri = tri[(edge <= max_edge_m) & (cos >= 0.5)]
    used = np.unique(tri)
    remap = np.full(len(P), -1, np.int64)
    remap[used] = np.arange(len(used))
    return P[used], remap[tri]


def build_scene(robot, cell, part_points_base: np.ndarray, part_normals_base: np.ndarray,
                table_top_z_m: float) -> CollisionScene:
    """The coal scene in the robot base frame.  part_points_base, part_normals_base: (M, 3) contact
    points (metres) and their outward normals."""
    import coal
    import pinocchio as pin
    model = robot.pin_model
    gm = pin.buildGeomFromUrdf(model, str(robot.urdf_path), pin.GeometryType.COLLISION)
    fid = robot.flange_frame_id
    fr = model.frames[fid]
    robot_ids = list(range(len(gm.geometryObjects)))
    table_ids = [i for i, g in enumerate(gm.geometryObjects) if g.parentJoint >= SKIP_TABLE]
    for k, (a, b, rad) in enumerate(tool_segments(cell.tool)):
        Tl, L = _cyl_between(a, b)
        place = fr.placement * pin.SE3(Tl[:3, :3], Tl[:3, 3])
        go = pin.GeometryObject(f"tool_{k}", fr.parentJoint, fid, place, coal.Cylinder(rad, L))
        i = gm.addGeometryObject(go)
        robot_ids.append(i)
        table_ids.append(i)
    verts, tris = part_shell(part_points_base, part_normals_base)
    mesh = coal.BVHModelOBBRSS()
    mesh.beginModel(len(tris), len(verts))
    mesh.addVertices(np.ascontiguousarray(verts, np.float64))
    mesh.addTriangles(np.ascontiguousarray(tris, np.int64))
    mesh.endModel()
    part = gm.addGeometryObject(pin.GeometryObject("part", 0, 0, pin.SE3.Identity(), mesh))
    lo, hi = part_points_base.min(axis=0), part_points_base.max(axis=0)
    th = 0.05
    size = np.r_[hi[:2] - lo[:2] + 0.3, th]
    centre = np.r_[0.5 * (lo[:2] + hi[:2]), table_top_z_m - th / 2]
    table = gm.addGeometryObject(pin.GeometryObject("table", 0, 0, pin.SE3(np.eye(3), centre), coal.Box(*size)))
    names = []
    for i in robot_ids:
        gm.addCollisionPair(pin.CollisionPair(i, part))
        names.append((gm.geometryObjects[i].name, "part"))
    for i in table_ids:
        gm.addCollisionPair(pin.CollisionPair(i, table))
        names.append((gm.geometryObjects[i].name, "table"))
    gd = pin.GeometryData(gm)
    for req in gd.collisionRequests:
        req.security_margin = cell.collision_margin_m
    from .spheres import pre_test
    pre = pre_test(model, gm, robot_ids, table_ids, verts, tris, cell.collision_margin_m)
    return CollisionScene(model, model.createData(), gm, gd, names, table_top_z_m, part_id=part, table_id=table,
                          table_size=np.asarray(size), pre=pre)


def check(scene: CollisionScene, q: np.ndarray, max_hits: int = 300) -> list[tuple[int, str]]:
    """Rows of q (N, J) in collision: list of (row, "link vs part|table"), at most ``max_hits``.
    The rows come from one batched check (``colliding``); the pair is named for those only."""
    import pinocchio as pin
    q = np.atleast_2d(q)
    out = []
    for i in colliding(scene, q)[:max_hits]:
        pin.computeCollisions(scene.model, scene.data, scene.geom_model, scene.geom_data, q[i], False)
        for k, res in enumerate(scene.geom_data.collisionResults):
            if res.isCollision():
                a, b = scene.pair_names[k]
                out.append((int(i), f"collision {a} vs {b}"))
                break
    return out


def colliding(scene: CollisionScene, q: np.ndarray) -> np.ndarray:
    """Indices of the rows of q (N, J) in collision with the part or the table (any pair).

    The sphere pre-test (``spheres``) decides most rows (no collision possible, or an inscribed
    sphere within the margin); the others go to one batched call (pinocchio's
    ``computeCollisionsInParallel`` on a pool of copies of the scene, one per thread; each row
    stops at its first collision)."""
    import os

    import pinocchio as pin
    q = np.atleast_2d(q)
    if len(q) == 0:
        return np.zeros(0, np.int64)
    idx = np.arange(len(q))
    if scene.pre is not None:
        part = scene.geom_model.geometryObjects[scene.part_id].placement.homogeneous
        table = scene.geom_model.geometryObjects[scene.table_id].placement.translation
        state = scene.pre.decide(q, part, np.asarray(table), 0.5 * scene.table_size)
        sure = np.flatnonzero(state == 2)
        idx = np.flatnonzero(state == 1)
        if len(idx) == 0:
            return sure.astype(np.int64)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    threads = max(1, min(4, cores))
    hit = pin.computeCollisionsInParallel(threads, scene.pool(threads), np.asfortranarray(q[idx].T, dtype=np.float64),
                                          True)
    if scene.pre is not None:
        return np.sort(np.r_[sure, idx[np.asarray(hit, bool)]]).astype(np.int64)
    return idx[np.asarray(hit, bool)].astype(np.int64)


def rows_to_check(q: np.ndarray, max_step_rad: float = 0.04, max_inserted: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Configurations to check along the joint path, so that no joint moves more than
    ``max_step_rad`` between two checked configurations (a link point at 1.5 m then moves at most
    ~45 mm... in practice the rows are 2 mm apart and most rows are skipped): rows are taken
    greedily, interpolated points added inside large steps.
    Returns (q_check (M, J), row (M,) the row each belongs to)."""
    from .spherekernel import rows_to_check_kernel
    return rows_to_check_kernel(np.ascontiguousarray(q, np.float64), float(max_step_rad), int(max_inserted))
