"""``plan.forkjoin``: two pieces of work at once, one in a forked child; the planner's result
does not depend on it."""

from __future__ import annotations

import os

import numpy as np
import pytest

from helmetcam.plan import forkjoin, make_surface, plan
from helmetcam.plan.options import PlanOptions
from helmetcam.shapes import true_surface

needs_fork = pytest.mark.skipif(not forkjoin.usable(), reason="no os.fork or a single usable core here")


@needs_fork
def test_both_runs_the_second_in_a_child_and_returns_both_results():
    a, b = forkjoin.both(lambda: (os.getpid(), np.arange(3)), lambda: (os.getpid(), np.ones((1000, 3))))
    assert a[0] == os.getpid() and b[0] != os.getpid()
    assert np.array_equal(a[1], np.arange(3)) and np.array_equal(b[1], np.ones((1000, 3)))


@needs_fork
def test_an_error_in_the_child_is_raised_here():
    def bad():
        raise ValueError("no pass fits")
    with pytest.raises(ValueError, match="no pass fits"):
        forkjoin.both(lambda: 1, bad)


def test_one_process_when_asked(monkeypatch):
    monkeypatch.setenv("HELMETCAM_PLAN_PROCESSES", "1")
    assert not forkjoin.usable()
    assert forkjoin.both(os.getpid, os.getpid) == (os.getpid(), os.getpid())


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
def test_large_results_come_through_the_pipe_and_the_child_cpu_is_counted():
    before = forkjoin.child_cpu_s()

    def busy():
        x = np.random.default_rng(0).random((300_000, 3))
        for _ in range(20):
            x = np.sort(x, axis=0)
        return x
    a, b = forkjoin.both(lambda: 1, busy)
    assert a == 1 and b.shape == (300_000, 3) and b.nbytes > 1 << 16
    assert forkjoin.child_cpu_s() > before


@needs_fork
def test_the_child_is_stopped_when_this_side_fails():
    import time

    def bad():
        raise KeyError("broken here")
    t0 = time.perf_counter()
    with pytest.raises(KeyError):
        forkjoin.both(bad, lambda: time.sleep(30))
    assert time.perf_counter() - t0 < 10                       # not waiting for the child's 30 s


@needs_fork
def test_an_unpicklable_result_is_an_error_here():
    with pytest.raises(Exception):
        forkjoin.both(lambda: 1, lambda: (lambda: 0))
