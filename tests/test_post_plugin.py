"""Plugin discovery and the post-processing commands: the sample G-code plugin, broken and duplicate
plugins, `helmetcam post OUT` from a saved run, and bad input (exit code 2, nothing written)."""

from __future__ import annotations

import json
import textwrap
from importlib.metadata import EntryPoint

import numpy as np
import pytest

from helmetcam.errors import InputError
from postprocessors import registry
from postprocessors.examples import example_job


def _with_extra_entry_points(monkeypatch, *eps):
    real = registry._entry_points()
    monkeypatch.setattr(registry, "_entry_points", lambda: real + list(eps))


def test_sample_plugin_loads_through_discovery():
    names = registry.available()
    if "gcode" not in names:
        pytest.skip("the sample plugin is not installed; run `make setup` (pip install -e samples/plugin_gcode)")
    assert names["gcode"].value == "helmetcam_gcode:GcodePost"
    post = registry.load("gcode")
    job = example_job()
    pf = post.render(job)
    text = pf.files[pf.main]
    g1 = [ln for ln in text.splitlines() if ln.startswith("G1 ")]
    g0 = [ln for ln in text.splitlines() if ln.startswith("G0 ")]
    from postprocessors.motions import plan_motions
    plan = plan_motions(job)     # the configuration change of the example is a joint move (G0)
    assert text.startswith("%\nO0001") and "M30" in text
    assert len(g1) == int((~plan.joint).sum()) and len(g0) == int(plan.joint.sum()) and len(g1) + len(g0) == len(job)
    # positions in mm in the scan frame, tool axis a unit vector
    T = job.T_scan_tcp[1]
    vals = dict((w[0], float(w[1:])) for w in g1[0].split()[1:7])
    assert np.allclose([vals["X"], vals["Y"], vals["Z"]], T[:3, 3] * 1e3, atol=1e-4)
    assert np.allclose([vals["I"], vals["J"], vals["K"]], T[:3, 2], atol=1e-6)
    assert any(r["name"] == "gcode" and "helmetcam-gcode" in r["source"] for r in registry.describe_all())


def test_plugin_that_fails_to_load_is_named(monkeypatch):
    _with_extra_entry_points(monkeypatch, EntryPoint("broken", "helmetcam_no_such_module:Post", registry.GROUP))
    with pytest.raises(InputError, match=r"post-processor 'broken' .*failed to load.*ModuleNotFoundError"):
        registry.load("broken")
    with pytest.warns(registry.PluginWarning, match="broken"):
        rows = registry.describe_all()
    assert "kuka_krl" in {r["name"] for r in rows} and "broken" not in {r["name"] for r in rows}


def test_duplicate_name_warns_and_keeps_the_first(monkeypatch):
    _with_extra_entry_points(monkeypatch, EntryPoint("kuka_krl", "someone_else.krl:Post", registry.GROUP))
    with pytest.warns(registry.PluginWarning, match="registered twice"):
        eps = registry.available()
    assert eps["kuka_krl"].value == "postprocessors.kuka_krl:KukaKrlPost"


@pytest.fixture
def raising_plugin(tmp_path, monkeypatch):
    """A plugin 'bad' whose render raises half-way through (a plugin bug)."""
    (tmp_path / "bad_post_plugin.py").write_text(textwrap.dedent("""
        from postprocessors.kuka_krl import KukaKrlPost
        class BadPost(KukaKrlPost):
            name = "bad"
            def move(self, part, prep, m):
                if m.index == 3:
                    raise RuntimeError("boom at point 3")
                return super().move(part, prep, m)
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    _with_extra_entry_points(monkeypatch, EntryPoint("bad", "bad_post_plugin:BadPost", registry.GROUP))


@pytest.fixture
def saved_run(tmp_path):
    """An OUT folder as `helmetcam run` leaves it (toolpath.csv, trajectory.csv, report.json)."""
    from helmetcam.bench.post import synthetic_stages
    from helmetcam.io import json_text, toolpath_csv_text, trajectory_csv_text
    tp, traj, cell = synthetic_stages("kuka_kr16_2", n_points=300)
    out = tmp_path / "out"
    out.mkdir()
    (out / "toolpath.csv").write_text(toolpath_csv_text(tp))
    (out / "trajectory.csv").write_text(trajectory_csv_text(traj))
    (out / "report.json").write_text(json_text({"cell": cell}))
    return out, tp, traj, cell


def test_job_from_output_rebuilds_the_job(saved_run):
    from helmetcam.robot.models import load_robot
    from postprocessors.base import PostJob, job_from_output
    out, tp, traj, cell = saved_run
    robot = load_robot("kuka_kr16_2")
    job = job_from_output(out, robot)
    ref = PostJob.from_stages(tp, traj, cell, robot_model=robot)
    assert len(job) == len(ref)
    assert np.abs(job.T_base_tcp[:, :3, 3] - ref.T_base_tcp[:, :3, 3]).max() < 1e-8
    assert np.abs(job.T_base_tcp[:, :3, :3] - ref.T_base_tcp[:, :3, :3]).max() < 1e-7
    assert np.abs(job.q_rad - ref.q_rad).max() < 1e-8
    assert np.array_equal(job.config, ref.config)          # from the robot model's configuration bits
    # speed arriving at each point from segment length / duration (1 us time stamps in the CSV)
    assert np.allclose(job.tcp_speed_mps[1:], ref.tcp_speed_mps[1:], rtol=2e-3)
    assert np.allclose(job.T_flange_tcp, ref.T_flange_tcp) and job.tool_mass_kg == ref.tool_mass_kg


def test_post_command_writes_the_robots_brand(saved_run, capsys):
    from helmetcam.cli import main
    out = saved_run[0]
    assert main(["post", str(out), "--post", "all", "-q"]) == 0     # 'all': every brand for this (KUKA) robot
    assert any(f.suffix == ".src" for f in (out / "programs" / "kuka_krl").iterdir())
    assert not (out / "programs" / "abb_rapid").exists() and not (out / "programs" / "ur_script").exists()
    listing = json.loads((out / "report.json").read_text())["programs"]
    assert listing["kuka_krl"]["main"] == "helmet.src"
    before = sorted(str(p) for p in out.rglob("*"))
    capsys.readouterr()
    for other in ("abb_rapid", "ur_script", "kuka_krl,abb_rapid"):      # another controller: refused, nothing written
        assert main(["post", str(out), "--post", other, "-q"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "programs, not for robot kuka_kr16_2" in err
    assert sorted(str(p) for p in out.rglob("*")) == before


def test_raising_plugin_is_named_and_nothing_is_written(saved_run, raising_plugin, capsys):
    from helmetcam.cli import main
    out = saved_run[0]
    before = sorted(p.name for p in out.rglob("*"))
    rc = main(["post", str(out), "--post", "kuka_krl,bad", "-q"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "'bad'" in err and "boom at point 3" in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in out.rglob("*")) == before        # not even kuka_krl's files


def test_unknown_post_on_the_command_line(saved_run, capsys):
    from helmetcam.cli import main
    rc = main(["post", str(saved_run[0]), "--post", "fanuc", "-q"])
    err = capsys.readouterr().err
    assert rc == 2 and "unknown post-processor 'fanuc'" in err and "kuka_krl" in err


def test_plugin_without_a_required_hook_is_refused(tmp_path, monkeypatch):
    """The required hooks are abstract: a plugin class without ``move`` cannot start, and the error names it."""
    (tmp_path / "nomove_post_plugin.py").write_text(textwrap.dedent("""
        from postprocessors.base import PostProcessor
        class NoMovePost(PostProcessor):
            name = "nomove"
            def orientations(self, R):
                return R[:, :, 2]
            def files(self, part, prep, is_main):
                return {part.name + ".txt": "\\n".join(part.body)}
            def main_file(self, main):
                return main.name + ".txt"
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    _with_extra_entry_points(monkeypatch, EntryPoint("nomove", "nomove_post_plugin:NoMovePost", registry.GROUP))
    with pytest.raises(InputError, match=r"post-processor 'nomove' failed to start: TypeError: .*abstract.*move"):
        registry.load("nomove")
