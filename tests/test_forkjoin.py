"""``plan.forkjoin``: two pieces of work at once, one in a worker process; the planner's result
does not depend on it."""

from __future__ import annotations

import os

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
def test_plan_is_the_same_with_and_without_the_child(monkeypatch, shards):
    V, F = true_surface("pasgt").mesh(80, 240)
    surf = make_surface(None, (V, F), PlanOptions(), None)
    opts = PlanOptions(shards=shards, line_width_m=6e-3)
    forked = plan(surf, opts)
    monkeypatch.setenv("HELMETCAM_PLAN_PROCESSES", "1")
    serial = plan(surf, opts)
    for name in ("positions_m", "normals", "feeds", "pass_index", "kind"):
        assert np.array_equal(getattr(forked.toolpath, name), getattr(serial.toolpath, name)), name
    assert forked.reference_pass == serial.reference_pass


@needs_fork
def test_large_results_come_through_the_pipe_and_the_worker_cpu_is_counted():
    before = forkjoin.child_cpu_s()
    a, b = forkjoin.pair(lambda: 1, _busy, (300_000,), object())
    assert a == 1 and b.shape == (300_000, 3) and b.nbytes > 1 << 16
    assert forkjoin.child_cpu_s() > before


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
def test_an_unpicklable_result_is_an_error_here():
    with pytest.raises(Exception):
        forkjoin.pair(lambda: 1, _unpicklable, (), object())
