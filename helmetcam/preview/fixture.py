"""A small, exactly known output folder for the preview and report tests (and quick demos).

``make_output(OUT)`` writes what ``helmetcam run`` would, for a 100 mm hemisphere placed in
front of a robot: the raw scan (beside OUT), cloud_repaired.ply, hole_fill.ply, removed.ply,
surface.ply, toolpath.csv (three passes on circles of latitude, step ``step_mm`` and line width
``line_width_mm`` exactly, with lifted transitions between them), trajectory.csv and report.json.

The robot is ``GantryRobot``: three prismatic axes (x, y, z) and a Z-Y-X wrist, so its inverse
kinematics is exact and the animated TCP must lie on the tool path.  Its URDF is written beside
OUT; ``robot_loader(name)`` returns it for ``draw_scene(..., robot_loader=...)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io import MM, atomic_write_bytes, atomic_write_text, json_text, ply_bytes, toolpath_csv_text
from ..types import CONTACT, TRANSITION, ToolPath

RADIUS_M = 0.1
T_BASE_SCAN = np.array([[0, -1, 0, 0.9], [1, 0, 0, 0.1], [0, 0, 1, 0.4], [0, 0, 0, 1.0]])
T_FLANGE_TCP = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.12], [0, 0, 0, 1.0]])

_URDF = """<?xml version="1.0"?>
<robot name="gantry">
  <link name="base_link"><visual><origin xyz="0 0 0.05"/><geometry><box size="0.3 0.3 0.1"/></geometry>
    <material name="dark"><color rgba="0.2 0.2 0.2 1"/></material></visual></link>
  <link name="carriage_x"><visual><origin xyz="0 0 0.02"/><geometry><box size="0.12 0.3 0.04"/></geometry>
    <material name="orange"><color rgba="0.96 0.47 0 1"/></material></visual></link>
  <link name="carriage_y"><visual><geometry><box size="0.1 0.1 0.06"/></geometry>
    <material name="orange"/></visual></link>
  <link name="ram"><visual><origin xyz="0 0 0.25"/><geometry><cylinder radius="0.03" length="0.5"/></geometry>
    <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material></visual></link>
  <link name="wrist_z"><visual><geometry><sphere radius="0.035"/></geometry><material name="orange"/></visual></link>
  <link name="wrist_y"><visual><geometry><sphere radius="0.03"/></geometry><material name="grey"/></visual></link>
  <link name="tool0"><visual><origin xyz="0 0 -0.02"/><geometry><cylinder radius="0.025" length="0.04"/></geometry>
    <material name="dark"/></visual></link>
  <joint name="x" type="prismatic"><parent link="base_link"/><child link="carriage_x"/><axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="100" velocity="0.5"/></joint>
  <joint name="y" type="prismatic"><parent link="carriage_x"/><child link="carriage_y"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="100" velocity="0.5"/></joint>
  <joint name="z" type="prismatic"><parent link="carriage_y"/><child link="ram"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="100" velocity="0.5"/></joint>
  <joint name="rz" type="revolute"><parent link="ram"/><child link="wrist_z"/><axis xyz="0 0 1"/>
    <limit lower="-6.3" upper="6.3" effort="10" velocity="3"/></joint>
  <joint name="ry" type="revolute"><parent link="wrist_z"/><child link="wrist_y"/><axis xyz="0 1 0"/>
    <limit lower="-3.2" upper="3.2" effort="10" velocity="3"/></joint>
  <joint name="rx" type="revolute"><parent link="wrist_y"/><child link="tool0"/><axis xyz="1 0 0"/>
    <limit lower="-3.2" upper="3.2" effort="10" velocity="3"/></joint>
</robot>
"""


@dataclass
class GantryRobot:
    """The fixture robot: q = (x, y, z) metres then (rz, ry, rx) radians; T_base_flange = T(p) Rz Ry Rx."""

    name: str
    urdf_path: Path
    joint_names: tuple
    pin_model: object
    q_min_rad: np.ndarray
    q_max_rad: np.ndarray
    qd_max_rad_s: np.ndarray
    qdd_max_rad_s2: np.ndarray

    def fk(self, q_rad) -> np.ndarray:
        """(N, 6) or (6,) joints -> (N, 4, 4) T_base_flange (as ``RobotModel.fk``)."""
        from scipy.spatial.transform import Rotation
        q = np.atleast_2d(np.asarray(q_rad, np.float64))
        T = np.tile(np.eye(4), (len(q), 1, 1))
        T[:, :3, :3] = Rotation.from_euler("ZYX", q[:, 3:6]).as_matrix()
        T[:, :3, 3] = q[:, :3]
        return T


_TOML = """# fixture gantry for the preview tests (helmetcam.preview.fixture)
name = "gantry"
brand = "test"
model = "gantry"
controller = "none"
default_post = ""
urdf = "robot.urdf"
base_frame = "base_link"
flange_frame = "tool0"

[joints]
names = ["x", "y", "z", "rz", "ry", "rx"]

[ik]
kind = "numeric"
"""


def write_robot(folder) -> Path:
    """Write ``folder/gantry/robot.urdf`` and ``robot.toml`` (a robot folder for HELMETCAM_ROBOTS)."""
    p = Path(folder) / "gantry" / "robot.urdf"
    atomic_write_text(p, _URDF)
    atomic_write_text(p.parent / "robot.toml", _TOML)
    return p


def load_gantry(urdf_path) -> GantryRobot:
    import pinocchio as pin
    model = pin.buildModelFromUrdf(str(urdf_path))
    return GantryRobot("gantry", Path(urdf_path), tuple(model.names[1:]), model,
                       np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit),
                       np.array([0.5, 0.5, 0.5, 3, 3, 3.0]), np.array([2, 2, 2, 10, 10, 10.0]))


def gantry_ik(T_base_tcp: np.ndarray, T_flange_tcp: np.ndarray) -> np.ndarray:
    """(N, 6) joint values of the gantry for (N, 4, 4) TCP poses."""
    from scipy.spatial.transform import Rotation
    T_f = T_base_tcp @ np.linalg.inv(T_flange_tcp)
    ang = Rotation.from_matrix(T_f[:, :3, :3]).as_euler("ZYX")
    return np.concatenate([T_f[:, :3, 3], np.unwrap(ang, axis=0)], axis=1)


def sphere_point(theta, phi, r=RADIUS_M):
    """Points (…, 3) and outward normals of the hemisphere (polar angle theta, azimuth phi)."""
    theta, phi = np.broadcast_arrays(np.asarray(theta, float), np.asarray(phi, float))
    n = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)
    return r * n, n


def fixture_toolpath(step_mm: float = 2.0, line_width_mm: float = 5.0, n_passes: int = 3,
                     lift_mm: float = 5.0) -> ToolPath:
    """Passes on circles of latitude of the hemisphere (scan frame), chord step and chord spacing exact."""
    R = RADIUS_M
    d_theta = 2 * np.arcsin(line_width_mm * MM / 2 / R)
    pos, nor, feed, pas, kind = [], [], [], [], []
    prev_end = None
    for p in range(n_passes):
        theta = np.radians(35) + p * d_theta
        r = R * np.sin(theta)
        d_phi = 2 * np.arcsin(step_mm * MM / 2 / r)
        n_pts = int(np.radians(100) / d_phi) + 1
        phi = np.radians(-190) + d_phi * np.arange(n_pts)  # faces the preview camera
        if p % 2:
            phi = phi[::-1]
        x, n = sphere_point(theta, phi)
        f = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], axis=1) * (1 if p % 2 == 0 else -1)
        if prev_end is not None:  # transition: lift, move over, lower
            a, b = prev_end, (x[0], n[0])
            for s, (q, qn) in enumerate([(a[0] + lift_mm * MM * a[1], a[1]),
                                         ((a[0] + b[0]) / 2 + lift_mm * MM * (a[1] + b[1]) / 2, (a[1] + b[1]) / 2),
                                         (b[0] + lift_mm * MM * b[1], b[1])]):
                qn = qn / np.linalg.norm(qn)
                pos.append(q)
                nor.append(qn)
                feed.append(f[0] - np.dot(f[0], qn) * qn)
                pas.append(p)
                kind.append(TRANSITION)
        pos.extend(x)
        nor.extend(n)
        feed.extend(f)
        pas.extend([p] * len(x))
        kind.extend([CONTACT] * len(x))
        prev_end = (x[-1], n[-1])
    feed = np.array(feed)
    feed /= np.linalg.norm(feed, axis=1, keepdims=True)
    return ToolPath(np.array(pos), np.array(nor), feed, np.array(pas), np.array(kind), 0.02)


def _trajectory_text(tp: ToolPath, q: np.ndarray, feed_mps: float = 0.02) -> str:
    seg = np.linalg.norm(np.diff(tp.positions_m, axis=0), axis=1)
    speed = np.where((tp.kind[1:] == CONTACT) & (tp.kind[:-1] == CONTACT), feed_mps, 0.05)
    t = np.r_[0.0, np.cumsum(seg / speed)]
    idx = tp.index_in_pass()
    kinds = ("contact", "transition")
    lines = [",".join(["t_s", "pass", "index", "kind"] + [f"q{j + 1}_rad" for j in range(q.shape[1])])]
    for i in range(len(tp)):
        lines.append(f"{t[i]:.6f},{tp.pass_index[i]},{idx[i]},{kinds[tp.kind[i]]}," + ",".join(f"{v:.9f}" for v in q[i]))
    return "\n".join(lines) + "\n"


def make_output(out_dir, with_robot: bool = True, seed: int = 0, n_raw: int = 4000,
                line_width_mm: float = 5.0, step_mm: float = 2.0) -> Path:
    """Write the fixture output folder ``out_dir`` (and ``raw_scan.ply`` + ``gantry/`` beside it)."""
    from ..shapes import true_surface
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    # raw scan: hemisphere + a ring of table points + two marker discs, mm
    th = np.arccos(rng.random(n_raw))
    ph = rng.uniform(-np.pi, np.pi, n_raw)
    part, part_n = sphere_point(th, ph)
    rr = RADIUS_M * (1.1 + 0.3 * rng.random(600))
    pa = rng.uniform(-np.pi, np.pi, 600)
    table = np.stack([rr * np.cos(pa), rr * np.sin(pa), np.full(600, -0.002)], axis=1)
    raw = np.concatenate([part, table])
    atomic_write_bytes(out.parent / f"{out.name}_raw_scan.ply", ply_bytes(raw, single=True))
    # repaired cloud, removed points, hole fill (points 0.02 mm outside the sphere)
    hole = (th > np.radians(60)) & (th < np.radians(70)) & (np.abs(ph - 2.0) < 0.15)
    keep = ~hole
    th_h, ph_h = np.meshgrid(np.radians(np.linspace(60.5, 69.5, 10)), np.linspace(1.87, 2.13, 10))
    fill, fill_n = sphere_point(th_h.ravel(), ph_h.ravel(), RADIUS_M + 0.02 * MM)
    atomic_write_bytes(out / "cloud_repaired.ply",
                       ply_bytes(np.concatenate([part[keep], fill]), np.concatenate([part_n[keep], fill_n])))
    atomic_write_bytes(out / "hole_fill.ply", ply_bytes(fill, fill_n))
    removed = np.concatenate([part[hole], table])
    colors = np.tile(np.array([200, 30, 30], np.uint8), (len(removed), 1))
    colors[: int(hole.sum())] = [255, 110, 90]
    atomic_write_bytes(out / "removed.ply", ply_bytes(removed, colors=colors))
    # surface
    v, f = true_surface("hemisphere").mesh(30, 90)
    atomic_write_bytes(out / "surface.ply", ply_bytes(v, v / np.linalg.norm(v, axis=1, keepdims=True), faces=f))
    tp = fixture_toolpath(step_mm, line_width_mm)
    atomic_write_text(out / "toolpath.csv", toolpath_csv_text(tp))
    report = {
        "version": "fixture", "units": "mm",
        "input": {"path": str(out.parent / f"{out.name}_raw_scan.ply"), "units": "mm", "source": "points",
                  "n_points": len(raw)},
        "repair": {"n_removed": len(removed), "n_filled": len(fill), "holes": 1},
        "plan": {"step_mm": step_mm, "line_width_mm": line_width_mm, "passes": tp.n_passes,
                 "contact_points": int(tp.is_contact.sum())},
        "stages": {"load": 0.05, "repair": 1.2, "surface": 0.4, "plan": 0.8, "robot": 0.6, "total": 3.1},
    }
    if with_robot:
        urdf = write_robot(out.parent)
        tpb = tp.transformed(T_BASE_SCAN, "base")
        T_tcp = np.tile(np.eye(4), (len(tp), 1, 1))
        T_tcp[:, :3, :3] = tpb.tool_rotations()
        T_tcp[:, :3, 3] = tpb.positions_m
        q = gantry_ik(T_tcp, T_FLANGE_TCP)
        atomic_write_text(out / "trajectory.csv", _trajectory_text(tp, q))
        report["cell"] = {"robot": "gantry", "T_base_scan": T_BASE_SCAN.tolist(), "T_flange_tcp": T_FLANGE_TCP.tolist(),
                          "tool_disc_diameter_m": 0.04,
                          "urdf": str(urdf)}
        report["feasibility"] = {"feasible": True, "n_failures": 0}
        report["timing"] = {"cycle_time_s": float(_trajectory_text(tp, q).splitlines()[-1].split(",")[0])}
        from ..io import read_surface_ply, read_trajectory_csv
        from ..removal import RemovalOptions, compute
        from ..removal.run import write_removal_ply
        surf = read_surface_ply(out / "surface.ply")
        res = compute(surf, tp, RemovalOptions(), line_width_mm * MM, t_s=read_trajectory_csv(out / "trajectory.csv").t_s)
        write_removal_ply(out / "removal.ply", surf, res)
        report["removal"] = res.summary
    atomic_write_text(out / "report.json", json_text(report))
    return out


def robot_loader(out_dir):
    """A ``robot_loader`` for draw_scene that loads the fixture gantry written beside ``out_dir``."""
    urdf = Path(out_dir).parent / "gantry" / "robot.urdf"

    def load(name):
        return load_gantry(urdf)

    return load
