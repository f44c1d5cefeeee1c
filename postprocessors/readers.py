"""Readers of the subset of KRL, RAPID and URScript that the post-processors write (for round trips).

Each reader follows the main program (and the parts it calls) in execution order and returns a
``ParsedProgram``: one ``Motion`` per motion instruction, with Cartesian targets converted back to
the robot base frame (metres, rotation matrices) and joint targets to radians.  These are not
general parsers of the languages: they read what helmetcam writes and fail loudly on anything else.

KRL REAL and RAPID num are 32-bit floats on the controllers, so those readers round every number
to float32 as the controller would store it; the round trip then includes that loss.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass, field

import numpy as np

from .base import MM, rot_from_euler_zyx_deg, rot_from_quat_wxyz, rot_from_rotvec


@dataclass
class Motion:
    """One motion instruction read back.

    kind:   "joint" (q_rad given) or "linear" (T_base_tcp given).
    q_rad:  (J,) joint values, rad, controller convention (joint moves).
    T_base_tcp: (4, 4) target in the robot base frame, m (linear moves).
    status: brand-specific configuration numbers as written ({"S":, "T":} or {"conf": [cf1, cf4, cf6, cfx]}).
    speed_mps, blend_m: the speed and blend radius in force for this motion (None if not given).
    """

    kind: str
    q_rad: np.ndarray | None = None
    T_base_tcp: np.ndarray | None = None
    status: dict = field(default_factory=dict)
    speed_mps: float | None = None
    blend_m: float | None = None
    name: str = ""


@dataclass
class ParsedProgram:
    """A program read back: motions in execution order, the tool and work-object frames, names used,
    and the force-control instructions (``events``: ``at`` = the number of motions before it, ``name``,
    and per brand ``force_n``, ``frame`` (4, 4), ``selection``, ``wrench``, ``type``, ``limits``)."""

    motions: list
    T_flange_tcp: np.ndarray
    T_base_frame: np.ndarray
    tool_mass_kg: float | None
    identifiers: list = field(default_factory=list)
    events: list = field(default_factory=list)   # force control: {"at": motions before it, "name", ...}


def _T(R, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


class ReadError(ValueError):
    """The text is not in the subset the reader understands."""


# ----------------------------------------------------------------------------- KRL
_AGG = re.compile(r"([A-Za-z]\w*)\s+([-+]?[0-9.]+(?:[eE][-+]?\d+)?)")


def _f32(v) -> float:
    """A number as the controller stores it (IEEE single precision)."""
    return float(np.float32(v))


def _krl_agg(text: str) -> dict:
    return {k.upper(): _f32(v) for k, v in _AGG.findall(text)}


def _krl_frame(text: str) -> np.ndarray:
    d = _krl_agg(text)
    return _T(rot_from_euler_zyx_deg([d["A"], d["B"], d["C"]])[0], np.array([d["X"], d["Y"], d["Z"]]) * MM)


def read_krl(files: dict, main: str) -> ParsedProgram:
    """Read a KRL .src/.dat set written by ``KukaKrlPost`` (``main`` the main .src file name)."""
    lower = {k.lower(): k for k in files}

    def text(name):
        key = lower.get(name.lower())
        if key is None:
            raise ReadError(f"KRL: file {name} is missing")
        return files[key]

    state = {"base": np.eye(4), "tool": np.eye(4), "mass": None, "vel": None, "apo": None}
    motions: list[Motion] = []
    idents: list[str] = []
    events: list[dict] = []

    def run(module: str, depth: int = 0):
        if depth > 4:
            raise ReadError("KRL: calls nested too deep")
        src, dat = text(module + ".src"), text(module + ".dat")
        m = re.search(r"^DEF\s+(\w+)\s*\(\s*\)", src, re.M)
        d = re.search(r"^DEFDAT\s+(\w+)", dat, re.M)
        if not m or not d or m.group(1).lower() != module.lower() or d.group(1).lower() != module.lower():
            raise ReadError(f"KRL: DEF/DEFDAT names of {module} do not match the file names")
        idents.append(m.group(1))
        data = {}
        ext = {e.upper() for e in re.findall(r"^EXT\s+(\w+)", dat, re.M)} - {"BAS"}
        for mm in re.finditer(r"^DECL\s+(E6POS|E6AXIS)\s+(\w+)\s*=\s*\{([^}]*)\}", dat, re.M):
            data[mm.group(2).upper()] = (mm.group(1), _krl_agg(mm.group(3)))
            idents.append(mm.group(2))
        body = src[m.end():src.rfind("END")]
        for raw in body.splitlines():
            ln = raw.strip()
            if not ln or ln.startswith(";") or ln.startswith("&"):
                continue
            if ln.startswith("$TOOL"):
                state["tool"] = _krl_frame(ln)
            elif ln.startswith("$BASE"):
                state["base"] = _krl_frame(ln)
            elif ln.startswith("$LOAD.M"):
                state["mass"] = float(ln.split("=")[1])
            elif ln.startswith("$VEL.CP"):
                state["vel"] = float(ln.split("=")[1])
            elif ln.startswith("$APO.CDIS"):
                state["apo"] = float(ln.split("=")[1]) * MM
            elif ln.startswith(("PTP ", "LIN ")):
                words = ln.split()
                kind, name = data.get(words[1].upper(), (None, None))
                if kind is None:
                    raise ReadError(f"KRL {module}: point {words[1]} is not declared in the .dat")
                blend = state["apo"] if "C_DIS" in words[2:] else 0.0
                if kind == "E6AXIS":
                    q = np.radians([name[f"A{j}"] for j in range(1, 7)])
                    motions.append(Motion("joint", q_rad=q, blend_m=blend, name=words[1]))
                else:
                    if words[0] != "LIN":
                        raise ReadError("KRL: a PTP to an E6POS is outside the subset")
                    T = state["base"] @ _krl_frame_from(name)
                    motions.append(Motion("linear", T_base_tcp=T, status={"S": int(name["S"]), "T": int(name["T"])},
                                          speed_mps=state["vel"], blend_m=blend, name=words[1]))
            elif re.match(r"^\w+\s*\(", ln) and ln.split("(")[0].strip().upper() in ext:
                name = ln.split("(")[0].strip()
                arg = ln[ln.index("(") + 1:ln.rindex(")")].strip()
                events.append({"at": len(motions), "name": name, "force_n": float(arg) if arg else None})
            elif re.match(r"^\w+\s*\(\s*\)$", ln):
                run(ln.split("(")[0].strip(), depth + 1)
            elif ln.startswith(("$", "BAS", "GLOBAL", "INTERRUPT")):
                continue
            else:
                raise ReadError(f"KRL {module}: cannot read {ln!r}")

    run(main.rsplit(".", 1)[0])
    return ParsedProgram(motions, state["tool"], state["base"], state["mass"], idents, events)


def _krl_frame_from(d: dict) -> np.ndarray:
    return _T(rot_from_euler_zyx_deg([d["A"], d["B"], d["C"]])[0], np.array([d["X"], d["Y"], d["Z"]]) * MM)


# ----------------------------------------------------------------------------- RAPID
_DECL = re.compile(r"^\s*(?:LOCAL\s+)?(CONST|PERS|VAR)\s+(\w+)\s+(\w+)\s*:=\s*(.*);\s*$", re.M)


def _rapid_value(text: str):
    t = re.sub(r"\bTRUE\b", "True", re.sub(r"\bFALSE\b", "False", text))
    return ast.literal_eval(t)


def _rapid_pose(v) -> np.ndarray:
    q = np.array(v[1], np.float32).astype(float)
    return _T(rot_from_quat_wxyz(q / np.linalg.norm(q))[0], np.array(v[0], np.float32).astype(float) * MM)


def read_rapid(files: dict, main: str) -> ParsedProgram:
    """Read RAPID modules written by ``AbbRapidPost`` (``main`` the main module file)."""
    modules = {}   # module name -> (data dict, procs dict)
    global_data = {}
    procs = {}
    idents = []
    for fname, txt in files.items():
        m = re.search(r"^MODULE\s+(\w+)", txt, re.M)
        if not m or not re.search(r"^ENDMODULE\s*$", txt, re.M):
            raise ReadError(f"RAPID: {fname} is not a MODULE ... ENDMODULE")
        mod = m.group(1)
        idents.append(mod)
        data = {}
        for d in _DECL.finditer(txt):
            _, typ, name, val = d.groups()
            data[name] = (typ, _rapid_value(val))
            idents.append(name)
            if not d.group(0).lstrip().startswith("LOCAL"):
                global_data[name] = data[name]
        for p in re.finditer(r"^\s*PROC\s+(\w+)\s*\(\s*\)\s*$(.*?)^\s*ENDPROC", txt, re.M | re.S):
            procs[p.group(1)] = (mod, p.group(2))
            idents.append(p.group(1))
        modules[mod] = data
    main_mod = main.rsplit(".", 1)[0]
    if "main" not in procs or procs["main"][0] != main_mod:
        raise ReadError(f"RAPID: no PROC main() in module {main_mod}")
    motions: list[Motion] = []
    events: list[dict] = []
    frames = {}

    def lookup(mod, name):
        if name in modules[mod]:
            return modules[mod][name]
        if name in global_data:
            return global_data[name]
        raise ReadError(f"RAPID {mod}: {name} is not declared")

    def run(proc, depth=0):
        mod, body = procs[proc]
        for raw in body.splitlines():
            ln = raw.strip()
            if not ln or ln.startswith("!"):
                continue
            if not ln.endswith(";"):
                raise ReadError(f"RAPID {mod}: statement without ';': {ln!r}")
            ln = ln[:-1].strip()
            if ln.startswith(("MoveL ", "MoveAbsJ ")):
                instr, rest = ln.split(None, 1)
                args = [a.strip() for a in rest.split(",")]
                target = args[0].split("\\")[0]
                speed, zone, tool = args[1], args[2], args[3]
                tname, _, wname = tool.partition("\\WObj:=")
                tool_v = lookup(mod, tname.strip())[1]
                wobj_v = lookup(mod, wname.strip())[1]
                frames["tool"] = (_rapid_pose(tool_v[1]), float(tool_v[2][0]))
                T_wobj = _rapid_pose(wobj_v[3]) @ _rapid_pose(wobj_v[4])
                frames["wobj"] = T_wobj
                zv = None if zone == "fine" else float(lookup(mod, zone)[1][1]) * MM
                blend = 0.0 if zone == "fine" else zv
                if instr == "MoveAbsJ":
                    typ, v = lookup(mod, target)
                    if typ != "jointtarget":
                        raise ReadError(f"RAPID: MoveAbsJ to a {typ}")
                    motions.append(Motion("joint", q_rad=np.radians(np.array(v[0], np.float32).astype(float)),
                                          blend_m=blend, name=target))
                else:
                    typ, v = lookup(mod, target)
                    if typ != "robtarget":
                        raise ReadError(f"RAPID: MoveL to a {typ}")
                    sp = lookup(mod, speed)[1]
                    motions.append(Motion("linear", T_base_tcp=T_wobj @ _rapid_pose(v), status={"conf": list(v[2])},
                                          speed_mps=float(sp[0]) * MM, blend_m=blend, name=target))
            elif ln.startswith(("FCPress1LStart ", "FCPressL ", "FCPressEnd ")):
                instr, rest = ln.split(None, 1)
                args = [a.strip() for a in rest.split(",")]
                tname, _, wname = args[-1].partition("\\WObj:=")
                T_wobj = _rapid_pose(lookup(mod, wname.strip())[1][3]) @ _rapid_pose(lookup(mod, wname.strip())[1][4])
                typ, v = lookup(mod, args[0])
                if typ != "robtarget":
                    raise ReadError(f"RAPID: {instr} to a {typ}")
                ev = {"at": len(motions), "name": instr}
                if instr == "FCPress1LStart":
                    fz = re.search(rf"\\Fz:=({_NUM})", rest)
                    ev.update(force_n=float(fz.group(1)) if fz else None, threshold=float(args[3]),
                              options=args[4], zone=args[5])
                elif instr == "FCPressL":
                    ev.update(force_n=float(args[2]), zone=args[3])
                events.append(ev)
                sp = lookup(mod, args[1])[1]
                motions.append(Motion("linear", T_base_tcp=T_wobj @ _rapid_pose(v), status={"conf": list(v[2])},
                                      speed_mps=float(sp[0]) * MM, name=args[0]))
            elif ln.startswith(("FCCalib ", "FCDeact")):
                words = ln.split()
                ev = {"at": len(motions), "name": words[0]}
                if words[0] == "FCCalib":
                    ev["load"] = lookup(mod, words[1])[1]
                events.append(ev)
            elif re.match(r"^\w+$", ln) and ln in procs:
                if depth > 4:
                    raise ReadError("RAPID: calls nested too deep")
                run(ln, depth + 1)
            elif ln.startswith(("ConfL", "ConfJ", "SingArea")):
                continue
            else:
                raise ReadError(f"RAPID {mod}: cannot read {ln!r}")

    run("main")
    tool_T, mass = frames.get("tool", (np.eye(4), None))
    return ParsedProgram(motions, tool_T, frames.get("wobj", np.eye(4)), mass, idents, events)


# ----------------------------------------------------------------------------- URScript
_NUM = r"[-+]?[0-9.]+(?:[eE][-+]?\d+)?"


def _ur_kw(text: str, key: str):
    m = re.search(rf"\b{key}\s*=\s*({_NUM})", text)
    return float(m.group(1)) if m else None


def _ur_list(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split(",")])


def read_urscript(files: dict, main: str, T_controller_model: np.ndarray) -> ParsedProgram:
    """Read the URScript(s) written by ``UrScriptPost``: ``main``, then the other scripts of a split
    program in name order (run one after another); poses in the robot model's base frame."""
    order = [main] + sorted(f for f in files if f != main and f.endswith(".script"))
    parsed = [_read_one_urscript(files[f], T_controller_model) for f in order]
    first = parsed[0]
    for p in parsed[1:]:
        for ev in p.events:
            ev["at"] += len(first.motions)
        first.events.extend(p.events)
        first.motions.extend(p.motions)
        first.identifiers.extend(p.identifiers)
    return first


def _read_one_urscript(txt: str, T_controller_model: np.ndarray) -> ParsedProgram:
    m = re.search(r"^def\s+(\w+)\(\):\s*$", txt, re.M)
    if not m or not re.search(rf"^end\s*$\n^{m.group(1)}\(\)\s*$", txt, re.M):
        raise ReadError("URScript: no 'def name(): ... end' followed by the call 'name()'")
    T_model_ctrl = np.linalg.inv(T_controller_model)
    tool, mass = np.eye(4), None
    motions: list[Motion] = []
    events: list[dict] = []
    body = txt[m.end():txt.rfind("\nend")]
    for raw in body.splitlines():
        ln = raw.strip()
        if not ln or ln.startswith("#"):
            continue
        if ln.startswith("set_tcp("):
            v = _ur_list(re.search(r"p\[([^\]]*)\]", ln).group(1))
            tool = _T(rot_from_rotvec(v[3:])[0], v[:3])
        elif ln.startswith("set_payload("):
            mass = float(re.match(rf"set_payload\(\s*({_NUM})", ln).group(1))
        elif ln.startswith(("movej(", "servoj(")):
            q = _ur_list(re.search(r"\(\[([^\]]*)\]", ln).group(1))
            motions.append(Motion("joint", q_rad=q, blend_m=_ur_kw(ln, "r") or 0.0, speed_mps=None,
                                  name=ln.split("(")[0]))
        elif ln.startswith(("movel(", "movep(")):
            v = _ur_list(re.search(r"p\[([^\]]*)\]", ln).group(1))
            T = T_model_ctrl @ _T(rot_from_rotvec(v[3:])[0], v[:3])
            motions.append(Motion("linear", T_base_tcp=T, speed_mps=_ur_kw(ln, "v"),
                                  blend_m=_ur_kw(ln, "r") or 0.0, name=ln.split("(")[0]))
        elif ln.startswith("force_mode("):
            fr = _ur_list(re.search(r"p\[([^\]]*)\]", ln).group(1))
            lists = re.findall(r"(?<!p)\[([^\]]*)\]", ln)
            typ = int(re.search(r"\],\s*(\d+)\s*,\s*\[", ln).group(1))
            sel, wrench, lim = (_ur_list(x) for x in lists[-3:])
            events.append({"at": len(motions), "name": "force_mode", "type": typ, "selection": sel, "wrench": wrench,
                           "limits": lim, "frame": T_model_ctrl @ _T(rot_from_rotvec(fr[3:])[0], fr[:3]),
                           "force_n": float(wrench[2])})
        elif ln in ("zero_ftsensor()", "end_force_mode()") or ln.startswith("force_mode_set_damping("):
            ev = {"at": len(motions), "name": ln.split("(")[0]}
            if ev["name"] == "force_mode_set_damping":
                ev["damping"] = float(ln[ln.index("(") + 1:ln.rindex(")")])
            events.append(ev)
        elif ln.startswith(("stopj(", "if point_dist(", "popup(")) or ln in ("halt", "end"):
            continue
        else:
            raise ReadError(f"URScript: cannot read {ln!r}")
    return ParsedProgram(motions, tool, np.eye(4), mass, [m.group(1)], events)
