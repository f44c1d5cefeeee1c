"""Options of the surface and planning stages (paper section III) and their command-line flags.

Light module: no heavy imports.  Millimetres at the command line, metres in ``PlanOptions``.
"""

from __future__ import annotations

from dataclasses import dataclass

MM = 1e-3

PLANNERS = ("bspline", "section", "geodesic")


@dataclass(frozen=True)
class PlanOptions:
    """Planning settings (SI units).

    step_m:         d_s, distance between consecutive contact points of a pass.
    line_width_m:   d_w, distance between neighbouring passes.
    planner:        bspline (the paper's method, improved), section or geodesic (baselines).
    shards:         4 (E1 and E2 slice planes), 2 (E1 only) or 1 (none; the seed on E1 is still
                    offset to both sides, so 1 and 2 give the same passes).
    lift_m:         transition lift p_A, p_B above the pass ends.
    lift_along:     "normal" (away from the surface, always clear of the part) or "z" (the paper's
                    +Z of the work frame).
    order:          "serpentine" (neighbouring passes alternate direction, short transitions) or
                    "oneway" (all passes with the same projected sign on Y, as in the paper).
    feed_mps:       grinding feed of the contact points.
    step_tolerance_m: the corrected step d'_s = L / round(L / d_s) (eq. 14) is used when it lies
                    within this of d_s; otherwise d_s itself with the remainder split at both ends.
    fill:           bspline planner: add fill passes over strips the offset passes left uncovered
                    (``helmetcam.plan.fill``; no reference pass, left out of the line-width measure).
    """

    step_m: float = 2.0 * MM
    line_width_m: float = 5.0 * MM
    planner: str = "bspline"
    shards: int = 4
    lift_m: float = 5.0 * MM
    lift_along: str = "normal"
    order: str = "serpentine"
    feed_mps: float = 20.0 * MM
    step_tolerance_m: float = 0.03 * MM
    fill: bool = True


def add_plan_arguments(p) -> None:
    d = PlanOptions()
    g = p.add_argument_group("plan")
    g.add_argument("--step-mm", type=float, default=d.step_m / MM, help="step between contact points")
    g.add_argument("--line-width-mm", type=float, default=d.line_width_m / MM, help="distance between passes")
    g.add_argument("--planner", choices=list(PLANNERS), default=d.planner)
    g.add_argument("--shards", type=int, choices=[1, 2, 4], default=d.shards)
    g.add_argument("--lift-mm", type=float, default=d.lift_m / MM, help="transition lift between passes")
    g.add_argument("--lift-along", choices=["normal", "z"], default=d.lift_along,
                   help="transition lift direction: surface normal (clear of the part), or +Z of the work "
                        "frame as in the paper (grazes steep or flared walls)")
    g.add_argument("--order", choices=["serpentine", "oneway"], default=d.order,
                   help="pass direction: alternate (serpentine) or all the same way (oneway)")
    g.add_argument("--no-fill", dest="fill", action="store_false",
                   help="no fill passes over strips the offset passes left uncovered (bspline planner)")
    g.add_argument("--feed-mm-s", type=float, default=d.feed_mps / MM, help="grinding feed")


def plan_options(args) -> PlanOptions:
    d = PlanOptions()
    return PlanOptions(step_m=args.step_mm * MM, line_width_m=args.line_width_mm * MM, planner=args.planner,
                       shards=args.shards, lift_m=args.lift_mm * MM,
                       lift_along=getattr(args, "lift_along", d.lift_along),
                       order=getattr(args, "order", d.order), feed_mps=args.feed_mm_s * MM,
                       fill=getattr(args, "fill", d.fill))
