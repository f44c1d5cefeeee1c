"""``helmetcam batch``: job lists, bad input, and real batches on a LocalCluster of 2 processes
(3 scans one of them bad, a resume, a sweep of 3 line widths, a dying worker)."""

from __future__ import annotations

import csv
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from helmetcam.batch.jobs import build_jobs, sweep_values
from helmetcam.cli import main
from helmetcam.errors import InputError


def _rows(out: Path) -> dict[str, dict]:
    with (out / "batch.csv").open(newline="") as fh:
        return {r["job"]: r for r in csv.DictReader(fh)}


@pytest.fixture(scope="module")
def scans(tmp_path_factory) -> dict[str, Path]:
    """Two small hemisphere scans (40k points) and a file that is no scan."""
    d = tmp_path_factory.mktemp("scans")
    out = {}
    for name, seed in (("hemi_a", 1), ("hemi_b", 2)):
        p = d / f"{name}.ply"
        assert main(["synth", "hemisphere", "--points", "40000", "--seed", str(seed), "-o", str(p), "-q"]) == 0
        out[name] = p
    bad = d / "broken.ply"
    bad.write_text("ply\nthis is not a point cloud\n")
    out["broken"] = bad
    return out


@pytest.fixture(scope="module")
def cluster():
    """A LocalCluster of 2 worker processes, set up as `helmetcam batch` sets up its own."""
    from helmetcam.batch.execute import close_cluster, open_cluster
    client, cl = open_cluster(None, 2)
    yield client, cl
    close_cluster(client, cl)


# ----------------------------------------------------------------------------- job lists
def test_sweep_values():
    assert sweep_values("3:15:4", "line_width_mm") == [3, 7, 11, 15]
    assert sweep_values("1:2:0.5", "step_mm") == [1, 1.5, 2]
    assert sweep_values("1,2,3", "step_mm") == ["1", "2", "3"]
    assert sweep_values([5, 8], "line_width_mm") == [5, 8]
    for bad in ("", ",", "8:4:1", "3:15:0", "3:15:-1", "3:15", "a:b:c", "3::1"):
        with pytest.raises(InputError):
            sweep_values(bad, "line_width_mm")


def test_toml_job_file(tmp_path, scans):
    (tmp_path / "cells").mkdir()
    (tmp_path / "jobs.toml").write_text(f"""
[defaults]
robot = "abb_irb2400"
no_report = true

[sweep]
step_mm = [1.5, 2]

[[job]]
id = "first"
scan = "{scans['hemi_a']}"
line_width_mm = 6

[[job]]
scan = "{scans['hemi_b']}"
fill = false
""")
    jobs = build_jobs([str(tmp_path / "jobs.toml")], tmp_path / "out", [], {"feed_mm_s": 15.0})
    assert [j.id for j in jobs] == ["first_step_mm=1.5", "first_step_mm=2", "hemi_b_step_mm=1.5", "hemi_b_step_mm=2"]
    a, _, b, _ = jobs
    assert a.params["line_width_mm"] == 6 and a.params["step_mm"] == 1.5 and a.params["robot"] == "abb_irb2400"
    assert a.params["feed_mm_s"] == 15.0 and b.params["line_width_mm"] == 5.0    # the run's default
    assert "--no-fill" in b.argv and "--no-fill" not in a.argv and "--no-report" in a.argv
    assert a.swept == ("step_mm",) and a.out_dir == str((tmp_path / "out" / a.id).resolve())


def test_csv_job_file_and_globs(tmp_path, scans):
    (tmp_path / "jobs.csv").write_text(f"scan,id,line_width_mm,post\n{scans['hemi_a']},a,4,\n"
                                       f"{scans['hemi_b']},,7,abb_rapid\n")
    jobs = build_jobs([str(tmp_path / "jobs.csv")], tmp_path / "out")
    assert [(j.id, j.params["line_width_mm"], j.params["post"]) for j in jobs] == [
        ("a", 4.0, "auto"), ("hemi_b", 7.0, "abb_rapid")]
    globbed = build_jobs([str(scans["hemi_a"].parent / "hemi_*.ply")], tmp_path / "out", ["line_width_mm=5,8"])
    assert [j.id for j in globbed] == ["hemi_a_line_width_mm=5", "hemi_a_line_width_mm=8",
                                       "hemi_b_line_width_mm=5", "hemi_b_line_width_mm=8"]


def test_job_list_errors(tmp_path, scans):
    with pytest.raises(InputError, match="not a run option; did you mean 'line_width_mm'"):
        build_jobs([str(scans["hemi_a"])], tmp_path, ["line_widht_mm=3,4"])
    (tmp_path / "j.csv").write_text("path,line_width_mm\nx.ply,5\n")
    with pytest.raises(InputError, match="no 'scan' column"):
        build_jobs([str(tmp_path / "j.csv")], tmp_path)
    (tmp_path / "k.csv").write_text(f"scan,line_width_mm\n{scans['hemi_a']},wide\n")
    with pytest.raises(InputError, match="job hemi_a .*line-width-mm"):
        build_jobs([str(tmp_path / "k.csv")], tmp_path)
    (tmp_path / "d.csv").write_text(f"scan,id\n{scans['hemi_a']},x\n{scans['hemi_b']},x\n")
    with pytest.raises(InputError, match="used twice"):
        build_jobs([str(tmp_path / "d.csv")], tmp_path)


# ----------------------------------------------------------------------------- bad input: exit 2, nothing run
def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("helmetcam: error:") and "\n" not in err, err
    return err


def test_bad_input_exit_2(tmp_path, scans, capsys):
    out = tmp_path / "out"
    assert main(["batch", str(tmp_path / "nothing" / "*.ply"), "-o", str(out), "-q"]) == 2
    assert "no jobs" in _one_line_error(capsys)
    for sweep, words in (("line_width_mm=", "no values"), ("line_width_mm", "KEY=START:STOP:STEP"),
                         ("line_width_mm=15:3:1", "below START"), ("line_width_mm=3:15:0", "step must be > 0")):
        assert main(["batch", str(scans["hemi_a"]), "-o", str(out), "--sweep", sweep, "-q"]) == 2
        assert words in _one_line_error(capsys)
    for option, words in ((["--min-coverage", "0"], "--min-coverage 0: must be a percentage"),
                          (["--sweep", "step_mm=-1,2"], "job hemi_a_step_mm=-1: --step-mm -1: must be a positive length")):
        assert main(["batch", str(scans["hemi_a"]), "-o", str(out), *option, "-q"]) == 2
        assert words in _one_line_error(capsys)
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    assert main(["batch", str(scans["hemi_a"]), "-o", str(a_file), "-q"]) == 2
    assert "is not a folder" in _one_line_error(capsys)
    with socket.socket() as s:                       # a port where nothing listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["batch", str(scans["hemi_a"]), "-o", str(out), "--scheduler", f"tcp://127.0.0.1:{port}", "-q"]) == 2
    err = _one_line_error(capsys)
    assert f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port}" in err
    assert not out.exists()                          # nothing ran, nothing written


def test_help_names_the_job_keys(capsys):
    with pytest.raises(SystemExit) as e:
        main(["batch", "--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    assert "usage: helmetcam batch" in text and "--sweep" in text and "--line-width-mm" in text


def test_dask_is_imported_lazily():
    code = "import sys, helmetcam.cli as c; c.build_parser(); print([m for m in ('dask', 'distributed', 'tqdm') if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


# ----------------------------------------------------------------------------- real batches
@pytest.mark.slow
def test_three_scans_one_bad_then_resume(tmp_path, scans, capsys):
    out = tmp_path / "out"
    argv = ["batch", str(scans["hemi_a"]), str(scans["hemi_b"]), str(scans["broken"]), "-o", str(out),
            "--no-report", "--workers", "2", "-q"]
    assert main(argv) == 4                            # a local cluster of 2 processes, started here
    rows = _rows(out)
    assert [(r["job"], r["status"], r["exit_code"]) for r in rows.values()] == [
        ("hemi_a", "ok", "0"), ("hemi_b", "ok", "0"), ("broken", "failed", "2")]
    assert "broken.ply" in rows["broken"]["message"]
    assert not (out / "broken").exists()              # the failed run wrote nothing
    workers = {rows[j]["worker"] for j in ("hemi_a", "hemi_b")}
    assert all(w.split(":")[-1] != str(os.getpid()) for w in workers)   # ran in worker processes
    for job in ("hemi_a", "hemi_b"):
        d = out / job
        rep = json.loads((d / "report.json").read_text())
        assert rep["input"]["path"] == str(scans[job].resolve()) and rep["feasibility"]["feasible"]
        for f in ("cloud_repaired.ply", "surface.ply", "toolpath.csv", "trajectory.csv"):
            assert (d / f).is_file()
        assert (d / "programs" / "kuka_krl" / rep["programs"]["kuka_krl"]["main"]).is_file()
        r = rows[job]
        lw = rep["plan"]["line_width"]                 # the row carries the run's own measures
        assert float(r["line_width_mean_mm"]) == pytest.approx(lw["mean_mm"], rel=1e-5)
        assert float(r["line_width_max_dev_mm"]) == pytest.approx(lw["max_dev_mm"], rel=1e-5)
        assert abs(lw["mean_mm"] - 5.0) < 0.5             # (nearest near-parallel pass: shard seams count)
        assert float(r["step_max_dev_mm"]) < 0.2 and 0.9 < float(r["coverage"]) <= 1.0
        assert abs(float(r["cycle_time_s"]) - rep["timing"]["cycle_time_s"]) < 1e-3 * rep["timing"]["cycle_time_s"]
        assert float(r["time_robot_s"]) > 0 and float(r["time_total_s"]) >= float(r["time_robot_s"])
    page = (out / "batch.html").read_text()
    assert "broken" in page and "data:image/png;base64," in page
    stamps = {j: (out / j / "report.json").stat().st_mtime_ns for j in ("hemi_a", "hemi_b")}

    # resume: the two finished jobs are skipped, the bad one is tried again
    assert main(argv) == 4
    rows = _rows(out)
    assert [r["status"] for r in rows.values()] == ["skipped", "skipped", "failed"]
    assert {j: (out / j / "report.json").stat().st_mtime_ns for j in stamps} == stamps
    assert rows["hemi_a"]["cycle_time_s"] != ""       # a skipped job keeps its numbers
    # without the bad scan everything is complete: exit 0, no cluster needed
    assert main(argv[:3] + argv[4:]) == 0
    assert {j: (out / j / "report.json").stat().st_mtime_ns for j in stamps} == stamps
    capsys.readouterr()


@pytest.mark.slow
def test_sweep_of_three_line_widths_and_force(tmp_path, scans, cluster):
    client, cl = cluster
    out = tmp_path / "sweep"
    argv = ["batch", str(scans["hemi_a"]), "-o", str(out), "--sweep", "line_width_mm=4:8:2", "--no-report",
            "--scheduler", cl.scheduler_address, "-q"]
    assert main(argv) == 0
    rows = _rows(out)
    assert list(rows) == ["hemi_a_line_width_mm=4", "hemi_a_line_width_mm=6", "hemi_a_line_width_mm=8"]
    passes = []
    for job, r in rows.items():
        lw = float(r["line_width_mm"])
        rep = json.loads((out / job / "report.json").read_text())
        assert rep["plan"]["line_width_mm"] == lw and r["status"] == "ok"
        assert abs(float(r["line_width_mean_mm"]) - lw) < 0.1 * lw
        passes.append(int(r["passes"]))
    assert passes[0] > passes[1] > passes[2]          # wider lines, fewer passes
    page = (out / "batch.html").read_text()
    assert "measures against line_width_mm" in page
    # --force runs a complete job again
    one = out / "hemi_a_line_width_mm=6" / "report.json"
    before = one.stat().st_mtime_ns
    assert main(argv[:5] + ["line_width_mm=6"] + argv[6:] + ["--force"]) == 0
    assert one.stat().st_mtime_ns != before


def _die_first_time(spec):
    """A job function whose first try kills its worker process."""
    marker = Path(spec.out_dir) / "tried"
    if not marker.exists():
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.write_text("1")
        os._exit(1)
    return {"id": spec.id, "status": "ok", "exit_code": 0, "message": "second try", "pid": os.getpid()}


def _always_die(spec):
    os._exit(1)


@pytest.mark.slow
def test_dying_worker_is_retried_once(tmp_path, scans, cluster):
    import cloudpickle

    from helmetcam.batch.execute import run_jobs
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    client, _ = cluster
    spec = build_jobs([str(scans["hemi_a"])], tmp_path / "a")[0]
    [(_, summary)] = list(run_jobs(client, [spec], _die_first_time))
    assert summary["message"] == "second try" and summary["pid"] != os.getpid()
    spec = build_jobs([str(scans["hemi_b"])], tmp_path / "b")[0]
    [(_, summary)] = list(run_jobs(client, [spec], _always_die))
    assert summary["status"] == "killed" and summary["exit_code"] == 1 and "died twice" in summary["message"]
    client.wait_for_workers(2, timeout=60)            # (the nanny restarts them)
