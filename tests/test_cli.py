"""End-to-end tests of the command line: the real commands on real files."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from viscal.cli import main

VISCAL = shutil.which("viscal", path=str(Path(sys.executable).parent)) or "viscal"


def run(*args):
    """The installed console command, as a user runs it."""
    return subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    assert main(["simulate", "-n", "67", "--seed", "0", "-o", str(d / "train.csv"),
                 "--truth", str(d / "truth.yaml")]) == 0
    assert main(["simulate", "-n", "75", "--seed", "0", "--sample-seed", "5",
                 "-o", str(d / "test.csv")]) == 0
    assert main(["simulate", "-n", "150", "--seed", "0", "--day", "1", "--sample-seed", "6",
                 "-o", str(d / "day1.csv")]) == 0
    return d


def test_calibrate_json_contract(sets):
    r = run("calibrate", sets / "train.csv", "--robot", "robonaut-a", "--mode", "full",
            "--test", sets / "test.csv", "-o", sets / "full.yaml", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for phase in ("before", "after"):
        for part in ("train", "test"):
            assert set(out["errors"][phase][part]) >= {"mean", "median", "rms", "max"}
    assert out["errors"]["before"]["train"]["mean"] > 0.08          # Table I is ~10 cm off
    assert out["errors"]["after"]["test"]["mean"] < 0.02            # down to the 1 cm noise
    assert out["n_free"] == sum(p["free"] and p["status"] == "free" for p in out["parameters"])
    p = {q["name"]: q for q in out["parameters"]}
    assert p["arm.shoulder_roll.theta"]["free"] and p["arm.shoulder_roll.theta"]["sigma"] > 0
    assert p["arm_base.x"]["free"] is False and p["arm_base.x"]["sigma"] is None
    assert isinstance(out["unidentifiable"], list) and isinstance(out["rejected"], list)
    assert out["seconds"] > 0
    assert (sets / "full.yaml").exists()


def test_calibrate_on_two_sets_together_equals_one_set_of_both(sets, tmp_path):
    from viscal.dataset import concat_sets, read_set, write_set
    both = tmp_path / "both.csv"
    write_set(both, concat_sets([read_set(sets / "train.csv"), read_set(sets / "test.csv")]))
    two = run("calibrate", sets / "train.csv", sets / "test.csv", "--robot", "robonaut-a", "--json")
    one = run("calibrate", both, "--robot", "robonaut-a", "--json")
    assert two.returncode == 0 and one.returncode == 0, two.stderr + one.stderr
    a, b = json.loads(two.stdout), json.loads(one.stdout)
    assert a["errors"]["after"]["train"]["n"] == 67 + 75
    assert a["errors"]["after"]["train"]["mean"] == pytest.approx(b["errors"]["after"]["train"]["mean"])
    # sets of another robot's joints are refused with the file named
    other = tmp_path / "other.csv"
    other.write_text((sets / "test.csv").read_text().replace("arm.shoulder_roll", "arm.shoulder_x", 1))
    r = run("calibrate", sets / "train.csv", other, "--robot", "robonaut-a")
    assert r.returncode == 2 and "other.csv" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_daily_from_full_with_holdout_prints_tables(sets):
    assert run("calibrate", sets / "train.csv", "--robot", "robonaut-a", "-o",
               sets / "full2.yaml").returncode == 0
    r = run("calibrate", sets / "day1.csv", "--robot", "robonaut-a", "--initial",
            sets / "full2.yaml", "--mode", "daily", "--holdout", "0.5")
    assert r.returncode == 0, r.stderr
    assert "D-H PARAMETERS AFTER DAILY CALIBRATION" in r.stdout
    assert "held-out samples" in r.stdout and "θ_j (deg)" in r.stdout
    r = run("evaluate", sets / "day1.csv", "--robot", sets / "full2.yaml", "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["errors"]["n"] == 150


def test_model_show_prints_table_i():
    r = run("model", "show", "robonaut-a")
    assert r.returncode == 0
    assert "-90.000" in r.stdout and "30.480" in r.stdout and "28.575" in r.stdout
    assert "DEGREES" in r.stdout and "CM" in r.stdout


def _bad(path, mutate):
    lines = path.read_text().splitlines()
    mutate(lines)
    out = path.with_name("bad-" + path.name)
    out.write_text("\n".join(lines) + "\n")
    return out


def _expect_error(args, *needles):
    r = run(*args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    err = r.stderr.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    return err


def test_bad_input_exits_2_with_one_line(sets, tmp_path):
    src = sets / "train.csv"
    header_idx = next(i for i, l in enumerate(src.read_text().splitlines()) if not l.startswith("#"))

    def drop_column(lines):
        cols = lines[header_idx].split(",")
        k = cols.index("arm.elbow_pitch")
        for i in range(header_idx, len(lines)):
            cells = lines[i].split(",")
            del cells[k]
            lines[i] = ",".join(cells)
    _expect_error(["calibrate", _bad(src, drop_column), "--robot", "robonaut-a"],
                  "missing joint column", "arm.elbow_pitch")

    def nan(lines):
        cells = lines[header_idx + 3].split(",")
        cells[lines[header_idx].split(",").index("y")] = "nan"
        lines[header_idx + 3] = ",".join(cells)
    _expect_error(["calibrate", _bad(src, nan), "--robot", "robonaut-a"],
                  f"line {header_idx + 4}", "'y'")

    def degrees(lines):
        cells = lines[header_idx + 2].split(",")
        cells[0] = "45.0"
        lines[header_idx + 2] = ",".join(cells)
    _expect_error(["calibrate", _bad(src, degrees), "--robot", "robonaut-a"], "degrees")

    def millimetres(lines):
        cols = lines[header_idx].split(",")
        for i in range(header_idx + 1, len(lines)):
            cells = lines[i].split(",")
            k = cols.index("z")
            cells[k] = repr(float(cells[k]) * 1000)
            lines[i] = ",".join(cells)
    _expect_error(["calibrate", _bad(src, millimetres), "--robot", "robonaut-a"], "millimetres")

    def few(lines):
        del lines[header_idx + 4:]
    _expect_error(["calibrate", _bad(src, few), "--robot", "robonaut-a", "--mode", "full"],
                  "fewer than the")
    _expect_error(["calibrate", src, "--robot", "robonaut-x"], "unknown robot")
    _expect_error(["calibrate", tmp_path / "missing.csv", "--robot", "robonaut-a"], "missing.csv")
    _expect_error(["calibrate", src, "--robot", "robonaut-a", "--mode", "custom",
                   "--free", "bogus.*"], "matches no parameter")


def test_kinematic_demo_reports_honest_numbers(tmp_path):
    r = run("demo", "--kinematic", "-o", tmp_path / "demo")
    assert r.returncode == 0, r.stderr
    for needle in ("TABLE I.", "TABLE II.", "TABLE III.", "TABLE IV.", "held-out", "σ = 1 cm",
                   "vs simulated truth"):
        assert needle in r.stdout
    assert (tmp_path / "demo" / "full.yaml").exists()
    res = json.loads((tmp_path / "demo" / "results.json").read_text())
    vals = {row["experiment"]: row["viscal_m"] * 100 for row in res["summary"]}
    assert vals["IV-A nominal, training"] > 8
    assert vals["IV-A full, held-out"] < 1.1 * 1.596 * 1.0 + 0.2
    assert vals["IV-C daily, held-out"] < 2.0
    # IV-D, the paper's grasping: the full calibration's hand misses by far less than the
    # nominal model's; the both-arms section keeps its rows under its own name
    assert vals["IV-D miss, full (IV-A), its own day"] < 0.2 * vals["IV-D miss, nominal (Table I)"]
    assert res["experiments"]["IV-D"]["(d) full (IV-A), its own day"]["random"]["n"] == 50
    assert "both arms + stereo head" in res["experiments"]
    assert "Beyond: both arms + vision, held-out" in vals
    # the demo reproduces Unit A of 2003: its default head is the era's (with --kinematic it
    # only sets IV-D's true rig), and results.json says so
    assert res["head"]["name"] == "era" and res["head"]["camera"]["width"] == 320
    assert "era head" in r.stdout


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_demo_head_option_is_honoured(tmp_path):
    r = run("demo", "--kinematic", "--head", "factory", "-o", tmp_path / "demo")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "demo" / "results.json").read_text())
    assert res["head"]["name"] == "factory" and res["head"]["camera"]["width"] == 640
    assert res["head"]["rig_error"]["baseline"] != 0.0
    assert "factory head" in r.stdout
    _expect_error(["demo", "--kinematic", "--ideal-head", "--head", "era", "-o",
                   tmp_path / "x"], "--ideal-head is --head ideal")


def test_custom_mode_from_flags_and_file(sets, tmp_path):
    spec = tmp_path / "params.yaml"
    spec.write_text("free: [offsets, 'arm.*.d']\nfixed: [neck.roll.theta]\n"
                    "ties: ['arm.wrist_roll.d = arm.elbow_roll.d']\n")
    r = run("calibrate", sets / "train.csv", "--robot", "robonaut-a", "--mode", "custom",
            "--params", spec, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    p = {q["name"]: q for q in out["parameters"]}
    assert p["arm.elbow_roll.d"]["status"] == "free"
    assert p["arm.wrist_roll.d"]["status"] == "tied"
    assert p["arm.wrist_roll.d"]["value"] == p["arm.elbow_roll.d"]["value"]
    assert p["neck.roll.theta"]["status"] == "fixed"
    assert p["neck.yaw.d"]["status"] == "fixed"
    r2 = run("calibrate", sets / "train.csv", "--robot", "robonaut-a", "--mode", "custom",
             "--free", "offsets,arm.*.d", "--fixed", "neck.roll.theta",
             "--tie", "arm.wrist_roll.d = arm.elbow_roll.d", "--json")
    assert json.loads(r2.stdout)["parameters"] == out["parameters"]
    spec.write_text("free: offsets\n")
    _expect_error(["calibrate", sets / "train.csv", "--robot", "robonaut-a", "--mode", "custom",
                   "--params", spec], "must be a list")


def test_a_joint_column_the_model_does_not_have_is_refused_or_named(sets, tmp_path):
    lines = (sets / "train.csv").read_text().splitlines()
    header = next(k for k, line in enumerate(lines) if not line.startswith("#"))
    out = lines[:header] + [lines[header] + ",torso_lift"] + [
        line + ",0.0" for line in lines[header + 1:]]
    extra = tmp_path / "extra.csv"
    extra.write_text("\n".join(out) + "\n")
    r = run("calibrate", extra, "--robot", "robonaut-a", "--mode", "full")
    assert r.returncode == 2 and "torso_lift" in r.stderr and "Traceback" not in r.stderr
    r = run("calibrate", extra, "--robot", "robonaut-a", "--mode", "full",
            "--ignore-column", "torso_lift")
    assert r.returncode == 0, r.stderr
