"""Toolpath planning (paper section III): steps, line widths, contacts, normals, transitions, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from helmetcam.errors import InputError
from helmetcam.plan import make_surface, plan
from helmetcam.plan.options import PlanOptions
from helmetcam.plan import metrics
from helmetcam.shapes import true_surface
from helmetcam.types import CONTACT, TRANSITION, Cloud, Surface

MM = 1e-3


@pytest.fixture(scope="module")
def hemi():
    ts = true_surface("hemisphere")
    V, F = ts.mesh(100, 300)
    return ts, make_surface(None, (V, F), PlanOptions(), None)


@pytest.fixture(scope="module")
def hemi_plan(hemi):
    ts, surf = hemi
    opts = PlanOptions(step_m=2 * MM, line_width_m=8 * MM)
    return ts, surf, opts, plan(surf, opts)


def test_steps_and_line_widths_on_hemisphere(hemi_plan):
    ts, surf, opts, r = hemi_plan
    P = metrics.toolpath_passes(r.toolpath)
    st = metrics.step_stats(P, opts.step_m)
    assert st["max_dev_in_pass_mm"] < 0.005
    assert st["max_dev_mm"] < 0.05
    w = metrics.line_widths(P, list(r.reference_pass))
    assert len(w) > 0.8 * r.summary["contact_points"]
    assert abs(w.mean() - opts.line_width_m) < 0.01 * MM
    assert np.max(np.abs(w - opts.line_width_m)) < 0.03 * MM


def test_contacts_on_surface_normals_outward_and_covered(hemi_plan, rng):
    ts, surf, opts, r = hemi_plan
    tp = r.toolpath
    c = tp.positions_m[tp.is_contact]
    _, n_true, dist, _, _ = ts.closest(c)
    assert dist.max() < 0.02 * MM
    cosang = np.sum(n_true * tp.normals[tp.is_contact], axis=1)
    assert np.degrees(np.arccos(np.clip(cosang.min(), -1, 1))) < 0.5       # outward, along the true normal
    # feeds are unit and tangent
    f = tp.feeds[tp.is_contact]
    assert np.allclose(np.linalg.norm(f, axis=1), 1, atol=1e-9)
    assert np.abs(np.sum(f * tp.normals[tp.is_contact], axis=1)).max() < 1e-6
    samples = ts.sample(20000, rng)[0]
    assert metrics.coverage(metrics.toolpath_passes(tp), samples, opts.line_width_m) > 0.99


def test_transitions_lifted_between_every_pair_of_passes(hemi_plan):
    ts, surf, opts, r = hemi_plan
    tp = r.toolpath
    tr = tp.kind == TRANSITION
    assert tr.sum() >= 2 * (tp.n_passes - 1)
    assert ts.distance(tp.positions_m[tr]).min() > 0.99 * opts.lift_m
    # every transition point carries the pass it leads into and comes right before it
    for i in np.flatnonzero(tr):
        j = i
        while tp.kind[j] == TRANSITION:
            j += 1
        assert tp.kind[j] == CONTACT and tp.pass_index[j] == tp.pass_index[i]


def test_pose_frame_is_rigid_and_toolpath_in_scan_frame(hemi):
    ts0, _ = hemi
    # the same hemisphere moved: contacts still on the moved surface
    ang = 0.7
    T = np.eye(4)
    T[:3, :3] = [[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]]
    T[:3, :3] = T[:3, :3] @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    T[:3, 3] = [0.3, -0.2, 0.5]
    ts = true_surface("hemisphere", T)
    V, F = ts.mesh(80, 240)
    surf = make_surface(None, (V, F), PlanOptions(), None)
    r = plan(surf, PlanOptions(line_width_m=10 * MM, shards=2))
    R = np.array(r.summary["T_scan_work"])
    assert np.allclose(R[:3, :3] @ R[:3, :3].T, np.eye(3), atol=1e-9) and np.linalg.det(R[:3, :3]) > 0
    c = r.toolpath.positions_m[r.toolpath.is_contact]
    assert ts.distance(c).max() < 0.05 * MM


def test_passes_do_not_bridge_a_hole():
    ts = true_surface("hemisphere")
    V, F = ts.mesh(100, 300)
    centres = V[F].mean(axis=1)
    hole_c = ts.eval(np.array([0.45]), np.array([0.1]))[0]
    keep = np.linalg.norm(centres - hole_c, axis=1) > 12 * MM
    surf = make_surface(None, (V, F[keep]), PlanOptions(), None)
    r = plan(surf, PlanOptions(line_width_m=6 * MM))
    for P in metrics.toolpath_passes(r.toolpath):
        mids = 0.5 * (P[1:] + P[:-1])
        assert np.all(np.linalg.norm(mids - hole_c, axis=1) > 11 * MM)
        assert np.all(np.linalg.norm(np.diff(P, axis=0), axis=1) < 2.1 * MM)


@pytest.mark.parametrize("planner", ["section", "geodesic"])
def test_baselines_run_and_stay_on_surface(hemi, planner):
    ts, surf = hemi
    r = plan(surf, PlanOptions(planner=planner, line_width_m=10 * MM))
    c = r.toolpath.positions_m[r.toolpath.is_contact]
    assert r.toolpath.n_passes > 5
    assert ts.distance(c).max() < 0.02 * MM
    assert r.summary["planner"] == planner


def test_surface_from_cloud(rng):
    ts = true_surface("hemisphere")
    p = ts.sample(30000, rng)[0]
    surf = make_surface(Cloud(p), None, PlanOptions(), None)
    assert len(surf.faces) > 40000
    assert ts.distance(surf.vertices_m).max() < 0.1 * MM         # sparse cloud: plane-fit bias
    _, n_true, _, _, _ = ts.closest(surf.vertices_m)
    assert np.median(np.sum(n_true * surf.vertex_normals, axis=1)) > 0.999   # outward


@pytest.mark.parametrize("kw,msg", [
    (dict(step_m=0.0), "step"), (dict(step_m=-1 * MM), "step"), (dict(line_width_m=float("nan")), "line-width"),
    (dict(step_m=6 * MM, line_width_m=5 * MM), "larger than the line width"),
    (dict(line_width_m=900 * MM, step_m=2 * MM), "larger than the part"),
    (dict(planner="zigzag"), "planner")])
def test_bad_options_raise_one_line(hemi, kw, msg):
    _, surf = hemi
    with pytest.raises(InputError) as e:
        plan(surf, PlanOptions(**kw))
    assert msg in str(e.value) and "\n" not in str(e.value)


def test_empty_or_degenerate_surface_raises():
    z = np.zeros((0, 3))
    with pytest.raises(InputError):
        plan(Surface(z, np.zeros((0, 3), np.int64), z), PlanOptions())
    V = np.array([[0, 0, 0], [1e-3, 0, 0], [2e-3, 0, 0], [3e-3, 0, 0.0]])
    F = np.array([[0, 1, 2], [1, 2, 3]])
    with pytest.raises(InputError):
        plan(Surface(V, F, np.tile([0, 0, 1.0], (4, 1))), PlanOptions())
    with pytest.raises(InputError):
        make_surface(Cloud(np.zeros((5, 3))), None, PlanOptions(), None)


def test_plan_cli_on_mesh_file(tmp_path):
    from helmetcam.cli import main
    from helmetcam.io import read_report, read_toolpath_csv
    import trimesh
    ts = true_surface("hemisphere")
    V, F = ts.mesh(60, 180)
    trimesh.Trimesh(V / MM, F, process=False).export(tmp_path / "hemi.ply")
    out = tmp_path / "out"
    rc = main(["plan", str(tmp_path / "hemi.ply"), "-o", str(out), "--line-width-mm", "12", "--quiet"])
    assert rc in (0, None)
    tp = read_toolpath_csv(out / "toolpath.csv")
    assert tp.n_passes > 5
    assert ts.distance(tp.positions_m[tp.is_contact]).max() < 0.05 * MM
    assert read_report(out)["plan"]["planner"] == "bspline"
    assert main(["plan", str(tmp_path / "hemi.ply"), "-o", str(out), "--step-mm", "-1", "--quiet"]) == 2
