"""The ``helmetcam`` command: parses options, calls the stages, maps errors to exit codes.

Exit codes: 0 success; 2 bad input or usage (one line naming the problem and the fix);
3 planned but infeasible on the robot (what failed and where); 4 (``batch``) some jobs failed.
Lengths on the command line are millimetres, with the unit in the option name; everything inside
is SI.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import __version__
from .errors import HelmetcamError, InputError, exit_code_of

EXIT_OK, EXIT_INPUT, EXIT_INFEASIBLE = 0, 2, 3
EXIT_SOME_FAILED = 4            # `batch`: some jobs failed (each one's code is in OUT/batch.csv)


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors as one line and exit code 2."""

    def error(self, message):  # noqa: D401
        raise InputError(f"{self.prog}: {message} (see {self.prog} --help)")


def _positive(kind=float):
    def conv(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not v > 0:
            raise argparse.ArgumentTypeError(f"{text} must be > 0")
        return v
    return conv


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print a machine-readable summary on stdout")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")


def _add_input(p: argparse.ArgumentParser) -> None:
    p.add_argument("--units", choices=["mm", "m", "auto"], default="auto",
                   help="units of the input file (auto: decided from its extent; the report says which)")
    p.add_argument("--mesh-points", choices=["vertices", "sample"], default="vertices",
                   help="for a mesh input: use its vertices or sample points on its faces")


def build_parser() -> argparse.ArgumentParser:
    from .plan.options import add_plan_arguments
    from .removal.model import add_removal_arguments
    from .repair.options import add_repair_arguments
    from .robot.options import add_robot_arguments
    from .synth import SynthOptions
    run_groups = [add_repair_arguments, add_plan_arguments, add_robot_arguments, add_removal_arguments]

    parser = _Parser(prog="helmetcam", description="helmetcam: scan -> repaired cloud -> surface -> grinding "
                     "toolpath -> robot joint trajectory -> robot programs, with a meshcat preview.",
                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--version", action="version", version=f"helmetcam {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    fmt = argparse.ArgumentDefaultsHelpFormatter

    d = SynthOptions()
    p = sub.add_parser("synth", help="simulate a scanner scan of a shape, with ground truth", formatter_class=fmt,
                       description="Simulate a structured-light scan (markers, bracket, table, noise) of a "
                                   "hemisphere or a helmet; writes SCAN.ply, SCAN.truth.json, SCAN.labels.npy.")
    p.add_argument("shape", help="hemisphere, m1, pasgt, stahlhelm or brodie (brimmed, with a concave corner)")
    p.add_argument("-o", "--output", required=True, type=Path, help="output scan file (.ply)")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--points", type=_positive(int), default=d.n_points, help="points in the whole scan")
    p.add_argument("--noise-mm", type=float, default=d.noise_mm, help="scanner noise, 1 sigma")
    p.add_argument("--markers", type=int, default=d.n_markers, help="number of marker stickers")
    p.add_argument("--marker-min-mm", type=_positive(), default=d.marker_min_mm, help="smallest sticker diameter")
    p.add_argument("--marker-max-mm", type=_positive(), default=d.marker_max_mm, help="largest sticker diameter")
    p.add_argument("--near-rim-markers", type=int, default=d.near_rim_markers,
                   help="how many stickers sit close to the part's real rim")
    p.add_argument("--no-clutter", action="store_true", help="no bracket and table")
    p.add_argument("--pose", choices=["turntable", "identity"], default=d.pose)
    _add_common(p)

    def stage_command(name, input_name, help, description, option_groups):
        """A subcommand reading one input file and writing an output folder, with stage options."""
        p = sub.add_parser(name, help=help, description=description, formatter_class=fmt)
        p.add_argument(input_name, type=Path)
        p.add_argument("-o", "--output", required=True, type=Path, help="output folder")
        _add_input(p)
        for add in option_groups:
            add(p)
        return p

    _add_common(stage_command(
        "repair", "scan", "clean and repair a scan (segment, markers, smooth, fill holes)",
        "Scan repair (paper section II): writes OUT/cloud_repaired.ply, OUT/hole_fill.ply and the repair "
        "section of OUT/report.json.", [add_repair_arguments]))
    _add_common(stage_command(
        "plan", "input", "plan grinding passes on a repaired cloud or a mesh",
        "Toolpath planning (paper section III): writes OUT/surface.ply, OUT/toolpath.csv and the plan section "
        "of OUT/report.json.  INPUT is a cloud, a mesh, or an output folder of `helmetcam repair`.",
        [add_plan_arguments]))
    p = stage_command(
        "run", "scan", "the whole job: scan -> repair -> plan -> robot -> programs (-> preview)",
        "Run every stage on a scan and write the output contract into OUT (see README, 'Output contract').",
        run_groups)
    p.add_argument("--post", default="auto",
                   help="post-processor(s): a name, a comma list, 'all', or 'auto' (the robot's own brand)")
    p.add_argument("--html", type=Path, default=None, help="also write a self-contained preview page here")
    p.add_argument("--no-report", action="store_true", help="skip the plots and report.html")
    _add_common(p)

    p = sub.add_parser("batch", help="many runs: scans or a job file, parameter sweeps, on a Dask cluster",
                       formatter_class=fmt,
                       description="Run `helmetcam run` for every job (a TOML/CSV job file, or scans x --sweep "
                                   "values) on a local Dask cluster or --scheduler's; writes OUT/<job-id>/ per job, "
                                   "OUT/batch.csv and OUT/batch.html.  Run options given here apply to every job.  "
                                   "Exit 0: all jobs ok; 4: some failed; 2: bad input (nothing run).")
    from .batch import add_batch_arguments
    add_batch_arguments(p, [_add_input, *run_groups])     # a batch takes every option a run does
    _add_common(p)

    p = sub.add_parser("post", help="render robot programs from a finished run", formatter_class=fmt,
                       description="Re-render OUT/programs/<post>/ from OUT/toolpath.csv, OUT/trajectory.csv "
                                   "and OUT/report.json.")
    p.add_argument("output", type=Path, help="an output folder of `helmetcam run`")
    p.add_argument("--post", default="auto", help="a name, a comma list, 'all' or 'auto'")
    p.add_argument("--force-n", type=float, default=None,
                   help="contact force along the tool axis, N: force-controlled programs (into "
                        "OUT/programs/<post>_force/); default: the run's cell value")
    _add_common(p)

    p = sub.add_parser("removal", help="recompute the material-removal map of a run", formatter_class=fmt,
                       description="Preston's law along the timed tool path (trajectory.csv; without it the planned "
                                   "feed): writes OUT/removal.ply and report.json removal.  The footprint and the "
                                   "process values come from the cell's [removal] table, overridden here.")
    p.add_argument("output", type=Path, help="an output folder of `helmetcam run` (or `plan`)")
    p.add_argument("--cell", default=None, help="cell file with a [removal] table (default: the run's cell)")
    add_removal_arguments(p)
    _add_common(p)

    p = sub.add_parser("preview", help="show a run in meshcat, or write a static page", formatter_class=fmt)
    p.add_argument("output", type=Path, help="an output folder (any stage)")
    p.add_argument("--html", type=Path, default=None, help="write a self-contained page instead of serving")
    p.add_argument("--port", type=int, default=7000, help="first port to try for the meshcat server")
    p.add_argument("--no-robot", action="store_true", help="leave the robot out of the scene")
    _add_common(p)

    p = sub.add_parser("robots", help="list the installed robot models", formatter_class=fmt)
    _add_common(p)
    p = sub.add_parser("posts", help="list the available post-processors", formatter_class=fmt)
    _add_common(p)

    p = sub.add_parser("bench", help="measure accuracy and speed against the targets", formatter_class=fmt,
                       description="Benchmarks: synth, repair, plan, robot, post, removal, or all; run (whole runs, "
                                   "stage by stage), batch and real (real parts) are not part of all.  Each prints a "
                                   "table and writes JSON (and plots where useful) to --out.")
    p.add_argument("which", choices=["synth", "repair", "plan", "surface", "robot", "post", "removal", "run", "batch",
                                     "real", "all"])
    p.add_argument("--out", type=Path, default=Path("out/bench"), help="folder for the JSON and plots")
    p.add_argument("--quick", action="store_true", help="fewer cases (a smoke run)")
    p.add_argument("--seed", type=int, default=0)
    _add_common(p)
    return parser


def _emit(args, summary: dict) -> None:
    if getattr(args, "json", False):
        from .io import to_jsonable
        print(json.dumps(to_jsonable(summary), indent=2))


def _cmd_synth(args, progress):
    from .synth import SynthOptions, simulate, write_scan
    opt = SynthOptions(shape=args.shape, seed=args.seed, n_points=args.points, noise_mm=args.noise_mm,
                       n_markers=args.markers, marker_min_mm=args.marker_min_mm,
                       marker_max_mm=args.marker_max_mm, near_rim_markers=args.near_rim_markers,
                       clutter=not args.no_clutter, pose=args.pose)
    scan = simulate(opt, progress)
    paths = write_scan(scan, args.output)
    progress.say(f"wrote {', '.join(str(p) for p in paths)} ({len(scan.points_m)} points)")
    return {"files": [str(p) for p in paths], "n_points": len(scan.points_m), "counts": scan.truth["counts"]}


def _print_rows(rows: list[list[str]]) -> None:
    """Print rows as left-aligned columns."""
    if not rows:
        return
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    for r in rows:
        print("  ".join(f"{c:<{w}}" for c, w in zip(r, widths)) + "  " + r[-1])


def _cmd_robots(args, progress):
    from .robot.models import list_robots
    robots = list_robots()
    if not args.json:
        _print_rows([[r["name"], r["controller"], f"{r['joints']} joints", str(r["path"])] for r in robots])
    return {"robots": robots}


def _cmd_posts(args, progress):
    from postprocessors.registry import describe_all
    posts = describe_all()
    if not args.json:
        _print_rows([[p["name"], p["controller"], ", ".join(p["file_types"]),
                      "force" if p.get("force") else "no force", p["source"]] for p in posts])
    return {"posts": posts}


def _cmd_bench(args, progress):
    import importlib
    names = ["synth", "repair", "plan", "robot", "post", "removal"] if args.which == "all" else [args.which]
    results = {}
    for name in names:
        mod = importlib.import_module(f"helmetcam.bench.{name}")
        results[name] = mod.run(args, progress)
    return results


def dispatch(args, progress) -> dict:
    from . import pipeline
    cmd = args.command
    if cmd == "synth":
        return _cmd_synth(args, progress)
    if cmd == "repair":
        return pipeline.repair_command(args, progress)
    if cmd == "plan":
        return pipeline.plan_command(args, progress)
    if cmd == "run":
        return pipeline.run_command(args, progress)
    if cmd == "post":
        return pipeline.post_command(args, progress)
    if cmd == "batch":
        from .batch import batch_command
        return batch_command(args, progress)
    if cmd == "preview":
        return pipeline.preview_command(args, progress)
    if cmd == "removal":
        return pipeline.removal_command(args, progress)
    if cmd == "robots":
        return _cmd_robots(args, progress)
    if cmd == "posts":
        return _cmd_posts(args, progress)
    if cmd == "bench":
        return _cmd_bench(args, progress)
    raise InputError("no command given; see helmetcam --help")


def main(argv: list[str] | None = None) -> int:
    from .progress import Progress
    from .errors import InfeasibleError, StageError
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return EXIT_INPUT
        progress = Progress(quiet=args.quiet)
        summary = dispatch(args, progress)
        _emit(args, summary or {})
        return EXIT_SOME_FAILED if args.command == "batch" and summary.get("failed") else EXIT_OK
    except (InfeasibleError, StageError) as exc:
        inner = exc.error if isinstance(exc, StageError) else exc
        if not isinstance(inner, InfeasibleError):
            print(f"helmetcam: error: {exc}", file=sys.stderr)
            return exit_code_of(exc)
        print(f"helmetcam: infeasible: {exc}", file=sys.stderr)
        for f in inner.failures[:10]:
            print(f"  pass {f.get('pass')} index {f.get('index')}: {f.get('reason')}", file=sys.stderr)
        return EXIT_INFEASIBLE
    except HelmetcamError as exc:
        print(f"helmetcam: error: {exc}", file=sys.stderr)
        return exit_code_of(exc)
    except KeyboardInterrupt:
        print("helmetcam: interrupted; nothing was written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
