"""``helmetcam bench post``: render every brand for a helmet-sized job, time it, round-trip it.

The job is synthetic but realistic: a raster of grinding passes (1 mm steps on a 150 mm radius dome,
tool pointing into the surface, i.e. mostly straight down, the case that breaks naive rotation
logarithms) with lifted transitions between passes, placed in front of each robot, the tool turned
about its own axis by up to 40 degrees along the path (as the robot stage does to gain reach),
solved with the robot model's analytic IK on one configuration branch (continuous joints), timed
at the feed (contact) and a faster transition speed.  For each brand it measures the render time, the number of
files, and the round trip: programs read back with ``postprocessors.readers``, joint targets through
the model's FK, worst position (mm) and orientation (deg) error against the plan, configuration
numbers (S/T, confdata) against the joint values.  Targets (issue 6): 0.01 mm, 0.01 deg, one motion
instruction per planned motion (the path points, with the joint moves of configuration changes and
large wrist motions, ``postprocessors.motions``), no configuration disagreement.
"""

from __future__ import annotations

import time

import numpy as np

POS_TOL_MM = 0.01
ORI_TOL_DEG = 0.01

# Where the dome's scan frame sits in each robot's base frame (m), and the home-like seed.
PLACEMENT = {"kuka_kr16_2": (1.05, 0.0, 0.25), "abb_irb2400": (0.95, 0.0, 0.3), "ur10e": (-0.05, -0.75, -0.05)}
BRANDS = {"kuka_kr16_2": "kuka_krl", "abb_irb2400": "abb_rapid", "ur10e": "ur_script"}


def dome_toolpath(n_points: int = 20_000, radius_m: float = 0.15, cap_deg: float = 55.0, step_m: float = 1e-3,
                  feed_mps: float = 0.02):
    """A raster tool path on a dome (scan frame: dome centre at the origin, z up).

    Returns a ``ToolPath`` of about ``n_points`` points: passes along x at constant y (alternating
    direction), 1 mm steps, three lifted transition points (10 mm) between passes.
    """
    from helmetcam.types import CONTACT, TRANSITION, ToolPath
    rmax = radius_m * np.sin(np.radians(cap_deg))
    # choose the pass spacing so that the contact points number about n_points
    area_len = np.pi * rmax ** 2       # total raster length ~ area / spacing
    spacing = min(max(area_len / (n_points * step_m), 0.5e-3), rmax)
    pos, nrm, feed, pidx, kind = [], [], [], [], []
    ys = np.arange(-rmax + spacing / 2, rmax, spacing)
    for k, y in enumerate(ys):
        half = np.sqrt(max(rmax ** 2 - y ** 2, 0.0))
        m = max(int(2 * half / step_m), 2)
        x = np.linspace(-half, half, m)
        if k % 2:
            x = x[::-1]
        z = np.sqrt(radius_m ** 2 - x ** 2 - y ** 2)
        p = np.column_stack([x, np.full(m, y), z])
        nn = p / radius_m
        f = np.tile([1.0 if k % 2 == 0 else -1.0, 0.0, 0.0], (m, 1))
        f -= np.sum(f * nn, axis=1, keepdims=True) * nn
        f /= np.linalg.norm(f, axis=1, keepdims=True)
        if pos:
            a, b = pos[-1][-1], p[0]
            for s in (0.0, 0.5, 1.0):
                q = (1 - s) * a + s * b + nn[0] * 0.01 * (1.0 if s == 0.5 else 0.6)
                pos.append(q[None]), nrm.append(nn[:1]), feed.append(f[:1])
                pidx.append([k]), kind.append([TRANSITION])
        pos.append(p), nrm.append(nn), feed.append(f), pidx.append(np.full(m, k)), kind.append(np.full(m, CONTACT))
    return ToolPath(np.vstack(pos), np.vstack(nrm), np.vstack(feed), np.concatenate(pidx),
                    np.concatenate(kind), feed_mps)


def synthetic_job(robot_name: str, n_points: int = 20_000, transition_mps: float = 0.1, program_name="helmet"):
    """A consistent ``PostJob`` for ``robot_name``: the dome path, IK on one branch, simple timing.

    Every joint row reaches its pose exactly (FK of the joints = the target), so a round trip can
    compare the program's Cartesian targets with FK of its joints.
    """
    from helmetcam.robot.models import load_robot
    from postprocessors.base import PostJob
    tp, traj, cell = synthetic_stages(robot_name, n_points, transition_mps)
    return PostJob.from_stages(tp, traj, cell, robot_model=load_robot(robot_name), program_name=program_name)


def synthetic_stages(robot_name: str, n_points: int = 20_000, transition_mps: float = 0.1,
                     tool_angle_rad: float = 0.0):
    """``(ToolPath (scan frame), JointTrajectory, cell summary dict)`` of the synthetic dome job.

    tool_angle_rad: like the robot stage, turn the tool about its own axis before IK (by this angle
    times a slow sine along the path), so the joints reach the planned point and tool axis with a
    different tool x direction than the tool path's feed.
    """
    from helmetcam.robot.models import load_robot
    from helmetcam.types import JointTrajectory

    robot = load_robot(robot_name)
    tp = dome_toolpath(n_points)
    T_base_scan = np.eye(4)
    T_base_scan[:3, 3] = PLACEMENT.get(robot_name, (0.9, 0.0, 0.3))
    T_flange_tcp = np.eye(4)
    T_flange_tcp[:3, 3] = (0.0, 0.0, 0.18)
    T_scan_tcp = np.tile(np.eye(4), (len(tp), 1, 1))
    T_scan_tcp[:, :3, :3] = tp.tool_rotations()
    T_scan_tcp[:, :3, 3] = tp.positions_m
    if tool_angle_rad:
        g = tool_angle_rad * np.sin(np.linspace(0.0, 6.0 * np.pi, len(tp)))
        Rz = np.zeros((len(tp), 3, 3))
        Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = np.cos(g), -np.sin(g), np.sin(g), np.cos(g), 1
        T_scan_tcp[:, :3, :3] = T_scan_tcp[:, :3, :3] @ Rz
    T_base_flange = T_base_scan @ T_scan_tcp @ np.linalg.inv(T_flange_tcp)
    q_all, ok = robot.ik_all(T_base_flange)
    home_cfg = int(robot.config_bits(robot.q_home_rad)[0])
    # the branch with the home configuration that reaches every point, else the most complete one
    best = None
    for b in range(q_all.shape[1]):
        if not ok[:, b].all():
            continue
        c = robot.config_bits(q_all[:, b])
        score = (int((c == home_cfg).all()), -np.abs(np.diff(q_all[:, b], axis=0)).max())
        if best is None or score > best[0]:
            best = (score, b)
    if best is None:
        from helmetcam.errors import InputError
        raise InputError(f"bench post: the dome is not reachable by {robot_name} on any single branch")
    q = np.unwrap(q_all[:, best[1]], axis=0)
    seg = np.r_[0.0, np.linalg.norm(np.diff(tp.positions_m, axis=0), axis=1)]
    speed = np.where(tp.kind == 0, tp.feed_mps, transition_mps)
    t = np.cumsum(seg / speed)
    traj = JointTrajectory(t, q, tp.pass_index, tp.kind, robot.joint_names, robot_name, speed,
                           robot.config_bits(q), T_base_scan, T_flange_tcp)
    cell = {"robot": robot_name, "controller": robot.controller, "tool_mass_kg": 2.5,
            "tool_cog_m": [0.0, 0.0, 0.08], "T_base_scan": T_base_scan, "T_flange_tcp": T_flange_tcp,
            "joint_names": list(robot.joint_names), "feed_mps": tp.feed_mps}
    return tp, traj, cell


def run(args, progress) -> dict:
    from helmetcam.io import atomic_write_text, json_text
    from helmetcam.robot.models import load_robot
    from postprocessors.registry import load
    from postprocessors.roundtrip import round_trip

    from helmetcam.io import toolpath_csv_text
    from postprocessors.base import PostJob

    n = 2_000 if getattr(args, "quick", False) else 20_000
    rows = []
    for robot_name, post_name in BRANDS.items():
        robot = load_robot(robot_name)
        with progress.stage(f"bench.post.{post_name}.job"):
            tp, traj, cell = synthetic_stages(robot_name, n, tool_angle_rad=np.radians(40.0))
            job = PostJob.from_stages(tp, traj, cell, robot_model=robot)
        # baseline in the same run: the project's own CSV writer on the same tool path
        t0 = time.perf_counter()
        toolpath_csv_text(tp)
        t_csv = time.perf_counter() - t0
        post = load(post_name)
        t0 = time.perf_counter()
        pf = post.render(job)
        t_render = time.perf_counter() - t0
        t0 = time.perf_counter()
        rt = round_trip(post, job, pf, robot=robot, fk_all=True)
        t_read = time.perf_counter() - t0
        size = sum(len(s) for s in pf.files.values())
        from postprocessors.motions import plan_motions
        rows.append({"post": post_name, "robot": robot_name, "n_points": len(job), "files": len(pf.files),
                     "n_planned_motions": len(plan_motions(job)),
                     "bytes": size, "render_s": t_render, "baseline_csv_s": t_csv,
                     "render_vs_csv": t_render / max(t_csv, 1e-9), "render_us_per_point": 1e6 * t_render / len(job),
                     "read_back_s": t_read, **rt.as_dict()})
    # the servoj stream for the UR: size and time (it follows the joints; tests check it by FK)
    post = load("ur_servoj")
    t0 = time.perf_counter()
    pf = post.render(job)
    servoj = {"post": "ur_servoj", "robot": "ur10e", "n_points": len(job), "duration_s": job.t_s[-1],
              "samples": pf.files[pf.main].count("servoj("), "bytes": len(pf.files[pf.main]),
              "render_s": time.perf_counter() - t0}
    lines = [f"{'post':<10} {'metric':<44} {'target':<14} {'measured':<22} pass"]

    def line(post, metric, target, measured, ok=None):
        verdict = "" if ok is None else ("PASS" if ok else "FAIL")
        lines.append(f"{post:<10} {metric:<44} {target:<14} {measured:<22} {verdict}")
        return True if ok is None else bool(ok)

    for r in rows:
        p = r["post"]
        checks = [
            line(p, f"worst target position error ({r['n_points']} pts)", f"<= {POS_TOL_MM} mm",
                 f"{r['max_pos_err_mm']:.5f} mm", r["max_pos_err_mm"] <= POS_TOL_MM),
            line(p, "worst target orientation error", f"<= {ORI_TOL_DEG} deg",
                 f"{r['max_ori_err_deg']:.5f} deg", r["max_ori_err_deg"] <= ORI_TOL_DEG),
            line(p, "worst pinocchio FK(q) vs target, position", f"<= {POS_TOL_MM} mm",
                 f"{r['max_fk_pos_err_mm']:.5f} mm", r["max_fk_pos_err_mm"] <= POS_TOL_MM),
            line(p, "worst pinocchio FK(q) vs target, orientation", f"<= {ORI_TOL_DEG} deg",
                 f"{r['max_fk_ori_err_deg']:.5f} deg", r["max_fk_ori_err_deg"] <= ORI_TOL_DEG),
            line(p, "motion instructions / planned motions", "1 per motion",
                 f"{r['n_motions']} / {r['n_planned_motions']}", r["n_motions"] == r["n_planned_motions"]),
            line(p, "targets whose S/T or confdata disagree", "0", f"{r['n_status_problems']}",
                 r["n_status_problems"] == 0),
        ]
        line(p, f"render time ({r['files']} files, {r['bytes'] / 1e6:.1f} MB)", "(CSV baseline)",
             f"{r['render_s']:.2f} s ({r['baseline_csv_s']:.2f} s)")
        r["pass"] = all(checks)
    line("ur_servoj", f"render time ({servoj['samples']} samples at 500 Hz)", "-",
         f"{servoj['render_s']:.2f} s, {servoj['bytes'] / 1e6:.1f} MB")
    table = "\n".join(lines)
    if not getattr(args, "json", False):
        print(table)
    result = {"targets": {"pos_mm": POS_TOL_MM, "ori_deg": ORI_TOL_DEG}, "rows": rows, "servoj": servoj,
              "pass": all(r["pass"] for r in rows)}
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "post.json", json_text(result))
    return result
