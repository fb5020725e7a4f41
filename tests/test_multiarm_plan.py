"""Several arms in the planner and the kinematic simulator: candidates per target (the other
arms parked), one design over the information of every target, one configuration file per
target that ``collect`` follows, and ``viscal simulate`` writing the ``target`` column."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from viscal.capture.configs import read_configs
from viscal.dataset import read_set
from viscal.plan.candidates import check, generate, usable
from viscal.plan.planner import PlanOptions, plan
from viscal.robots import load_robot

VISCAL = str(Path(sys.executable).with_name("viscal"))
SHARED = ("neck.", "neck_base.", "eye_mount.")


@pytest.fixture(scope="module")
def both():
    return load_robot("robonaut-a+both")


@pytest.fixture(scope="module")
def joint_plan(both):
    return plan(both, "full", 70, PlanOptions(n_candidates=600, seed=2, bound=False))


def test_candidates_of_the_left_arm_park_the_right_and_see_the_left_fixture(both):
    c = generate(both, 200, np.random.default_rng(0), target=1)
    assert len(c) == 200 and set(c.targets) == {1}
    right = [both.joint_names.index(n) for n in both.joints_of(both.arm)]
    np.testing.assert_array_equal(c.q[:, right], 0.0)       # parked straight out
    assert usable(both, c.q, target=1).all()
    # the same configurations are not poses of the right hand's fixture: it is out of view
    assert not check(both, c.q, target=0)["view"].any()
    # the left fixture is seen mostly left of the chest, the right one's mostly right
    r = generate(both, 200, np.random.default_rng(1), target=0)
    assert np.mean(both.hand_point_base(c.q, target=1)[:, 1]) > 0.1
    assert np.mean(both.hand_point_base(r.q, target=0)[:, 1]) < -0.1


def test_one_target_model_candidates_unchanged():
    one = load_robot("robonaut-a")
    a = generate(one, 50, np.random.default_rng(3))
    b = generate(one, 50, np.random.default_rng(3), target=0)
    np.testing.assert_array_equal(a.q, b.q)
    assert a.target is None and set(a.targets) == {0}


def test_the_design_splits_between_the_arms_and_beats_random(both, joint_plan):
    p = joint_plan
    counts = np.bincount(p.targets, minlength=2)
    assert counts.sum() == 70 and counts.min() >= 20, counts
    # every arm's parameters and the shared head are identifiable from the joint plan
    assert any(n.startswith("left_arm.") for n in p.selection.free)
    assert any(n.startswith("arm.") for n in p.selection.free)
    assert any(n.startswith(SHARED) for n in p.selection.free)
    for k in (0, 1):
        assert p.predicted.rms_by_target[k] < p.random_predicted.rms_by_target[k]
    # configurations come target by target, each target's run its own path
    assert np.all(np.diff(p.targets) >= 0)
    meta = p.meta()
    assert meta["planner"]["configurations_by_target"] == {"fixture": int(counts[0]),
                                                           "left_fixture": int(counts[1])}
    assert set(meta["predicted"]["rms_error_vs_truth_by_target"]) == {"fixture", "left_fixture"}


def test_the_joint_plan_determines_the_shared_head_better_than_one_arm(both, joint_plan):
    """The design over both targets' information: the shared neck and camera parameters
    are better determined than by a plan for one arm alone with as many configurations as
    the joint plan gives that arm."""
    n0 = int(np.sum(joint_plan.targets == 0))
    alone = plan(both, "full", n0, PlanOptions(n_candidates=600, seed=2, bound=False,
                                               targets=(0,)))
    assert set(alone.targets) == {0}
    assert not any(n.startswith("left_arm.") for n in alone.selection.free)
    shared = [n for n in alone.predicted.sigma if n.startswith(SHARED)
              and n in joint_plan.predicted.sigma]
    assert shared
    ratio = [joint_plan.predicted.sigma[n] / alone.predicted.sigma[n] for n in shared]
    assert np.median(ratio) < 0.85, dict(zip(shared, ratio))


def test_given_set_with_targets(both, joint_plan, tmp_path):
    from viscal.dataset import CalibrationSet, write_set
    q = joint_plan.q
    y = both.predict(q, target=joint_plan.targets).points
    cs = CalibrationSet.from_arrays(both.joint_names, q, y, meta={"robot": both.name},
                                    targets=np.array(["fixture", "left_fixture"],
                                                     dtype=object)[joint_plan.targets])
    write_set(tmp_path / "g.csv", cs)
    more = plan(both, "full", 10, PlanOptions(n_candidates=300, seed=4, bound=False),
                given=q, given_targets=joint_plan.targets)
    assert len(more.q) == 10
    # the given samples already determine everything: ten more lower every sigma a little
    assert all(more.predicted.sigma[n] <= joint_plan.predicted.sigma[n] * 1.0001
               for n in more.predicted.sigma)


def test_cli_writes_one_file_per_target_and_collect_follows_it(tmp_path):
    out = tmp_path / "plan.yaml"
    r = subprocess.run([VISCAL, "plan", "--robot", "robonaut-a+both", "--mode", "daily", "-n", "24",
                        "--candidates", "200", "-o", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    files = {t: tmp_path / f"plan.{t}.yaml" for t in ("fixture", "left_fixture")}
    both = load_robot("robonaut-a+both")
    total = 0
    for t, f in files.items():
        assert f.exists() and f"target {t}:" in r.stdout
        q, meta = read_configs(f, both.joint_names)
        assert meta["target"] == t
        total += len(q)
        assert usable(both, q, target=int(both.target_index([t])[0]), ws=None).all()
    assert total == 24
    # --target restricts to one arm, {target} names the file
    r = subprocess.run([VISCAL, "plan", "--robot", "robonaut-a+both", "--mode", "daily", "-n", "8",
                        "--candidates", "150", "--target", "left_fixture",
                        "-o", str(tmp_path / "{target}-only.yaml")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    q, meta = read_configs(tmp_path / "left_fixture-only.yaml", both.joint_names)
    assert meta["target"] == "left_fixture" and len(q) == 8
    # collect takes the target from the file; a contradicting --target is refused
    left = files["left_fixture"]
    doc = yaml.safe_load(left.read_text())
    doc["configurations"] = doc["configurations"][:4]
    small = tmp_path / "small.yaml"
    small.write_text(yaml.safe_dump(doc))
    r = subprocess.run([VISCAL, "collect", "--robot", "sim:robonaut-a+both", "--configs", str(small),
                        "--target", "fixture", "-o", str(tmp_path / "bad.csv"), "--quiet"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "not --target 'fixture'" in r.stderr and str(small) in r.stderr
    assert "Traceback" not in r.stderr
    r = subprocess.run([VISCAL, "collect", "--robot", "sim:robonaut-a+both", "--configs", str(small),
                        "-o", str(tmp_path / "l.csv"), "--quiet"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    cs = read_set(tmp_path / "l.csv")
    # (a D-optimal plan at the nominal model prefers the edges of the view: some are missed)
    assert set(cs.targets) == {"left_fixture"} and cs.valid.sum() >= 2, cs.reason


def test_simulate_writes_the_target_column(tmp_path):
    out = tmp_path / "s.csv"
    r = subprocess.run([VISCAL, "simulate", "--robot", "robonaut-a+both", "-n", "15", "--noise",
                        "0.002", "--truth", str(tmp_path / "t.yaml"), "-o", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "left_fixture" in r.stdout
    from viscal.robots import load_model
    truth = load_model(tmp_path / "t.yaml")
    cs = read_set(out)
    assert list(cs.targets) == ["fixture"] * 15 + ["left_fixture"] * 15
    t = truth.target_index(cs.targets)
    res = np.linalg.norm(truth.predict(cs.joints, target=t).points - cs.measured, axis=1)
    assert res.mean() < 0.006   # 2 mm per axis: the truth explains each arm's samples
    # the other arm is parked in every sample
    for k, chain in enumerate(truth.arms):
        other = [truth.joint_names.index(n) for n in truth.joints_of(truth.arms[1 - k])]
        np.testing.assert_array_equal(cs.joints[t == k][:, other], 0.0)
    r = subprocess.run([VISCAL, "simulate", "--robot", "robonaut-a+both", "-n", "5", "--target",
                        "left_fixture", "-o", str(out)], capture_output=True, text=True)
    assert r.returncode == 0 and set(read_set(out).targets) == {"left_fixture"}
    r = subprocess.run([VISCAL, "simulate", "--robot", "robonaut-a+both", "-n", "5", "--target",
                        "middle", "-o", str(out)], capture_output=True, text=True)
    assert r.returncode == 2 and "no target 'middle'" in r.stderr
    r = subprocess.run([VISCAL, "simulate", "-n", "5", "--target", "fixture", "-o", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "one target" in r.stderr
