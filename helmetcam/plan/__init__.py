"""Toolpath planning (paper section III): surface, pose, shards, equidistant passes, transitions.

Light package: the heavy work is imported inside the functions.

* ``make_surface(cloud, mesh, opts, progress) -> Surface``   (``helmetcam.plan.mesh``)
* ``plan(surface, opts, progress) -> PlanResult``              (``helmetcam.plan.planner``)
"""

from __future__ import annotations


def make_surface(cloud, mesh, opts, progress=None):
    """See ``helmetcam.plan.mesh.make_surface``.  Also prepares the surface-only part of planning
    (``helmetcam.plan.prepared``: pose, work-frame mesh, normals, closest-point index, the fill's
    sample grid for opts' line width, the planner's worker process), cached for ``plan`` on the
    returned Surface object."""
    from .mesh import make_surface as _make_surface
    from .prepared import prepare
    surface = _make_surface(cloud, mesh, opts, progress)
    prepare(surface, opts=opts)
    return surface


def plan(surface, opts, progress=None):
    """See ``helmetcam.plan.planner.plan``."""
    from .planner import plan as _plan
    return _plan(surface, opts, progress)


def __getattr__(name):
    if name == "PlanResult":
        from .planner import PlanResult
        return PlanResult
    raise AttributeError(name)
