"""The planner's worker process: two independent pieces of planning at once, one there, one here.

The planner's regions (shards) grow their passes independently, round after round, in Python and
numpy code that holds the GIL, so threads would not overlap them; a forked process does, and it
starts with everything the parent has (the mesh, its query structures, compiled kernels).

``PlanWorker(context)`` is a ``concurrent.futures.ProcessPoolExecutor`` with one process, forked
(``multiprocessing``'s "fork" context) when the worker is made: its initializer keeps ``context``
(the planner's MeshQuery, inherited through the fork, never pickled) for the jobs to come, so a
plan pays neither the fork (6 ms for a 600 MB process) nor the copy-on-write faults of a new child.
``pair(a, fn, args)`` returns (a(), fn(context, *args)): ``a`` runs here while the worker runs
``fn`` (a module-level function; ``args`` and the result are pickled by the executor).  An
exception in the worker is raised again here (the executor attaches the worker's traceback as its
cause) and the worker stays; a worker that died (killed, out of memory) makes ``pair`` raise
RuntimeError and the next ``pair`` runs both here.  ``close()`` ends the worker (the owner,
``planner.PlanContext``, does).  The worker ignores SIGINT (a terminal's Ctrl-C reaches the parent,
which then closes it).  Its CPU time on the jobs is added up in ``cpu_s``.

It runs both here, one after the other, where forking is not safe or not useful: not Linux
(macOS's system libraries are not fork-safe; Windows has no fork), one usable core, inside a
daemonic process (multiprocessing starts no children there: a Dask worker),
``HELMETCAM_PLAN_PROCESSES=1`` in the environment, or when the fork fails.
"""

from __future__ import annotations

import os
import signal
import sys
import time

_CONTEXT = None             # in the worker: the context it was forked with


def usable() -> bool:
    """Whether a ``PlanWorker`` made now uses a worker process."""
    import multiprocessing
    if (not sys.platform.startswith("linux") or os.environ.get("HELMETCAM_PLAN_PROCESSES", "") == "1"
            or multiprocessing.current_process().daemon):
        return False
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return cores >= 2


def _adopt(context) -> None:
    """The worker's initializer: keep the context, leave Ctrl-C to the parent."""
    global _CONTEXT
    _CONTEXT = context
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pid() -> int:
    return os.getpid()


def _run(fn, args):
    """One job in the worker: (fn(context, *args), CPU seconds)."""
    c0 = time.process_time()
    return fn(_CONTEXT, *args), time.process_time() - c0


class PlanWorker:
    """One worker process holding ``context`` (see the module docstring); ``pid`` is None when the
    jobs run here."""

    def __init__(self, context):
        self.context = context
        self.cpu_s = 0.0
        self.pid: int | None = None
        self._pool = None
        if not usable():
            return
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        try:
            pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork"), initializer=_adopt,
                                       initargs=(context,))
            self.pid = pool.submit(_pid).result()            # forked now, not in the first plan
        except Exception:                                   # noqa: BLE001 - no process: plan here
            return
        self._pool = pool

    def pair(self, a, fn, args: tuple):
        """(a(), fn(context, *args)), fn run by the worker when there is one; fn must be importable
        by name and args picklable."""
        if self._pool is None:
            return a(), fn(self.context, *args)
        from concurrent.futures.process import BrokenProcessPool
        try:
            future = self._pool.submit(_run, fn, args)
        except (BrokenProcessPool, RuntimeError):           # died since the last call: here
            self.close()
            return a(), fn(self.context, *args)
        try:
            res_a = a()
        except BaseException:
            future.cancel()
            raise
        try:
            value, cpu_s = future.result()
        except BrokenProcessPool as exc:
            self.close()
            raise RuntimeError("the planning worker process ended without a result (killed, or out of memory?); "
                               "run with HELMETCAM_PLAN_PROCESSES=1 to plan in one process") from exc
        self.cpu_s += cpu_s
        return res_a, value

    def close(self) -> None:
        """End the worker (an idle one leaves at once; a busy one after its job)."""
        pool, self._pool, self.pid = self._pool, None, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
