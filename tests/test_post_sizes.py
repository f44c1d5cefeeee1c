"""Program sizes: every file within the robot file's limits (robots/<name>/robot.toml [program]).

A helmet-sized job (16,000 points, the size of the demo) is rendered for each brand on its own
robot; each file's lines and motion targets are counted and compared with the limits; the parts
together still hold every motion once, in order.
"""

from __future__ import annotations

import functools
import re

import numpy as np
import pytest

from helmetcam.errors import InputError
from postprocessors.motions import plan_motions
from postprocessors.registry import load

CASES = [("kuka_krl", "kuka_kr16_2"), ("abb_rapid", "abb_irb2400"), ("ur_script", "ur10e")]
MOTION = {"kuka_krl": r"^\s*(?:LIN|PTP) ", "abb_rapid": r"^\s*(?:MoveL|MoveAbsJ) ",
          "ur_script": r"^\s*(?:movel|movep|movej)\("}


@functools.lru_cache(maxsize=None)
def _big(post_name, robot_name, n_points=16_000):
    from helmetcam.bench.post import synthetic_job
    job = synthetic_job(robot_name, n_points=n_points)
    post = load(post_name)
    return post, job, post.render(job)


def test_robot_files_set_the_limits():
    from helmetcam.robot.models import load_robot
    for post_name, robot_name in CASES:
        limits = load_robot(robot_name).meta["program"]
        assert limits["max_targets_per_file"] >= 2 and limits["max_lines_per_file"] >= 2
        post, job, _ = _big(post_name, robot_name)
        assert job.program_limits == limits
        assert post.limits_for(job) == (limits["max_targets_per_file"], limits["max_lines_per_file"])


@pytest.mark.parametrize("post_name,robot_name", CASES, ids=[c[0] for c in CASES])
def test_files_within_the_robot_files_limits(post_name, robot_name):
    from helmetcam.robot.models import load_robot
    limits = load_robot(robot_name).meta["program"]
    post, job, pf = _big(post_name, robot_name)
    assert len(pf.files) > (2 if post_name == "kuka_krl" else 1)          # the path was split
    total = 0
    for name, text in pf.files.items():
        assert text.count("\n") <= limits["max_lines_per_file"], name
        n = len(re.findall(MOTION[post_name], text, re.M))
        assert n <= limits["max_targets_per_file"], name
        total += n
    plan = plan_motions(job)
    assert total == len(plan)
    parsed = post.read(dict(pf.files), pf.main)                        # all parts, in execution order
    lin = [m.T_base_tcp[:3, 3] for m in parsed.motions if m.kind == "linear"]
    assert np.allclose(lin, plan.T_base_tcp[~plan.joint, :3, 3], atol=1e-6)


def test_ur_default_limits_hold_for_a_demo_sized_job():
    """The demo's size (about 15,400 points) with the UR post's own defaults (no robot file limits)."""
    post, job, _ = _big("ur_script", "ur10e")
    from postprocessors.ur_script import UrScriptPost
    bare = UrScriptPost()
    pf = bare.render(type(job)(**{**job.__dict__, "program_limits": {}}))
    for text in pf.files.values():
        assert text.count("\n") <= UrScriptPost.max_lines_per_file
        assert len(re.findall(MOTION["ur_script"], text, re.M)) <= UrScriptPost.max_points_per_file
    # a later script first checks that the robot stands where the one before ended
    later = [t for f, t in pf.files.items() if f != pf.main]
    assert later and all("if point_dist(get_actual_tcp_pose(), p[" in t and "halt" in t for t in later)


def test_line_limit_lowers_the_targets_per_file():
    post, job, _ = _big("kuka_krl", "kuka_kr16_2", 3000)
    small = load("kuka_krl")
    small.max_lines_per_file = 300
    pf = small.render(job)
    assert max(t.count("\n") for t in pf.files.values()) <= 300
    assert len(pf.files) > 2 * (len(plan_motions(job)) // 300)


def test_bad_limit_in_the_robot_file_is_named():
    _, job, _ = _big("abb_rapid", "abb_irb2400", 3000)
    bad = type(job)(**{**job.__dict__, "program_limits": {"max_lines_per_file": 0}})
    with pytest.raises(InputError, match=r"\[program\] max_lines_per_file = 0"):
        load("abb_rapid").render(bad)


@pytest.mark.parametrize("post_name,robot_name", CASES[:2])
def test_counted_lines_are_the_rendered_lines(post_name, robot_name):
    """KRL and RAPID count their files' lines without rendering (one render instead of a retry per
    too-long try): for several target limits, with and without force control, the count is the
    longest rendered file, and a render equals the retry loop of rendering every try."""
    from test_post_force import with_force
    _, job, _ = _big(post_name, robot_name, 3000)
    for j in (job, with_force(job)):
        post = load(post_name)
        prep = post.prepare(j)
        for lim in (None, 2500, 600, 301, 97, 12, 2):
            pf, most = post._render(prep, lim)
            assert post._file_lines(prep, post.part_ranges(prep, lim), {}) == \
                (max(t.count("\n") for t in pf.files.values()), most)
        post.max_lines_per_file = 400
        lim, tries = post.limits_for(j)[0], 0
        while True:                                   # the tries, each rendered
            pf, most = post._render(prep, lim)
            longest, tries = max(t.count("\n") for t in pf.files.values()), tries + 1
            if longest <= 400:
                break
            lim = post._lower_limit(prep, lim, most, longest, 400)
        assert tries > 1 and post.render(j).files == pf.files
