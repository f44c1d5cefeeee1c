"""The post-processor base class and everything the brands share.

A post-processor turns a ``PostJob`` (timed tool poses in the robot base frame, the joint values and
configuration chosen by the robot stage, the cell's tool and frames) into the text of robot program
files.  ``PostProcessor.render(job) -> ProgramFiles`` writes nothing; the pipeline writes the files
atomically under ``OUT/programs/<name>/``.

The base does the common work once:

* unit conversion (m -> controller length unit, rad -> deg, m/s -> controller speed unit);
* name rules (sanitising, identifier length limits such as KRL <= 24, RAPID <= 32 characters);
* blend radii that never overlap (``r_i <= min(blend_m, half of the shorter neighbouring segment)``);
* point limits: a long path is split into several parts, each its own file (or routine), and the
  main program calls them in order; a brand that cannot split says which limit is exceeded;
* the walk over the path, calling one hook per kind of instruction.

A brand is a small subclass: it sets a few class attributes (name, controller, file types, units,
limits) and implements the hooks ``program_start``, ``program_end``, ``tool``, ``frame``, ``speed``,
``blending``, ``joint_move``, ``linear_move``, ``comment``, ``call`` and ``files`` (which wraps the
lines of a part into file texts).  A brand that can be read back also implements ``read``
(see ``postprocessors.readers``).
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from helmetcam.errors import InputError
from helmetcam.types import KIND_NAMES, ProgramFiles

MM = 1e-3
DEG = np.pi / 180.0

# Configuration bits of ``JointTrajectory.config`` (defined by the robot stage).
CFG_SHOULDER_BACK = 1  # bit0: wrist centre behind axis 1
CFG_ELBOW_DOWN = 2     # bit1: elbow down
CFG_WRIST_FLIP = 4     # bit2: wrist flipped (axis 5 negative, controller convention)


def _frozen(a, dtype, shape) -> np.ndarray:
    arr = np.array(a, dtype=dtype)
    if shape is not None and arr.shape != shape:
        raise ValueError(f"expected shape {shape}, got {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class PostJob:
    """Everything a post-processor needs, SI units, one row per path point in execution order.

    T_base_tcp:    (N, 4, 4) float64 tool poses in the robot base frame (``T_base_scan @ T_scan_tcp``), m.
    kind:          (N,) int8 CONTACT (0) / TRANSITION (1); pass_index: (N,) int32.
    q_rad:         (N, J) float64 joint values, controller convention, rad.
    config:        (N,) int16 configuration bits (``CFG_*``).
    tcp_speed_mps: (N,) float64 TCP speed arriving at each point, m/s.
    t_s:           (N,) float64 time stamps, s.
    joint_names, robot, controller: names of the robot model and its controller family.
    T_flange_tcp, T_base_scan: (4, 4) cell frames, m.
    tool_mass_kg:  tool mass; tool_cog_m: (3,) tool centre of gravity in the flange frame, m.
    feed_mps:      the grinding feed (for comments).
    program_name:  base name of the programs (sanitised by each brand).
    blend_m:       largest blend radius wanted between path points, m.
    """

    T_base_tcp: np.ndarray
    kind: np.ndarray
    pass_index: np.ndarray
    q_rad: np.ndarray
    config: np.ndarray
    tcp_speed_mps: np.ndarray
    t_s: np.ndarray
    joint_names: tuple = ()
    robot: str = ""
    controller: str = ""
    T_flange_tcp: np.ndarray = field(default_factory=lambda: np.eye(4))
    T_base_scan: np.ndarray = field(default_factory=lambda: np.eye(4))
    tool_mass_kg: float = 1.0
    tool_cog_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    feed_mps: float = 0.02
    program_name: str = "helmet"
    blend_m: float = 0.5 * MM

    def __post_init__(self):
        T = np.array(self.T_base_tcp, np.float64)
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise ValueError(f"PostJob.T_base_tcp: expected (N, 4, 4), got {T.shape}")
        n = len(T)
        T.setflags(write=False)
        object.__setattr__(self, "T_base_tcp", T)
        q = np.array(self.q_rad, np.float64)
        if q.ndim != 2 or len(q) != n:
            raise ValueError(f"PostJob.q_rad: expected ({n}, J), got {q.shape}")
        q.setflags(write=False)
        object.__setattr__(self, "q_rad", q)
        for name, dt in (("kind", np.int8), ("pass_index", np.int32), ("config", np.int16),
                         ("tcp_speed_mps", np.float64), ("t_s", np.float64)):
            object.__setattr__(self, name, _frozen(getattr(self, name), dt, (n,)))
        for name in ("T_flange_tcp", "T_base_scan"):
            object.__setattr__(self, name, _frozen(getattr(self, name), np.float64, (4, 4)))
        object.__setattr__(self, "tool_cog_m", _frozen(self.tool_cog_m, np.float64, (3,)))
        if not self.joint_names:
            object.__setattr__(self, "joint_names", tuple(f"joint_{j + 1}" for j in range(q.shape[1])))
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        if len(self.joint_names) != q.shape[1]:
            raise ValueError("PostJob.joint_names: one name per joint column of q_rad")
        object.__setattr__(self, "tool_mass_kg", float(self.tool_mass_kg))

    def __len__(self) -> int:
        return len(self.T_base_tcp)

    @property
    def n_joints(self) -> int:
        return self.q_rad.shape[1]

    @property
    def T_scan_tcp(self) -> np.ndarray:
        """(N, 4, 4) tool poses in the scan (work-object) frame, m."""
        return np.linalg.inv(self.T_base_scan) @ self.T_base_tcp

    @classmethod
    def from_stages(cls, toolpath, trajectory, cell_summary: dict | None = None, use_fk: bool = True,
                    **overrides) -> "PostJob":
        """A job from the plan stage's ``ToolPath`` (scan frame) and the robot stage's ``JointTrajectory``.

        cell_summary: the robot stage's ``summary["cell"]`` (robot, controller, T_base_scan,
        T_flange_tcp, tool_mass_kg, tool_cog_m, ...); missing keys fall back to the trajectory.

        Positions and tool axes are the plan's (``T_base_scan @ toolpath pose``).  The robot stage
        may turn the tool about its own axis (a disc grinder is symmetric; the angle gamma is chosen
        per point for reach), so with ``use_fk`` and a loadable robot model the rotation of each
        target is taken from FK of the chosen joints: the written targets are then exactly the poses
        the joint values (and so S/T, confdata) belong to.  An FK pose whose position or tool axis
        disagrees with the plan (> 0.05 mm or 0.05 deg) means the two files do not belong together:
        InputError.
        """
        cell = {k: v for k, v in dict(cell_summary or {}).items() if v is not None}
        if len(toolpath) != len(trajectory):
            raise InputError(f"tool path has {len(toolpath)} points but the trajectory {len(trajectory)}; "
                             "run the robot stage again on this tool path")
        T_base_scan = np.asarray(cell.get("T_base_scan", trajectory.T_base_scan), np.float64)
        T_flange_tcp = np.asarray(cell.get("T_flange_tcp", trajectory.T_flange_tcp), np.float64)
        T_scan_tcp = np.tile(np.eye(4), (len(toolpath), 1, 1))
        T_scan_tcp[:, :3, :3] = toolpath.tool_rotations()
        T_scan_tcp[:, :3, 3] = toolpath.positions_m
        robot = str(cell.get("robot") or trajectory.robot)
        T_base_tcp = T_base_scan @ T_scan_tcp
        if use_fk:
            T_base_tcp = _with_chosen_tool_angle(robot, trajectory.q_rad, T_flange_tcp, T_base_tcp)
        kw = dict(T_base_tcp=T_base_tcp, kind=toolpath.kind, pass_index=toolpath.pass_index,
                  q_rad=trajectory.q_rad, config=trajectory.config, tcp_speed_mps=trajectory.tcp_speed_mps,
                  t_s=trajectory.t_s, joint_names=trajectory.joint_names, robot=robot,
                  controller=str(cell.get("controller") or _controller_of(robot)),
                  T_flange_tcp=T_flange_tcp, T_base_scan=T_base_scan,
                  tool_mass_kg=float(cell.get("tool_mass_kg", 1.0)),
                  tool_cog_m=np.asarray(cell.get("tool_cog_m", [0.0, 0.0, 0.0]), np.float64),
                  feed_mps=float(cell.get("feed_mps", toolpath.feed_mps)))
        if "blend_mm" in cell:
            kw["blend_m"] = float(cell["blend_mm"]) * MM
        kw.update(overrides)
        return cls(**kw)


FK_POS_TOL_M = 0.05e-3
FK_AXIS_TOL_RAD = 0.05 * np.pi / 180.0


def _with_chosen_tool_angle(robot: str, q_rad: np.ndarray, T_flange_tcp: np.ndarray,
                            T_plan: np.ndarray) -> np.ndarray:
    """(N, 4, 4) planned poses with their rotation replaced by FK(q) @ T_flange_tcp (see from_stages).

    Returns ``T_plan`` unchanged when there is no robot model for ``robot``.
    """
    try:
        from helmetcam.robot.models import load_robot
        model = load_robot(robot)
    except Exception:  # noqa: BLE001 - no model (e.g. a hand-made job): keep the planned rotations
        return T_plan
    if model.n_joints != q_rad.shape[1]:
        return T_plan
    T_fk = np.asarray(model.fk(q_rad)).reshape(-1, 4, 4) @ T_flange_tcp
    dp = np.linalg.norm(T_fk[:, :3, 3] - T_plan[:, :3, 3], axis=1)
    cos_axis = np.clip(np.sum(T_fk[:, :3, 2] * T_plan[:, :3, 2], axis=1), -1.0, 1.0)
    da = np.arccos(cos_axis)
    bad = np.flatnonzero((dp > FK_POS_TOL_M) | (da > FK_AXIS_TOL_RAD))
    if len(bad):
        i = int(bad[0])
        raise InputError(f"the joint values do not reach the tool path at {len(bad)} row(s) (first row {i}: "
                         f"{dp[i] * 1e3:.3f} mm, tool axis {np.degrees(da[i]):.3f} deg off); the trajectory "
                         f"does not belong to this tool path or robot {robot!r}: run the robot stage again")
    out = np.array(T_plan)
    out[:, :3, :3] = T_fk[:, :3, :3]
    return out


def _controller_of(robot: str) -> str:
    try:
        from helmetcam.robot.models import load_robot
        return str(load_robot(robot).controller)
    except Exception:  # noqa: BLE001 - the controller name is only descriptive here
        return ""


def _config_from_model(robot: str, q_rad: np.ndarray) -> np.ndarray | None:
    """Configuration bits from the robot model, when it offers a function for them."""
    try:
        from helmetcam.robot.models import load_robot
        model = load_robot(robot)
    except Exception:  # noqa: BLE001
        return None
    for attr in ("config_bits", "config_of", "configuration", "config"):
        fn = getattr(model, attr, None)
        if callable(fn):
            try:
                c = np.asarray(fn(q_rad))
                if c.shape == (len(q_rad),):
                    return c.astype(np.int16)
                return np.array([int(fn(q)) for q in q_rad], np.int16)
            except Exception:  # noqa: BLE001
                continue
    return None


def job_from_output(out_dir, **overrides) -> PostJob:
    """Rebuild the ``PostJob`` of a finished run from OUT/toolpath.csv, OUT/trajectory.csv, OUT/report.json.

    The speed arriving at each point is the column ``tcp_speed_mps`` of trajectory.csv when present,
    else the segment length over its duration; the configuration bits are the column ``config`` when
    present, else the robot model's, else the wrist bit from the sign of joint 5 only.
    """
    import csv

    from helmetcam.io import read_report, read_toolpath_csv, read_trajectory_csv
    from helmetcam.types import JointTrajectory

    out = Path(out_dir)
    report = read_report(out)
    cell = {k: v for k, v in dict(report.get("cell") or {}).items() if v is not None}
    if not cell.get("robot"):
        raise InputError(f"{out}/report.json: no 'cell' with the robot; run `helmetcam run` for this folder")
    if "T_base_scan" not in cell:
        raise InputError(f"{out}/report.json: the cell has no T_base_scan (placement); run `helmetcam run` again")
    feed = float(cell.get("feed_mps", 0.02) or 0.02)
    tp = read_toolpath_csv(out / "toolpath.csv", feed_mps=feed)
    tr = read_trajectory_csv(out / "trajectory.csv")
    if len(tp) != len(tr.t_s) or not (np.array_equal(tp.pass_index, tr.pass_index)
                                      and np.array_equal(tp.kind, tr.kind)):
        raise InputError(f"{out}: toolpath.csv and trajectory.csv do not match row by row; run the job again")
    with (out / "trajectory.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    n = len(tp)
    if rows and "tcp_speed_mps" in rows[0]:
        speed = np.array([float(r["tcp_speed_mps"]) for r in rows])
    else:
        seg = np.r_[0.0, np.linalg.norm(np.diff(tp.positions_m, axis=0), axis=1)]
        dt = np.r_[1.0, np.diff(tr.t_s)]
        speed = np.where(dt > 1e-9, seg / np.maximum(dt, 1e-9), feed)
        if n > 1:
            speed[0] = speed[1]
    if rows and "config" in rows[0]:
        config = np.array([int(r["config"]) for r in rows], np.int16)
    else:
        config = _config_from_model(cell["robot"], tr.q_rad)
        if config is None:
            config = np.where(tr.q_rad[:, 4] < 0, CFG_WRIST_FLIP, 0).astype(np.int16) \
                if tr.q_rad.shape[1] >= 5 else np.zeros(n, np.int16)
    names = cell.get("joint_names")
    if not names:
        try:
            from helmetcam.robot.models import load_robot
            names = load_robot(cell["robot"]).joint_names
        except Exception:  # noqa: BLE001 - names are only labels here
            names = [f"joint_{j + 1}" for j in range(tr.q_rad.shape[1])]
    names = tuple(names)
    if len(names) != tr.q_rad.shape[1]:
        raise InputError(f"{out}/trajectory.csv has {tr.q_rad.shape[1]} joint columns but robot {cell['robot']!r} "
                         f"has {len(names)} joints; run the job again")
    traj = JointTrajectory(tr.t_s, tr.q_rad, tr.pass_index, tr.kind, names, cell["robot"], speed, config,
                           np.asarray(cell.get("T_base_scan", np.eye(4))),
                           np.asarray(cell.get("T_flange_tcp", np.eye(4))))
    return PostJob.from_stages(tp, traj, cell, **overrides)


# ----------------------------------------------------------------------------- rotation helpers
def euler_zyx_deg(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations -> (N, 3) KUKA A, B, C in degrees (intrinsic Z-Y'-X'': R = Rz(A) Ry(B) Rx(C))."""
    from scipy.spatial.transform import Rotation
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gimbal lock at B = +-90 deg: the angles still rebuild R
        return Rotation.from_matrix(R).as_euler("ZYX", degrees=True)


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations -> (N, 4) unit quaternions [w, x, y, z] with w >= 0."""
    from scipy.spatial.transform import Rotation
    q = Rotation.from_matrix(R).as_quat()[:, [3, 0, 1, 2]]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def rotvec(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations -> (N, 3) rotation vectors, rad (robust logarithm, exact at 180 degrees)."""
    from scipy.spatial.transform import Rotation
    return Rotation.from_matrix(R).as_rotvec()


def rot_from_euler_zyx_deg(abc) -> np.ndarray:
    from scipy.spatial.transform import Rotation
    return Rotation.from_euler("ZYX", np.atleast_2d(abc), degrees=True).as_matrix()


def rot_from_quat_wxyz(q) -> np.ndarray:
    from scipy.spatial.transform import Rotation
    q = np.atleast_2d(np.asarray(q, np.float64))
    return Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()


def rot_from_rotvec(v) -> np.ndarray:
    from scipy.spatial.transform import Rotation
    return Rotation.from_rotvec(np.atleast_2d(v)).as_matrix()


def pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N, 3, 3) and (N, 3) -> (N, 4, 4) homogeneous poses."""
    T = np.tile(np.eye(4), (len(R), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = p
    return T


def fmt(x: float, decimals: int) -> str:
    """A number with a fixed number of decimals and no '-0.000'."""
    s = f"{x:.{decimals}f}"
    return s[1:] if s.startswith("-") and not s.strip("-0.") else s


# ----------------------------------------------------------------------------- name rules
def sanitize_identifier(name: str, max_len: int, prefix: str = "P") -> str:
    """A controller identifier: ASCII letters, digits and '_', starting with a letter, <= max_len."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", str(name)) or prefix
    if not s[0].isalpha():
        s = prefix + s
    return s[:max_len]


# ----------------------------------------------------------------------------- the walk
@dataclass
class Part:
    """One program unit being rendered: a file (KRL .src/.dat, RAPID module) or a routine.

    name:   its identifier; index: 0 for the main program, 1.. for the parts it calls.
    start, stop: the path points whose motions it holds (stop exclusive).
    body:   instruction lines in execution order; decls: data declarations (KRL .dat, RAPID data).
    state:  the brand's running state (current speed, blending) inside this unit.
    """

    name: str
    index: int
    start: int
    stop: int
    body: list = field(default_factory=list)
    decls: list = field(default_factory=list)
    state: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Prepared:
    """The job in controller units, computed once per render.

    pos:    (N, 3) target positions in the program's target frame, controller length unit.
    rot:    (N, 3, 3) target rotations in the program's target frame.
    ori:    (N, k) orientations in the brand's representation (``orientations`` hook).
    q:      (N, J) joint values in the controller's angle unit.
    speed:  (N,) speed arriving at each point, controller speed unit.
    blend:  (N,) blend radius at each point, controller length unit (0 = exact stop).
    """

    job: PostJob
    pos: np.ndarray
    rot: np.ndarray
    ori: np.ndarray
    q: np.ndarray
    speed: np.ndarray
    blend: np.ndarray
    T_target: np.ndarray
    extra: dict = field(default_factory=dict)


def blend_radii_m(p_m: np.ndarray, blend_m: float) -> np.ndarray:
    """(N,) blend radius per point, m: ``min(blend_m, half the shorter neighbouring segment)``.

    The first and last point get 0, so neighbouring blend zones never overlap
    (``r_i + r_{i+1} <= |p_{i+1} - p_i|``).
    """
    n = len(p_m)
    r = np.zeros(n)
    if n >= 3:
        seg = np.linalg.norm(np.diff(p_m, axis=0), axis=1)
        r[1:-1] = np.minimum(blend_m, 0.5 * np.minimum(seg[:-1], seg[1:]))
    return r


class PostProcessor:
    """Base class of all post-processors.  Subclasses set the attributes and implement the hooks."""

    name: str = ""
    controller: str = ""
    file_types: tuple = ()
    length_unit_m: float = MM          # controller length unit in metres
    speed_unit_mps: float = MM         # controller speed unit in m/s
    angle_unit: str = "deg"            # "deg" or "rad"
    blend_quantum: float = 0.01        # blend radii are floored to this (controller length unit)
    max_identifier: int = 32
    name_reserve: int = 0              # characters a brand appends to part names (e.g. a routine suffix)
    max_points_per_file: int | None = None   # None: no limit
    can_split: bool = True
    min_speed_mps: float = 0.001
    n_joints: int | None = None        # joints the controller format takes (None: any)
    controller_keywords: tuple = ()    # words naming this brand in a robot's controller string

    def __init__(self, max_points_per_file: int | None = None):
        """``max_points_per_file`` overrides the brand's point limit per file (e.g. a smaller
        controller memory); the registry creates post-processors with the defaults."""
        if max_points_per_file is not None:
            if int(max_points_per_file) < 1:
                raise InputError(f"{self.name}: max_points_per_file must be >= 1, got {max_points_per_file}")
            self.max_points_per_file = int(max_points_per_file)

    # ------------------------------------------------------------------ shared work
    def identifier(self, name: str, suffix: str = "") -> str:
        """``name + suffix`` sanitised and cut to ``max_identifier`` (the suffix always kept)."""
        base = sanitize_identifier(name, self.max_identifier - self.name_reserve - len(suffix))
        return base + suffix

    def target_poses(self, job: PostJob) -> np.ndarray:
        """(N, 4, 4) the poses targets are written in (default: the work-object/scan frame), m."""
        return job.T_scan_tcp

    def orientations(self, R: np.ndarray) -> np.ndarray:
        """(N, 3, 3) -> (N, k) the brand's orientation numbers."""
        raise NotImplementedError

    def to_length(self, x_m):
        return np.asarray(x_m) / self.length_unit_m

    def to_angle(self, a_rad):
        return np.degrees(a_rad) if self.angle_unit == "deg" else np.asarray(a_rad)

    def to_speed(self, v_mps):
        return np.asarray(v_mps) / self.speed_unit_mps

    def prepare(self, job: PostJob) -> Prepared:
        T = self.target_poses(job)
        speed_mps = np.maximum(job.tcp_speed_mps, self.min_speed_mps)
        blend = self.to_length(blend_radii_m(job.T_base_tcp[:, :3, 3], job.blend_m))
        blend = np.floor(blend / self.blend_quantum + 1e-9) * self.blend_quantum
        return Prepared(job, self.to_length(T[:, :3, 3]), T[:, :3, :3], self.orientations(T[:, :3, :3]),
                        self.to_angle(job.q_rad), self.to_speed(speed_mps), blend, T)

    def check(self, job: PostJob) -> None:
        """Raise InputError for a job this controller cannot take."""
        if len(job) < 1:
            raise InputError("the job has no points; plan a tool path first")
        if not (np.isfinite(job.T_base_tcp).all() and np.isfinite(job.q_rad).all()):
            raise InputError("the job has NaN poses or joint values; run the robot stage again")
        if self.n_joints is not None and job.n_joints != self.n_joints:
            raise InputError(f"{self.name}: {self.controller} programs take {self.n_joints} joints but robot "
                             f"{job.robot!r} has {job.n_joints}; use a post-processor for that robot")
        lim = self.max_points_per_file
        if lim is not None and not self.can_split and len(job) > lim:
            raise InputError(f"{self.name}: the path has {len(job)} points but {self.controller} takes at most "
                             f"{lim} per program and this post-processor cannot split; thin the path "
                             "(larger --step) or use another post-processor")

    def foreign_robot_note(self, job: PostJob) -> str:
        """A warning comment when the job was solved for a robot of another brand ('' otherwise)."""
        ctrl = (job.controller or "").lower()
        if not ctrl or not self.controller_keywords or any(k.lower() in ctrl for k in self.controller_keywords):
            return ""
        return (f"NOTE: joint values and configurations come from robot {job.robot} ({job.controller}); "
                f"for a {self.controller} robot re-run with a matching --robot before use")

    def part_ranges(self, n: int) -> list[tuple[int, int]]:
        """Point ranges of the parts called by main: points 1..n-1 (point 0 is main's joint move)."""
        lim = self.max_points_per_file
        if lim is None or n - 1 <= lim or not self.can_split:
            return []
        return [(a, min(a + lim, n)) for a in range(1, n, lim)]

    def render(self, job: PostJob) -> ProgramFiles:
        """Render the programs of ``job``; returns the file texts, writes nothing."""
        self.check(job)
        prep = self.prepare(job)
        n = len(job)
        ranges = self.part_ranges(n)
        main_name = self.identifier(job.program_name)
        main = Part(main_name, 0, 0, n if not ranges else 1)
        width = max(2, len(str(len(ranges))))
        parts = [Part(self.identifier(job.program_name, f"_P{k + 1:0{width}d}"), k + 1, a, b)
                 for k, (a, b) in enumerate(ranges)]
        main.body += self.program_start(main, prep)
        note = self.foreign_robot_note(job)
        if note:
            main.body += self.comment(note)
        main.body += self.tool(main, prep)
        main.body += self.frame(main, prep)
        main.body += self.comment(f"start: joint move to point 0 of {n}")
        main.body += self.joint_move(main, prep, 0)
        self._walk(main, prep, 1, main.stop)
        for part in parts:
            main.body += self.call(main, part)
            part.body += self.comment(f"points {part.start}..{part.stop - 1}")
            self._walk(part, prep, part.start, part.stop)
        main.body += self.program_end(main, prep)
        files: dict[str, str] = {}
        for part in [main] + parts:
            files.update(self.files(part, prep, is_main=part.index == 0))
        return ProgramFiles(files, self.name, self.main_file(main))

    def _walk(self, part: Part, prep: Prepared, start: int, stop: int) -> None:
        job = prep.job
        for i in range(start, stop):
            if i == start or job.pass_index[i] != job.pass_index[i - 1] or job.kind[i] != job.kind[i - 1]:
                part.body += self.comment(f"pass {job.pass_index[i]} {KIND_NAMES[job.kind[i]]} from point {i}")
            part.body += self.speed(part, prep, i)
            part.body += self.blending(part, prep, i)
            part.body += self.linear_move(part, prep, i)

    # ------------------------------------------------------------------ hooks (lists of lines)
    def program_start(self, main: Part, prep: Prepared) -> list:
        return []

    def program_end(self, main: Part, prep: Prepared) -> list:
        return []

    def tool(self, main: Part, prep: Prepared) -> list:
        return []

    def frame(self, main: Part, prep: Prepared) -> list:
        return []

    def speed(self, part: Part, prep: Prepared, i: int) -> list:
        """Lines setting the speed of the motion to point i (empty when unchanged)."""
        return []

    def blending(self, part: Part, prep: Prepared, i: int) -> list:
        """Lines setting the blending at point i (empty when unchanged)."""
        return []

    def joint_move(self, part: Part, prep: Prepared, i: int) -> list:
        raise NotImplementedError

    def linear_move(self, part: Part, prep: Prepared, i: int) -> list:
        raise NotImplementedError

    def comment(self, text: str) -> list:
        return []

    def call(self, main: Part, part: Part) -> list:
        raise NotImplementedError(f"{self.name} cannot split a program")

    def files(self, part: Part, prep: Prepared, is_main: bool) -> dict:
        """{file name: text} of one part (main or called)."""
        raise NotImplementedError

    def main_file(self, main: Part) -> str:
        raise NotImplementedError

    # ------------------------------------------------------------------ optional: reading back
    def read(self, files: dict, main: str):
        """Parse programs rendered by this post-processor back (``readers.ParsedProgram``)."""
        raise NotImplementedError(f"{self.name} has no reader")

    def status_problems(self, status: dict, q_rad: np.ndarray, config: int) -> list:
        """Where the configuration numbers of a target read back disagree with its joint values."""
        return []

    @classmethod
    def describe(cls) -> dict:
        return {"name": cls.name, "controller": cls.controller, "file_types": list(cls.file_types)}

    # ------------------------------------------------------------------ helpers for the brands
    @staticmethod
    def changed(part: Part, key: str, value) -> bool:
        """True (and remember ``value``) when ``value`` differs from the part's current ``key``."""
        if part.state.get(key) == value:
            return False
        part.state[key] = value
        return True
