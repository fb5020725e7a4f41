"""Pose planning: geometry, rank-3 criterion updates, DETMAX, feasibility of plans, ordering, CLI."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from viscal.capture.configs import read_configs
from viscal.cli import main
from viscal.plan import design
from viscal.plan.candidates import Workspace, check, generate, usable
from viscal.plan.geometry import segment_distance
from viscal.plan.order import order_path, path_cost
from viscal.plan.planner import PlanOptions, plan
from viscal.robots import load_robot

coords = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
vec = st.tuples(coords, coords, coords).map(np.array)


@pytest.fixture(scope="module")
def model():
    return load_robot("robonaut-a")


@pytest.fixture(scope="module")
def pool(model):
    return generate(model, 400, np.random.default_rng(3))


# ----- geometry ------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(vec, vec, vec, vec, st.booleans())
# a segment shorter than 1e-6 m used to count as the point p1, losing its other end
@example(np.array([0.0, 0.0, 1.192092896e-07]), np.zeros(3), np.zeros(3), np.zeros(3), False)
@example(np.zeros(3), np.array([1e-8, 0.0, 0.0]), np.array([1e-8, 1.0, 0.0]),
         np.array([1e-8, -1.0, 0.0]), False)
def test_segment_distance_matches_dense_sampling(p1, q1, p2, q2, degenerate):
    if degenerate:
        q2 = p2.copy()  # a point against a segment
    d = float(segment_distance(p1, q1, p2, q2))
    s = np.linspace(0, 1, 301)
    a = p1 + s[:, None] * (q1 - p1)
    b = p2 + s[:, None] * (q2 - p2)
    sampled = np.min(np.linalg.norm(a[:, None] - b[None], axis=2))
    step = (np.linalg.norm(q1 - p1) + np.linalg.norm(q2 - p2)) / 300
    assert d <= sampled + 1e-9
    assert sampled <= d + step + 1e-9


def test_segment_distance_broadcasts():
    p = np.zeros((4, 1, 3))
    q = np.zeros((4, 1, 3))
    q[..., 0] = 1.0
    a = np.array([[0.5, 1.0, 0.0], [2.0, 0.0, 0.0]])
    b = a + np.array([0.0, 0.0, 1.0])
    d = segment_distance(p, q, a, b)
    assert d.shape == (4, 2)
    np.testing.assert_allclose(d[0], [1.0, 1.0])


# ----- criteria ------------------------------------------------------------------------------
def _spd_and_blocks(seed: int, f: int, c: int):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3 * f, f))
    m = a.T @ a + 0.1 * np.eye(f)
    return m, rng.normal(size=(c, 3, f))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(3, 12))
def test_rank3_determinant_lemma_equals_direct_determinant(seed, f):
    m, blocks = _spd_and_blocks(seed, f, 6)
    minv = np.linalg.inv(m)
    gains = design.add_gains_d(minv, blocks)
    ld = np.linalg.slogdet(m)[1]
    direct = [np.linalg.slogdet(m + b.T @ b)[1] - ld for b in blocks]
    np.testing.assert_allclose(gains, direct, rtol=1e-7, atol=1e-8)
    # removing a block from M + J^T J gives back M
    b = blocks[0]
    m2 = m + b.T @ b
    loss = design.remove_losses_d(np.linalg.inv(m2), blocks[:1])[0]
    assert loss == pytest.approx(ld - np.linalg.slogdet(m2)[1], rel=1e-7, abs=1e-8)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(3, 10))
def test_i_criterion_woodbury_update_equals_direct(seed, f):
    m, blocks = _spd_and_blocks(seed, f, 5)
    w = design.information(blocks) / len(blocks)
    minv = np.linalg.inv(m)
    got = design.i_changes(minv, w, blocks, 1.0)
    base = design.i_value(m, w)
    direct = [design.i_value(m + b.T @ b, w) - base for b in blocks]
    np.testing.assert_allclose(got, direct, rtol=1e-6, atol=1e-9)


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from(design.CRITERIA))
def test_exchange_never_decreases_the_criterion(seed, criterion):
    rng = np.random.default_rng(seed)
    f, c, n = 5, 40, 4
    blocks = rng.normal(size=(c, 3, f)) * rng.uniform(0.2, 2.0, size=(c, 1, 1))
    start = list(rng.choice(c, n, replace=False))
    res = design.detmax(blocks, start, criterion, max_excursion=2)
    assert res.value >= res.greedy_value
    assert all(b > a for a, b in zip(res.history, res.history[1:]))
    assert len(res.chosen) == n and len(set(res.chosen)) == n
    st_ = design._State(blocks, design.criterion_name(criterion), 1e-9, chosen=list(res.chosen))
    assert st_.value() == pytest.approx(res.value, rel=1e-9, abs=1e-12)


def test_detmax_reaches_the_exhaustive_optimum_on_a_small_problem():
    rng = np.random.default_rng(7)
    blocks = rng.normal(size=(12, 3, 4))
    best = max(design.value(design.information(blocks[list(s)]), "D")
               for s in itertools.combinations(range(12), 3))
    start = design.greedy(blocks, 3)
    res = design.detmax(blocks, start, "D", max_excursion=3)
    assert res.value == pytest.approx(best, rel=1e-9)


def test_approximate_d_design_finds_the_known_optimum_of_quadratic_regression():
    # y = b0 + b1 x + b2 x^2 on [-1, 1]: the D-optimal design puts 1/3 at -1, 0 and 1,
    # with det M = 4/27 (Kiefer-Wolfowitz); rows of one equation each
    x = np.linspace(-1, 1, 41)
    blocks = np.stack([np.ones_like(x), x, x ** 2], axis=1)[:, None, :]
    a = design.approximate(blocks, "D", rtol=1e-5)
    assert a.value == pytest.approx(math.log(4 / 27), abs=1e-4)
    assert a.value <= a.bound <= a.value + 3e-5
    support = np.flatnonzero(a.weights > 0.01)
    np.testing.assert_array_equal(x[support], [-1.0, 0.0, 1.0])
    np.testing.assert_allclose(a.weights[support], 1 / 3, atol=1e-3)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from(["D", "I"]), st.integers(3, 12))
def test_approximate_bound_holds_for_every_exact_design(seed, criterion, n):
    """The certified bound is never beaten: not by DETMAX, not by random designs."""
    rng = np.random.default_rng(seed)
    f, c = 5, 60
    blocks = rng.normal(size=(c, 3, f)) * rng.uniform(0.2, 2.0, size=(c, 1, 1))
    a = design.approximate(blocks, criterion)
    w = design.information(blocks) / c
    designs = [design.detmax(blocks, design.greedy(blocks, n), criterion).chosen]
    designs += [list(rng.choice(c, n, replace=False)) for _ in range(20)]
    for chosen in designs:
        m = design.information(blocks[chosen])
        if criterion == "D":
            assert design.value(m, "D") <= f * math.log(n) + a.bound + 1e-9
        else:
            assert -design.i_value(m, w) * n >= a.bound - 1e-9
        assert 0.0 <= a.efficiency(m, n, w) <= 1.0
    # DETMAX comes close to the approximate optimum on such a problem
    m = design.information(blocks[designs[0]])
    assert a.efficiency(m, n, w) > 0.6


def test_approximate_refuses_o3():
    from viscal.errors import CalibrationError
    with pytest.raises(CalibrationError, match="D or I"):
        design.approximate(np.ones((3, 3, 2)), "O3")


def test_unknown_criterion_is_a_calibration_error():
    from viscal.errors import CalibrationError
    with pytest.raises(CalibrationError, match="criterion"):
        design.criterion_name("A-optimal")


# ----- candidates and plans ----------------------------------------------------------------------
def test_candidates_pass_every_check_and_the_limits(model, pool):
    ws = Workspace()
    lo = model.joint_limits[:, 0] + ws.margin
    hi = model.joint_limits[:, 1] - ws.margin
    assert np.all((pool.q >= lo) & (pool.q <= hi))
    assert usable(model, pool.q).all()
    assert pool.drawn > len(pool) and 0 < sum(pool.rejected.values()) <= pool.drawn - len(pool)


def test_checks_reject_what_they_should(model):
    rng = np.random.default_rng(0)
    lo, hi = model.joint_limits.T
    q = rng.uniform(lo, hi, size=(20_000, len(lo)))
    c = check(model, q)
    # fixture in view <=> in the camera's field of view, in range (recomputed here)
    eye = model.predict(q).points
    inside = (eye[:, 2] > 0.35) & (eye[:, 2] < 1.2)
    assert not np.any(c["view"] & ~inside)
    # facing: passing poses see the ball from its outer side
    ok = c["view"] & c["facing"]
    assert ok.any() and (c["view"] & ~c["facing"]).any()
    # the limits check catches a configuration outside the range
    bad = q[:1].copy()
    bad[0, 0] = model.joint_limits[0, 1] + 0.1
    assert not check(model, bad)["limits"][0]
    # a torso filling the workspace makes every pose collide
    big = Workspace(body=(__import__("viscal.plan.geometry", fromlist=["Capsule"]).Capsule(
        "wall", (0.0, -2.0, 0.0), (0.0, 2.0, 0.0), 5.0),))
    assert not check(model, q[ok][:50], big)["collision"].any()
    # a huge arm radius hides the ball behind the arm more often
    fat = Workspace(link_radius=0.3, hand_radius=0.3)
    assert check(model, q[ok], fat)["occlusion"].sum() < check(model, q[ok])["occlusion"].sum()


def test_plan_respects_limits_visibility_and_beats_random(model, pool):
    p = plan(model, "full", 25, PlanOptions(seed=1), candidates=pool)
    assert p.q.shape == (25, len(model.joint_names))
    assert usable(model, p.q).all()
    assert len(set(p.candidate_index.tolist())) == 25
    np.testing.assert_array_equal(p.q, pool.q[p.candidate_index])
    assert p.result.value >= p.result.greedy_value
    assert p.predicted.rms_error < p.random_predicted.rms_error
    assert p.motion_ordered <= p.motion_selected
    meta = p.meta()
    assert meta["predicted"]["sigma"]["arm.wrist_pitch.theta"] > 0
    assert meta["predicted"]["noise"] == 0.01
    # the limits: no plan beats the approximate optimum; this one comes close
    assert 0.9 < meta["criterion"]["efficiency"] <= 1.0
    best = meta["predicted"]["best_possible_rms_error_vs_truth"]
    assert 0.9 * p.predicted.rms_error < best <= p.predicted.rms_error
    assert 1.0 < meta["predicted"]["random_ratio_ceiling"] < meta["predicted"]["random_ratio_ceiling_at_n"]


def test_plan_adds_to_configurations_already_measured(model, pool):
    given = pool.q[:12]
    alone = plan(model, "full", 10, PlanOptions(bound=False), candidates=pool)
    topped = plan(model, "full", 10, PlanOptions(bound=False), candidates=pool, given=given)
    assert topped.limits is None and len(topped.q) == 10
    # the prediction is for the given and the planned together: better than either alone
    assert topped.predicted.rms_error < alone.predicted.rms_error
    # and the planner chose for the combination: better than the plan made without them
    from viscal.plan.planner import identifiable_blocks, jacobian_blocks, predict
    b = identifiable_blocks(model, topped.selection, pool.q)
    g = jacobian_blocks(model, b.selection, given)
    naive = predict(np.concatenate([g, b.blocks[alone.candidate_index]]), b.blocks,
                    b.selection, 0.01).rms_error
    assert topped.predicted.rms_error <= naive * 1.001
    # fewer than the minimum is fine when the given configurations make up the rest
    plan(model, "full", 1, PlanOptions(bound=False), candidates=pool, given=pool.q[:12])


def test_plan_refuses_too_few_configurations(model, pool):
    from viscal.errors import CalibrationError
    with pytest.raises(CalibrationError, match="at least"):
        plan(model, "full", 3, candidates=pool)


@pytest.mark.parametrize("criterion", ["O3", "O5", "I"])
def test_other_criteria_plan(model, pool, criterion):
    p = plan(model, "daily", 12, PlanOptions(criterion=criterion), candidates=pool)
    assert p.result.value >= p.result.greedy_value
    assert usable(model, p.q).all()


# ----- ordering ---------------------------------------------------------------------------------
def test_ordering_recovers_a_line_and_is_a_permutation():
    rng = np.random.default_rng(1)
    t = np.linspace(0, 3, 30)
    q = np.stack([t, 0.5 * t], axis=1)
    shuffled = rng.permutation(30)
    order = order_path(q[shuffled], start=np.array([-0.1, -0.05]))
    assert sorted(order.tolist()) == list(range(30))
    assert path_cost(q[shuffled], order, np.array([-0.1, -0.05])) == pytest.approx(3.1)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10_000))
def test_ordering_never_longer_than_the_given_order(seed):
    q = np.random.default_rng(seed).uniform(-2, 2, size=(25, 4))
    start = np.zeros(4)
    order = order_path(q, start)
    assert sorted(order.tolist()) == list(range(25))
    assert path_cost(q, order, start) <= path_cost(q, np.arange(25), start) + 1e-12


# ----- CLI ----------------------------------------------------------------------------------------
def test_cli_plan_writes_a_configuration_file_collection_can_run(tmp_path, capsys, model):
    out = tmp_path / "plan.yaml"
    assert main(["plan", "--mode", "daily", "-n", "12", "--candidates", "300", "-o", str(out)]) == 0
    q, meta = read_configs(out, model.joint_names)
    assert q.shape == (12, len(model.joint_names))
    assert usable(model, q).all()
    assert meta["planner"]["mode"] == "daily" and meta["criterion"]["name"] == "D"
    assert math.isfinite(meta["predicted"]["rms_error_vs_truth"])
    assert "predicted at noise 1 cm" in capsys.readouterr().out


def test_cli_plan_adds_to_a_collected_set(tmp_path, capsys, model):
    first = tmp_path / "first.csv"
    assert main(["simulate", "-n", "15", "-o", str(first)]) == 0
    out = tmp_path / "more.yaml"
    assert main(["plan", "--mode", "full", "-n", "20", "--candidates", "300", "--given",
                 str(first), "-o", str(out)]) == 0
    q, meta = read_configs(out, model.joint_names)
    assert q.shape == (20, len(model.joint_names))
    assert meta["planner"]["given"]["valid_samples"] == 15
    assert "added to the 15 valid samples" in capsys.readouterr().out
    # a missing set is a one-line error
    assert main(["plan", "--given", str(tmp_path / "nope.csv"), "-o", str(out)]) == 2
    assert "nope.csv" in capsys.readouterr().err


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_staged_workflow_on_the_simulated_robot(tmp_path, capsys, model):
    """Collect a first set (rendered frames + BallFinder), calibrate, plan more at that
    calibration given the first set, collect them, calibrate on both."""
    from importlib import resources
    from viscal.capture.configs import write_configs
    from viscal.dataset import read_set
    shipped = resources.files("viscal") / "data" / "robonaut-a-65.yaml"
    q, _ = read_configs(str(shipped), model.joint_names)
    write_configs(tmp_path / "first.yaml", model.joint_names, q[:16], {"robot": "robonaut-a"})
    d = str(tmp_path)
    assert main(["collect", "--robot", "sim:robonaut-a", "--configs", f"{d}/first.yaml",
                 "-o", f"{d}/first.csv", "--quiet"]) == 0
    assert main(["calibrate", f"{d}/first.csv", "--robot", "robonaut-a", "-o", f"{d}/first-cal.yaml",
                 "--json"]) == 0
    assert main(["plan", "--robot", f"{d}/first-cal.yaml", "-n", "12", "--candidates", "300",
                 "--given", f"{d}/first.csv", "-o", f"{d}/more.yaml"]) == 0
    assert main(["collect", "--robot", "sim:robonaut-a", "--configs", f"{d}/more.yaml",
                 "-o", f"{d}/more.csv", "--quiet"]) == 0
    more = read_set(f"{d}/more.csv")
    # planned with a calibrated model, the robot shows the ball at nearly every configuration
    assert more.valid.sum() >= 10
    capsys.readouterr()
    assert main(["calibrate", f"{d}/first.csv", f"{d}/more.csv", "--robot", "robonaut-a",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    first = read_set(f"{d}/first.csv")
    assert out["errors"]["after"]["train"]["n"] == first.valid.sum() + more.valid.sum()
    assert out["errors"]["after"]["train"]["mean"] < 0.01


def test_cli_plan_bad_input_is_one_line_exit_2(tmp_path, capsys):
    out = tmp_path / "plan.yaml"
    assert main(["plan", "-n", "2", "--candidates", "200", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "at least" in err[0]
    assert not out.exists()
    assert main(["plan", "-n", "20", "--noise", "-1", "-o", str(out)]) == 2


def test_cli_max_facing_is_in_radians(tmp_path, capsys, monkeypatch):
    import viscal.plan.planner as planner  # run_plan imports plan from here when it runs
    from viscal.errors import CalibrationError

    seen = []

    def stop(model, mode, n, opts, selection=None, given=None):
        seen.append(opts.workspace.max_facing)
        raise CalibrationError("stopped after the options")
    monkeypatch.setattr(planner, "plan", stop)
    out = str(tmp_path / "plan.yaml")
    assert main(["plan", "-n", "12", "--max-facing", "1.2", "-o", out]) == 2
    assert main(["plan", "-n", "12", "-o", out]) == 2
    assert seen == [1.2, pytest.approx(math.pi / 2)]
    capsys.readouterr()
    for bad in ("90", "0", "-1", "nan"):
        assert main(["plan", "-n", "12", "--max-facing", bad, "-o", out]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--max-facing" in err[0] and "rad" in err[0], err
    assert main(["plan", "-n", "12", "--max-facing", "90", "-o", out]) == 2
    assert "degrees?" in capsys.readouterr().err
    assert len(seen) == 2


def test_printed_sigma_unit_follows_the_parameter_kind(model):
    from viscal.plan.cli import sigma_text

    # angles whose names do not end in theta/alpha/beta are still degrees
    for name in ("arm_base.rx", "eye_mount.rz", "arm.wrist_pitch.theta"):
        assert sigma_text(model, name, math.radians(0.5)) == f"{name} 0.5 deg"
    for name in ("arm_base.x", "arm.shoulder_roll.d"):
        assert sigma_text(model, name, 0.002) == f"{name} 0.2 cm"
