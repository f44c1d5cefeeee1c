"""Stage data: small frozen dataclasses of numpy arrays passed from stage to stage.

Data flows one way::

    scan file -> Cloud -> (repair) Cloud -> (mesh) Surface -> (plan) ToolPath
      -> (IK + timing) JointTrajectory -> (post-processor) ProgramFiles

Everything inside is SI: metres, radians, seconds.  Conversion to millimetres,
degrees or controller units happens only at the edges (``helmetcam.io`` and the
post-processors).  Arrays are flat, with index arrays where a structure is
needed (the passes of a tool path), as in trimesh's mesh or noether's tool path.

Every dataclass validates shapes in ``__post_init__`` and makes its arrays
read-only, so a stage cannot modify the data of the stage before it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .errors import InputError

# Kinds of tool-path point (``ToolPath.kind``).
CONTACT = np.int8(0)
TRANSITION = np.int8(1)
KIND_NAMES = ("contact", "transition")


def _frozen(a, dtype, shape_tail: tuple[int, ...], name: str) -> np.ndarray:
    """Return ``a`` as a read-only contiguous array of ``dtype`` with trailing shape ``shape_tail``."""
    arr = np.ascontiguousarray(a, dtype=dtype)
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        raise ValueError(f"{name}: expected shape (N, {', '.join(map(str, shape_tail))}) "
                         f"got {arr.shape}" if shape_tail else f"{name}: expected shape (N,), got {arr.shape}")
    arr.setflags(write=False)
    return arr


def _check_len(n: int, arr: np.ndarray | None, name: str) -> None:
    if arr is not None and len(arr) != n:
        raise ValueError(f"{name}: length {len(arr)} does not match {n} points")


@dataclass(frozen=True, eq=False)
class Cloud:
    """A point cloud in metres.

    points_m:  (N, 3) float64, positions in metres (frame: see ``frame``).
    normals:   (N, 3) float64 unit normals, or None when not estimated.
    frame:     name of the frame the points are expressed in ("scan" unless said).
    """

    points_m: np.ndarray
    normals: np.ndarray | None = None
    frame: str = "scan"

    def __post_init__(self):
        object.__setattr__(self, "points_m", _frozen(self.points_m, np.float64, (3,), "Cloud.points_m"))
        if self.normals is not None:
            object.__setattr__(self, "normals", _frozen(self.normals, np.float64, (3,), "Cloud.normals"))
            _check_len(len(self.points_m), self.normals, "Cloud.normals")

    def __len__(self) -> int:
        return len(self.points_m)

    def subset(self, mask_or_index) -> "Cloud":
        """The cloud restricted to a boolean mask or an index array."""
        return Cloud(self.points_m[mask_or_index],
                     None if self.normals is None else self.normals[mask_or_index], self.frame)

    def transformed(self, T_new_old: np.ndarray, frame: str) -> "Cloud":
        """The cloud expressed in another frame: ``p_new = T_new_old @ p_old`` (4x4, metres)."""
        R, t = T_new_old[:3, :3], T_new_old[:3, 3]
        return Cloud(self.points_m @ R.T + t, None if self.normals is None else self.normals @ R.T, frame)


@dataclass(frozen=True, eq=False)
class Surface:
    """A triangle mesh in metres.

    vertices_m: (V, 3) float64 vertex positions, metres.
    faces:      (F, 3) int64 vertex indices, counter-clockwise seen from outside.
    vertex_normals: (V, 3) float64 unit outward normals.
    frame:      name of the frame of the vertices.
    """

    vertices_m: np.ndarray
    faces: np.ndarray
    vertex_normals: np.ndarray
    frame: str = "scan"

    def __post_init__(self):
        object.__setattr__(self, "vertices_m", _frozen(self.vertices_m, np.float64, (3,), "Surface.vertices_m"))
        object.__setattr__(self, "faces", _frozen(self.faces, np.int64, (3,), "Surface.faces"))
        object.__setattr__(self, "vertex_normals",
                           _frozen(self.vertex_normals, np.float64, (3,), "Surface.vertex_normals"))
        _check_len(len(self.vertices_m), self.vertex_normals, "Surface.vertex_normals")
        if len(self.faces) and (self.faces.min() < 0 or self.faces.max() >= len(self.vertices_m)):
            raise ValueError("Surface.faces: vertex index out of range")

    def to_trimesh(self):
        """A ``trimesh.Trimesh`` view of this surface (imports trimesh lazily)."""
        import trimesh
        return trimesh.Trimesh(np.array(self.vertices_m), np.array(self.faces),
                               vertex_normals=np.array(self.vertex_normals), process=False)


@dataclass(frozen=True, eq=False)
class ToolPath:
    """Tool frames along the grinding passes, in execution order, in metres.

    All arrays have one row per path point, in the order the robot visits them.

    positions_m: (N, 3) float64 contact point (TCP target) positions, metres.
    normals:     (N, 3) float64 unit outward surface normals; the tool presses along -normal.
    feeds:       (N, 3) float64 unit feed directions, orthogonal to ``normals``.
    pass_index:  (N,) int32 the pass a point belongs to (0, 1, ...); a transition point carries
                 the pass it leads *into*.
    kind:        (N,) int8, ``CONTACT`` (0) or ``TRANSITION`` (1).
    feed_mps:    grinding feed for contact points, m/s.
    frame:       frame of positions and directions ("scan" unless said).

    The tool frame at a point: z_tool = -normal (tool axis into the part), x_tool = feed,
    y_tool = z_tool x x_tool (see ``tool_rotations``).
    """

    positions_m: np.ndarray
    normals: np.ndarray
    feeds: np.ndarray
    pass_index: np.ndarray
    kind: np.ndarray
    feed_mps: float = 0.02
    frame: str = "scan"

    def __post_init__(self):
        object.__setattr__(self, "positions_m", _frozen(self.positions_m, np.float64, (3,), "ToolPath.positions_m"))
        object.__setattr__(self, "normals", _frozen(self.normals, np.float64, (3,), "ToolPath.normals"))
        object.__setattr__(self, "feeds", _frozen(self.feeds, np.float64, (3,), "ToolPath.feeds"))
        object.__setattr__(self, "pass_index", _frozen(self.pass_index, np.int32, (), "ToolPath.pass_index"))
        object.__setattr__(self, "kind", _frozen(self.kind, np.int8, (), "ToolPath.kind"))
        n = len(self.positions_m)
        for name in ("normals", "feeds", "pass_index", "kind"):
            _check_len(n, getattr(self, name), f"ToolPath.{name}")
        if n and not np.isin(self.kind, (CONTACT, TRANSITION)).all():
            raise ValueError("ToolPath.kind: values must be CONTACT (0) or TRANSITION (1)")

    def __len__(self) -> int:
        return len(self.positions_m)

    @property
    def n_passes(self) -> int:
        return int(self.pass_index.max()) + 1 if len(self) else 0

    @property
    def is_contact(self) -> np.ndarray:
        return self.kind == CONTACT

    def index_in_pass(self) -> np.ndarray:
        """(N,) int32: running index of each point within its pass (transitions included)."""
        idx = np.zeros(len(self), np.int32)
        if len(self):
            starts = np.r_[0, np.flatnonzero(np.diff(self.pass_index)) + 1]
            counts = np.diff(np.r_[starts, len(self)])
            idx = np.arange(len(self)) - np.repeat(starts, counts)
        return idx.astype(np.int32)

    def contact_passes(self) -> list[np.ndarray]:
        """Indices of the contact points of each pass, one int array per pass, in order."""
        out = []
        for p in range(self.n_passes):
            out.append(np.flatnonzero((self.pass_index == p) & (self.kind == CONTACT)))
        return out

    def tool_rotations(self) -> np.ndarray:
        """(N, 3, 3) float64 rotation matrices of the tool frame in ``frame``.

        Columns: x = feed, y = z x x, z = -normal.  Feeds are re-orthogonalised against the normal.
        """
        z = -self.normals
        x = self.feeds - np.sum(self.feeds * z, axis=1, keepdims=True) * z
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        y = np.cross(z, x)
        return np.stack([x, y, z], axis=2)

    def transformed(self, T_new_old: np.ndarray, frame: str) -> "ToolPath":
        """The same path expressed in another frame (4x4 homogeneous, metres)."""
        R, t = T_new_old[:3, :3], T_new_old[:3, 3]
        return ToolPath(self.positions_m @ R.T + t, self.normals @ R.T, self.feeds @ R.T,
                        self.pass_index, self.kind, self.feed_mps, frame)


@dataclass(frozen=True, eq=False)
class JointTrajectory:
    """A timed joint trajectory, one row per tool-path point.

    t_s:        (N,) float64 time stamps, seconds, non-decreasing, starting at 0.
    q_rad:      (N, J) float64 joint values in the controller's own convention, radians
                (metres for a prismatic joint).
    pass_index: (N,) int32 and kind: (N,) int8, copied from the tool path.
    joint_names: the J joint names.
    robot:      name of the robot model (folder name under ``robots/``).
    tcp_speed_mps: (N,) float64 commanded TCP speed arriving at each point (m/s), from the timing.
    config:     (N,) int16 configuration branch chosen at each point (robot-specific bit field,
                e.g. shoulder/elbow/wrist flags), for post-processors (KUKA S/T, ABB confdata).
    T_base_scan: (4, 4) pose of the scan frame in the robot base frame, metres.
    T_flange_tcp: (4, 4) pose of the TCP in the flange frame, metres.
    """

    t_s: np.ndarray
    q_rad: np.ndarray
    pass_index: np.ndarray
    kind: np.ndarray
    joint_names: tuple[str, ...]
    robot: str
    tcp_speed_mps: np.ndarray
    config: np.ndarray
    T_base_scan: np.ndarray = field(default_factory=lambda: np.eye(4))
    T_flange_tcp: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self):
        q = np.ascontiguousarray(self.q_rad, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != len(self.joint_names):
            raise ValueError(f"JointTrajectory.q_rad: expected (N, {len(self.joint_names)}), got {q.shape}")
        q.setflags(write=False)
        object.__setattr__(self, "q_rad", q)
        object.__setattr__(self, "t_s", _frozen(self.t_s, np.float64, (), "JointTrajectory.t_s"))
        object.__setattr__(self, "pass_index", _frozen(self.pass_index, np.int32, (), "JointTrajectory.pass_index"))
        object.__setattr__(self, "kind", _frozen(self.kind, np.int8, (), "JointTrajectory.kind"))
        object.__setattr__(self, "tcp_speed_mps",
                           _frozen(self.tcp_speed_mps, np.float64, (), "JointTrajectory.tcp_speed_mps"))
        object.__setattr__(self, "config", _frozen(self.config, np.int16, (), "JointTrajectory.config"))
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        for name in ("T_base_scan", "T_flange_tcp"):
            T = np.array(getattr(self, name), dtype=np.float64)
            if T.shape != (4, 4):
                raise ValueError(f"JointTrajectory.{name}: expected (4, 4), got {T.shape}")
            T.setflags(write=False)
            object.__setattr__(self, name, T)
        n = len(q)
        for name in ("t_s", "pass_index", "kind", "tcp_speed_mps", "config"):
            _check_len(n, getattr(self, name), f"JointTrajectory.{name}")

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self) else 0.0


@dataclass(frozen=True)
class ProgramFiles:
    """Rendered robot program files: relative file name -> text.  Nothing is written to disk here.

    files:  mapping of file name (relative, '/' separators allowed) to its full text.
    post:   name of the post-processor that rendered them.
    main:   the file to load/run on the controller.
    """

    files: Mapping[str, str]
    post: str
    main: str

    def __post_init__(self):
        if self.main not in self.files:
            raise ValueError(f"ProgramFiles.main {self.main!r} is not among the files")
        for name in self.files:
            if name.startswith("/") or ".." in name.split("/"):
                raise ValueError(f"ProgramFiles: file name {name!r} must be relative")


def require_finite(points: np.ndarray, what: str) -> None:
    """Raise InputError when ``points`` contains NaN or inf."""
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        raise InputError(f"{what}: {int(bad.sum())} point(s) have NaN or inf coordinates; "
                         "remove them or export the scan again")
