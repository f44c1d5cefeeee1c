"""Run two independent pieces of planning at once: one in a forked child process, one here.

The planner's regions (shards) grow their passes independently, round after round, in Python and
numpy code that holds the GIL, so threads would not overlap them; a forked child does, and it
starts with everything the parent has (the mesh, its query structures, compiled kernels) at the
cost of a few milliseconds.  The child sends its result back pickled through a pipe.

``both(a, b)`` returns (a(), b()).  It runs them one after the other instead where forking is
not safe or not useful: not Linux (macOS's system libraries are not fork-safe; Windows has no
fork), one usable core, inside a forked child already, or ``HELMETCAM_PLAN_PROCESSES=1`` in the
environment.  An exception in the child is raised again here (with the child's traceback text in
the message when it cannot be pickled); when ``a`` raises here, the child is killed.  The
child's CPU time is added to ``child_cpu_s()`` (it is reaped later, so the kernel's accounting
of waited-for children would miss it).
"""

from __future__ import annotations

import atexit
import os
import pickle
import signal
import sys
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


def both(a, b):
    """(a(), b()), with b run in a forked child process when ``usable()``."""
    if not usable():
        return a(), b()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:                                      # the child: run b, send, leave at once
        global _IN_CHILD
        _IN_CHILD = True
        code = 0
        try:
            os.close(r)
            try:
                data = pickle.dumps((True, b(), time.process_time()), protocol=pickle.HIGHEST_PROTOCOL)
            except BaseException as exc:             # noqa: BLE001 - sent to the parent
                try:
                    data = pickle.dumps((False, exc, time.process_time()), protocol=pickle.HIGHEST_PROTOCOL)
                except Exception:
                    data = pickle.dumps((False, RuntimeError(traceback.format_exc()), time.process_time()))
            view = memoryview(len(data).to_bytes(8, "little") + data)
            while view:
                view = view[os.write(w, view):]
        except BaseException:                         # noqa: BLE001 - nothing may escape the child
            code = 1
        finally:
            os._exit(code)
    os.close(w)
    try:
        res_a = a()
    except BaseException:
        os.close(r)
        _kill(pid)
        raise
    ok, res_b = _collect(r, pid)
    if not ok:
        raise res_b
    return res_a, res_b


def _kill(pid: int) -> None:
    """Stop the child and reap it."""
    try:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    except (ProcessLookupError, ChildProcessError):
        pass


def _reaped(pid: int, block: bool = False) -> bool:
    """Whether the child pid has ended (reaped now, or by someone else)."""
    try:
        return bool(os.waitpid(pid, 0 if block else os.WNOHANG)[0])
    except ChildProcessError:
        return True


_UNREAPED: list[int] = []      # children that sent their result and may still be exiting


def _collect(r: int, pid: int):
    """Read the child's pickled (ok, value) from the pipe r (length first).  The child is reaped
    later: a large process takes milliseconds to exit, and its result is complete already."""
    global _CHILD_CPU_S
    for old in list(_UNREAPED):
        if _reaped(old):
            _UNREAPED.remove(old)
    buf = bytearray()
    need = 8
    try:
        while len(buf) < need:
            chunk = os.read(r, max(need - len(buf), 1 << 16))
            if not chunk:
                break
            buf += chunk
            if need == 8 and len(buf) >= 8:
                need = 8 + int.from_bytes(buf[:8], "little")
    finally:
        os.close(r)
    if len(buf) < need or need == 8:
        _reaped(pid, block=True)
        return False, RuntimeError("the planning child process ended without a result (killed, or out of memory?); "
                                   "run with HELMETCAM_PLAN_PROCESSES=1 to plan in one process")
    if not _reaped(pid):
        _UNREAPED.append(pid)
    ok, value, cpu_s = pickle.loads(bytes(buf[8:]))
    _CHILD_CPU_S += cpu_s
    return ok, value


@atexit.register
def _reap() -> None:
    for pid in _UNREAPED:
        _reaped(pid, block=True)
