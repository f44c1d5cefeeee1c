"""``plan.worker.PlanWorker``: two pieces of work at once, one in a forked worker process (a
``multiprocessing.Process`` with two pipes); the planner's result does not depend on it."""

from __future__ import annotations

import os
import pickle
import signal

import numpy as np
import pytest

from helmetcam.plan import make_surface, prepare_planner
from helmetcam.plan.options import PlanOptions
from helmetcam.plan.worker import PlanWorker, usable
from helmetcam.shapes import true_surface

needs_fork = pytest.mark.skipif(not usable(), reason="no fork or a single usable core here")


def _pid_and(context, x):
    return os.getpid(), context, x


def _fail(context, msg):
    raise ValueError(msg)


def _busy(context, n):
    x = np.random.default_rng(0).random((n, 3))
    for _ in range(20):
        x = np.sort(x, axis=0)
    return x


def _started(context):
    import time
    return time.perf_counter()


def _unpicklable(context):
    return lambda: 0


@pytest.fixture
def worker():
    w = PlanWorker(np.arange(5))                            # the worker has it without pickling
    yield w
    w.close()


@needs_fork
def test_the_job_runs_in_one_worker_forked_with_the_context(worker):
    assert worker.pid is not None and worker.pid != os.getpid()
    a, b = worker.pair(lambda: os.getpid(), _pid_and, (np.ones((1000, 3)),))
    assert a == os.getpid() and b[0] == worker.pid
    assert np.array_equal(b[1], np.arange(5)) and np.array_equal(b[2], np.ones((1000, 3)))
    assert worker.pair(lambda: 0, _pid_and, (1,))[1][0] == b[0]      # the same worker


@needs_fork
def test_an_error_in_the_worker_is_raised_here_and_the_worker_stays(worker):
    pid = worker.pid
    with pytest.raises(ValueError, match="no pass fits"):
        worker.pair(lambda: 1, _fail, ("no pass fits",))
    with pytest.raises((AttributeError, TypeError, pickle.PicklingError)):
        worker.pair(lambda: 1, _unpicklable, ())
    assert worker.pair(lambda: 1, _pid_and, (0,))[1][0] == pid


@needs_fork
def test_the_job_is_sent_before_the_local_part_runs(worker):
    # the worker starts while this thread holds the GIL for 60 ms (a job handed to a feeder
    # thread would wait for all of it: the switch interval is made longer than that here)
    import statistics
    import sys
    import time

    def hold_the_gil():
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < 0.06:
            pass
        return t0
    interval = sys.getswitchinterval()
    sys.setswitchinterval(0.1)
    try:
        starts = [worker.pair(hold_the_gil, _started, ()) for _ in range(5)]
    finally:
        sys.setswitchinterval(interval)
    assert statistics.median(b - a for a, b in starts) < 0.03


@needs_fork
def test_a_local_part_that_raises_leaves_the_worker_usable(worker):
    pid = worker.pid

    def boom():
        raise KeyError("here")
    with pytest.raises(KeyError):
        worker.pair(boom, _busy, (50_000,))
    a, b = worker.pair(lambda: 1, _pid_and, (7,))          # its answer, not the dropped one
    assert a == 1 and b[0] == pid and b[2] == 7


def test_one_process_when_asked(monkeypatch):
    monkeypatch.setenv("HELMETCAM_PLAN_PROCESSES", "1")
    assert not usable()
    w = PlanWorker("ctx")
    assert w.pid is None
    assert w.pair(os.getpid, _pid_and, (2,)) == (os.getpid(), (os.getpid(), "ctx", 2))


@needs_fork
def test_large_results_come_back_and_the_worker_cpu_is_counted(worker):
    a, b = worker.pair(lambda: 1, _busy, (300_000,))
    assert a == 1 and b.shape == (300_000, 3)
    assert worker.cpu_s > 0


@needs_fork
def test_a_worker_killed_during_a_job_is_an_error_here_and_then_jobs_run_here(worker):
    def kill_it():
        os.kill(worker.pid, signal.SIGKILL)
        return 1
    with pytest.raises(RuntimeError, match="HELMETCAM_PLAN_PROCESSES=1"):
        worker.pair(kill_it, _busy, (2_000_000,))
    assert worker.pair(lambda: 1, _pid_and, (0,))[1][0] == os.getpid()


@needs_fork
def test_close_ends_the_worker_process():
    w = PlanWorker(None)
    pid = w.pid
    w.close()
    assert w.pid is None
    with pytest.raises(ProcessLookupError):                 # ended and reaped
        os.kill(pid, 0)


@needs_fork
def test_two_workers_end_in_either_order():
    # a worker forked later holds no pipe of the earlier one, so closing the earlier one is quick
    import time
    w1 = PlanWorker(1)
    w2 = PlanWorker(2)
    t0 = time.perf_counter()
    w1.close()
    assert time.perf_counter() - t0 < 2.0
    assert w2.pair(lambda: 0, _pid_and, (0,))[1][1] == 2
    w2.close()


@needs_fork
@pytest.mark.parametrize("shards", [2, 4])
def test_plan_is_the_same_with_and_without_the_worker(monkeypatch, shards):
    V, F = true_surface("pasgt").mesh(80, 240)
    surf = make_surface(None, (V, F), PlanOptions(), None)
    # the same worker plans with two sets of options in turn (its state must not carry over)
    all_opts = [PlanOptions(shards=shards, line_width_m=6e-3), PlanOptions(shards=shards, line_width_m=9e-3)]
    with prepare_planner(surf, all_opts[0]) as ctx:
        assert ctx.worker.pid is not None
        forked = [ctx.plan(opts) for opts in all_opts + all_opts[:1]]
    assert forked[0].summary["planning_cpu_s"] > 0
    monkeypatch.setenv("HELMETCAM_PLAN_PROCESSES", "1")
    with prepare_planner(surf, all_opts[0]) as ctx:
        assert ctx.worker.pid is None
        for f, opts in zip(forked, all_opts + all_opts[:1]):
            serial = ctx.plan(opts)
            for name in ("positions_m", "normals", "feeds", "pass_index", "kind"):
                assert np.array_equal(getattr(f.toolpath, name), getattr(serial.toolpath, name)), name
            assert f.reference_pass == serial.reference_pass


@needs_fork
def test_a_planner_context_dropped_unclosed_ends_its_worker():
    import gc
    V, F = true_surface("hemisphere").mesh(40, 120)
    surf = make_surface(None, (V, F), PlanOptions(), None)
    ctx = prepare_planner(surf, PlanOptions(line_width_m=8e-3))
    pid = ctx.worker.pid
    assert pid is not None
    os.kill(pid, 0)                                         # alive
    del ctx
    gc.collect()
    with pytest.raises(ProcessLookupError):                 # ended and reaped
        os.kill(pid, 0)
