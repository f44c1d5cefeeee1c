"""helmetcam: CAM toolkit for robotic grinding of scanned free-form shells.

Scan -> repair -> surface -> toolpath -> joint trajectory -> robot programs, with a meshcat
preview.  ``import helmetcam`` is light: open3d, meshcat, pinocchio and matplotlib are imported
only by the stages that need them.
"""

__version__ = "0.1.0"

from .errors import HelmetcamError, InfeasibleError, InputError
from .types import Cloud, JointTrajectory, ProgramFiles, Surface, ToolPath

__all__ = ["HelmetcamError", "InfeasibleError", "InputError",
           "Cloud", "JointTrajectory", "ProgramFiles", "Surface", "ToolPath"]
