"""ABB RAPID (IRC5, RobotWare 6): a MODULE per program, long paths split into called modules.

Conventions:

* ``PERS tooldata`` (robhold TRUE, flange -> TCP, mass > 0) and ``PERS wobjdata`` (uframe = robot
  base -> scan frame, relative to the world frame, which is the base frame in the default
  single-robot configuration); robtargets are written in the work object, mm, normalised quaternions
  [q1..q4] = [w, x, y, z];
* confdata ``[cf1, cf4, cf6, cfx]``: cf1/cf4/cf6 the quadrants ``floor(q / 90 deg)`` of axes 1, 4, 6;
  cfx = 4 * (wrist centre behind axis 1) + 2 * (wrist centre behind the lower arm, elbow down)
  + (axis 5 negative), from the configuration bits the robot stage chose;
* unused external axes 9E9; ``speeddata`` per segment from the timing (v_tcp mm/s) and ``zonedata``
  from the non-overlapping blend radius;
* ``MoveAbsJ`` to the start, then one ``MoveL`` per path point; identifiers <= 32 characters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import (CFG_ELBOW_DOWN, CFG_SHOULDER_BACK, CFG_WRIST_FLIP, PostProcessor, distinct, fmt, fmt_table,
                   joint_move_texts, quat_wxyz, text_codes)

EAX = "[9E9,9E9,9E9,9E9,9E9,9E9]"
TOOL = "tHelmetcam"
WOBJ = "wHelmetcam"
LOAD = "ldHelmetcam"


def confdata(q_deg: np.ndarray, config: np.ndarray) -> np.ndarray:
    """(N, 4) int [cf1, cf4, cf6, cfx] from controller joint degrees (N, 6) and configuration bits (N,)."""
    q = np.atleast_2d(q_deg)
    c = np.asarray(config, np.int64)
    quad = np.floor(q[:, [0, 3, 5]] / 90.0 + 1e-12).astype(int)
    cfx = 4 * ((c & CFG_SHOULDER_BACK) != 0) + 2 * ((c & CFG_ELBOW_DOWN) != 0) + ((c & CFG_WRIST_FLIP) != 0)
    return np.column_stack([quad, cfx]).astype(int)


@dataclass(frozen=True, eq=False)
class Confdata:
    """ABB confdata of every motion (``AbbRapidPost.brand_data``): (N, 4) int [cf1, cf4, cf6, cfx]; and
    the text of every motion's numbers, formatted once per render (``fmt_table``): ``target`` the
    robtarget, ``joints`` the jointtarget axis values (joint moves only, else ''), ``speed`` v_tcp
    (mm/s) and its speeddata name, ``zone`` the blend radius (mm; used where the motion's blend is
    > 0) and its zonedata name, ``force`` the contact force (N)."""

    conf: np.ndarray
    target: tuple = ()
    joints: tuple = ()
    speed: tuple = ()
    speed_name: tuple = ()
    zone: tuple = ()
    zone_name: tuple = ()
    force: tuple = ()


def pose_text(p_mm, q_wxyz) -> str:
    return (f"[[{fmt(p_mm[0], 4)},{fmt(p_mm[1], 4)},{fmt(p_mm[2], 4)}],"
            f"[{','.join(fmt(v, 9) for v in q_wxyz)}]]")


def _num_name(prefix: str, text: str) -> str:
    return prefix + text.replace(".", "_").replace("-", "m")


class AbbRapidPost(PostProcessor):
    name = "abb_rapid"
    controller = "ABB IRC5 (RobotWare 6)"
    file_types = (".mod",)
    length_unit_m = 1e-3
    speed_unit_mps = 1e-3          # speeddata v_tcp in mm/s
    max_identifier = 32
    n_joints = 6
    controller_keywords = ("ABB",)
    name_reserve = 4               # "_run" of the routine in a part module
    supports_force = True          # option Force Control: FCCalib, FCPress1LStart, FCPressL, FCPressEnd, FCDeact
    force_threshold_pct = 80       # FCPress1LStart ForceThreshold: % of the force that counts as contact
    max_points_per_file = 2400     # robtargets per module (robot.toml [program] overrides)
    max_lines_per_file = 5000      # RoboDK's ABB post cuts at 5,000 lines
    blend_quantum = 0.01

    def orientations(self, R):
        return quat_wxyz(R)

    def brand_data(self, prep):
        cf = confdata(prep.q, prep.config)
        p, o = prep.pos, prep.ori
        target = fmt_table("[[%.4f,%.4f,%.4f],[%.9f,%.9f,%.9f,%.9f],[%d,%d,%d,%d]," + EAX + "]",
                           *p.T, *o.T, *cf.T)
        joints = joint_move_texts(prep, "%.5f")
        speed, zone = fmt_table("%.1f", prep.speed), fmt_table("%.2f", prep.blend)
        names = {t: _num_name("vh", t) for t in set(speed)}
        znames = {t: _num_name("zh", t) for t in set(zone)}
        return Confdata(cf, tuple(target), tuple(joints), tuple(speed), tuple(names[t] for t in speed),
                        tuple(zone), tuple(znames[t] for t in zone), tuple(fmt_table("%.1f", prep.force)))

    def _walk_size(self, prep, start, stop, end_exact, cache):
        """Lines and declarations of motions start..stop-1 (see ``PostProcessor._walk_size``): one
        instruction and one target each, FCCalib / FCDeact around the passes under force, and the
        speeddata and zonedata the part declares at their first use."""
        c = cache.get("rapid")
        if c is None:
            bd = prep.brand
            c = cache["rapid"] = (text_codes(bd.speed_name), text_codes(bd.zone_name), ~prep.joint & (prep.blend > 0))
        speed, zone, zoned = c
        comments, forces = self._walk_common(prep, start, stop, cache)
        n = stop - start
        z = self._blended(zoned, start, stop, end_exact)
        return comments + n + forces, n + distinct(speed[start:stop]) + distinct(zone[start:stop][z])

    # ------------------------------------------------------------------ hooks
    def program_start(self, main, prep):
        job = prep.job
        return [f"! helmetcam: {len(job)} points, robot {job.robot}, feed {job.feed_mps * 1e3:.1f} mm/s",
                "ConfL \\On;"]

    def program_end(self, main, prep):
        return ["! helmetcam: end of path"]

    def tool(self, main, prep):
        job = prep.job
        T = job.T_flange_tcp
        mass = max(job.tool_mass_kg, 0.001)   # RAPID refuses a robot-held tool without mass
        cog = job.tool_cog_m / self.length_unit_m
        main.decls.append(
            f"PERS tooldata {TOOL} := [TRUE,{pose_text(T[:3, 3] / self.length_unit_m, quat_wxyz(T[None, :3, :3])[0])},"
            f"[{fmt(mass, 3)},[{fmt(cog[0], 3)},{fmt(cog[1], 3)},{fmt(cog[2], 3)}],[1,0,0,0],0,0,0]];")
        if job.has_force:   # the load the force sensor is calibrated with (FCCalib)
            main.decls.append(f"PERS loaddata {LOAD} := [{fmt(mass, 3)},[{fmt(cog[0], 3)},{fmt(cog[1], 3)},"
                              f"{fmt(cog[2], 3)}],[1,0,0,0],0,0,0];")
        return []

    def frame(self, main, prep):
        T = prep.job.T_base_scan
        uframe = pose_text(T[:3, 3] / self.length_unit_m, quat_wxyz(T[None, :3, :3])[0])
        main.decls.append(f"PERS wobjdata {WOBJ} := [FALSE,TRUE,\"\",{uframe},[[0,0,0],[1,0,0,0]]];")
        return []

    def _speeddata(self, part, v: str, name: str) -> str:
        """The speeddata ``name`` for the speed ``v`` (mm/s, as written), declared in the part at its
        first use."""
        seen = part.state.get("speeds")
        if seen is None:
            seen = part.state["speeds"] = set()
        if name not in seen:
            seen.add(name)
            part.decls.append(f"LOCAL CONST speeddata {name} := [{v},500,5000,1000];")
        return name

    def _zonedata(self, part, blend, r: str, name: str) -> str:
        """The zonedata ``name`` for the blend radius ``blend`` (mm, written ``r``; "fine" at 0),
        declared at its first use."""
        if blend <= 0:
            return "fine"
        seen = part.state.get("zones")
        if seen is None:
            seen = part.state["zones"] = set()
        if name not in seen:
            seen.add(name)
            part.decls.append(f"LOCAL CONST zonedata {name} := [FALSE,{r},{r},{r},{fmt(0.1 * blend, 3)},{r},"
                              f"{fmt(0.1 * blend, 3)}];")
        return name

    def move(self, part, prep, m):
        """MoveAbsJ to the start (v100) and at reconfigurations (exact stop), MoveL to a robtarget with
        the confdata of the chosen joints, or under force FCPress1LStart / FCPressL / FCPressEnd."""
        bd, i = prep.brand, m.index
        vel = "v100" if i == 0 else self._speeddata(part, bd.speed[i], bd.speed_name[i])
        if m.joint:
            name = "jStart" if i == 0 else (f"j{m.row}" if m.row >= 0 else f"jv{i}")
            part.decls.append(f"LOCAL CONST jointtarget {name} := [[{bd.joints[i]}],{EAX}];")
            return [f"MoveAbsJ {name}\\NoEOffs, {vel}, fine, {TOOL}\\WObj:={WOBJ};"]
        zone = self._zonedata(part, m.blend, bd.zone[i], bd.zone_name[i])    # (a part's last motion: blend 0)
        name = f"p{m.row}" if m.row >= 0 else f"pv{i}"
        part.decls.append(f"LOCAL CONST robtarget {name} := {bd.target[i]};")
        tail = f"{TOOL}\\WObj:={WOBJ};"
        if m.force_n > 0:
            return [self._force_move(prep, m, name, vel, zone, tail)]
        return [f"MoveL {name}, {vel}, {zone}, {tail}"]

    # ------------------------------------------------------------------ force control
    def force_on(self, part, prep, m):
        return [f"FCCalib {LOAD};"]

    def _force_move(self, prep, m, name, vel, zone, tail) -> str:
        """FCPress1LStart to the first contact point (\\Fz along the tool z, the ramp as \\ForceChange),
        FCPressL through the pass with the force of each point, FCPressEnd at the last point."""
        spec, job = prep.job.force, prep.job
        if m.force_first:
            opt = ""
            if spec.ramp_m > 0:
                rate = spec.force_n * job.feed_mps / spec.ramp_m        # N/s over the ramp at the feed
                opt = f"\\ForceChange:={fmt(rate, 1)}"
            opt += f"\\PosSupvDist:={fmt(spec.deviation_m / self.length_unit_m, 1)}"
            return (f"FCPress1LStart {name}, {vel}, \\Fz:={prep.brand.force[m.index]}, {self.force_threshold_pct}, "
                    f"{opt}, {zone}, {tail}")
        if m.force_last:
            return f"FCPressEnd {name}, {vel}, {tail}"
        return f"FCPressL {name}, {vel}, {prep.brand.force[m.index]}, {zone}, {tail}"

    def force_off(self, part, prep, m):
        return ["FCDeact;"]

    def comment(self, text):
        return [f"! {text}"]

    def call(self, main, part):
        return [f"{part.name}_run;"]

    def files(self, part, prep, is_main):
        proc = "main" if is_main else f"{part.name}_run"
        decls = "\n".join("  " + d for d in part.decls)
        body = "\n".join("    " + ln for ln in part.body)
        head = "" if is_main else f"  ! part {part.index} of program {prep.job.program_name}\n"
        text = f"MODULE {part.name}\n{head}{decls}\n\n  PROC {proc}()\n{body}\n  ENDPROC\nENDMODULE\n"
        return {f"{part.name}.mod": text}

    def main_file(self, main):
        return f"{main.name}.mod"

    def status_problems(self, status, q_rad, config):
        """cf1/cf4/cf6 against the joint quadrants, cfx bit0 against A5's sign, the rest against the configuration."""
        q = np.degrees(q_rad)
        cf = list(status.get("conf", []))
        want = confdata(q, [config])[0]
        out = []
        quad = [int(np.floor(q[j] / 90.0 + 1e-12)) for j in (0, 3, 5)]
        if cf[:3] != quad:
            out.append(f"cf1/cf4/cf6 {cf[:3]} but the joints are in quadrants {quad}")
        if len(cf) < 4 or (abs(q[4]) > 1e-6 and (cf[3] & 1) != int(q[4] < 0)):
            out.append(f"cfx {cf[3:]} disagrees with axis 5 = {q[4]:.3f} deg")
        elif cf[3] != want[3]:
            out.append(f"cfx {cf[3]} but the configuration {config} gives {want[3]}")
        return out

    def read(self, files, main):
        from .readers import read_rapid
        return read_rapid(files, main)
