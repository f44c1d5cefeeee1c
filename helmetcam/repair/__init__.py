"""Scan repair (paper section II): segmentation, marker removal, smoothing, B-spline hole repair.

``repair(cloud, opts, progress) -> RepairResult`` is the stage the pipeline calls.  This module
stays light: the implementation (``helmetcam.repair.core``, which imports scipy) is imported
inside the function.

Modules: ``graph`` (the one shared KD-tree and k-nearest-neighbour graph), ``segment`` (voxel
down-sampling, support plane, Euclidean clustering), ``boundary`` (normals, maximum-angle
boundary test, boundary sets), ``markers`` (dynamic-radius marker removal, eq. 1), ``smooth``
(Gaussian filter and MLS on the boundary zone), ``holes`` (B-spline patches, eqs. 2-7, and the
density sync of II-E), ``core`` (the stage order), ``result`` (``RepairResult``).
"""

from __future__ import annotations

from .options import RepairOptions
from .result import REMOVED_KINDS, RepairResult

__all__ = ["repair", "RepairOptions", "RepairResult", "REMOVED_KINDS"]


def repair(cloud, opts: RepairOptions | None = None, progress=None) -> RepairResult:
    """Repair a raw scan.  cloud: ``Cloud`` (metres, scan frame).  See ``helmetcam.repair.core``."""
    from .core import repair as _repair
    return _repair(cloud, opts, progress)
