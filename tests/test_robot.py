"""Robot stage: cell file, IK feasibility on a helmet path, one branch per pass, TOPP-RA limits."""

from __future__ import annotations

import numpy as np
import pytest

from helmetcam.errors import InfeasibleError, InputError
from helmetcam.robot import solve
from helmetcam.robot.cell import load_cell, parse_cell
from helmetcam.robot.placement import T_base_part, part_frame
from helmetcam.robot.testpath import ring_toolpath
from helmetcam.types import CONTACT


@pytest.fixture(scope="module")
def small_path():
    """Three latitude rings near the crown of the exact m1 helmet (2 mm / 5 mm, lifted transitions)."""
    return ring_toolpath("m1", max_rings=3)


def _placed(robot, path, x=1.0, z=0.6, tilt_deg=0.0):
    pf = part_frame(path)
    return load_cell(None, robot=robot).with_placement(T_base_part(x, z, np.deg2rad(tilt_deg)) @ pf.T_part_scan)


def test_sample_cell_file_parses(repo_dir):
    cell = load_cell(repo_dir / "samples" / "cell.toml")
    assert cell.robot.name == "kuka_kr16_2"
    assert cell.feed_mps == pytest.approx(0.02)
    np.testing.assert_allclose(cell.tool.T_flange_tcp[:3, 3], [0.06, 0, 0.22])       # the disc centre
    np.testing.assert_allclose(cell.T_flange_tcp[:3, 2], [1, 0, 0], atol=1e-12)   # disc axis along flange x
    # the sample cell tilts the disc 5-15 deg: the working TCP is the disc's edge, R further along
    # the flange axis (the disc frame's -x is the flange's +z)
    np.testing.assert_allclose(np.rad2deg([cell.tilt_min_rad, cell.tilt_max_rad]), [5, 15])
    np.testing.assert_allclose(cell.T_flange_tcp[:3, 3], [0.06, 0, 0.22 + cell.tool.disc_radius_m])
    assert cell.T_base_scan is None
    assert load_cell(repo_dir / "samples" / "cell.toml", robot="ur10e").robot.name == "ur10e"


@pytest.mark.parametrize("data,needle", [
    ({"process": {"feed_mm_s": "fast"}}, "feed_mm_s"),
    ({"process": {"feed_mm_s": -3}}, "feed_mm_s"),
    ({"tool": {"tcp_mm": [0, 0]}}, "tcp_mm"),
    ({"tool": {"colour": "red"}}, "colour"),
    ({"placement": {"rpy_deg": [0, 0, 0]}}, "xyz_mm"),
    ({"robot": "kuka_kr9000"}, "installed"),
    ({"tool": {"mass_kg": 40}}, "payload"),
])
def test_malformed_cell_names_the_key(data, needle):
    with pytest.raises(InputError) as e:
        parse_cell(data, "cell.toml")
    assert needle in str(e.value)


def test_bad_toml_file(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("robot = [unclosed")
    with pytest.raises(InputError, match="not valid TOML"):
        load_cell(p)


def test_solve_given_placement_is_exact_and_within_limits(small_path):
    cell = _placed("kuka_kr16_2", small_path)
    res = solve(small_path, cell)
    tr, r = res.trajectory, cell.robot
    assert len(tr) == len(small_path)
    # FK of the joints puts the TCP on the tool-path points with the tool axis along -normal
    T_tcp = r.fk(tr.q_rad) @ tr.T_flange_tcp
    T_bs = tr.T_base_scan
    p_want = small_path.positions_m @ T_bs[:3, :3].T + T_bs[:3, 3]
    assert np.abs(T_tcp[:, :3, 3] - p_want).max() < 1e-6
    z_want = -small_path.normals @ T_bs[:3, :3].T
    assert np.abs(T_tcp[:, :3, 2] - z_want).max() < 1e-6
    # within limits, one configuration per pass, time increasing
    assert (tr.q_rad >= r.q_min_rad).all() and (tr.q_rad <= r.q_max_rad).all()
    for p in range(small_path.n_passes):
        assert len(np.unique(tr.config[small_path.pass_index == p])) == 1
    assert tr.t_s[0] == 0 and (np.diff(tr.t_s) > 0).all()
    # grinding rows at the feed; the sampled trajectory within the joint limits (1 %)
    c = small_path.kind == CONTACT
    assert np.abs(tr.tcp_speed_mps[c] - small_path.feed_mps).max() < 0.01 * small_path.feed_mps
    t, q, qd, qdd, s = res.timing.sample(0.002)
    assert (np.abs(qd) <= 1.01 * r.qd_max_rad_s).all()
    assert (np.abs(qdd) <= 1.01 * r.qdd_max_rad_s2).all()
    summ = res.summary
    assert summ["feasibility"]["branch_changes_inside_passes"] == 0
    assert np.array(summ["cell"]["T_base_scan"]).shape == (4, 4)
    assert np.array(summ["cell"]["T_flange_tcp"]).shape == (4, 4)
    assert summ["cell"]["robot"] == "kuka_kr16_2" and summ["timing"]["cycle_time_s"] > tr.t_s[-1] * 0.99


def test_unreachable_placement_reports_points(small_path):
    cell = _placed("abb_irb2400", small_path, x=4.0)
    with pytest.raises(InfeasibleError) as e:
        solve(small_path, cell)
    f = e.value.failures
    assert f and f[0]["pass"] == 0 and f[0]["index"] == 0 and "reach" in f[0]["reason"]
    assert "pass 0 point 0" in str(e.value)


def test_config_bits_match_joint_signs(small_path):
    cell = _placed("ur10e", small_path, x=0.8, z=0.3)
    tr = solve(small_path, cell).trajectory
    assert ((tr.config >> 2) & 1 == (tr.q_rad[:, 4] < 0)).all()


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["kuka_kr16_2", "abb_irb2400", "ur10e"])
def test_automatic_placement_feasible(robot, small_path):
    res = solve(small_path, load_cell(None, robot=robot))
    pl = res.summary["cell"]["placement"]
    assert pl["automatic"] and res.summary["feasibility"]["feasible"]
    assert res.summary["feasibility"]["branch_changes_inside_passes"] == 0


def test_automatic_placement_keeps_the_table_above_a_floor_robots_base(small_path):
    """The UR's shoulder is low: placements whose table (clearance under the part) would sink
    below the base plane are raised, not just ranked last."""
    from helmetcam.robot import feasibility as F
    from helmetcam.robot.placement import FLOOR_GAP_M, auto_place
    cell = load_cell(None, robot="ur10e")
    ranked = auto_place(cell.robot, cell, small_path, F.reference_rotations(small_path))
    assert len(ranked) > 4
    for T, info in ranked:
        low = (small_path.positions_m @ T[:3, :3].T + T[:3, 3])[:, 2].min()
        assert low - cell.table_clearance_m >= FLOOR_GAP_M - 1e-9
    assert max(info["raised_above_floor_m"] for _, info in ranked) > 0.1   # the UR needed it


def test_joint_jumps_inside_a_pass_are_flagged_not_across_passes(small_path):
    from helmetcam.robot.solver import MAX_ROW_STEP_RAD, jump_failures
    n = len(small_path)
    q = np.zeros((n, 6))
    q[:, 0] = np.linspace(0, 0.5, n)                     # smooth motion: no failure
    assert jump_failures(q, small_path) == []
    kind, pi = np.asarray(small_path.kind), np.asarray(small_path.pass_index)
    inside = np.flatnonzero((kind[:-1] == CONTACT) & (kind[1:] == CONTACT) & (np.diff(pi) == 0))[20]
    across = np.flatnonzero(np.diff(pi) != 0)[0]
    q2 = q.copy()
    q2[inside + 1:, 3] += 2 * MAX_ROW_STEP_RAD            # a wrist jump between two points of one pass
    q2[across + 1:, 4] += 2 * MAX_ROW_STEP_RAD            # a big move between passes is allowed
    f = jump_failures(q2, small_path)
    assert [x["row"] for x in f] == [inside] and "jump" in f[0]["reason"]


def test_replans_reuse_the_candidates_and_plan_the_same(small_path, monkeypatch):
    # re-plans of one path and placement share the IK candidates through the cache; the plan
    # (with or without forbidden postures) is the same as computed afresh
    from helmetcam.robot import feasibility as F
    from helmetcam.robot.solver import plan_joints
    cell = _placed("kuka_kr16_2", small_path)
    T_bs = cell.T_base_scan
    fresh, _ = plan_joints(cell.robot, cell, small_path, T_bs)
    grid, _ = cell.tool_angles_rad()
    g = float(grid[np.argmin(np.abs(F._wrap(grid - fresh.gamma[3])))])
    forbid = {j: {(int(fresh.branch[j]), g)} for j in range(8)}      # the chosen postures at the start
    fresh_f, _ = plan_joints(cell.robot, cell, small_path, T_bs, forbid=forbid)
    assert not np.array_equal(fresh_f.q, fresh.q)                        # the forbid matters
    calls = []
    real = F.candidates
    monkeypatch.setattr(F, "candidates", lambda *a, **k: calls.append(1) or real(*a, **k))
    cache: dict = {}
    again, _ = plan_joints(cell.robot, cell, small_path, T_bs, cache=cache)
    again_f, _ = plan_joints(cell.robot, cell, small_path, T_bs, forbid=forbid, cache=cache)
    assert len(calls) == 1
    assert np.array_equal(again.q, fresh.q) and np.array_equal(again_f.q, fresh_f.q)


def test_a_pass_failing_between_the_programmes_rows_is_planned_again_alone(small_path, monkeypatch):
    # the decimated programme's plan fails at one row of pass 1 (made to, on every solve of the
    # whole path): that pass alone is planned again on every row, as it is on its own, and the
    # other passes keep the decimated plan
    from helmetcam.robot import feasibility as F
    from helmetcam.robot.solver import _subpath, plan_joints
    cell = _placed("kuka_kr16_2", small_path)
    T_bs, pi = cell.T_base_scan, small_path.pass_index
    R_ref = F.reference_rotations(small_path)
    base, _ = plan_joints(cell.robot, cell, small_path, T_bs, R_ref=R_ref, decimate=3)
    p1 = np.flatnonzero(pi == np.unique(pi)[1])
    alone, _ = plan_joints(cell.robot, cell, _subpath(small_path, p1), T_bs, R_ref=R_ref[p1], decimate=1)
    real, n = F.resolve, len(small_path)

    def failing(robot, cell_, tp, *a, **k):
        out = real(robot, cell_, tp, *a, **k)
        if len(tp) == n:
            out[2][p1[len(p1) // 2]] = F.Failure.OUT_OF_REACH
        return out
    monkeypatch.setattr(F, "resolve", failing)
    sizes, cands = [], F.candidates
    monkeypatch.setattr(F, "candidates", lambda robot, tp, *a, **k: sizes.append(len(tp)) or cands(robot, tp, *a, **k))
    plan, fails = plan_joints(cell.robot, cell, small_path, T_bs, R_ref=R_ref, decimate=3)
    assert not fails and len(sizes) == 2 and sizes[0] < n and sizes[1] == len(p1)   # decimated, then pass 1 only
    np.testing.assert_allclose(F._wrap(plan.q[p1] - alone.q), 0, atol=1e-9)
    rest = ~np.isin(np.arange(n), p1)
    np.testing.assert_allclose(F._wrap(plan.q[rest] - base.q[rest]), 0, atol=1e-9)
    assert np.array_equal(plan.branch[p1], alone.branch) and np.array_equal(plan.branch[rest], base.branch[rest])


def test_a_stretch_without_collision_free_postures_is_what_fails_not_the_avoidable_collisions(small_path,
                                                                                                 monkeypatch):
    # the first plan collides in passes 0 and 1; every posture of rows r0..r1 of pass 1 collides
    # (made to), those of pass 0 do not: the re-plan fails exactly at r0..r1 (the rows no chain from
    # either end of pass 1 reaches), naming pass 1's collision; pass 0's collision is avoided
    from helmetcam.robot import collision as CO
    from helmetcam.robot import feasibility as F
    from helmetcam.robot import solver as S
    cell = _placed("kuka_kr16_2", small_path)
    T_bs, pi = cell.T_base_scan, small_path.pass_index
    R_ref = F.reference_rotations(small_path)
    plan, _ = S.plan_joints(cell.robot, cell, small_path, T_bs, R_ref=R_ref)
    p0 = np.flatnonzero((pi == np.unique(pi)[0]) & small_path.is_contact)
    p1 = np.flatnonzero((pi == np.unique(pi)[1]) & small_path.is_contact)
    r0, r1 = int(p1[len(p1) // 2]), int(p1[len(p1) // 2 + 6])
    shape = (len(small_path), len(cell.tool_angles_rad()[0]), cell.robot.n_branches * len(cell.tilt_angles_rad()))

    def colliding(*a, **k):
        out = np.zeros(shape, bool)
        out[r0:r1 + 1] = True
        return out
    monkeypatch.setattr(S, "colliding_candidates", colliding)
    hit_rows = {int(p0[len(p0) // 2]): "collision link_6 vs part", r0 + 2: "collision tool_1 vs part"}
    # the configurations checked: the rows themselves (no points between them), each its own row
    monkeypatch.setattr(CO, "rows_to_check", lambda q, *a, **k: (q, np.arange(len(q))))
    monkeypatch.setattr(S, "off_part_points", lambda *a, **k: (np.zeros(0, int), np.zeros(0), np.zeros((0, 6))))
    monkeypatch.setattr(S, "_row_hits", lambda scene, qc, rows: [(r, w) for r, w in sorted(hit_rows.items())])
    out, fails = S.collision_free_plan(cell.robot, cell, small_path, T_bs, R_ref, plan, scene=None)
    assert out is None
    assert [f["row"] for f in fails] == list(range(r0, r1 + 1))
    assert all("tool_1 vs part" in f["reason"] and f["pass"] == pi[r0] for f in fails)


def test_failure_reason_names_the_grinder_body_when_it_took_the_last_postures(small_path):
    # a row dead because the postures inside the limits all hit the part says so (with the
    # other postures' reason after it); a row dead for the limits alone says only that
    from helmetcam.robot import feasibility as F
    from helmetcam.robot.solver import _failures_from_candidates
    from helmetcam.robot.models import load_robot
    robot = load_robot("kuka_kr16_2")
    N, K, B, J = 2, 3, 2, 6
    reason = np.full((N, K, B), 2, np.int8)
    reason[0, 0, :] = 6                                    # row 0: the only in-limit postures collide
    lim = np.full((N, K, B), 1, np.int8)
    cand = F.Candidates(q=np.zeros((N, K, B, J)), node_cost=np.full((N, K, B), np.inf), reason=reason,
                        limit_joint=lim, gammas=np.zeros(K), circular=True, T_flange=np.zeros((N, K, 4, 4)))
    f = _failures_from_candidates(robot, cand, small_path, rows=np.array([0, 1]))
    assert f[0]["reason"].startswith("the grinder body hits the part") and "joint limit (joint_a2)" in f[0]["reason"]
    assert f[1]["reason"] == "joint limit (joint_a2)"


def test_every_pass_without_a_chain_is_listed_at_its_chain_end():
    # random feasibility masks over 6 passes: the compiled per-pass check lists exactly the passes
    # that a brute-force chain search (a set of reachable states, row by row) cannot run, each at
    # the last row a chain reaches, and the programme fails exactly when one is listed
    from types import SimpleNamespace
    from helmetcam.robot import feasibility as F
    from helmetcam.robot.solver import broken_pass_rows
    rng = np.random.default_rng(3)
    N, K, B = 60, 5, 2
    pi = np.repeat(np.arange(6), 10)
    robot = SimpleNamespace(qd_max_rad_s=np.ones(1))
    n_broken = 0
    for circular in (True, False):
        for trial in range(20):
            ok = rng.random((N, K, B)) < 0.55
            node = np.where(ok, 0.0, np.inf)
            cand = F.Candidates(q=np.zeros((N, K, B, 1)), node_cost=node, reason=np.zeros((N, K, B), np.int8),
                                limit_joint=np.full((N, K, B), -1, np.int8), gammas=np.arange(K) * 0.1,
                                circular=circular, T_flange=None)
            expect = []
            for p in range(6):
                idx = np.flatnonzero(pi == p)
                reach = {(k, b) for k in range(K) for b in range(B) if ok[idx[0], k, b]}
                last = idx[0] if not reach else None
                for j in idx[1:]:
                    if last is not None:
                        break
                    nxt = set()
                    for (k, b) in reach:
                        for d in (-1, 0, 1):
                            kk = (k + d) % K if circular else k + d
                            if 0 <= kk < K and ok[j, kk, b]:
                                nxt.add((kk, b))
                    if not nxt:
                        last = j - 1
                    reach = nxt
                if last is not None:
                    expect.append(last)
            got = broken_pass_rows(cand, pi, None)
            assert got.tolist() == expect
            choice, _ = F.choose(robot, cand, pi)
            assert (choice is None) == bool(expect)
            n_broken += len(expect)
    assert n_broken > 10                       # the masks do break passes (and not all of them)


def test_unwind_keeps_passes_in_range_however_far_the_unwrapped_angle_drifts():
    # a wrist (range +-350 deg) turning 300 deg forward in each of 12 passes: unwrapped along the
    # path it drifts 10 turns; every pass still fits its range by whole turns, and does
    from types import SimpleNamespace
    from helmetcam.robot import feasibility as F
    deg = np.pi / 180
    robot = SimpleNamespace(q_min_rad=np.array([-170.0, -350.0]) * deg, q_max_rad=np.array([170.0, 350.0]) * deg)
    n_pass, n_row = 12, 31
    pi = np.repeat(np.arange(n_pass), n_row)
    a = np.concatenate([np.linspace(0, 300, n_row) + 300 * k for k in range(n_pass)]) * deg
    q = np.stack([np.zeros_like(a), F._wrap(a)], axis=1)
    out = F.unwind(robot, q, pi, 2 * deg)
    assert np.all(out[:, 1] >= -348 * deg - 1e-9) and np.all(out[:, 1] <= 348 * deg + 1e-9)
    np.testing.assert_allclose(F._wrap(out[:, 1] - q[:, 1]), 0, atol=1e-9)       # the same angles, whole turns
    steps = np.abs(np.diff(out[:, 1]))[np.diff(pi) == 0]
    assert steps.max() < 11 * deg                                                  # continuous inside each pass
    np.testing.assert_array_equal(out[:, 0], q[:, 0])                              # a short-range joint as it was


def test_limit_failures_take_the_rows_near_the_limit_of_a_pass_that_winds_past_it():
    from types import SimpleNamespace
    from helmetcam.robot.solver import LIMIT_SLACK_RAD, limit_failures
    from helmetcam.types import ToolPath
    deg = np.pi / 180
    robot = SimpleNamespace(q_min_rad=np.array([-185.0]) * deg, q_max_rad=np.array([185.0]) * deg,
                            joint_names=("joint_a1",))
    cell = SimpleNamespace(joint_margin_rad=2 * deg)
    a = np.r_[np.linspace(170.5, 190.5, 21), np.linspace(170.5, 182.5, 21)]   # pass 0 winds past, pass 1 does not
    pi = np.repeat([0, 1], 21).astype(np.int32)
    n = len(a)
    tp = ToolPath(np.zeros((n, 3)), np.tile([0, 0, 1.0], (n, 1)), np.tile([1.0, 0, 0], (n, 1)), pi, np.zeros(n, np.int8))
    rows = [f["row"] for f in limit_failures(robot, cell, a[:, None] * deg, tp)]
    lim = 183 - np.rad2deg(LIMIT_SLACK_RAD)
    assert rows == [int(i) for i in np.flatnonzero((pi == 0) & (a > lim))]
    assert [f["row"] for f in limit_failures(robot, cell, a[:, None] * deg, tp, slack_rad=0.0)] == \
        [int(i) for i in np.flatnonzero(a > 183)]


def _tiny_programme(seed, N, K, B, J):
    """A robot with two joint speeds, random candidate joints q (N, K, B, J) and node costs (N, K, B)."""
    from types import SimpleNamespace
    rng = np.random.default_rng(seed)
    robot = SimpleNamespace(qd_max_rad_s=np.array([1.0, 2.0]))
    return robot, rng.uniform(-1, 1, (N, K, B, J)), rng.uniform(0, 0.1, (N, K, B))


def test_compiled_choice_is_the_cheapest_chain_by_brute_force():
    # a tiny programme: 5 rows in two passes, 3 tool angles (not circular), 2 branches; every chain
    # that keeps the branch inside a pass and moves the angle by at most one step is enumerated
    import itertools
    from helmetcam.robot import feasibility as F
    N, K, B, J = 5, 3, 2, 2
    robot, q, node = _tiny_programme(8, N, K, B, J)
    node[2, 1, 0] = np.inf
    cand = F.Candidates(q=q, node_cost=node, reason=np.zeros((N, K, B), np.int8),
                        limit_joint=np.full((N, K, B), -1, np.int8), gammas=np.linspace(-1, 1, K), circular=False,
                        T_flange=None)
    pi = np.array([0, 0, 0, 1, 1])
    choice, fail = F.choose(robot, cand, pi)
    assert fail == -1

    def cost(states):
        c = node[0][states[0]]
        for i in range(1, N):
            (ka, ba), (kb, bb) = states[i - 1], states[i]
            step = np.max(np.abs(q[i, kb, bb] - q[i - 1, ka, ba]) / robot.qd_max_rad_s)
            if pi[i] != pi[i - 1]:
                c += step + F.W_GAMMA * abs(kb - ka) + F.W_FLIP * (ba != bb)
            elif ba != bb or abs(kb - ka) > 1:
                return np.inf
            else:
                c += step + F.W_GAMMA * abs(kb - ka)
            c += node[i][kb, bb]
        return c
    best = min(itertools.product(itertools.product(range(K), range(B)), repeat=N), key=cost)
    assert [tuple(s) for s in zip(choice.k, choice.b)] == list(best)
    assert choice.cost == pytest.approx(cost(best), rel=1e-6)


def test_the_tool_angle_turns_freely_only_on_the_off_part_moves():
    # the same brute force with row 2 -> 3 an off-part move (any tool angle step, same branch) and
    # row 1 -> 2 a plain one; the off-part row is the one whose programme rows are far apart
    import itertools
    from helmetcam.robot import feasibility as F
    N, K, B, J = 5, 4, 2, 2
    robot, q, node = _tiny_programme(11, N, K, B, J)
    node[2, 1:, :] = np.inf                  # row 2 only at angle 0, row 3 only at angle 3 (circular: 1 step)
    node[3, :3, :] = np.inf
    node[3, 3, 1] = np.inf
    pi = np.zeros(N, int)
    P = np.array([[0, 0, 0], [0.002, 0, 0], [0.004, 0, 0], [0.004, 0, 0.2], [0.006, 0, 0.2]])
    kind = np.array([0, 0, 1, 1, 1], np.int8)
    free = F.free_turn_rows(P, kind, pi)
    assert free.tolist() == [False, False, False, True, False]
    for circular in (False, True):
        cand = F.Candidates(q=q, node_cost=node, reason=np.zeros((N, K, B), np.int8),
                            limit_joint=np.full((N, K, B), -1, np.int8), gammas=np.linspace(-1, 1, K),
                            circular=circular, T_flange=None)
        assert F.choose(robot, cand, pi)[0] is None or circular     # angle 0 -> 3 is three steps, or one round
        choice, fail = F.choose(robot, cand, pi, free=free)
        assert fail == -1

        def dk(a, b):
            d = abs(a - b)
            return min(d, K - d) if circular else d

        def cost(states):
            c = node[0][states[0]]
            for i in range(1, N):
                (ka, ba), (kb, bb) = states[i - 1], states[i]
                if ba != bb or (not free[i] and dk(ka, kb) > 1):
                    return np.inf
                step = np.max(np.abs(q[i, kb, bb] - q[i - 1, ka, ba]) / robot.qd_max_rad_s)
                c += step + F.W_GAMMA * dk(ka, kb) + node[i][kb, bb]
            return c
        best = min(itertools.product(itertools.product(range(K), range(B)), repeat=N), key=cost)
        assert np.isfinite(cost(best))
        assert choice.cost == pytest.approx(cost(best), rel=1e-6)
        assert [tuple(s) for s in zip(choice.k, choice.b)] == list(best)


def test_leaving_out_a_broken_passs_gap_leaves_two_runnable_pieces():
    # random masks: for every pass without a chain, the pieces before and after the gap
    # (broken_pass_gaps, cut as gap_rows says) each have a chain of their own, and the gap is
    # never wider than the rows no chain from either end reaches
    from types import SimpleNamespace
    from helmetcam.robot import feasibility as F
    from helmetcam.robot.solver import broken_pass_gaps, broken_pass_rows, gap_rows
    rng = np.random.default_rng(5)
    N, K, B = 80, 5, 2
    pi = np.repeat(np.arange(4), 20)
    robot = SimpleNamespace(qd_max_rad_s=np.ones(1))

    def runnable(ok, rows, circular, free):
        if len(rows) == 0:
            return True
        c = F.Candidates(q=np.zeros((len(rows), K, B, 1)), node_cost=np.where(ok[rows], 0.0, np.inf),
                         reason=np.zeros((len(rows), K, B), np.int8), limit_joint=np.full((len(rows), K, B), -1, np.int8),
                         gammas=np.arange(K) * 0.1, circular=circular, T_flange=None)
        return F.choose(robot, c, np.zeros(len(rows), int), free=free[rows] & np.r_[False, np.diff(rows) == 1])[0] \
            is not None
    n_gaps = n_wide = 0
    for circular in (True, False):
        for trial in range(30):
            ok = rng.random((N, K, B)) < 0.6
            free = rng.random(N) < 0.1
            cand = F.Candidates(q=np.zeros((N, K, B, 1)), node_cost=np.where(ok, 0.0, np.inf),
                                reason=np.zeros((N, K, B), np.int8), limit_joint=np.full((N, K, B), -1, np.int8),
                                gammas=np.arange(K) * 0.1, circular=circular, T_flange=None)
            gaps = broken_pass_gaps(cand, pi, None, free)
            assert gaps[:, 0].tolist() == broken_pass_rows(cand, pi, None, free).tolist()
            for a, b in gaps:
                p = pi[a]
                idx = np.flatnonzero(pi == p)
                cut = gap_rows(np.arange(N), np.array([[a, b]]))
                assert runnable(ok, idx[idx < cut.min()], circular, free)
                assert runnable(ok, idx[idx > cut.max()], circular, free)
                n_gaps += 1
                n_wide += b > a + 1
    assert n_gaps > 20 and n_wide > 0


# ----------------------------------------------------------------------------- tool tilt
@pytest.mark.parametrize("tilt,needle", [
    ([-5, 10], "tilt_deg"), ([0, 50], "tilt_deg"), ([20, 10], "tilt_deg"), ([5], "tilt_deg"), ("15", "tilt_deg"),
])
def test_bad_tilt_range_is_a_one_line_input_error(tilt, needle):
    with pytest.raises(InputError) as e:
        parse_cell({"process": {"tilt_deg": tilt}}, "cell.toml")
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_tilt_range_and_the_working_tcp():
    flat = parse_cell({"process": {"tilt_deg": [0, 0]}}, "c")
    assert not flat.tilted and flat.T_flange_tcp is flat.tool.T_flange_tcp
    np.testing.assert_array_equal(flat.tilt_angles_rad(), [0.0])
    # the built-in default: flat where that fits, up to 15 deg in 5 deg steps where it helps
    default = parse_cell({}, "c")
    assert default.tilted and load_cell(None).tilted
    np.testing.assert_allclose(np.rad2deg(default.tilt_angles_rad()), [0, 5, 10, 15])
    c = parse_cell({"process": {"tilt_deg": [0, 15], "tilt_step_deg": 4}}, "c")
    np.testing.assert_allclose(np.rad2deg(c.tilt_angles_rad()), [0, 3.75, 7.5, 11.25, 15])
    # the working TCP: the disc rim point at -R along the disc frame's x, same orientation
    T_disc_tcp = np.linalg.inv(c.tool.T_flange_tcp) @ c.T_flange_tcp
    np.testing.assert_allclose(T_disc_tcp[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T_disc_tcp[:3, 3], [-c.tool.disc_radius_m, 0, 0], atol=1e-12)
    s = c.summary()
    assert s["tilt_deg"] == pytest.approx([0.0, 15.0]) and np.allclose(s["T_flange_disc"], c.tool.T_flange_tcp)


def test_tilt_candidates_fold_tilt_into_the_branch_axis(small_path):
    from dataclasses import replace
    from helmetcam.robot import feasibility as F
    cell = replace(_placed("kuka_kr16_2", small_path), tilt_min_rad=np.deg2rad(5), tilt_max_rad=np.deg2rad(15))
    tilts = cell.tilt_angles_rad()
    cand = F.candidates(cell.robot, small_path, cell, cell.T_base_scan)
    B = cell.robot.n_branches
    N, K = len(small_path), len(cand.gammas)
    assert cand.q.shape[:3] == (N, K, len(tilts) * B)
    z_n = -small_path.normals @ cell.T_base_scan[:3, :3].T
    for t, alpha in enumerate(tilts):
        for b in range(B):
            ok = np.isfinite(cand.node_cost[:, :, t * B + b])
            if not ok.any():
                continue
            T = cell.robot.fk(cand.q[:, :, t * B + b][ok]) @ cell.T_flange_tcp
            ang = np.arccos(np.clip(np.sum(T[:, :3, 2] * np.repeat(z_n[:, None], K, 1)[ok], axis=1), -1, 1))
            np.testing.assert_allclose(ang, alpha, atol=1e-7)


def test_tilted_solution_keeps_the_disc_edge_on_the_path(small_path):
    """FK of the chosen joints: the working TCP (the disc's edge) on the path point, the tool axis at
    the reported per-pass tilt from the normal, the disc centre R from the point and R sin(alpha)
    above the tangent plane (the disc rises away from the part), the feed at the contact point."""
    from dataclasses import replace
    cell = replace(_placed("kuka_kr16_2", small_path), tilt_min_rad=np.deg2rad(5), tilt_max_rad=np.deg2rad(15))
    res = solve(small_path, cell)
    tr, r = res.trajectory, cell.robot
    np.testing.assert_allclose(tr.T_flange_tcp, cell.T_flange_tcp)
    T_bs = tr.T_base_scan
    p = small_path.positions_m @ T_bs[:3, :3].T + T_bs[:3, 3]
    z_n = -small_path.normals @ T_bs[:3, :3].T
    T_tcp = r.fk(tr.q_rad) @ tr.T_flange_tcp
    assert np.abs(T_tcp[:, :3, 3] - p).max() < 1e-6
    tilt = res.summary["feasibility"]["tilt_deg"]
    row_tilt = np.deg2rad([tilt["per_pass"][str(i)] for i in small_path.pass_index])
    ang = np.arccos(np.clip(np.sum(T_tcp[:, :3, 2] * z_n, axis=1), -1, 1))
    np.testing.assert_allclose(ang, row_tilt, atol=1e-6)
    assert 5 - 1e-9 <= tilt["min"] <= tilt["max"] <= 15 + 1e-9
    centre = (r.fk(tr.q_rad) @ cell.tool.T_flange_tcp)[:, :3, 3]
    R = cell.tool.disc_radius_m
    np.testing.assert_allclose(np.linalg.norm(centre - p, axis=1), R, atol=1e-6)
    np.testing.assert_allclose(np.sum((centre - p) * -z_n, axis=1), R * np.sin(row_tilt), atol=1e-6)
    c = small_path.kind == CONTACT
    assert np.abs(tr.tcp_speed_mps[c] - small_path.feed_mps).max() < 0.01 * small_path.feed_mps
    assert res.summary["cell"]["tilt_deg"] == pytest.approx([5.0, 15.0])
    # a fixed tilt is used everywhere
    fixed = solve(small_path, replace(cell, tilt_min_rad=np.deg2rad(20), tilt_max_rad=np.deg2rad(20)))
    assert fixed.summary["feasibility"]["tilt_deg"]["min"] == pytest.approx(20.0)
    assert fixed.summary["feasibility"]["tilt_deg"]["max"] == pytest.approx(20.0)


def test_tilt_0_0_is_the_face_contact_model(small_path):
    # tilt [0, 0]: the disc face centred on the path point, the tool axis along -normal, no tilt
    # reported; the same as a cell made without any tilt
    from dataclasses import replace
    base = _placed("kuka_kr16_2", small_path)
    zero = parse_cell({"process": {"tilt_deg": [0, 0]}}, "c").with_placement(base.T_base_scan)
    none = replace(base, tilt_min_rad=0.0, tilt_max_rad=0.0)
    a, b = solve(small_path, none), solve(small_path, zero)
    np.testing.assert_array_equal(a.trajectory.q_rad, b.trajectory.q_rad)
    np.testing.assert_array_equal(b.trajectory.T_flange_tcp, zero.tool.T_flange_tcp)
    T_bs = b.trajectory.T_base_scan
    T_tcp = zero.robot.fk(b.trajectory.q_rad) @ b.trajectory.T_flange_tcp
    assert np.abs(T_tcp[:, :3, 3] - (small_path.positions_m @ T_bs[:3, :3].T + T_bs[:3, 3])).max() < 1e-6
    np.testing.assert_allclose(np.sum(T_tcp[:, :3, 2] * (-small_path.normals @ T_bs[:3, :3].T), axis=1), 1.0,
                               atol=1e-9)
    assert "tilt_deg" not in b.summary["feasibility"] and "tilt_deg" not in b.summary["cell"]


def test_bad_tilt_on_the_command_line_exits_2_and_writes_nothing(tmp_path, repo_dir, capsys):
    from helmetcam.cli import main
    cell = tmp_path / "cell.toml"
    cell.write_text("[process]\ntilt_deg = [15, 5]\n")
    out = tmp_path / "out"
    assert main(["run", str(repo_dir / "samples" / "demo_helmet.ply"), "-o", str(out), "--cell", str(cell)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "tilt_deg" in err[-1] and err[-1].startswith("helmetcam: error:")
    assert not out.exists()


def test_programs_of_a_tilted_run_write_the_tilted_poses(small_path):
    """The post-processors take the targets from the joints: positions on the path, the tool axis
    at the chosen tilt from the normal; KRL and its round trip (read back, FK of the joints) agree."""
    from dataclasses import replace
    from postprocessors.base import PostJob
    from postprocessors.registry import load
    from postprocessors.roundtrip import round_trip
    cell = replace(_placed("kuka_kr16_2", small_path), tilt_min_rad=np.deg2rad(10), tilt_max_rad=np.deg2rad(10))
    res = solve(small_path, cell)
    job = PostJob.from_stages(small_path, res.trajectory, res.summary["cell"], robot_model=cell.robot)
    T_bs = res.trajectory.T_base_scan
    z_n = -small_path.normals @ T_bs[:3, :3].T
    ang = np.degrees(np.arccos(np.clip(np.sum(job.T_base_tcp[:, :3, 2] * z_n, axis=1), -1, 1)))
    np.testing.assert_allclose(ang, 10.0, atol=1e-5)
    np.testing.assert_allclose(job.T_base_tcp[:, :3, 3], small_path.positions_m @ T_bs[:3, :3].T + T_bs[:3, 3],
                               atol=1e-9)
    np.testing.assert_allclose(job.T_flange_tcp, cell.T_flange_tcp)
    post = load("kuka_krl")
    pf = post.render(job)
    rt = round_trip(post, job, pf, robot=cell.robot, fk_all=True)
    assert rt.ok, rt.problems
    # the tool written is the disc's edge: TCP 62.5 mm further along the flange axis than the centre
    assert "Z 282.5000" in pf.files[pf.main]
    # every contact pass header names the tilt, the transitions' do not
    text = "\n".join(pf.files.values())
    heads = [ln for ln in text.splitlines() if ln.lstrip().startswith(";") and " contact from " in ln]
    assert len(heads) >= small_path.n_passes and all(ln.endswith(", tool tilt 10.0 deg") for ln in heads)
    assert not any("tilt" in ln for ln in text.splitlines() if " transition from " in ln)
    flat = PostJob.from_stages(small_path, res.trajectory, {k: v for k, v in res.summary["cell"].items()
                                                            if k != "tilt_deg"}, robot_model=cell.robot, use_fk=False)
    assert flat.tilt_rad is None and "tool tilt" not in "\n".join(post.render(flat).files.values())
    # a trajectory whose axis leaves the tilt range is refused
    with pytest.raises(InputError, match="tool axis"):
        PostJob.from_stages(small_path, res.trajectory, dict(res.summary["cell"], tilt_deg=[0.0, 5.0]),
                            robot_model=cell.robot)


def test_approach_and_retract_moves_are_collision_checked(small_path):
    # the lift off the first point along its normal, checked with the collision scene: clear in the
    # plain cell; with a plate across the lift line every lift length collides and the move is a failure
    from helmetcam.robot import collision as CO
    from helmetcam.robot.solver import LIFT_SCALES, checked_lift, plan_joints
    cell = _placed("kuka_kr16_2", small_path)
    robot, T = cell.robot, cell.T_base_scan
    plan, fails = plan_joints(robot, cell, small_path, T)
    assert plan is not None and not fails
    c = small_path.is_contact
    P = small_path.positions_m @ T[:3, :3].T + T[:3, 3]
    N = small_path.normals @ T[:3, :3].T
    table_z = float(P[c, 2].min()) - 0.35
    scene = CO.build_scene(robot, cell, P[c], N[c], table_z)
    for row in (0, len(small_path) - 1):
        q, lift, fail = checked_lift(robot, cell, plan, row, 0.02, N[row], scene)
        assert fail is None and lift == pytest.approx(0.02)
        tcp = (np.asarray(robot.fk(np.stack([plan.q[row], q]))).reshape(-1, 4, 4) @ cell.T_flange_tcp)[:, :3, 3]
        np.testing.assert_allclose(tcp[1] - tcp[0], 0.02 * N[row], atol=1e-6)
    u = np.cross(N[0], [1.0, 0, 0] if abs(N[0][0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(N[0], u)
    g = np.linspace(-0.12, 0.12, 25)
    r2 = g[:, None] ** 2 + g[None, :] ** 2                   # a shallow cap (radius 0.3 m) over the point
    plate = P[0] + (0.06 - r2 / 0.6)[:, :, None] * N[0] + g[:, None, None] * u + g[None, :, None] * v
    plate = plate.reshape(-1, 3)
    blocked = CO.build_scene(robot, cell, plate, np.tile(N[0], (len(plate), 1)), table_z)
    q, lift, fail = checked_lift(robot, cell, plan, 0, 0.02, N[0], blocked)
    assert q is None and lift == 0.0 and fail["row"] == 0
    assert fail["reason"].startswith("approach move off the part: collision") and len(LIFT_SCALES) == 3
    assert checked_lift(robot, cell, plan, 0, 0.0, N[0], blocked) == (None, 0.0, None)   # no lift: no move


def test_every_colliding_row_is_named_once_however_many_configurations_collide(small_path):
    # 400 rows of three configurations each, the first row's posture (the grinder body through a
    # plate over the first point) at every second configuration: each of the 400 rows is named once,
    # at its first colliding configuration (a check that stops after a few hundred hits would name
    # only the first rows, and the partial program would learn the rest round by round)
    from helmetcam.robot import collision as CO
    from helmetcam.robot.solver import _row_hits, plan_joints
    cell = _placed("kuka_kr16_2", small_path)
    robot, T = cell.robot, cell.T_base_scan
    plan, _ = plan_joints(robot, cell, small_path, T)
    P = small_path.positions_m @ T[:3, :3].T + T[:3, 3]
    N = small_path.normals @ T[:3, :3].T
    u = np.cross(N[0], [1.0, 0, 0] if abs(N[0][0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(N[0], u)
    g = np.linspace(-0.12, 0.12, 25)
    r2 = g[:, None] ** 2 + g[None, :] ** 2                   # a shallow cap over the first point
    plate = (P[0] + (0.06 - r2 / 0.6)[:, :, None] * N[0] + g[:, None, None] * u + g[None, :, None] * v).reshape(-1, 3)
    scene = CO.build_scene(robot, cell, plate, np.tile(N[0], (len(plate), 1)), float(P[:, 2].min()) - 0.35)
    q_hit = plan.q[0]
    q_free = q_hit + np.r_[np.pi / 2, np.zeros(len(q_hit) - 1)]     # the arm swung away from the part
    assert len(CO.colliding(scene, q_hit[None])) == 1 and len(CO.colliding(scene, q_free[None])) == 0
    M = 1200
    qc = np.where((np.arange(M) % 2 == 1)[:, None], q_hit, q_free)
    rows = np.arange(M) // 3
    hits = _row_hits(scene, qc, rows)
    assert [rows[i] for i, _ in hits] == list(range(400))
    assert [i for i, _ in hits] == [r * 3 + (1 if r % 2 == 0 else 0) for r in range(400)]
    assert all(w.startswith("collision ") and w.endswith(" vs part") for _, w in hits)


def test_tool_angle_turns_at_a_steady_rate_per_millimetre_where_the_row_spacing_changes():
    """Lead rows 1.5 mm apart before contact rows 2 mm apart (as ``toolpath`` makes them): the tool
    angle, given at every fourth row, is spread and smoothed in the path length, so it turns by the
    same angle per mm on both; per row it would turn 4/3 faster on the lead rows (a kink in the
    joint path at the touch-down that TOPP-RA pays for with speed)."""
    from helmetcam.robot import feasibility as F
    from helmetcam.robot.solver import _spread_angles
    steps = np.r_[np.full(6, 1.5e-3), np.full(30, 2e-3)]
    x = np.r_[0.0, np.cumsum(steps)]
    P = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    n = len(P)
    pi = np.zeros(n, np.int64)
    kind = np.r_[np.ones(6, np.int8), np.zeros(n - 6, np.int8)]
    u = F.row_coordinate(P, pi, kind)
    assert np.allclose(u, x / 2e-3)                        # row units of the contact step
    rows = np.r_[np.arange(0, n, 4), n - 1]
    rate = np.radians(2.0) / 1e-3                          # 2 deg per mm
    g = _spread_angles(rate * x[rows], rows, pi, n, False, u)
    assert np.allclose(np.diff(g) / steps, rate)
    gs = F.smooth_angles_raw(g, pi, 1.0, u)                 # linear in length: kept (away from the ends)
    assert np.allclose(np.diff(gs)[3:-3] / steps[3:-3], rate, rtol=1e-2)
    # the row-index forms turn at a rate per row instead
    g_row = _spread_angles(rate * x[rows], rows, pi, n, False)
    assert not np.allclose(np.diff(g_row) / steps, rate, rtol=0.05)


def test_contact_waypoints_turn_the_tool_evenly_along_the_curve():
    """The waypoints inside contact segments are on the TCP curve through the rows with the tool
    rotation splined in the curve's arc length (``waypoints._arc_lengths``, exact on a circle): on
    a circle with rows at uneven angles and the tool turning with the tangent, the rotation at
    every point is the one of its place on the circle."""
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import Rotation

    from helmetcam.robot.waypoints import _arc_lengths
    th = np.cumsum(np.r_[0.0, np.tile([0.02, 0.035], 10)])
    r = 0.05
    P = np.stack([r * np.cos(th), r * np.sin(th), np.zeros_like(th)], axis=1)
    c = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    spl = CubicSpline(c, P)
    cq = np.linspace(c[0], c[-1], 101)
    a, aq = _arc_lengths(spl, c, cq)
    assert np.allclose(a, r * th, rtol=0, atol=2e-7)
    assert np.allclose(aq, r * np.arctan2(spl(cq)[:, 1], spl(cq)[:, 0]) % (2 * np.pi), rtol=0, atol=2e-7)
    from scipy.spatial.transform import RotationSpline
    Rq = RotationSpline(a, Rotation.from_euler("z", th[:, None]))(aq)
    ang_q = Rq.as_euler("zyx")[:, 0]
    assert np.allclose(np.unwrap(ang_q), aq / r, atol=2e-4)
