"""KUKA KRL (KR C4, KSS 8.x): a .src/.dat pair per program, long paths split into called modules.

Conventions (as in real KRL programs, e.g. shared/reference/krl):

* ``DEF name( )`` in ``name.src`` and ``DEFDAT name`` in ``name.dat``; identifiers <= 24 characters;
* the BAS initialisation fold (``BAS (#INITMOV,0 )``) at the start of the main program;
* ``$TOOL`` (flange -> TCP) and ``$BASE`` (robot base -> scan frame) from the cell as
  ``{X, Y, Z, A, B, C}`` in mm and degrees, A-B-C the intrinsic Z-Y'-X'' Euler angles;
  the targets are written in ``$BASE`` (the scan frame).  ``$BASE`` is relative to ``$WORLD``, which
  is the robot base ``$ROBROOT`` on a floor-mounted robot with the default $ROBROOT; a robot mounted
  otherwise needs the cell's T_base_scan composed with its $ROBROOT;
* the first motion a PTP to an ``E6AXIS`` with all axis values, then one ``LIN`` per path point to an
  ``E6POS`` declared in the .dat, with ``$VEL.CP`` (m/s) from the timing and ``$APO.CDIS`` (mm)
  blending (``C_DIS``);
* S and T of every target from the joint configuration actually chosen:
  T bit j = 1 when axis j+1 < 0 deg; S bit0 = wrist centre behind axis 1 (overhead area),
  S bit1 = 1 when A3 >= phi (elbow up, i.e. *not* ``CFG_ELBOW_DOWN``), S bit2 = A5 <= 0 (wrist flipped).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import (CFG_ELBOW_DOWN, CFG_SHOULDER_BACK, CFG_WRIST_FLIP, PostProcessor, euler_zyx_deg, fmt,
                   fmt_table, joint_move_texts, text_codes)

HEADER = "&ACCESS RVP\n&REL 1\n&PARAM TEMPLATE = C:\\KRC\\Roboter\\Template\\vorgabe\n&PARAM EDITMASK = *\n"
EXT_DECLS = """;FOLD EXTERNAL DECLARATIONS;%{PE}%MKUKATPBASIS,%CEXT,%VCOMMON,%P
;FOLD BASISTECH EXT;%{PE}%MKUKATPBASIS,%CEXT,%VEXT,%P
EXT  BAS (BAS_COMMAND  :IN,REAL  :IN )
DECL INT SUCCESS
;ENDFOLD (BASISTECH EXT)
;ENDFOLD (EXTERNAL DECLARATIONS)"""
BAS_INI = """;FOLD INI;%{PE}
  ;FOLD BASISTECH INI
    GLOBAL INTERRUPT DECL 3 WHEN $STOPMESS==TRUE DO IR_STOPM ( )
    INTERRUPT ON 3
    BAS (#INITMOV,0 )
  ;ENDFOLD (BASISTECH INI)
;ENDFOLD (INI)"""
EXT_ZERO = ",".join(f"E{k} 0.0" for k in range(1, 7))


def status_turn(q_deg: np.ndarray, config: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """KUKA Status and Turn per point: q_deg (N, 6) controller degrees, config (N,) bits -> (S, T) int arrays."""
    q = np.atleast_2d(q_deg)
    c = np.asarray(config, np.int64)
    T = ((q[:, :6] < 0) * (1 << np.arange(q[:, :6].shape[1]))).sum(axis=1)
    S = ((c & CFG_SHOULDER_BACK) != 0) * 1 + ((c & CFG_ELBOW_DOWN) == 0) * 2 + ((c & CFG_WRIST_FLIP) != 0) * 4
    return S.astype(int), T.astype(int)


@dataclass(frozen=True, eq=False)
class StatusTurn:
    """KUKA Status and Turn of every motion (``KukaKrlPost.brand_data``): (N,) int arrays; and the
    text of every motion's numbers, formatted once per render (``fmt_table``): ``target`` the E6POS
    aggregate, ``axes`` the E6AXIS values (joint moves only, else ''), ``vel`` $VEL.CP (m/s),
    ``apo`` $APO.CDIS (mm; used only where the motion's blend is > 0)."""

    status: np.ndarray
    turn: np.ndarray
    target: tuple = ()
    axes: tuple = ()
    vel: tuple = ()
    apo: tuple = ()


def frame_text(x_mm, abc_deg, d: int = 4) -> str:
    """A KRL FRAME aggregate ``{X .., Y .., Z .., A .., B .., C ..}``."""
    return ("{" + f"X {fmt(x_mm[0], d)},Y {fmt(x_mm[1], d)},Z {fmt(x_mm[2], d)},"
            f"A {fmt(abc_deg[0], 5)},B {fmt(abc_deg[1], 5)},C {fmt(abc_deg[2], 5)}" + "}")


class KukaKrlPost(PostProcessor):
    name = "kuka_krl"
    controller = "KUKA KR C4 (KSS 8.x)"
    file_types = (".src", ".dat")
    length_unit_m = 1e-3
    speed_unit_mps = 1.0          # $VEL.CP is in m/s
    max_identifier = 24
    n_joints = 6
    controller_keywords = ("KUKA",)
    max_points_per_file = 1200    # E6POS declarations per .dat (robot.toml [program] overrides)
    max_lines_per_file = 1400     # RoboDK's KRC4 post cuts at 1,400 lines
    ptp_velocity_pct = 20.0
    supports_force = True         # through the integrator's subroutines named in the cell ([force] krl_on/krl_off)

    @classmethod
    def force_problem(cls, force):
        """Force control on a KR C4 calls the integrator's routines: the cell must name them, as KRL names."""
        if not (force.krl_on and force.krl_off):
            return ("kuka_krl: force control on a KR C4 calls the integrator's subroutines; name them in "
                    "the cell file: [force] krl_on = \"FTC_ON\", krl_off = \"FTC_OFF\"")
        for key in ("krl_on", "krl_off"):
            v = getattr(force, key)
            if len(v) > cls.max_identifier or not v[0].isalpha() or not v.replace("_", "a").isalnum():
                return f"kuka_krl: [force] {key} = {v!r} is not a KRL name (<= 24 letters, digits, _)"
        return ""

    def orientations(self, R):
        return euler_zyx_deg(R)

    def brand_data(self, prep):
        S, T = status_turn(prep.q, prep.config)
        p, abc = prep.pos, prep.ori
        target = fmt_table("{X %.4f,Y %.4f,Z %.4f,A %.5f,B %.5f,C %.5f,S %d,T %d," + EXT_ZERO + "}",
                           p[:, 0], p[:, 1], p[:, 2], abc[:, 0], abc[:, 1], abc[:, 2], S, T)
        axes = joint_move_texts(prep, "A{j} %.5f")
        return StatusTurn(S, T, tuple(target), tuple(axes), tuple(fmt_table("%.4f", prep.speed)),
                          tuple(fmt_table("%.2f", prep.blend)))

    def _walk_size(self, prep, start, stop, end_exact, cache):
        """Lines and declarations of motions start..stop-1 (see ``PostProcessor._walk_size``): one
        instruction and one E6POS/E6AXIS each, $VEL.CP where it changes ($APO.CDIS where it changes
        between blended motions), the integrator's force routines around the passes under force
        (declared once per part)."""
        c = cache.get("krl")
        if c is None:
            bd = prep.brand
            vel = text_codes(bd.vel)
            c = cache["krl"] = (np.r_[0, np.cumsum(np.r_[False, vel[1:] != vel[:-1]])], text_codes(bd.apo))
        vel_change, apo = c
        comments, forces = self._walk_common(prep, start, stop, cache)
        if stop <= start:
            return 0, 0
        a = apo[start:stop][self._blended(prep.blend > 0, start, stop, end_exact)]
        n = stop - start
        modal = 1 + int(vel_change[stop] - vel_change[start + 1]) + (len(a) > 0) + int(np.count_nonzero(a[1:] != a[:-1]))
        return comments + n + modal + forces, n + 2 * (forces > 0)

    # ------------------------------------------------------------------ hooks
    def program_start(self, main, prep):
        job = prep.job
        return [BAS_INI, f";helmetcam: {len(job)} points, robot {job.robot}, feed {job.feed_mps * 1e3:.1f} mm/s",
                "$ADVANCE = 3", "$ORI_TYPE = #VAR"]

    def program_end(self, main, prep):
        return [";helmetcam: end of path"]

    def tool(self, main, prep):
        job = prep.job
        T = job.T_flange_tcp
        cog = job.tool_cog_m / self.length_unit_m
        return [f"$TOOL = {frame_text(T[:3, 3] / self.length_unit_m, euler_zyx_deg(T[None, :3, :3])[0])}",
                f"$LOAD.M = {fmt(job.tool_mass_kg, 3)}",
                f"$LOAD.CM = {frame_text(cog, (0.0, 0.0, 0.0))}"]

    def frame(self, main, prep):
        T = prep.job.T_base_scan
        return [f"$BASE = {frame_text(T[:3, 3] / self.length_unit_m, euler_zyx_deg(T[None, :3, :3])[0])}"]

    def move(self, part, prep, m):
        """The start: PTP to all axis values at the BAS start speed.  Else $VEL.CP (m/s) and
        $APO.CDIS (mm) when they change, then PTP (a reconfiguration, exact stop) or LIN to an
        E6POS with the S/T of the chosen joints (C_DIS when blended)."""
        bd, i = prep.brand, m.index
        if m.start:
            part.decls.append(f"DECL E6AXIS XSTART={{{bd.axes[i]},{EXT_ZERO}}}")
            return [f"BAS (#VEL_PTP,{self.ptp_velocity_pct:g} )", f"BAS (#ACC_PTP,{self.ptp_velocity_pct:g} )",
                    "PTP XSTART"]
        v = bd.vel[i]
        lines = [f"$VEL.CP = {v}"] if self.changed(part, "vel", v) else []
        if m.blend > 0 and self.changed(part, "apo", bd.apo[i]):
            lines.append(f"$APO.CDIS = {bd.apo[i]}")
        if m.joint:
            name = f"XJ{m.row}" if m.row >= 0 else f"XJV{i}"
            part.decls.append(f"DECL E6AXIS {name}={{{bd.axes[i]},{EXT_ZERO}}}")
            return lines + [f"PTP {name}"]
        name = f"XP{m.row}" if m.row >= 0 else f"XV{i}"
        part.decls.append(f"DECL E6POS {name}={bd.target[i]}")
        return lines + [f"LIN {name} C_DIS" if m.blend > 0 else f"LIN {name}"]

    def comment(self, text):
        return [f";{text}"]

    # ------------------------------------------------------------------ force control
    def _declare_force(self, part, prep):
        if not part.state.get("ext_force"):
            part.state["ext_force"] = True
            f = prep.job.force
            part.decls += [f"EXT {f.krl_on} (REAL :IN )", f"EXT {f.krl_off} ( )"]

    def force_on(self, part, prep, m):
        """The integrator's routine with the pass's force in N (the ramp and the frame are theirs)."""
        self._declare_force(part, prep)
        return [f"{prep.job.force.krl_on}({fmt(prep.job.force.force_n, 1)})"]

    def force_off(self, part, prep, m):
        self._declare_force(part, prep)
        return [f"{prep.job.force.krl_off}( )"]

    def call(self, main, part):
        return [f"{part.name}( )"]

    def files(self, part, prep, is_main):
        body = "\n".join(("  " + ln if not ln.startswith(";FOLD") and "\n" not in ln else ln) for ln in part.body)
        src = f"{HEADER}DEF {part.name}( )\n{body}\nEND\n"
        decls = "\n".join(part.decls)
        dat = f"{HEADER}DEFDAT {part.name}\n{EXT_DECLS}\n{decls}\nENDDAT\n"
        return {f"{part.name}.src": src, f"{part.name}.dat": dat}

    def main_file(self, main):
        return f"{main.name}.src"

    def status_problems(self, status, q_rad, config):
        """T against the joint signs, S bit2 against the sign of A5, S bits 0-1 against the configuration."""
        q = np.degrees(q_rad)
        S, T = status_turn(q, [config])
        out = []
        if status.get("T") != T[0]:
            out.append(f"T {status.get('T')} but the joint signs give {T[0]}")
        wrist = (status.get("S", 0) >> 2) & 1
        if abs(q[4]) > 1e-6 and wrist != int(q[4] < 0):
            out.append(f"S {status.get('S')}: wrist bit disagrees with A5 = {q[4]:.3f} deg")
        if (status.get("S", 0) & 3) != (S[0] & 3):
            out.append(f"S {status.get('S')} but the configuration {config} gives {S[0]}")
        return out

    def read(self, files, main):
        from .readers import read_krl
        return read_krl(files, main)
