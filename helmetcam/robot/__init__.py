"""Robot cell stage: robot models, cell file, IK and feasibility on the whole path, TOPP-RA timing.

Light on import: the heavy parts (pinocchio, toppra, coal) load inside the functions.
``solve(toolpath, cell, progress) -> RobotResult`` is the stage entry point.
"""

from __future__ import annotations


def solve(toolpath, cell, progress=None, part=None):
    """Joint trajectory for a tool path in a cell; see ``helmetcam.robot.solver.solve``."""
    from .solver import solve as _solve
    return _solve(toolpath, cell, progress, part=part)


def __getattr__(name):
    if name in ("RobotResult",):
        from . import solver as _s
        return getattr(_s, name)
    if name in ("load_robot", "list_robots", "RobotModel"):
        from . import models
        return getattr(models, name)
    if name in ("load_cell", "Cell"):
        from . import cell
        return getattr(cell, name)
    raise AttributeError(name)
