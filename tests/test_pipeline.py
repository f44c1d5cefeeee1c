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
    code = main(["run", str(scan), "-o", str(out), "--robot", "abb_irb2400", "--post", "all",
                 "--step-mm", "2", "--line-width-mm", "5", "-q", "--no-report"])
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
    assert rep["cell"]["robot"] == "abb_irb2400"
    assert set(rep["programs"]) >= {"kuka_krl", "abb_rapid", "ur_script"}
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
