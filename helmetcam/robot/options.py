"""Robot-cell options and their command-line flags (light module, no heavy imports)."""

from __future__ import annotations


def add_robot_arguments(p) -> None:
    g = p.add_argument_group("robot cell")
    g.add_argument("--robot", default=None,
                   help="robot model (see `helmetcam robots`), a comma list, or 'all' (every installed robot, "
                        "each planned on its own); default: the cell file's robot, else kuka_kr16_2")
    g.add_argument("--cell", default=None, help="cell file (TOML): robot, tool, placement, feed (see samples/cell.toml)")
    g.add_argument("--force-n", type=float, default=None,
                   help="contact force along the tool axis, N: force-controlled grinding (overrides the cell "
                        "file's [process] contact_force_n)")
    g.add_argument("--min-coverage", type=float, default=90.0,
                   help="percent of the planned contact points that must stay programmed when the robot leaves "
                        "out points it cannot run (listed in OUT/excluded.csv); below it: exit 3")
    g.add_argument("--strict", action="store_true",
                   help="leave nothing out: any point the robot cannot run fails the run (exit 3)")


def robot_names(spec: str | None) -> list[str] | None:
    """The robots of ``--robot``: None (the cell file's), a name, a comma list or 'all' (installed, by name)."""
    from ..errors import InputError
    if spec is None:
        return None
    if spec.strip() == "all":
        from .models import list_robots
        return [r["name"] for r in list_robots() if r.get("joints")]
    names = [s.strip() for s in spec.split(",") if s.strip()]
    if not names:
        raise InputError("--robot: give a robot name, a comma list or 'all' (see `helmetcam robots`)")
    if len(set(names)) != len(names):
        raise InputError(f"--robot {spec}: a robot is named twice; name each robot once")
    return names


def cells_from_args(args) -> list:
    """One Cell per robot of ``--robot`` (the cell file's values, each with its own robot)."""
    from .cell import load_cell
    names = robot_names(getattr(args, "robot", None))
    cell_path = getattr(args, "cell", None)
    if names is None:
        return [load_cell(cell_path, robot=None, args=args)]
    return [load_cell(cell_path, robot=n, args=args) for n in names]
