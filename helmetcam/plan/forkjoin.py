"""Run two independent pieces of planning at once: one in a worker process, one here.

The planner's regions (shards) grow their passes independently, round after round, in Python and
numpy code that holds the GIL, so threads would not overlap them; a forked process does, and it
starts with everything the parent has (the mesh, its query structures, compiled kernels).

``pair(a, fn, args, context)`` returns (a(), fn(context, *args)): ``a`` runs here while a worker
process runs ``fn`` (a module-level function; ``args`` are pickled to it, the result comes back
pickled through a pipe).  The worker is forked once per ``context`` (the planner's MeshQuery, which
it then holds in memory: only the small arguments travel) and kept for the next calls with the
same context, so a plan after the first pays neither the fork (6 ms for a 600 MB process) nor the
copy-on-write faults of a new child (about 2000 pages on each side).  One worker lives at a time;
a call with another context replaces it.

It runs both here, one after the other, where forking is not safe or not useful: not Linux
(macOS's system libraries are not fork-safe; Windows has no fork), one usable core, inside a
worker already, or ``HELMETCAM_PLAN_PROCESSES=1`` in the environment.  An exception in the worker
is raised again here (with the worker's traceback text in the message when it cannot be pickled),
and the worker stays; when ``a`` raises here, the worker is killed (the next call forks a new
one).  The worker's CPU time is added to ``child_cpu_s()``.
"""

from __future__ import annotations

import atexit
import os
import pickle
import signal
import sys
import threading
import time
import traceback

_IN_CHILD = False
_CHILD_CPU_S = 0.0


def child_cpu_s() -> float:
    """CPU seconds the children of ``both`` have used so far (a running total)."""
    return _CHILD_CPU_S


def usable() -> bool:
    """Whether ``both`` will fork."""
    if (not sys.platform.startswith("linux") or not hasattr(os, "fork") or _IN_CHILD
            or os.environ.get("HELMETCAM_PLAN_PROCESSES", "") == "1"):
        return False
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return cores >= 2


class _Worker:
    """A forked process that runs jobs (fn, args) on ``context`` until its job pipe closes."""

    def __init__(self, context):
        self.context = context
        r_job, w_job = os.pipe()
        r_res, w_res = os.pipe()
        pid = os.fork()
        if pid == 0:                                  # the worker: serve, then leave at once
            global _IN_CHILD
            _IN_CHILD = True
            code = 0
            try:
                os.close(w_job)
                os.close(r_res)
                _serve(context, r_job, w_res)
            except BaseException:                     # noqa: BLE001 - nothing may escape the worker
                code = 1
            finally:
                os._exit(code)
        os.close(r_job)
        os.close(w_res)
        self.pid, self.w, self.r = pid, w_job, r_res

    def stop(self, kill: bool = False) -> None:
        """Close its pipes (it leaves at the end of a job), killed first with ``kill``; reaped later."""
        if kill:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        for fd in (self.w, self.r):
            try:
                os.close(fd)
            except OSError:
                pass
        _UNREAPED.append(self.pid)


def _serve(context, r: int, w: int) -> None:
    """The worker's loop: read a job, run it, send (ok, value or exception, CPU seconds)."""
    while True:
        job = _read(r)
        if job is None:                               # the parent closed the pipe
            return
        c0 = time.process_time()
        try:
            fn, args = pickle.loads(job)
            data = pickle.dumps((True, fn(context, *args), time.process_time() - c0),
                                protocol=pickle.HIGHEST_PROTOCOL)
        except BaseException as exc:                 # noqa: BLE001 - sent to the parent
            try:
                data = pickle.dumps((False, exc, time.process_time() - c0), protocol=pickle.HIGHEST_PROTOCOL)
            except Exception:
                data = pickle.dumps((False, RuntimeError(traceback.format_exc()), time.process_time() - c0))
        _write(w, data)


def _write(fd: int, data: bytes) -> None:
    """One message: its length (8 bytes), then the bytes."""
    view = memoryview(len(data).to_bytes(8, "little") + data)
    while view:
        view = view[os.write(fd, view):]


def _read(fd: int) -> bytes | None:
    """One message written by ``_write`` (None at end of file before a whole message)."""
    buf = bytearray()
    need = 8
    while len(buf) < need:
        chunk = os.read(fd, max(need - len(buf), 1 << 16))
        if not chunk:
            return None
        buf += chunk
        if need == 8 and len(buf) >= 8:
            need = 8 + int.from_bytes(buf[:8], "little")
    return bytes(buf[8:])


_WORKER: _Worker | None = None
_LOCK = threading.Lock()


def _ensure(context) -> None:
    """The worker of ``context`` in ``_WORKER``, forked now if there is none (``_LOCK`` held)."""
    global _WORKER
    _reap_done()
    if _WORKER is not None and _WORKER.context is not context:
        _WORKER.stop()
        _WORKER = None
    if _WORKER is None:
        _WORKER = _Worker(context)


def start(context) -> None:
    """Fork the worker of ``context`` now (when ``usable()``), so that the first ``pair`` call with
    it finds the worker ready (``prepared.prepare`` does this for the surface it caches)."""
    if usable() and _LOCK.acquire(blocking=False):
        try:
            _ensure(context)
        finally:
            _LOCK.release()


def pair(a, fn, args: tuple, context):
    """(a(), fn(context, *args)), fn run by the worker of ``context`` when ``usable()`` (see the
    module docstring); fn must be importable by name and args picklable."""
    global _WORKER, _CHILD_CPU_S
    if not usable() or not _LOCK.acquire(blocking=False):     # (another thread has the worker)
        return a(), fn(context, *args)
    try:
        job = pickle.dumps((fn, args), protocol=pickle.HIGHEST_PROTOCOL)
        _ensure(context)
        try:
            _write(_WORKER.w, job)
        except OSError:                               # it died since the last call: a new one
            _WORKER.stop(kill=True)
            _WORKER = _Worker(context)
            _write(_WORKER.w, job)
        try:
            res_a = a()
        except BaseException:
            _WORKER.stop(kill=True)
            _WORKER = None
            raise
        msg = _read(_WORKER.r)
        if msg is None:
            _WORKER.stop(kill=True)
            _WORKER = None
            raise RuntimeError("the planning worker process ended without a result (killed, or out of memory?); "
                               "run with HELMETCAM_PLAN_PROCESSES=1 to plan in one process")
        ok, value, cpu_s = pickle.loads(msg)
        _CHILD_CPU_S += cpu_s
        if not ok:
            raise value
        return res_a, value
    finally:
        _LOCK.release()


def _reaped(pid: int, block: bool = False) -> bool:
    """Whether the child pid has ended (reaped now, or by someone else)."""
    try:
        return bool(os.waitpid(pid, 0 if block else os.WNOHANG)[0])
    except ChildProcessError:
        return True


_UNREAPED: list[int] = []      # stopped workers that may still be exiting


def _reap_done() -> None:
    """Reap the stopped workers that have ended."""
    for old in list(_UNREAPED):
        if _reaped(old):
            _UNREAPED.remove(old)


@atexit.register
def _reap() -> None:
    global _WORKER
    if _WORKER is not None:
        _WORKER.stop()
        _WORKER = None
    for pid in _UNREAPED:
        _reaped(pid, block=True)
