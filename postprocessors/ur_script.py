"""Universal Robots URScript (e-Series): ``def name(): ... end`` plus the call, in one .script file.

Conventions:

* ``set_tcp(p[...])`` (flange -> TCP) and ``set_payload(mass, cog)``;
* ``movej([...])`` to the start in joint space (rad), then one ``movep`` per contact point and one
  ``movel`` per transition point, ``v`` from the timing (m/s) and blend radii ``r`` that never
  overlap (``r <= half the shorter neighbouring segment``);
* poses ``p[x, y, z, rx, ry, rz]`` in metres with rotation vectors from a robust rotation logarithm
  (exact at 180 degrees, the common tool-pointing-down case), in the *controller's* base frame,
  which is ROS ``base_link`` rotated 180 degrees about Z;
* optionally (``UrServojPost``, name ``ur_servoj``) a servoj stream at the controller's 500 Hz that
  follows the timed joint trajectory exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import PostProcessor, fmt, fmt_table, joint_move_texts, rotvec

# UR controller base frame <- ROS base_link: a half turn about Z.
T_URBASE_BASELINK = np.diag([-1.0, -1.0, 1.0, 1.0])


def pose_text(p_m, rv) -> str:
    return "p[" + ",".join(fmt(v, 7) for v in (*p_m, *rv)) + "]"


@dataclass(frozen=True, eq=False)
class UrTargets:
    """The text of every motion's numbers (``UrScriptPost.brand_data``), formatted once per render
    (``fmt_table``): ``pose`` the ``p[...]`` target, ``joints`` the movej values (joint moves only,
    else ''), ``speed`` v (m/s), ``blend`` r (m; used where the motion's blend is > 0), ``force`` the
    contact force (N); ``cos_turn``: the cosine of the tool-axis turn that starts a new force_mode;
    ``force_limits``: force_mode's limits from the cell (a job under force control)."""

    pose: tuple
    joints: tuple
    speed: tuple
    blend: tuple
    force: tuple = ()
    cos_turn: float = 1.0
    force_limits: str = ""


class UrScriptPost(PostProcessor):
    name = "ur_script"
    controller = "Universal Robots e-Series (PolyScope 5)"
    file_types = (".script",)
    length_unit_m = 1.0
    speed_unit_mps = 1.0
    angle_unit = "rad"
    blend_quantum = 1e-5           # 0.01 mm
    max_identifier = 63
    n_joints = 6
    controller_keywords = ("UR ", "Universal Robots")
    # URScript has no calls between script files: a long path becomes several scripts that are run one
    # after another (each checks that the robot stands where the previous one ended).  Defaults well
    # below the ~2,500 targets users report trouble with; robots/<name>/robot.toml [program] overrides.
    max_points_per_file = 2000
    max_lines_per_file = 2500
    standalone_parts = True
    supports_force = True          # force_mode around every pass (e-Series force/torque sensor)
    force_damping = 0.1            # force_mode_set_damping: 0 (none) .. 1 (full)
    force_frame_turn_rad = np.radians(5.0)   # a new force_mode when the tool axis turned this much
    tool_acc_mps2 = 1.2
    joint_speed_rps = 0.5
    joint_acc_rps2 = 1.0
    T_controller_model = np.eye(4)   # controller base <- the robot model's base frame (see model_to_controller)

    def model_to_controller(self, job) -> np.ndarray:
        """(4, 4) controller base <- the base frame of the job's poses.

        helmetcam's UR models use the controller base (robot.toml ``base_frame = "base"``), so this is
        the identity; a model rooted at ROS ``base_link`` (``job.base_frame``) gets the half turn about Z.
        """
        return T_URBASE_BASELINK if job.base_frame == "base_link" else self.T_controller_model

    def prepare(self, job):
        self._T_ctrl = self.model_to_controller(job)
        return super().prepare(job)

    def target_poses(self, job, T_base_tcp=None):
        return self._T_ctrl @ (job.T_base_tcp if T_base_tcp is None else T_base_tcp)

    def orientations(self, R):
        return rotvec(R)

    def brand_data(self, prep):
        pose = fmt_table("p[" + ",".join(["%.7f"] * 6) + "]", *prep.pos.T, *prep.ori.T)
        joints = joint_move_texts(prep, "%.7f")
        limits = ""
        if prep.job.has_force:
            from helmetcam.robot.force import ANGLE_DEVIATION_RAD
            spec = prep.job.force
            dev, v, a = fmt(spec.deviation_m, 4), fmt(spec.speed_limit_mps, 4), fmt(ANGLE_DEVIATION_RAD, 4)
            limits = f"[{dev},{dev},{v},{a},{a},{a}]"
        return UrTargets(tuple(pose), tuple(joints), tuple(fmt_table("%.5f", prep.speed)),
                         tuple(fmt_table("%.5f", prep.blend)), tuple(fmt_table("%.2f", prep.force)),
                         np.cos(self.force_frame_turn_rad), limits)

    # ------------------------------------------------------------------ hooks
    def program_start(self, main, prep):
        job = prep.job
        return [f"# helmetcam: {len(job)} points, robot {job.robot}, feed {job.feed_mps * 1e3:.1f} mm/s",
                "# poses in the controller base frame (ROS base_link turned 180 deg about Z), m and rad"]

    def program_end(self, main, prep):
        return ["# helmetcam: end of path"]

    def tool(self, main, prep):
        job = prep.job
        T = job.T_flange_tcp
        cog = job.tool_cog_m
        return [f"set_tcp({pose_text(T[:3, 3], rotvec(T[None, :3, :3])[0])})",
                f"set_payload({fmt(job.tool_mass_kg, 3)}, [{fmt(cog[0], 4)},{fmt(cog[1], 4)},{fmt(cog[2], 4)}])"]

    def frame(self, main, prep):
        T = prep.job.T_base_scan
        lines = [f"# scan frame origin in the robot base: {np.round(T[:3, 3], 6).tolist()} m "
                 "(targets are base-frame poses)"]
        if main.start > 0:   # a later part: the robot must stand where the one before ended
            k = main.start - 1
            lines += [f"# part {main.index} of a split program: run it right after the part before",
                      f"if point_dist(get_actual_tcp_pose(), {pose_text(prep.pos[k], prep.ori[k])}) > 0.001:",
                      f"  popup(\"{main.name}: the robot is not where the part before ended\", \"helmetcam\", "
                      "False, True, True)",
                      "  halt",
                      "end"]
        return lines

    def move(self, part, prep, m):
        """movej in joint space; movep to a contact point, movel to a transition point (under force
        a new force_mode first when the force ramps or the tool axis turned)."""
        bd, i = prep.brand, m.index
        if m.joint:
            return [f"movej([{bd.joints[i]}], a={self.joint_acc_rps2:g}, v={self.joint_speed_rps:g})"]
        lines = self._force_update(part, prep, m) if m.force_n > 0 else []
        cmd = "movep" if m.kind == 0 else "movel"
        r = bd.blend[i] if m.blend > 0 else fmt(m.blend, 5)     # (a part's last motion: blend 0)
        return lines + [f"{cmd}({bd.pose[i]}, a={self.tool_acc_mps2:g}, v={bd.speed[i]}, r={r})"]

    def comment(self, text):
        return [f"# {text}"]

    # ------------------------------------------------------------------ force control
    def _force_mode(self, part, prep, m):
        """force_mode with the target's tool frame as task frame, compliant along its z only (type 2:
        the frame as given), the force in the wrench's z, limits from the cell."""
        bd = prep.brand
        f = bd.force[m.index]
        part.state["fm"] = (f, prep.rot[m.index, :, 2].copy())
        return [f"force_mode({bd.pose[m.index]}, [0,0,1,0,0,0], [0.0,0.0,{f},0.0,0.0,0.0], 2, {bd.force_limits})"]

    def force_on(self, part, prep, m):
        return ["zero_ftsensor()", f"force_mode_set_damping({self.force_damping:g})"] + self._force_mode(part, prep, m)

    def force_resume(self, part, prep, m):
        return [f"force_mode_set_damping({self.force_damping:g})"] + self._force_mode(part, prep, m)

    def _force_update(self, part, prep, m):
        """A new force_mode before contact motion ``m`` when the force ramps or the tool axis turned."""
        fm = part.state.get("fm")
        if fm is None or m.force_first:
            return []
        i, bd = m.index, prep.brand
        if bd.force[i] != fm[0] or np.dot(fm[1], prep.rot[i, :, 2]) < bd.cos_turn:
            return self._force_mode(part, prep, m)
        return []

    def force_off(self, part, prep, m):
        part.state.pop("fm", None)
        return ["end_force_mode()"]

    def files(self, part, prep, is_main):
        body = "\n".join("  " + ln for ln in "\n".join(part.body).split("\n"))
        return {f"{part.name}.script": f"def {part.name}():\n{body}\nend\n{part.name}()\n"}

    def main_file(self, main):
        return f"{main.name}.script"

    def read(self, files, main):
        from .readers import read_urscript
        return read_urscript(files, main, getattr(self, "_T_ctrl", self.T_controller_model))


class UrServojPost(UrScriptPost):
    """URScript that streams the timed joint trajectory with ``servoj`` at the controller's rate."""

    name = "ur_servoj"
    supports_force = False         # a joint stream: no force_mode around the passes
    rate_hz = 500.0
    lookahead_s = 0.1
    gain = 300

    def render(self, job):
        from helmetcam.types import ProgramFiles
        self.check(job)
        dt = 1.0 / self.rate_hz
        t = np.arange(job.t_s[0], job.t_s[-1] + 0.5 * dt, dt)
        q = np.column_stack([np.interp(t, job.t_s, job.q_rad[:, j]) for j in range(job.n_joints)])
        name = self.identifier(job.program_name)
        prep = self.prepare(job)
        lines = self.program_start(None, prep) + self.tool(None, prep)
        lines += [f"# servoj stream: {len(t)} samples at {self.rate_hz:g} Hz"]
        lines += self.move(None, prep, prep.motion(0))
        fmt_q = ",".join(["{:.6f}"] * job.n_joints)
        tail = f"], t={dt:g}, lookahead_time={self.lookahead_s:g}, gain={self.gain})"
        lines += ["servoj([" + fmt_q.format(*row) + tail for row in q]
        lines += ["stopj(2.0)"] + self.program_end(None, prep)
        body = "\n".join("  " + ln for ln in lines)
        text = f"def {name}():\n{body}\nend\n{name}()\n"
        return ProgramFiles({f"{name}.script": text}, self.name, f"{name}.script")

    def read(self, files, main):
        from .readers import read_urscript
        return read_urscript(files, main, getattr(self, "_T_ctrl", self.T_controller_model))
