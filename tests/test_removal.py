"""Removal map (Preston's law along the tool path) against closed-form depths on a plane, and the
one line-width definition (nearest near-parallel pass) on known passes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from helmetcam.errors import InputError
from helmetcam.io import MM
from helmetcam.removal import Footprint, RemovalOptions, compute
from helmetcam.types import CONTACT, TRANSITION, Surface, ToolPath

D_W = 5 * MM
FEED = 0.02


def plane(size_m=0.1, n=201) -> Surface:
    """A square plane z = 0 (size_m across, n x n vertices), normals +z."""
    g = np.linspace(-size_m / 2, size_m / 2, n)
    X, Y = np.meshgrid(g, g, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    F = np.concatenate([np.stack([a, a + n, a + n + 1], 1), np.stack([a, a + n + 1, a + 1], 1)])
    return Surface(V, F, np.tile([0, 0, 1.0], (len(V), 1)))


def raster(ys, x0=-0.07, x1=0.07, step=2 * MM, lift=5 * MM) -> ToolPath:
    """Straight passes along x at the given y (serpentine), with a lifted transition between them."""
    pos, pas, kind = [], [], []
    for p, y in enumerate(ys):
        x = np.arange(x0, x1 + 1e-9, step)
        x = x if p % 2 == 0 else x[::-1]
        if p:
            pos.append([x[0], y, lift]); pas.append(p); kind.append(TRANSITION)
        for xi in x:
            pos.append([xi, y, 0.0]); pas.append(p); kind.append(CONTACT)
    pos = np.array(pos)
    feeds = np.zeros_like(pos)
    feeds[:, 0] = 1.0
    return ToolPath(pos, np.tile([0, 0, 1.0], (len(pos), 1)), feeds, np.array(pas), np.array(kind), FEED)


def test_uniform_raster_gives_the_nominal_depth_everywhere_inside():
    s = plane()
    ys = np.arange(-0.06, 0.0601, D_W)
    r = compute(s, raster(ys), RemovalOptions(), D_W)
    nominal = 1e-12 * 30 * 50e3 * D_W / FEED        # k_p v_rel p * (strip length / feed)
    assert r.nominal_m == pytest.approx(nominal)
    inside = (np.abs(s.vertices_m[:, 0]) < 0.06) & (np.abs(s.vertices_m[:, 1]) < 0.055)
    np.testing.assert_allclose(r.depth_m[inside], nominal, rtol=1e-9)
    # beyond the last pass and the plane's rim: not ground
    assert np.all(r.depth_m[np.abs(s.vertices_m[:, 1]) > 0.063 + 1e-9] == 0)
    assert r.summary["times"] == "planned feed" and "note" in r.summary


def test_a_pass_ground_twice_and_a_missing_pass_show_in_the_shares():
    s = plane()
    ys = list(np.arange(-0.05, 0.0501, D_W))
    twice = compute(s, raster(ys + [ys[5]]), RemovalOptions(), D_W)
    y = s.vertices_m[:, 1]
    strip = np.abs(y - ys[5]) < 0.5 * D_W - 1e-6
    inside = np.abs(s.vertices_m[:, 0]) < 0.06
    np.testing.assert_allclose(twice.depth_m[strip & inside], 2 * twice.nominal_m, rtol=1e-9)
    gap = compute(s, raster(ys[:5] + ys[6:]), RemovalOptions(), D_W)
    assert np.all(gap.depth_m[strip & inside] == 0)
    # shares are of the area at least d_w/2 from the rim (here the plane's edge, 50 mm out)
    # (the vertices on the strip's two edges are half ground by the neighbours: counted or not)
    frac = np.mean(strip[gap.interior])
    edges = np.mean((np.abs(y - ys[5]) < 0.5 * D_W + 1e-6)[gap.interior])
    for share in (gap.summary["below_0_5x"], twice.summary["above_1_5x"]):
        assert frac - 1e-9 <= share <= edges + 1e-9


def test_trajectory_times_scale_the_depth_with_the_dwell():
    s = plane()
    tp = raster([0.0])
    t = np.arange(len(tp)) * (2 * MM / FEED)
    slow = np.flatnonzero(np.abs(tp.positions_m[:, 0] - 0.0) < 1e-9)[0]
    t[slow + 1:] += 2 * MM / FEED                   # the segment after x = 0 at half the feed
    a = compute(s, tp, RemovalOptions(), D_W, t_s=t)
    b = compute(s, tp, RemovalOptions(), D_W)
    on = np.abs(s.vertices_m[:, 1]) < 1e-9
    x = s.vertices_m[:, 0]
    mid = on & (np.abs(x - 1 * MM) < 1e-9)           # footprint (5 mm long) covers x=1 mm from x in [-1.5, 3.5] mm
    far = on & (np.abs(x + 20 * MM) < 1e-9)
    assert a.summary["times"] == "trajectory" and "note" not in a.summary
    assert a.depth_m[far] == pytest.approx(b.depth_m[far])
    # 2 of the 5 mm are ground at half the feed: (3 + 2 * 2) / 5 of the nominal
    assert a.depth_m[mid] == pytest.approx(b.depth_m[mid] * 7 / 5, rel=1e-6)


@pytest.mark.parametrize("fp", [Footprint("strip"), Footprint("disc", profile="uniform"),
                                Footprint("disc", radius_m=4 * MM, profile="hertz")])
def test_removed_volume_is_preston_times_force_over_feed(fp):
    s = plane(n=401)
    tp = raster([0.0], x0=-0.03, x1=0.03)
    r = compute(s, tp, RemovalOptions(footprint=fp), D_W)
    area = 0.1 * 0.1 / 400 ** 2
    volume = r.depth_m.sum() * area
    force = 50e3 * (D_W * D_W if fp.kind == "strip" else np.pi * (fp.radius_m or D_W / 2) ** 2)
    # (a circle's edge on a 0.25 mm vertex grid: the rows sample its chord, about 1 % short)
    assert volume == pytest.approx(1e-12 * 30 * force * 0.06 / FEED, rel=0.002 if fp.kind == "strip" else 0.015)


def test_bad_input_is_one_line_input_error():
    s, tp = plane(), raster([0.0])
    for opts, what in ((RemovalOptions(footprint=Footprint("cone")), "unknown footprint"),
                       (RemovalOptions(preston_k_per_pa=0.0), "must be > 0"),
                       (RemovalOptions(pressure_pa=-1.0), "must be > 0"),
                       (RemovalOptions(footprint=Footprint("disc", radius_m=0.2)), "larger than the part")):
        with pytest.raises(InputError, match=what) as exc:
            compute(s, tp, opts, D_W)
        assert "\n" not in str(exc.value)


def test_removal_command_without_trajectory_notes_the_feed_and_bad_input_writes_nothing(tmp_path):
    from helmetcam.cli import main
    from helmetcam.io import atomic_write_text, json_text, toolpath_csv_text, write_surface_ply
    from helmetcam.removal.run import read_removal_ply
    out = tmp_path / "run"
    out.mkdir()
    s = plane()
    write_surface_ply(out / "surface.ply", s)
    atomic_write_text(out / "toolpath.csv", toolpath_csv_text(raster(np.arange(-0.06, 0.0601, D_W))))
    atomic_write_text(out / "report.json", json_text({"plan": {"line_width_mm": 5.0, "feed_mm_s": 20.0}}))
    assert main(["removal", str(out), "-q", "--footprint", "cone"]) == 2
    assert main(["removal", str(out), "-q", "--pressure-kpa", "0"]) == 2
    assert not (out / "removal.ply").exists()
    assert main(["removal", str(out), "-q"]) == 0
    rep = json.loads((out / "report.json").read_text())["removal"]
    assert rep["times"] == "planned feed" and "planned feed" in rep["note"]
    assert rep["within_10pct"] > 0.9
    V, F, depth, ratio = read_removal_ply(out / "removal.ply")
    assert len(V) == len(s.vertices_m) and len(F) == len(s.faces)
    inside = (np.abs(V[:, 0]) < 0.06) & (np.abs(V[:, 1]) < 0.055)
    np.testing.assert_allclose(ratio[inside], 1.0, rtol=1e-5)


# ----------------------------------------------------------------------------- line width
def test_line_width_is_the_nearest_near_parallel_pass_and_zero_on_a_duplicate():
    from helmetcam.plan.metrics import line_width_stats, nearest_line_widths
    x = np.arange(0, 0.1, 2 * MM)
    line = lambda y, xs=x: np.stack([xs, np.full(len(xs), y), np.zeros(len(xs))], 1)  # noqa: E731
    passes = [line(0.0), line(D_W), line(2 * D_W)]
    w, who = nearest_line_widths(passes, D_W)
    np.testing.assert_allclose(w[1][1:-1], D_W, atol=1e-12)
    assert np.isnan(w[1][[0, -1]]).all()            # opposite the neighbours' ends: not measured
    assert set(who[1][1:-1].tolist()) <= {0, 2}
    # a crossing pass (perpendicular), a pass continuing pass 0 and an interior vertex foot do not count
    cross = np.stack([np.full(20, 0.05), np.linspace(-0.02, 0.02, 20), np.zeros(20)], 1)
    cont = line(0.0, np.arange(0.1, 0.15, 2 * MM))
    w, _ = nearest_line_widths(passes + [cross, cont], D_W)
    assert np.nanmax(np.abs(w[0] - D_W)) < 1e-12 and np.isfinite(w[0]).sum() == len(x) - 3
    assert np.isnan(w[0][-2:]).all()                # nearer the continuing pass's end than pass 1
    assert np.isnan(w[3]).all()
    # a pass lying on another: width 0 there
    w, _ = nearest_line_widths(passes + [line(D_W, x[10:30])], D_W)
    assert np.all(w[3] < 1e-12) and np.sum(w[1] < 1e-12) >= 18
    st = line_width_stats(passes + [line(D_W, x[10:30])], D_W)
    assert st["max_dev_mm"] == pytest.approx(5.0)
