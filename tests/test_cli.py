"""The command line: help everywhere, exit codes, --json, light imports."""

import json
import subprocess
import sys

import pytest

from helmetcam.cli import build_parser, main

COMMANDS = ["synth", "repair", "plan", "run", "post", "preview", "removal", "robots", "posts", "bench"]


@pytest.mark.parametrize("cmd", COMMANDS)
def test_help_for_every_command(cmd, capsys):
    with pytest.raises(SystemExit) as e:
        main([cmd, "--help"])
    assert e.value.code == 0
    assert "usage: helmetcam " + cmd in capsys.readouterr().out


def test_lengths_carry_units_in_option_names():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name in ("plan", "run"):
        opts = [o for a in sub.choices[name]._actions for o in a.option_strings]
        assert "--step-mm" in opts and "--line-width-mm" in opts and "--units" in opts


def test_usage_errors_exit_2_with_one_line(capsys):
    assert main(["synth"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("helmetcam: error:") and "\n" not in err
    assert main(["frobnicate"]) == 2
    assert main(["repair", "/nonexistent/scan.ply", "-o", "/tmp/x"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "no such file" in err[-1]


def test_synth_json_summary(tmp_path, capsys):
    code = main(["synth", "hemisphere", "--points", "5000", "--markers", "3", "-o", str(tmp_path / "s.ply"),
                 "--json", "-q"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_points"] > 4000
    assert (tmp_path / "s.truth.json").is_file()


def test_import_helmetcam_is_light():
    code = ("import sys, helmetcam, helmetcam.cli, helmetcam.io, helmetcam.types; helmetcam.cli.build_parser(); "
            "heavy = [m for m in ('open3d', 'meshcat', 'matplotlib', 'pinocchio', 'toppra') if m in sys.modules]; "
            "print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", f"heavy modules imported by `import helmetcam`: {out}"


def test_console_script_exit_code(tmp_path):
    exe = [sys.executable, "-m", "helmetcam.cli"]
    r = subprocess.run(exe + ["synth", "nope", "-o", str(tmp_path / "a.ply")], capture_output=True, text=True)
    assert r.returncode == 2 and "unknown shape" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("extra, word", [(["--step-mm", "-1"], "--step-mm"),
                                         (["--step-mm", "0"], "--step-mm"),
                                         (["--line-width-mm", "-5"], "--line-width-mm"),
                                         (["--line-width-mm", "inf"], "--line-width-mm"),
                                         (["--units", "inch"], "--units"),
                                         (["--step-mm", "6", "--line-width-mm", "5"], "larger than the line width"),
                                         (["--feed-mm-s", "0"], "--feed-mm-s"),
                                         (["--voxel-mm", "-2"], "--voxel-mm"),
                                         (["--robot", "nope"], "unknown robot"),
                                         (["--post", "nope"], "unknown post-processor"),
                                         (["--min-coverage", "0"], "--min-coverage"),
                                         (["--min-coverage", "100.5"], "--min-coverage"),
                                         (["--min-coverage", "nan"], "--min-coverage")])
def test_cheap_argument_checks_come_before_the_scan_is_read(tmp_path, capsys, extra, word):
    # the scan does not exist: the argument error must be what stops the run
    rc = main(["run", str(tmp_path / "missing.ply"), "-o", str(tmp_path / "out"), *extra])
    err = capsys.readouterr().err
    assert rc == 2 and word in err and "missing.ply" not in err
    assert not (tmp_path / "out").exists()


def test_an_argument_error_needs_no_heavy_import(tmp_path):
    # `run SCAN --step-mm -1` is refused at once: no scipy, open3d, numba or pinocchio is loaded
    code = ("import sys\nfrom helmetcam.cli import main\n"
            f"rc = main(['run', {str(tmp_path / 'missing.ply')!r}, '-o', {str(tmp_path / 'out')!r}, '--step-mm', '-1'])\n"
            "print(rc, sorted(m for m in ('scipy', 'open3d', 'numba', 'pinocchio', 'matplotlib') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.stdout.split("\n")[0] == "2 []", r.stdout + r.stderr
    assert "--step-mm -1" in r.stderr
