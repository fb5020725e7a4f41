"""Per-session mounts: each session its own target mount, shared robot parameters; held-out
rows with their session's mount, a new session refitting its own (API and CLI)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from viscal.calibrate.engine import calibrate
from viscal.calibrate.selection import select
from viscal.calibrate.sessiontest import test_distances as session_distances
from viscal.dataset import CalibrationSet, write_set
from viscal.errors import CalibrationError
from viscal.robots import load_robot
from viscal.sim.truth import drift_offsets, measure, sample_configurations

VISCAL = str(Path(sys.executable).with_name("viscal"))
LABELS = ("mon", "tue", "wed")


@pytest.fixture(scope="module")
def robot():
    return load_robot("robonaut-a")


def _sessions(robot, n=40, noise=0.003, seed=1, labels=LABELS):
    """A robot with drifted offsets whose fixture is re-grasped each session (+-2 cm)."""
    truth = drift_offsets(robot, 0, 1)
    rng = np.random.default_rng(seed)
    qs, ys, labs, truths = [], [], [], {}
    for lab in labels:
        v = truth.values.copy()
        for k in ("x", "y", "z"):
            v[truth.index[f"fixture.{k}"]] += rng.normal(0, 0.02)
        t = truth.with_values(v)
        truths[lab] = t
        q = sample_configurations(t, n, rng)
        qs.append(q)
        ys.append(measure(t, q, noise, rng))
        labs += [lab] * n
    return np.vstack(qs), np.vstack(ys), np.array(labs), truths


def _err(model, q, y):
    return float(np.sqrt(np.mean(np.sum((model.predict(q).points - y) ** 2, axis=1))))


def test_each_session_gets_its_mount_and_shares_the_robot(robot):
    q, y, labs, truths = _sessions(robot)
    sel = select(robot, "custom", free=["offsets", "target"])
    per = calibrate(robot, q, y, "custom", sel, sessions=labs, per_session=("target",))
    shared = calibrate(robot, q, y, "custom", sel)
    assert set(per.sessions) == set(LABELS)
    assert all(set(v) == {"fixture.x", "fixture.y", "fixture.z"} for v in per.sessions.values())
    assert per.after["rms"] < 0.5 * shared.after["rms"]
    assert per.model.meta["sessions"] == per.sessions
    # the model carries the last session's mount; with each session's, new configurations of
    # that session are predicted to the noise (3 mm per axis -> ~5 mm distance RMS)
    rng = np.random.default_rng(9)
    for lab, t in truths.items():
        qt = sample_configurations(t, 50, rng)
        yt = t.predict(qt).points
        d, tested, refits = session_distances(per, qt, yt, np.array([lab] * 50))
        assert tested.all() and not refits
        assert np.sqrt(np.mean(d ** 2)) < 0.008
    assert per.predicted["regions"]["method"] == "per-session random folds"


def test_a_new_session_refits_only_its_mount(robot):
    q, y, labs, _ = _sessions(robot)
    sel = select(robot, "custom", free=["offsets", "target"])
    per = calibrate(robot, q, y, "custom", sel, sessions=labs, per_session=("target",))
    qn, yn, _, truths = _sessions(robot, n=30, seed=5, labels=("thu",))
    d, tested, refits = session_distances(per, qn, yn, np.array(["thu"] * 30))
    assert refits == {"thu": 5} and tested.sum() == 25
    plain = np.linalg.norm(per.model.predict(qn[5:]).points - yn[5:], axis=1)
    assert np.sqrt(np.mean(d[tested] ** 2)) < 0.5 * np.sqrt(np.mean(plain ** 2))


def test_per_session_errors(robot):
    q, y, labs, _ = _sessions(robot, n=10)
    sel = select(robot, "custom", free=["offsets", "target"])
    labs[-8:] = "tiny"  # 'wed' keeps 2 samples, fewer than its mount's 3 parameters
    with pytest.raises(CalibrationError, match="session 'wed'.*fewer than the 3 parameters"):
        calibrate(robot, q, y, "custom", sel, sessions=labs, per_session=("target",))
    with pytest.raises(CalibrationError, match="takes target, camera"):
        calibrate(robot, q, y, "custom", sel, sessions=labs, per_session=("offsets",))
    with pytest.raises(CalibrationError, match="frees no parameter"):
        calibrate(robot, q, y, "daily", sessions=labs, per_session=("target",))


def _write(path, robot, q, y, labs):
    cs = CalibrationSet.from_arrays(robot.joint_names, q, y, meta={"robot": robot.name},
                                    sessions=list(labs))
    write_set(path, cs)


def test_cli_per_session_with_a_test_set_of_a_new_session(robot, tmp_path):
    q, y, labs, _ = _sessions(robot)
    _write(tmp_path / "train.csv", robot, q, y, labs)
    qn, yn, ln, _ = _sessions(robot, n=20, seed=7, labels=("fri",))
    _write(tmp_path / "test.csv", robot, qn, yn, ln)
    r = subprocess.run([VISCAL, "calibrate", tmp_path / "train.csv", "--robot", "robonaut-a",
                        "--mode", "custom", "--free", "offsets,target", "--per-session", "target",
                        "--test", tmp_path / "test.csv", "-o", tmp_path / "cal.yaml"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "Per-session mounts" in r.stdout and "wed:" in r.stdout
    assert "held-out session 'fri': its mount refitted on its first 5 samples" in r.stdout
    assert "sessions" in (tmp_path / "cal.yaml").read_text()


def test_cli_session_too_small_names_file_line_and_column(robot, tmp_path):
    q, y, labs, _ = _sessions(robot, n=10)
    _write(tmp_path / "a.csv", robot, q, y, labs)
    _write(tmp_path / "b.csv", robot, q[:2], y[:2], ["late", "late"])
    r = subprocess.run([VISCAL, "calibrate", tmp_path / "a.csv", tmp_path / "b.csv", "--robot",
                        "robonaut-a", "--mode", "custom", "--free", "offsets,target",
                        "--per-session", "target"], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    text = (tmp_path / "b.csv").read_text().splitlines()
    first = next(k for k, line in enumerate(text, 1) if "late" in line)
    assert f"b.csv, line {first}, column 'session'" in r.stderr and "'late'" in r.stderr
