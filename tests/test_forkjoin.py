"""``plan.forkjoin``: two pieces of work at once, one in a worker process; the planner's result
does not depend on it."""

from __future__ import annotations

import os
import pickle

import numpy as np
import pytest

from helmetcam.plan import forkjoin, make_surface, plan
from helmetcam.plan.options import PlanOptions
from helmetcam.shapes import true_surface

needs_fork = pytest.mark.skipif(not forkjoin.usable(), reason="no os.fork or a single usable core here")


def _pid_and(context, x):
    return os.getpid(), context, x


def _fail(context, msg):
    raise ValueError(msg)


def _sleep(context, s):
    import time
    time.sleep(s)
    return s


def _busy(context, n):
    x = np.random.default_rng(0).random((n, 3))
    for _ in range(20):
        x = np.sort(x, axis=0)
    return x


def _unpicklable(context):
    return lambda: 0


@needs_fork
def test_pair_runs_the_job_in_a_worker_kept_for_its_context():
    ctx = np.arange(5)                                  # the worker has it without pickling
    a, b = forkjoin.pair(lambda: os.getpid(), _pid_and, (np.ones((1000, 3)),), ctx)
    assert a == os.getpid() and b[0] != os.getpid()
    assert np.array_equal(b[1], ctx) and np.array_equal(b[2], np.ones((1000, 3)))
    _, again = forkjoin.pair(lambda: 0, _pid_and, (1,), ctx)
    assert again[0] == b[0]                             # the same worker
    _, other = forkjoin.pair(lambda: 0, _pid_and, (1,), np.arange(5))
    assert other[0] != b[0]                             # another context: a new worker


@needs_fork
def test_an_error_in_the_worker_is_raised_here_and_the_worker_stays():
    ctx = object()
    _, first = forkjoin.pair(lambda: 1, _pid_and, (0,), ctx)
    with pytest.raises(ValueError, match="no pass fits"):
        forkjoin.pair(lambda: 1, _fail, ("no pass fits",), ctx)
    _, after = forkjoin.pair(lambda: 1, _pid_and, (0,), ctx)
    assert after[0] == first[0]


def test_one_process_when_asked(monkeypatch):
    monkeypatch.setenv("HELMETCAM_PLAN_PROCESSES", "1")
    assert not forkjoin.usable()
    a, b = forkjoin.pair(os.getpid, _pid_and, (2,), "ctx")
    assert a == os.getpid() and b == (os.getpid(), "ctx", 2)


@needs_fork
@pytest.mark.parametrize("shards", [2, 4])
def test_plan_is_the_same_with_and_without_the_worker(monkeypatch, shards):
    V, F = true_surface("pasgt").mesh(80, 240)
    surf = make_surface(None, (V, F), PlanOptions(), None)
    # the same worker plans with two sets of options in turn (its state must not carry over)
    all_opts = [PlanOptions(shards=shards, line_width_m=6e-3), PlanOptions(shards=shards, line_width_m=9e-3)]
    forked = [plan(surf, opts) for opts in all_opts + all_opts[:1]]
    assert forked[0].summary["planning_cpu_s"] > 0
    monkeypatch.setenv("HELMETCAM_PLAN_PROCESSES", "1")
    for f, opts in zip(forked, all_opts + all_opts[:1]):
        serial = plan(surf, opts)
        for name in ("positions_m", "normals", "feeds", "pass_index", "kind"):
            assert np.array_equal(getattr(f.toolpath, name), getattr(serial.toolpath, name)), name
        assert f.reference_pass == serial.reference_pass


@needs_fork
def test_large_results_come_through_the_pipe_and_the_worker_cpu_is_counted():
    before = forkjoin.child_cpu_s()
    a, b = forkjoin.pair(lambda: 1, _busy, (300_000,), object())
    assert a == 1 and b.shape == (300_000, 3) and b.nbytes > 1 << 16
    assert forkjoin.child_cpu_s() > before


@needs_fork
def test_the_pipes_have_room_for_a_whole_answer():
    """The worker's pipes are widened to ``PIPE_BYTES`` (where Linux lets this process), so an
    answer of a plan's size goes through in one write, not in 64 kB pieces."""
    fcntl = pytest.importorskip("fcntl")
    get = getattr(fcntl, "F_GETPIPE_SZ", 1032)
    with open("/proc/sys/fs/pipe-max-size") as f:
        cap = int(f.read())
    forkjoin.pair(lambda: 0, _pid_and, (1,), object())
    for fd in (forkjoin._WORKER.r, forkjoin._WORKER.w):
        assert fcntl.fcntl(fd, get) >= min(forkjoin.PIPE_BYTES, cap)


@needs_fork
def test_the_worker_is_stopped_when_this_side_fails_and_replaced_next_time():
    import time

    def bad():
        raise KeyError("broken here")
    ctx = object()
    t0 = time.perf_counter()
    with pytest.raises(KeyError):
        forkjoin.pair(bad, _sleep, (30,), ctx)
    assert time.perf_counter() - t0 < 10                       # not waiting for the worker's 30 s
    assert forkjoin.pair(lambda: 1, _sleep, (0,), ctx) == (1, 0)


@needs_fork
def test_a_worker_killed_between_calls_is_replaced():
    import signal
    ctx = object()
    _, (pid, _, _) = forkjoin.pair(lambda: 1, _pid_and, (0,), ctx)
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    _, (pid2, _, _) = forkjoin.pair(lambda: 1, _pid_and, (0,), ctx)
    assert pid2 != pid


@needs_fork
def test_a_worker_killed_during_a_job_is_an_error_here():
    import signal

    def kill_it():
        os.kill(forkjoin._WORKER.pid, signal.SIGKILL)
        return 1
    with pytest.raises(RuntimeError, match="HELMETCAM_PLAN_PROCESSES=1"):
        forkjoin.pair(kill_it, _sleep, (5,), object())


@needs_fork
def test_an_unpicklable_result_is_an_error_here_and_the_worker_stays():
    ctx = object()
    _, (pid, _, _) = forkjoin.pair(lambda: 1, _pid_and, (0,), ctx)
    with pytest.raises((AttributeError, TypeError, pickle.PicklingError), match="pickle") as err:
        forkjoin.pair(lambda: 1, _unpicklable, (), ctx)
    assert any("planning worker" in note for note in getattr(err.value, "__notes__", []))
    _, (pid2, _, x) = forkjoin.pair(lambda: 1, _pid_and, (7,), ctx)
    assert pid2 == pid and x == 7


@needs_fork
def test_an_interrupt_while_waiting_leaves_no_answer_behind(monkeypatch):
    """An exception here after the job went out (Ctrl-C while waiting for the worker) stops the
    worker: the next call must get its own answer, not the old one."""
    ctx = object()
    real_read = forkjoin._read
    calls = []

    def interrupted(fd):
        if not calls:
            calls.append(fd)
            raise KeyboardInterrupt
        return real_read(fd)
    monkeypatch.setattr(forkjoin, "_read", interrupted)
    with pytest.raises(KeyboardInterrupt):
        forkjoin.pair(lambda: 1, _pid_and, ("old",), ctx)
    assert forkjoin.pair(lambda: 1, _pid_and, ("new",), ctx)[1][2] == "new"
    assert forkjoin.pair(lambda: 1, _pid_and, ("newer",), ctx)[1][2] == "newer"


@needs_fork
def test_a_process_forked_from_here_gets_its_own_worker():
    ctx = object()
    _, (pid, _, _) = forkjoin.pair(lambda: 1, _pid_and, (0,), ctx)
    r, w = os.pipe()
    child = os.fork()
    if child == 0:                                           # (report through the pipe, then leave)
        code = 1
        try:
            _, (wpid, _, x) = forkjoin.pair(lambda: 1, _pid_and, ("child",), ctx)
            os.write(w, f"{wpid} {x}".encode())
            code = 0
        finally:
            os._exit(code)
    os.close(w)
    _, (pid_here, _, x_here) = forkjoin.pair(lambda: 1, _pid_and, ("parent",), ctx)
    answer = os.read(r, 100).decode().split()
    os.close(r)
    assert os.waitpid(child, 0)[1] == 0
    assert pid_here == pid and x_here == "parent"
    assert int(answer[0]) not in (pid, child) and answer[1] == "child"


@needs_fork
def test_a_failed_fork_plans_in_one_process_and_leaves_no_descriptor_open(monkeypatch):
    forkjoin.stop()

    def no_fork():
        raise BlockingIOError("fork: resource temporarily unavailable")
    monkeypatch.setattr(os, "fork", no_fork)
    before = len(os.listdir("/proc/self/fd"))
    forkjoin.start(object())                                 # quietly nothing
    a, b = forkjoin.pair(lambda: 1, _pid_and, (3,), object())
    assert a == 1 and b == (os.getpid(), b[1], 3)
    assert len(os.listdir("/proc/self/fd")) == before


def test_packed_passes_come_back_the_same():
    from helmetcam.plan.bspline import _packed, _unpacked
    from helmetcam.plan.passes import Pass
    rng = np.random.default_rng(2)
    passes = [Pass(rng.random((k, 3)), rng.random((k, 3)), region=k % 3, k=k, ref=k - 5, neighbours=(k, k + 1))
              for k in (2, 7, 1, 30)]
    back = _unpacked(_packed(passes))
    assert len(back) == len(passes) and _unpacked(_packed([])) == []
    for p, q in zip(passes, back):
        assert np.array_equal(p.points, q.points) and np.array_equal(p.normals, q.normals)
        assert (p.region, p.k, p.ref, p.neighbours) == (q.region, q.k, q.ref, q.neighbours)


@needs_fork
def test_make_surface_starts_the_worker_and_freeing_the_surface_ends_it():
    import gc
    V, F = true_surface("hemisphere").mesh(40, 120)
    surf = make_surface(None, (V, F), PlanOptions(), None)
    worker = forkjoin._WORKER
    assert worker is not None and forkjoin.usable()
    plan(surf, PlanOptions())
    assert forkjoin._WORKER is worker                        # the first plan used it
    del surf
    gc.collect()
    assert forkjoin._WORKER is None
    section = make_surface(None, (V, F), PlanOptions(planner="section"), None)
    assert forkjoin._WORKER is None                          # (a planner that needs none)
    del section
