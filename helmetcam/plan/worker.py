"""The planner's worker process: two independent pieces of planning at once, one there, one here.

The planner's regions (shards) grow their passes independently, round after round, in Python and
numpy code that holds the GIL, so threads would not overlap them; a forked process does, and it
starts with everything the parent has (the mesh, its query structures, compiled kernels).

``PlanWorker(context)`` is one ``multiprocessing.Process``, forked (``multiprocessing``'s "fork"
context) when the worker is made, with two ``multiprocessing`` pipes (jobs in, answers out): it
keeps ``context`` (the planner's MeshQuery, inherited through the fork, never pickled) for the
jobs to come, so a plan pays neither the fork (6 ms for a 600 MB process) nor the copy-on-write
faults of a new child.  ``pair(a, fn, args)`` returns (a(), fn(context, *args)): the job (``fn``, a
module-level function, and ``args``) is pickled and written to the worker here, in the calling
thread, before ``a`` runs; then ``a`` runs here while the worker runs ``fn``, and its pickled
answer is read.

Why not ``concurrent.futures.ProcessPoolExecutor`` (which this module used): its jobs are pickled
and written by a feeder thread, woken through the executor's manager thread, and ``a`` holds the
GIL (planner code), so the job waited for Python's thread switch interval (5 ms) or longer before
the worker could start.  Measured on this 2-core machine (busy: load 4-5), ``a`` a 30 ms Python
loop: 5-21 ms from submit to the worker's start in 10 calls out of 10 (0.15-0.5 ms only when the
feeder got the GIL at once); with the pipes here 0.15-0.25 ms.  A bench plan is 40-80 ms, of which
the two groups run side by side, so each such millisecond is 1-2 % of it.  Here the job is in the
pipe before ``a`` starts, and the answer is read by the calling thread (no thread hops either way).

An exception in the worker is raised again here (the worker's traceback added as a note) and the
worker stays.  When ``a`` raises, the worker's answer is read and dropped at the start of the next
``pair``; an interrupt while the answer is being read ends the worker.  A worker
that died (killed, out of memory) makes ``pair`` raise RuntimeError and the next ``pair`` runs both
here.  ``close()`` sends the worker its stop (an empty message) and reaps it (the owner,
``planner.PlanContext``, does).  The worker ignores
SIGINT (a terminal's Ctrl-C reaches the parent, which then closes it).  Its CPU time on the jobs is
added up in ``cpu_s``.

It runs both here, one after the other, where forking is not safe or not useful: not Linux
(macOS's system libraries are not fork-safe; Windows has no fork), one usable core, inside a
daemonic process (multiprocessing starts no children there: a Dask worker),
``HELMETCAM_PLAN_PROCESSES=1`` in the environment, or when the fork fails.
"""

from __future__ import annotations

import os
import pickle
import signal
import sys
import time
import traceback
import weakref

PIPE_BYTES = 1 << 20        # pipe capacity asked for (Linux's default cap for an unprivileged process)
CLOSE_WAIT_S = 5.0          # ``close``: how long a busy worker may take to finish its job before it is killed
_WORKERS: weakref.WeakSet = weakref.WeakSet()        # this process's PlanWorkers (for ``serve``)


def usable() -> bool:
    """Whether a ``PlanWorker`` made now uses a worker process."""
    import multiprocessing
    if (not sys.platform.startswith("linux") or os.environ.get("HELMETCAM_PLAN_PROCESSES", "") == "1"
            or multiprocessing.current_process().daemon):
        return False
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return cores >= 2


def widen(conn) -> None:
    """Give the pipe of the ``multiprocessing`` connection ``conn`` room for a whole answer
    (``PIPE_BYTES``; Linux, else as it is): the writer then puts it in at once and the reader
    wakes once, not once per 64 kB."""
    try:
        import fcntl
        fcntl.fcntl(conn.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_BYTES)
    except (OSError, ImportError, ValueError):
        pass


def serve(context, jobs, answers, parent_ends) -> None:
    """The worker's loop: read a job (fn, args) from the connection ``jobs``, run it on
    ``context``, send (ok, value or exception, CPU seconds) to ``answers``; returns at an empty
    message or the end of file.  parent_ends: its pipes' other ends, closed here first (as are
    those of the other workers the parent had when it forked this one), so that no worker keeps
    another's pipe open."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for conn in [*parent_ends, *(c for w in list(_WORKERS) for c in (w._jobs, w._answers) if c is not None)]:
        conn.close()
    while True:
        try:
            job = jobs.recv_bytes()
        except EOFError:                                    # the parent has gone
            return
        if not job:                                         # ``close``
            return
        c0 = time.process_time()
        try:
            fn, args = pickle.loads(job)
            data = pickle.dumps((True, fn(context, *args), time.process_time() - c0), pickle.HIGHEST_PROTOCOL)
        except BaseException as exc:                       # noqa: BLE001 - sent to the parent
            text = traceback.format_exc()
            try:
                exc.add_note("in the planning worker process:\n" + text)
                data = pickle.dumps((False, exc, time.process_time() - c0), pickle.HIGHEST_PROTOCOL)
            except Exception:                               # noqa: BLE001 - an exception that does not pickle
                data = pickle.dumps((False, RuntimeError(text), time.process_time() - c0))
        try:
            answers.send_bytes(data)
        except OSError:                                     # the parent closed its end
            return


class PlanWorker:
    """One worker process holding ``context`` (see the module docstring); ``pid`` is None when the
    jobs run here."""

    def __init__(self, context):
        self.context = context
        self.cpu_s = 0.0
        self.pid: int | None = None
        self._process = self._jobs = self._answers = None
        self._pending = False                               # an answer not read yet (``a`` raised)
        if not usable():
            return
        import multiprocessing
        mp = multiprocessing.get_context("fork")
        try:
            job_r, job_w = mp.Pipe(duplex=False)
            ans_r, ans_w = mp.Pipe(duplex=False)
        except OSError:                                     # no descriptors left: plan here
            return
        for conn in (job_r, ans_r):
            widen(conn)
        process = mp.Process(target=serve, args=(context, job_r, ans_w, (job_w, ans_r)), name="helmetcam-plan-worker",
                             daemon=True)
        try:
            process.start()
        except OSError:                                     # no process: plan here
            for conn in (job_r, job_w, ans_r, ans_w):
                conn.close()
            return
        job_r.close()                                       # (the worker's ends: closed here, so that a
        ans_w.close()                                       # worker that dies is seen as the end of file)
        self._process, self._jobs, self._answers = process, job_w, ans_r
        self.pid = process.pid
        _WORKERS.add(self)

    def pair(self, a, fn, args: tuple):
        """(a(), fn(context, *args)), fn run by the worker when there is one; fn must be importable
        by name and args picklable."""
        if self._process is None:
            return a(), fn(self.context, *args)
        job = pickle.dumps((fn, args), pickle.HIGHEST_PROTOCOL)    # (a pickling error leaves the worker as it is)
        try:
            if self._pending:                               # the answer of a job whose ``a`` raised
                self._answers.recv_bytes()
                self._pending = False
            self._jobs.send_bytes(job)
        except (EOFError, OSError):                         # died since the last call: both here
            self.close()
            return a(), fn(self.context, *args)
        self._pending = True
        res_a = a()
        try:
            data = self._answers.recv_bytes()
        except (EOFError, OSError) as exc:
            self.close()
            raise RuntimeError("the planning worker process ended without a result (killed, or out of memory?); "
                               "run with HELMETCAM_PLAN_PROCESSES=1 to plan in one process") from exc
        except BaseException:                               # an interrupt while reading: the pipe may hold
            self.close()                                    # part of an answer, so this worker is done
            raise
        self._pending = False
        ok, value, cpu_s = pickle.loads(data)
        self.cpu_s += cpu_s
        if not ok:
            raise value
        return res_a, value

    def close(self) -> None:
        """End the worker (an idle one leaves at once; a busy one after its job, or it is killed
        after ``CLOSE_WAIT_S``)."""
        process, self._process, self.pid = self._process, None, None
        if process is None:
            return
        try:
            self._jobs.send_bytes(b"")                      # the worker's stop
        except OSError:                                     # (it has gone)
            pass
        self._jobs.close()
        self._answers.close()
        self._jobs = self._answers = None
        process.join(CLOSE_WAIT_S)
        if process.exitcode is None:
            process.kill()
            process.join()
        process.close()
