"""``viscal report`` goes through the sanity gates of ``viscal calibrate`` (issue 24, item 7):
data calibrate refuses (decimetres, swapped columns) make report exit 2 with the same one
line and write no report; ``--force`` reports anyway with the failures as warnings."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from viscal.dataset import CalibrationSet, write_set
from viscal.robots import load_robot
from viscal.sim.truth import as_built, measure, sample_configurations

VISCAL = str(Path(sys.executable).with_name("viscal"))


def run(*args):
    return subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True)


@pytest.mark.parametrize("bad, needle", [(lambda y: y * 10, "decimetres"),
                                         (lambda y: y[:, [2, 1, 0]], "look swapped")])
def test_report_refuses_what_calibrate_refuses_and_force_goes_on(tmp_path, bad, needle):
    robot = load_robot("robonaut-a")
    truth = as_built(robot, 0)
    rng = np.random.default_rng(11)
    q = sample_configurations(truth, 67, rng)
    y = bad(measure(truth, q, 0.01, rng))
    write_set(tmp_path / "s.csv", CalibrationSet.from_arrays(robot.joint_names, q, y,
                                                             meta={"robot": robot.name}))
    cal = run("calibrate", tmp_path / "s.csv", "--robot", "robonaut-a", "--no-record")
    rep = run("report", tmp_path / "s.csv", "--robot", "robonaut-a", "-o", tmp_path / "rep")
    assert cal.returncode == rep.returncode == 2
    line = rep.stderr.strip()
    assert len(line.splitlines()) == 1 and needle in line and "--force" in line, line
    assert line.split("error: ", 1)[1] == cal.stderr.strip().split("error: ", 1)[1]
    assert not (tmp_path / "rep").exists()
    forced = run("report", tmp_path / "s.csv", "--robot", "robonaut-a", "--force",
                 "-o", tmp_path / "rep")
    assert forced.returncode == 0, forced.stderr
    assert "viscal report: warning:" in forced.stderr and needle in forced.stderr
    assert (tmp_path / "rep" / "report.html").exists()
