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
a call with another context replaces it, ``stop()`` or ``stop_for(context)`` ends it (the cache
of prepared surfaces does when their Surface goes away).

It runs both here, one after the other, where forking is not safe or not useful: not Linux
(macOS's system libraries are not fork-safe; Windows has no fork), one usable core, inside a
worker already, ``HELMETCAM_PLAN_PROCESSES=1`` in the environment, or when the fork fails.  An
exception in the worker is raised again here (its traceback attached as a note) and the worker
stays.  Anything that stops a call here before the worker's answer is read (``a`` raising, an
interrupt while waiting) kills the worker, so that no answer is left in the pipe for the next
call; the next call forks a new one.  A process forked from this one (by its user) starts without
a worker of its own.  The worker ignores SIGINT (a terminal's Ctrl-C reaches the parent, which
stops it).  Its CPU time is added to ``child_cpu_s()``.
"""

from __future__ import annotations

import atexit
import gc
import os
import pickle
import signal
import sys
import threading
import time
import traceback

_IN_CHILD = False
_CHILD_CPU_S = 0.0
PIPE_BYTES = 1 << 20        # pipe capacity asked for (Linux's default cap for an unprivileged process)


def child_cpu_s() -> float:
    """CPU seconds the workers of ``pair`` have used on its jobs so far (a running total)."""
    return _CHILD_CPU_S


def usable() -> bool:
    """Whether ``pair`` will use a worker process."""
    if (not sys.platform.startswith("linux") or not hasattr(os, "fork") or _IN_CHILD
            or os.environ.get("HELMETCAM_PLAN_PROCESSES", "") == "1"):
        return False
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return cores >= 2


class _Worker:
    """A forked process that runs jobs (fn, args) on ``context`` until its job pipe closes.
    Raises OSError (nothing left open) when the pipes or the fork fail."""

    def __init__(self, context):
        self.context = context
        r_job, w_job = os.pipe()
        try:
            r_res, w_res = os.pipe()
        except OSError:
            _close(r_job, w_job)
            raise
        for fd in (r_job, r_res):
            _widen(fd)
        try:
            pid = os.fork()
        except OSError:
            _close(r_job, w_job, r_res, w_res)
            raise
        if pid == 0:                                  # the worker: serve, then leave at once
            global _IN_CHILD
            _IN_CHILD = True
            code = 0
            try:
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                _close(w_job, r_res)
                _serve(context, r_job, w_res)
            except BaseException:                     # noqa: BLE001 - nothing may escape the worker
                code = 1
            finally:
                os._exit(code)
        _close(r_job, w_res)
        self.pid, self.w, self.r = pid, w_job, r_res

    def stop(self, kill: bool = False) -> None:
        """Close its pipes (an idle worker then leaves), killed first with ``kill``; reaped later."""
        if kill:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        _close(self.w, self.r)
        _UNREAPED.append(self.pid)


def _widen(fd: int) -> None:
    """Give the pipe of fd room for a whole answer (``PIPE_BYTES``, Linux; else as it is): the
    writer then puts it in at once and the reader wakes once, not once per 64 kB."""
    try:
        import fcntl
        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_BYTES)
    except (OSError, ImportError, ValueError):
        pass


def _close(*fds: int) -> None:
    for fd in fds:
        try:
            os.close(fd)
        except OSError:
            pass


def _serve(context, r: int, w: int) -> None:
    """The worker's loop: read a job, run it, send (ok, value or exception, CPU seconds)."""
    while True:
        job = _read(r)
        if job is None:                               # the parent closed the pipe
            return
        c0 = time.process_time()
        gc.disable()                                  # (as ``planner.plan`` does for its part)
        try:
            fn, args = pickle.loads(job)
            data = pickle.dumps((True, fn(context, *args), time.process_time() - c0),
                                protocol=pickle.HIGHEST_PROTOCOL)
        except BaseException as exc:                 # noqa: BLE001 - sent to the parent
            text = traceback.format_exc()
            try:
                exc.add_note("in the planning worker process:\n" + text)
                data = pickle.dumps((False, exc, time.process_time() - c0), protocol=pickle.HIGHEST_PROTOCOL)
            except Exception:
                data = pickle.dumps((False, RuntimeError(text), time.process_time() - c0))
        _write(w, data)
        gc.enable()


def _write(fd: int, data: bytes) -> None:
    """One message: its length (8 bytes), then the bytes."""
    view = memoryview(len(data).to_bytes(8, "little") + data)
    while view:
        view = view[os.write(fd, view):]


def _read(fd: int) -> bytes | None:
    """One message written by ``_write`` (None at end of file before a whole message); reads no
    byte past it."""
    buf = bytearray()
    need = 8
    while len(buf) < need:
        chunk = os.read(fd, need - len(buf))
        if not chunk:
            return None
        buf += chunk
        if need == 8 and len(buf) == 8:
            need = 8 + int.from_bytes(buf, "little")
    return bytes(buf[8:])


_WORKER: _Worker | None = None
_LOCK = threading.Lock()
_UNREAPED: list[int] = []      # stopped workers that may still be exiting


def _ensure(context) -> bool:
    """The worker of ``context`` in ``_WORKER``, forked now if there is none (``_LOCK`` held);
    False when it cannot be forked."""
    global _WORKER
    _reap_done()
    if _WORKER is not None and _WORKER.context is not context:
        _WORKER.stop()
        _WORKER = None
    if _WORKER is None:
        try:
            _WORKER = _Worker(context)
        except OSError:                               # (no processes or descriptors left)
            return False
    return True


def start(context) -> None:
    """Fork the worker of ``context`` now (when ``usable()``), so that the first ``pair`` call with
    it finds the worker ready (``prepared.prepare`` does this for the surface it caches)."""
    if usable() and _LOCK.acquire(blocking=False):
        try:
            _ensure(context)
        finally:
            _LOCK.release()


def stop() -> None:
    """End the worker, if any (an idle one leaves at once)."""
    global _WORKER
    with _LOCK:
        if _WORKER is not None:
            _WORKER.stop()
            _WORKER = None


def stop_for(context_id: int) -> None:
    """End the worker if it holds the context with this ``id`` (its owner is gone)."""
    global _WORKER
    if _LOCK.acquire(blocking=False):
        try:
            if _WORKER is not None and id(_WORKER.context) == context_id:
                _WORKER.stop()
                _WORKER = None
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
        if not _ensure(context):
            return a(), fn(context, *args)
        try:
            _write(_WORKER.w, job)
        except OSError:                               # it died since the last call: a new one
            _WORKER.stop(kill=True)
            _WORKER = None
            if not _ensure(context):
                return a(), fn(context, *args)
            _write(_WORKER.w, job)
        msg = None
        try:
            res_a = a()
            msg = _read(_WORKER.r)
        finally:
            if msg is None:                           # a raised, an interrupt, or the worker died:
                _WORKER.stop(kill=True)               # no answer may stay in the pipe
                _WORKER = None
        if msg is None:
            raise RuntimeError("the planning worker process ended without a result (killed, or out of memory?); "
                               "run with HELMETCAM_PLAN_PROCESSES=1 to plan in one process")
        try:
            ok, value, cpu_s = pickle.loads(msg)
        except Exception as exc:
            raise RuntimeError(f"the planning worker's answer could not be read ({exc}); "
                               "run with HELMETCAM_PLAN_PROCESSES=1 to see its error here") from exc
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


def _reap_done() -> None:
    """Reap the stopped workers that have ended."""
    for old in list(_UNREAPED):
        if _reaped(old):
            _UNREAPED.remove(old)


def _forget_in_child() -> None:
    """In a process forked from this one: no worker (its pipes belong to the parent's), a fresh lock."""
    global _WORKER, _LOCK, _UNREAPED
    if _WORKER is not None:
        _close(_WORKER.w, _WORKER.r)
    _WORKER, _LOCK, _UNREAPED = None, threading.Lock(), []


if hasattr(os, "register_at_fork"):                  # (Unix only; elsewhere nothing forks)
    os.register_at_fork(after_in_child=_forget_in_child)


@atexit.register
def _reap() -> None:
    global _WORKER
    if _WORKER is not None:
        _WORKER.stop(kill=True)
        _WORKER = None
    for pid in _UNREAPED:
        _reaped(pid, block=True)
