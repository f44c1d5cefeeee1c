"""Options of the surface and planning stages (paper section III) and their command-line flags.

Light module: no heavy imports.  Millimetres at the command line, metres in ``PlanOptions``.
"""

from __future__ import annotations

from dataclasses import dataclass

MM = 1e-3


@dataclass(frozen=True)
class PlanOptions:
    """Planning settings (SI units)."""

    step_m: float = 2.0 * MM          # d: distance between consecutive contact points
    line_width_m: float = 5.0 * MM    # d_w: distance between neighbouring passes
    planner: str = "bspline"          # bspline (the paper's method, improved), section, geodesic
    shards: int = 4                   # 4 (E1 and E2 slice planes), 2, or 1 (none)
    lift_m: float = 5.0 * MM          # transition lift along Z
    feed_mps: float = 20.0 * MM       # grinding feed


def add_plan_arguments(p) -> None:
    d = PlanOptions()
    g = p.add_argument_group("plan")
    g.add_argument("--step-mm", type=float, default=d.step_m / MM, help="step between contact points")
    g.add_argument("--line-width-mm", type=float, default=d.line_width_m / MM, help="distance between passes")
    g.add_argument("--planner", choices=["bspline", "section", "geodesic"], default=d.planner)
    g.add_argument("--shards", type=int, choices=[1, 2, 4], default=d.shards)
    g.add_argument("--lift-mm", type=float, default=d.lift_m / MM, help="transition lift between passes")
    g.add_argument("--feed-mm-s", type=float, default=d.feed_mps / MM, help="grinding feed")


def plan_options(args) -> PlanOptions:
    return PlanOptions(step_m=args.step_mm * MM, line_width_m=args.line_width_mm * MM, planner=args.planner,
                       shards=args.shards, lift_m=args.lift_mm * MM, feed_mps=args.feed_mm_s * MM)
