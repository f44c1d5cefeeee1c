"""Automatic placement of the part in front of the robot.

The part frame is taken from the tool path itself: origin at the centre of the contact points'
bounding box, z along the mean outward normal (the dome's axis for a helmet), x along the
longest horizontal extent.  A placement is (x forward, z height, tilt of the dome axis towards
the robot, yaw about the dome axis); ``T_base_scan = T_base_part(placement) @ T_part_scan``.
A small grid of placements is scored on a subsample of the path (feasible fraction, then mean
node cost, i.e. distance from limits and singularities); the best is solved in full.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEG = np.pi / 180
FLOOR_GAP_M = 0.02      # least height of the table top above the robot base plane (floor-mounted robot)


@dataclass(frozen=True)
class PartFrame:
    T_part_scan: np.ndarray     # (4, 4)
    half_extent_m: np.ndarray   # (3,) half sizes along the part axes


def part_frame(toolpath) -> PartFrame:
    P = np.asarray(toolpath.positions_m)[np.asarray(toolpath.kind) == 0]
    Nn = np.asarray(toolpath.normals)[np.asarray(toolpath.kind) == 0]
    if len(P) == 0:
        P, Nn = np.asarray(toolpath.positions_m), np.asarray(toolpath.normals)
    z = Nn.mean(axis=0)
    z = z / np.linalg.norm(z) if np.linalg.norm(z) > 1e-6 else np.array([0, 0, 1.0])
    Q = P - P.mean(axis=0)
    Q -= np.outer(Q @ z, z)
    w, V = np.linalg.eigh(Q.T @ Q)
    x = V[:, -1] - (V[:, -1] @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_sp = np.stack([x, y, z], axis=1)          # columns: part axes in the scan frame
    loc = P @ R_sp
    c_loc = 0.5 * (loc.min(axis=0) + loc.max(axis=0))
    c_loc[2] = loc[:, 2].min()                  # origin on the rim plane
    T_sp = np.eye(4)
    T_sp[:3, :3] = R_sp
    T_sp[:3, 3] = R_sp @ c_loc
    T_ps = np.linalg.inv(T_sp)
    return PartFrame(T_ps, 0.5 * (loc.max(axis=0) - loc.min(axis=0)))


def T_base_part(x_m: float, z_m: float, tilt_rad: float, yaw_rad: float = 0.0, y_m: float = 0.0) -> np.ndarray:
    """Part pose: dome axis tilted by ``tilt_rad`` from vertical towards the robot (-x of the base)."""
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ct, st = np.cos(-tilt_rad), np.sin(-tilt_rad)
    Ry = np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])   # tilt about y: +z leans to -x
    T = np.eye(4)
    T[:3, :3] = Ry @ Rz
    T[:3, 3] = [x_m, y_m, z_m]
    return T


def reach_m(robot) -> tuple[float, float]:
    """(horizontal reach of the flange from axis 1, shoulder height) estimated by sampling FK."""
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.q_min_rad, robot.q_max_rad, (3000, robot.n_joints))
    p = robot.fk(q)[:, :3, 3]
    r = np.hypot(p[:, 0], p[:, 1])
    top = p[np.argmax(r), 2]
    return float(np.percentile(r, 99.5)), float(top)


def placement_grid(robot, pf: PartFrame):
    """Candidate (x, z, tilt, yaw) placements in front of the robot (metres, radians)."""
    R, h = reach_m(robot)
    out = []
    for tilt in np.deg2rad([90, 60, 30, 0]):
        for fx in (0.45, 0.55, 0.65):
            for dz in (-0.35, -0.15, 0.05, 0.25):
                out.append((fx * R, h + dz, float(tilt), 0.0))
    return out


def _subsample(toolpath, n_target: int = 600) -> np.ndarray:
    """Row indices: every m-th row plus the first and last row of every pass."""
    n = len(toolpath)
    m = max(1, n // n_target)
    pi = np.asarray(toolpath.pass_index)
    rows = np.arange(0, n, m)
    if toolpath.n_passes <= n_target // 4:          # few long passes: keep their ends too
        ends = np.r_[0, np.flatnonzero(np.diff(pi)) + 1]
        rows = np.r_[rows, ends, ends[1:] - 1, n - 1]
    return np.unique(np.r_[rows, n - 1])


def auto_place(robot, cell, toolpath, R_ref, progress=None) -> list[tuple[np.ndarray, dict]]:
    """Ranked placements [(T_base_scan, info), ...], best first, from a grid search on a subsample.

    Scoring uses stricter limits than the final check (joint margin +5 deg, singularity +5 deg,
    collision margin +5 mm) so the chosen placement is feasible with margin.  A placement is
    ranked by (points without any feasible posture, collisions of the chosen postures plus rows
    where a joint winds past its range, no branch-consistent chain, dynamic-programme cost).
    Without a given table height, a placement whose table (``table_clearance_m`` under the part)
    would lie below the robot's base plane (a floor-mounted robot) is raised until it does not.
    """
    from dataclasses import replace
    from . import collision as CO
    from . import feasibility as F
    from ..types import ToolPath
    pf = part_frame(toolpath)
    rows = _subsample(toolpath, 400)
    gam, circ = cell.tool_angles_rad()
    if len(gam) > 6:                          # coarser tool angles for the search
        gam = gam[::int(np.ceil(len(gam) / 6))]
    sub = ToolPath(toolpath.positions_m[rows], toolpath.normals[rows], toolpath.feeds[rows],
                   toolpath.pass_index[rows], toolpath.kind[rows], toolpath.feed_mps)
    Rs = R_ref[rows]
    strict = replace(cell, joint_margin_rad=cell.joint_margin_rad + 5 * DEG,
                     wrist_singularity_rad=cell.wrist_singularity_rad + 5 * DEG,
                     elbow_singularity_rad=cell.elbow_singularity_rad + 5 * DEG,
                     shoulder_singularity_m=cell.shoulder_singularity_m + 0.05,
                     collision_margin_m=cell.collision_margin_m + 0.005)
    contact = np.asarray(sub.kind) == 0
    scene, T_built = None, None
    cm = np.asarray(toolpath.kind) == 0
    if not cm.any():
        cm = np.ones(len(cm), bool)
    part = F.PartProximity(toolpath.positions_m[cm][::4], toolpath.normals[cm][::4])
    scored = []
    grid = placement_grid(robot, pf)
    seen = set()
    for (x, z, tilt, yaw) in grid:
        T = T_base_part(x, z, tilt, yaw) @ pf.T_part_scan
        low = float((toolpath.positions_m @ T[:3, :3].T + T[:3, 3])[:, 2].min())
        raised = 0.0
        if cell.table_top_z_m is None and low - cell.table_clearance_m < FLOOR_GAP_M:
            # a floor-mounted robot: the table under the part cannot be below the base plane, so
            # the part is raised until it is (same x, tilt, yaw); duplicates are skipped
            raised = FLOOR_GAP_M - (low - cell.table_clearance_m)
            z += raised
            T = T_base_part(x, z, tilt, yaw) @ pf.T_part_scan
        key = (round(x, 4), round(z, 4), round(tilt, 4), round(yaw, 4))
        if key in seen:
            continue
        seen.add(key)
        cand = F.candidates(robot, sub, strict, T, gammas=gam, circular=circ, R_ref=Rs, part=part)
        n_bad = int((~np.isfinite(cand.node_cost).any(axis=(1, 2))).sum())
        n_coll, chain_fail, cost = len(rows), 1, np.inf
        if n_bad == 0:
            ch, fail = F.choose(robot, cand, np.asarray(sub.pass_index))
            if ch is not None:
                chain_fail, cost = 0, ch.cost
                m = strict.joint_margin_rad
                q = F.unwind(robot, cand.q[np.arange(len(rows)), ch.k, ch.b], np.asarray(sub.pass_index), m)
                n_wind = int(((q < robot.q_min_rad + m) | (q > robot.q_max_rad - m)).any(axis=1).sum())
                P = sub.positions_m @ T[:3, :3].T + T[:3, 3]
                table_z = (cell.table_top_z_m if cell.table_top_z_m is not None
                           else P[contact, 2].min() - cell.table_clearance_m)
                if scene is None:
                    scene = CO.build_scene(robot, strict, toolpath.positions_m[cm] @ T[:3, :3].T + T[:3, 3],
                                           toolpath.normals[cm] @ T[:3, :3].T, table_z)
                    T_built = T
                scene.move(T, T_built, table_z, 0.5 * (P[:, :2].min(axis=0) + P[:, :2].max(axis=0)))
                n_coll = min(len(CO.colliding(scene, q)), 300) + n_wind   # as len(check): no pair names
        info = {"automatic": True, "x_m": x, "z_m": z, "tilt_deg": float(np.rad2deg(tilt)),
                "yaw_deg": float(np.rad2deg(yaw)), "unreachable_points": n_bad, "collisions": n_coll,
                "chain_feasible": not chain_fail, "score": float(cost),
                "search": f"{len(grid)} placements on {len(rows)} of {len(toolpath)} rows"}
        info["raised_above_floor_m"] = raised
        scored.append(((n_bad, n_coll, chain_fail, cost), T, info))
    scored.sort(key=lambda s: s[0])
    return [(T, info) for _, T, info in scored]
