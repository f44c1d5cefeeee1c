"""Collision checks of the robot (and the grinder body) with the part and the table (coal via pinocchio).

Shapes: the URDF's collision cylinders/boxes for the robot links; the grinder as two cylinders on
the flange (motor along the flange axis, the head towards the disc, ending ``body_clearance``
behind the contact face; the disc itself touches the part by design and is not checked); the part
as the convex hull of the contact points (a helmet shell is convex from outside and the robot
never reaches inside it); the table as a box under the part.  A pair collides when the shapes come
closer than ``collision_margin_m``.  Self-collision of the arm is not checked (the joint limits
keep the simple shapes of these arms apart).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SKIP_TABLE = 2       # the first links (base, axis 1) stand beside the table, not above it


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


def build_scene(robot, cell, part_points_base: np.ndarray, table_top_z_m: float) -> CollisionScene:
    """The coal scene in the robot base frame.  part_points_base: (M, 3) contact points, metres."""
    import coal
    import pinocchio as pin
    from scipy.spatial import ConvexHull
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
    if len(part_points_base) > 3000:
        part_points_base = part_points_base[np.linspace(0, len(part_points_base) - 1, 3000).astype(int)]
    hull = ConvexHull(part_points_base)
    verts = part_points_base[hull.vertices]
    remap = -np.ones(len(part_points_base), int)
    remap[hull.vertices] = np.arange(len(hull.vertices))
    tris = remap[hull.simplices]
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
    return CollisionScene(model, model.createData(), gm, gd, names, table_top_z_m, part_id=part, table_id=table,
                          table_size=np.asarray(size))


def check(scene: CollisionScene, q: np.ndarray, max_hits: int = 300) -> list[tuple[int, str]]:
    """Rows of q (N, J) in collision: list of (row, "link vs part|table"), at most ``max_hits``."""
    import pinocchio as pin
    out = []
    for i, qi in enumerate(np.atleast_2d(q)):
        if len(out) >= max_hits:
            break
        if pin.computeCollisions(scene.model, scene.data, scene.geom_model, scene.geom_data, qi, False):
            for k, res in enumerate(scene.geom_data.collisionResults):
                if res.isCollision():
                    a, b = scene.pair_names[k]
                    out.append((i, f"collision {a} vs {b}"))
                    break
    return out


def rows_to_check(q: np.ndarray, max_step_rad: float = 0.04, max_inserted: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Configurations to check along the joint path, so that no joint moves more than
    ``max_step_rad`` between two checked configurations (a link point at 1.5 m then moves at most
    ~45 mm... in practice the rows are 2 mm apart and most rows are skipped): rows are taken
    greedily, interpolated points added inside large steps.
    Returns (q_check (M, J), row (M,) the row each belongs to)."""
    keep_q, keep_r = [q[0]], [0]
    last = q[0]
    for i in range(1, len(q)):
        d = np.abs(q[i] - last).max()
        if d < max_step_rad and i < len(q) - 1:
            continue
        prev = q[i - 1]
        dj = np.abs(q[i] - prev).max()
        m = min(int(np.ceil(dj / max_step_rad)), max_inserted)
        if m > 1:                               # a big single step: interpolate inside it
            for f in np.arange(1, m) / m:
                keep_q.append(prev + f * (q[i] - prev))
                keep_r.append(i)
        keep_q.append(q[i])
        keep_r.append(i)
        last = q[i]
    return np.array(keep_q), np.array(keep_r)
