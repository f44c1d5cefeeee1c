"""``helmetcam bench real``: real parts (issue 17), per robot.

Cases: the real scanner mesh ``shared/data/real/dac_scan.ply`` (metres; skipped with the reason
when absent) and ``helmetcam synth brodie`` (a brimmed shell with a concave fillet that a 125 mm
disc cannot reach, with its exact surface and the exact region left for the tool).  Each case runs
``helmetcam run SCAN --robot R --post all`` in this process on each of the three robots (automatic
placement, default cell), then measures what the programs grind:

* ground share: the share of the surface within d_w/2 + 0.1 mm of a programmed contact pass
  (``plan.metrics.coverage`` on 60k area-uniform samples of OUT/surface.ply), over the main surface
  (normals within 60 degrees of the work frame's +Z, as ``bench plan`` measures the real scan) and
  over the whole surface;
* the planned contact points (the plan's, before the access stage) left out, by reason:
  accessibility (gouge, body), reach or limits
  (IK, joint limits, singularities, jumps), collision, pieces too short (OUT/excluded.csv);
  the runs use the built-in default cell (tilt 0-15 deg, automatic placement);
* the round trip of every program written (``postprocessors.roundtrip``: each target read back
  against the planned path);
* on brodie, against the ground truth: the share of the truly reachable surface that is ground,
  and the share of the truly unreachable surface that is ground (the disc would gouge there: 0 is right);
* the run's wall time.

Targets (issue 17): exit 0 with programs on each robot; at least 90% of the dac scan's main surface
ground; every program round-trips.
"""

from __future__ import annotations

import csv
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from .common import Check, finish

ROBOTS = ("kuka_kr16_2", "abb_irb2400", "ur10e")
MIN_MAIN_GROUND = 0.90
N_SAMPLES = 60_000
DAC = ("dac_scan", "data/real/dac_scan.ply")


def _shared_file(rel: str) -> Path | None:
    here = Path(__file__).resolve().parents[2]
    for base in (here.parent / "shared", Path("/work/shared")):
        if (base / rel).is_file():
            return base / rel
    return None


def categorise(reason: str) -> str:
    """The bench's category of an excluded row's reason: accessibility, collision, short, reach."""
    r = reason.lower()
    if r.startswith("accessibility"):
        return "accessibility"
    if "collision" in r:
        return "collision"
    if "too short" in r:
        return "short"
    return "reach"


def excluded_counts(out: Path) -> dict:
    """Left-out contact rows of OUT/excluded.csv per category (``categorise``)."""
    counts = {"accessibility": 0, "collision": 0, "short": 0, "reach": 0}
    p = out / "excluded.csv"
    if not p.is_file():
        return counts
    with open(p, newline="") as fh:
        for row in csv.DictReader(fh):
            if row.get("kind", "contact") == "contact":
                counts[categorise(row.get("reason", ""))] += 1
    return counts


def _round_trips(out: Path, report: dict) -> dict:
    """post -> (ok, worst position error mm, worst orientation error deg) of the programs in OUT."""
    from postprocessors.base import job_from_output
    from postprocessors.registry import load
    from postprocessors.roundtrip import round_trip

    from ..robot.models import load_robot
    from ..types import ProgramFiles
    res = {}
    owner = {post: name for name, r in (report.get("robots") or {}).items() for post in r.get("posts") or []}
    top = (report.get("cell") or {}).get("robot")
    for post, info in (report.get("programs") or {}).items():
        if not isinstance(info, dict) or not info.get("main") or post.endswith("_force"):
            continue
        robot = load_robot(owner.get(post, top))            # the robot whose trajectory the post rendered
        job = job_from_output(out, robot)
        folder = out / "programs" / post
        files = {str(f.relative_to(folder)): f.read_text() for f in folder.rglob("*") if f.is_file()}
        rt = round_trip(load(post), job, ProgramFiles(files=files, post=post, main=info["main"]), robot=robot)
        res[post] = {"ok": rt.ok, "pos_mm": rt.max_pos_err_mm, "ori_deg": rt.max_ori_err_deg,
                     "problems": list(rt.problems)[:3]}
    return res


def measure(out: Path, truth=None, disc_radius_m: float = 0.0625) -> dict:
    """What the programs of a finished run folder grind (see the module docstring)."""
    import trimesh

    from ..io import read_report, read_surface_ply, read_toolpath_csv
    from ..plan import metrics
    report = read_report(out)
    surf = read_surface_ply(out / "surface.ply")
    tm = trimesh.Trimesh(surf.vertices_m, surf.faces, process=False)
    pts, fidx = trimesh.sample.sample_surface_even(tm, N_SAMPLES, seed=0)
    T_scan_work = np.array((report.get("plan") or {}).get("T_scan_work") or np.eye(4), np.float64)
    up = (tm.face_normals[fidx] @ T_scan_work[:3, :3])[:, 2] > 0.5     # normal in the work frame, z
    d_w = float(report["plan"]["line_width_mm"]) * 1e-3
    passes = metrics.toolpath_passes(read_toolpath_csv(out / "toolpath.csv"))
    m = {"ground_main": metrics.coverage(passes, pts[up], d_w), "ground_all": metrics.coverage(passes, pts, d_w),
         "main_share": float(np.mean(up))}
    planned = int((report.get("plan") or {}).get("contact_points") or 0)     # before the access stage's clip
    counts = excluded_counts(out)
    m["left_out"] = {k: v / planned if planned else 0.0 for k, v in counts.items()}
    m["left_out_rows"] = counts
    if truth is not None:
        bad = truth.inaccessible(pts, disc_radius_m)
        m["truth_unreachable_share"] = float(np.mean(bad))
        m["ground_truly_reachable"] = metrics.coverage(passes, pts[~bad], d_w) if (~bad).any() else None
        m["ground_truly_unreachable"] = metrics.coverage(passes, pts[bad], d_w) if bad.any() else 0.0
    m["round_trip"] = _round_trips(out, report)
    return m


def run_case(name: str, scan: Path, extra: list[str], robot: str, out: Path, truth=None) -> dict:
    """One in-process ``helmetcam run``; its exit code, wall time and ``measure``."""
    from ..cli import build_parser
    from ..errors import HelmetcamError, exit_code_of
    from ..pipeline import run_command
    from ..progress import Progress
    args = build_parser().parse_args(["run", str(scan), "-o", str(out), "--robot", robot, "--post", "all",
                                      "--no-report", "-q", *extra])
    t0 = time.perf_counter()
    code, message = 0, ""
    try:
        run_command(args, Progress(quiet=True))
    except HelmetcamError as exc:
        code, message = exit_code_of(exc), str(exc)
    case = {"case": name, "robot": robot, "exit_code": code, "message": message[:300],
            "wall_s": time.perf_counter() - t0}
    if code == 0:
        case.update(measure(out, truth))
    return case


def _cases(work: Path, seed: int) -> list[tuple[str, Path | None, list[str], object, str]]:
    from ..synth import SynthOptions, load_truth, simulate, write_scan
    dac = _shared_file(DAC[1])
    cases = [(DAC[0], dac, ["--units", "m"], None, "" if dac else "shared/data/real/dac_scan.ply not found")]
    p = work / f"brodie_seed{seed}.ply"
    write_scan(simulate(SynthOptions(shape="brodie", seed=seed)), p)
    cases.append(("brodie", p, [], load_truth(p)[1], ""))
    return cases


def run(args, progress) -> dict:
    quick = bool(getattr(args, "quick", False))
    seed = int(getattr(args, "seed", 0) or 1)
    out_dir = Path(getattr(args, "out", "out/bench"))
    work = Path(tempfile.mkdtemp(prefix="helmetcam-bench-real-"))
    robots = ROBOTS[:1] if quick else ROBOTS
    results, skipped = [], {}
    for name, scan, extra, truth, why in _cases(work, seed):
        if scan is None:
            skipped[name] = why
            progress.say(f"bench real: {name} skipped ({why})")
            continue
        for robot in robots:
            progress.say(f"bench real: {name} on {robot}")
            results.append(run_case(name, scan, extra, robot, work / f"{name}_{robot}", truth))
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    quiet = getattr(args, "json", False)
    if not quiet:
        print(f"helmetcam bench real (load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores)")
        print(f"{'case':<10} {'robot':<12} {'exit':>4} {'ground main':>11} {'all':>6} {'access':>7} {'reach':>6} "
              f"{'coll':>6} {'short':>6} {'truth ok':>8} {'truth bad':>9} {'time':>6}")
        for c in results:
            if c["exit_code"]:
                print(f"{c['case']:<10} {c['robot']:<12} {c['exit_code']:>4}  {c['message'][:90]}")
                continue
            lo = c["left_out"]
            f = lambda v: f"{v:.4f}" if isinstance(v, float) else "-"  # noqa: E731
            print(f"{c['case']:<10} {c['robot']:<12} {c['exit_code']:>4} {c['ground_main']:>11.4f} {c['ground_all']:>6.3f} "
                  f"{lo['accessibility']:>7.4f} {lo['reach']:>6.4f} {lo['collision']:>6.4f} {lo['short']:>6.4f} "
                  f"{f(c.get('ground_truly_reachable')):>8} {f(c.get('ground_truly_unreachable')):>9} {c['wall_s']:>6.1f}")
        for name, why in skipped.items():
            print(f"{name}: skipped ({why})")
    checks = []
    for c in results:
        case = f"{c['case']}/{c['robot']}"
        checks.append(Check(case, "exit code (programs written)", "0", float(c["exit_code"]), "", c["exit_code"] == 0))
        if c["exit_code"]:
            continue
        if c["case"] == DAC[0]:
            checks.append(Check(case, "main surface ground", f">= {MIN_MAIN_GROUND:g}", c["ground_main"], "",
                                c["ground_main"] >= MIN_MAIN_GROUND))
        for post, rt in c["round_trip"].items():
            checks.append(Check(case, f"{post} round trip (worst position)", "ok", rt["pos_mm"], "mm", rt["ok"]))
    return finish("real", out_dir, checks, {"cases": results, "skipped": skipped, "load_average": list(load)},
                  quiet=quiet)
