"""Options of the scan repair stage (paper section II) and their command-line flags.

Light module: no heavy imports, so the CLI can build its parser quickly.
Lengths are millimetres at the command line and metres in ``RepairOptions``.
"""

from __future__ import annotations

from dataclasses import dataclass

MM = 1e-3


@dataclass(frozen=True)
class RepairOptions:
    """Scan repair settings (SI units)."""

    voxel_m: float = 0.0              # working resolution; 0: keep the scanner's points
    cluster_m: float = 1.5 * MM       # Euclidean clustering threshold (paper: 1.5 mm)
    boundary_radius_m: float = 3.0 * MM
    boundary_angle_deg: float = 90.0  # maximum-angle criterion threshold
    marker_k: float = 1.0             # scale k of the dynamic removal radius r_i = k * mean(n) / n_i
    max_hole_m: float = 30.0 * MM     # holes wider than this are reported and left open


def add_repair_arguments(p) -> None:
    d = RepairOptions()
    g = p.add_argument_group("repair")
    g.add_argument("--voxel-mm", type=float, default=d.voxel_m / MM, help="working resolution (0: none)")
    g.add_argument("--cluster-mm", type=float, default=d.cluster_m / MM, help="segmentation distance threshold")
    g.add_argument("--boundary-radius-mm", type=float, default=d.boundary_radius_m / MM,
                   help="boundary detection search radius")
    g.add_argument("--boundary-angle-deg", type=float, default=d.boundary_angle_deg,
                   help="maximum-angle criterion threshold")
    g.add_argument("--marker-k", type=float, default=d.marker_k, help="scale of the marker removal radius")
    g.add_argument("--max-hole-mm", type=float, default=d.max_hole_m / MM,
                   help="holes wider than this are reported and left open")


def repair_options(args) -> RepairOptions:
    return RepairOptions(voxel_m=args.voxel_mm * MM, cluster_m=args.cluster_mm * MM,
                         boundary_radius_m=args.boundary_radius_mm * MM,
                         boundary_angle_deg=args.boundary_angle_deg, marker_k=args.marker_k,
                         max_hole_m=args.max_hole_mm * MM)
