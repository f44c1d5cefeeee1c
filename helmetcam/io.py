"""File edges of the pipeline: scan loading (with units), the output contract, atomic writes.

Inside helmetcam everything is metres; files follow the output contract (README, "Output
contract"): clouds, meshes and tool paths in millimetres in the input scan's frame, joint values
in radians, 4x4 transforms in metres.

Writers never leave a half-written output: ``staged_output(OUT)`` gives a temporary folder
beside OUT; its files are moved into OUT only when the block finishes without error.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import shutil
import tempfile
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from .errors import InputError
from .types import KIND_NAMES, Cloud, JointTrajectory, Surface, ToolPath, require_finite

MM = 1e-3  # metres per millimetre
_UMASK = os.umask(0)
os.umask(_UMASK)

CLOUD_SUFFIXES = (".ply", ".pcd", ".xyz", ".xyzn", ".pts", ".txt", ".e57")
MESH_SUFFIXES = (".stl", ".obj", ".off", ".glb", ".ply")
TOOLPATH_HEADER = ["pass", "index", "kind", "x_mm", "y_mm", "z_mm", "nx", "ny", "nz", "fx", "fy", "fz"]


# ----------------------------------------------------------------------------- loading scans
@dataclass(frozen=True)
class LoadedScan:
    """A scan read from disk.

    cloud: the points in metres (scan frame).
    units: the units the file was read in ("mm" or "m").
    units_reason: why ("given", or the extent that decided it for ``auto``).
    source: "points", "mesh vertices", "mesh samples" or, for E57, "E57 points (...)" naming the
        scans merged and the attributes kept.
    mesh: (vertices_m, faces) when the file was a mesh, else None.
    intensity: (N,) float32 per point of ``cloud`` when the file has it (E57: scaled to [0, 1] by
        each scan's intensityLimits when the scan gives them), else None.
    colors: (N, 3) uint8 RGB per point when the file has colour (E57), else None.
    n_scans: how many scans the file held (E57: all merged into the file's frame), else 1.
    """

    cloud: Cloud
    units: str
    units_reason: str
    source: str
    mesh: tuple[np.ndarray, np.ndarray] | None = None
    intensity: np.ndarray | None = None
    colors: np.ndarray | None = None
    n_scans: int = 1


def decide_units(extent: float, units: str) -> tuple[str, str]:
    """Pick "mm" or "m" for a file whose bounding-box diagonal is ``extent`` (file units).

    units: "mm", "m" or "auto".  A part to be ground on a robot is between ~1 cm and ~3 m, so a
    diagonal under 5 file units means metres, otherwise millimetres.
    """
    if units in ("mm", "m"):
        return units, "given"
    if units != "auto":
        raise InputError(f"unknown units {units!r}: use --units mm, m or auto")
    if extent < 5.0:
        return "m", f"auto: bounding-box diagonal {extent:.3g} < 5, read as metres"
    return "mm", f"auto: bounding-box diagonal {extent:.4g} >= 5, read as millimetres"


def _read_xyz_text(path: Path) -> np.ndarray:
    try:
        data = np.loadtxt(path, comments=("#", "//"), ndmin=2, delimiter=None)
    except ValueError:
        data = np.loadtxt(path, comments=("#", "//"), ndmin=2, delimiter=",")
    if data.shape[1] < 3:
        raise InputError(f"{path}: expected at least 3 columns x y z per line, found {data.shape[1]}")
    return data[:, :3]


@dataclass(frozen=True)
class E57Points:
    """The points of an E57 file, every scan moved into the file's frame by its pose (file units).

    points: (N, 3) float64.  intensity: (N,) float32 or None (kept only when every scan has it).
    colors: (N, 3) uint8 or None (same rule).  n_scans: scans merged.
    """

    points: np.ndarray
    intensity: np.ndarray | None
    colors: np.ndarray | None
    n_scans: int


def read_e57(path: Path) -> E57Points:
    """Read every scan of an E57 file with pye57 and merge them in the file's frame.

    pye57 applies each scan's pose (``p_file = R(q) p_scan + t``), drops points flagged invalid and
    converts scans stored in spherical coordinates (range, azimuth, elevation) to Cartesian ones.
    Raises InputError for a file without scans or points and for a scan with neither Cartesian nor
    spherical coordinates.
    """
    import pye57  # lazy: only for E57 files
    e57 = pye57.E57(str(path))
    try:
        n_scans = e57.scan_count
        if n_scans == 0:
            raise InputError(f"{path}: the E57 file holds no scans (no data3D entries); export the point "
                             "clouds of the project, not only its images")
        pts, inten, cols = [], [], []
        for i in range(n_scans):
            header = e57.get_header(i)
            fields = set(header.point_fields)
            if not {"cartesianX", "cartesianY", "cartesianZ"} <= fields and \
                    not {"sphericalRange", "sphericalAzimuth", "sphericalElevation"} <= fields:
                raise InputError(f"{path}: scan {i} has no Cartesian (cartesianX/Y/Z) or spherical coordinates "
                                 f"(its fields: {', '.join(sorted(fields)) or 'none'}); export it with "
                                 "Cartesian coordinates")
            if header.point_count == 0:  # libE57 refuses to read an empty scan
                continue
            data = e57.read_scan(i, intensity="intensity" in fields,
                                 colors={"colorRed", "colorGreen", "colorBlue"} <= fields,
                                 transform=True, ignore_missing_fields=True)
            pts.append(np.stack([data["cartesianX"], data["cartesianY"], data["cartesianZ"]], 1))
            inten.append(_e57_intensity(header, data["intensity"]) if "intensity" in data else None)
            cols.append(np.stack([data[c] for c in ("colorRed", "colorGreen", "colorBlue")], 1)
                        .astype(np.uint8) if "colorRed" in data else None)
    finally:
        e57.close()
    if not pts:
        raise InputError(f"{path}: the E57 file's {n_scans} scan{'s hold' if n_scans > 1 else ' holds'} no points; "
                         "export the scan again")
    points = np.concatenate(pts).astype(np.float64)
    intensity = None if any(v is None for v in inten) else np.concatenate(inten).astype(np.float32)
    colors = None if any(v is None for v in cols) else np.concatenate(cols)
    return E57Points(points, intensity, colors, n_scans)


def _e57_intensity(header, values: np.ndarray) -> np.ndarray:
    """Intensity scaled to [0, 1] by the scan's intensityLimits (raw values when it has none)."""
    try:
        lim = header["intensityLimits"]
        lo, hi = float(lim["intensityMinimum"].value()), float(lim["intensityMaximum"].value())
    except Exception:  # noqa: BLE001 - pye57 raises its own exception type for a missing node
        return np.asarray(values, np.float32)
    if not hi > lo:
        return np.asarray(values, np.float32)
    return ((np.asarray(values, np.float64) - lo) / (hi - lo)).astype(np.float32)


def load_scan(path: str | os.PathLike, units: str = "auto", mesh_points: str = "vertices",
              sample_count: int = 200_000, min_points: int = 100) -> LoadedScan:
    """Read a point cloud (PLY/PCD/XYZ/E57) or a mesh (STL/OBJ/PLY with faces) as a Cloud in metres.

    units: "mm", "m" or "auto" (decided from the extent; ``LoadedScan.units_reason`` says how;
        E57 files are metres by the standard, so auto reads them as metres).
    An E57 file's scans are merged in the file's frame (``read_e57``); its intensity and colour
    are kept in ``LoadedScan.intensity`` / ``colors``.
    mesh_points: for meshes, "vertices" (use the scanner's vertices) or "sample" (``sample_count``
        points sampled uniformly on the faces).
    Raises InputError for a missing, empty, unreadable or non-finite file or fewer than
    ``min_points`` points.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such file; give the path of a PLY, PCD, XYZ, E57, STL or OBJ scan")
    if p.stat().st_size == 0:
        raise InputError(f"{p}: the file is empty; export the scan again")
    suffix = p.suffix.lower()
    if suffix not in CLOUD_SUFFIXES + MESH_SUFFIXES:
        raise InputError(f"{p}: unsupported format {suffix!r}; use .ply, .pcd, .xyz, .e57, .stl or .obj")
    mesh = None
    source = "points"
    e57 = None
    try:
        if suffix == ".e57":
            e57 = read_e57(p)
            pts = e57.points
            kept = [k for k, v in (("intensity", e57.intensity), ("colour", e57.colors)) if v is not None]
            source = (f"E57 points ({e57.n_scans} scan{'s' if e57.n_scans != 1 else ''}"
                      f"{' merged' if e57.n_scans > 1 else ''}{'; ' + ', '.join(kept) if kept else ''})")
        elif suffix in (".xyz", ".xyzn", ".pts", ".txt"):
            pts = _read_xyz_text(p)
        elif suffix == ".pcd":
            import open3d as o3d  # lazy: heavy
            pc = o3d.io.read_point_cloud(str(p), format="pcd")
            pts = np.asarray(pc.points, dtype=np.float64)
        else:
            import trimesh
            loaded = trimesh.load(str(p), process=False, force=None)
            if isinstance(loaded, trimesh.Scene):
                geoms = list(loaded.geometry.values())
                if not geoms:
                    raise InputError(f"{p}: the file holds no geometry")
                loaded = trimesh.util.concatenate(geoms) if len(geoms) > 1 else geoms[0]
            if isinstance(loaded, trimesh.Trimesh) and len(loaded.faces):
                mesh = (np.asarray(loaded.vertices, np.float64), np.asarray(loaded.faces, np.int64))
                if mesh_points == "sample":
                    pts, _ = trimesh.sample.sample_surface_even(loaded, sample_count, seed=0)
                    source = "mesh samples"
                elif mesh_points == "vertices":
                    pts = mesh[0]
                    source = "mesh vertices"
                else:
                    raise InputError(f"unknown --mesh-points {mesh_points!r}: use vertices or sample")
            else:
                pts = np.asarray(getattr(loaded, "vertices", np.empty((0, 3))), np.float64)
    except InputError:
        raise
    except Exception as exc:  # the readers raise many types; all mean "cannot read"
        raise InputError(f"{p}: cannot read the file ({type(exc).__name__}: {' '.join(str(exc).split())[:120]}); "
                         "check that it is a valid point cloud or mesh") from None
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        raise InputError(f"{p}: the file holds no points; export the scan again")
    require_finite(pts, str(p))
    if len(pts) < min_points:
        raise InputError(f"{p}: only {len(pts)} points, at least {min_points} are needed for a scan")
    extent = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    if e57 is not None and units == "auto":
        u, reason = "m", "auto: E57 files are in metres (ASTM E2807)"
    else:
        u, reason = decide_units(extent, units)
    scale = MM if u == "mm" else 1.0
    if mesh is not None:
        mesh = (mesh[0] * scale, mesh[1])
    if e57 is None:
        return LoadedScan(Cloud(pts * scale), u, reason, source, mesh)
    return LoadedScan(Cloud(pts * scale), u, reason, source, None, e57.intensity, e57.colors, e57.n_scans)


# ----------------------------------------------------------------------------- PLY writing/reading
def _ply_header(n_vertex: int, props: list[tuple[str, str]], n_face: int = 0, comments=()) -> bytes:
    lines = ["ply", "format binary_little_endian 1.0"]
    lines += [f"comment {c}" for c in comments]
    lines.append(f"element vertex {n_vertex}")
    lines += [f"property {t} {name}" for name, t in props]
    if n_face:
        lines.append(f"element face {n_face}")
        lines.append("property list uchar int vertex_indices")
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii")


def ply_bytes(points_m: np.ndarray, normals: np.ndarray | None = None, faces: np.ndarray | None = None,
              colors: np.ndarray | None = None, comments=("units mm",), single: bool = False,
              scalars: dict | None = None) -> bytes:
    """Binary little-endian PLY of points (written in millimetres), optional normals, colours, faces.

    points_m: (N, 3) metres.  normals: (N, 3) unit.  colors: (N, 3) uint8.  faces: (F, 3) int.
    single: coordinates as 32-bit floats (scanner-like files, half the size) instead of doubles.
    scalars: extra per-vertex float properties, name -> (N,) values (written as given).
    """
    pts = np.asarray(points_m, np.float64) / MM
    ft, pt = ("<f4", "float") if single else ("<f8", "double")
    fields = [("x", ft), ("y", ft), ("z", ft)]
    props = [("x", pt), ("y", pt), ("z", pt)]
    if normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
        props += [("nx", "float"), ("ny", "float"), ("nz", "float")]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        props += [("red", "uchar"), ("green", "uchar"), ("blue", "uchar")]
    for name in (scalars or {}):
        fields.append((name, "<f4"))
        props.append((name, "float"))
    v = np.empty(len(pts), dtype=fields)
    v["x"], v["y"], v["z"] = pts.T
    if normals is not None:
        v["nx"], v["ny"], v["nz"] = np.asarray(normals, np.float32).T
    if colors is not None:
        v["red"], v["green"], v["blue"] = np.asarray(colors, np.uint8).T
    for name, values in (scalars or {}).items():
        v[name] = np.asarray(values, np.float32)
    n_face = 0 if faces is None else len(faces)
    out = [_ply_header(len(pts), props, n_face, comments), v.tobytes()]
    if n_face:
        f = np.empty(n_face, dtype=[("n", "u1"), ("i", "<i4", (3,))])
        f["n"] = 3
        f["i"] = np.asarray(faces, np.int32)
        out.append(f.tobytes())
    return b"".join(out)


def write_cloud_ply(path: str | os.PathLike, cloud: Cloud, colors: np.ndarray | None = None) -> None:
    """Write a cloud as binary PLY in millimetres (contract: scan frame, mm)."""
    atomic_write_bytes(path, ply_bytes(cloud.points_m, cloud.normals, colors=colors))


def write_surface_ply(path: str | os.PathLike, surface: Surface) -> None:
    """Write a triangle mesh as binary PLY in millimetres with vertex normals."""
    atomic_write_bytes(path, ply_bytes(surface.vertices_m, surface.vertex_normals, faces=surface.faces))


def read_cloud_ply(path: str | os.PathLike) -> Cloud:
    """Read a PLY written by helmetcam (millimetres) back as a Cloud in metres."""
    scan = load_scan(path, units="mm", min_points=1)
    return scan.cloud


def read_surface_ply(path: str | os.PathLike) -> Surface:
    """Read ``surface.ply`` (millimetres) back as a Surface in metres."""
    import trimesh
    m = trimesh.load(str(path), process=False)
    normals = np.asarray(m.vertex_normals, np.float64)
    return Surface(np.asarray(m.vertices) * MM, np.asarray(m.faces), normals)


# ----------------------------------------------------------------------------- CSV contract
def toolpath_csv_text(path: ToolPath, force_n=None) -> str:
    """The text of ``toolpath.csv`` (contract header, mm, unit vectors), rows in execution order.

    force_n: (N,) contact force per row, N (force-controlled runs): written as a last column
    ``force_n`` (0 on transitions); None: no such column."""
    idx = path.index_in_pass()
    lines = [",".join(TOOLPATH_HEADER + (["force_n"] if force_n is not None else []))]
    for i in range(len(path)):
        lines.append(_toolpath_row(path, idx, i) + (f",{force_n[i]:.3f}" if force_n is not None else ""))
    return "\n".join(lines) + "\n"


def _toolpath_row(path: ToolPath, idx: np.ndarray, i: int) -> str:
    """Row i of ``toolpath.csv`` (idx: the path's ``index_in_pass``)."""
    x, y, z = path.positions_m[i] / MM
    nx, ny, nz = path.normals[i]
    fx, fy, fz = path.feeds[i]
    return (f"{path.pass_index[i]},{idx[i]},{KIND_NAMES[path.kind[i]]},"
            f"{x:.6f},{y:.6f},{z:.6f},{nx:.9f},{ny:.9f},{nz:.9f},{fx:.9f},{fy:.9f},{fz:.9f}")


def _as_text(values: np.ndarray, decimals: int, scale: float = 1.0) -> np.ndarray:
    """values / scale as the CSV files print them (``decimals`` places) and read back, times scale.
    Without formatting: the printed integer k = round(x 10^d) is exact in float64 here (|x| 10^d
    < 2^53) and k / 10^d is the double nearest the printed decimal, as the parse gives; only where
    x 10^d lies within 1e-4 of a tie (its product's rounding could pick the other integer) is the
    value printed and parsed (about 1 in 5000 values)."""
    x = np.asarray(values, np.float64) / scale
    s = 10.0 ** decimals
    y = x * s
    out = np.rint(y) / s
    tie = np.abs(y - np.floor(y) - 0.5) < 1e-4
    if tie.any():
        out[tie] = np.char.mod(f"%.{decimals}f", x[tie]).astype(np.float64)
    return out * scale


def as_written_toolpath(path: ToolPath) -> ToolPath:
    """``path`` as ``toolpath.csv`` holds it (positions to 1e-6 mm, unit vectors to 1e-9): what
    ``read_toolpath_csv`` gives back, so that programs rendered in the run and from OUT later
    (``helmetcam post``) come from the same numbers."""
    return dataclasses.replace(path, positions_m=_as_text(path.positions_m, 6, MM),
                               normals=_as_text(path.normals, 9), feeds=_as_text(path.feeds, 9))


def as_written_trajectory(traj: JointTrajectory) -> JointTrajectory:
    """``traj`` with its times and joint values as ``trajectory.csv`` holds them (1e-6 s, 1e-9
    rad): a post's discrete choices (a reconfiguration's via points, a zero-length move) are then
    the same in the run and from OUT."""
    return dataclasses.replace(traj, t_s=_as_text(traj.t_s, 6), q_rad=_as_text(traj.q_rad, 9))


def excluded_csv_text(planned: ToolPath, rows, reasons) -> str:
    """The text of ``excluded.csv``: the rows ``rows`` (E,) of the planned path left out of the
    programs, as in ``toolpath.csv`` (pass and index of the planned path), plus a last column
    ``reason`` (quoted where it has a comma)."""
    idx = planned.index_in_pass()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    lines = [",".join(TOOLPATH_HEADER + ["reason"])]
    for r, why in zip(rows, reasons):
        buf.seek(0)
        buf.truncate()
        w.writerow([str(why)])
        lines.append(_toolpath_row(planned, idx, int(r)) + "," + buf.getvalue().rstrip("\n"))
    return "\n".join(lines) + "\n"


def write_toolpath_csv(path: str | os.PathLike, toolpath: ToolPath) -> None:
    """Write ``toolpath.csv`` atomically."""
    atomic_write_text(path, toolpath_csv_text(toolpath))


def read_toolpath_csv(path: str | os.PathLike, feed_mps: float = 0.02) -> ToolPath:
    """Read ``toolpath.csv`` back as a ToolPath in metres (scan frame)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such file; run `helmetcam plan` or `helmetcam run` first")
    with p.open(newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header not in (TOOLPATH_HEADER, TOOLPATH_HEADER + ["force_n"]):
            raise InputError(f"{p}: not a helmetcam tool path (header must be {','.join(TOOLPATH_HEADER)})")
        rows = list(reader)
    if not rows:
        raise InputError(f"{p}: the tool path has no points")
    kinds = {name: i for i, name in enumerate(KIND_NAMES)}
    try:
        num = np.array([[float(v) for v in r[3:12]] for r in rows], np.float64)
        pass_index = np.array([int(r[0]) for r in rows], np.int32)
        kind = np.array([kinds[r[2]] for r in rows], np.int8)
    except (ValueError, KeyError, IndexError) as exc:
        raise InputError(f"{p}: malformed row ({exc}); regenerate the tool path") from None
    return ToolPath(num[:, 0:3] * MM, num[:, 3:6], num[:, 6:9], pass_index, kind, feed_mps)


def trajectory_header(n_joints: int) -> list[str]:
    return ["t_s", "pass", "index", "kind"] + [f"q{j + 1}_rad" for j in range(n_joints)]


def trajectory_csv_text(traj: JointTrajectory, force_n=None) -> str:
    """The text of ``trajectory.csv``: one row per tool-path row, same order (force_n: as in
    ``toolpath_csv_text``, a last column ``force_n``)."""
    idx = ToolPath(np.zeros((len(traj), 3)), np.tile([0, 0, 1.0], (len(traj), 1)),
                   np.tile([1.0, 0, 0], (len(traj), 1)), traj.pass_index, traj.kind).index_in_pass()
    lines = [",".join(trajectory_header(traj.q_rad.shape[1]) + (["force_n"] if force_n is not None else []))]
    for i in range(len(traj)):
        q = ",".join(f"{v:.9f}" for v in traj.q_rad[i])
        lines.append(f"{traj.t_s[i]:.6f},{traj.pass_index[i]},{idx[i]},{KIND_NAMES[traj.kind[i]]},{q}"
                     + (f",{force_n[i]:.3f}" if force_n is not None else ""))
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class TrajectoryTable:
    """``trajectory.csv`` read back: t_s (N,), pass_index (N,), index (N,), kind (N,), q_rad (N, J)."""

    t_s: np.ndarray
    pass_index: np.ndarray
    index: np.ndarray
    kind: np.ndarray
    q_rad: np.ndarray


def read_trajectory_csv(path: str | os.PathLike) -> TrajectoryTable:
    """Read ``trajectory.csv``."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such file; run `helmetcam run` first")
    with p.open(newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None) or []
        rows = list(reader)
    if header[:4] != ["t_s", "pass", "index", "kind"] or not rows:
        raise InputError(f"{p}: not a helmetcam trajectory (header t_s,pass,index,kind,q1_rad,...)")
    kinds = {name: i for i, name in enumerate(KIND_NAMES)}
    t = np.array([float(r[0]) for r in rows])
    pi = np.array([int(r[1]) for r in rows], np.int32)
    ix = np.array([int(r[2]) for r in rows], np.int32)
    k = np.array([kinds[r[3]] for r in rows], np.int8)
    nq = len(header) - 4 - (1 if header[-1] == "force_n" else 0)
    q = np.array([[float(v) for v in r[4:4 + nq]] for r in rows])
    return TrajectoryTable(t, pi, ix, k, q)


# ----------------------------------------------------------------------------- report.json
def to_jsonable(obj):
    """Convert numpy scalars/arrays (recursively) to plain JSON types."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def json_text(obj) -> str:
    return json.dumps(to_jsonable(obj), indent=2) + "\n"


def read_report(out_dir: str | os.PathLike) -> dict:
    """``OUT/report.json`` as a dict ({} when absent)."""
    p = Path(out_dir) / "report.json"
    if not p.is_file():
        return {}
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}: not valid JSON ({exc}); run the job again") from None


# ----------------------------------------------------------------------------- atomic writes
def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and a rename."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


@contextlib.contextmanager
def staged_output(out_dir: str | os.PathLike, replace_dirs: tuple[str, ...] = (),
                  remove: tuple[str, ...] = ()) -> Iterator[Path]:
    """Yield a temporary folder beside ``out_dir``; on success move its contents into ``out_dir``.

    On an exception nothing in ``out_dir`` changes and the temporary folder is removed.
    replace_dirs: sub-folders (relative) that are replaced whole rather than merged, so that stale
    files of an earlier run (e.g. ``programs/kuka_krl``) do not survive.
    remove: files or folders (relative) of an earlier run deleted from ``out_dir`` on success,
    because the new contents make them stale (e.g. programs of a path that is now infeasible).
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder; choose another -o")
    for rel in remove:
        if Path(rel).is_absolute() or ".." in Path(rel).parts:
            raise ValueError(f"staged_output: remove={rel!r} must be a path inside the output folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        out.mkdir(parents=True, exist_ok=True)
        for rel in remove:
            stale = out / rel
            if stale.is_dir() and not stale.is_symlink():
                shutil.rmtree(stale)
            elif stale.exists() or stale.is_symlink():
                stale.unlink()
        for rel in replace_dirs:
            if (tmp / rel).is_dir() and (out / rel).is_dir():
                shutil.rmtree(out / rel)
        for src in sorted(tmp.rglob("*")):
            if src.is_file():
                dst = out / src.relative_to(tmp)
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dst)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
