"""The robot layer: the robot model drawn by pinocchio's meshcat visualizer, animated along
``trajectory.csv`` in real time with meshcat's animation (play / scrub in the viewer's controls).

The robot stands at the display frame's origin (its base frame).  The animation holds one key
per ``1 / fps`` seconds of motion (fewer, evenly spread, when the motion is longer than
``max_keys / fps``; three.js interpolates between keys, so playback stays real time).  Each key
places every visual geometry (``oMg`` from ``pinocchio.updateGeometryPlacements``) and the tool
(flange pose from the robot's FK, disc at ``T_flange_tcp``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import MM, TrajectoryTable

TOOL_COLOR = 0x303030
DISC_COLOR = 0xd08020


def _geometry_model(robot):
    """The pinocchio visual GeometryModel of ``robot`` (collision shapes when it has no visuals)."""
    import pinocchio as pin
    for attr in ("visual_model", "pin_visual_model"):
        gm = getattr(robot, attr, None)
        if gm is not None and len(gm.geometryObjects):
            return gm
    urdf = Path(robot.urdf_path)
    dirs = [str(urdf.parent), str(urdf.parent.parent)]
    for kind in (pin.GeometryType.VISUAL, pin.GeometryType.COLLISION):
        try:
            gm = pin.buildGeomFromUrdf(robot.pin_model, str(urdf), kind, package_dirs=dirs)
        except Exception:  # missing mesh files etc.: try the other kind
            continue
        if len(gm.geometryObjects):
            return gm
    raise InputError(f"{urdf}: the robot model has no visual or collision geometry to draw")


def pin_configuration(robot, q_rad: np.ndarray) -> np.ndarray:
    """(N, nq) pinocchio configurations from controller joint values (N, J), radians.

    Uses ``robot.to_pin_q`` / ``robot.q_pin`` when the model converts conventions, else the
    values as they are (the URDFs in robots/ use the controller's convention).
    """
    for attr in ("to_pin_q", "q_pin", "pin_q"):
        f = getattr(robot, attr, None)
        if callable(f):
            return np.array([np.asarray(f(q), np.float64) for q in q_rad])
    nq = robot.pin_model.nq
    if q_rad.shape[1] != nq:
        raise InputError(f"trajectory.csv has {q_rad.shape[1]} joints but the robot model has {nq}; "
                         "run the job again with the same robot")
    return np.asarray(q_rad, np.float64)


def flange_poses(robot, q_rad: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_base_flange at controller joint values (N, J): ``robot.fk`` (vectorised, as
    ``RobotModel.fk``), else pinocchio's last frame."""
    q = np.atleast_2d(np.asarray(q_rad, np.float64))
    fk = getattr(robot, "fk", None)
    if callable(fk):
        T = np.asarray(fk(q), np.float64)
        if T.shape == (len(q), 4, 4):
            return T
        return np.stack([np.asarray(fk(qi), np.float64).reshape(4, 4) for qi in q])
    import pinocchio as pin
    model = robot.pin_model
    data = model.createData()
    fid = getattr(robot, "flange_frame_id", model.nframes - 1)
    out = np.empty((len(q), 4, 4))
    for i, qi in enumerate(pin_configuration(robot, q)):
        pin.framesForwardKinematics(model, data, qi)
        out[i] = data.oMf[fid].homogeneous
    return out


def key_times(t_s: np.ndarray, fps: float, max_keys: int) -> np.ndarray:
    """Key times (s): every 1/fps over [t0, t_end], or ``max_keys`` evenly spread when longer."""
    t0, t1 = float(t_s[0]), float(t_s[-1])
    n = int(np.floor((t1 - t0) * fps)) + 1
    if n > max_keys:
        return np.linspace(t0, t1, max_keys)
    times = t0 + np.arange(n) / fps
    if times[-1] < t1 - 1e-9:
        times = np.r_[times, t1]
    return times


def interpolate_q(t_s: np.ndarray, q_rad: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(K, J) joint values at ``times`` by linear interpolation of the rows (t_s non-decreasing)."""
    t = np.asarray(t_s, np.float64)
    keep = np.r_[True, np.diff(t) > 0]  # repeated stamps: keep the first
    return np.stack([np.interp(times, t[keep], q_rad[keep, j]) for j in range(q_rad.shape[1])], axis=1)


def _track(clips: dict, path, name: str, jstype: str, frames: np.ndarray, values: np.ndarray) -> None:
    from meshcat.animation import AnimationClip, AnimationTrack
    clip = clips.setdefault(path, AnimationClip(fps=30))
    clip.tracks[name] = AnimationTrack(name, jstype, [float(f) for f in frames], values.tolist())


def _pose_tracks(clips, path, frames, Ts: np.ndarray) -> None:
    """Position and quaternion tracks ([x, y, z, w], three.js order) for (K, 4, 4) poses."""
    from scipy.spatial.transform import Rotation
    _track(clips, path, "position", "vector3", frames, Ts[:, :3, 3])
    _track(clips, path, "quaternion", "quaternion", frames, Rotation.from_matrix(Ts[:, :3, :3]).as_quat())


def add_robot(root, robot, traj: TrajectoryTable, T_flange_tcp: np.ndarray, name: str = "robot",
              fps: float = 30.0, max_keys: int = 3000, play: bool = False, toolpath_m=None,
              disc_diameter_m: float = 0.125) -> dict:
    """Draw ``robot`` under ``root[name]`` and animate it along ``traj`` (see module doc).

    root: the meshcat Visualizer at the display root (``/meshcat``); the robot base is its origin.
    robot: a model from ``helmetcam.robot.models.load_robot`` (``pin_model``, ``urdf_path``,
        ``joint_names``, ``fk``).
    T_flange_tcp: (4, 4) metres.  disc_diameter_m: the grinding disc drawn at the TCP.  toolpath_m: (N, 3) path positions in the display frame, one per
        trajectory row, to measure how far the animated TCP is from the path (``tcp_path_error_mm``).
    Returns a summary dict: robot, n_geometries, n_keys, fps, duration_s, key_rate_hz.
    """
    import meshcat.geometry as mg
    import pinocchio as pin
    from meshcat.animation import Animation
    from pinocchio.visualize import MeshcatVisualizer

    if traj is None or len(traj.t_s) == 0:
        raise InputError("trajectory.csv holds no rows; run `helmetcam run` again")
    q_ctrl = np.asarray(traj.q_rad, np.float64)
    q_pin = pin_configuration(robot, q_ctrl)
    model = robot.pin_model
    gm = _geometry_model(robot)
    viz = MeshcatVisualizer(model, None, gm)
    viz.initViewer(viewer=root)
    viz.loadViewerModel(rootNodeName=name)
    viz.display(q_pin[0])

    # the grinder: a spindle from the flange to the TCP and a disc at the TCP (axis = tool z)
    flange = root[f"{name}/tool"]
    T_ft = np.asarray(T_flange_tcp, np.float64)
    length = float(np.linalg.norm(T_ft[:3, 3]))
    if length > 1e-6:
        flange["spindle"].set_object(mg.LineSegments(
            mg.PointsGeometry(np.array([[0, 0, 0], T_ft[:3, 3]], np.float32).T),
            mg.LineBasicMaterial(color=TOOL_COLOR)))
    R_x90 = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]])  # cylinder y -> tool z
    T_disc = T_ft @ R_x90
    T_disc[:3, 3] = T_ft[:3, 3] - 3 * MM * T_ft[:3, 2]  # the disc face at the TCP
    flange["disc"].set_object(mg.Cylinder(6 * MM, disc_diameter_m / 2),
                              mg.MeshLambertMaterial(color=DISC_COLOR, opacity=0.6))  # the path shows through
    flange["disc"].set_transform(T_disc)
    pin_data = model.createData()
    flange.set_transform(flange_poses(robot, q_ctrl[:1])[0])

    times = key_times(traj.t_s, fps, max_keys)
    frames = (times - times[0]) * fps  # key times in frames of the clip (clip.fps = fps)
    qk_ctrl = interpolate_q(traj.t_s, q_ctrl, times)
    qk_pin = pin_configuration(robot, qk_ctrl)
    geom_data = pin.GeometryData(gm)
    poses = np.empty((len(gm.geometryObjects), len(times), 4, 4))
    for k, q in enumerate(qk_pin):
        pin.forwardKinematics(model, pin_data, q)
        pin.updateGeometryPlacements(model, pin_data, gm, geom_data)
        for g in range(len(gm.geometryObjects)):
            poses[g, k] = geom_data.oMg[g].homogeneous
    T_flange = flange_poses(robot, qk_ctrl)

    anim = Animation(default_framerate=fps)
    for g, obj in enumerate(gm.geometryObjects):
        path = root[viz.getViewerNodeName(obj, pin.GeometryType.VISUAL)].path
        _pose_tracks(anim.clips, path, frames, poses[g])
    _pose_tracks(anim.clips, flange.path, frames, T_flange)
    for clip in anim.clips.values():
        clip.fps = fps
    root.set_animation(anim, play=play, repetitions=1)

    duration = float(traj.t_s[-1] - traj.t_s[0])
    info = {"robot": getattr(robot, "name", None) or str(Path(robot.urdf_path).parent.name),
            "n_geometries": len(gm.geometryObjects), "n_keys": len(times), "fps": fps,
            "duration_s": duration, "key_rate_hz": (len(times) - 1) / duration if duration > 0 else 0.0}
    if toolpath_m is not None and len(toolpath_m) == len(q_ctrl):
        tcp = (flange_poses(robot, q_ctrl) @ T_ft)[:, :3, 3]
        info["tcp_path_error_mm"] = float(np.linalg.norm(tcp - toolpath_m, axis=1).max() / MM)
    return info
