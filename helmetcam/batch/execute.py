"""Running a batch's jobs on Dask distributed: a LocalCluster of worker processes, or a scheduler.

``open_cluster(scheduler, n_workers)`` gives a connected ``distributed.Client`` (and the cluster it
started, if any) or raises ``InputError`` when the scheduler cannot be reached: before any job
runs.  ``run_jobs(client, specs, ...)`` submits one task per job and yields the summaries as they
come back.  dask and distributed are imported here, lazily (``import helmetcam`` does not).

Faults: a job's own failure comes back in its summary (``worker.run_job`` never raises).  A worker
process that dies (killed, out of memory, a crash in native code) loses its task; the scheduler
gives the task to another worker once (``distributed.scheduler.allowed-failures`` = 1 for the
cluster started here; an existing cluster's scheduler uses its own setting) and after a second
death it reports ``KilledWorker``: that job is recorded as failed (status ``killed``) and the
others go on.

Worker set-up: one thread per worker (a run is one job at a time per process).  The planner's own
worker process (``plan/worker.py``) is turned off inside batch workers
(``HELMETCAM_PLAN_PROCESSES=1``, see README 'Batches'): with a job on every core, a second planning
process per job only adds forks and waits.
"""

from __future__ import annotations

import logging
import os
import uuid
from typing import Callable, Iterator

from ..errors import InputError
from .jobs import JobSpec

SLOW_MALLOC = "MALLOC_TRIM_THRESHOLD_"
"""Dask's nanny sets this to 64 kB in its workers by default, to give memory back sooner; it also turns
off glibc's adaptive mmap threshold, so every large numpy temporary is mapped and unmapped again:
a run took 1.4x as long (robot placement 13 s instead of 8 s, system time 3.4 s instead of 0.7 s).
The local cluster's workers start without it; a cluster's own workers should too."""
QUIET_WORKERS = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                 "distributed.worker.memory.monitor-interval": "1s", "distributed.admin.system-monitor.interval": "2s"}
"""A worker's own threads take the GIL from the job's thread: the statistical profiler every 10 ms,
the event loop's tick every 20 ms, the memory and system monitors.  Without the profiler and with
the rest at 1-2 s, a 40k-point job took 10.7-10.9 CPU s instead of 11.0-13.3 (same host, same run)."""
CONNECT_TIMEOUT_S = 10.0
WORKER_WAIT_S = 30.0
WORKER_ENV = {"HELMETCAM_PLAN_PROCESSES": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}


def default_workers() -> int:
    """Worker processes of the local cluster: one per usable core."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def open_cluster(scheduler: str | None, n_workers: int | None = None):
    """(client, cluster): a Client of the scheduler at ``scheduler`` (cluster None), or of a new
    LocalCluster of ``n_workers`` processes (one thread each).  Raises InputError when the
    scheduler is unreachable or has no workers."""
    import dask
    from distributed import Client, LocalCluster          # (also loads distributed's config)
    spawn_env = {k: v for k, v in (dask.config.get("distributed.nanny.pre-spawn-environ") or {}).items()
                 if k != SLOW_MALLOC}
    dask.config.set({"distributed.scheduler.allowed-failures": 1, "distributed.nanny.pre-spawn-environ": spawn_env,
                     **QUIET_WORKERS})
    if scheduler:
        if "://" not in scheduler and ":" not in scheduler:
            raise InputError(f"--scheduler {scheduler}: give the scheduler's address, e.g. tcp://HOST:8786")
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler} ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else 'no answer'}); start it (`dask scheduler`, "
                             "then `dask worker` on each machine) or leave out --scheduler to run on this machine") \
                from None
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except (TimeoutError, OSError):
            client.close()
            raise InputError(f"the Dask scheduler at {scheduler} has no workers (waited {WORKER_WAIT_S:.0f} s); "
                             "start some with `dask worker " + scheduler + "`") from None
        return client, None
    n = n_workers or default_workers()
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                           silence_logs=logging.ERROR, env=dict(WORKER_ENV))
    return Client(cluster, set_as_default=False), cluster


def close_cluster(client, cluster) -> None:
    """Close the client, and the cluster if this command started it."""
    try:
        client.close()
    finally:
        if cluster is not None:
            cluster.close()


def killed_summary(spec: JobSpec, exc: BaseException) -> dict:
    """The summary of a job whose worker died twice (or whose task Dask lost)."""
    return {"id": spec.id, "status": "killed", "exit_code": 1,
            "message": f"the worker process running it died twice ({type(exc).__name__}: {exc}); killed, or out "
                       "of memory? run it alone with `helmetcam run` to see",
            "params": spec.params, "metrics": {}, "coverage": None, "stages": {}, "total_s": None, "worker": ""}


def run_jobs(client, specs: list[JobSpec], fn: Callable | None = None) -> Iterator[tuple[JobSpec, dict]]:
    """Submit one task per job (``fn(spec)``, default ``worker.run_job``), the longest first
    (``JobSpec.cost``: fewer workers idle at the end); yield (spec, summary) in the order they finish."""
    from distributed import as_completed
    from distributed.scheduler import KilledWorker
    if fn is None:
        from .worker import run_job as fn
    futures = {}
    ranked = sorted(specs, key=lambda s: -s.cost())
    for rank, spec in enumerate(ranked):
        fut = client.submit(fn, spec, key=f"helmetcam-batch-{spec.id}-{uuid.uuid4().hex}", pure=False,
                            priority=len(ranked) - rank)
        futures[fut] = spec
    try:
        for fut in as_completed(list(futures), loop=client.loop):
            spec = futures[fut]
            try:
                summary = fut.result()
            except KilledWorker as exc:
                summary = killed_summary(spec, exc)
            except Exception as exc:              # noqa: BLE001 - a task that raised (not run_job's way)
                from .worker import _exit_and_message
                code, msg = _exit_and_message(exc)
                summary = {**killed_summary(spec, exc), "status": "failed", "exit_code": code, "message": msg}
            yield spec, summary
    finally:
        client.cancel(list(futures))
