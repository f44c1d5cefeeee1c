"""The meshcat scene of a finished run: read an output folder, draw its layers, serve or record.

Every layer is a node under ``/meshcat/<layer>`` that the viewer's scene tree can toggle:

==============  ==================================================  =========================
layer           drawn from                                          style
==============  ==================================================  =========================
scan_raw        report.json ``input.path`` (subsampled)             grey points
cloud_repaired  cloud_repaired.ply (hidden at start)                light blue-grey points
removed         removed.ply                                         its own colours, else red
hole_fill       hole_fill.ply                                       green points
surface         surface.ply                                         steel-blue mesh
removal         removal.ply (hidden at start)                       surface coloured by depth / nominal
inaccessible    inaccessible.ply (the access stage of a run)        red (gouge) / blue (body) points
passes          toolpath.csv contact rows, one line per pass        ``PASS_COLORS`` by pass
contact_frames  toolpath.csv, a subsample of contact points        RGB triads (x feed, z tool)
transitions     toolpath.csv transition moves                       thin grey lines
contact_force   report.json ``force`` (force-controlled programs)   orange strokes along the
                at a subsample of contact points                    normal, length ~ force
infeasible      report.json ``feasibility.failures`` (exit 3 runs)  large black points
workpiece       report.json ``cell.T_base_scan``                    a large triad
table           report.json ``cell`` (table) or the part's bottom   a translucent slab
robot           trajectory.csv + ``robots/<cell.robot>``            animated model (robotviz)
==============  ==================================================  =========================

Everything is shown in the robot base frame (``T_base_scan`` applied) when the report has a cell
placement, else in the scan frame; lengths in metres.  Files that are missing or unreadable are
listed with the reason; only a folder with nothing drawable is an error.
"""

from __future__ import annotations

import atexit
import contextlib
import io
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import MM, TrajectoryTable, load_scan, read_cloud_ply, read_report, read_surface_ply, \
    read_toolpath_csv, read_trajectory_csv
from ..progress import QUIET, Progress
from ..types import CONTACT, TRANSITION, Surface, ToolPath

LAYERS = ("scan_raw", "cloud_repaired", "removed", "hole_fill", "surface", "removal", "inaccessible", "passes", "contact_frames",
          "transitions", "infeasible", "workpiece", "robot_base", "table", "robot")
# distinctive, saturated pass colours (RGB 0-255): none grey, red, green or orange, so that the
# scan, the removed (red) and hole-fill (green) points and the robots' paint (KUKA orange, ABB and
# UR greys) cannot be mistaken for a pass
PASS_COLORS = ((230, 0, 230), (0, 200, 235), (150, 60, 255), (255, 210, 0), (30, 90, 255), (255, 80, 160))
GREY = (150, 150, 150)
REPAIRED = (170, 185, 200)
RED = (230, 20, 20)
FAILED = (10, 10, 10)        # the failing points of an infeasible run (red is the removed points')
GREEN = (20, 200, 40)
SURFACE = 0x9fb4c8
TRANSITION_GREY = 0x707070
TABLE = 0x8a7a66
MAX_RAW_POINTS = 60_000
MAX_TRIADS = 150
LINE_LIFT_M = 0.3 * MM   # pass lines drawn this far outside the surface (no z-fighting)


def pass_color(p: int) -> tuple[int, int, int]:
    """RGB (0-255) of pass ``p``."""
    return PASS_COLORS[int(p) % len(PASS_COLORS)]


def _hex(rgb) -> int:
    r, g, b = (int(v) for v in rgb)
    return (r << 16) | (g << 8) | b


# ----------------------------------------------------------------------------- reading OUT
@dataclass
class OutputData:
    """What an output folder holds, in the display frame (metres).

    T_display_scan: (4, 4) scan frame -> display frame (``cell.T_base_scan`` or identity).
    frame: "robot base" or "scan".
    raw_m, repaired_m, removed_m, hole_fill_m: (N, 3) point arrays or None; removed_rgb (N, 3) uint8.
    surface: Surface in the display frame or None.  removal: removal.ply's mesh in the display frame,
    removal_rgb (V, 3) uint8 its colours by depth ratio (``removal_colors``), or None.  toolpath: ToolPath in the display frame or None.
    trajectory: trajectory.csv as read, or None.  robot: the robot name from the report, or None.
    failed_m: (F, 3) the tool-path points the robot check named as failing (an infeasible run), or None.
    missing: layer -> why it is not drawn.
    """

    out_dir: Path
    report: dict
    T_display_scan: np.ndarray
    frame: str
    raw_m: np.ndarray | None = None
    raw_total: int = 0
    repaired_m: np.ndarray | None = None
    removed_m: np.ndarray | None = None
    removed_rgb: np.ndarray | None = None
    hole_fill_m: np.ndarray | None = None
    surface: Surface | None = None
    removal: Surface | None = None
    removal_rgb: np.ndarray | None = None
    toolpath: ToolPath | None = None
    failed_m: np.ndarray | None = None
    inaccessible_m: np.ndarray | None = None     # (K, 3) surface left out for the tool (helmetcam.access)
    inaccessible_rgb: np.ndarray | None = None   # (K, 3) uint8 by reason
    trajectory: TrajectoryTable | None = None
    robot: str | None = None
    T_flange_tcp: np.ndarray = field(default_factory=lambda: np.eye(4))
    missing: dict = field(default_factory=dict)
    force_n: np.ndarray | None = None     # (N,) contact force per tool-path row, N (force-controlled runs)

    def part_points(self) -> np.ndarray:
        """(M, 3) points of the part (display frame) for framing the camera and the table."""
        for pts in (None if self.surface is None else self.surface.vertices_m, self.repaired_m, self.raw_m,
                    None if self.toolpath is None else self.toolpath.positions_m, self.hole_fill_m):
            if pts is not None and len(pts):
                return pts
        return np.zeros((0, 3))


def _transform_points(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ T[:3, :3].T + T[:3, 3]


def _matrix(value, name: str) -> np.ndarray | None:
    if value is None:
        return None
    try:
        T = np.asarray(value, np.float64)
    except (TypeError, ValueError):
        raise InputError(f"report.json: cell.{name} is not a 4x4 matrix; run the job again") from None
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InputError(f"report.json: cell.{name} is not a finite 4x4 matrix; run the job again")
    return T


def _subsample(pts: np.ndarray, n_max: int, seed: int = 0) -> np.ndarray:
    if len(pts) <= n_max:
        return pts
    idx = np.sort(np.random.default_rng(seed).choice(len(pts), n_max, replace=False))
    return pts[idx]


def _read_ply_colors(path: Path) -> np.ndarray | None:
    """(N, 3) uint8 vertex colours of a PLY file, or None when it has none."""
    import trimesh
    with contextlib.suppress(Exception):
        pc = trimesh.load(str(path), process=False)
        colors = getattr(pc, "colors", None)
        if colors is None:
            colors = getattr(getattr(pc, "visual", None), "vertex_colors", None)
        if colors is not None and len(colors):
            return np.asarray(colors)[:, :3].astype(np.uint8)
    return None


def find_input(raw_path: str, out: Path) -> Path | None:
    """The raw scan file named in report.json: as given, else (a relative path) below the output
    folder or one of its parents (the run's working folder is not recorded)."""
    p = Path(raw_path)
    if p.is_file():
        return p
    if not p.is_absolute():
        for base in (out.resolve(), *out.resolve().parents):
            if (base / p).is_file():
                return base / p
    return None


def load_output(out_dir, max_raw_points: int = MAX_RAW_POINTS, progress: Progress = QUIET) -> OutputData:
    """Read every layer an output folder offers; see ``OutputData``.

    Raises InputError when the folder does not exist or holds nothing that can be drawn.
    """
    out = Path(out_dir)
    if not out.is_dir():
        raise InputError(f"{out}: no such folder; give an output folder of `helmetcam run`, `repair` or `plan`")
    missing: dict[str, str] = {}
    try:
        report = read_report(out)
    except InputError as exc:
        report = {}
        missing["report"] = str(exc)
    if not report and "report" not in missing:
        missing["report"] = "no report.json (raw scan path, placement and robot unknown)"
    cell = report.get("cell") or {}
    T = _matrix(cell.get("T_base_scan"), "T_base_scan")
    frame = "robot base" if T is not None else "scan"
    T = np.eye(4) if T is None else T
    data = OutputData(out, report, T, frame)
    # the disc is drawn at its centre: a tilted cell's TCP is the disc's edge (T_flange_disc: the centre)
    Ttcp = _matrix(cell.get("T_flange_disc", cell.get("T_flange_tcp")), "T_flange_tcp")
    if Ttcp is not None:
        data.T_flange_tcp = Ttcp

    # raw scan, from the path the report names
    raw_path = (report.get("input") or {}).get("path")
    if not raw_path:
        missing["scan_raw"] = "report.json names no input scan" if report else "no report.json to name the input scan"
    else:
        p = find_input(raw_path, out)
        if p is None:
            missing["scan_raw"] = (f"the input scan {raw_path} is not there (looked relative to the current folder "
                                   "and to the output folder and its parents)")
        else:
            units = (report.get("input") or {}).get("units", "auto")
            try:
                with progress.stage("preview.load_scan"):
                    pts = load_scan(p, units=units if units in ("mm", "m") else "auto").cloud.points_m
                data.raw_total = len(pts)
                data.raw_m = _transform_points(T, _subsample(pts, max_raw_points))
            except InputError as exc:
                missing["scan_raw"] = str(exc)

    def cloud(name: str, layer: str, hint: str):
        p = out / name
        if not p.is_file():
            missing[layer] = f"no {name} ({hint})"
            return None
        try:
            pts = read_cloud_ply(p).points_m
        except InputError as exc:
            if "no points" in str(exc):
                missing[layer] = f"{name} holds no points"
            else:
                missing[layer] = str(exc)
            return None
        return _transform_points(T, pts)

    data.repaired_m = cloud("cloud_repaired.ply", "cloud_repaired", "run `helmetcam repair`")
    if data.repaired_m is not None:
        data.repaired_m = _subsample(data.repaired_m, max_raw_points, seed=1)
    data.hole_fill_m = cloud("hole_fill.ply", "hole_fill", "run `helmetcam repair`")
    if (out / "removed.ply").is_file():
        data.removed_m = cloud("removed.ply", "removed", "")
        if data.removed_m is not None:
            rgb = _read_ply_colors(out / "removed.ply")
            if rgb is None or len(rgb) != len(data.removed_m):
                rgb = np.tile(np.array(RED, np.uint8), (len(data.removed_m), 1))
            keep = np.arange(len(data.removed_m))
            if len(keep) > max_raw_points:
                keep = np.sort(np.random.default_rng(2).choice(len(keep), max_raw_points, replace=False))
            data.removed_m, data.removed_rgb = data.removed_m[keep], rgb[keep]
    elif (out / "cloud_repaired.ply").is_file():
        missing["removed"] = "no removed.ply (the repair removed no points)"
    else:
        missing["removed"] = "no removed.ply (run `helmetcam repair`)"

    p = out / "surface.ply"
    if p.is_file():
        try:
            s = read_surface_ply(p)
            data.surface = Surface(_transform_points(T, s.vertices_m), s.faces, s.vertex_normals @ T[:3, :3].T)
        except Exception as exc:  # trimesh raises many types for a broken file
            missing["surface"] = f"surface.ply cannot be read ({type(exc).__name__}: {str(exc)[:80]})"
    else:
        missing["surface"] = "no surface.ply (run `helmetcam plan`)"

    _load_removal(data, out, T, missing)
    _load_inaccessible(data, out, T, missing)

    p = out / "toolpath.csv"
    if p.is_file():
        try:
            data.toolpath = read_toolpath_csv(p).transformed(T, "base" if frame == "robot base" else "scan")
            if (report.get("force") or {}).get("contact_force_n"):
                from ..robot.force import ForceSpec, force_profile
                tp = data.toolpath
                data.force_n = force_profile(tp.positions_m, tp.kind, tp.pass_index,
                                             ForceSpec.from_summary(report["force"]))
        except InputError as exc:
            for layer in ("passes", "contact_frames", "transitions"):
                missing[layer] = str(exc)
    else:
        for layer in ("passes", "contact_frames", "transitions"):
            missing[layer] = "no toolpath.csv (run `helmetcam plan`)"

    feas = report.get("feasibility") or {}
    if feas.get("feasible") is False and data.toolpath is not None:
        # a failure names its row and pass: both must match (a tool path planned again since
        # then has other rows)
        pi = data.toolpath.pass_index
        rows = np.array([f["row"] for f in feas.get("failures") or []
                         if isinstance(f.get("row"), int) and 0 <= f["row"] < len(pi) and f.get("pass") == pi[f["row"]]],
                        np.int64)
        if len(rows):
            data.failed_m = data.toolpath.positions_m[rows]
    data.robot = cell.get("robot") or None
    p = out / "trajectory.csv"
    if p.is_file():
        try:
            data.trajectory = read_trajectory_csv(p)
        except InputError as exc:
            missing["robot"] = str(exc)
    else:
        missing["robot"] = ("no trajectory: the path is infeasible on the robot (report.json feasibility)"
                            if feas.get("feasible") is False else "no trajectory.csv (run `helmetcam run`)")
    if "robot" not in missing and data.robot is None:
        missing["robot"] = "report.json names no robot (cell.robot)"
    if frame == "scan":
        missing["workpiece"] = "report.json has no cell.T_base_scan; shown in the scan frame"
    data.missing = missing
    if not len(data.part_points()) and data.removed_m is None:
        found = sorted(x.name for x in out.iterdir()) or ["nothing"]
        raise InputError(f"{out}: nothing to preview (found: {', '.join(found[:8])}); give the output folder "
                         "of `helmetcam run`, `repair` or `plan`")
    return data


def removal_colors(ratio: np.ndarray) -> np.ndarray:
    """(V, 3) uint8 colours of depth / nominal: blue 0 (not ground), white 1, red 2 and above."""
    r = np.clip(np.nan_to_num(np.asarray(ratio, np.float64)), 0.0, 2.0)[:, None]
    blue, white, red = np.array([40.0, 60, 220]), np.array([245.0, 245, 245]), np.array([220.0, 20, 20])
    rgb = np.where(r <= 1, blue + r * (white - blue), white + (r - 1) * (red - white))
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8)


def _load_inaccessible(data: OutputData, out: Path, T: np.ndarray, missing: dict) -> None:
    """inaccessible.ply: its points lifted off the surface along their normals, its colours."""
    p = out / "inaccessible.ply"
    if not p.is_file():                  # (none when all is accessible: only a missing file is noted)
        if ((data.report.get("accessibility") or {}).get("accessible_share") or 1.0) < 1.0:
            missing["inaccessible"] = "no inaccessible.ply, though report.json accessibility lists regions"
        return
    try:
        c = read_cloud_ply(p)
    except InputError as exc:
        missing["inaccessible"] = str(exc)
        return
    pts = c.points_m if c.normals is None else c.points_m + LINE_LIFT_M * c.normals
    data.inaccessible_m = _transform_points(T, pts)
    rgb = _read_ply_colors(p)
    data.inaccessible_rgb = rgb if rgb is not None and len(rgb) == len(pts) else \
        np.tile(np.array(RED, np.uint8), (len(pts), 1))


def _load_removal(data: OutputData, out: Path, T: np.ndarray, missing: dict) -> None:
    p = out / "removal.ply"
    if not p.is_file():
        missing["removal"] = "no removal.ply (run `helmetcam run`, or `helmetcam removal OUT`)"
        return
    try:
        from ..removal.run import read_removal_ply
        V, F, _, ratio = read_removal_ply(p)
        import trimesh
        normals = np.asarray(trimesh.Trimesh(V, F, process=False).vertex_normals)
        data.removal = Surface(_transform_points(T, V), F, normals @ T[:3, :3].T)
        data.removal_rgb = removal_colors(ratio)
    except Exception as exc:  # noqa: BLE001 (trimesh raises many types for a broken file)
        missing["removal"] = f"removal.ply cannot be read ({type(exc).__name__}: {str(exc)[:80]})"


# ----------------------------------------------------------------------------- drawing
@dataclass
class SceneSummary:
    """What ``draw_scene`` drew: layers (in order), missing (layer -> reason), counts, camera."""

    frame: str
    layers: list = field(default_factory=list)
    missing: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)
    camera: dict = field(default_factory=dict)
    animation: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"frame": self.frame, "layers": list(self.layers), "missing": dict(self.missing),
                "counts": dict(self.counts), "camera": dict(self.camera), "animation": dict(self.animation)}


def _colors01(rgb, n: int) -> np.ndarray:
    """(3, n) float32 colours in [0, 1] for meshcat, from one RGB triple or (n, 3) uint8."""
    a = np.asarray(rgb, np.float32)
    if a.ndim == 1:
        a = np.tile(a, (n, 1))
    return (a / 255.0).T.astype(np.float32)


def _points(vis, pts: np.ndarray, rgb, size_m: float) -> None:
    """Points in one colour (an RGB triple: no per-vertex colours sent) or (N, 3) uint8 colours."""
    import meshcat.geometry as mg
    rgb = np.asarray(rgb)
    if rgb.ndim == 1:
        class OneColour(mg.PointsMaterial):
            def lower(self, object_data):
                return {"uuid": self.uuid, "type": "PointsMaterial", "color": self.color, "size": self.size,
                        "vertexColors": 0}

        vis.set_object(mg.Points(mg.PointsGeometry(pts.T.astype(np.float32)), OneColour(size_m, _hex(rgb))))
        return
    vis.set_object(mg.Points(mg.PointsGeometry(pts.T.astype(np.float32), _colors01(rgb, len(pts))),
                             mg.PointsMaterial(size=size_m)))


def _segments(vis, starts: np.ndarray, ends: np.ndarray, color: int | None = None, colors=None,
              opacity: float = 1.0) -> None:
    """One LineSegments object; ``colors`` (2K, 3) uint8 per vertex, else one ``color``."""
    import meshcat.geometry as mg
    pos = np.empty((2 * len(starts), 3), np.float32)
    pos[0::2], pos[1::2] = starts, ends
    if colors is not None:
        geom = mg.PointsGeometry(pos.T, _colors01(colors, len(pos)))
        mat = mg.LineBasicMaterial(vertexColors=True, opacity=opacity)
    else:
        geom = mg.PointsGeometry(pos.T)
        mat = mg.LineBasicMaterial(color=color, opacity=opacity)
    vis.set_object(mg.LineSegments(geom, mat))


def _polyline(vis, pts: np.ndarray, color: int) -> None:
    import meshcat.geometry as mg
    vis.set_object(mg.Line(mg.PointsGeometry(pts.T.astype(np.float32)), mg.LineBasicMaterial(color=color)))


def _mesh_geometry(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray, colors: np.ndarray | None = None):
    """A meshcat BufferGeometry with vertex normals (smooth Lambert shading) and optional vertex
    colours (V, 3) uint8 (draw with ``vertexColors=True``)."""
    import meshcat.geometry as mg

    class MeshWithNormals(mg.Geometry):
        def lower(self, object_data):
            attrs = {"position": mg.pack_numpy_array(vertices.T.astype(np.float32)),
                     "normal": mg.pack_numpy_array(normals.T.astype(np.float32))}
            if colors is not None:
                attrs["color"] = mg.pack_numpy_array((np.asarray(colors).T / 255.0).astype(np.float32))
            return {"uuid": self.uuid, "type": "BufferGeometry",
                    "data": {"attributes": attrs, "index": mg.pack_numpy_array(faces.T.astype(np.uint32))}}

    return MeshWithNormals()


def _triad(vis, scale_m: float) -> None:
    import meshcat.geometry as mg
    vis.set_object(mg.triad(scale_m))


def part_bounds(data: OutputData) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) corners of the part's bounding box in the display frame, metres."""
    pts = data.part_points()
    if not len(pts):
        pts = data.removed_m
    return pts.min(axis=0), pts.max(axis=0)


def table_pose(data: OutputData) -> tuple[np.ndarray, np.ndarray]:
    """(T_display_table (4, 4), size_m (3,)) of the table slab, its top face at the table height.

    The height comes from report.json ``cell``: ``table_top_z_m`` (base frame), or
    ``table_clearance_m`` below the part's lowest point (also inside a ``table`` dict, or in mm
    as ``top_z_mm`` / ``clearance_mm``); without either the slab sits just under the part.
    """
    lo, hi = part_bounds(data)
    cell = data.report.get("cell") or {}
    table = cell.get("table") if isinstance(cell.get("table"), dict) else {}

    def num(*keys):
        for d in (cell, table):
            for k in keys:
                v = d.get(k)
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    return float(v) * (MM if k.endswith("_mm") else 1.0)
        return None

    z_top = num("table_top_z_m", "top_z_m", "top_z_mm") if data.frame == "robot base" else None
    if z_top is None:
        clearance = num("table_clearance_m", "clearance_m", "clearance_mm") if data.frame == "robot base" else None
        z_top = float(lo[2]) - (clearance or 0.0)
    span = float(max(hi[0] - lo[0], hi[1] - lo[1]))
    size = np.array([1.6 * span + 0.05, 1.6 * span + 0.05, 0.02])
    T = np.eye(4)
    T[:3, 3] = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, z_top - size[2] / 2 - 0.5 * MM]
    return T, size


def camera_for(lo: np.ndarray, hi: np.ndarray, fov_deg: float = 75.0, aspect: float = 1000 / 700,
               direction=(0.55, -0.85, 0.6)) -> dict:
    """A camera that frames the box [lo, hi]: target (3,), position (3,) in the display frame.

    ``direction`` is the viewing offset (display frame) rotated about z to the box's azimuth, so
    the robot at the origin stays behind the part; the distance fits the bounding sphere into the
    smaller of the vertical and horizontal field of view.
    """
    c = (np.asarray(lo) + np.asarray(hi)) / 2
    r = max(float(np.linalg.norm(np.asarray(hi) - np.asarray(lo))) / 2, 0.01)
    half_v = np.radians(fov_deg) / 2
    half = min(half_v, np.arctan(np.tan(half_v) * aspect))
    dist = 1.05 * r / np.sin(half)
    az = np.arctan2(c[1], c[0]) if np.hypot(c[0], c[1]) > 0.05 else 0.0
    Rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    d = Rz @ (np.asarray(direction, float) / np.linalg.norm(direction))
    return {"target_m": c, "position_m": c + dist * d, "distance_m": dist}


def set_camera(vis, cam: dict) -> None:
    """Frame the part: the viewer orbits about the world origin, so the display root
    (``/meshcat``, ``vis``) is translated by -target, putting the part's centre at the orbit centre;
    every layer keeps its display-frame (robot base) coordinates below it.  The grid and the
    viewer's axes move with it (they stay at the display frame's origin, z = 0 the floor).  The camera node is Y-up inside
    ``/Cameras/default/rotated``: a display offset (x, y, z) is (x, z, -y) there.
    """
    T = np.eye(4)
    T[:3, 3] = -np.asarray(cam["target_m"], float)
    vis.set_transform(T)
    vis["/Grid"].set_transform(T)
    vis["/Axes"].set_transform(T)  # the viewer's axes mark the display frame's origin, not the orbit centre
    dx, dy, dz = np.asarray(cam["position_m"]) - np.asarray(cam["target_m"])
    vis["/Cameras/default/rotated/<object>"].set_property("position", [float(dx), float(dz), float(-dy)])


def draw_scene(vis, data: OutputData, include_robot: bool = True, progress: Progress = QUIET,
               robot_loader=None, play: bool = False) -> SceneSummary:
    """Draw every available layer of ``data`` into meshcat visualizer ``vis`` (see module doc).

    robot_loader: name -> robot model (default ``helmetcam.robot.models.load_robot``), for tests.
    play: start the robot animation at once (else it waits for play in the viewer's controls).
    Returns the SceneSummary (drawn layers, what is missing and why, point counts, camera).
    """
    from .window import import_meshcat
    import_meshcat()
    s = SceneSummary(frame=data.frame, missing=dict(data.missing))
    lo, hi = part_bounds(data)
    diag = float(np.linalg.norm(hi - lo))
    point_m = max(0.8 * MM, min(2.0 * MM, diag / 250))
    root = vis

    def done(layer: str, count: int | None = None) -> None:
        s.layers.append(layer)
        s.missing.pop(layer, None)
        if count is not None:
            s.counts[layer] = int(count)

    if data.raw_m is not None:
        _points(root["scan_raw"], data.raw_m, GREY, point_m)
        done("scan_raw", len(data.raw_m))
        s.counts["scan_raw_total"] = data.raw_total
    if data.repaired_m is not None:
        _points(root["cloud_repaired"], data.repaired_m, REPAIRED, point_m)
        # with the raw scan shown the repaired cloud only hides it; the tree toggles it on
        root["cloud_repaired"].set_property("visible", data.raw_m is None)
        done("cloud_repaired", len(data.repaired_m))
    if data.removed_m is not None:
        _points(root["removed"], data.removed_m, data.removed_rgb, 1.3 * point_m)
        done("removed", len(data.removed_m))
    if data.hole_fill_m is not None:
        _points(root["hole_fill"], data.hole_fill_m, GREEN, 1.3 * point_m)
        done("hole_fill", len(data.hole_fill_m))
    if data.surface is not None:
        import meshcat.geometry as mg
        sf = data.surface
        root["surface"].set_object(_mesh_geometry(sf.vertices_m, sf.faces, sf.vertex_normals),
                                   mg.MeshLambertMaterial(color=SURFACE, side=2))
        done("surface", len(sf.faces))
    if data.removal is not None:
        import meshcat.geometry as mg
        rm = data.removal
        root["removal"].set_object(_mesh_geometry(rm.vertices_m, rm.faces, rm.vertex_normals, data.removal_rgb),
                                   mg.MeshLambertMaterial(vertexColors=True, side=2))
        root["removal"].set_property("visible", False)       # the tree toggles it on (it covers the surface)
        done("removal", len(rm.faces))
    if data.inaccessible_m is not None:
        _points(root["inaccessible"], data.inaccessible_m, data.inaccessible_rgb, 1.3 * point_m)
        done("inaccessible", len(data.inaccessible_m))
    if data.toolpath is not None:
        _draw_toolpath(root, data.toolpath, diag, s, done)
    if data.toolpath is not None and data.force_n is not None and data.force_n.any():
        _draw_force(root, data.toolpath, data.force_n, diag, s, done)
    if data.failed_m is not None:
        _points(root["infeasible"], data.failed_m, FAILED, 8 * point_m)
        done("infeasible", len(data.failed_m))
    if data.frame == "robot base":
        _triad(root["workpiece"], max(0.05, diag / 3))
        root["workpiece"].set_transform(data.T_display_scan)
        done("workpiece")
        _triad(root["robot_base"], 0.2)
        done("robot_base")
    T_table, size = table_pose(data)
    import meshcat.geometry as mg
    root["table"].set_object(mg.Box(size.tolist()), mg.MeshLambertMaterial(color=TABLE, opacity=0.45))
    root["table"].set_transform(T_table)
    done("table")
    if include_robot and "robot" not in data.missing:
        from .robotviz import add_robot
        try:
            loader = robot_loader
            if loader is None:
                from ..robot.models import load_robot as loader
            robot = loader(data.robot)
            with progress.stage("preview.robot"):
                tp = None if data.toolpath is None else data.toolpath.positions_m
                cell = data.report.get("cell") or {}
                tool = cell.get("tool") if isinstance(cell.get("tool"), dict) else {}
                disc = cell.get("tool_disc_diameter_m", tool.get("disc_diameter_m"))
                info = add_robot(vis, robot, data.trajectory, data.T_flange_tcp, toolpath_m=tp, play=play,
                                 disc_diameter_m=float(disc) if isinstance(disc, (int, float)) else 0.125)
            s.animation = info
            done("robot", info.get("n_keys"))
        except ImportError:
            s.missing["robot"] = "the robot models (helmetcam.robot.models) are not installed"
        except InputError as exc:
            s.missing["robot"] = str(exc)
    elif not include_robot:
        s.missing["robot"] = "left out (--no-robot)"
    cam = camera_for(lo, hi)
    set_camera(vis, cam)
    s.camera = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in cam.items()}
    return s


def _draw_toolpath(root, tp: ToolPath, diag: float, s: SceneSummary, done) -> None:
    """Passes (one line per pass), contact-frame triads and transition moves."""
    lifted = tp.positions_m + LINE_LIFT_M * tp.normals
    n_contact = 0
    for p, idx in enumerate(tp.contact_passes()):
        if len(idx) >= 2:
            _polyline(root[f"passes/pass_{p:03d}"], lifted[idx], _hex(pass_color(p)))
        elif len(idx) == 1:
            _points(root[f"passes/pass_{p:03d}"], lifted[idx], pass_color(p), 2 * MM)
        n_contact += len(idx)
    if n_contact:
        done("passes", tp.n_passes)
        s.counts["contact_points"] = n_contact
    contact = np.flatnonzero(tp.kind == CONTACT)
    if len(contact):
        pick = contact[np.unique(np.linspace(0, len(contact) - 1, min(MAX_TRIADS, len(contact))).round().astype(int))]
        R = tp.tool_rotations()[pick]
        L = max(3 * MM, diag / 40)
        o = lifted[pick]
        ends = np.concatenate([o + L * R[:, :, k] for k in range(3)])
        starts = np.concatenate([o, o, o])
        cols = np.concatenate([np.tile(c, (len(pick), 1)) for c in ((255, 0, 0), (0, 170, 0), (0, 0, 255))])
        cols = np.repeat(cols, 2, axis=0)
        _segments(root["contact_frames"], starts, ends, colors=cols)
        root["contact_frames"].set_property("visible", False)
        done("contact_frames", len(pick))
    # a move is a transition when either end is a transition row or it joins two passes
    a, b = np.arange(len(tp) - 1), np.arange(1, len(tp))
    moving = (tp.kind[a] == TRANSITION) | (tp.kind[b] == TRANSITION) | (tp.pass_index[a] != tp.pass_index[b])
    if moving.any():
        _segments(root["transitions"], lifted[a[moving]], lifted[b[moving]], color=TRANSITION_GREY, opacity=0.8)
        done("transitions", int(moving.sum()))
    else:
        s.missing["transitions"] = "toolpath.csv has no transition moves"


FORCE_ORANGE = 0xFF8C00


def _draw_force(root, tp: ToolPath, force_n: np.ndarray, diag: float, s: SceneSummary, done) -> None:
    """The contact force: strokes along the outward normal at a subsample of contact points, the
    longest (the full force) diag / 25 long; ``s.counts["contact_force_max_n"]`` the largest force."""
    on = np.flatnonzero(force_n > 0)
    pick = on[np.unique(np.linspace(0, len(on) - 1, min(2 * MAX_TRIADS, len(on))).round().astype(int))]
    f = force_n[pick] / force_n.max()
    o = tp.positions_m[pick] + LINE_LIFT_M * tp.normals[pick]
    _segments(root["contact_force"], o, o + (diag / 25) * f[:, None] * tp.normals[pick], color=FORCE_ORANGE)
    done("contact_force", len(pick))
    s.counts["contact_force_max_n"] = float(force_n.max())


# ----------------------------------------------------------------------------- serving
@dataclass
class MeshcatServer:
    """A meshcat server process started by ``start_server``."""

    proc: subprocess.Popen
    zmq_url: str
    web_url: str
    port: int
    port_asked: int

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


_SERVERS: dict[int, MeshcatServer] = {}


def _stop_all() -> None:
    for pid in list(_SERVERS):
        stop_server(pid)


atexit.register(_stop_all)  # no meshcat server outlives the helmetcam process that started it


def start_server(port: int = 7000, timeout_s: float = 20.0) -> MeshcatServer:
    """Start meshcat's web/zmq bridge on 127.0.0.1, web port ``port`` or the next free one."""
    if not 1 <= int(port) <= 65535:
        raise InputError(f"--port {port}: not a TCP port; give a number between 1024 and 65535")
    cmd = [sys.executable, "-u", "-m", "helmetcam.preview.server", "--port", str(int(port))]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            start_new_session=True)
    zmq_url = web_url = None
    t_end = time.monotonic() + timeout_s
    while (zmq_url is None or web_url is None) and time.monotonic() < t_end:
        line = proc.stdout.readline()
        if not line:
            break
        line = line.strip()
        if line.startswith("zmq_url="):
            zmq_url = line.split("=", 1)[1]
        elif line.startswith("web_url="):
            web_url = line.split("=", 1)[1]
    if zmq_url is None or web_url is None:
        proc.kill()
        proc.wait()
        raise InputError(f"the meshcat server did not start (ports from {port} busy?); try --port with another number "
                         "or `helmetcam preview OUT --html FILE`")
    got = int(web_url.rstrip("/").split(":")[-1].split("/")[0])
    server = MeshcatServer(proc, zmq_url, web_url, got, int(port))
    _SERVERS[proc.pid] = server
    return server


def stop_server(summary_or_pid) -> None:
    """Stop a server started by ``serve(..., block=False)`` (give its summary or pid)."""
    pid = summary_or_pid["pid"] if isinstance(summary_or_pid, dict) else int(summary_or_pid)
    server = _SERVERS.pop(pid, None)
    if server is not None:
        server.stop()


def connect(server: MeshcatServer):
    """A meshcat Visualizer talking to ``server`` (its greeting print is swallowed)."""
    from .window import import_meshcat
    meshcat = import_meshcat()
    from meshcat.visualizer import ViewerWindow
    with contextlib.redirect_stdout(io.StringIO()):
        window = ViewerWindow(zmq_url=server.zmq_url, start_server=False, server_args=[])
    return meshcat.Visualizer(window=window)


def serve(out_dir, port: int = 7000, include_robot: bool = True, progress: Progress = QUIET,
          block: bool = True, robot_loader=None) -> dict:
    """Serve the scene of ``out_dir`` in meshcat on localhost; print the URL; block until Ctrl-C.

    port: the first web port to try; when it is busy the next free one is used and said.
    block: False returns at once with the server running (stop it with ``stop_server(summary)``).
    Returns the scene summary plus ``url``, ``port``, ``port_asked``, ``pid``.
    """
    data = load_output(out_dir, progress=progress)
    server = start_server(port)
    try:
        note = ""
        if server.port != server.port_asked:
            note = f"port {server.port_asked} is busy; using port {server.port} instead"
            print(f"helmetcam preview: {note}", file=sys.stderr, flush=True)
        vis = connect(server)
        vis.delete()
        with progress.stage("preview.draw"):
            summary = draw_scene(vis, data, include_robot=include_robot, progress=progress,
                                 robot_loader=robot_loader)
        info = summary.as_dict()
        info.update({"url": server.web_url, "port": server.port, "port_asked": server.port_asked,
                     "pid": server.proc.pid, "port_note": note})
        say_summary(info, progress)
        print(f"helmetcam preview: open {server.web_url} in a browser (Ctrl-C stops the server)",
              file=sys.stderr, flush=True)
    except BaseException:
        stop_server(server.proc.pid)
        raise
    if not block:
        return info
    try:
        while server.proc.poll() is None:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        stop_server(server.proc.pid)
    return info


def missing_by_reason(missing: dict) -> list[tuple[list[str], str]]:
    """Missing layers grouped by their reason: [(layers, reason), ...] in first-seen order."""
    groups: dict[str, list[str]] = {}
    for layer, why in missing.items():
        groups.setdefault(why, []).append(layer)
    return [(layers, why) for why, layers in groups.items()]


def say_summary(info: dict, progress: Progress) -> None:
    """Print what was drawn and, one line per reason, what is missing."""
    progress.say(f"preview ({info['frame']} frame): drew {', '.join(info['layers']) or 'nothing'}")
    for layers, why in missing_by_reason(info["missing"]):
        progress.say(f"  missing {', '.join(layers)}: {why}")
