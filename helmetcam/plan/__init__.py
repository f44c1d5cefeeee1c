"""Toolpath planning (paper section III): surface, pose, shards, equidistant passes, transitions.

Light package: the heavy work is imported inside the functions.

* ``make_surface(cloud, mesh, opts, progress) -> Surface``          (``helmetcam.plan.mesh``)
* ``prepare_planner(surface, opts) -> PlanContext``, a context manager that owns the planner's
  state for the surface (pose, closest-point queries, sample grids, compiled kernels, worker
  process); ``ctx.plan(opts, progress) -> PlanResult``              (``helmetcam.plan.planner``)
* ``plan(surface, opts, progress) -> PlanResult``: one plan in a context of its own
"""

from __future__ import annotations


def make_surface(cloud, mesh, opts, progress=None):
    """See ``helmetcam.plan.mesh.make_surface``."""
    from .mesh import make_surface as make
    return make(cloud, mesh, opts, progress)


def prepare_planner(surface, opts=None, backend=None):
    """See ``helmetcam.plan.planner.prepare_planner``."""
    from .planner import prepare_planner as prepare
    return prepare(surface, opts, backend)


def plan(surface, opts, progress=None):
    """See ``helmetcam.plan.planner.plan``."""
    from .planner import plan as one_plan
    return one_plan(surface, opts, progress)


def __getattr__(name):
    if name in ("PlanResult", "PlanContext"):
        from . import planner
        return getattr(planner, name)
    raise AttributeError(name)
