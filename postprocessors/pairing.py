"""Which post-processor writes for which robot, and the checks made before any long work.

A post-processor writes only for a robot of its controller family (``PostProcessor.writes_for``);
``pair_posts`` turns ``--post`` (a name, a comma list, 'all', 'auto') and the robots of ``--robot``
into one list of posts per robot.  Force-controlled programs go to ``programs/<post>_force/``.
"""

from __future__ import annotations

from helmetcam.errors import InputError

BUILTIN_POSTS = ("kuka_krl", "abb_rapid", "ur_script")


def pair_posts(spec: str, robots: list, every_robot: bool = True) -> list[list[str]]:
    """The post-processors of each robot (``RobotModel``) from ``--post`` (name, comma list, 'all', 'auto').

    'auto': each robot's own brand (robot.toml ``default_post``); 'all': the built-in brands that
    write for each robot's controller; names: each post goes to the one robot of its controller
    family.  A post for no robot (another controller), a post matching several robots, or a robot
    left without a post (unless ``every_robot`` is False): InputError naming it.
    """
    from postprocessors.registry import available, load_class
    names = sorted(available())
    if spec == "auto":
        out = [[r.default_post] for r in robots]
        for r in robots:
            if r.default_post not in names:
                raise InputError(f"robot {r.name}: its default post-processor {r.default_post!r} is not installed; "
                                 f"give --post NAME (one of: {', '.join(names)})")
    elif spec == "all":
        builtin = [n for n in BUILTIN_POSTS if n in names] or names
        out = [[n for n in builtin if load_class(n).writes_for(r.controller)] for r in robots]
    else:
        wanted = [s.strip() for s in spec.split(",") if s.strip()]
        unknown = [w for w in wanted if w not in names]
        if unknown or not wanted:
            raise InputError(f"unknown post-processor {(unknown or [spec])[0]!r}; available: {', '.join(names)}")
        out = [[] for _ in robots]
        for w in wanted:
            cls = load_class(w)
            fits = [k for k, r in enumerate(robots) if cls.writes_for(r.controller)]
            if not fits:
                have = ", ".join(f"{r.name} ({r.controller})" for r in robots)
                raise InputError(f"post-processor {w} writes {cls.controller} programs, not for robot {have}; "
                                 f"use --post auto, or --robot with a robot of that family")
            if len(fits) > 1:
                raise InputError(f"post-processor {w} would write for robots "
                                 f"{', '.join(robots[k].name for k in fits)}; give one of them with --robot")
            out[fits[0]].append(w)
    for r, posts in zip(robots, out):
        if not posts and (every_robot or not any(out)):
            raise InputError(f"robot {r.name} ({r.controller}) gets no post-processor from --post {spec}; "
                             "add its brand to --post or leave the robot out of --robot")
    flat = [n for posts in out for n in posts]
    if len(set(flat)) != len(flat):
        raise InputError(f"--post {spec}: a post-processor would write for several robots; give one robot per brand")
    return out


def check_force_posts(names: list[str], force, robot: str) -> None:
    """InputError (exit 2) when force control is asked for and a post cannot write it with these
    process values (``PostProcessor.force_problem``: no force control, KUKA's routine names
    missing), before any long work."""
    if force is None or not force.active:
        return
    from postprocessors.registry import load_class
    for n in names:
        problem = load_class(n).force_problem(force)
        if problem:
            raise InputError(f"robot {robot}: {problem}")


def program_dir(name: str, job) -> str:
    """The folder under OUT/programs/ of post ``name``'s programs for ``job``: ``<post>_force`` for
    force-controlled ones, so that plain and force programs of one run sit side by side."""
    return f"{name}_force" if job.has_force else name


def force_summary(job) -> dict | None:
    """report.json ``force``: the process values and where the force acts (None without force)."""
    if not job.has_force:
        return None
    f = job.contact_force_n
    on = f > 0
    return dict(job.force.summary(), rows_under_force=int(on.sum()),
                passes_under_force=int(len(set(job.pass_index[on].tolist()))), max_force_n=float(f.max()))


def check_posts_for_robot(names: list[str], controller: str, robot: str) -> None:
    """InputError (exit 2) when one of the posts writes for another controller family than the robot's."""
    from postprocessors.registry import load_class
    for n in names:
        cls = load_class(n)
        if not cls.writes_for(controller):
            raise InputError(f"post-processor {n} writes {cls.controller} programs but robot {robot} has a "
                             f"{controller} controller; use --post auto, or a robot of that family (--robot)")
