"""Errors per target in ``viscal calibrate`` (text, JSON) and the HTML report, for a set
measuring both arms of ``robonaut-a+both``."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from viscal.dataset import read_set
from viscal.robots import load_model, load_robot

VISCAL = str(Path(sys.executable).with_name("viscal"))


@pytest.fixture(scope="module")
def both_set(tmp_path_factory):
    d = tmp_path_factory.mktemp("both")
    r = subprocess.run([VISCAL, "simulate", "--robot", "robonaut-a+both", "-n", "40", "--noise",
                        "0.003", "--seed", "5", "-o", str(d / "s.csv")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return d / "s.csv"


def test_calibrate_json_and_text_give_each_targets_errors(both_set, tmp_path):
    args = [VISCAL, "calibrate", str(both_set), "--robot", "robonaut-a+both", "--mode", "full",
            "--holdout", "0.3", "--seed", "1", "--folds", "0"]
    r = subprocess.run([*args, "--json", "-o", str(tmp_path / "cal.yaml")], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    by = out["errors_by_target"]
    assert list(by) == ["fixture", "left_fixture"]
    n_train = sum(by[t]["after"]["train"]["n"] for t in by)
    n_test = sum(by[t]["after"]["test"]["n"] for t in by)
    assert n_train == out["errors"]["after"]["train"]["n"]
    assert n_test == out["errors"]["after"]["test"]["n"]
    for t in by:
        assert by[t]["before"]["train"]["mean"] > 0.05          # the nominal model: ~10 cm off
        assert by[t]["after"]["test"]["mean"] < 0.2 * by[t]["before"]["test"]["mean"]
    # the per-target numbers are the calibrated model's distances on that target's samples
    cal = load_model(tmp_path / "cal.yaml")
    cs = read_set(both_set)
    t = cal.target_index(cs.targets)
    d = np.linalg.norm(cal.predict(cs.joints, target=t).points - cs.measured, axis=1)
    lo = min(d[t == 1])
    hi = max(d[t == 1])
    assert lo <= by["left_fixture"]["after"]["train"]["mean"] <= hi
    pooled = sum(by[k]["after"]["train"]["mean"] * by[k]["after"]["train"]["n"] for k in by) / n_train
    assert pooled == pytest.approx(out["errors"]["after"]["train"]["mean"], rel=1e-9)
    r = subprocess.run(args, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "Errors by target" in r.stdout
    for line in ("fixture, after, held-out", "left_fixture, before, training",
                 "left_fixture, after, held-out"):
        assert line in r.stdout


def test_report_has_the_per_target_table_and_figure(both_set, tmp_path):
    r = subprocess.run([VISCAL, "calibrate", str(both_set), "--robot", "robonaut-a+both", "--mode",
                        "daily", "--holdout", "0.25", "--folds", "0", "--report", str(tmp_path / "rep")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    html = (tmp_path / "rep" / "report.html").read_text()
    assert "id='errors-by-target'" in html and "left_fixture: after, held-out samples" in html
    assert (tmp_path / "rep" / "targets.png").stat().st_size > 2000
    assert "fig-targets" in html


def test_one_target_set_has_no_per_target_block(tmp_path):
    r = subprocess.run([VISCAL, "simulate", "-n", "30", "--noise", "0.003", "-o", str(tmp_path / "s.csv")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([VISCAL, "calibrate", str(tmp_path / "s.csv"), "--robot", "robonaut-a",
                        "--mode", "daily", "--folds", "0", "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["errors_by_target"] is None
    r = subprocess.run([VISCAL, "calibrate", str(tmp_path / "s.csv"), "--robot", "robonaut-a",
                        "--mode", "daily", "--folds", "0"], capture_output=True, text=True)
    assert "Errors by target" not in r.stdout


def test_a_both_arms_model_on_one_arms_set(tmp_path):
    """A set of the left arm alone (its target column) calibrated with the two-arm model:
    one target's rows, named."""
    r = subprocess.run([VISCAL, "simulate", "--robot", "robonaut-a+both", "-n", "30", "--target",
                        "left_fixture", "--noise", "0.003", "-o", str(tmp_path / "l.csv")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([VISCAL, "calibrate", str(tmp_path / "l.csv"), "--robot", "robonaut-a+both",
                        "--mode", "daily", "--folds", "0", "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert list(json.loads(r.stdout)["errors_by_target"]) == ["left_fixture"]
    assert load_robot("robonaut-a+both").fixtures[1].name == "left_fixture"
