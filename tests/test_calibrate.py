"""The calibration engine: modes, ties, identifiability, outliers, uncertainty, solvers."""

import math

import numpy as np
import pytest

from viscal.calibrate.engine import Options, calibrate
from viscal.calibrate.evaluate import distances
from viscal.calibrate.identify import identifiable, observability
from viscal.calibrate.selection import parse_tie, select
from viscal.errors import CalibrationError
from viscal.robots import load_robot
from viscal.sim.truth import as_built, drift_offsets, measure, sample_configurations

DEG = math.pi / 180


@pytest.fixture(scope="module")
def robot():
    return load_robot("robonaut-a")


def _data(truth, n, noise, seed):
    rng = np.random.default_rng(seed)
    q = sample_configurations(truth, n, rng)
    return q, measure(truth, q, noise, rng)


def test_modes_select_the_papers_parameters(robot):
    daily = select(robot, "daily")
    assert len(daily) == 10 and all(n.endswith(".theta") for n in daily.free)
    full = select(robot, "full")
    names = set(full.free) | {t.follower for t in full.ties}
    assert "arm.wrist_pitch.theta" in names and "arm.shoulder_roll.d" in names
    assert not any(n.endswith(".alpha") for n in names)           # all 0 or +-90 deg
    assert "arm.wrist_roll.a" not in names                        # zero in Table I
    assert {(t.follower, t.leader, t.factor) for t in full.ties} == {
        ("arm.shoulder_pitch.a", "arm.shoulder_roll.a", -1.0),
        ("arm.elbow_pitch.a", "arm.elbow_roll.a", -1.0),
        ("arm.wrist_roll.d", "arm.elbow_roll.d", 1.0)}
    # complete: every parameter but the time offset, which the engine adds (calibrate.timing)
    assert len(select(robot, "complete")) == robot.n_params - 1
    custom = select(robot, "custom", free=["offsets", "camera", "fixture.*"], fixed=["neck.*"])
    assert "eye_mount.rx" in custom.free and "fixture.z" in custom.free
    assert not any(n.startswith("neck.") for n in custom.free)
    with pytest.raises(CalibrationError, match="matches no parameter"):
        select(robot, "custom", free=["nothing.*"])


def test_parse_tie(robot):
    t = parse_tie("arm.shoulder_pitch.a = -arm.shoulder_roll.a", robot)
    assert (t.follower, t.leader, t.factor) == ("arm.shoulder_pitch.a", "arm.shoulder_roll.a", -1.0)
    assert parse_tie("fixture.y = 0.5*fixture.x", robot).factor == 0.5
    with pytest.raises(CalibrationError):
        parse_tie("fixture.q = fixture.x", robot)


def test_noise_free_full_calibration_recovers_the_truth(robot):
    # the truth differs from nominal only in what a full calibration frees (Table II)
    truth = load_robot("robonaut-a").with_values(
        select(robot, "full").expand(select(robot, "full").x_of(
            as_built(robot, 0).values), robot.values))
    q, y = _data(truth, 40, 0.0, 1)
    res = calibrate(robot, q, y, "full")
    assert res.after["max"] < 1e-8
    est = {p.name: p for p in res.parameters}
    for name in ("arm.shoulder_roll.theta", "arm.wrist_yaw.a", "neck.pitch.a"):
        assert est[name].value == pytest.approx(truth.value(name), abs=1e-8)
    # tied followers follow their leaders
    assert est["arm.shoulder_pitch.a"].value == -est["arm.shoulder_roll.a"].value
    assert est["arm.shoulder_pitch.a"].status == "tied"


def test_daily_calibration_recovers_a_new_days_offsets(robot):
    truth = as_built(robot, 3)
    start = calibrate(robot, *_data(truth, 150, 0.002, 2), "full").model
    day = drift_offsets(truth, 3, 5)
    q, y = _data(day, 150, 0.002, 4)
    before = distances(start, q, y).mean()
    res = calibrate(start, q, y, "daily")
    assert before > 0.03
    assert res.after["mean"] < 1.15 * math.sqrt(8 / math.pi) * 0.002 + 0.001
    shifted = [n for n in res.model.names if n.endswith(".theta")]
    moved = [res.model.value(n) - start.value(n) for n in shifted]
    drift = [day.value(n) - truth.value(n) for n in shifted]
    np.testing.assert_allclose(moved, drift, atol=0.6 * DEG)


def test_complete_mode_names_what_points_cannot_identify(robot):
    truth = as_built(robot, 1)
    q, y = _data(truth, 120, 0.005, 5)
    res = calibrate(robot, q, y, "complete")
    held = dict(res.unidentifiable)
    # 9 revolute joints, point measurements: 4R + 3 = 39 identifiable parameters
    assert res.n_free == 39
    assert "not identifiable" in held["neck_base.x"]
    assert {"arm.wrist_yaw.d", "arm.wrist_yaw.a", "arm.wrist_yaw.alpha"} <= set(held)
    assert "neck.roll.theta" in held                 # a passive roll = the camera mounting
    for p in res.parameters:
        if p.name in held:
            assert p.value == p.prior and math.isnan(p.sigma)
        if p.status == "free":
            assert p.sigma > 0


def _clustered(robot):
    # few, nearly identical configurations: the data cannot pin many parameters down
    truth = as_built(robot, 0)
    rng = np.random.default_rng(0)
    q0 = sample_configurations(truth, 1, rng)
    q = q0 + rng.normal(0, 0.02, size=(12, q0.shape[1]))
    return q, measure(truth, q, 0.01, rng)


def test_poorly_observable_parameters_are_decided_by_the_prior_and_said_so(robot):
    q, y = _clustered(robot)
    res = calibrate(robot, q, y, "daily")
    weak = res.prior_decided
    assert weak, "some offsets of a 12-sample cluster must be prior-decided"
    for p in weak:
        assert p.prior_share > 0.5
        # a prior of 5 deg on offsets: the estimate stays within a few sigma of it
        assert abs(p.value - p.prior) < 3 * p.prior_sigma
        assert p.sigma <= p.prior_sigma * (1 + 1e-9)
    assert res.predicted is not None and res.predicted["rms"] > 0


def test_without_priors_a_poorly_observable_parameter_is_held_and_reported(robot):
    q, y = _clustered(robot)
    res = calibrate(robot, q, y, "daily", options=Options(priors=False))
    reasons = [r for _, r in res.unidentifiable]
    assert any("poorly observable" in r for r in reasons)
    for p in res.parameters:
        if p.status == "free":
            assert p.sigma <= math.radians(10.0)
    assert not res.prior_decided


def test_gross_outliers_are_rejected_and_listed(robot):
    truth = as_built(robot, 0)
    q, y = _data(truth, 67, 0.01, 7)
    clean = calibrate(robot, q, y, "full")
    rng = np.random.default_rng(8)
    bad = rng.choice(67, 7, replace=False)
    d = rng.normal(size=(7, 3))
    y2 = y.copy()
    y2[bad] += d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.1, 0.4, (7, 1))
    res = calibrate(robot, q, y2, "full")
    assert set(bad) <= {i for i, _ in res.rejected}
    qt, yt = _data(truth, 200, 0.0, 9)
    err_clean = distances(clean.model, qt, yt).mean()
    err_robust = distances(res.model, qt, yt).mean()
    assert err_robust < 1.3 * err_clean
    plain = calibrate(robot, q, y2, "full", options=Options(reject=False))
    assert distances(plain.model, qt, yt).mean() > 1.5 * err_robust


@pytest.mark.parametrize("loss", ["huber", "soft_l1", "cauchy"])
def test_robust_losses_run_and_help(robot, loss):
    truth = as_built(robot, 0)
    q, y = _data(truth, 67, 0.01, 7)
    y[:5] += 0.25
    res = calibrate(robot, q, y, "full", options=Options(loss=loss, reject=False))
    qt, yt = _data(truth, 100, 0.0, 9)
    plain = calibrate(robot, q, y, "full", options=Options(reject=False))
    assert distances(res.model, qt, yt).mean() < distances(plain.model, qt, yt).mean()


def test_nelder_mead_reference_reduces_the_error(robot):
    truth = drift_offsets(as_built(robot, 0), 0, 1)
    q, y = _data(truth, 30, 0.01, 3)
    res = calibrate(robot, q, y, "daily", options=Options(solver="nelder-mead", nm_maxfev=3000,
                                                          nm_restarts=2))
    lm = calibrate(robot, q, y, "daily")
    assert res.after["mean"] < 0.5 * res.before["mean"]
    assert res.after["mean"] >= lm.after["mean"] * 0.95  # LM is the better optimiser here


def test_too_few_equations_and_bad_arrays(robot):
    truth = as_built(robot, 0)
    q, y = _data(truth, 5, 0.01, 1)
    with pytest.raises(CalibrationError, match="fewer than the"):
        calibrate(robot, q, y, "full")
    y[0, 0] = np.nan
    with pytest.raises(CalibrationError, match="finite"):
        calibrate(robot, q, y, "daily")


def test_identifiable_finds_an_exact_gauge():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(30, 3))
    jac = np.column_stack([a, a[:, 0] - 2 * a[:, 2]])
    kept, dep = identifiable(jac, ["p0", "p1", "p2", "p3"], [0, 0, 0, 0])
    assert kept == [0, 1, 2]
    assert dep[0].name == "p3" and {n for n, _ in dep[0].partners} == {"p0", "p2"}
    ob = observability(jac[:, :3])
    assert ob["condition"] >= 1 and 0 < ob["O2"] <= 1 and ob["O4"] <= ob["O3"]


def test_start_moves_only_where_the_solver_begins(robot):
    """``start``: the solver begins there, the priors stay at the model; on a well-posed
    problem both starts reach the same minimum, and bad start values are refused."""
    truth = as_built(robot, 3)
    q, y = _data(truth, 60, 0.002, 4)
    opts = Options(folds=0)
    plain = calibrate(robot, q, y, "full", options=opts)
    started = calibrate(robot, q, y, "full", options=opts, start=truth)
    assert started.model.values == pytest.approx(plain.model.values, abs=1e-6)
    assert calibrate(robot, q, y, "full", options=opts, start=truth.values).after["mean"] == \
        pytest.approx(started.after["mean"], rel=1e-9)
    with pytest.raises(CalibrationError, match="start vector"):
        calibrate(robot, q, y, "full", start=np.zeros(3))
    with pytest.raises(CalibrationError, match="finite"):
        calibrate(robot, q, y, "full", start=np.full(robot.n_params, np.nan))
