"""The robot cell: robot, grinding tool, workpiece placement, process values (TOML cell file).

A cell file (all keys optional except where noted; lengths in mm and angles in deg at this edge)::

    robot = "kuka_kr16_2"                 # a folder under robots/ (``helmetcam robots``)

    [tool]                                # a disc grinder on the flange
    mass_kg = 2.8
    tcp_mm = [60, 0, 220]                 # TCP (disc centre, contact face) in the flange frame
    tcp_rpy_deg = [0, 90, 0]              # roll, pitch, yaw of the TCP frame (URDF rpy): an angle
                                          # grinder, motor along the flange axis, spindle at 90 deg
    disc_radius_mm = 62.5
    body_radius_mm = 35                   # motor housing: cylinder from the flange towards the disc
    body_clearance_mm = 15                # the housing ends this far behind the TCP

    [placement]                           # pose of the scan frame in the robot base frame;
    xyz_mm = [950, 0, 600]                # leave the table out for automatic placement
    rpy_deg = [0, 0, 0]

    [process]
    feed_mm_s = 20                        # grinding feed (default: the tool path's feed)
    approach_mm = 20                      # approach / retract along the normal
    retract_mm = 20
    transition_speed_mm_s = 500           # TCP speed cap off the part
    tool_angle_range_deg = [-180, 180]    # free rotation about the tool axis (disc grinder)
    tool_angle_step_deg = 30
    tilt_deg = [0, 15]                    # tool tilt from the normal, disc edge in contact (the default;
    tilt_step_deg = 5                     # [0, 0]: disc face centred on the path); grid of tilts tried
    contact_force_n = 30                  # force control along the tool axis (helmetcam.robot.force);
    force_ramp_mm = 1.5                   # absent or 0: none.  Ramp at each pass start (default 0), speed limit
    force_speed_mm_s = 20                 # along the compliant axis, allowed deviation on the others
    force_deviation_mm = 5

    [force]                               # KUKA: the integrator's force subroutines (EXT, force in N)
    krl_on = "FTC_ON"
    krl_off = "FTC_OFF"

    [table]
    clearance_mm = 350                    # table top this far below the part's lowest point
    # top_z_mm = 250                      # or an absolute height in the base frame

    [robots.ur10e.placement]              # per robot (--robot all / a comma list): sections under
    xyz_mm = [700, 0, 0]                  # [robots.<name>] override the ones above for that robot

    [limits]
    joint_margin_deg = 2                  # stay this far inside the joint limits
    wrist_singularity_deg = 5             # |axis 5| at least this far from 0
    elbow_singularity_deg = 5
    shoulder_singularity_mm = 50          # wrist centre at least this far from axis 1
    collision_margin_mm = 5

Malformed keys raise ``InputError`` naming the key and the problem.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import InputError

MM = 1e-3
DEG = np.pi / 180
DEFAULT_ROBOT = "kuka_kr16_2"
DEFAULT_TILT_DEG = (0.0, 15.0)   # tool tilt range without [process] tilt_deg: flat where that fits, the disc's
                                 # edge on the part up to 15 deg where the flat disc would gouge (README "Tool tilt")


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """3x3 rotation Rz(yaw) Ry(pitch) Rx(roll) (URDF convention), radians."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def transform(xyz_m, rpy_rad) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(*rpy_rad)
    T[:3, 3] = xyz_m
    return T


@dataclass(frozen=True, eq=False)
class Tool:
    """A disc grinder.  T_flange_tcp (4, 4) metres; TCP z = the tool axis into the part."""

    T_flange_tcp: np.ndarray
    mass_kg: float = 2.8
    disc_radius_m: float = 0.0625
    body_radius_m: float = 0.035
    body_clearance_m: float = 0.015
    name: str = "disc grinder 125 mm"


@dataclass(frozen=True, eq=False)
class Cell:
    """Everything the robot stage needs besides the tool path (SI units)."""

    robot: object                         # RobotModel
    tool: Tool
    T_base_scan: np.ndarray | None = None  # None: automatic placement
    feed_mps: float | None = None          # None: the tool path's feed
    approach_m: float = 0.02
    retract_m: float = 0.02
    transition_speed_mps: float = 0.5
    tool_angle_min_rad: float = -np.pi
    tool_angle_max_rad: float = np.pi
    tool_angle_step_rad: float = 30 * DEG
    tilt_min_rad: float = 0.0              # tool tilt range ([process] tilt_deg); 0, 0: no tilt
    tilt_max_rad: float = DEFAULT_TILT_DEG[1] * DEG
    tilt_step_rad: float = 5 * DEG
    table_clearance_m: float = 0.35
    table_top_z_m: float | None = None
    joint_margin_rad: float = 2 * DEG
    wrist_singularity_rad: float = 5 * DEG
    elbow_singularity_rad: float = 5 * DEG
    shoulder_singularity_m: float = 0.05
    collision_margin_m: float = 0.005
    force: object = None                   # helmetcam.robot.force.ForceSpec (None: no force control)
    source: str = "defaults"

    @property
    def tilted(self) -> bool:
        """Whether the cell allows a tool tilt (edge contact; see ``robot.feasibility``)."""
        return self.tilt_max_rad > 0

    @property
    def T_flange_tcp(self) -> np.ndarray:
        """The working TCP in the flange frame: the disc centre on its face (``tool.T_flange_tcp``)
        without tilt; with a tilt range the disc's working edge, the rim point at -R along the disc
        frame's x (same orientation as the disc frame), which the robot stage keeps on the path."""
        if not self.tilted:
            return self.tool.T_flange_tcp
        T_disc_edge = np.eye(4)
        T_disc_edge[0, 3] = -self.tool.disc_radius_m
        return self.tool.T_flange_tcp @ T_disc_edge

    def tilt_angles_rad(self) -> np.ndarray:
        """(T,) tool tilts tried by the robot stage: lo..hi in steps of at most ``tilt_step_rad``
        (array([0.]) without tilt)."""
        if not self.tilted:
            return np.zeros(1)
        span = self.tilt_max_rad - self.tilt_min_rad
        n = 1 + int(np.ceil(span / self.tilt_step_rad - 1e-9)) if span > 0 else 1
        return np.linspace(self.tilt_min_rad, self.tilt_max_rad, n)

    def with_placement(self, T_base_scan: np.ndarray) -> "Cell":
        return replace(self, T_base_scan=np.asarray(T_base_scan, np.float64))

    def tool_angles_rad(self) -> tuple[np.ndarray, bool]:
        """Candidate rotations about the tool axis, and whether they close a full circle."""
        span = self.tool_angle_max_rad - self.tool_angle_min_rad
        circular = span >= 2 * np.pi - 1e-9
        n = max(1, int(round(span / self.tool_angle_step_rad)) + (0 if circular else 1))
        if circular:
            return self.tool_angle_min_rad + np.arange(n) * (2 * np.pi / n), True
        return np.linspace(self.tool_angle_min_rad, self.tool_angle_max_rad, n), False

    def summary(self) -> dict:
        return {"robot": self.robot.name, "controller": self.robot.controller, "brand": self.robot.brand,
                "T_base_scan": None if self.T_base_scan is None else np.asarray(self.T_base_scan).tolist(),
                "T_flange_tcp": np.asarray(self.T_flange_tcp).tolist(), "tool": self.tool.name,
                **({"tilt_deg": [float(np.rad2deg(self.tilt_min_rad)), float(np.rad2deg(self.tilt_max_rad))],
                    "T_flange_disc": np.asarray(self.tool.T_flange_tcp).tolist(),
                    "disc_radius_m": self.tool.disc_radius_m} if self.tilted else {}),
                "tool_mass_kg": self.tool.mass_kg, "feed_mps": self.feed_mps,
                "approach_m": self.approach_m, "retract_m": self.retract_m, "source": self.source,
                "force": None if self.force is None else self.force.summary()}


DEFAULT_TCP_MM = (60.0, 0.0, 220.0)
DEFAULT_TCP_RPY_DEG = (0.0, 90.0, 0.0)


def default_tool() -> Tool:
    """An angle grinder with a 125 mm disc: motor along the flange z axis, spindle at 90 degrees,
    so the rotation about the disc axis moves the wrist (a free degree of freedom for the IK)."""
    return Tool(T_flange_tcp=transform(np.array(DEFAULT_TCP_MM) * MM, np.array(DEFAULT_TCP_RPY_DEG) * DEG))


# ----------------------------------------------------------------------------- parsing
class _Reader:
    def __init__(self, data: dict, where: str):
        self.data, self.where = data, where

    def section(self, name: str) -> dict:
        v = self.data.get(name, {})
        if not isinstance(v, dict):
            raise InputError(f"{self.where}: [{name}] must be a table; write it as a [{name}] section")
        return v

    def num(self, sec: dict, sname: str, key: str, default=None, lo=None, hi=None):
        if key not in sec:
            return default
        v = sec[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise InputError(f"{self.where}: [{sname}] {key} must be a number, got {v!r}; fix the cell file")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
            raise InputError(f"{self.where}: [{sname}] {key} = {v} out of range (must be {rng}); fix the cell file")
        return float(v)

    def vec(self, sec: dict, sname: str, key: str, n: int, default=None):
        if key not in sec:
            return default
        v = sec[key]
        if (not isinstance(v, list) or len(v) != n
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
            raise InputError(f"{self.where}: [{sname}] {key} must be a list of {n} numbers, got {v!r}; fix the cell file")
        return np.array(v, np.float64)


_KNOWN = {"": {"robot", "tool", "placement", "process", "table", "limits", "name", "force", "robots", "removal"},
          "force": {"krl_on", "krl_off"},
          "tool": {"mass_kg", "tcp_mm", "tcp_rpy_deg", "disc_radius_mm", "body_radius_mm", "body_clearance_mm", "name"},
          "placement": {"xyz_mm", "rpy_deg"},
          "process": {"feed_mm_s", "approach_mm", "retract_mm", "transition_speed_mm_s", "tool_angle_range_deg",
                      "tool_angle_step_deg", "tilt_deg", "tilt_step_deg", "contact_force_n", "force_ramp_mm", "force_speed_mm_s",
                      "force_deviation_mm"},
          "table": {"clearance_mm", "top_z_mm"},
          "limits": {"joint_margin_deg", "wrist_singularity_deg", "elbow_singularity_deg",
                     "shoulder_singularity_mm", "collision_margin_mm"}}


def parse_cell(data: dict, where: str, robot: str | None = None) -> Cell:
    """A Cell from parsed TOML ``data``; ``robot`` (if given) overrides the file's robot.  A table
    ``[robots.<name>]`` holds sections (tool, placement, process, table, limits, force) that
    override, key by key, the top-level ones for robot ``<name>``."""
    from .models import load_robot
    data = _for_robot(data, robot or data.get("robot") or DEFAULT_ROBOT, where)
    rd = _Reader(data, where)
    for sec, keys in _KNOWN.items():
        d = data if sec == "" else rd.section(sec)
        for k in d:
            if k not in keys:
                label = f"key {k!r}" if sec == "" else f"[{sec}] key {k!r}"
                raise InputError(f"{where}: unknown {label}; known: {', '.join(sorted(keys))}")
    name = robot or data.get("robot") or DEFAULT_ROBOT
    if not isinstance(name, str):
        raise InputError(f"{where}: robot must be a name string, got {name!r}")
    model = load_robot(name)
    t = rd.section("tool")
    tcp = rd.vec(t, "tool", "tcp_mm", 3, np.array(DEFAULT_TCP_MM)) * MM
    rpy = rd.vec(t, "tool", "tcp_rpy_deg", 3, np.array(DEFAULT_TCP_RPY_DEG)) * DEG
    tool = Tool(T_flange_tcp=transform(tcp, rpy), mass_kg=rd.num(t, "tool", "mass_kg", 2.8, lo=0),
                disc_radius_m=rd.num(t, "tool", "disc_radius_mm", 62.5, lo=1) * MM,
                body_radius_m=rd.num(t, "tool", "body_radius_mm", 35, lo=0) * MM,
                body_clearance_m=rd.num(t, "tool", "body_clearance_mm", 15, lo=0) * MM,
                name=str(t.get("name", "disc grinder 125 mm")))
    if tool.mass_kg > model.payload_kg > 0:
        raise InputError(f"{where}: [tool] mass_kg = {tool.mass_kg} exceeds the {model.name} payload "
                         f"({model.payload_kg} kg); use a lighter tool or another robot")
    T_base_scan = None
    pl = rd.section("placement")
    if pl:
        if "xyz_mm" not in pl:
            raise InputError(f"{where}: [placement] needs xyz_mm (and optional rpy_deg); "
                             "or remove [placement] for automatic placement")
        T_base_scan = transform(rd.vec(pl, "placement", "xyz_mm", 3) * MM,
                                rd.vec(pl, "placement", "rpy_deg", 3, np.zeros(3)) * DEG)
    pr = rd.section("process")
    feed = rd.num(pr, "process", "feed_mm_s", None, lo=0.1, hi=2000)
    ang = rd.vec(pr, "process", "tool_angle_range_deg", 2, np.array([-180.0, 180.0]))
    if not ang[0] < ang[1] or ang[1] - ang[0] > 360:
        raise InputError(f"{where}: [process] tool_angle_range_deg = {ang.tolist()} must be [min, max] "
                         "with min < max and max - min <= 360")
    tilt = rd.vec(pr, "process", "tilt_deg", 2, np.array(DEFAULT_TILT_DEG, np.float64))
    if not (0 <= tilt[0] <= tilt[1] <= 45):
        raise InputError(f"{where}: [process] tilt_deg = {tilt.tolist()} must be [lo, hi] with 0 <= lo <= hi <= 45 "
                         "(degrees of tool tilt from the normal); fix the cell file")
    tb = rd.section("table")
    lim = rd.section("limits")
    top = rd.num(tb, "table", "top_z_mm", None)
    force = _force_spec(rd, pr, model, where)
    return Cell(force=force, robot=model, tool=tool, T_base_scan=T_base_scan, feed_mps=None if feed is None else feed * MM,
                approach_m=rd.num(pr, "process", "approach_mm", 20, lo=0, hi=500) * MM,
                retract_m=rd.num(pr, "process", "retract_mm", 20, lo=0, hi=500) * MM,
                transition_speed_mps=rd.num(pr, "process", "transition_speed_mm_s", 500, lo=1) * MM,
                tool_angle_min_rad=ang[0] * DEG, tool_angle_max_rad=ang[1] * DEG,
                tool_angle_step_rad=rd.num(pr, "process", "tool_angle_step_deg", 30, lo=1, hi=180) * DEG,
                tilt_min_rad=tilt[0] * DEG, tilt_max_rad=tilt[1] * DEG,
                tilt_step_rad=rd.num(pr, "process", "tilt_step_deg", 5, lo=0.5, hi=45) * DEG,
                table_clearance_m=rd.num(tb, "table", "clearance_mm", 350, lo=0) * MM,
                table_top_z_m=None if top is None else top * MM,
                joint_margin_rad=rd.num(lim, "limits", "joint_margin_deg", 2, lo=0, hi=30) * DEG,
                wrist_singularity_rad=rd.num(lim, "limits", "wrist_singularity_deg", 5, lo=0, hi=60) * DEG,
                elbow_singularity_rad=rd.num(lim, "limits", "elbow_singularity_deg", 5, lo=0, hi=60) * DEG,
                shoulder_singularity_m=rd.num(lim, "limits", "shoulder_singularity_mm", 50, lo=0) * MM,
                collision_margin_m=rd.num(lim, "limits", "collision_margin_mm", 5, lo=0, hi=200) * MM,
                source=where)


def _for_robot(data: dict, name, where: str) -> dict:
    """``data`` with the sections of ``[robots.<name>]`` merged over the top-level ones."""
    per = data.get("robots", {})
    if not isinstance(per, dict) or not all(isinstance(v, dict) for v in per.values()):
        raise InputError(f"{where}: [robots] must hold one table per robot, e.g. [robots.ur10e.placement]; "
                         "fix the cell file")
    out = {k: v for k, v in data.items() if k != "robots"}
    for sec, vals in (per.get(name) or {}).items() if isinstance(name, str) else ():
        if sec not in _KNOWN or sec == "" or not isinstance(vals, dict):
            raise InputError(f"{where}: [robots.{name}] may hold the tables {', '.join(sorted(set(_KNOWN) - {''}))}, "
                             f"not {sec!r}; fix the cell file")
        base = out.get(sec, {})
        out[sec] = {**(base if isinstance(base, dict) else {}), **vals}
    return out


def _force_spec(rd: "_Reader", pr: dict, model, where: str):
    """The ForceSpec of [process] contact_force_n ... and [force] (None without a force)."""
    from .force import ForceSpec, check_force
    fs = rd.section("force")
    names = {}
    for key in ("krl_on", "krl_off"):
        v = fs.get(key, "")
        if not isinstance(v, str) or (v and not v.replace("_", "a").isalnum()) or (v and not v[0].isalpha()):
            raise InputError(f"{where}: [force] {key} = {v!r} must be a KRL routine name (letters, digits, _); "
                             "fix the cell file")
        names[key] = v
    force = rd.num(pr, "process", "contact_force_n", 0.0)
    if "contact_force_n" in pr and not force > 0:
        raise InputError(f"{where}: [process] contact_force_n = {force:g} must be > 0 N (remove it for no force "
                         "control); fix the cell file")
    spec = ForceSpec(force_n=force, ramp_m=rd.num(pr, "process", "force_ramp_mm", 0.0, lo=0, hi=1000) * MM,
                     speed_limit_mps=rd.num(pr, "process", "force_speed_mm_s", 20.0, lo=0.1, hi=1000) * MM,
                     deviation_m=rd.num(pr, "process", "force_deviation_mm", 5.0, lo=0.1, hi=500) * MM, **names)
    check_force(spec, model.payload_kg, model.name, f"{where}: [process] contact_force_n")
    return spec


def load_cell(path=None, robot: str | None = None, args=None) -> Cell:
    """The cell from a TOML file (or defaults when ``path`` is None).

    robot: robot name that overrides the file's ``robot`` (from ``--robot``); args: the CLI
    namespace (``--feed-mm-s`` style overrides may be read from it; unused keys are ignored).
    """
    if path is None:
        cell = parse_cell({}, "cell defaults", robot=robot)
    else:
        p = Path(path)
        if not p.is_file():
            raise InputError(f"{p}: cell file not found; give an existing TOML file (see samples/cell.toml)")
        try:
            data = tomllib.loads(p.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"{p}: not valid TOML ({exc}); fix the cell file") from None
        except UnicodeDecodeError:
            raise InputError(f"{p}: not a text file; give a TOML cell file") from None
        cell = parse_cell(data, str(p), robot=robot)
    force_n = getattr(args, "force_n", None) if args is not None else None
    if force_n is not None:
        from .force import check_force
        spec = cell.force.with_force(force_n)
        if not force_n > 0:
            raise InputError(f"--force-n {force_n:g}: the contact force must be > 0 N (leave the option out for "
                             "no force control)")
        check_force(spec, cell.robot.payload_kg, cell.robot.name)
        cell = replace(cell, force=spec)
    return cell
