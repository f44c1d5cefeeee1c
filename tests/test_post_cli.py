"""`helmetcam run` refuses a post for another controller, or a bad force request, before any long work.

Each case exits 2 with one line naming the problem, before the scan is even read (so the output
folder is never created).
"""

from __future__ import annotations

import pytest

from helmetcam.cli import main
from postprocessors.registry import available


@pytest.mark.parametrize("args,message", [
    (["--robot", "abb_irb2400", "--post", "kuka_krl"], "writes KUKA KR C4 (KSS 8.x) programs, not for robot abb_irb2400"),
    (["--robot", "ur10e", "--post", "abb_rapid,ur_script"], "not for robot ur10e"),
    (["--robot", "all", "--post", "kuka_krl"], "gets no post-processor"),
    (["--robot", "kuka_kr16_2,kuka_kr16_2"], "named twice"),
    (["--robot", "abb_irb2400", "--force-n", "0"], "must be > 0"),
    (["--robot", "abb_irb2400", "--force-n", "-3"], "must be > 0"),
    (["--robot", "ur10e", "--force-n", "400"], "exceeds what robot ur10e carries"),
    (["--robot", "kuka_kr16_2", "--force-n", "30"], "[force] krl_on"),
    (["--robot", "abb_irb2400", "--post", "gcode", "--force-n", "30"], "cannot write force-controlled programs"),
])
def test_run_refuses_early(tmp_path, capsys, repo_dir, args, message):
    if "gcode" in args and "gcode" not in available():
        pytest.skip("the sample plugin is not installed")
    out = tmp_path / "OUT"
    rc = main(["run", str(repo_dir / "samples" / "demo_helmet.ply"), "-o", str(out), "-q", "--no-report"] + args)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()
