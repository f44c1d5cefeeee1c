"""A conservative pre-test before the exact collision check: spheres around the robot, a distance
bound around the part.

Every collision shape of the robot (URDF cylinders and boxes, the grinder's cylinders) is covered
by a few spheres fixed in its joint frame (``cover``); the part shell gets a voxel grid holding a
lower bound of the distance to it (``PartBound``, from an exact Euclidean distance transform of
dense samples on its triangles); the table is its box.  A configuration whose spheres all stay
farther than their radius plus the collision margin from the part and the table cannot collide
(every bound errs on the safe side), so only the others go to coal (``collision.colliding``).
The joint frames of many configurations are computed at once (``ChainFK``, numpy).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SAMPLE_M = 0.002     # largest edge of the sub-triangles sampled on the part shell
VOXEL_M = 0.004      # grid step of the part's distance bound
SAFE_M = 1e-4       # both decisions keep this much on the safe side (rounding in coal and here)
PAD_M = 0.07         # grid margin around the part (outside it, the distance to the part's box counts)


class ChainFK:
    """Joint frames of a serial chain of revolute joints for many configurations (numpy).

    From a pinocchio model: for joint j, T_j = T_parent(j) @ M_j @ Rot(axis_j, q_j), M_j the
    joint's placement in its parent and axis_j read off the model.  ``ok`` is False when the
    model has other joint types (the pre-test is then skipped)."""

    def __init__(self, model):
        import pinocchio as pin
        self.ok = model.nq == model.nv == model.njoints - 1
        self.parent = [int(model.parents[j]) for j in range(model.njoints)]
        self.M = [model.jointPlacements[j].homogeneous for j in range(model.njoints)]
        self.axis = []
        if not self.ok:
            return
        d = model.createData()
        for j in range(1, model.njoints):
            q = pin.neutral(model)
            q[model.joints[j].idx_q] += 0.5
            pin.forwardKinematics(model, d, q)
            R = self.M[j][:3, :3].T @ d.liMi[j].rotation
            w = pin.log3(R)
            if abs(np.linalg.norm(w) - 0.5) > 1e-9 or not np.allclose(d.liMi[j].translation,
                                                                        self.M[j][:3, 3], atol=1e-12):
                self.ok = False          # not a plain revolute joint
                return
            self.axis.append(w / 0.5)
        self.parent_a = np.asarray(self.parent, np.int64)
        self.M_a = np.ascontiguousarray(self.M, np.float64)
        self.axis_a = np.ascontiguousarray(self.axis, np.float64)

    def frames(self, q: np.ndarray) -> np.ndarray:
        """(M, J) rad -> (M, J + 1, 4, 4) joint frames in the base frame (index 0: the base)."""
        m = len(q)
        out = np.empty((m, len(self.M), 4, 4))
        out[:, 0] = np.eye(4)
        for j in range(1, len(self.M)):
            a = self.axis[j - 1]
            K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
            th = q[:, j - 1]
            R = np.eye(3) + np.sin(th)[:, None, None] * K + (1 - np.cos(th))[:, None, None] * (K @ K)
            A = out[:, self.parent[j]] @ self.M[j]
            out[:, j, :3, :3] = A[:, :3, :3] @ R
            out[:, j, :3, 3] = A[:, :3, 3]
            out[:, j, 3] = (0, 0, 0, 1)
        return out


def _cylinder_spheres(r: float, h: float, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Spheres covering a cylinder of radius r, half length h along local ``axis``: pieces of at most
    2 r along the axis, each inside the sphere through its rims (radius sqrt(r^2 + (s/2)^2))."""
    n = max(1, int(np.ceil(h / max(r, 1e-6))))
    s = 2 * h / n
    c = np.zeros((n, 3))
    c[:, axis] = -h + s * (np.arange(n) + 0.5)
    return c, np.full(n, np.hypot(r, s / 2))


def _line(r: float, h: float, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Spheres of radius r with centres from -h to h along ``axis`` (at most r apart)."""
    z = np.zeros(1) if h <= 0 else np.linspace(-h, h, int(np.ceil(2 * h / r)) + 1)
    c = np.zeros((len(z), 3))
    c[:, axis] = z
    return c, np.full(len(z), r)


def inscribed(geometry) -> tuple[np.ndarray, np.ndarray]:
    """(centres (S, 3), radii (S,)) of spheres inside the coal shape, along its axis (sphere,
    cylinder, capsule, box; none for other shapes)."""
    import coal
    g = geometry
    if isinstance(g, coal.Sphere):
        return np.zeros((1, 3)), np.array([g.radius])
    if isinstance(g, coal.Cylinder):
        r = min(g.radius, g.halfLength)
        return _line(r, g.halfLength - r, 2)
    if isinstance(g, coal.Capsule):
        return _line(g.radius, g.halfLength, 2)
    if isinstance(g, coal.Box):
        half = np.asarray(g.halfSide, float)
        ax = int(np.argmax(half))
        r = float(half.min())
        return _line(r, float(half[ax]) - r, ax)
    return np.zeros((0, 3)), np.zeros(0)


def cover(geometry) -> tuple[np.ndarray, np.ndarray]:
    """(centres (S, 3) in the shape's frame, radii (S,)) of spheres whose union contains the coal
    shape (cylinder, capsule, sphere, box; anything else: its local bounding box)."""
    import coal
    g = geometry
    if isinstance(g, coal.Sphere):
        return np.zeros((1, 3)), np.array([g.radius])
    if isinstance(g, coal.Cylinder):
        return _cylinder_spheres(g.radius, g.halfLength, 2)
    if isinstance(g, coal.Capsule):
        return _cylinder_spheres(g.radius, g.halfLength + g.radius, 2)
    if isinstance(g, coal.Box):
        half = np.asarray(g.halfSide, float)
        centre = np.zeros(3)
    else:
        g.computeLocalAABB()
        lo, hi = np.asarray(g.aabb_local.min_), np.asarray(g.aabb_local.max_)
        half, centre = 0.5 * (hi - lo), 0.5 * (hi + lo)
    ax = int(np.argmax(half))
    rest = np.delete(half, ax)
    c, r = _cylinder_spheres(float(np.hypot(*rest)), float(half[ax]), ax)
    return c + centre, r


class PartBound:
    """Lower bound of the distance (m) from points to a triangle mesh.

    Samples on the triangles (sub-triangles of edge <= ``SAMPLE_M``: every mesh point lies within
    delta = SAMPLE_M / sqrt(3) of a sample) are put into voxels of ``VOXEL_M``; E(v) is the exact
    distance from voxel v's centre to the nearest occupied voxel's centre (scipy's EDT).  For x in
    voxel v: d(x) >= E(v) - |x - c_v| - h sqrt(3)/2 - delta.  Outside the grid: the distance to the
    samples' box minus delta."""

    def __init__(self, verts: np.ndarray, tris: np.ndarray):
        from scipy import ndimage
        S = sample_triangles(verts, tris, SAMPLE_M)
        self.delta = SAMPLE_M / np.sqrt(3)
        h = VOXEL_M
        self.lo_box, self.hi_box = S.min(axis=0), S.max(axis=0)
        self.origin = self.lo_box - PAD_M
        self.shape = np.ceil((self.hi_box + PAD_M - self.origin) / h).astype(int) + 1
        occ = np.ones(self.shape, bool)
        v = np.floor((S - self.origin) / h).astype(int)
        occ[v[:, 0], v[:, 1], v[:, 2]] = False
        self.E = ndimage.distance_transform_edt(occ, sampling=h).astype(np.float32)
        self.h = h

    def lower(self, x: np.ndarray) -> np.ndarray:
        """(M,) lower bounds of the distance from points x (M, 3) (the mesh's frame) to the mesh."""
        h = self.h
        v = np.floor((x - self.origin) / h).astype(np.int64)
        inside = ((v >= 0) & (v < self.shape)).all(axis=1)
        out = np.empty(len(x))
        out[~inside] = np.linalg.norm(np.maximum(np.maximum(self.lo_box - x[~inside], x[~inside] - self.hi_box), 0),
                                      axis=1) - self.delta
        vi = v[inside]
        c = self.origin + (vi + 0.5) * h
        out[inside] = (self.E[vi[:, 0], vi[:, 1], vi[:, 2]] - np.linalg.norm(x[inside] - c, axis=1)
                       - h * np.sqrt(3) / 2 - self.delta)
        return out


def sample_triangles(verts: np.ndarray, tris: np.ndarray, max_edge_m: float) -> np.ndarray:
    """(S, 3) points of a barycentric grid on every triangle, fine enough that the sub-triangles'
    edges are at most ``max_edge_m`` (the vertices included)."""
    A, B, C = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    e = np.maximum.reduce([np.linalg.norm(A - B, axis=1), np.linalg.norm(B - C, axis=1),
                           np.linalg.norm(C - A, axis=1)])
    n = np.maximum(1, np.ceil(e / max_edge_m)).astype(int)
    out = [verts]
    for k in np.unique(n):
        if k == 1:
            continue
        sel = n == k
        i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        m = (i + j) <= k
        u, w = i[m] / k, j[m] / k                      # barycentric weights of B and C
        a, b, c = A[sel], B[sel], C[sel]
        P = a[:, None] + u[None, :, None] * (b - a)[:, None] + w[None, :, None] * (c - a)[:, None]
        out.append(P.reshape(-1, 3))
    return np.concatenate(out)


@dataclass
class SpherePreTest:
    """The robot's spheres (per geometry object of the scene) and the part's distance bound."""

    fk: ChainFK
    joint: np.ndarray          # (S,) parent joint of each sphere
    centre: np.ndarray         # (S, 3) centre in the joint frame
    radius: np.ndarray         # (S,)
    vs_part: np.ndarray        # (S,) bool: its shape is checked against the part
    vs_table: np.ndarray       # (S,) bool: ... and against the table
    inner: tuple               # the same five arrays for the inscribed spheres
    part: PartBound
    margin_m: float

    def decide(self, q: np.ndarray, M_base_part: np.ndarray, table_centre: np.ndarray,
               table_half: np.ndarray) -> np.ndarray:
        """(M,) int8 for the configurations q (M, J): 0 cannot collide, 2 surely collides (an
        inscribed sphere within the margin), 1 undecided (for coal).

        M_base_part: (4, 4) pose of the part mesh's frame in the base frame (the scene's part
        placement); the table is the axis-aligned box (centre, half sizes) in the base frame."""
        from .spherekernel import may_collide
        out = np.zeros(len(q), np.int8)
        Rinv = np.ascontiguousarray(M_base_part[:3, :3].T)
        tinv = -Rinv @ M_base_part[:3, 3]
        fk, pb = self.fk, self.part
        may_collide(np.ascontiguousarray(q, np.float64), fk.parent_a, fk.M_a, fk.axis_a, self.joint, self.centre,
                    self.radius + self.margin_m + SAFE_M, self.vs_part, self.vs_table, self.inner[0], self.inner[1],
                    self.inner[2] + self.margin_m - SAFE_M, self.inner[3], self.inner[4], pb.E, pb.origin, pb.h,
                    pb.lo_box, pb.hi_box, pb.delta, Rinv, tinv, np.asarray(table_centre, np.float64),
                    np.asarray(table_half, np.float64), out)
        return out


def pre_test(model, geom_model, robot_ids, table_ids, verts, tris, margin_m: float) -> SpherePreTest | None:
    """The pre-test of a scene (None when the chain is not plain revolute joints)."""
    fk = ChainFK(model)
    if not fk.ok:
        return None
    def spheres(make):
        joint, centre, radius, vs_part, vs_table = [], [], [], [], []
        for i in robot_ids:
            go = geom_model.geometryObjects[i]
            c, r = make(go.geometry)
            P = go.placement.homogeneous
            centre.append(c @ P[:3, :3].T + P[:3, 3])
            radius.append(r)
            joint.append(np.full(len(r), int(go.parentJoint)))
            vs_part.append(np.ones(len(r), bool))
            vs_table.append(np.full(len(r), i in table_ids))
        return (np.concatenate(joint).astype(np.int64), np.ascontiguousarray(np.concatenate(centre)),
                np.concatenate(radius), np.concatenate(vs_part), np.concatenate(vs_table))
    outer = spheres(cover)
    return SpherePreTest(fk, *outer, spheres(inscribed), PartBound(verts, tris), margin_m)
