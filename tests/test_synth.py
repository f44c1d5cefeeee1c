"""Scanner simulation: the points follow the true surface, markers leave holes, clutter separates."""

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from helmetcam.errors import InputError
from helmetcam.synth import LABELS, SynthOptions, load_truth, simulate, truth_surface, write_scan


def test_part_points_lie_within_the_noise_of_the_true_surface(small_hemisphere_scan):
    s = small_hemisphere_scan
    part = s.labels == LABELS["part"]
    d_mm = s.surface.distance(s.points_m[part]) * 1e3
    # noise 0.05 mm (1 sigma) mostly along the line of sight: 99.9% within 4 sigma
    assert np.percentile(d_mm, 99.9) < 0.2
    assert 0.01 < np.sqrt(np.mean(d_mm ** 2)) < 0.07


def test_marker_regions_are_empty_and_edges_raised(small_hemisphere_scan):
    s = small_hemisphere_scan
    tree = cKDTree(s.points_m)
    edge_lift = []
    for m in s.truth["markers"]:
        c = np.array(m["centre_mm"]) * 1e-3
        r = m["radius_mm"] * 1e-3
        assert not tree.query_ball_point(c, 0.8 * r), "points found under a marker sticker"
        ring = tree.query_ball_point(c, r * 1.3 + 1e-3)
        assert ring, "no points around a marker"
        edge = [i for i in ring if s.labels[i] == LABELS["marker_edge"]]
        edge_lift.append(np.mean(s.surface.closest(s.points_m[edge])[3]) if edge else 0.0)
    # the sticker rims are raised above the true surface on average
    assert np.mean(edge_lift) > 0.05e-3


def test_clutter_is_separable_from_the_part_by_a_1_5_mm_threshold(small_hemisphere_scan):
    s = small_hemisphere_scan
    part = s.points_m[s.labels <= LABELS["marker_edge"]]
    other = s.points_m[s.labels >= LABELS["bracket"]]
    d, _ = cKDTree(part).query(other)
    assert d.min() > 1.5e-3
    assert (s.labels == LABELS["bracket"]).sum() > 100 and (s.labels == LABELS["table"]).sum() > 100


def test_some_markers_sit_near_the_real_rim(small_hemisphere_scan):
    s = small_hemisphere_scan
    near = [m for m in s.truth["markers"] if m["near_rim"]]
    assert near
    c = np.array([m["centre_mm"] for m in near]) * 1e-3
    assert (s.surface.distance_to_rim(c) < 13e-3).all()


def test_same_seed_same_scan_other_seed_other_scan():
    a = simulate(SynthOptions(shape="hemisphere", seed=5, n_points=20_000, n_markers=4))
    b = simulate(SynthOptions(shape="hemisphere", seed=5, n_points=20_000, n_markers=4))
    c = simulate(SynthOptions(shape="hemisphere", seed=6, n_points=20_000, n_markers=4))
    np.testing.assert_array_equal(a.points_m, b.points_m)
    assert a.points_m.shape != c.points_m.shape or not np.allclose(a.points_m, c.points_m)


@pytest.mark.parametrize("shape", ["m1", "pasgt", "stahlhelm"])
def test_helmet_styles_are_helmet_sized_and_distinct(shape):
    s = simulate(SynthOptions(shape=shape, seed=2, n_points=30_000, n_markers=6, clutter=False, pose="identity"))
    part = s.points_m[s.labels <= LABELS["marker_edge"]]
    assert (s.labels >= LABELS["bracket"]).sum() == (s.labels == LABELS["outlier"]).sum()  # no clutter
    ext_mm = (part.max(0) - part.min(0)) * 1e3
    assert 220 < ext_mm[0] < 330 and 190 < ext_mm[1] < 290 and 150 < ext_mm[2] < 240


def test_written_files_rebuild_the_truth(tmp_path):
    s = simulate(SynthOptions(shape="pasgt", seed=4, n_points=20_000, n_markers=5))
    paths = write_scan(s, tmp_path / "scan.ply")
    assert [p.name for p in paths] == ["scan.ply", "scan.truth.json", "scan.labels.npy"]
    truth, surf = load_truth(tmp_path / "scan.ply")
    assert truth["units"] == "mm" and len(truth["markers"]) == 5
    from helmetcam.io import load_scan
    loaded = load_scan(tmp_path / "scan.ply", units="auto")
    assert loaded.units == "mm"
    labels = np.load(tmp_path / "scan.labels.npy")
    part = labels == 0
    # float32 storage in mm costs < 0.01 mm
    d = surf.distance(loaded.cloud.points_m[part])
    assert np.percentile(d, 99) < 0.2e-3
    assert json.loads((tmp_path / "scan.truth.json").read_text())["shape"] == "pasgt"
    assert truth_surface(truth).shape.name == "pasgt"


def test_impossible_requests_are_input_errors():
    with pytest.raises(InputError):
        simulate(SynthOptions(shape="teapot"))
    with pytest.raises(InputError):
        simulate(SynthOptions(shape="hemisphere", n_markers=400, marker_min_mm=9, marker_max_mm=10))


def test_brodie_scan_and_its_truth_round_trip(tmp_path):
    """The brimmed shell: points on the exact surface, the truth file rebuilds it (with its
    accessibility ground truth) and the scanner sees the brim and the fillet (normals facing up)."""
    s = simulate(SynthOptions(shape="brodie", seed=3, n_points=30_000, n_markers=6))
    write_scan(s, tmp_path / "scan.ply")
    truth, surf = load_truth(tmp_path / "scan.ply")
    assert truth["shape_params"]["kind"] == "brim" and surf.shape == s.surface.shape
    part = s.points_m[s.labels == LABELS["part"]]
    assert np.percentile(surf.distance(part) * 1e3, 99.9) < 0.25
    # in the shape frame: the whole profile is scanned, the brim and the fillet included
    local = (part - surf.T_frame_shape[:3, 3]) @ surf.T_frame_shape[:3, :3]
    pieces = np.bincount(surf.shape.piece(np.hypot(local[:, 0], local[:, 1])), minlength=4)
    assert (pieces > 100).all(), pieces
    ext_mm = (part.max(0) - part.min(0)) * 1e3
    assert 300 < ext_mm[0] < 340 and 60 < ext_mm[2] < 80
    # the rebuilt truth gives the same unreachable region as the simulated one, in the scan frame
    bad = surf.inaccessible(part[:3000], 0.0625)
    np.testing.assert_array_equal(bad, s.surface.inaccessible(part[:3000], 0.0625))
    assert 0.2 < bad.mean() < 0.9


@pytest.mark.slow
def test_brodie_scan_repairs_and_plans_onto_its_true_surface(tmp_path):
    """`helmetcam synth brodie` then `repair` and `plan`: passes cover the brim and the fillet, the
    planned contact points lie on the exact surface, and the truth marks the corner as out of reach
    for the 125 mm disc (what the accessibility stage must leave out)."""
    from helmetcam.cli import main
    from helmetcam.io import read_toolpath_csv
    scan = tmp_path / "scan.ply"
    assert main(["synth", "brodie", "--seed", "2", "--points", "80000", "-o", str(scan), "-q"]) == 0
    assert main(["repair", str(scan), "-o", str(tmp_path / "rep"), "-q"]) == 0
    assert main(["plan", str(tmp_path / "rep"), "-o", str(tmp_path / "rep"), "--line-width-mm", "8", "-q"]) == 0
    tp = read_toolpath_csv(tmp_path / "rep" / "toolpath.csv")
    _, surf = load_truth(scan)
    c = tp.kind == 0
    d = surf.distance(tp.positions_m[c])
    assert np.percentile(d, 99) < 0.3e-3
    local = (tp.positions_m[c] - surf.T_frame_shape[:3, 3]) @ surf.T_frame_shape[:3, :3]
    pieces = np.bincount(surf.shape.piece(np.hypot(local[:, 0], local[:, 1])), minlength=4)
    assert (pieces > 20).all(), pieces
    out = surf.inaccessible(tp.positions_m[c], 0.0625)
    assert 0.3 < out.mean() < 0.9
    assert surf.inaccessible(tp.positions_m[c], 0.0625, tilt_rad=(0.0, np.deg2rad(15))).mean() < 0.1
