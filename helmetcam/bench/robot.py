"""``helmetcam bench robot``: analytic IK speed and accuracy, whole-helmet feasibility, timing.

Tool path: latitude rings on the exact M1 helmet surface (``helmetcam.robot.testpath``, 2 mm
steps, 5 mm spacing, transitions lifted 5 mm, in the demo scan's frame), and, when the planner
works, its path for ``samples/demo_helmet.ply``.  For each robot (automatic placement):

* IK of 10,000 path poses (all 8 branches) against the numeric pinocchio IK (damped least
  squares, seeded from the previous point) timed on a subset in the same run; FK(IK) position
  error with the analytic FK and with pinocchio's FK;
* feasibility: share of points solved, branch changes inside passes;
* timing: the trajectory sampled every 2 ms (exact spline derivatives) against the joint
  velocity/acceleration limits (1 % tolerance); TCP speed on grinding passes from FK of samples
  every 5 ms inside contact segments, against the feed (1 %), leaving out the first and last
  10 mm of each pass (the corner where the path comes down onto the part; reported separately,
  as is the commanded speed at every row); TOPP-RA computation time.
"""

from __future__ import annotations

import time

import numpy as np

from ..progress import Progress
from .common import Check, finish

ROBOTS = ("kuka_kr16_2", "abb_irb2400", "ur10e")
LEAD_M = 0.010      # lead-in/out length at each end of a pass left out of the TCP speed target


def _ik_bench(robot, T_poses: np.ndarray, n_numeric: int, q_seed: np.ndarray) -> dict:
    from ..robot.ik_numeric import ik_path
    robot.ik_all(T_poses[:100])                               # warm up
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        q, ok = robot.ik_all(T_poses)
        best = min(best, time.perf_counter() - t0)
    qv = q[ok]
    Tv = np.broadcast_to(T_poses[:, None], q.shape[:2] + (4, 4))[ok]
    err_fk = np.linalg.norm(robot.fk(qv)[:, :3, 3] - Tv[:, :3, 3], axis=1).max()
    pick = np.linspace(0, len(qv) - 1, min(1000, len(qv))).astype(int)
    err_pin = np.linalg.norm(robot.fk_pin(qv[pick])[:, :3, 3] - Tv[pick, :3, 3], axis=1).max()
    sub = T_poses[:n_numeric]
    t0 = time.perf_counter()
    qn, okn = ik_path(robot, sub, q_seed)
    t_num = (time.perf_counter() - t0) / len(sub) * len(T_poses)
    return {"n_poses": int(len(T_poses)), "analytic_s": best, "numeric_s_extrapolated": t_num,
            "numeric_poses_timed": int(len(sub)), "numeric_converged": float(okn.mean()),
            "speedup": t_num / best, "branches_valid_mean": float(ok.sum(axis=1).mean()),
            "fk_ik_err_mm": float(err_fk * 1e3), "fk_ik_err_pinocchio_mm": float(err_pin * 1e3)}


def _timing_checks(robot, res, toolpath, feed: float) -> dict:
    tm, traj = res.timing, res.trajectory
    t, q, qd, qdd, s = tm.sample(0.002)
    vel = float((np.abs(qd) / robot.qd_max_rad_s).max())
    acc = float((np.abs(qdd) / robot.qdd_max_rad_s2).max())
    pos_ok = bool(((q >= robot.q_min_rad - 1e-9) & (q <= robot.q_max_rad + 1e-9)).all())
    # TCP speed inside contact segments (same pass) from FK of samples every 5 ms
    from ..robot.timing import tcp_positions
    t5, q5, _, _, s5 = tm.sample(0.005)
    p5 = tcp_positions(robot, q5, traj.T_flange_tcp)
    v5 = np.linalg.norm(np.diff(p5, axis=0), axis=1) / np.diff(t5)
    rows_s = tm.row_s[res.row_index]
    seg = np.clip(np.searchsorted(rows_s, s5[:-1], side="right") - 1, 0, len(traj) - 2)
    kind, pi = np.asarray(toolpath.kind), np.asarray(toolpath.pass_index)
    inside = (s5[:-1] >= rows_s[0]) & (s5[1:] <= rows_s[-1])
    contact_seg = inside & (kind[seg] == 0) & (kind[seg + 1] == 0) & (pi[seg] == pi[seg + 1]) \
        & (np.searchsorted(rows_s, s5[1:], side="right") - 1 == seg)
    # the first and last LEAD_M of each pass (where the path turns from the lowering move onto
    # the part, a corner no robot takes at full feed) are reported separately
    P = np.asarray(toolpath.positions_m)
    d_row = np.r_[0.0, np.linalg.norm(np.diff(P, axis=0), axis=1)]
    from_start = np.zeros(len(P))
    to_end = np.zeros(len(P))
    c = kind == 0
    for p in np.unique(pi):
        idx = np.flatnonzero((pi == p) & c)
        if len(idx) == 0:
            continue
        run = np.cumsum(np.r_[0.0, d_row[idx[1:]]])
        from_start[idx] = run
        to_end[idx] = run[-1] - run
    inner_row = c & (from_start >= LEAD_M) & (to_end >= LEAD_M)
    inner = inner_row[:-1] & inner_row[1:]
    dev_all = np.abs(v5[contact_seg] - feed) / feed
    contact_seg &= inner[seg]
    dev = np.abs(v5[contact_seg] - feed) / feed
    rows_dev = np.abs(traj.tcp_speed_mps[kind == 0] - feed) / feed
    return {"max_velocity_ratio": vel, "max_acceleration_ratio": acc, "positions_within_limits": pos_ok,
            "n_samples": int(len(t)), "tcp_speed_max_dev": float(dev.max()) if len(dev) else 0.0,
            "tcp_speed_share_within_1pct": float((dev <= 0.01).mean()) if len(dev) else 1.0,
            "tcp_speed_share_within_1pct_incl_corners": float((dev_all <= 0.01).mean()) if len(dev_all) else 1.0,
            "tcp_speed_max_dev_incl_corners": float(dev_all.max()) if len(dev_all) else 0.0,
            "tcp_rows_max_dev": float(rows_dev.max()), "tcp_rows_share_within_1pct": float((rows_dev <= 0.01).mean()),
            "toppra_s": tm.compute_s, "toppra_solves": tm.n_solves, "cycle_time_s": tm.duration_s, "n_grid": int(len(tm.s))}


def _feasible_share(path, cell) -> float:
    """Share of rows with at least one feasible posture at the best automatic placement."""
    from ..robot import feasibility as F
    from ..robot import placement as PL
    R_ref = F.reference_rotations(path)
    T = PL.auto_place(cell.robot, cell, path, R_ref)[0][0]
    c = np.asarray(path.kind) == 0
    part = F.PartProximity(path.positions_m[c], path.normals[c])
    cand = F.candidates(cell.robot, path, cell, T, R_ref=R_ref, part=part)
    return float(np.isfinite(cand.node_cost).any(axis=(1, 2)).mean())


def _planner_toolpath(progress):
    """The real pipeline's tool path for the demo helmet (scan frame), or (None, reason):
    ``repair`` + ``make_surface`` + ``plan`` on samples/demo_helmet.ply with the CLI defaults
    (2 mm steps, 5 mm spacing), exactly as ``helmetcam run`` calls them."""
    try:
        from pathlib import Path
        from ..cli import build_parser
        from ..io import load_scan
        from ..plan import make_surface, plan
        from ..plan.options import plan_options
        from ..repair import repair
        from ..repair.options import repair_options
        scan = Path(__file__).resolve().parents[2] / "samples" / "demo_helmet.ply"
        args = build_parser().parse_args(["run", str(scan), "-o", "/tmp/helmetcam_bench_robot_run",
                                          "--robot", "kuka_kr16_2"])
        loaded = load_scan(scan, units=args.units)
        repaired = repair(loaded.cloud, repair_options(args), progress)
        opts = plan_options(args)
        surf = make_surface(repaired.cloud, None, opts, progress)
        tp = plan(surf, opts, progress).toolpath
        return tp, (f"planner on samples/demo_helmet.ply (repair + surface + plan, CLI defaults): "
                    f"{tp.n_passes} passes, {int(tp.is_contact.sum())} contact points")
    except Exception as exc:  # the planner is optional for this bench
        return None, f"planner not available: {type(exc).__name__}: {exc}"


def run(args, progress: Progress) -> dict:
    from ..robot import solve
    from ..robot.cell import load_cell
    from ..robot.testpath import demo_scan_frame, ring_toolpath
    quick = bool(getattr(args, "quick", False))
    tp = ring_toolpath("m1", step_m=0.002, spacing_m=0.005, lift_m=0.005, feed_mps=0.02,
                       T_frame_shape=demo_scan_frame(), max_rings=12 if quick else None)
    paths = {"rings_m1": (tp, "latitude rings on the exact m1 surface, 2 mm / 5 mm")}
    if not quick:
        ptp, why = _planner_toolpath(progress)
        if ptp is not None:
            paths["planner_demo"] = (ptp, why)
            from ..io import atomic_write_text, toolpath_csv_text
            from pathlib import Path as _P
            _P(args.out).mkdir(parents=True, exist_ok=True)
            atomic_write_text(_P(args.out) / "robot_planner_toolpath.csv", toolpath_csv_text(ptp))  # for diagnosis
        else:
            progress.say(f"bench robot: {why}")
    checks, cases = [], {}
    for pname, (path, desc) in paths.items():
        for name in ROBOTS:
            case = f"{pname}/{name}"
            cell = load_cell(None, robot=name)
            t0 = time.perf_counter()
            try:
                res = solve(path, cell, progress)
            except Exception as exc:
                share = _feasible_share(path, cell)
                cases[case] = {"error": f"{type(exc).__name__}: {exc}", "failures": getattr(exc, "failures", [])[:5],
                               "feasible_point_share_best_placement": share, "path": desc}
                checks.append(Check(case, "feasible points", "100 %", 100 * share, "%", False))
                continue
            solve_s = time.perf_counter() - t0
            robot = cell.robot
            feas = res.summary["feasibility"]
            info = {"path": desc, "n_rows": len(path), "solve_s": solve_s, "feasibility": feas,
                    "placement": res.summary["cell"]["placement"], "T_base_scan": res.summary["cell"]["T_base_scan"]}
            if pname == "rings_m1":
                n_ik = min(10_000, len(path))
                T = robot.fk(res.trajectory.q_rad[:n_ik])
                q0 = res.trajectory.q_rad[0] + 0.05          # numeric IK: seeded near the first solution
                ik = _ik_bench(robot, T, n_numeric=200 if quick else 500, q_seed=q0)
                info["ik"] = ik
                checks += [Check(name, "IK 10k poses", "<= 50 ms", ik["analytic_s"] * 1e3 * 10_000 / n_ik, "ms",
                                 ik["analytic_s"] * 10_000 / n_ik <= 0.050),
                           Check(name, "IK speed-up vs numeric", ">= 20x", ik["speedup"], "x", ik["speedup"] >= 20),
                           Check(name, "FK(IK) error", "<= 1e-6 mm", max(ik["fk_ik_err_mm"], ik["fk_ik_err_pinocchio_mm"]),
                                 "mm", max(ik["fk_ik_err_mm"], ik["fk_ik_err_pinocchio_mm"]) <= 1e-6)]
            tc = _timing_checks(robot, res, path, float(res.summary["timing"]["feed_mps"]))
            info["timing"] = tc
            cases[case] = info
            checks += [Check(case, "feasible points", "100 %", 100.0, "%", True),
                       Check(case, "branch changes in passes", "0", feas["branch_changes_inside_passes"], "",
                             feas["branch_changes_inside_passes"] == 0 and feas["config_changes_inside_passes"] == 0),
                       Check(case, "max |qd| / limit", "<= 1.01", tc["max_velocity_ratio"], "", tc["max_velocity_ratio"] <= 1.01),
                       Check(case, "max |qdd| / limit", "<= 1.01", tc["max_acceleration_ratio"], "",
                             tc["max_acceleration_ratio"] <= 1.01),
                       Check(case, "TCP speed dev (passes)", "<= 1 %", 100 * tc["tcp_speed_max_dev"], "%",
                             tc["tcp_speed_max_dev"] <= 0.01),
                       Check(case, "TOPP-RA time", "<= 1 s", tc["toppra_s"], "s", tc["toppra_s"] <= 1.0)]
    from dataclasses import replace
    for c in checks:
        if np.ndim(c.ok) or np.ndim(c.measured):
            progress.say(f"bench robot: non-scalar check {c.case} {c.metric}: {c.measured!r} {c.ok!r}")
    checks = [replace(c, measured=float(np.max(c.measured)), ok=bool(np.all(c.ok))) for c in checks]
    return finish("robot", args.out, checks, {"cases": cases}, quiet=getattr(args, "json", False))
