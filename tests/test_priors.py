"""Priors, posterior uncertainty, the prior-decided report, the predicted held-out error
and complete mode's choice, on the simulated Robonaut and from the command line."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from viscal.calibrate.crossval import fold_labels
from viscal.calibrate.engine import Options, calibrate
from viscal.calibrate.priors import DEFAULTS, default_sigmas, prior_kind, prior_sigmas, read_priors
from viscal.calibrate.selection import select
from viscal.errors import CalibrationError, ModelError
from viscal.robots import load_model, load_robot, save_model
from viscal.sim.truth import as_built, drift_offsets, measure, sample_configurations

DEG = math.pi / 180
VISCAL = str(Path(sys.executable).with_name("viscal"))


@pytest.fixture(scope="module")
def robot():
    return load_robot("robonaut-a")


def _data(truth, n, noise, seed):
    rng = np.random.default_rng(seed)
    q = sample_configurations(truth, n, rng)
    return q, measure(truth, q, noise, rng)


def test_default_sigmas_by_kind(robot):
    sig = default_sigmas(robot)
    kinds = {n: prior_kind(robot, n) for n in robot.names}
    assert kinds["arm.elbow_roll.theta"] == "offset"
    assert sig[robot.index["arm.elbow_roll.theta"]] == pytest.approx(5 * DEG)
    assert kinds["eye_mount.rx"] == "mount" and kinds["fixture.x"] == "mount"
    assert sig[robot.index["fixture.x"]] == pytest.approx(0.10)
    assert kinds["arm.elbow_roll.d"] == "design"
    assert sig[robot.index["arm.elbow_roll.d"]] == pytest.approx(0.05)
    assert DEFAULTS["origin"]["length"] == 0.005


def test_priors_file_overrides_and_its_errors(robot, tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("offsets: 0.01\n'fixture.*': .inf\narm.elbow_roll.d: 0.002\n")
    sig = prior_sigmas(robot, [str(f)])
    assert sig[robot.index["neck.yaw.theta"]] == 0.01
    assert math.isinf(sig[robot.index["fixture.y"]])
    assert sig[robot.index["arm.elbow_roll.d"]] == 0.002
    for text, where in (("offsets: 0.01\nnothing.*: 0.1\n", "line 2"),
                        ("offsets: -0.01\n", "line 1"), ("offsets: 0\n", "line 1"),
                        ("offsets: .nan\n", "line 1"), ("offsets: abc\n", "line 1"),
                        ("offsets: 0.1\noffsets: 0.2\n", "line 2"), ("- 1\n", "")):
        f.write_text(text)
        with pytest.raises(CalibrationError) as exc:
            prior_sigmas(robot, [str(f)])
        assert str(f) in str(exc.value) and where in str(exc.value)
    assert read_priors  # the reader is the public entry point for files


def test_model_file_priors_round_trip_and_errors(robot, tmp_path):
    m = robot.with_values(robot.values)
    m.priors = {"offsets": 0.02, "fixture.*": math.inf}
    save_model(m, tmp_path / "m.yaml")
    back = load_model(tmp_path / "m.yaml")
    assert back.priors == m.priors
    assert prior_sigmas(back)[back.index["neck.yaw.theta"]] == 0.02
    text = (tmp_path / "m.yaml").read_text()
    (tmp_path / "bad.yaml").write_text(text.replace("offsets: 0.02", "ofsets: 0.02"))
    with pytest.raises(ModelError, match=r"bad.yaml.*line \d+.*matches no parameter"):
        load_model(tmp_path / "bad.yaml")
    (tmp_path / "bad.yaml").write_text(text.replace("offsets: 0.02", "offsets: -1"))
    with pytest.raises(ModelError, match="positive"):
        load_model(tmp_path / "bad.yaml")


def test_a_weak_common_yaw_is_held_near_zero_by_the_prior(robot):
    """Few, clustered samples: without priors the offsets wander; the prior keeps them
    within a few of its sigma and says it decided them."""
    truth = drift_offsets(robot, 0, 1)
    rng = np.random.default_rng(3)
    q0 = sample_configurations(truth, 2, rng)
    q = np.repeat(q0, 6, axis=0) + rng.normal(0, 0.03, (12, q0.shape[1]))
    y = measure(truth, q, 0.01, rng)
    sel = select(robot, "custom", free=["offsets", "camera"])
    with_p = calibrate(robot, q, y, "custom", sel)
    without = calibrate(robot, q, y, "custom", sel, Options(priors=False, folds=0))
    dev = lambda r: max(abs(p.value - p.prior) for p in r.parameters  # noqa: E731
                        if p.status == "free" and p.group == "offsets")
    assert dev(with_p) < 3 * 5 * DEG
    assert with_p.prior_decided
    assert all(p.prior_share > 0.5 for p in with_p.prior_decided)
    # and some the data decide
    assert any(p.prior_share < 0.5 for p in with_p.parameters if p.status == "free")
    qt, yt = _data(truth, 100, 0.0, 9)
    err = lambda r: np.linalg.norm(r.model.predict(qt).points - yt, axis=1).mean()  # noqa: E731
    assert err(with_p) < err(without) * 1.05


def test_noise_free_data_are_fitted_exactly_with_priors(robot):
    truth = drift_offsets(robot, 0, 2)
    q, y = _data(truth, 30, 0.0, 1)
    res = calibrate(robot, q, y, "daily")
    assert res.after["max"] < 1e-8 and res.noise < 1e-8


def test_posterior_sigma_matches_the_scatter_of_estimates(robot):
    """The posterior sigma of a data-decided offset is its repeat-to-repeat scatter."""
    truth = drift_offsets(robot, 0, 1)
    name = "arm.elbow_pitch.theta"
    est, sig = [], []
    for seed in range(12):
        q, y = _data(truth, 40, 0.01, 100 + seed)
        res = calibrate(robot, q, y, "daily", options=Options(folds=0))
        p = next(p for p in res.parameters if p.name == name)
        est.append(p.value)
        sig.append(p.sigma)
    assert 0.6 < np.std(est, ddof=1) / np.mean(sig) < 1.6


def test_predicted_held_out_error_is_close_to_the_measured_one(robot):
    truth = as_built(robot, 2)
    q, y = _data(truth, 120, 0.01, 4)
    qt, yt = _data(truth, 300, 0.01, 5)
    res = calibrate(robot, q, y, "full")
    held = np.sqrt(np.mean(np.sum((res.model.predict(qt).points - yt) ** 2, axis=1)))
    assert res.predicted["n"] == 120 and res.predicted["folds"] == 3
    assert res.after["rms"] < res.predicted["rms"]
    assert 0.8 * held < res.predicted["rms"] < 1.3 * held
    # regions unlike the training ones are harder to predict
    assert res.predicted["regions"]["rms"] >= 0.95 * res.predicted["rms"]


def test_folds_are_workspace_regions():
    rng = np.random.default_rng(0)
    centres = rng.normal(0, 1, (3, 4))
    q = np.vstack([c + rng.normal(0, 0.05, (20, 4)) for c in centres])
    lab = fold_labels(q, np.zeros(60, dtype=int), 3, 0, False)
    # each natural cluster lands in one fold
    assert all(len(set(lab[k * 20:(k + 1) * 20])) == 1 for k in range(3))
    per = fold_labels(q, np.repeat([0, 1], 30), 3, 0, True)
    assert set(per[:30]) == {0, 1, 2} and set(per[30:]) == {0, 1, 2}


def test_complete_mode_climbs_only_when_it_predicts_better(robot):
    # a robot whose only errors are offsets and mounts: complete must stay on the first rung
    truth = drift_offsets(robot, 0, 3)
    q, y = _data(truth, 80, 0.01, 6)
    res = calibrate(robot, q, y, "complete")
    assert [r["level"] for r in res.levels] == ["offsets+mounts", "complete"]  # no vision group
    chosen = [r for r in res.levels if r["chosen"]]
    assert len(chosen) == 1
    # an as-built robot (Table II lengths): the geometry pays and is chosen
    q2, y2 = _data(as_built(robot, 0), 150, 0.005, 7)
    res2 = calibrate(robot, q2, y2, "complete")
    assert res2.levels[-1]["chosen"] and res2.n_free > 30
    assert res2.levels[-1]["predicted_regions_rms"] < res2.levels[0]["predicted_regions_rms"]


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_cli_priors_flags(tmp_path):
    cal = tmp_path / "s.csv"
    r = subprocess.run([VISCAL, "simulate", "--robot", "robonaut-a", "-n", "40", "--noise",
                        "0.01", "--day", "1", "-o", cal], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    pri = tmp_path / "p.yaml"
    pri.write_text("offsets: 0.05\n")
    r = subprocess.run([VISCAL, "calibrate", cal, "--robot", "robonaut-a", "--mode", "full",
                        "--priors", pri, "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    import json
    out = json.loads(r.stdout)
    assert out["priors"] is True and out["predicted"]["rms"] > 0
    p = next(p for p in out["parameters"] if p["name"] == "neck.yaw.theta")
    assert p["prior_sigma"] == 0.05 and p["decided_by"] in ("data", "prior")
    r = subprocess.run([VISCAL, "calibrate", cal, "--robot", "robonaut-a", "--mode", "full",
                        "--no-priors"], capture_output=True, text=True)
    assert r.returncode == 0 and "predicted held-out" in r.stdout
    pri.write_text("offsets: 0.05\narm.nothing.theta: 0.1\n")
    r = subprocess.run([VISCAL, "calibrate", cal, "--robot", "robonaut-a", "--mode", "daily",
                        "--priors", pri], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{pri}" in r.stderr and "line 2" in r.stderr and "arm.nothing.theta" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
