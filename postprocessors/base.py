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
limits) and implements the required hooks (abstract methods) ``orientations``, ``move`` (one motion
instruction: a ``Motion`` with its kind, target, speed, blend radius and force), ``files`` (which
wraps the lines of a part into file texts) and ``main_file``; optional hooks are ``program_start``,
``program_end``, ``tool``, ``frame``, ``comment``, ``call`` (a brand that splits), ``force_on`` /
``force_resume`` / ``force_off`` (a brand with force control) and ``brand_data`` (the brand's own
per-motion numbers, e.g. KUKA's Status/Turn, kept typed in ``ProgramMotions.brand``).  A brand that
can be read back also implements ``read`` (see ``postprocessors.readers``).

Everything a post needs about the robot comes with the ``PostJob`` (controller, joint names,
program limits, base frame, and the robot model for the reconfiguration moves); the caller
passes the model (``PostJob.from_stages(..., robot_model=...)``), the posts never load it.
"""

from __future__ import annotations

import abc
import gc
import re
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from helmetcam.errors import InputError
from helmetcam.types import CONTACT, KIND_NAMES, ProgramFiles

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
    program_limits: the robot file's ``[program]`` table (``max_targets_per_file``,
                   ``max_lines_per_file``); empty: the post-processor's defaults.
    base_frame:    the robot model's root frame the poses are in: "base" (the controller's base) or
                   "base_link" (ROS; URScript poses are then turned 180 deg about z).
    robot_model:   the ``helmetcam.robot.models.RobotModel`` the joint values belong to (FK, IK,
                   configuration bits, limits; ``postprocessors.motions`` plans the reconfiguration
                   moves with it), or None for a hand-made job (every step then a plain move).
    approach_m, retract_m: the cell's approach / retract along the surface normal before the first
                   and after the last point, m (0: the program starts with a joint move to point 0).
    force:         ``helmetcam.robot.force.ForceSpec`` or None (no force control).
    contact_force_n: (N,) float64 force at each point along the tool z axis into the part, N
                   (0 on transitions and without force control).
    tilt_rad:      (N,) float64 tool tilt of each point from the surface normal, rad (a cell with a
                   tilt range: the disc's edge on the path), or None (no tilt); written into each
                   pass header comment.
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
    program_limits: dict = field(default_factory=dict)
    base_frame: str = "base"
    robot_model: object = None
    approach_m: float = 0.0
    retract_m: float = 0.0
    force: object = None
    contact_force_n: np.ndarray | None = None
    tilt_rad: np.ndarray | None = None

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
        f = np.zeros(n) if self.contact_force_n is None else self.contact_force_n
        object.__setattr__(self, "contact_force_n", _frozen(f, np.float64, (n,)))
        if self.tilt_rad is not None:
            object.__setattr__(self, "tilt_rad", _frozen(self.tilt_rad, np.float64, (n,)))

    def __len__(self) -> int:
        return len(self.T_base_tcp)

    @property
    def n_joints(self) -> int:
        return self.q_rad.shape[1]

    @property
    def has_force(self) -> bool:
        """True when the programs are to grind under force control."""
        return bool(self.force is not None and getattr(self.force, "active", False) and self.contact_force_n.any())

    @property
    def T_scan_tcp(self) -> np.ndarray:
        """(N, 4, 4) tool poses in the scan (work-object) frame, m."""
        return np.linalg.inv(self.T_base_scan) @ self.T_base_tcp

    @classmethod
    def from_stages(cls, toolpath, trajectory, cell_summary: dict | None = None, *, robot_model,
                    use_fk: bool = True, force_n: float | None = None, **overrides) -> "PostJob":
        """A job from the plan stage's ``ToolPath`` (scan frame) and the robot stage's ``JointTrajectory``.

        cell_summary: the robot stage's ``summary["cell"]`` (robot, controller, T_base_scan,
        T_flange_tcp, tool_mass_kg, tool_cog_m, ...); missing keys fall back to the trajectory.
        robot_model: the trajectory's ``RobotModel`` (controller, program limits, base frame, FK and
        IK), or None (a job without a robot model: no FK, no lifted reconfigurations).

        Positions and tool axes are the plan's (``T_base_scan @ toolpath pose``).  The robot stage
        may turn the tool about its own axis (a disc grinder is symmetric; the angle gamma is chosen
        per point for reach), so with ``use_fk`` and a robot model the rotation of each
        target is taken from FK of the chosen joints: the written targets are then exactly the poses
        the joint values (and so S/T, confdata) belong to.  An FK pose whose position or tool axis
        disagrees with the plan (> 0.05 mm or 0.05 deg) means the two files do not belong together:
        InputError.  The cell summary's ``force`` (and ``force_n``, N, overriding its force) gives
        the contact force per row (``helmetcam.robot.force.force_profile``).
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
        model = robot_model
        T_base_tcp = T_base_scan @ T_scan_tcp
        tilt = None
        if use_fk and model is not None:
            T_plan = T_base_tcp
            T_base_tcp = _with_chosen_tool_angle(model, robot, trajectory.q_rad, T_flange_tcp, T_plan,
                                                 tilt_rad=np.deg2rad(cell.get("tilt_deg", (0.0, 0.0))))
            if "tilt_deg" in cell:            # a tilted cell: the tool axis's angle from the normal
                tilt = np.arccos(np.clip(np.sum(T_base_tcp[:, :3, 2] * T_plan[:, :3, 2], axis=1), -1.0, 1.0))
        kw = dict(T_base_tcp=T_base_tcp, kind=toolpath.kind, pass_index=toolpath.pass_index,
                  q_rad=trajectory.q_rad, config=trajectory.config, tcp_speed_mps=trajectory.tcp_speed_mps,
                  t_s=trajectory.t_s, joint_names=trajectory.joint_names, robot=robot,
                  controller=str(cell.get("controller") or (model.controller if model is not None else "")),
                  T_flange_tcp=T_flange_tcp, T_base_scan=T_base_scan,
                  tool_mass_kg=float(cell.get("tool_mass_kg", 1.0)),
                  tool_cog_m=np.asarray(cell.get("tool_cog_m", [0.0, 0.0, 0.0]), np.float64),
                  feed_mps=float(cell.get("feed_mps", toolpath.feed_mps)), tilt_rad=tilt)
        if "blend_mm" in cell:
            kw["blend_m"] = float(cell["blend_mm"]) * MM
        for key in ("approach_m", "retract_m"):
            if isinstance(cell.get(key), (int, float)):
                kw[key] = float(cell[key])
        if model is not None:
            table = model.meta.get("program", {})
            kw.update(program_limits=dict(table) if isinstance(table, dict) else {},
                      base_frame=str(model.base_frame), robot_model=model)
        from helmetcam.robot.force import ForceSpec, force_profile
        spec = ForceSpec.from_summary(cell.get("force")).with_force(force_n)
        if spec.active:
            kw["force"] = spec
            kw["contact_force_n"] = force_profile(toolpath.positions_m, toolpath.kind, toolpath.pass_index, spec)
        kw.update(overrides)
        return cls(**kw)


FK_POS_TOL_M = 0.05e-3
FK_AXIS_TOL_RAD = 0.05 * np.pi / 180.0


def _with_chosen_tool_angle(model, robot: str, q_rad: np.ndarray, T_flange_tcp: np.ndarray,
                            T_plan: np.ndarray, tilt_rad=(0.0, 0.0)) -> np.ndarray:
    """(N, 4, 4) planned poses with their rotation replaced by FK(q) @ T_flange_tcp (see from_stages).

    model: the robot model (``fk``); ``T_plan`` comes back unchanged when its joints do not match q.
    tilt_rad: the cell's tool tilt range (lo, hi): the FK tool axis may then lean that far from the
    planned one (the disc's edge on the path, ``helmetcam.robot.feasibility``); the written rotation
    is the tilted one.
    """
    if model.n_joints != q_rad.shape[1]:
        return T_plan
    T_fk = np.asarray(model.fk(q_rad)).reshape(-1, 4, 4) @ T_flange_tcp
    dp = np.linalg.norm(T_fk[:, :3, 3] - T_plan[:, :3, 3], axis=1)
    cos_axis = np.clip(np.sum(T_fk[:, :3, 2] * T_plan[:, :3, 2], axis=1), -1.0, 1.0)
    da = np.arccos(cos_axis)
    bad = np.flatnonzero((dp > FK_POS_TOL_M) | (da > tilt_rad[1] + FK_AXIS_TOL_RAD)
                         | (da < tilt_rad[0] - FK_AXIS_TOL_RAD))
    if len(bad):
        i = int(bad[0])
        raise InputError(f"the joint values do not reach the tool path at {len(bad)} row(s) (first row {i}: "
                         f"{dp[i] * 1e3:.3f} mm, tool axis {np.degrees(da[i]):.3f} deg off); the trajectory "
                         f"does not belong to this tool path or robot {robot!r}: run the robot stage again")
    out = np.array(T_plan)
    out[:, :3, :3] = T_fk[:, :3, :3]
    return out


def job_from_output(out_dir, robot_model, force_n: float | None = None, **overrides) -> PostJob:
    """Rebuild the ``PostJob`` of a finished run from OUT/toolpath.csv, OUT/trajectory.csv, OUT/report.json.

    robot_model: the ``RobotModel`` of the run's robot whose job it is (``load_robot(name)``); for
    a run with several robots its results are OUT/robots/<robot>/trajectory.csv and report.json
    ``robots.<robot>.cell``, else the top-level trajectory and cell.

    The speed arriving at each point is the column ``tcp_speed_mps`` of trajectory.csv when present,
    else the segment length over its duration; the configuration bits are the column ``config`` when
    present, else the robot model's (``config_bits``).
    """
    import csv

    from helmetcam.io import read_report, read_toolpath_csv, read_trajectory_csv
    from helmetcam.types import JointTrajectory

    out = Path(out_dir)
    report = read_report(out)
    traj_path = out / "trajectory.csv"
    cell_src = report.get("cell") or {}
    robot = robot_model.name
    if "robots" in report:
        entry = (report.get("robots") or {}).get(robot)
        if entry is None:
            raise InputError(f"{out}/report.json: no results for robot {robot!r}; run `helmetcam run --robot {robot}`")
        cell_src = entry.get("cell") or {}
        traj_path = out / entry.get("trajectory", f"robots/{robot}/trajectory.csv")
    cell = {k: v for k, v in dict(cell_src).items() if v is not None}
    if not cell.get("robot"):
        raise InputError(f"{out}/report.json: no 'cell' with the robot; run `helmetcam run` for this folder")
    if cell["robot"] != robot:
        raise InputError(f"{out}/report.json: the run's robot is {cell['robot']!r}, not {robot!r}; "
                         "give the run's robot")
    if "T_base_scan" not in cell:
        raise InputError(f"{out}/report.json: the cell has no T_base_scan (placement); run `helmetcam run` again")
    feed = float(cell.get("feed_mps", 0.02) or 0.02)
    tp = read_toolpath_csv(out / "toolpath.csv", feed_mps=feed)
    tr = read_trajectory_csv(traj_path)
    if len(tp) != len(tr.t_s) or not (np.array_equal(tp.pass_index, tr.pass_index)
                                      and np.array_equal(tp.kind, tr.kind)):
        raise InputError(f"{out}: toolpath.csv and trajectory.csv do not match row by row; run the job again")
    with traj_path.open(newline="") as fh:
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
    names = tuple(cell.get("joint_names") or robot_model.joint_names)
    if len(names) != tr.q_rad.shape[1] or robot_model.n_joints != tr.q_rad.shape[1]:
        raise InputError(f"{out}/trajectory.csv has {tr.q_rad.shape[1]} joint columns but robot {cell['robot']!r} "
                         f"has {robot_model.n_joints} joints; run the job again")
    if rows and "config" in rows[0]:
        config = np.array([int(r["config"]) for r in rows], np.int16)
    else:
        config = np.asarray(robot_model.config_bits(tr.q_rad)).astype(np.int16)
    traj = JointTrajectory(tr.t_s, tr.q_rad, tr.pass_index, tr.kind, names, cell["robot"], speed, config,
                           np.asarray(cell.get("T_base_scan", np.eye(4))),
                           np.asarray(cell.get("T_flange_tcp", np.eye(4))))
    return PostJob.from_stages(tp, traj, cell, robot_model=robot_model, force_n=force_n, **overrides)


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


_CONVERSION = re.compile(r"%(?:\.(\d+)f|d)")


def fmt_table(template: str, *columns) -> list[str]:
    """``template % row`` for every row of the columns, the %.Nf numbers written as ``fmt`` writes
    them (no '-0.000'): one string per row, all rows formatted in one operation.

    template: a printf-style line with one ``%.Nf`` or ``%d`` per column (no other conversions,
    a literal % as %%, no newline); columns: (N,) numbers each.  Returns N strings.
    """
    specs = _CONVERSION.findall(template)
    if len(specs) != len(columns) or "\n" in template or template.count("%") - 2 * template.count("%%") != len(specs):
        raise ValueError(f"fmt_table: {template!r} needs one %.Nf or %d per column ({len(columns)} given)")
    n = len(columns[0]) if columns else 0
    table = np.empty((n, len(columns)), np.float64)
    for k, (dec, col) in enumerate(zip(specs, columns)):
        x = np.asarray(col, np.float64).reshape(-1)
        if len(x) != n:
            raise ValueError("fmt_table: the columns differ in length")
        if dec:                      # a negative that rounds to zero is written as 0.000
            d = int(dec)
            x = x.copy()
            for i in np.flatnonzero(np.signbit(x) & (x > -(10.0 ** -d))).tolist():
                if not (f"%.{d}f" % x[i]).strip("-0."):
                    x[i] = 0.0
        else:
            x = np.trunc(x)
        table[:, k] = x
    if n == 0:
        return []
    if len(columns) == 1 and n > 64:       # one column (a speed, a blend radius): its distinct values once
        values, inverse = np.unique(table[:, 0], return_inverse=True)
        if 4 * len(values) < n:
            texts = ((template + "\n") * len(values) % tuple(values.tolist())).split("\n")[:-1]
            return [texts[j] for j in inverse.reshape(-1).tolist()]
    flat = table.reshape(-1).tolist()
    return ((template + "\n") * n % tuple(flat)).split("\n")[:-1]


def joint_move_texts(prep, spec: str) -> tuple:
    """(N,) the joint values of the joint moves (and of motion 0, where a program starts) as
    ``fmt_table(",".join([spec] * J))`` writes them, one string per motion, '' for the other motions.
    spec: one joint's printf-style conversion with its text, e.g. "%.5f" or "A{j} %.5f" (j: 1-based axis)."""
    texts = [""] * len(prep)
    jm = np.flatnonzero(prep.joint | (np.arange(len(prep)) == 0))
    q = prep.q[jm]
    template = ",".join(spec.replace("{j}", str(j + 1)) for j in range(q.shape[1]))
    for i, text in zip(jm.tolist(), fmt_table(template, *q.T)):
        texts[i] = text
    return tuple(texts)


def text_codes(texts) -> np.ndarray:
    """(N,) int64 codes of N texts: equal codes for equal texts."""
    index = {t: k for k, t in enumerate(dict.fromkeys(texts))}
    return np.fromiter(map(index.__getitem__, texts), np.int64, len(texts))


def distinct(codes: np.ndarray) -> int:
    """How many different values the (K,) non-negative int codes hold."""
    return int(np.count_nonzero(np.bincount(codes))) if len(codes) else 0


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
    state:  what the brand remembers inside this unit: the modal values last written (``changed``),
            the data already declared.
    """

    name: str
    index: int
    start: int
    stop: int
    body: list = field(default_factory=list)
    decls: list = field(default_factory=list)
    state: dict = field(default_factory=dict)


class Motion(NamedTuple):
    """One motion instruction as the ``move`` hook gets it: what to move to, how, how fast
    (an immutable record, made once per render for every motion: ``ProgramMotions.motion``).

    index:  the motion's number in ``ProgramMotions`` (``start``: motion 0, the program's first
            move, a joint move from wherever the robot stands, with the brand's own start speed).
    row:    the path row it goes to (-1: a motion inserted by ``plan_motions``).
    joint:  a joint move (True) or a linear move (False).
    kind:   CONTACT (0) / TRANSITION (1) of the target; pass_index: its pass.
    speed:  speed arriving, controller speed unit; blend: blend radius, controller length unit
            (0: exact stop).
    force_n: the contact force along the tool z, N (0: no force control on this motion);
    force_first / force_last: the first / last motion of a pass under force.
    motions: the ``ProgramMotions`` it belongs to; its rows give the properties
    pos (3,), rot (3, 3), ori (k,), q (J,): the target in controller units (see ``ProgramMotions``).
    """

    index: int
    row: int
    joint: bool
    kind: int
    pass_index: int
    speed: float
    blend: float
    force_n: float
    force_first: bool
    force_last: bool
    motions: object

    @property
    def start(self) -> bool:
        return self.index == 0

    def __repr__(self) -> str:
        return (f"Motion(index={self.index}, row={self.row}, joint={self.joint}, kind={self.kind}, "
                f"pass_index={self.pass_index}, speed={self.speed:g}, blend={self.blend:g}, force_n={self.force_n:g})")

    pos = property(lambda self: self.motions.pos[self.index], doc="(3,) target position")
    rot = property(lambda self: self.motions.rot[self.index], doc="(3, 3) target rotation")
    ori = property(lambda self: self.motions.ori[self.index], doc="(k,) target orientation, the brand's numbers")
    q = property(lambda self: self.motions.q[self.index], doc="(J,) joint values")


@dataclass(frozen=True, eq=False)
class ProgramMotions:
    """The motions of a job in controller units, computed once per render (``PostProcessor.prepare``).

    pos:    (N, 3) target positions in the program's target frame, controller length unit.
    rot:    (N, 3, 3) target rotations in the program's target frame.
    ori:    (N, k) orientations in the brand's representation (``orientations`` hook).
    q:      (N, J) joint values in the controller's angle unit.
    speed:  (N,) speed arriving at each point, controller speed unit.
    blend:  (N,) blend radius at each point, controller length unit (0 = exact stop).
    T_target: (N, 4, 4) the target poses in the target frame, m.

    The rows are the motions of the program (``postprocessors.motions.plan_motions``): the path
    points in order, without zero-length moves, with the lift / joint-move targets of the
    reconfigurations inserted.  ``row`` (N,) is the path row of each motion (-1: an inserted one),
    ``joint`` (N,) bool a joint move, ``kind``, ``pass_index``, ``config`` (N,) as in the job;
    ``motions`` is the ``MotionPlan`` itself.  ``force`` (N,) the contact force of each motion, N
    (0: no force control), ``force_first`` / ``force_last`` (N,) bool the first / last motion of a
    pass under force.  ``brand``: the brand's own per-motion data (``PostProcessor.brand_data``, a
    small dataclass such as KUKA's ``StatusTurn``), None for a brand without any.
    """

    job: PostJob
    pos: np.ndarray
    rot: np.ndarray
    ori: np.ndarray
    q: np.ndarray
    speed: np.ndarray
    blend: np.ndarray
    T_target: np.ndarray
    motions: object
    row: np.ndarray
    joint: np.ndarray
    kind: np.ndarray
    pass_index: np.ndarray
    config: np.ndarray
    force: np.ndarray
    force_first: np.ndarray
    force_last: np.ndarray
    brand: object = None
    items: tuple = ()

    def __len__(self) -> int:
        return len(self.pos)

    def motion(self, i: int) -> Motion:
        """Motion i as the ``move`` hook gets it (from ``items`` once ``prepare`` has made them)."""
        if self.items:
            return self.items[i]
        return Motion(i, int(self.row[i]), bool(self.joint[i]), int(self.kind[i]), int(self.pass_index[i]),
                      float(self.speed[i]), float(self.blend[i]), float(self.force[i]), bool(self.force_first[i]),
                      bool(self.force_last[i]), self)

    def with_items(self) -> "ProgramMotions":
        """This with ``items``: the ``Motion`` of every row, made in one go (Python numbers)."""
        n = len(self)
        cols = zip(range(n), self.row.tolist(), self.joint.tolist(), self.kind.tolist(), self.pass_index.tolist(),
                   self.speed.tolist(), self.blend.tolist(), self.force.tolist(), self.force_first.tolist(),
                   self.force_last.tolist(), [self] * n)
        new = tuple.__new__
        return replace(self, items=tuple([new(Motion, c) for c in cols]))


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


REASON_TEXT = {"lift": "configuration change: lift along the tool axis, joint move to the new posture, lower",
               "chain": "large joint motion: joint moves through the transition's points",
               "jump": "configuration change: joint move"}


class PostProcessor(abc.ABC):
    """Base class of all post-processors.  Subclasses set the attributes and implement the hooks
    (the abstract ones at least: ``orientations``, ``move``, ``files``, ``main_file``)."""

    name: str = ""
    controller: str = ""
    file_types: tuple = ()
    length_unit_m: float = MM          # controller length unit in metres
    speed_unit_mps: float = MM         # controller speed unit in m/s
    angle_unit: str = "deg"            # "deg" or "rad"
    blend_quantum: float = 0.01        # blend radii are floored to this (controller length unit)
    max_identifier: int = 32
    name_reserve: int = 0              # characters a brand appends to part names (e.g. a routine suffix)
    max_points_per_file: int | None = None   # motion targets per file (None: no limit); robot.toml
                                             # [program] max_targets_per_file overrides it
    max_lines_per_file: int | None = None    # lines per file (None: no limit); robot.toml
                                             # [program] max_lines_per_file overrides it
    standalone_parts: bool = False     # parts are programs run one after another (no calls)
    supports_force: bool = False       # the brand writes force-controlled passes (force_on/_off hooks, move)
    can_split: bool = True
    min_speed_mps: float = 0.001
    n_joints: int | None = None        # joints the controller format takes (None: any)
    controller_keywords: tuple = ()    # words naming this brand in a robot's controller string

    def __init__(self, max_points_per_file: int | None = None, max_lines_per_file: int | None = None):
        """``max_points_per_file`` / ``max_lines_per_file`` override the brand's limits per file (e.g. a
        smaller controller memory); the registry creates post-processors with the defaults.  A limit
        given here (or set on the instance) wins over the robot file's; the class default does not."""
        for key, v in (("max_points_per_file", max_points_per_file), ("max_lines_per_file", max_lines_per_file)):
            if v is not None:
                if int(v) < 1:
                    raise InputError(f"{self.name}: {key} must be >= 1, got {v}")
                setattr(self, key, int(v))

    # ------------------------------------------------------------------ shared work
    def identifier(self, name: str, suffix: str = "") -> str:
        """``name + suffix`` sanitised and cut to ``max_identifier`` (the suffix always kept)."""
        base = sanitize_identifier(name, self.max_identifier - self.name_reserve - len(suffix))
        return base + suffix

    def target_poses(self, job: PostJob, T_base_tcp: np.ndarray | None = None) -> np.ndarray:
        """(N, 4, 4) the poses ``T_base_tcp`` (default: the job's) in the frame targets are written in
        (default: the work-object/scan frame), m."""
        T = job.T_base_tcp if T_base_tcp is None else T_base_tcp
        return np.linalg.inv(job.T_base_scan) @ T

    @abc.abstractmethod
    def orientations(self, R: np.ndarray) -> np.ndarray:
        """(N, 3, 3) -> (N, k) the brand's orientation numbers."""

    def to_length(self, x_m):
        return np.asarray(x_m) / self.length_unit_m

    def to_angle(self, a_rad):
        return np.degrees(a_rad) if self.angle_unit == "deg" else np.asarray(a_rad)

    def to_speed(self, v_mps):
        return np.asarray(v_mps) / self.speed_unit_mps

    def prepare(self, job: PostJob) -> ProgramMotions:
        from .motions import plan_motions
        mp = plan_motions(job)
        T = self.target_poses(job, mp.T_base_tcp)
        speed_mps = np.maximum(mp.tcp_speed_mps, self.min_speed_mps)
        r = blend_radii_m(mp.T_base_tcp[:, :3, 3], job.blend_m)
        r[mp.joint] = 0.0                                   # exact stops at joint moves ...
        r[np.flatnonzero(mp.joint[1:])] = 0.0               # ... and before them
        force = np.where(mp.row >= 0, job.contact_force_n[np.maximum(mp.row, 0)], 0.0)
        force[mp.joint | (mp.kind != 0)] = 0.0
        on = force > 0
        first = on & ~np.r_[False, on[:-1] & (mp.pass_index[1:] == mp.pass_index[:-1])]
        last = on & ~np.r_[on[1:] & (mp.pass_index[1:] == mp.pass_index[:-1]), False]
        r[last] = 0.0                                       # force control starts and ends at exact stops
        r[np.flatnonzero(first[1:])] = 0.0
        blend = np.floor(self.to_length(r) / self.blend_quantum + 1e-9) * self.blend_quantum
        prep = ProgramMotions(job, self.to_length(T[:, :3, 3]), T[:, :3, :3], self.orientations(T[:, :3, :3]),
                              self.to_angle(mp.q_rad), self.to_speed(speed_mps), blend, T, motions=mp,
                              row=mp.row, joint=mp.joint, kind=mp.kind, pass_index=mp.pass_index,
                              config=mp.config, force=force, force_first=first, force_last=last)
        return replace(prep, brand=self.brand_data(prep)).with_items()

    def brand_data(self, prep: ProgramMotions):
        """The brand's own per-motion data (a small frozen dataclass of (N,) arrays computed from
        ``prep``, e.g. KUKA's Status/Turn), kept as ``prep.brand``; None: the brand has none."""
        return None

    def limits_for(self, job: PostJob) -> tuple[int | None, int | None]:
        """(targets, lines) per file: the robot file's ``[program]`` values, else the brand's."""
        out = []
        for attr, key in (("max_points_per_file", "max_targets_per_file"), ("max_lines_per_file", "max_lines_per_file")):
            v = getattr(self, attr)
            if attr not in vars(self) and key in job.program_limits:
                v = job.program_limits[key]
                if isinstance(v, bool) or not isinstance(v, int) or v < 2:
                    raise InputError(f"robot {job.robot}: robot.toml [program] {key} = {v!r} must be an integer >= 2; "
                                     "fix the robot file")
            out.append(v)
        return out[0], out[1]

    def check(self, job: PostJob) -> None:
        """Raise InputError for a job this controller cannot take."""
        if len(job) < 1:
            raise InputError("the job has no points; plan a tool path first")
        if not (np.isfinite(job.T_base_tcp).all() and np.isfinite(job.q_rad).all()):
            raise InputError("the job has NaN poses or joint values; run the robot stage again")
        problem = self.foreign_robot_problem(job)
        if problem:
            raise InputError(problem)
        problem = self.force_problem(job.force) if job.has_force else ""
        if problem:
            raise InputError(problem)
        if self.n_joints is not None and job.n_joints != self.n_joints:
            raise InputError(f"{self.name}: {self.controller} programs take {self.n_joints} joints but robot "
                             f"{job.robot!r} has {job.n_joints}; use a post-processor for that robot")
        lim = self.limits_for(job)[0]
        if lim is not None and not self.can_split and len(job) > lim:
            raise InputError(f"{self.name}: the path has {len(job)} points but {self.controller} takes at most "
                             f"{lim} per program and this post-processor cannot split; thin the path "
                             "(larger --step) or use another post-processor")

    @classmethod
    def force_problem(cls, force) -> str:
        """Why this brand cannot write force-controlled programs with ``force`` (an active
        ``helmetcam.robot.force.ForceSpec``), or '' (checked before any long work and in ``check``)."""
        if cls.supports_force:
            return ""
        return (f"post-processor {cls.name} cannot write force-controlled programs ({cls.controller}); leave out "
                "--force-n / [process] contact_force_n for it, or use a post-processor with force support")

    @classmethod
    def writes_for(cls, controller: str) -> bool:
        """True when this post-processor writes programs for a robot whose controller is ``controller``
        (a brand without ``controller_keywords`` is generic and writes for any robot)."""
        ctrl = (controller or "").lower()
        return not ctrl or not cls.controller_keywords or any(k.lower() in ctrl for k in cls.controller_keywords)

    def foreign_robot_problem(self, job: PostJob) -> str:
        """Why this post-processor must not write ``job`` (a robot of another controller family), or ''."""
        if self.writes_for(job.controller):
            return ""
        return (f"post-processor {self.name} writes {self.controller} programs but robot {job.robot} has a "
                f"{job.controller} controller; use --post auto, or a robot of that family (--robot)")

    def part_ranges(self, prep: ProgramMotions, lim: int | None = None) -> list[tuple[int, int]]:
        """Motion ranges of the parts called by main: motions 1..M-1 (motion 0 is main's joint move),
        at most ``lim`` (default: the job's target limit) each, cut where a pass ends when one ends
        in the second half of the range."""
        n = len(prep)
        if lim is None:
            lim = self.limits_for(prep.job)[0]
        if lim is None or n - 1 <= lim or not self.can_split:
            return []
        starts = np.flatnonzero(np.r_[False, prep.pass_index[1:] != prep.pass_index[:-1]])
        out, a = [], 1
        while a < n:
            b = min(a + lim, n)
            if b < n:
                cut = starts[(starts > a + lim // 2) & (starts <= b)]
                if len(cut):
                    b = int(cut[-1])
            out.append((a, b))
            a = b
        return out

    def render(self, job: PostJob) -> ProgramFiles:
        """Render the programs of ``job``; returns the file texts, writes nothing.

        Parts hold at most the target limit; when a file comes out longer than the line limit, the
        target limit is lowered in proportion and the job rendered again.  A brand that can count
        the lines of its files (``_walk_size``) goes through those steps by counting and renders once.
        """
        self.check(job)
        enabled = gc.isenabled()
        gc.disable()          # ~10^5 small objects made and kept (texts, motions), no cycles to collect
        try:
            return self._render_all(job)
        finally:
            if enabled:
                gc.enable()

    def _render_all(self, job: PostJob) -> ProgramFiles:
        prep = self.prepare(job)
        lim, max_lines = self.limits_for(job)
        lim = self._counted_limit(prep, lim, max_lines)
        for _ in range(12):
            pf, most = self._render(prep, lim)
            longest = max(t.count("\n") for t in pf.files.values())
            if max_lines is None or longest <= max_lines:
                return pf
            lim = self._lower_limit(prep, lim, most, longest, max_lines)
            if lim is None:
                break
        raise InputError(f"{self.name}: a program file has {longest} lines but robot {job.robot} takes at most "
                         f"{max_lines} per file; raise [program] max_lines_per_file in its robot.toml")

    def _lower_limit(self, prep: ProgramMotions, lim: int | None, most: int, longest: int,
                     max_lines: int) -> int | None:
        """The target limit to try after a render at ``lim`` whose longest file has ``longest`` lines
        (its largest part ``most`` motions), or None (no lower limit helps)."""
        new = int((max_lines - 40) * most / longest)      # lines grow with the targets of a file
        if not self.can_split or (lim is not None and new >= lim) or new < 2:
            new = (lim or len(prep)) // 2
        if not self.can_split or new < 2:
            return None
        return new

    def _counted_limit(self, prep: ProgramMotions, lim: int | None, max_lines: int | None) -> int | None:
        """The target limit ``render``'s retries end with, found by counting the lines of each try's
        files (``_file_lines``) instead of rendering them; ``lim`` when the brand cannot count."""
        if max_lines is None or not self.can_split:
            return lim
        cache: dict = {}
        for _ in range(12):
            counted = self._file_lines(prep, self.part_ranges(prep, lim), cache)
            if counted is None:
                return lim
            longest, most = counted
            if longest <= max_lines:
                return lim
            new = self._lower_limit(prep, lim, most, longest, max_lines)
            if new is None:
                return lim
            lim = new
        return lim

    def _parts(self, prep: ProgramMotions, ranges: list) -> tuple[Part, list]:
        """(main, the parts it calls or that follow it) of a render with these part ranges, empty."""
        job = prep.job
        main = Part(self.identifier(job.program_name), 0, 0, len(prep) if not ranges else 1)
        width = max(2, len(str(len(ranges))))
        parts = [Part(self.identifier(job.program_name, f"_P{k + 1:0{width}d}"), k + 1, a, b)
                 for k, (a, b) in enumerate(ranges)]
        if ranges and self.standalone_parts:   # the first part is the main program itself
            main.stop = ranges[0][1]
            parts = parts[1:]
        return main, parts

    def _head(self, part: Part, prep: ProgramMotions) -> list:
        """The lines a part starts with, before its motions (main: up to its first move)."""
        lines = []
        if part.index == 0 or self.standalone_parts:
            lines += self.program_start(part, prep)
            lines += self.tool(part, prep)
            lines += self.frame(part, prep)
        if part.index == 0:
            lines += self.comment(f"start: joint move to point 0 of {len(prep.job)}")
            lines += self.move(part, prep, prep.motion(0))
        else:
            lines += self.comment(f"motions {part.start}..{part.stop - 1}")
        return lines

    def _file_lines(self, prep: ProgramMotions, ranges: list, cache: dict) -> tuple[int, int] | None:
        """(lines of the longest file, motions of the largest part) that ``_render`` writes with these
        part ranges, counted without rendering the motions (``_walk_size``), or None when the brand
        cannot count them.  cache: a dict kept over the tries of one render."""
        main, parts = self._parts(prep, ranges)
        longest = 0
        for part in [main] + parts:
            part.body = self._head(part, prep)
            size = self._walk_size(prep, part.start + (part.index == 0), part.stop, bool(ranges), cache)
            if size is None:
                return None
            if part.index == 0 and not self.standalone_parts:
                for p in parts:
                    part.body += self.call(part, p)
            if part.index == 0 or self.standalone_parts:
                part.body += self.program_end(part, prep)
            body, decls = part.body, part.decls

            def lines(n_body, n_decls):             # with one-line stand-ins for the counted lines
                part.body, part.decls = body + ["x"] * n_body, decls + ["x"] * n_decls
                return np.array([t.count("\n") for t in self.files(part, prep, is_main=part.index == 0).values()])
            nb, nd = size
            if nb < 2 or nd < 2:
                counts = lines(nb, nd)
            else:                                   # each line is one line of one file
                one = lines(1, 1)
                counts = one + (nb - 1) * (lines(2, 1) - one) + (nd - 1) * (lines(1, 2) - one)
            longest = max(longest, int(counts.max()))
        return longest, max(p.stop - p.start for p in [main] + parts)

    def _walk_size(self, prep: ProgramMotions, start: int, stop: int, end_exact: bool,
                   cache: dict) -> tuple[int, int] | None:
        """(body lines, declarations) that ``_walk(part, prep, start, stop)`` adds to a part the head
        lines (``_head``) were written into, or None: the brand cannot count them (``render`` then
        renders each try).  end_exact: motion stop - 1 is written as an exact stop (the end of a part
        of a split program).  cache: a dict kept over the tries of one render."""
        return None

    def _walk_common(self, prep: ProgramMotions, start: int, stop: int, cache: dict) -> tuple[int, int]:
        """(comment lines, calls of ``force_on`` and ``force_off``) of ``_walk(part, prep, start, stop)``,
        start >= 1: pass headers and the reasons of inserted motions (``comment`` writing one line
        each); a call at the first and at the last motion of each pass under force (not standalone)."""
        c = cache.get("walk")
        if c is None:
            pis, kinds, why = prep.pass_index, prep.kind, prep.motions.reason
            header = np.r_[True, (pis[1:] != pis[:-1]) | (kinds[1:] != kinds[:-1])]
            chain = why == "chain"
            note = (why == "lift") | (why == "jump") | (chain & ~np.r_[False, chain[:-1]])
            c = cache["walk"] = tuple(np.r_[0, np.cumsum(x)] for x in (header, note, prep.force_first.astype(np.int64) + prep.force_last))
        if stop <= start:
            return 0, 0
        header, note, force = c
        return (1 + int(header[stop] - header[start + 1]) + int(note[stop] - note[start]),
                int(force[stop] - force[start]))

    @staticmethod
    def _blended(blended: np.ndarray, start: int, stop: int, end_exact: bool) -> np.ndarray:
        """(stop - start,) bool: ``blended[start:stop]`` with the last motion an exact stop when ``end_exact``."""
        b = blended[start:stop].copy()
        if end_exact and len(b):
            b[-1] = False
        return b

    def _render(self, prep: ProgramMotions, lim: int | None) -> tuple[ProgramFiles, int]:
        """The files with parts of at most ``lim`` motions, and the most motions a file holds."""
        job = prep.job
        ranges = self.part_ranges(prep, lim)
        main, parts = self._parts(prep, ranges)
        if ranges:   # every part ends with an exact stop
            ends = [b - 1 for _, b in ranges]
            blend = np.array(prep.blend)
            blend[ends] = 0.0
            items = list(prep.items)
            for e in ends if items else ():
                items[e] = items[e]._replace(blend=0.0)
            prep = replace(prep, blend=blend, items=tuple(items))
        main.body += self._head(main, prep)
        self._walk(main, prep, 1, main.stop)
        for part in parts:
            if not self.standalone_parts:
                main.body += self.call(main, part)
            part.body += self._head(part, prep)
            self._walk(part, prep, part.start, part.stop)
            if self.standalone_parts:
                part.body += self.program_end(part, prep)
        main.body += self.program_end(main, prep)
        files: dict[str, str] = {}
        for part in [main] + parts:
            files.update(self.files(part, prep, is_main=part.index == 0))
        sizes = [main.stop - main.start] + [p.stop - p.start for p in parts]
        return ProgramFiles(files, self.name, self.main_file(main)), max(sizes)

    def _walk(self, part: Part, prep: ProgramMotions, start: int, stop: int) -> None:
        lo = max(start - 1, 0)                    # the columns as Python lists from the motion before start
        pis, kinds = prep.pass_index[lo:stop].tolist(), prep.kind[lo:stop].tolist()
        reasons = prep.motions.reason[lo:stop].tolist()
        body, comment, move, standalone = part.body, self.comment, self.move, self.standalone_parts
        items = prep.items
        for i in range(start, stop):
            k = i - lo
            if i == start or pis[k] != pis[k - 1] or kinds[k] != kinds[k - 1]:
                row = int(prep.row[i])
                at = f"point {row}" if row >= 0 else f"motion {i}"
                body += comment(f"pass {pis[k]} {KIND_NAMES[kinds[k]]} from {at}" + self._tilt_note(prep, i))
            why = reasons[k]
            if why and (why in ("lift", "jump") or (why == "chain" and reasons[k - 1] != "chain")):
                body += comment(REASON_TEXT[why])
            m = items[i] if items else prep.motion(i)
            under_force = m.force_n > 0
            if m.force_first:
                body += self.force_on(part, prep, m)
            elif under_force and i == start and standalone:
                body += self.force_resume(part, prep, m)
            body += move(part, prep, m)
            if m.force_last or (under_force and i == stop - 1 and standalone):
                body += self.force_off(part, prep, m)

    @staticmethod
    def _tilt_note(prep: ProgramMotions, i: int) -> str:
        """", tool tilt X deg" for the header of a contact pass of a tilted job (the tilt is
        constant per pass: the one at the pass's first path row), else ""."""
        tilt = prep.job.tilt_rad
        if tilt is None or prep.kind[i] != CONTACT or prep.row[i] < 0:
            return ""
        return f", tool tilt {np.rad2deg(tilt[prep.row[i]]):.1f} deg"

    # ------------------------------------------------------------------ hooks (lists of lines)
    def program_start(self, main: Part, prep: ProgramMotions) -> list:
        return []

    def program_end(self, main: Part, prep: ProgramMotions) -> list:
        return []

    def tool(self, main: Part, prep: ProgramMotions) -> list:
        return []

    def frame(self, main: Part, prep: ProgramMotions) -> list:
        return []

    @abc.abstractmethod
    def move(self, part: Part, prep: ProgramMotions, m: Motion) -> list:
        """Lines of one motion instruction: ``m`` carries the kind (``m.joint``, ``m.kind``), the
        target, the speed, the blend radius and, under force control, the force (``m.force_n``).
        ``m.start``: the program's first move (a joint move).  Modal values (a speed written only
        when it changes) are kept with ``changed(part, key, value)``."""

    def comment(self, text: str) -> list:
        return []

    # force control (a brand with ``supports_force = True``): around every pass under force; the
    # motions in between come to ``move`` with ``m.force_n > 0``
    def force_on(self, part: Part, prep: ProgramMotions, m: Motion) -> list:
        """Lines before motion ``m``, the first contact point of a pass under force (``m.force_n`` N)."""
        raise NotImplementedError(f"{self.name} has no force control")

    def force_resume(self, part: Part, prep: ProgramMotions, m: Motion) -> list:
        """Lines at the start of a standalone part that begins inside a pass under force."""
        return self.force_on(part, prep, m)

    def force_off(self, part: Part, prep: ProgramMotions, m: Motion) -> list:
        """Lines after motion ``m``, the last contact point of a pass under force."""
        raise NotImplementedError(f"{self.name} has no force control")

    def call(self, main: Part, part: Part) -> list:
        raise NotImplementedError(f"{self.name} cannot split a program")

    @abc.abstractmethod
    def files(self, part: Part, prep: ProgramMotions, is_main: bool) -> dict:
        """{file name: text} of one part (main or called)."""

    @abc.abstractmethod
    def main_file(self, main: Part) -> str:
        """The name of the main program's file."""

    # ------------------------------------------------------------------ optional: reading back
    def read(self, files: dict, main: str):
        """Parse programs rendered by this post-processor back (``readers.ParsedProgram``)."""
        raise NotImplementedError(f"{self.name} has no reader")

    def status_problems(self, status: dict, q_rad: np.ndarray, config: int) -> list:
        """Where the configuration numbers of a target read back disagree with its joint values."""
        return []

    @classmethod
    def describe(cls) -> dict:
        return {"name": cls.name, "controller": cls.controller, "file_types": list(cls.file_types),
                "force": bool(cls.supports_force)}

    # ------------------------------------------------------------------ helpers for the brands
    @staticmethod
    def changed(part: Part, key: str, value) -> bool:
        """True (and remember ``value``) when ``value`` differs from the part's current ``key``."""
        if part.state.get(key) == value:
            return False
        part.state[key] = value
        return True
