"""End to end: `helmetcam run` on a small synthetic helmet writes the whole output contract."""

import csv
import json

import numpy as np
import pytest

from helmetcam.cli import main
from helmetcam.io import TOOLPATH_HEADER, load_scan, read_toolpath_csv, read_trajectory_csv

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory, repo_dir):
    # the bundled demo helmet (helmetcam synth m1 --seed 7), as `make demo` runs it
    scan = repo_dir / "samples" / "demo_helmet.ply"
    out = tmp_path_factory.mktemp("run") / "OUT"
    code = main(["run", str(scan), "-o", str(out), "--robot", "all", "--post", "all", "--cell",
                 str(repo_dir / "samples" / "cell.toml"), "--step-mm", "2", "--line-width-mm", "5", "-q", "--no-report"])
    assert code == 0
    return scan, out


def test_contract_files_exist_and_parse(finished_run):
    scan, out = finished_run
    for name in ("report.json", "cloud_repaired.ply", "hole_fill.ply", "surface.ply", "toolpath.csv",
                 "trajectory.csv"):
        assert (out / name).is_file(), name
    with (out / "toolpath.csv").open() as fh:
        assert next(csv.reader(fh)) == TOOLPATH_HEADER
    tp = read_toolpath_csv(out / "toolpath.csv")
    tr = read_trajectory_csv(out / "trajectory.csv")
    assert len(tp) == len(tr.t_s)
    np.testing.assert_array_equal(tp.pass_index, tr.pass_index)
    np.testing.assert_array_equal(tp.kind, tr.kind)
    assert np.all(np.diff(tr.t_s) >= 0)
    np.testing.assert_allclose(np.linalg.norm(tp.normals, axis=1), 1, atol=1e-6)


def test_report_has_the_contract_keys(finished_run):
    _, out = finished_run
    rep = json.loads((out / "report.json").read_text())
    for key in ("input", "units", "stages", "repair", "plan", "feasibility", "timing", "cell", "programs"):
        assert key in rep, key
    assert np.array(rep["cell"]["T_base_scan"]).shape == (4, 4)
    assert np.array(rep["cell"]["T_flange_tcp"]).shape == (4, 4)
    assert rep["cell"]["robot"] == "abb_irb2400"          # the first robot of --robot all (by name)
    assert set(rep["programs"]) >= {"kuka_krl", "abb_rapid", "ur_script"}
    # each brand planned on its own robot: OUT/robots/<robot>/trajectory.csv and report.json robots.<robot>
    own = {"abb_irb2400": "abb_rapid", "kuka_kr16_2": "kuka_krl", "ur10e": "ur_script"}
    assert set(rep["robots"]) == set(own)
    for robot, post in own.items():
        entry = rep["robots"][robot]
        assert entry["cell"]["robot"] == robot and entry["posts"] == [post] and entry["timing"]
        tr = read_trajectory_csv(out / entry["trajectory"])
        assert len(tr.t_s) == len(read_toolpath_csv(out / "toolpath.csv"))
    assert (out / "trajectory.csv").read_text() == (out / "robots" / "abb_irb2400" / "trajectory.csv").read_text()
    for name, entry in rep["programs"].items():
        for f in entry["files"]:
            assert (out / "programs" / name / f).is_file()


def test_outputs_are_in_the_scan_frame_in_mm(finished_run):
    scan, out = finished_run
    from helmetcam.synth import load_truth
    _, surf = load_truth(scan)
    rep = load_scan(out / "cloud_repaired.ply", units="mm").cloud.points_m
    assert np.percentile(surf.distance(rep), 99) < 0.2e-3
    tp = read_toolpath_csv(out / "toolpath.csv")
    contact = tp.positions_m[tp.kind == 0]
    assert np.percentile(surf.distance(contact), 99) < 0.1e-3


def test_failed_run_leaves_output_untouched(finished_run, tmp_path):
    scan, out = finished_run
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    code = main(["run", str(scan), "-o", str(out), "--robot", "no_such_robot", "-q", "--no-report"])
    assert code == 2
    code = main(["run", str(scan), "-o", str(out), "--robot", "abb_irb2400", "--step-mm", "-1", "-q"])
    assert code == 2
    after = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert before == after


def test_infeasible_run_writes_the_plan_and_its_failures(finished_run, tmp_path):
    # exit 3: the repair and the plan are written with the failing points in report.json; the
    # earlier run's programs and trajectory (of another path) are removed, nothing is left to run
    import shutil
    from helmetcam.preview.scene import load_output
    scan, out = finished_run
    out2 = tmp_path / "OUT"
    shutil.copytree(out, out2)
    assert (out2 / "programs").is_dir() and (out2 / "trajectory.csv").is_file()
    (out2 / "report.html").write_text("an earlier run's page")       # --no-report: it would go stale
    cell = tmp_path / "far.toml"
    cell.write_text('robot = "abb_irb2400"\n[placement]\nxyz_mm = [6000, 0, 600]\nrpy_deg = [0, 0, 0]\n')
    code = main(["run", str(scan), "-o", str(out2), "--cell", str(cell), "--post", "all", "-q", "--no-report"])
    assert code == 3
    assert not (out2 / "programs").exists() and not (out2 / "trajectory.csv").exists()
    assert not (out2 / "report.html").exists()
    rep = json.loads((out2 / "report.json").read_text())
    feas = rep["feasibility"]
    assert feas["feasible"] is False and feas["failures"] and "programs" not in rep
    tp = read_toolpath_csv(out2 / "toolpath.csv")
    assert all(0 <= f["row"] < len(tp) and f["pass"] == tp.pass_index[f["row"]] for f in feas["failures"])
    assert all("reach" in f["reason"] for f in feas["failures"])       # 6 m away: out of reach
    assert np.allclose(np.array(rep["cell"]["T_base_scan"])[:3, 3], [6.0, 0.0, 0.6])   # where they were found
    data = load_output(out2)
    assert data.failed_m is not None and len(data.failed_m) == len(feas["failures"])
    assert "infeasible" in data.missing["robot"]


def test_plan_into_a_run_folder_removes_the_robot_results_of_the_old_path(finished_run, tmp_path):
    # programs and a trajectory made for the earlier tool path must not sit beside a new one
    import shutil
    _, out = finished_run
    out2 = tmp_path / "OUT"
    shutil.copytree(out, out2)
    code = main(["plan", str(out2), "-o", str(out2), "--line-width-mm", "8", "-q"])      # the folder: its report is read
    assert code == 0
    assert not (out2 / "programs").exists() and not (out2 / "trajectory.csv").exists()
    rep = json.loads((out2 / "report.json").read_text())
    assert rep["plan"]["line_width_mm"] == 8 and not {"feasibility", "timing", "programs", "cell"} & set(rep)
    assert "repair" in rep                                               # the rest of the report stays


def test_force_programs_beside_the_plain_ones(finished_run, tmp_path):
    # `post --force-n` on a run of three robots: each brand's force programs for its own robot in
    # programs/<post>_force/, the plain ones untouched, report.json force
    import shutil
    _, out = finished_run
    out2 = tmp_path / "OUT"
    shutil.copytree(out, out2)
    plain = {p: p.read_text() for p in (out2 / "programs").rglob("*") if p.is_file()}
    assert main(["post", str(out2), "--post", "all", "--force-n", "30", "-q"]) == 0
    rep = json.loads((out2 / "report.json").read_text())
    assert rep["force"]["contact_force_n"] == 30 and rep["force"]["passes_under_force"] > 10
    for post, word in (("kuka_krl", "FTC_ON(30.0)"), ("abb_rapid", "FCPress1LStart"), ("ur_script", "force_mode(")):
        text = "".join(p.read_text() for p in (out2 / "programs" / f"{post}_force").iterdir())
        assert word in text
        assert rep["programs"][f"{post}_force"]["files"]
    assert {p: p.read_text() for p in plain} == plain


# ----------------------------------------------------------------------------- partial programs
@pytest.fixture(scope="module")
def partial_run(tmp_path_factory, repo_dir):
    """A hemisphere placed so far from the KUKA that its far flank is out of reach: a partial program."""
    from helmetcam.synth import SynthOptions, simulate, write_scan
    d = tmp_path_factory.mktemp("partial")
    scan = d / "hemi.ply"
    write_scan(simulate(SynthOptions(shape="hemisphere", seed=1, n_points=40_000)), scan)
    cell = d / "far.toml"
    cell.write_text((repo_dir / "samples" / "cell.toml").read_text()
                    + '\n[placement]\nxyz_mm = [1450, 0, 630]\nrpy_deg = [0, 0, 0]\n')
    out = d / "OUT"
    code = main(["run", str(scan), "-o", str(out), "--cell", str(cell), "--robot", "kuka_kr16_2", "--post", "kuka_krl",
                 "-q", "--no-report"])
    return scan, cell, out, code


def test_partial_program_leaves_out_the_unreachable_rows(partial_run, capsys):
    from helmetcam.robot.models import load_robot
    from postprocessors.base import job_from_output
    from postprocessors.registry import load
    from postprocessors.roundtrip import round_trip
    scan, cell, out, code = partial_run
    assert code == 0
    rep = json.loads((out / "report.json").read_text())
    ex = rep["excluded"]
    tp = read_toolpath_csv(out / "toolpath.csv")
    tr = read_trajectory_csv(out / "trajectory.csv")
    assert len(tp) == len(tr.t_s) and np.array_equal(tp.pass_index, tr.pass_index)
    with (out / "excluded.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == TOOLPATH_HEADER + ["reason"] and len(rows) - 1 == ex["rows"] > 0
    # programmed + left out = planned, at the planned share; the far flank (+x) is what went
    n_prog = int(tp.is_contact.sum())
    assert n_prog + ex["rows"] == rep["plan"]["contact_points"] == ex["contact_rows_planned"]
    assert ex["ground_share"] == pytest.approx(n_prog / rep["plan"]["contact_points"]) and ex["ground_share"] >= 0.9
    assert ex["per_reason"]["out of reach"] > 0 and sum(ex["per_reason"].values()) == ex["rows"]
    left = np.array([[float(v) for v in r[3:6]] for r in rows[1:]]) * 1e-3
    assert all(r[2] == "contact" and r[-1] for r in rows[1:])
    assert np.median(left[:, 0]) > np.median(tp.positions_m[tp.is_contact, 0]) + 0.05
    # no programmed contact point is a left-out one
    from scipy.spatial import cKDTree
    assert cKDTree(left).query(tp.positions_m[tp.is_contact])[0].min() > 1e-7
    # the written programs belong to the programmed rows: they pass the round trip against OUT's job
    from helmetcam.types import ProgramFiles
    entry = rep["programs"]["kuka_krl"]
    pf = ProgramFiles({n: (out / "programs" / "kuka_krl" / n).read_text() for n in entry["files"]}, "kuka_krl",
                      entry["main"])
    robot = load_robot("kuka_kr16_2")
    rt = round_trip(load("kuka_krl"), job_from_output(out, robot), pf, robot=robot, fk_all=True)
    assert rt.ok and rt.n_points == len(tp), rt.problems


def test_strict_and_min_coverage_make_the_partial_run_infeasible(partial_run, tmp_path, capsys):
    import shutil
    scan, cell, out, _ = partial_run
    out2 = tmp_path / "OUT"
    shutil.copytree(out, out2)
    common = ["run", str(scan), "-o", str(out2), "--cell", str(cell), "--robot", "kuka_kr16_2", "--post", "kuka_krl",
              "-q", "--no-report"]
    assert main(common + ["--strict"]) == 3
    assert not (out2 / "excluded.csv").exists() and not (out2 / "programs").exists()
    rep = json.loads((out2 / "report.json").read_text())
    assert rep["feasibility"]["feasible"] is False and "excluded" not in rep
    assert main(common + ["--min-coverage", "99.5"]) == 3
    err = capsys.readouterr().err
    assert "--min-coverage 99.5%" in err
    tp = read_toolpath_csv(out2 / "toolpath.csv")          # the planned path, failures on its rows
    fails = json.loads((out2 / "report.json").read_text())["feasibility"]["failures"]
    assert fails and all(f["pass"] == tp.pass_index[f["row"]] and "reach" in f["reason"] for f in fails)


def test_demo_run_leaves_nothing_out(finished_run):
    # the sample cell tilts the disc 5-15 deg (its edge on the path): every point of the demo helmet
    # is accessible, and every robot runs every planned row
    _, out = finished_run
    rep = json.loads((out / "report.json").read_text())
    assert rep["excluded"]["rows"] == 0 and rep["excluded"]["ground_share"] == 1.0
    assert rep["accessibility"]["rows"]["left_out"] == 0 and rep["accessibility"]["accessible_share"] == 1.0
    assert not (out / "excluded.csv").exists()
    for name, r in rep["robots"].items():
        assert r["feasibility"]["feasible"] and 5 - 1e-9 <= r["feasibility"]["tilt_deg"]["min"], name


def test_bench_real_measures_of_the_demo_run(finished_run):
    # what `helmetcam bench real` measures on a finished run: the programs grind the whole demo
    # helmet (main surface and all of it) and every program written reads back onto its robot's path
    from helmetcam.bench.real import measure
    _, out = finished_run
    m = measure(out)
    assert m["ground_main"] > 0.99 and m["ground_all"] > 0.99
    assert m["left_out_rows"] == {"accessibility": 0, "collision": 0, "short": 0, "reach": 0}
    assert set(m["round_trip"]) >= {"kuka_krl", "abb_rapid", "ur_script"}
    assert all(rt["ok"] and rt["pos_mm"] < 0.01 for rt in m["round_trip"].values()), m["round_trip"]


def test_run_writes_its_report_with_the_other_files(tmp_path):
    # the plots come from the background worker; the page and the PNGs arrive in OUT with the rest
    # (nothing of the staging folder is left or named), and the stage times say what the report cost
    from helmetcam.synth import SynthOptions, simulate, write_scan
    scan = tmp_path / "hemi.ply"
    write_scan(simulate(SynthOptions(shape="hemisphere", seed=1, n_points=40_000)), scan)
    out = tmp_path / "OUT"
    code = main(["run", str(scan), "-o", str(out), "--robot", "abb_irb2400", "--post", "abb_rapid", "-q"])
    assert code == 0
    for name in ("report.html", "report_step_linewidth.png", "report_joints.png", "report_removal.png",
                 "report_stages.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 1000, name
    page = (out / "report.html").read_text()
    assert f"helmetcam report: {out}" in page and ".tmp-" not in page
    assert 'href="programs/abb_rapid/' in page and 'href="trajectory.csv"' in page
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".OUT.tmp-")]
    stages = json.loads((out / "report.json").read_text())["stages"]
    assert "report.start" in stages and "report.submit" in stages
