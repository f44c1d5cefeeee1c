"""Exact true surfaces: closest points, normals and meshes agree with geometry we know."""

import numpy as np
import pytest

from helmetcam.shapes import SHAPES, true_surface


def test_hemisphere_distance_is_exact(rng):
    ts = true_surface("hemisphere")
    d = rng.normal(size=(2000, 3))
    d[:, 2] = np.abs(d[:, 2]) + 0.05
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = rng.uniform(0.08, 0.12, 2000)
    p = d * r[:, None]
    np.testing.assert_allclose(ts.distance(p), np.abs(r - 0.1), atol=1e-9)


@pytest.mark.parametrize("name", list(SHAPES))
def test_offset_points_project_back_to_their_foot(name, rng):
    T = np.eye(4)
    T[:3, :3] = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    T[:3, 3] = [0.1, -0.2, 0.05]
    ts = true_surface(name, T)
    p, n, _, _ = ts.sample(3000, rng)
    h = rng.uniform(-0.5e-3, 0.5e-3, 3000)
    cp, cn, dist, signed, on_rim = ts.closest(p + n * h[:, None])
    inner = ~on_rim
    np.testing.assert_allclose(dist[inner], np.abs(h[inner]), atol=1e-8)
    np.testing.assert_allclose(signed[inner], h[inner], atol=1e-8)
    assert np.einsum("ij,ij->i", cn, n).min() > 0.999999


@pytest.mark.parametrize("name", list(SHAPES))
def test_normals_point_outward_and_mesh_is_consistent(name):
    ts = true_surface(name)
    v, f = ts.mesh(60, 180)
    import trimesh
    m = trimesh.Trimesh(v, f, process=False)
    # face normals of the mesh agree with the exact normal at the face centre
    c = m.triangles_center
    n_exact = ts.closest(c)[1]
    ok = m.area_faces > 1e-10
    cos = np.einsum("ij,ij->i", m.face_normals[ok], n_exact[ok])
    assert np.percentile(cos, 1) > 0.99
    # outward: away from the shell's axis
    assert (np.einsum("ij,ij->i", n_exact, c - [0, 0, 0]) > 0).mean() > 0.99


def test_sampling_is_uniform_by_area(rng):
    ts = true_surface("hemisphere")
    p, _, _, _ = ts.sample(200_000, rng)
    # on a hemisphere, z is uniform in [0, R] for area-uniform points (Archimedes)
    hist, _ = np.histogram(p[:, 2], bins=10, range=(0, 0.1))
    assert hist.min() / hist.max() > 0.95


# ----------------------------------------------------------------------------- brodie (concave)
DISC_M = 0.0625


def _meridian(sh, sigma):
    r, z, tau = sh.profile(sigma)
    return np.stack([r, np.zeros_like(r), z], 1), tau


def test_brodie_profile_is_a_c1_graph_with_the_given_radii():
    sh = SHAPES["brodie"]
    sg = np.linspace(0, sh.length_m, 20001)
    p, tau = _meridian(sh, sg)
    # arc length: consecutive samples are as far apart as their sigma step (unit speed)
    step = np.linalg.norm(np.diff(p[:, [0, 2]], axis=0), axis=1)
    np.testing.assert_allclose(step, np.diff(sg), rtol=1e-6)
    # tangent angle continuous (C1) and equal to the direction of the curve
    d = np.diff(p[:, [0, 2]], axis=0)
    knots = sh._knots()[0][:3]
    inside = ~((sg[:-1, None] < knots) & (sg[1:, None] > knots)).any(axis=1)   # not across a joint
    assert inside.sum() == len(d) - 3
    np.testing.assert_allclose(np.arctan2(d[:, 1], d[:, 0])[inside], 0.5 * (tau[1:] + tau[:-1])[inside], atol=1e-6)
    assert np.abs(np.diff(tau)).max() < 2 * np.diff(sg)[0] / sh.roll_radius_m
    # a graph z = f(r): r increasing, and height() reproduces z
    assert (np.diff(p[:, 0]) > 0).all()
    np.testing.assert_allclose(sh.height(p[:, 0]), p[:, 2], atol=1e-12)
    # curvature: 1/R_s on the cap, -1/rho_f (concave) on the fillet, 0 on the brim, 1/rho_r on the roll
    kappa = -np.diff(tau) / np.diff(sg)
    piece = sh.piece(0.5 * (p[1:, 0] + p[:-1, 0]))
    for k, want in ((0, 1 / sh.cap_radius_m), (1, -1 / sh.fillet_radius_m), (2, 0.0), (3, 1 / sh.roll_radius_m)):
        inner = kappa[piece == k][5:-5]
        np.testing.assert_allclose(inner, want, atol=1e-3 * max(abs(want), 1))
    assert abs(p[-1, 2]) < 1e-12 and p[:, 2].min() >= -1e-12          # rim at z = 0, all above it


def test_brodie_surface_distance_matches_the_profile(rng):
    """Points offset along the profile normal of a meridian: the exact closest point is their foot,
    at every azimuth (surface of revolution), on each of the four pieces."""
    ts = true_surface("brodie")
    sh = ts.shape
    sg = rng.uniform(0.002, sh.length_m - 0.002, 3000)
    r, z, tau = sh.profile(sg)
    phi = rng.uniform(-np.pi, np.pi, len(sg))
    h = rng.uniform(-0.8e-3, 0.8e-3, len(sg))          # well inside the 5 mm roll radius
    nr, nz = -np.sin(tau), np.cos(tau)
    q = np.stack([(r + h * nr) * np.cos(phi), (r + h * nr) * np.sin(phi), z + h * nz], 1)
    cp, cn, dist, signed, on_rim = ts.closest(q)
    np.testing.assert_allclose(signed, h, atol=1e-8)
    foot = np.stack([r * np.cos(phi), r * np.sin(phi), z], 1)
    np.testing.assert_allclose(cp, foot, atol=1e-7)
    assert set(np.unique(sh.piece(r))) == {0, 1, 2, 3}


def test_brodie_inaccessible_region_tilt_0():
    """Flat disc centred on the point (tilt 0): the fillet, the brim and the roll's inner part are
    out, and the cap down to where the disc's lower half reaches the brim (checked by hand: a cap
    point at polar angle theta is out iff its tangent diameter of radius R dips under the graph)."""
    ts = true_surface("brodie")
    sh = ts.shape
    sg = np.linspace(0, sh.length_m, 3001)
    p, tau = _meridian(sh, sg)
    bad = ts.inaccessible(p, DISC_M)
    piece = sh.piece(p[:, 0])
    assert bad[piece == 1].all() and bad[piece == 2].all()
    assert not bad[sg < 0.05].any()                       # the crown is a convex dome: always reachable
    assert not bad[-5:].any()                             # the outer roll: the disc overhangs the rim
    # the cap boundary: the lowest point of the disc's tangent diameter, p + R t, is under the brim
    # plane exactly where the first bad cap point starts (up to the 0.05 mm tolerance)
    cap = piece == 0
    first = np.flatnonzero(bad & cap)[0]
    for i, expect in ((first, True), (first - 3, False)):
        end_r = p[i, 0] + DISC_M * np.cos(tau[i])
        end_z = p[i, 2] + DISC_M * np.sin(tau[i])
        assert bool(end_z < sh.height(end_r) - 5e-5) == expect
    # independent of azimuth and placement
    T = np.eye(4)
    T[:3, :3] = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    T[:3, 3] = [0.3, -0.1, 0.05]
    placed = true_surface("brodie", T)
    c, s = np.cos(2.0), np.sin(2.0)
    q = p @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
    np.testing.assert_array_equal(placed.inaccessible(q @ T[:3, :3].T + T[:3, 3], DISC_M), bad)


def test_brodie_tilt_frees_the_brim_not_the_fillet_core():
    """Edge contact at a tilt up to alpha: the flat brim and the fillet within alpha of its ends are
    reachable (the disc rises away from the corner; the convex cap bending away frees a few degrees
    more at the cap's end); the fillet's middle stays out at 15 degrees (the disc would cut into the
    brim or the cap), and nothing of the 58 degree fillet at 30."""
    ts = true_surface("brodie")
    sh = ts.shape
    alpha = 15 * np.pi / 180
    L1 = sh.cap_radius_m * sh.cap_rad
    psi = np.linspace(0, sh.cap_rad, 581)                 # angle turned along the fillet
    p, _ = _meridian(sh, L1 + sh.fillet_radius_m * psi)
    bad = ts.inaccessible(p, DISC_M, tilt_rad=(0.0, alpha), gouge_tol_m=1e-6)
    margin = 3 * np.pi / 180   # the 1 um tolerance moves the boundaries by about sqrt(2 tol / rho_f) = 0.8 deg
    assert bad[(psi > alpha + 2 * margin) & (psi < sh.cap_rad - alpha - margin)].all()
    assert not bad[(psi < alpha - margin) | (psi > sh.cap_rad - alpha + margin)].any()
    brim, _ = _meridian(sh, np.linspace(L1 + sh.fillet_radius_m * sh.cap_rad + 1e-4,
                                        L1 + sh.fillet_radius_m * sh.cap_rad + sh.brim_m, 200))
    assert not ts.inaccessible(brim, DISC_M, tilt_rad=(0.0, alpha)).any()
    assert ts.inaccessible(brim, DISC_M).all()
    # a larger tilt frees more; a smaller disc frees more
    assert not ts.inaccessible(p, DISC_M, tilt_rad=(0.0, 30 * np.pi / 180), gouge_tol_m=1e-6).any()
    # a flat disc on the 10 mm concave radius sags R^2 / (2 rho_f): 0.0125 mm for R = 0.5 mm, within
    # the 0.05 mm tolerance; 0.2 mm for R = 2 mm
    assert not ts.inaccessible(p, 0.0005).any() and ts.inaccessible(p[10:-10], 0.002).all()


def test_accessibility_truth_only_for_the_concave_shape():
    with pytest.raises(ValueError, match="no accessibility ground truth"):
        true_surface("m1").inaccessible(np.zeros((1, 3)), DISC_M)


def test_brodie_accessible_discs_clear_the_exact_surface_in_3d(rng):
    """Independent of the meridian argument: for points the truth calls reachable at tilt 0, the
    whole flat disc (a polar grid in the tangent plane) stays above the exact surface (signed
    distance from ``closest``); for the unreachable ones some disc point is under it."""
    ts = true_surface("brodie")
    sh = ts.shape
    p, n, _, _ = ts.sample(150, rng)
    bad = ts.inaccessible(p, DISC_M, gouge_tol_m=5e-5)
    assert 30 < bad.sum() < 130
    rho, ang = np.meshgrid(np.linspace(0, DISC_M, 32), np.linspace(0, 2 * np.pi, 48, endpoint=False))
    e1 = np.cross(n, [0.0, 0.0, 1.0])
    e1[np.linalg.norm(e1, axis=1) < 1e-9] = [1.0, 0, 0]
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(n, e1)
    w = (rho * np.cos(ang)).ravel()[None, :, None] * e1[:, None] + (rho * np.sin(ang)).ravel()[None, :, None] * e2[:, None]
    disc = (p[:, None, :] + w).reshape(-1, 3)
    _, _, _, signed, on_rim = ts.closest(disc)
    below = ((signed < -6e-5) & ~on_rim & (np.hypot(disc[:, 0], disc[:, 1]) < sh.rim_radius_m)).reshape(len(p), -1)
    assert not below[~bad].any()
    assert below[bad].any(axis=1).mean() > 0.97       # the grid may miss a sliver near the boundary
