"""The pipeline: runs the stages in order, times them, names the stage that failed, writes OUT.

One run::

    load_scan -> Cloud --repair--> RepairResult.cloud --surface--> Surface --plan--> ToolPath
      --robot (IK, branches, feasibility, TOPP-RA)--> JointTrajectory
      --postprocessor.render--> ProgramFiles --(atomic)--> OUT/programs/<post>/
    preview reads OUT; the report's plots are drawn by a background process as their data comes
    (``preview.report.PlotWorker``) and the report is written with the other files.

Stage interfaces (each a plain function returning new data):

* ``helmetcam.repair.repair(cloud, RepairOptions, progress) -> RepairResult``
* ``helmetcam.plan.make_surface(cloud, mesh | None, PlanOptions, progress) -> Surface``
* ``helmetcam.plan.prepare_planner(surface, PlanOptions) -> PlanContext`` (the planner's state, a
  context manager), ``ctx.plan(PlanOptions, progress) -> PlanResult``
* ``helmetcam.robot.solve(toolpath, Cell, progress) -> RobotResult``
* ``postprocessors.registry.load(name).render(PostJob) -> ProgramFiles``

All outputs of one command are written into a temporary folder and moved into OUT at the end
(``io.staged_output``), so a failing stage leaves OUT as it was.  One exception: when the robot
finds the planned path infeasible (exit 3), ``run`` still writes what the repair and the plan
made, with ``report.json`` listing the failures (``feasibility``), and removes the programs and
the trajectory of an earlier run from OUT, so the failing points can be looked at
(``helmetcam preview OUT`` shows them) and nothing stale is left to run.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from pathlib import Path

from . import __version__
from .errors import HelmetcamError, InfeasibleError, InputError, StageError
from .io import (LoadedScan, atomic_write_text, excluded_csv_text, json_text, load_scan, read_report,
                 staged_output, toolpath_csv_text, trajectory_csv_text, write_cloud_ply, write_surface_ply)
from .progress import Progress


@contextlib.contextmanager
def stage(name: str, progress: Progress):
    """Time a stage and re-raise its errors as ``StageError`` naming it."""
    try:
        with progress.stage(name):
            yield
    except StageError:
        raise
    except HelmetcamError as exc:
        raise StageError(name, exc) from exc


# ----------------------------------------------------------------------------- stages
REPAIR_LENGTHS = ("voxel_mm", "cluster_mm", "boundary_radius_mm", "marker_k", "ring_mm", "max_hole_mm")


def check_arguments(args) -> None:
    """The checks that need no file: signs and order of the lengths of the stages the command runs
    (repair, plan, feed), ``--min-coverage`` in (0, 100], before the scan is read.  Raises
    InputError naming the option."""
    import math
    for name in REPAIR_LENGTHS:
        v = getattr(args, name, None)
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise InputError(f"--{name.replace('_', '-')} {v:g}: must be zero or a positive number")
    if hasattr(args, "step_mm"):
        from .plan.options import plan_options
        from .plan.planner import check_options
        check_options(plan_options(args))
        if not (math.isfinite(args.feed_mm_s) and args.feed_mm_s > 0):
            raise InputError(f"--feed-mm-s {args.feed_mm_s:g}: must be a positive speed in mm/s (e.g. 20)")
    v = getattr(args, "min_coverage", None)
    if v is not None and not (math.isfinite(v) and 0 < v <= 100):
        raise InputError(f"--min-coverage {v:g}: must be a percentage in (0, 100] (e.g. 90)")


def load_input(args, progress: Progress) -> LoadedScan:
    with stage("load", progress):
        loaded = load_scan(args.scan if hasattr(args, "scan") else args.input, units=args.units,
                           mesh_points=getattr(args, "mesh_points", "vertices"))
    progress.say(f"loaded {len(loaded.cloud)} points ({loaded.source}); units {loaded.units} ({loaded.units_reason})")
    return loaded


def input_summary(path, loaded: LoadedScan) -> dict:
    return {"path": str(Path(path).resolve()), "units": loaded.units, "units_reason": loaded.units_reason,
            "source": loaded.source, "n_points": len(loaded.cloud)}


def run_repair(loaded: LoadedScan, args, progress: Progress):
    from .repair import repair
    from .repair.options import repair_options
    opts = repair_options(args)
    with stage("repair", progress):
        return repair(loaded.cloud, opts, progress)


def run_plan(cloud, mesh, args, progress: Progress):
    """surface -> plan: ``(Surface, PlanResult, plan.prepared.Prepared)`` (the last: the plan's
    work frame and mesh queries, for re-joining a clipped path)."""
    from .plan import make_surface, prepare_planner
    from .plan.options import plan_options
    opts = plan_options(args)
    with stage("surface", progress):
        surface = make_surface(cloud, mesh, opts, progress)
        planner = prepare_planner(surface, opts)
    with planner, stage("plan", progress):
        result = planner.plan(opts, progress)
    return surface, result, planner.prepared     # (prepared: the plan's queries, for clipping the path)


def load_cells_early(args) -> list:
    """One cell per robot of ``--robot`` (name, comma list, 'all'), checked before any long work."""
    from .robot.options import cells_from_args
    return cells_from_args(args)


def run_robot(toolpath, cell, progress: Progress, name: str = "robot", part=None):
    from .robot import solve
    with stage(name, progress):
        return solve(toolpath, cell, progress, part=part)


def render_posts(names: list[str], job, progress: Progress) -> dict:
    """Render each post-processor; returns program folder (``program_dir``) -> ProgramFiles.
    Nothing is written here."""
    from postprocessors.pairing import program_dir
    from postprocessors.registry import load
    out = {}
    for name in names:
        with stage(f"post.{name}", progress):
            post = load(name)
            try:
                out[program_dir(name, job)] = post.render(job)
            except HelmetcamError:
                raise
            except Exception as exc:  # a plugin's bug: name it, write nothing
                raise InputError(f"post-processor {name!r} failed: {type(exc).__name__}: {exc}") from exc
    return out


def write_programs(tmp: Path, programs: dict) -> dict:
    """Write rendered programs under ``tmp/programs/<post>/``; returns name -> list of files."""
    listing = {}
    for name, pf in programs.items():
        for rel, text in pf.files.items():
            atomic_write_text(tmp / "programs" / name / rel, text)
        listing[name] = {"main": pf.main, "files": sorted(pf.files)}
    return listing


# ----------------------------------------------------------------------------- commands
def repair_command(args, progress: Progress) -> dict:
    t0 = time.perf_counter()
    check_arguments(args)
    loaded = load_input(args, progress)
    result = run_repair(loaded, args, progress)
    report = {"version": __version__, "input": input_summary(args.scan, loaded), "units": "mm",
              "repair": result.summary}
    with staged_output(args.output) as tmp:
        write_cloud_ply(tmp / "cloud_repaired.ply", result.cloud)
        write_cloud_ply(tmp / "hole_fill.ply", result.filled)
        if len(result.removed):
            write_cloud_ply(tmp / "removed.ply", result.removed, colors=result.removed_colors())
        report["stages"] = dict(progress.times_s, total=time.perf_counter() - t0)
        atomic_write_text(tmp / "report.json", json_text(report))
    progress.say(f"wrote {args.output}/cloud_repaired.ply, hole_fill.ply, report.json")
    return report


def _plan_input(args, progress):
    """A plan input: an OUT folder of `repair`, a cloud file or a mesh file."""
    src = Path(args.input)
    if src.is_dir():
        p = src / "cloud_repaired.ply"
        if not p.is_file():
            raise InputError(f"{src}: no cloud_repaired.ply in this folder; run `helmetcam repair` first "
                             "or give a cloud or mesh file")
        with stage("load", progress):
            loaded = load_scan(p, units="mm")
        return loaded, p
    return load_input(args, progress), src


def plan_command(args, progress: Progress) -> dict:
    t0 = time.perf_counter()
    check_arguments(args)
    loaded, src = _plan_input(args, progress)
    surface, result, _ = run_plan(loaded.cloud, loaded.mesh, args, progress)
    report = read_report(args.output) if Path(args.input).resolve() == Path(args.output).resolve() else {}
    # a robot run's results in OUT belong to the old tool path: they go (files and report keys)
    for key in ROBOT_KEYS:
        report.pop(key, None)
    stale = [rel for rel in ROBOT_FILES if (Path(args.output) / rel).exists()]
    report.update({"version": __version__, "units": "mm", "plan": result.summary})
    report.setdefault("input", input_summary(src, loaded))
    with staged_output(args.output, remove=ROBOT_FILES + ACCESS_FILES) as tmp:
        write_surface_ply(tmp / "surface.ply", surface)
        atomic_write_text(tmp / "toolpath.csv", toolpath_csv_text(result.toolpath))
        report["stages"] = {**report.get("stages", {}), **progress.times_s, "total": time.perf_counter() - t0}
        atomic_write_text(tmp / "report.json", json_text(report))
    progress.say(f"wrote {args.output}/surface.ply, toolpath.csv, report.json "
                 f"({result.toolpath.n_passes} passes, {int(result.toolpath.is_contact.sum())} contact points)")
    if stale:
        progress.say(f"removed {', '.join(stale)} from {args.output}/: they were made for the earlier tool path "
                     "(run `helmetcam run` again for new ones)")
    return report


ROBOT_KEYS = ("feasibility", "timing", "cell", "programs", "robots", "force", "removal", "excluded")  # report.json keys of the robot stage
ACCESS_FILES = ("inaccessible.ply",)    # the access stage's file (of the surface and tool it was made for)
ROBOT_FILES = ("programs", "trajectory.csv", "report_joints.png", "robots",  # its files in OUT
               "removal.ply", "report_removal.png", "excluded.csv")


def run_command(args, progress: Progress) -> dict:
    """scan -> repair -> plan -> robot (each robot of --robot on its own) -> programs -> OUT.

    With one robot OUT is as in the output contract.  With several (``--robot all`` or a comma
    list), each robot's stage runs on the same repair and plan; the first robot's results are also
    the top-level ones (OUT/trajectory.csv, report.json ``cell``, ``timing``, ``feasibility``), each
    robot's are in OUT/robots/<robot>/trajectory.csv and report.json ``robots.<robot>``, and each
    post-processor's programs (for the robot of its brand) in OUT/programs/<post>/.

    Points a robot cannot run are left out (``run_partial``; one programmed path for all robots):
    OUT/toolpath.csv and the trajectories hold the programmed rows, OUT/excluded.csv the left-out
    ones, report.json ``excluded`` the summary; a warning line gives the share.
    """
    from postprocessors.base import PostJob
    from postprocessors.pairing import check_force_posts, check_posts_for_robot, force_summary, pair_posts
    t0 = time.perf_counter()
    check_arguments(args)                   # signs and order of the lengths, before any file is read
    cells = load_cells_early(args)          # bad robot/cell/post names fail before the long work
    post_sets = pair_posts(args.post, [c.robot for c in cells])
    for cell, names in zip(cells, post_sets):
        check_posts_for_robot(names, cell.robot.controller, cell.robot.name)
        check_force_posts(names, cell.force, cell.robot.name)
    check_removal_early(args)
    loaded = load_input(args, progress)
    rep = run_repair(loaded, args, progress)
    surface, planned, prepared = run_plan(rep.cloud, None, args, progress)
    from .preview.report import ReportInputs
    plots = _start_plots(args, progress)    # the report's plot process: its imports overlap the robot stage
    pages = ReportInputs(surface=surface, hole_fill_m=rep.filled.points_m)
    _submit_plots(plots, progress, {}, pages)            # the hole fill, measured and drawn meanwhile
    from .access import access_stage
    with stage("access", progress):         # inaccessible contact rows left out (helmetcam.access)
        accessible, access = access_stage(surface, planned, cells[0], args, progress, prepared)
    from .robot.force import check_ramp
    tp = accessible.toolpath
    for cell in cells:                          # each robot's ramp must fit the passes (nothing written yet)
        if cell.force is not None and cell.force.active:
            check_ramp(cell.force, tp.positions_m, tp.kind, tp.pass_index)
    report = {"version": __version__, "input": input_summary(args.scan, loaded), "units": "mm",
              "repair": rep.summary, "plan": planned.summary, "accessibility": access.summary()}
    several = len(cells) > 1
    try:
        part = run_partial(prepared, planned, cells, args, progress, path=accessible.toolpath,
                           left_before=access.excluded_reason)
    except StageError as exc:
        if not isinstance(exc.error, InfeasibleError):
            raise
        _write_infeasible(args, report, rep, surface, accessible, cells[0], exc.error, progress, t0, access)
        raise
    tp = part.toolpath                          # the programmed rows (all planned ones when none is left out)
    pages = dataclasses.replace(pages, toolpath=tp, trajectory=part.results[0].trajectory, robot=cells[0].robot)
    _submit_plots(plots, progress, report, pages, part.results[0])   # drawn while the posts run
    results, programs = [], {}
    from .io import as_written_toolpath, as_written_trajectory
    tp_written = as_written_toolpath(tp)
    for cell, names, robot in zip(cells, post_sets, part.results):
        # (from the numbers as OUT's files hold them: `helmetcam post OUT` renders the same programs)
        job = PostJob.from_stages(tp_written, as_written_trajectory(robot.trajectory), robot.summary.get("cell", {}),
                                  robot_model=cell.robot)
        programs.update(render_posts(names, job, progress))
        results.append((cell, names, robot, job))
    first, first_job = results[0][2], results[0][3]    # (the first robot's are the top-level results)
    force_n = _force_rows(first_job)
    report.update({"feasibility": first.summary.get("feasibility", {}), "timing": first.summary.get("timing", {}),
                   "cell": first.summary.get("cell", {})})
    if force_n is not None:
        report["force"] = force_summary(first_job)
    report["excluded"] = part.summary()         # access and robot rows, shares of the plan's contact points
    ex_rows, ex_reason = access.excluded(part.excluded_rows, part.excluded_reason)   # rows of the planned path
    if several:
        report["robots"] = {c.robot.name: {"feasibility": r.summary.get("feasibility", {}),
                                           "timing": r.summary.get("timing", {}), "cell": r.summary.get("cell", {}),
                                           "posts": names, "trajectory": f"robots/{c.robot.name}/trajectory.csv"}
                            for c, names, r, _ in results}
    with staged_output(args.output, replace_dirs=tuple(f"programs/{n}" for n in programs),
                       remove=_stale_pages(args) + (() if several else ("robots",)) + ACCESS_FILES
                       + (() if len(ex_rows) else ("excluded.csv",))) as tmp:
        _write_repair_and_plan(tmp, rep, surface, tp, force_n, access)
        if len(ex_rows):
            atomic_write_text(tmp / "excluded.csv", excluded_csv_text(planned.toolpath, ex_rows, ex_reason))
        atomic_write_text(tmp / "trajectory.csv", trajectory_csv_text(first.trajectory, force_n))
        if several:
            for c, _, r, j in results:
                atomic_write_text(tmp / "robots" / c.robot.name / "trajectory.csv",
                                  trajectory_csv_text(r.trajectory, _force_rows(j)))
        removal = run_removal(tmp, surface, tp, first.trajectory, report, args, progress)
        pages = dataclasses.replace(pages, removal=removal)
        _submit_plots(plots, progress, report, pages, first)        # the removal map, drawn meanwhile
        report["programs"] = write_programs(tmp, programs)
        report["stages"] = dict(progress.times_s, total=time.perf_counter() - t0)
        atomic_write_text(tmp / "report.json", json_text(report))
        if plots is not None:                   # the report goes into OUT with the rest
            from .preview.report import write_report
            with stage("report", progress):
                write_report(tmp, progress, inputs=pages, worker=plots, shown_as=args.output)
            plots.close()
    progress.say(f"wrote {args.output}/ (programs: " + "; ".join(
        f"{c.robot.name}: {', '.join(names)}" for c, names, _, _ in results) + ")")
    if part.n_left_out:
        ex = report["excluded"]
        print(f"warning: {100 * ex['share']:.1f}% of the plan's {ex['contact_rows_planned']} contact points left out "
              f"({ex['rows']} rows: " + ", ".join(f"{k} {v}" for k, v in ex["per_reason"].items())
              + f"); {100 * ex['ground_share']:.1f}% of them is ground; see {args.output}/excluded.csv",
              file=progress.stream)
    _write_pages(args, progress, pages, report_done=plots is not None)
    return report


def _start_plots(args, progress: Progress):
    """The report's plot worker (``preview.report.PlotWorker``), so the plots are drawn while the
    run goes on; None with --no-report, or where no process can be started (a daemonic batch
    worker): the report is then drawn in this process after the files are written."""
    if args.no_report:
        return None
    from .preview.report import PlotWorker
    with stage("report.start", progress):
        return PlotWorker.start()


def _submit_plots(worker, progress: Progress, report: dict, pages, first=None) -> None:
    """Hand ``worker`` the report plots the run's data in memory (``pages``) allows by now."""
    if worker is None:
        return
    from .preview.report import submit_run_plots
    with stage("report.submit", progress):
        submit_run_plots(worker, report, pages, None if first is None else first.summary.get("cell", {}).get("robot"))


def run_partial(prepared, planned, cells, args, progress: Progress, path=None, left_before=()):
    """The robot stage of every cell on the planned path (or on ``path``, the accessible part of it:
    the whole planned part stays the obstacle; ``left_before``: the reasons of the planned contact
    rows the access stage left out), leaving out what a robot cannot run
    (``helmetcam.robot.partial``; ``--strict``: nothing, ``--min-coverage``: the least ground share
    of the plan's contact points), the pieces re-joined by ``plan.clip`` with the plan's
    ``prepared`` queries.  Returns ``partial.Partial``."""
    import functools

    from .plan.clip import MIN_PIECE_M, clip_toolpath
    from .plan.options import plan_options
    from .robot.partial import solve_partial
    ramps = [c.force.ramp_m for c in cells if c.force is not None and c.force.active]
    clip = functools.partial(clip_toolpath, prepared=prepared, opts=plan_options(args),
                             min_length_m=max([MIN_PIECE_M] + [r + 1e-3 for r in ramps]))
    tp = planned.toolpath
    part = (tp.positions_m[tp.is_contact], tp.normals[tp.is_contact])   # the whole part stays an obstacle
    return solve_partial(tp if path is None else path, cells, clip,
                         lambda path, cell, name: run_robot(path, cell, progress, name, part),
                         progress, strict=getattr(args, "strict", False),
                         min_share=getattr(args, "min_coverage", 90.0) / 100.0,
                         n_planned=int(tp.is_contact.sum()), left_before=left_before)


def _force_rows(job):
    """(N,) contact force per row (N) of a post job under force control, else None."""
    return job.contact_force_n if job.has_force else None


def check_removal_early(args) -> None:
    """Bad removal options (footprint kind, k_p, pressure) fail before the long work."""
    from .removal.model import check_options, options_from_args
    check_options(options_from_args(args, getattr(args, "cell", None)), args.line_width_mm * 1e-3, float("inf"))


def run_removal(tmp: Path, surface, toolpath, trajectory, report: dict, args, progress: Progress):
    """The removal map of the run (``helmetcam.removal``): OUT/removal.ply and report.json
    ``removal``; returns the ``RemovalResult``."""
    from .removal.run import removal_step
    with stage("removal", progress):
        return removal_step(tmp, surface, toolpath, trajectory.t_s, report, args, progress)


def removal_command(args, progress: Progress) -> dict:
    from .removal.run import removal_command as command
    with stage("removal", progress):
        return command(args, progress)


REPORT_PAGES = ("report.html", "report_step_linewidth.png", "report_hole_fill.png", "report_joints.png",
                "report_stages.png", "report_removal.png", "report_accessibility.png")


def _stale_pages(args) -> tuple[str, ...]:
    """The report pages of an earlier run that --no-report would leave describing another run."""
    return REPORT_PAGES if args.no_report else ()


def _write_pages(args, progress: Progress, inputs=None, report_done: bool = False) -> None:
    """The HTML report (unless --no-report or ``report_done``: written with the run's files) and the
    static preview page (--html) of OUT.  inputs: the run's data in memory
    (``preview.report.ReportInputs``), so the report does not read back what the run has just written."""
    if not args.no_report and not report_done:
        from .preview.report import write_report
        with stage("report", progress):
            write_report(args.output, progress, inputs=inputs)
    if args.html is not None:
        from .preview.html import write_static_html
        with stage("preview", progress):
            write_static_html(args.output, args.html, progress=progress)


def _write_repair_and_plan(tmp: Path, rep, surface, toolpath, force_n=None, access=None) -> None:
    """The repair's clouds, the surface and the tool path of a run (the programmed rows; with the
    contact force per row when the run grinds under force control), into the staging folder; with
    the ``access`` stage's AccessStep, its inaccessible.ply."""
    write_cloud_ply(tmp / "cloud_repaired.ply", rep.cloud)
    write_cloud_ply(tmp / "hole_fill.ply", rep.filled)
    if len(rep.removed):
        write_cloud_ply(tmp / "removed.ply", rep.removed, colors=rep.removed_colors())
    write_surface_ply(tmp / "surface.ply", surface)
    atomic_write_text(tmp / "toolpath.csv", toolpath_csv_text(toolpath, force_n))
    if access is not None:
        access.write(tmp)


def _write_infeasible(args, report: dict, rep, surface, planned, cell, exc: InfeasibleError,
                      progress: Progress, t0: float, access=None) -> None:
    """An infeasible run's OUT: the repair and the plan, report.json with the failures, and no
    programs or trajectory (an earlier run's are removed: they belong to another path)."""
    report["feasibility"] = {"feasible": False, "message": str(exc), "failures": list(exc.failures),
                             "n_failures_listed": len(exc.failures)}
    report["cell"] = exc.cell or cell.summary()         # the placement the failures were found at
    with staged_output(args.output, remove=ROBOT_FILES + _stale_pages(args) + ACCESS_FILES) as tmp:
        _write_repair_and_plan(tmp, rep, surface, planned.toolpath, access=access)
        report["stages"] = dict(progress.times_s, total=time.perf_counter() - t0)
        atomic_write_text(tmp / "report.json", json_text(report))
    progress.say(f"wrote {args.output}/ without programs (the path is infeasible): report.json lists the "
                 f"failing points, `helmetcam preview {args.output}` shows them in black")
    try:                                  # the pages are extras here: exit 3 stays the answer
        _write_pages(args, progress)
    except Exception as page_exc:         # noqa: BLE001 (any failure of the optional pages)
        progress.say(f"warning: the report pages were not written ({type(page_exc).__name__}: {page_exc})")


def post_command(args, progress: Progress) -> dict:
    """Re-render programs from a finished run; each post-processor for the run's robot of its brand."""
    from postprocessors.base import job_from_output
    from postprocessors.pairing import check_force_posts, check_posts_for_robot, force_summary, pair_posts
    out = Path(args.output)
    if not out.is_dir():
        raise InputError(f"{out}: no such folder; give the output folder of `helmetcam run`")
    report = read_report(out)
    robots = _run_robots(out, report)
    post_sets = pair_posts(args.post, robots, every_robot=False)
    force_n = getattr(args, "force_n", None)
    for m, names in zip(robots, post_sets):
        check_posts_for_robot(names, m.controller, m.name)
        check_force_posts(names, _run_force(report, m, force_n), m.name)
    programs, forces = {}, {}
    for m, names in zip(robots, post_sets):
        if not names:
            continue
        job = job_from_output(out, m, force_n=force_n)
        if job.has_force:
            from .robot.force import check_ramp
            check_ramp(job.force, job.T_scan_tcp[:, :3, 3], job.kind, job.pass_index)
            forces[m.name] = force_summary(job)
        programs.update(render_posts(names, job, progress))
    if forces:
        report["force"] = next(iter(forces.values()))
    names = list(programs)
    with staged_output(out, replace_dirs=tuple(f"programs/{n}" for n in names)) as tmp:
        listing = write_programs(tmp, programs)
        report.setdefault("programs", {}).update(listing)
        atomic_write_text(tmp / "report.json", json_text(report))
    progress.say(f"wrote {', '.join(f'{out}/programs/{n}/' for n in names)}")
    return {"programs": listing}


def _run_force(report: dict, model, force_n):
    """The ForceSpec a `post` re-render uses: the run's cell values, ``--force-n`` overriding the force
    (checked: > 0 and within the robot's payload)."""
    from .robot.force import ForceSpec, check_force
    cell = ((report.get("robots") or {}).get(model.name) or {}).get("cell") or report.get("cell") or {}
    spec = ForceSpec.from_summary(cell.get("force")).with_force(force_n)
    if force_n is not None:
        if not force_n > 0:
            raise InputError(f"--force-n {force_n:g}: the contact force must be > 0 N (leave the option out for "
                             "no force control)")
        check_force(spec, model.payload_kg, model.name)
    return spec


def _run_robots(out: Path, report: dict) -> list:
    """The robot models a finished run in ``out`` planned for (report.json ``robots``, else ``cell``)."""
    from .robot.models import load_robot
    names = list(report.get("robots") or {}) or [(report.get("cell") or {}).get("robot")]
    if not names or not names[0]:
        raise InputError(f"{out}/report.json: no 'cell' with the robot; run `helmetcam run` for this folder")
    return [load_robot(n) for n in names]


def preview_command(args, progress: Progress) -> dict:
    out = Path(args.output)
    if not out.is_dir():
        raise InputError(f"{out}: no such folder; give an output folder of `helmetcam run`, `repair` or `plan`")
    if args.html is not None:
        from .preview.html import write_static_html
        info = write_static_html(out, args.html, include_robot=not args.no_robot, progress=progress)
        progress.say(f"wrote {args.html}")
        return info
    from .preview.scene import serve
    return serve(out, port=args.port, include_robot=not args.no_robot, progress=progress)
