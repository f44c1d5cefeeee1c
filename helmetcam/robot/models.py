"""Robot models: one folder per robot under ``robots/`` (robot.urdf + robot.toml).

Frames and conventions (the contract for post-processors and the preview):

* Joint values are in the controller's own convention (zero and direction as on the pendant),
  radians inside.
* ``fk`` returns ``T_base_flange`` where *base* is the controller's base frame and *flange* is
  ``tool0`` (z out of the flange): KUKA $ROBROOT -> $FLANGE, ABB base frame -> tool0, UR
  controller base (URScript ``p[...]``; ROS ``base_link`` is rotated 180 deg about z from it) ->
  tool flange.  The URDF's root link is that base frame, so pinocchio's FK of the ``tool0`` frame
  is the same transform (pinocchio is the reference; tests check the analytic FK against it and
  against the public ROS-Industrial / UR description files).
* ``T_base_scan`` of a cell is expressed in the same base frame.

A user adds a robot by adding a folder with a URDF and a robot.toml (``[ik] kind = "numeric"``
for an arm without analytic IK).  Extra folders: the ``HELMETCAM_ROBOTS`` environment variable
(os.pathsep-separated list of directories holding robot folders).
"""

from __future__ import annotations

import os
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ..errors import InputError

DEG = np.pi / 180
REPO_ROBOTS = Path(__file__).resolve().parents[2] / "robots"


def robot_dirs() -> list[Path]:
    """Directories searched for robot folders, in priority order."""
    dirs = [Path(p) for p in os.environ.get("HELMETCAM_ROBOTS", "").split(os.pathsep) if p]
    return dirs + [REPO_ROBOTS]


def _folders() -> dict[str, Path]:
    found: dict[str, Path] = {}
    for d in robot_dirs():
        if d.is_dir():
            for sub in sorted(d.iterdir()):
                if (sub / "robot.toml").is_file() and sub.name not in found:
                    found[sub.name] = sub
    return found


def _urdf_joints(urdf: Path) -> dict[str, dict]:
    """Revolute/prismatic joints of a URDF: name -> {lower, upper, velocity} (SI)."""
    root = ET.parse(urdf).getroot()
    out = {}
    for j in root.iter("joint"):
        if j.get("type") in ("revolute", "prismatic"):
            lim = j.find("limit")
            out[j.get("name")] = {"lower": float(lim.get("lower")), "upper": float(lim.get("upper")),
                                  "velocity": float(lim.get("velocity", "nan"))}
    return out


@dataclass(frozen=True, eq=False)
class RobotModel:
    """A robot: kinematics, limits, controller facts.  Arrays are (J,) float64 in SI units."""

    name: str
    brand: str
    model: str
    controller: str
    default_post: str
    path: Path
    urdf_path: Path
    base_frame: str
    flange_frame: str
    joint_names: tuple
    q_min_rad: np.ndarray
    q_max_rad: np.ndarray
    qd_max_rad_s: np.ndarray
    qdd_max_rad_s2: np.ndarray
    q_home_rad: np.ndarray
    ik_kind: str                       # "opw" | "ur" | "numeric"
    ik_params: object = None           # OPWParams | URParams | None
    payload_kg: float = 0.0
    meta: dict = field(default_factory=dict)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_branches(self) -> int:
        return 8 if self.ik_kind in ("opw", "ur") else 1

    # ------------------------------------------------------------------ pinocchio
    @cached_property
    def pin_model(self):
        """pinocchio.Model built from the URDF (lazy)."""
        import pinocchio as pin
        m = pin.buildModelFromUrdf(str(self.urdf_path))
        names = tuple(m.names[1:])
        if names != self.joint_names:
            raise InputError(f"{self.urdf_path}: joints {names} differ from robot.toml {self.joint_names}; "
                             "make [joints] names list the URDF's movable joints in order")
        return m

    @cached_property
    def flange_frame_id(self) -> int:
        fid = self.pin_model.getFrameId(self.flange_frame)
        if fid >= self.pin_model.nframes:
            raise InputError(f"{self.urdf_path}: no frame {self.flange_frame!r}; set flange_frame in robot.toml")
        return fid

    def fk_pin(self, q_rad) -> np.ndarray:
        """Reference FK with pinocchio: (N, J) or (J,) rad -> (N, 4, 4) T_base_flange."""
        import pinocchio as pin
        m = self.pin_model
        d = m.createData()
        q = np.atleast_2d(np.asarray(q_rad, np.float64))
        out = np.empty((len(q), 4, 4))
        fid = self.flange_frame_id
        for i, qi in enumerate(q):
            pin.framesForwardKinematics(m, d, qi)
            out[i] = d.oMf[fid].homogeneous
        return out

    # ------------------------------------------------------------------ kinematics
    def fk(self, q_rad) -> np.ndarray:
        """(N, J) or (J,) joints (rad, controller convention) -> (N, 4, 4) T_base_flange (metres)."""
        q = np.atleast_2d(np.asarray(q_rad, np.float64))
        if self.ik_kind == "opw":
            from . import ik_opw
            return ik_opw.fk(self.ik_params, q)
        if self.ik_kind == "ur":
            from . import ik_ur
            return ik_ur.fk(self.ik_params, q)
        return self.fk_pin(q)

    def ik_all(self, T_base_flange: np.ndarray, q_seed=None):
        """All IK branches: (N, 4, 4) -> ``(q (N, B, J) rad, ok (N, B) bool)``.

        Analytic robots return B = 8 branches (angles wrapped to (-pi, pi]; 2*pi shifts are chosen
        later, along the path).  Numeric robots return B = 1 (damped least squares from ``q_seed``
        or home, each point seeded from the previous one).
        """
        T = np.asarray(T_base_flange, np.float64).reshape(-1, 4, 4)
        if self.ik_kind == "opw":
            from . import ik_opw
            return ik_opw.ik(self.ik_params, T)
        if self.ik_kind == "ur":
            from . import ik_ur
            return ik_ur.ik(self.ik_params, T)
        from .ik_numeric import ik_path
        q, ok = ik_path(self, T, self.q_home_rad if q_seed is None else q_seed)
        return q[:, None, :], ok[:, None]

    def singularity_measures(self, q_rad) -> np.ndarray:
        """(N, 3) wrist, elbow, shoulder singularity distances (see ik_opw / ik_ur)."""
        q = np.atleast_2d(q_rad)
        if self.ik_kind == "opw":
            from . import ik_opw
            return ik_opw.singularity_measures(self.ik_params, q)
        if self.ik_kind == "ur":
            from . import ik_ur
            return ik_ur.singularity_measures(self.ik_params, q)
        from .ik_numeric import manipulability
        m = manipulability(self, q)
        return np.stack([m, np.ones_like(m), np.ones_like(m)], axis=1)

    def config_bits(self, q_rad) -> np.ndarray:
        """(N,) int16 configuration flags (see ``helmetcam.robot.solve``'s module): bit0 shoulder
        back, bit1 elbow down, bit2 wrist flipped (axis 5 negative)."""
        q = np.atleast_2d(q_rad)
        if self.ik_kind == "opw":
            from . import ik_opw
            return ik_opw.config_bits(self.ik_params, q)
        if self.ik_kind == "ur":
            from . import ik_ur
            return ik_ur.config_bits(self.ik_params, q)
        return ((q[:, 4] < 0).astype(np.int16) << 2).astype(np.int16) if q.shape[1] >= 5 else np.zeros(len(q), np.int16)

    def describe(self) -> dict:
        return {"name": self.name, "brand": self.brand, "model": self.model, "controller": self.controller,
                "joints": self.n_joints, "default_post": self.default_post, "path": str(self.path),
                "ik": self.ik_kind}


def _num(d: dict, key: str, where: str) -> float:
    if key not in d:
        raise InputError(f"{where}: missing key {key!r}; add it (see robots/kuka_kr16_2/robot.toml)")
    try:
        return float(d[key])
    except (TypeError, ValueError):
        raise InputError(f"{where}: key {key!r} must be a number, got {d[key]!r}") from None


def _vec(d: dict, key: str, n: int, where: str) -> np.ndarray:
    v = d.get(key)
    if not isinstance(v, list) or len(v) != n:
        raise InputError(f"{where}: key {key!r} must be a list of {n} numbers; fix robot.toml")
    try:
        return np.array([float(x) for x in v])
    except (TypeError, ValueError):
        raise InputError(f"{where}: key {key!r} must hold numbers only") from None


def _load_folder(folder: Path) -> RobotModel:
    where = str(folder / "robot.toml")
    try:
        cfg = tomllib.loads((folder / "robot.toml").read_text())
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{where}: not valid TOML ({exc}); fix the file") from None
    urdf = folder / cfg.get("urdf", "robot.urdf")
    if not urdf.is_file():
        raise InputError(f"{where}: URDF {urdf.name} not found; put robot.urdf beside robot.toml")
    js = cfg.get("joints", {})
    names = js.get("names")
    limits = _urdf_joints(urdf)
    if not names:
        names = list(limits)
    missing = [n for n in names if n not in limits]
    if missing:
        raise InputError(f"{where}: joint {missing[0]!r} is not a movable joint of {urdf.name}; fix [joints] names")
    J = len(names)
    q_min = np.array([limits[n]["lower"] for n in names])
    q_max = np.array([limits[n]["upper"] for n in names])
    if "velocity_max_deg_s" in js:
        qd = _vec(js, "velocity_max_deg_s", J, where) * DEG
    else:
        qd = np.array([limits[n]["velocity"] for n in names])
    qdd = _vec(js, "acceleration_max_deg_s2", J, where) * DEG if "acceleration_max_deg_s2" in js else 2 * qd
    home = _vec(js, "home_deg", J, where) * DEG if "home_deg" in js else np.clip(np.zeros(J), q_min, q_max)
    ikc = cfg.get("ik", {"kind": "numeric"})
    kind = ikc.get("kind", "numeric")
    params = None
    if kind == "opw":
        from .ik_opw import OPWParams
        w = where + " [ik]"
        params = OPWParams(*(_num(ikc, k, w) for k in ("a1_m", "a2_m", "b_m", "c1_m", "c2_m", "c3_m", "c4_m")),
                           sign=tuple(_vec(ikc, "sign", 6, w)), offset_rad=tuple(_vec(ikc, "offset_deg", 6, w) * DEG))
    elif kind == "ur":
        from .ik_ur import URParams
        w = where + " [ik]"
        params = URParams(*(_num(ikc, k, w) for k in ("d1_m", "a2_m", "a3_m", "d4_m", "d5_m", "d6_m")))
    elif kind != "numeric":
        raise InputError(f"{where}: [ik] kind {kind!r} unknown; use 'opw', 'ur' or 'numeric'")
    for arr in (q_min, q_max, qd, qdd, home):
        arr.setflags(write=False)
    return RobotModel(name=cfg.get("name", folder.name), brand=cfg.get("brand", "?"), model=cfg.get("model", folder.name),
                      controller=cfg.get("controller", "?"), default_post=cfg.get("default_post", ""),
                      path=folder, urdf_path=urdf, base_frame=cfg.get("base_frame", "base_link"),
                      flange_frame=cfg.get("flange_frame", "tool0"), joint_names=tuple(names),
                      q_min_rad=q_min, q_max_rad=q_max, qd_max_rad_s=qd, qdd_max_rad_s2=qdd, q_home_rad=home,
                      ik_kind=kind, ik_params=params, payload_kg=float(cfg.get("payload_kg", 0.0)),
                      meta={k: v for k, v in cfg.items() if k not in ("joints", "ik")})


_CACHE: dict[str, RobotModel] = {}


def list_robots() -> list[dict]:
    """Installed robots: [{name, controller, joints, path, brand, default_post, ik}, ...] sorted by name."""
    out = []
    for name, folder in _folders().items():
        try:
            out.append(load_robot(name).describe())
        except InputError as exc:
            out.append({"name": name, "controller": f"(broken: {exc})", "joints": 0, "path": str(folder)})
    return out


def load_robot(name: str) -> RobotModel:
    """The robot model of folder ``name`` (cached).  Unknown name: InputError listing the installed ones."""
    if name in _CACHE:
        return _CACHE[name]
    folders = _folders()
    if name not in folders:
        raise InputError(f"unknown robot {name!r}; installed: {', '.join(sorted(folders)) or '(none)'} "
                         f"(add a folder with robot.urdf + robot.toml under {REPO_ROBOTS})")
    model = _load_folder(folders[name])
    _CACHE[name] = model
    return model
