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
