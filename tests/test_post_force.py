"""Force-controlled programs: force on and off around every pass, the right value, frame and axis.

Each brand renders the dome job of test_post_motions (on its own robot) with a contact force; the
program is read back and, for every pass, the force instructions are checked where they stand:
UR zero_ftsensor / force_mode_set_damping / force_mode (tool frame of the first contact point,
compliant along z only, the force in the wrench's z, type 2) before the first contact move and
end_force_mode after the last; ABB FCCalib before, FCPress1LStart to the first contact point with
\\Fz, FCPressL through the pass, FCPressEnd at the last point, FCDeact after; KUKA the cell's
routines (EXT) with the force in N.  Golden files fix the text; the CLI refuses bad input.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import pytest

from helmetcam.errors import InputError
from helmetcam.robot.force import ForceSpec, force_profile
from postprocessors.examples import example_job
from postprocessors.motions import plan_motions
from postprocessors.registry import available, load
from postprocessors.roundtrip import round_trip

from test_post import check_golden
from test_post_motions import CASES, flipped_job

GOLDEN = Path(__file__).parent / "golden" / "post_force"
SPEC = ForceSpec(force_n=30.0, ramp_m=0.004, speed_limit_mps=0.02, deviation_m=0.005, krl_on="FTC_ON",
                 krl_off="FTC_OFF")


def with_force(job, spec=SPEC):
    f = force_profile(job.T_scan_tcp[:, :3, 3], job.kind, job.pass_index, spec)
    return type(job)(**{**job.__dict__, "force": spec, "contact_force_n": f})


@functools.lru_cache(maxsize=None)
def rendered(post_name, robot_name):
    job, robot = flipped_job(robot_name, 600)
    job = with_force(job)
    post = load(post_name)
    pf = post.render(job)
    return post, job, robot, pf, post.read(dict(pf.files), pf.main)


def _passes(plan):
    """[(first motion, last motion)] of the contact runs (the passes under force)."""
    on = (plan.kind == 0) & ~plan.joint & (plan.row >= 0)
    out, i = [], 0
    while i < len(on):
        if on[i]:
            j = i
            while j + 1 < len(on) and on[j + 1] and plan.pass_index[j + 1] == plan.pass_index[i]:
                j += 1
            out.append((i, j))
            i = j + 1
        else:
            i += 1
    return out


@pytest.mark.parametrize("post_name,robot_name", CASES, ids=[c[0] for c in CASES])
def test_force_on_and_off_around_every_pass(post_name, robot_name):
    post, job, robot, pf, parsed = rendered(post_name, robot_name)
    plan = plan_motions(job)
    runs = _passes(plan)
    assert len(runs) >= 3
    ev = parsed.events
    names_at = {}
    for e in ev:
        names_at.setdefault(e["at"], []).append(e)
    force_at = job.contact_force_n[np.maximum(plan.row, 0)]
    for a, b in runs:
        before = [e["name"] for e in names_at.get(a, [])]
        after = [e["name"] for e in names_at.get(b + 1, [])]
        if post_name == "ur_script":
            assert before[:3] == ["zero_ftsensor", "force_mode_set_damping", "force_mode"], before
            fm = names_at[a][2]
            assert fm["type"] == 2 and fm["selection"].tolist() == [0, 0, 1, 0, 0, 0]
            assert fm["wrench"][[0, 1, 3, 4, 5]].tolist() == [0] * 5
            assert fm["force_n"] == pytest.approx(force_at[a], abs=0.01) and fm["force_n"] > 0
            # the task frame is the first contact point's tool frame: its z is the tool axis into the part
            assert np.allclose(fm["frame"][:3, 3], plan.T_base_tcp[a, :3, 3], atol=1e-6)
            assert np.allclose(fm["frame"][:3, :3], plan.T_base_tcp[a, :3, :3], atol=1e-6)
            lim = fm["limits"]
            assert lim[2] == pytest.approx(SPEC.speed_limit_mps) and lim[0] == lim[1] == pytest.approx(SPEC.deviation_m)
            assert "end_force_mode" in after
            inside = [e for k in range(a + 1, b + 1) for e in names_at.get(k, [])]
            assert all(e["name"] == "force_mode" for e in inside)          # only refreshes (ramp, turning axis)
            for e in inside:
                assert e["force_n"] == pytest.approx(force_at[e["at"]], abs=0.01)
                assert np.allclose(e["frame"][:3, 2], plan.T_base_tcp[e["at"], :3, 2], atol=1e-6)
        elif post_name == "abb_rapid":
            assert "FCCalib" in before and before[-1] == "FCPress1LStart"
            assert names_at[a][-1]["force_n"] == pytest.approx(force_at[a], abs=0.05)
            assert "\\ForceChange:=" in names_at[a][-1]["options"]
            for k in range(a + 1, b):
                e = names_at[k]
                assert [x["name"] for x in e] == ["FCPressL"] and e[0]["force_n"] == pytest.approx(force_at[k], abs=0.05)
            assert [x["name"] for x in names_at[b]] == (["FCPressEnd"] if b > a else ["FCPress1LStart"])
            assert "FCDeact" in after
        else:
            assert [(e["name"], e["force_n"]) for e in names_at[a]] == [("FTC_ON", 30.0)]
            assert [e["name"] for e in names_at[b + 1]][:1] == ["FTC_OFF"]
            assert not any(names_at.get(k) for k in range(a + 1, b + 1))
    # nothing under force off the passes: every event sits at a pass start, inside or right after one
    allowed = {k for a, b in runs for k in range(a, b + 2)}
    assert {e["at"] for e in ev} <= allowed
    rt = round_trip(post, job, pf, robot=robot, fk_all=True)
    assert rt.ok, rt.problems


def test_kuka_routines_are_declared_ext():
    post, job, robot, pf, parsed = rendered("kuka_krl", "kuka_kr16_2")
    for f, text in pf.files.items():
        if f.endswith(".src") and "FTC_ON(" in text:
            dat = pf.files[f[:-4] + ".dat"]
            assert "EXT FTC_ON (REAL :IN )" in dat and "EXT FTC_OFF ( )" in dat


def test_profile_ramps_and_is_zero_off_the_passes():
    job, _ = flipped_job("abb_irb2400", 600)
    f = with_force(job).contact_force_n
    assert (f[job.kind == 1] == 0).all() and (f[job.kind == 0] > 0).all() and f.max() == 30.0
    starts = np.flatnonzero((job.kind == 0) & (np.r_[1, job.kind[:-1]] == 1))
    assert (f[starts] < 30.0).all()


@pytest.mark.parametrize("name", ("kuka_krl", "abb_rapid", "ur_script"))
def test_golden_force_files(name):
    post = load(name)
    job = with_force(example_job(), ForceSpec(25.0, 0.005, 0.02, 0.004, "FTC_ON", "FTC_OFF"))
    check_golden(GOLDEN / name, post.render(job))


def test_post_without_force_support_refuses():
    from postprocessors.base import PostProcessor
    job = with_force(example_job())
    names = [n for n in available() if not getattr(load(n), "supports_force", False)]
    assert "gcode" in names or "gcode" not in available()      # the sample plugin declares it cannot
    for n in names:
        with pytest.raises(InputError, match="cannot write force-controlled programs"):
            load(n).render(job)
    assert PostProcessor.supports_force is False
    with pytest.raises(InputError, match=r"\[force\] krl_on"):
        load("kuka_krl").render(with_force(example_job(), ForceSpec(25.0)))


# ----------------------------------------------------------------------------- command line
@pytest.fixture
def saved_run(tmp_path):
    from helmetcam.bench.post import synthetic_stages
    from helmetcam.io import json_text, toolpath_csv_text, trajectory_csv_text
    tp, traj, cell = synthetic_stages("kuka_kr16_2", n_points=300)
    cell = dict(cell, force=ForceSpec(krl_on="FTC_ON", krl_off="FTC_OFF").summary())
    out = tmp_path / "out"
    out.mkdir()
    (out / "toolpath.csv").write_text(toolpath_csv_text(tp))
    (out / "trajectory.csv").write_text(trajectory_csv_text(traj))
    (out / "report.json").write_text(json_text({"cell": cell}))
    return out


def test_post_force_writes_a_force_folder(saved_run):
    from helmetcam.cli import main
    assert main(["post", str(saved_run), "--post", "kuka_krl", "-q"]) == 0
    assert main(["post", str(saved_run), "--post", "kuka_krl", "--force-n", "40", "-q"]) == 0
    plain = "".join(p.read_text() for p in (saved_run / "programs" / "kuka_krl").iterdir())
    force = "".join(p.read_text() for p in (saved_run / "programs" / "kuka_krl_force").iterdir())
    assert "FTC_ON" not in plain and "FTC_ON(40.0)" in force
    rep = json.loads((saved_run / "report.json").read_text())
    assert rep["force"]["contact_force_n"] == 40 and rep["force"]["rows_under_force"] > 0
    assert "kuka_krl_force" in rep["programs"]


@pytest.mark.parametrize("args,message", [
    (["--force-n", "0"], "must be > 0"),
    (["--force-n", "-5"], "must be > 0"),
    (["--force-n", "1000"], "exceeds what robot kuka_kr16_2 carries"),
    (["--force-n", "30", "--post", "gcode"], "cannot write force-controlled programs"),
])
def test_bad_force_input_is_refused(saved_run, capsys, args, message):
    from helmetcam.cli import main
    if "gcode" in args and "gcode" not in available():
        pytest.skip("the sample plugin is not installed")
    before = sorted(str(p) for p in saved_run.rglob("*"))
    argv = ["post", str(saved_run), "-q"] + args
    if "--post" not in args:
        argv += ["--post", "kuka_krl"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err
    assert sorted(str(p) for p in saved_run.rglob("*")) == before


def test_kuka_force_without_routine_names_is_refused(saved_run, capsys):
    from helmetcam.cli import main
    rep = json.loads((saved_run / "report.json").read_text())
    rep["cell"]["force"] = ForceSpec().summary()
    (saved_run / "report.json").write_text(json.dumps(rep))
    assert main(["post", str(saved_run), "--post", "kuka_krl", "--force-n", "30", "-q"]) == 2
    assert "[force] krl_on" in capsys.readouterr().err


def test_ramp_longer_than_a_pass_is_refused_on_the_command_line(saved_run, capsys):
    from helmetcam.cli import main
    rep = json.loads((saved_run / "report.json").read_text())
    rep["cell"]["force"]["ramp_mm"] = 5000.0
    (saved_run / "report.json").write_text(json.dumps(rep))
    before = sorted(str(p) for p in saved_run.rglob("*"))
    assert main(["post", str(saved_run), "--post", "kuka_krl", "--force-n", "30", "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "force_ramp_mm = 5000 is longer than pass" in err
    assert sorted(str(p) for p in saved_run.rglob("*")) == before


def test_describe_lists_the_force_capability():
    from postprocessors.registry import describe_all
    rows = {r["name"]: r for r in describe_all()}
    assert rows["ur_script"]["force"] and rows["abb_rapid"]["force"] and rows["kuka_krl"]["force"]
    assert not rows["ur_servoj"]["force"]
    if "gcode" in rows:
        assert not rows["gcode"]["force"]


def test_ramp_longer_than_a_pass_is_refused():
    from helmetcam.robot.force import check_ramp
    job, _ = flipped_job("abb_irb2400", 600)
    with pytest.raises(InputError, match="longer than pass"):
        check_ramp(ForceSpec(30.0, ramp_m=10.0), job.T_scan_tcp[:, :3, 3], job.kind, job.pass_index)


def test_cell_file_force_values(tmp_path):
    from helmetcam.robot.cell import load_cell
    p = tmp_path / "cell.toml"
    p.write_text('[process]\ncontact_force_n = 35\nforce_ramp_mm = 3\nforce_speed_mm_s = 15\n'
                 'force_deviation_mm = 4\n[force]\nkrl_on = "MY_ON"\nkrl_off = "MY_OFF"\n')
    cell = load_cell(p, robot="kuka_kr16_2")
    assert cell.force == ForceSpec(35.0, 0.003, 0.015, 0.004, "MY_ON", "MY_OFF")
    assert cell.summary()["force"]["contact_force_n"] == 35.0
    p.write_text("[process]\ncontact_force_n = 0\n")
    with pytest.raises(InputError, match="contact_force_n = 0 must be > 0"):
        load_cell(p, robot="kuka_kr16_2")
    p.write_text("[process]\ncontact_force_n = 500\n")
    with pytest.raises(InputError, match="exceeds what robot ur10e carries"):
        load_cell(p, robot="ur10e")
