"""What a batch worker does with one job: ``helmetcam run`` in-process, then a small summary.

``run_job(spec)`` runs on a Dask worker (or in the calling process for the sequential loop).
Everything heavy is built here, in the worker: the command line is parsed again and
``pipeline.run_command`` loads the robot model, prepares the surface and plans, so nothing but
the ``JobSpec`` (strings and numbers) travels to the worker and nothing but the summary (a dict
of numbers and short strings) travels back; the files stay in OUT/<id>/ where the run wrote them.

A failure of the job is part of its summary (exit code as ``helmetcam run`` would give it and
the one-line message), never an exception: a dying worker process is the only fault Dask sees.
A job that succeeded gets ``OUT/<id>/batch_job.json`` (its command line and summary) last, so a
folder with it is complete (``is_complete``); it is removed before a job runs again.
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time
import traceback
from pathlib import Path

from ..errors import InputError
from ..io import read_report
from .jobs import JobSpec

JOB_FILE = "batch_job.json"
STAGES = ("load", "repair", "surface", "plan", "robot", "post", "report", "preview")
_ONE_AT_A_TIME = threading.Lock()    # one job per process: the pipeline keeps per-process state


def job_record(spec: JobSpec) -> dict:
    """What identifies a job's result: its scan and run options."""
    return {"id": spec.id, "scan": spec.scan, "argv": list(spec.argv)}


def is_complete(spec: JobSpec) -> bool:
    """Whether OUT/<id>/ holds a finished run of exactly this job (same scan and options)."""
    out = Path(spec.out_dir)
    try:
        rec = json.loads((out / JOB_FILE).read_text())
    except (OSError, ValueError):
        return False
    if {k: rec.get(k) for k in ("id", "scan", "argv")} != job_record(spec) or rec.get("exit_code") != 0:
        return False
    try:
        report = read_report(out)
    except InputError:
        return False
    needed = [out / "toolpath.csv", out / "trajectory.csv"]
    needed += [out / "programs" / post / info["main"] for post, info in (report.get("programs") or {}).items()
               if isinstance(info, dict) and info.get("main")]
    return bool(report.get("programs")) and all(p.is_file() for p in needed)


def completed_summary(spec: JobSpec) -> dict:
    """The summary a completed job folder recorded (status ``skipped``)."""
    rec = json.loads((Path(spec.out_dir) / JOB_FILE).read_text())
    return {**rec["summary"], "status": "skipped"}


def _exit_and_message(exc: BaseException) -> tuple[int, str]:
    """Exit code and one-line message of a failed run, as ``helmetcam run`` reports them."""
    from ..errors import HelmetcamError, exit_code_of
    if isinstance(exc, HelmetcamError):
        return exit_code_of(exc), str(exc)
    last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    where = f" (at {Path(last[0].filename).name}:{last[0].lineno})" if last else ""
    return 1, f"{type(exc).__name__}: {exc}{where}"


def _stage_times(times_s: dict) -> dict:
    """Wall seconds of the top-level stages (``post`` sums the post-processors)."""
    out = {}
    for name in STAGES:
        v = sum(float(t) for k, t in times_s.items() if k == name or (name == "post" and k.startswith("post.")))
        if v or name in times_s:
            out[name] = v
    return out


def coverage(out_dir: Path, line_width_m: float) -> float | None:
    """Share of the surface's vertices and face centroids within d_w/2 + 0.1 mm of a contact pass
    (``plan.metrics.coverage``), from OUT/surface.ply and OUT/toolpath.csv; None without them."""
    import numpy as np
    from ..io import read_surface_ply, read_toolpath_csv
    from ..plan import metrics
    if not ((out_dir / "surface.ply").is_file() and (out_dir / "toolpath.csv").is_file()):
        return None
    s = read_surface_ply(out_dir / "surface.ply")
    # the planner's coverage samples (MeshQuery.samples): vertices in a face, then face centroids
    samples = np.vstack((s.vertices_m[np.unique(s.faces)], s.vertices_m[s.faces].mean(axis=1)))
    passes = metrics.toolpath_passes(read_toolpath_csv(out_dir / "toolpath.csv"))
    return metrics.coverage(passes, samples, line_width_m)


def metrics_of(report: dict) -> dict:
    """The batch table's measures from a run's report.json (mm, s, shares)."""
    plan, timing, feas = report.get("plan") or {}, report.get("timing") or {}, report.get("feasibility") or {}
    lw, st = plan.get("line_width") or {}, plan.get("step") or {}
    m = {"passes": plan.get("passes"), "contact_points": plan.get("contact_points"),
         "line_width_mean_mm": lw.get("mean_mm"), "line_width_max_dev_mm": lw.get("max_dev_mm"),
         "line_width_mean_dev_mm": lw.get("mean_dev_mm"), "step_mean_mm": st.get("mean_mm"),
         "step_max_dev_mm": st.get("max_dev_mm"), "step_max_dev_in_pass_mm": st.get("max_dev_in_pass_mm"),
         "feasible": feas.get("feasible"), "cycle_time_s": timing.get("cycle_time_s"),
         "grinding_time_s": timing.get("grinding_time_s"), "robot": (report.get("cell") or {}).get("robot")}
    removal = report.get("removal")
    if isinstance(removal, dict):                 # (removal uniformity, when the run reports it)
        m.update({f"removal_{k}": v for k, v in removal.items()
                  if isinstance(v, (int, float)) and not isinstance(v, bool)})
    return m


def run_job(spec: JobSpec, plan_processes: str | None = "1") -> dict:
    """Run one job (``helmetcam run`` with the job's command line); returns its summary.

    plan_processes: the value of ``HELMETCAM_PLAN_PROCESSES`` for the run ("1": the planner
    grows its shards in this process; None: leave the environment as it is).
    Summary keys: id, status (ok / failed), exit_code, message, params, metrics, coverage,
    stages (wall s), total_s, cpu_s (CPU seconds of the worker process, all its threads), worker (host:pid).
    """
    with _ONE_AT_A_TIME:
        if plan_processes is not None and os.environ.get("HELMETCAM_PLAN_PROCESSES") != plan_processes:
            os.environ["HELMETCAM_PLAN_PROCESSES"] = plan_processes   # (a local cluster's workers have it already)
        from ..cli import build_parser
        from ..pipeline import run_command
        from ..progress import Progress
        out = Path(spec.out_dir)
        (out / JOB_FILE).unlink(missing_ok=True)
        progress = Progress(quiet=True)
        t0, c0 = time.perf_counter(), time.process_time()
        report, code, message = None, 0, ""
        try:
            args = build_parser().parse_args(["run", *spec.run_argv()])
            report = run_command(args, progress)
        except Exception as exc:                  # noqa: BLE001 - a job's failure is its summary
            code, message = _exit_and_message(exc)
        total, cpu = time.perf_counter() - t0, time.process_time() - c0
        if report is None and code == 3:          # an infeasible run wrote its report (the failures)
            try:
                report = read_report(out) or None
            except InputError:
                report = None
        summary = {"id": spec.id, "status": "ok" if code == 0 else "failed", "exit_code": code,
                   "message": message, "params": spec.params, "metrics": metrics_of(report or {}),
                   "coverage": None, "stages": _stage_times(progress.times_s), "total_s": total, "cpu_s": cpu,
                   "worker": f"{socket.gethostname()}:{os.getpid()}"}
        if report is not None and (report.get("plan") or {}).get("line_width_mm"):
            try:
                summary["coverage"] = coverage(out, report["plan"]["line_width_mm"] * 1e-3)
            except Exception as exc:              # noqa: BLE001 - a measure, not the job
                summary["message"] = (message + "; " if message else "") + f"coverage not measured ({exc})"
        if code == 0:
            from ..io import atomic_write_text, json_text
            atomic_write_text(out / JOB_FILE, json_text({**job_record(spec), "exit_code": 0, "summary": summary}))
        return summary
