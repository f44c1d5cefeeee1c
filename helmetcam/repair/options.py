"""Options of the scan repair stage (paper section II) and their command-line flags.

Light module: no heavy imports, so the CLI can build its parser quickly.
Lengths are millimetres at the command line and metres in ``RepairOptions``.
"""

from __future__ import annotations

from dataclasses import dataclass

MM = 1e-3


@dataclass(frozen=True)
class RepairOptions:
    """Scan repair settings (SI units).

    voxel_m:            working resolution of the voxel down-sampling (II-A); 0 keeps every point.
    cluster_m:          Euclidean clustering threshold (II-A, paper 1.5 mm); raised to
                        ``cluster_spacing_factor`` x the median point spacing for sparse scans.
    boundary_radius_m:  search radius of the maximum-angle boundary test (II-B, paper 3 mm).
    boundary_angle_deg: a point is on a boundary when its neighbours leave an angular gap larger
                        than this (maximum-angle criterion).
    marker_k_m:         scale k of the dynamic removal radius r_i = k * mean(n) / n_i (eq. 1).
    marker_min_m / marker_max_m: clamp of r_i (the raised sticker edge is ~1.5-2 mm wide).
    ring_m:             width of the ring of points around a hole used for the B-spline fit (II-D).
    max_hole_m:         holes wider than this are reported and left open.
    neighbours:         size k of the shared k-nearest-neighbour graph (on the working grid).
    grid_m:             working grid of the neighbour graph (voxel centroids); at least 2 spacings.
    remove_support_plane: drop a dominant plane that the part stands on (the table).
    remove_fixture_plates: also drop flat vertical plates standing on that table and touching
                        the part (fixture plates, ``segment.fixture_plates``).
    fill_reach_spacings: past the hole's mean boundary the patch is sampled over the region the
                        marker removal deleted: within this many median point spacings of a
                        removed point (II-E then keeps a sample only where no kept point is near).
    fill_loose_reach_spacings: the loose band: from ``fill_reach_spacings`` to this many spacings
                        of a removed point (the scanner's own gaps next to the removed region)
                        the patch is sampled too, but each sample must pass the loose surround
                        test (it is not known to be on the part).
    fill_max_voxel_spacings: the density-sync voxel (II-E) is at most this many median point
                        spacings s: its square lattice leaves empty circles of radius v / sqrt(2)
                        (1.41 s at 2), inside the 2 s the gap target allows (a ring's own
                        density, about 1 / sqrt(density) = 2.1 s for random sampling, is close).
    sparse_cluster_max: clusters of fewer grid points than this may be re-attached point by point
                        when they continue the part's surface (a sparsely scanned skirt).
    """

    voxel_m: float = 0.0
    cluster_m: float = 1.5 * MM
    cluster_spacing_factor: float = 2.5
    boundary_radius_m: float = 3.0 * MM
    boundary_angle_deg: float = 90.0
    marker_k_m: float = 2.0 * MM
    marker_min_m: float = 2.2 * MM
    marker_max_m: float = 4.0 * MM
    ring_m: float = 5.0 * MM
    max_hole_m: float = 30.0 * MM
    neighbours: int = 16
    grid_m: float = 1.0 * MM
    remove_support_plane: bool = True
    remove_fixture_plates: bool = True
    sparse_cluster_max: int = 30
    fill_reach_spacings: float = 1.5
    fill_max_voxel_spacings: float = 2.0
    fill_loose_reach_spacings: float = 2.0

    @property
    def marker_k(self) -> float:
        """Backward-compatible alias of ``marker_k_m``."""
        return self.marker_k_m


def add_repair_arguments(p) -> None:
    d = RepairOptions()
    g = p.add_argument_group("repair")
    g.add_argument("--voxel-mm", type=float, default=d.voxel_m / MM, help="working resolution (0: none)")
    g.add_argument("--cluster-mm", type=float, default=d.cluster_m / MM, help="segmentation distance threshold")
    g.add_argument("--boundary-radius-mm", type=float, default=d.boundary_radius_m / MM,
                   help="boundary detection search radius")
    g.add_argument("--boundary-angle-deg", type=float, default=d.boundary_angle_deg,
                   help="maximum-angle criterion threshold")
    g.add_argument("--marker-k", type=float, default=d.marker_k_m / MM,
                   help="scale k (mm) of the marker removal radius r_i = k * mean(n) / n_i")
    g.add_argument("--ring-mm", type=float, default=d.ring_m / MM,
                   help="width of the ring of points fitted around each hole")
    g.add_argument("--max-hole-mm", type=float, default=d.max_hole_m / MM,
                   help="holes wider than this are reported and left open")
    g.add_argument("--keep-support-plane", action="store_true",
                   help="do not drop the dominant plane (table) under the part")


def repair_options(args) -> RepairOptions:
    d = RepairOptions()
    return RepairOptions(voxel_m=args.voxel_mm * MM, cluster_m=args.cluster_mm * MM,
                         boundary_radius_m=args.boundary_radius_mm * MM,
                         boundary_angle_deg=args.boundary_angle_deg, marker_k_m=args.marker_k * MM,
                         ring_m=getattr(args, "ring_mm", d.ring_m / MM) * MM,
                         max_hole_m=args.max_hole_mm * MM,
                         remove_support_plane=not getattr(args, "keep_support_plane", False))
