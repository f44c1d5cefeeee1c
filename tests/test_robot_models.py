"""Robot models: analytic FK against pinocchio and the public description files, IK round trips."""

from __future__ import annotations

import numpy as np
import pytest

from helmetcam.errors import InputError
from helmetcam.robot.models import list_robots, load_robot

ROBOTS = ["kuka_kr16_2", "abb_irb2400", "ur10e"]


def _rand_q(r, rng, n):
    return rng.uniform(r.q_min_rad, r.q_max_rad, (n, r.n_joints))


def test_list_robots_has_the_three():
    names = {r["name"]: r for r in list_robots()}
    for n in ROBOTS:
        assert names[n]["joints"] == 6
    assert names["kuka_kr16_2"]["controller"].startswith("KUKA KR C4")
    assert load_robot("abb_irb2400").default_post == "abb_rapid"
    assert load_robot("ur10e").default_post == "ur_script"


def test_unknown_robot_lists_installed():
    with pytest.raises(InputError) as e:
        load_robot("kuka_kr1000")
    assert "kuka_kr16_2" in str(e.value) and "ur10e" in str(e.value)


@pytest.mark.parametrize("name", ROBOTS)
def test_fk_matches_pinocchio(name, rng):
    r = load_robot(name)
    q = _rand_q(r, rng, 100)
    np.testing.assert_allclose(r.fk(q), r.fk_pin(q), atol=1e-12)
    assert r.fk(q[0]).shape == (1, 4, 4)


@pytest.mark.parametrize("name,ref", [("kuka_kr16_2", "kr16_2.urdf"), ("abb_irb2400", "irb2400.urdf")])
def test_fk_matches_ros_industrial_urdf(name, ref, shared_dir, rng):
    import pinocchio as pin
    m = pin.buildModelFromUrdf(str(shared_dir / "reference" / "robots" / ref))
    d = m.createData()
    fid = m.getFrameId("tool0")
    r = load_robot(name)
    q = _rand_q(r, rng, 50)
    for qi, T in zip(q, r.fk(q)):
        pin.framesForwardKinematics(m, d, qi)
        np.testing.assert_allclose(T, d.oMf[fid].homogeneous, atol=1e-9)


def _rpy(r, p, y):
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def test_ur10e_fk_matches_calibration_yaml(shared_dir, rng):
    """Chain of the UR description (base_link -> ... -> wrist_3_link from the kinematics yaml);
    our FK is in the controller base, which is ROS base_link rotated 180 deg about z."""
    yaml = pytest.importorskip("yaml")
    kin = yaml.safe_load((shared_dir / "reference" / "robots" / "ur10e_default_kinematics.yaml").read_text())["kinematics"]
    order = ["shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3"]
    r = load_robot("ur10e")
    Rz180 = np.diag([-1.0, -1.0, 1.0, 1.0])
    for q in _rand_q(r, rng, 30):
        T = Rz180.copy()                     # base_link -> base_link_inertia (= controller base)
        for qi, key in zip(q, order):
            k = kin[key]
            J = np.eye(4)
            J[:3, :3] = _rpy(k["roll"], k["pitch"], k["yaw"])
            J[:3, 3] = [k["x"], k["y"], k["z"]]
            Rq = np.eye(4)
            Rq[:2, :2] = [[np.cos(qi), -np.sin(qi)], [np.sin(qi), np.cos(qi)]]
            T = T @ J @ Rq
        T_base_flange = Rz180 @ T             # controller base = Rz(180) * base_link
        np.testing.assert_allclose(r.fk(q)[0], T_base_flange, atol=1e-6)


@pytest.mark.parametrize("name", ROBOTS)
def test_ik_all_branches_round_trip(name, rng):
    r = load_robot(name)
    q = _rand_q(r, rng, 300)
    T = r.fk(q)
    qs, ok = r.ik_all(T)
    assert qs.shape == (300, 8, 6) and ok.any(axis=1).all()
    T2 = r.fk(qs.reshape(-1, 6)).reshape(300, 8, 4, 4)
    assert np.abs(T2 - T[:, None])[ok].max() < 1e-9
    # the original configuration is one of the branches (up to 2 pi)
    d = np.abs((qs - q[:, None] + np.pi) % (2 * np.pi) - np.pi).max(axis=2)
    assert (d.min(axis=1) < 1e-7).all()
    # branch index and config bits agree where the branch is well defined
    bits = r.config_bits(qs.reshape(-1, 6)).reshape(300, 8)
    sing = r.singularity_measures(qs.reshape(-1, 6)).reshape(300, 8, 3)
    good = ok & (sing[..., 0] > 1e-3)
    assert ((bits >> 2) & 1 == (np.arange(8) & 1))[good].all()


def test_numeric_ik_converges_from_seed():
    r = load_robot("kuka_kr16_2")
    from helmetcam.robot.ik_numeric import ik_path
    q0 = r.q_home_rad + np.array([0.1, 0.1, -0.2, 0.3, 0.5, 0.2])
    qs = q0 + np.linspace(0, 1, 30)[:, None] * np.array([0.3, 0.2, 0.1, 0.2, 0.2, 0.4])
    q, ok = ik_path(r, r.fk(qs), q0)
    assert ok.all()
    assert np.abs(r.fk(q)[:, :3, 3] - r.fk(qs)[:, :3, 3]).max() < 1e-6
