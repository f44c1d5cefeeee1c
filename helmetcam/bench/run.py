"""``helmetcam bench run``: the time of a whole run, stage by stage, against issue 18's targets.

Cases: the demo helmet (``samples/demo_helmet.ply``) and simulated scans of the four shapes
(``helmetcam synth SHAPE --seed S``, S = ``--seed`` or 1), each on the three robots with automatic
placement, ``--post all`` (the posts of the robot's own brand) and the report.  The stages run in this
process after one warm-up run (compiled kernels loaded, imports done): wall times from the run's
own ``stages``; TOPP-RA is the timing stage's solver time (``timing.compute_s``).  The whole command
(``helmetcam run SCAN -o OUT --post all`` as a new process, imports included) is timed on the demo
helmet for each robot.  The paper's Table 3 (no robot stage) is printed beside: preprocessing
0.165 s (here: the surface), scan data repair 2.253 s, trajectory planning 0.091 s, total 10.523 s.
The host's load average is printed with the results (the machine may be shared).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .common import Check, finish

SHAPES = ("hemisphere", "m1", "pasgt", "stahlhelm")
ROBOTS = ("kuka_kr16_2", "abb_irb2400", "ur10e")
PAPER_S = {"surface": 0.165, "repair": 2.253, "plan": 0.091, "total": 10.523}
TARGET_S = {"robot": 2.0, "toppra": 0.5, "report": 1.0, "surface": 0.5, "repair": 1.0, "post": 0.15, "command": 5.0}
DEMO = Path(__file__).resolve().parents[2] / "samples" / "demo_helmet.ply"


def run_case(scan: Path, robot: str, out: Path) -> dict:
    """One in-process ``helmetcam run`` (stage times in seconds, feasibility, TOPP-RA time)."""
    from ..cli import build_parser
    from ..errors import InfeasibleError, StageError
    from ..pipeline import run_command
    from ..progress import Progress
    args = build_parser().parse_args(["run", str(scan), "-o", str(out), "--robot", robot, "--post", "all", "-q"])
    progress = Progress(quiet=True)
    t0 = time.perf_counter()
    feasible, why = True, ""
    report: dict = {}
    try:
        report = run_command(args, progress)
    except StageError as exc:
        if not isinstance(exc.error, InfeasibleError):
            raise
        feasible, why = False, str(exc.error).split(";")[0]
    wall = time.perf_counter() - t0
    st = dict(progress.times_s)
    if "report" in st:      # the report's cost on the run's path: starting its plot process, handing it data, the wait
        st["report"] += st.get("report.start", 0.0) + st.get("report.submit", 0.0)
    return {"scan": str(scan), "robot": robot, "feasible": feasible, "why": why, "wall_s": wall,
            "stages": st, "toppra_s": float((report.get("timing") or {}).get("compute_s", float("nan"))),
            "contacts": int((report.get("plan") or {}).get("contact_points", 0) or 0)}


def time_command(scan: Path, robot: str, out: Path) -> float:
    """Wall seconds of ``helmetcam run SCAN -o OUT --robot R --post all`` as a new process."""
    cmd = [sys.executable, "-m", "helmetcam.cli", "run", str(scan), "-o", str(out), "--robot", robot,
           "--post", "all", "-q"]
    t0 = time.perf_counter()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    dt = time.perf_counter() - t0
    return dt


def _row(c: dict) -> str:
    st = c["stages"]
    posts = [v for k, v in st.items() if k.startswith("post.")]
    f = lambda k: f"{st[k]:6.2f}" if k in st else "     -"  # noqa: E731
    return (f"{Path(c['scan']).stem:<12} {c['robot']:<12} {f('repair')} {f('surface')} {f('plan')} {f('robot')} "
            f"{f('robot.placement')} {f('robot.ik')} {f('robot.collision')} {f('robot.timing')} "
            f"{c['toppra_s']:6.2f} {max(posts) if posts else float('nan'):6.2f} {f('report')} {c['wall_s']:6.2f}  "
            f"{'yes' if c['feasible'] else 'NO: ' + c['why'][:60]}")


def run(args, progress) -> dict:
    from ..synth import SynthOptions, simulate, write_scan
    quick = bool(getattr(args, "quick", False))
    seed = int(getattr(args, "seed", 0) or 1)
    out_dir = Path(getattr(args, "out", "out/bench"))
    work = Path(tempfile.mkdtemp(prefix="helmetcam-bench-run-"))
    scans = [DEMO]
    if not quick:
        for shape in SHAPES:
            p = work / f"{shape}_seed{seed}.ply"
            write_scan(simulate(SynthOptions(shape=shape, seed=seed)), p)
            scans.append(p)
    progress.say("bench run: warm-up run")
    run_case(DEMO, ROBOTS[1], work / "warmup")
    cases = []
    for scan in scans:
        for robot in ROBOTS:
            progress.say(f"bench run: {scan.stem} on {robot}")
            cases.append(run_case(scan, robot, work / f"{scan.stem}_{robot}"))
    command = {robot: time_command(DEMO, robot, work / f"cmd_{robot}") for robot in ROBOTS}
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3

    quiet = getattr(args, "json", False)
    if not quiet:
        print("helmetcam bench run: stage wall times [s], warm, in one process "
              f"(load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores)")
        print(f"{'scan':<12} {'robot':<12} {'repair':>6} {'surf':>6} {'plan':>6} {'robot':>6} {'place':>6} "
              f"{'ik':>6} {'coll':>6} {'timing':>6} {'toppra':>6} {'post':>6} {'report':>6} {'run':>6}  feasible")
        print(f"{'paper T3':<12} {'':<12} {PAPER_S['repair']:6.2f} {PAPER_S['surface']:6.2f} {PAPER_S['plan']:6.2f} "
              f"{'':>6} {'':>6} {'':>6} {'':>6} {'':>6} {'':>6} {'':>6} {'':>6} {PAPER_S['total']:6.2f}  (no robot stage)")
        for c in cases:
            print(_row(c))
        print("whole command (new process, demo helmet): "
              + ", ".join(f"{r} {t:.2f} s" for r, t in command.items()))

    checks = []
    for c in cases:
        name = f"{Path(c['scan']).stem}/{c['robot']}"
        st = c["stages"]
        for key, metric in (("repair", "repair"), ("surface", "surface"), ("robot", "robot stage"),
                            ("report", "report")):
            if key in st:
                checks.append(Check(name, f"{metric} time", f"<= {TARGET_S[key]:g} s", st[key], "s",
                                    st[key] <= TARGET_S[key]))
        if c["feasible"]:
            checks.append(Check(name, "TOPP-RA time", f"<= {TARGET_S['toppra']:g} s", c["toppra_s"], "s",
                                c["toppra_s"] <= TARGET_S["toppra"]))
        posts = {k: v for k, v in st.items() if k.startswith("post.")}
        if posts:
            worst = max(posts.values())
            checks.append(Check(name, "slowest post", f"<= {TARGET_S['post']:g} s", worst, "s",
                                worst <= TARGET_S["post"]))
        checks.append(Check(name, "feasible", "yes", float(c["feasible"]), "", c["feasible"]))
    for robot, t in command.items():
        checks.append(Check(f"demo_helmet/{robot}", "whole command", f"<= {TARGET_S['command']:g} s", t, "s",
                            t <= TARGET_S["command"]))
    return finish("run", out_dir, checks, {"cases": cases, "command_s": command, "load_average": list(load),
                                           "paper_table3_s": PAPER_S}, quiet=quiet)
