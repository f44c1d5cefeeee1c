"""``helmetcam bench batch``: scans per minute of ``helmetcam batch`` against a sequential loop.

The same jobs twice, in the same run: first one after the other in this process (``run`` as a
user would call it in a loop, with its own defaults: the planner's worker process on), then as
``helmetcam batch`` on a local Dask cluster of one worker process per core (cluster start and stop
included).  Jobs: simulated scans (hemisphere and m1, seeds ``--seed`` and the next, 60k points)
x line widths 5 and 8 mm, --no-report: 8 jobs, about 2-3 minutes in all on a quiet 2-core
machine (all feasible on the default robot; pasgt and stahlhelm take 3-5x as long and the
stahlhelm is infeasible there); ``--quick``: two 40k-point hemisphere scans x 5 and 8 mm.

Before either, one job runs untimed as a process of its own (``_warm_up``): the numba kernels are
then compiled into their disk cache, and the loop and the batch's workers all load them from it.
Without it a stale cache makes the loop compile them in this process and pay for it; and a kernel
built in the process that runs it differs in the last bits from its cached build (measured: the
planner's offset-round kernels, tool path points 1e-15 m apart, which TOPP-RA's grid refinement
turns into cycle times 2e-4 apart), so the two sides would not write the same cycle times.

Target: batch throughput >= 1.6x the loop's on a 2-core machine.  Also checked: every job
succeeds both ways and writes the same tool path (toolpath.csv byte for byte) and cycle time.
The host's load average is recorded, and the cores used on average (CPU seconds of the jobs over
the wall time): the ratio is only meaningful on a quiet host, where the batch uses close to 2.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..progress import Progress
from .common import Check, finish

TARGET_RATIO = 1.6


def _scans(folder: Path, quick: bool, seed: int, progress: Progress) -> list[Path]:
    from ..synth import SynthOptions, simulate, write_scan
    cases = ([("hemisphere", 40_000, seed), ("hemisphere", 40_000, seed + 1)] if quick else
             [(s, 60_000, sd) for s in ("hemisphere", "m1") for sd in (seed, seed + 1)])
    paths = []
    for shape, n, sd in cases:
        p = folder / f"{shape}_s{sd}_{n // 1000}k.ply"
        if not p.is_file():
            progress.say(f"[bench.batch] simulating {p.name}")
            write_scan(simulate(SynthOptions(shape=shape, seed=sd, n_points=n)), p)
        paths.append(p)
    return paths


def _warm_up(scan: Path, progress: Progress) -> None:
    """One ``helmetcam run`` of ``scan`` in a new process, untimed, its output thrown away: the
    kernels compiled (or found) in numba's disk cache before the timed runs."""
    progress.say(f"[bench.batch] warm-up: one run of {scan.name} in a process of its own (untimed)")
    with tempfile.TemporaryDirectory(prefix="helmetcam-bench-warm-") as tmp:
        cmd = [sys.executable, "-m", "helmetcam.cli", "run", str(scan), "-o", str(Path(tmp) / "out"),
               "--line-width-mm", "8", "--no-report", "-q"]
        subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)


def _cycle_s(job_dir: Path) -> float | None:
    """The cycle time in a job folder's report.json, None without one."""
    from ..errors import InputError
    from ..io import read_report
    try:
        return read_report(job_dir)["timing"]["cycle_time_s"]
    except (InputError, KeyError):
        return None


def run(args, progress: Progress) -> dict:
    from ..batch.jobs import build_jobs
    from ..batch.worker import run_job
    from ..cli import main as cli_main
    base = Path(args.out) / "batch"
    quick = bool(getattr(args, "quick", False))
    scans = _scans(base / "scans", quick, int(args.seed or 0), progress)
    sweep = ["line_width_mm=5,8"]
    sources = [str(p) for p in scans]
    _warm_up(scans[0], progress)
    load_before = os.getloadavg()

    seq_out = base / "sequential"
    specs = build_jobs(sources, seq_out, sweep, {"no_report": True})
    progress.say(f"[bench.batch] sequential loop: {len(specs)} jobs in this process")
    t0 = time.perf_counter()
    seq = {}
    for spec in specs:
        seq[spec.id] = run_job(spec, plan_processes=None)
        progress.say(f"[bench.batch]   {spec.id}: {seq[spec.id]['status']} {seq[spec.id]['total_s']:.1f} s")
    t_seq = time.perf_counter() - t0

    batch_out = base / "batch"
    argv = ["batch", *sources, "-o", str(batch_out), "--no-report", "--force", "-q"]
    for s in sweep:
        argv += ["--sweep", s]
    progress.say(f"[bench.batch] helmetcam batch: {len(specs)} jobs on a local Dask cluster")
    t0 = time.perf_counter()
    code = cli_main(argv)
    t_batch = time.perf_counter() - t0
    load_after = os.getloadavg()

    with (batch_out / "batch.csv").open(newline="") as fh:
        rows = {r["job"]: r for r in csv.DictReader(fh)}
    n = len(specs)
    seq_ok = sum(s["status"] == "ok" for s in seq.values())
    batch_ok = sum(rows.get(s.id, {}).get("status") == "ok" for s in specs)
    same_paths = sum((seq_out / s.id / "toolpath.csv").is_file()
                     and (seq_out / s.id / "toolpath.csv").read_bytes()
                     == (batch_out / s.id / "toolpath.csv").read_bytes() for s in specs
                     if (batch_out / s.id / "toolpath.csv").is_file())
    same_cycle = sum(_cycle_s(batch_out / s.id) == _cycle_s(seq_out / s.id) is not None for s in specs)
    per_min_seq, per_min_batch = 60.0 * n / t_seq, 60.0 * n / t_batch
    cpu_seq = sum(s["cpu_s"] for s in seq.values())
    cpu_batch = sum(float(r["cpu_s"] or 0.0) for r in rows.values())
    progress.say(f"[bench.batch] CPU seconds per job: loop {cpu_seq / n:.2f}, batch {cpu_batch / n:.2f}; cores used on "
                 f"average: loop {cpu_seq / t_seq:.2f}, batch {cpu_batch / t_batch:.2f} (near 2 only on a quiet host)")
    ratio = per_min_batch / per_min_seq
    progress.say(f"[bench.batch] sequential {t_seq:.1f} s ({per_min_seq:.2f} scans/min), batch {t_batch:.1f} s "
                 f"({per_min_batch:.2f} scans/min): {ratio:.2f}x; load average {load_before[0]:.2f} before, "
                 f"{load_after[0]:.2f} after")
    checks = [
        Check("batch vs loop", "throughput ratio", f">= {TARGET_RATIO}", ratio, "x", ratio >= TARGET_RATIO),
        Check("batch", "scans per minute", "", per_min_batch, "/min", True),
        Check("loop", "scans per minute", "", per_min_seq, "/min", True),
        Check("both", "jobs ok", f"{n} + {n}", seq_ok + batch_ok, "", seq_ok == n and batch_ok == n and code == 0),
        Check("both", "same tool path and cycle time", f"{n} + {n}", same_paths + same_cycle, "",
              same_paths == n and same_cycle == n),
    ]
    extra = {"jobs": n, "quick": quick, "sequential_s": t_seq, "batch_s": t_batch, "ratio": ratio,
             "batch_exit_code": code, "load_average_before": load_before, "load_average_after": load_after,
             "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
             "cpu_per_job_s": {"sequential": cpu_seq / n, "batch": cpu_batch / n},
             "cores_used": {"sequential": cpu_seq / t_seq, "batch": cpu_batch / t_batch},
             "sequential_job_s": {k: v["total_s"] for k, v in seq.items()},
             "batch_job_s": {k: float(r["time_total_s"] or "nan") for k, r in rows.items()}}
    return finish("batch", args.out, checks, extra, quiet=args.json)
