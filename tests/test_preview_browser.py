"""The static preview page rendered by a real browser (headless Chromium, software WebGL, offline).

Skipped, with the reason, when no Chromium is installed (``make test`` installs the Debian
package when it can).  The pixel checks have negative controls: a page without passes shows no
pass colours, and a page without the part shows no part-coloured pixels.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from helmetcam.preview import fixture
from helmetcam.preview.browser import find_chromium, screenshot
from helmetcam.preview.html import write_static_html
from helmetcam.preview.scene import pass_color

pytestmark = pytest.mark.skipif(find_chromium() is None,
                                reason="Chromium is not installed (apt-get install -y chromium; `make test` does it)")


def _image(png) -> np.ndarray:
    from PIL import Image
    return np.asarray(Image.open(png).convert("RGB")).astype(np.float64)


def pass_pixels(im: np.ndarray, p: int, tol: float = 30) -> int:
    """Pixels within ``tol`` (each channel, 0-255) of pass p's colour (lines are unlit)."""
    return int((np.abs(im - np.array(pass_color(p))).max(axis=2) < tol).sum())


def part_fraction(im: np.ndarray) -> float:
    """Share of the view's central 40 % x 40 % that shows the lit steel-blue-grey part."""
    import matplotlib.colors as mc
    h, w, _ = im.shape
    hsv = mc.rgb_to_hsv(im[int(.3 * h):int(.7 * h), int(.3 * w):int(.7 * w)] / 255)
    hue, sat, val = hsv[..., 0] * 360, hsv[..., 1], hsv[..., 2]
    return float(((hue > 190) & (hue < 235) & (sat > 0.06) & (sat < 0.35) & (val > 0.45)).mean())


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    return fixture.make_output(tmp_path_factory.mktemp("browser") / "out")


def _render(out_dir, tmp_path, name="shot.png", **kw):
    page = tmp_path / f"{name}.html"
    info = write_static_html(out_dir, page, robot_loader=fixture.robot_loader(out_dir), **kw)
    png = screenshot(page, tmp_path / name, fragment="no-note")
    return info, _image(png)


def test_static_preview_shows_the_part_and_the_passes(out_dir, tmp_path):
    info, im = _render(out_dir, tmp_path)
    assert "robot" in info["layers"]
    assert im.shape == (700, 1000, 3)
    # not blank: a rendered 3D scene has thousands of distinct colours and real contrast
    assert len(np.unique(im.reshape(-1, 3), axis=0)) > 1000 and im.std() > 20
    for p in range(3):
        assert pass_pixels(im, p) >= 20, f"pass {p} colour not on screen"
    assert part_fraction(im) > 0.25


@pytest.mark.slow
def test_pixel_checks_fail_without_passes_or_part(out_dir, tmp_path):
    no_path = tmp_path / "no_path"
    no_path.mkdir()
    for f in ("cloud_repaired.ply", "hole_fill.ply", "removed.ply", "surface.ply", "report.json"):
        shutil.copy(out_dir / f, no_path / f)
    _, im = _render(no_path, tmp_path, "no_path.png")
    assert all(pass_pixels(im, p) < 5 for p in range(3))
    assert part_fraction(im) > 0.25
    no_part = tmp_path / "no_part"
    no_part.mkdir()
    shutil.copy(out_dir / "toolpath.csv", no_part)
    report = json.loads((out_dir / "report.json").read_text())
    del report["input"]  # no raw scan either
    (no_part / "report.json").write_text(json.dumps(report))
    _, im = _render(no_part, tmp_path, "no_part.png", include_robot=False)
    assert all(pass_pixels(im, p) >= 20 for p in range(3))
    assert part_fraction(im) < 0.15


@pytest.mark.slow
def test_live_meshcat_server_shows_the_same_scene(out_dir, tmp_path):
    from helmetcam.preview.scene import serve, stop_server
    info = serve(out_dir, port=7400, block=False, robot_loader=fixture.robot_loader(out_dir))
    try:
        im = _image(screenshot(info["url"], tmp_path / "live.png", budget_ms=6000))
    finally:
        stop_server(info)
    for p in range(3):
        assert pass_pixels(im, p) >= 20, f"pass {p} colour not on screen"
    assert part_fraction(im) > 0.25


@pytest.mark.slow
def test_robot_animation_plays_in_the_static_page(out_dir, tmp_path):
    page = tmp_path / "play.html"
    info = write_static_html(out_dir, page, robot_loader=fixture.robot_loader(out_dir), play=True)
    assert info["animation"]["duration_s"] > 10
    small = {"width": 500, "height": 350, "fragment": "no-note"}
    early = _image(screenshot(page, tmp_path / "early.png", budget_ms=1000, **small))
    late = _image(screenshot(page, tmp_path / "late.png", budget_ms=7000, **small))
    moved = (np.abs(early - late).max(axis=2) > 30).mean()
    assert moved > 0.02  # the robot (a large part of the view) has moved
    assert all(pass_pixels(late, p) >= 10 for p in range(3))
