"""Robot-cell options and their command-line flags (light module, no heavy imports)."""

from __future__ import annotations


def add_robot_arguments(p) -> None:
    g = p.add_argument_group("robot cell")
    g.add_argument("--robot", default=None,
                   help="robot model (see `helmetcam robots`); default: the cell file's robot, else kuka_kr16_2")
    g.add_argument("--cell", default=None, help="cell file (TOML): robot, tool, placement, feed (see samples/cell.toml)")


def cell_from_args(args):
    from .cell import load_cell
    return load_cell(getattr(args, "cell", None), robot=getattr(args, "robot", None), args=args)
