"""``helmetcam batch``: many runs (scans, job files, parameter sweeps) on a Dask cluster.

    jobs.py     job files (TOML, CSV), scan globs and sweeps -> checked ``JobSpec``s
    execute.py  a LocalCluster or an existing scheduler; one task per job; dead workers
    worker.py   one job on a worker: ``helmetcam run`` in-process -> a small summary
    table.py    OUT/batch.csv and OUT/batch.html

Each job is one ``helmetcam run`` into ``OUT/<job-id>/`` with the run's output contract (written
atomically by the run itself).  Everything is checked before a job starts: the job list (empty,
bad sweep, unknown key, a value the run parser refuses), OUT (not a file) and the scheduler
(reachable, with workers): each is a one-line ``InputError`` (exit 2) with nothing written.
A job folder that holds a finished run of the same job (``OUT/<id>/batch_job.json``) is skipped
unless ``--force``.  The summary says how many failed; ``helmetcam batch`` exits 4 when any did.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import InputError
from ..progress import Progress


def add_batch_arguments(p: argparse.ArgumentParser, run_option_groups) -> None:
    """The ``batch`` command's options.  run_option_groups: the functions that add the ``run``
    command's option groups; here they are defaults for every job, and only the ones given count
    (their argparse defaults are suppressed, so that a job's defaults stay the run's)."""
    p.add_argument("jobs", nargs="+", metavar="JOBS",
                   help="a job file (.toml or .csv, see README 'Batches'), or scans: files or glob patterns "
                        "(quote them: 'scans/*.ply')")
    p.add_argument("-o", "--output", required=True, type=Path, help="output folder: OUT/<job-id>/ per job, "
                   "OUT/batch.csv, OUT/batch.html")
    p.add_argument("--sweep", action="append", default=[], metavar="KEY=A:B:STEP|KEY=V1,V2",
                   help="run every job for each value of a run option (A to B inclusive, or a list); repeat "
                        "for a cartesian product, e.g. --sweep line_width_mm=3:15:1 --sweep step_mm=1,2,3")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                   help="run on this existing Dask scheduler's workers (they need helmetcam and the same "
                        "paths: a shared folder); default: a local cluster started and stopped here")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--force", action="store_true", help="run jobs again whose OUT/<job-id>/ is complete")
    first = len(p._actions)
    for add in run_option_groups:
        add(p)
    p.add_argument("--post", help="post-processor(s) of every job (as `run --post`)")
    p.add_argument("--no-report", action="store_true", help="no report.html per job (faster)")
    for action in p._actions[first:]:
        action.default = argparse.SUPPRESS


def batch_command(args, progress: Progress) -> dict:
    """Run the batch described by the ``batch`` command's args; returns the summary
    (``failed`` > 0 -> exit code 4)."""
    from .jobs import build_jobs, job_keys, run_parser
    from .worker import completed_summary, is_complete
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder; choose another -o")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers {args.workers}: give 1 or more worker processes")
    keys = job_keys(run_parser())
    given = {k: v for k, v in vars(args).items() if k in keys}
    specs = build_jobs(list(args.jobs), out, list(args.sweep), given)
    check_job_arguments(specs)
    summaries: dict[str, dict] = {}
    todo = []
    for spec in specs:
        if not args.force and is_complete(spec):
            summaries[spec.id] = completed_summary(spec)
        else:
            todo.append(spec)
    if len(todo) < len(specs):
        progress.say(f"[batch] {len(specs) - len(todo)} of {len(specs)} jobs complete in {out}/ from an earlier "
                     "batch: skipped (--force runs them again)")
    info = {"jobs": len(specs), "swept": ", ".join(specs[0].swept) or "nothing",
            "cluster": args.scheduler or "local"}
    t0 = time.perf_counter()
    if todo:
        _run(args, todo, summaries, out, specs, info, progress)
    wall = time.perf_counter() - t0
    from .table import rows_of, write_tables
    info["wall time"] = f"{wall:.1f} s"
    csv_path, html_path = write_tables(out, specs, summaries, info)
    n = {k: sum(1 for s in summaries.values() if s["status"] == k) for k in ("ok", "failed", "killed", "skipped")}
    bad = n["failed"] + n["killed"]
    progress.say(f"[batch] {len(specs)} jobs: {n['ok']} ok, {n['skipped']} skipped, {bad} failed"
                 f"{' (exit 4)' if bad else ''} in {wall:.1f} s; wrote {csv_path} and {html_path}")
    return {"jobs": len(specs), **n, "failed": bad, "wall_s": wall, "csv": str(csv_path), "html": str(html_path),
            "rows": rows_of(specs, summaries)[1]}


def check_job_arguments(specs) -> None:
    """Each job's file-free checks (``pipeline.check_arguments``: signs and order of the lengths,
    --min-coverage ...), before the cluster starts: a bad value fails the batch with exit 2 naming
    the first job that has it, instead of every job failing on a worker."""
    from ..cli import build_parser
    from ..pipeline import check_arguments
    parser = build_parser()
    for spec in specs:
        try:
            check_arguments(parser.parse_args(["run", *spec.run_argv()]))
        except InputError as exc:
            raise InputError(f"job {spec.id}: {exc}") from None


def _run(args, todo, summaries, out, specs, info, progress: Progress) -> None:
    """Open the cluster (InputError before anything is written when it cannot be had), run the
    jobs with a progress bar, write batch.csv after each job."""
    from .execute import close_cluster, default_workers, open_cluster, run_jobs
    from .table import csv_text, rows_of
    from ..io import atomic_write_text
    if args.scheduler:
        progress.say(f"[batch] connecting to the Dask scheduler at {args.scheduler}")
    else:
        progress.say(f"[batch] starting a local Dask cluster of {args.workers or default_workers()} worker processes")
    client, cluster = open_cluster(args.scheduler, args.workers)
    try:
        info["workers"] = len(client.scheduler_info().get("workers", {}))
        out.mkdir(parents=True, exist_ok=True)
        progress.say(f"[batch] {len(todo)} jobs on {info['workers']} workers")
        from tqdm import tqdm
        tty = hasattr(progress.stream, "isatty") and progress.stream.isatty()
        bar = tqdm(total=len(todo), desc="batch", unit="job", file=progress.stream, dynamic_ncols=True,
                   disable=progress.quiet or not tty)
        n_ok = n_bad = 0
        try:
            for spec, summary in run_jobs(client, todo):
                summaries[spec.id] = summary
                ok = summary["status"] == "ok"
                n_ok, n_bad = n_ok + ok, n_bad + (not ok)
                if ok:
                    line = f"[batch] {spec.id}: ok in {summary['total_s']:.1f} s ({summary['worker']})"
                else:
                    line = f"[batch] {spec.id}: {summary['status']}, exit {summary['exit_code']}: {summary['message']}"
                if bar.disable:
                    progress.say(line + f" [{n_ok + n_bad}/{len(todo)}]")
                else:
                    bar.write(line, file=progress.stream)
                    bar.update(1)
                    bar.set_postfix(ok=n_ok, failed=n_bad)
                atomic_write_text(out / "batch.csv", csv_text(*rows_of(specs, summaries)))
        finally:
            bar.close()
    finally:
        close_cluster(client, cluster)
