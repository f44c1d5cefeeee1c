"""The result of the repair stage: cleaned cloud, created points, removed points and a summary."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..types import Cloud

# Kinds of removed point (``RepairResult.removed_kind``).
CLUTTER = np.uint8(0)   # segmentation: support plane, bracket, table, isolated outliers
MARKER = np.uint8(1)    # marker damage around a hole (eq. 1 removal)
OTHER = np.uint8(2)     # outliers found later (off the fitted hole patch)
REMOVED_KINDS = ("clutter", "marker", "other")
_COLORS = np.array([[200, 30, 30], [255, 110, 90], [120, 0, 0]], np.uint8)


@dataclass(frozen=True, eq=False)
class RepairResult:
    """Output of ``helmetcam.repair.repair``.

    cloud:        the repaired cloud (metres, scan frame, unit normals): kept points, smoothed,
                  plus the hole-fill points.
    filled:       only the points created by hole repair (metres, normals).
    removed:      the input points removed (metres), for a red layer in the preview.
    removed_kind: (len(removed),) uint8: 0 clutter/segmentation, 1 marker damage, 2 other/outlier.
    summary:      JSON-able report section (units: lengths in mm, times in s).
    """

    cloud: Cloud
    filled: Cloud
    removed: Cloud
    removed_kind: np.ndarray
    summary: dict = field(default_factory=dict)

    def __post_init__(self):
        k = np.ascontiguousarray(self.removed_kind, np.uint8).reshape(-1)
        if len(k) != len(self.removed):
            raise ValueError(f"removed_kind: {len(k)} entries for {len(self.removed)} removed points")
        k.setflags(write=False)
        object.__setattr__(self, "removed_kind", k)

    def removed_colors(self) -> np.ndarray:
        """(N, 3) uint8 RGB per removed point: shades of red by kind."""
        return _COLORS[np.minimum(self.removed_kind, len(_COLORS) - 1)]
