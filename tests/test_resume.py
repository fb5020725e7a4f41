"""Resume by configuration id, whole-file summaries, plain progress lines in logs, and no
stray temporary files (issue 12, items 6 and 8)."""

import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from viscal.capture.active import Progress, collect, config_ids, terminal_progress
from viscal.capture.configs import write_configs
from viscal.plan.generate import generate_configs
from viscal.dataset import read_set, write_set
from viscal.errors import DataError, RobotError
from viscal.fileio import atomic_write_text, remove_stale_temporaries
from viscal.robots import load_robot
from viscal.sim.robot import SimRobot
from viscal.vision.ballfinder import BallFinder

VISCAL = str(Path(sys.executable).with_name("viscal"))


@pytest.fixture(scope="module")
def model():
    return load_robot("robonaut-a")


@pytest.fixture(scope="module")
def configs(model):
    return generate_configs(model, 6, np.random.default_rng(5))


def _finder(model):
    return BallFinder(SimRobot().camera, model.fixture.radius, seed_error=0.25,
                      noise=SimRobot().depth_noise)


def _interrupted_set(tmp_path, model, configs, n=3):
    path = tmp_path / "set.csv"
    with pytest.raises(RobotError):
        collect(SimRobot(fail_after_frames=n), model, configs, str(path), _finder(model))
    return path


def _duplicate_row(path, k):
    """Duplicate the k-th data row in place (a copy-paste slip, or a replayed append)."""
    lines = path.read_text().splitlines(keepends=True)
    first = next(i for i, line in enumerate(lines) if not line.startswith("#")) + 1
    lines.insert(first + k + 1, lines[first + k])
    path.write_text("".join(lines))


def test_a_duplicated_row_does_not_shift_the_configurations(tmp_path, model, configs):
    path = _interrupted_set(tmp_path, model, configs)
    _duplicate_row(path, 0)                          # config 0 twice, configs 1, 2 once
    prog = collect(SimRobot(), model, configs, str(path), _finder(model), resume=True)
    cs = read_set(path, model.joint_names)
    ids = config_ids(cs, configs)
    assert sorted(ids.tolist()) == [0, 0, 1, 2, 3, 4, 5]  # by count: 2 twice, 1... never 2
    np.testing.assert_allclose(cs.joints[ids == 2][0], configs[2], atol=1e-3)
    assert prog.repeated == {0: 2}
    # the progress is the whole file's
    assert prog.done == len(cs) == 7 and prog.total == 7
    assert prog.valid == int(cs.valid.sum()) and len(prog.errors) == prog.valid


def test_rows_without_an_id_are_matched_by_their_joints(tmp_path, model, configs):
    path = _interrupted_set(tmp_path, model, configs, 2)
    text = path.read_text().replace("config 1; ", "")  # another tool's source column
    path.write_text(text)
    cs = read_set(path, model.joint_names)
    assert config_ids(cs, configs).tolist() == [0, 1]
    far = configs + 0.5
    assert config_ids(cs, far).tolist() == [0, -1]
    # a row that is none of the configurations (no id in range, joints elsewhere): refused,
    # the file untouched
    cs.source[0] = "config 99; elsewhere"
    cs.joints[0, 0] += 0.3
    write_set(path, cs)
    before = path.read_bytes()
    with pytest.raises(DataError, match="sample 0 .* none of the configurations"):
        collect(SimRobot(), model, configs, str(path), _finder(model), resume=True)
    assert path.read_bytes() == before


def test_cli_resume_summary_counts_the_whole_file(tmp_path, model, configs):
    cfg = tmp_path / "c.yaml"
    write_configs(cfg, model.joint_names, configs, {"robot": model.name})
    out = tmp_path / "d.csv"
    args = [VISCAL, "collect", "--robot", "sim:robonaut-a", "--configs", cfg, "-o", out]
    r = subprocess.run(args + ["--sim-fail-after", "3", "--quiet"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    _duplicate_row(out, 1)
    r = subprocess.run(args + ["--resume"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    cs = read_set(out)
    assert len(cs) == 7
    assert f"{len(cs)} samples ({int(cs.valid.sum())} valid)" in r.stdout
    assert "1 (2 rows)" in r.stdout
    # stderr is not a terminal here: plain progress lines, no carriage returns
    assert "\r" not in r.stderr and "7/7 samples" in r.stderr


def test_progress_into_a_log_is_plain_periodic_lines():
    log = io.StringIO()
    prog = Progress(total=65)
    for k in range(1, 66):
        prog.done = k
        terminal_progress(prog, log)
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue()
    assert len(lines) == 11 and lines[-1].startswith("65/65 samples")

    class Tty(io.StringIO):
        def isatty(self):
            return True
    tty = Tty()
    prog.done = 3
    terminal_progress(prog, tty)
    assert tty.getvalue().startswith("\r[")


def test_no_temporary_file_survives_a_failed_or_interrupted_write(tmp_path, monkeypatch):
    out = tmp_path / "out.yaml"

    def interrupt(fd):
        raise KeyboardInterrupt
    monkeypatch.setattr(os, "fsync", interrupt)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_text(out, "a: 1\n")
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []
    atomic_write_text(out, "a: 1\n")
    assert [p.name for p in tmp_path.iterdir()] == ["out.yaml"]


def test_temporaries_of_killed_writers_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    out = tmp_path / "out.yaml"
    stale = tmp_path / f".out.yaml.{dead}.k3j2.tmp"
    alive = tmp_path / f".out.yaml.{os.getpid()}.x9.tmp"   # a writer still running
    other = tmp_path / f".other.yaml.{dead}.z.tmp"
    for p in (stale, alive, other):
        p.write_text("half")
    assert remove_stale_temporaries(out) == [stale]
    stale.write_text("half")
    atomic_write_text(out, "a: 1\n")                      # the next write cleans up
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [alive.name, other.name, "out.yaml"])


def test_sigterm_unwinds_the_cli(tmp_path):
    """SIGTERM becomes an exit that runs cleanup (exit code 143), not a vanishing process."""
    code = ("import os, signal, sys\n"
            "from viscal import cli\n"
            "def hang(args):\n"
            "    try:\n"
            "        os.kill(os.getpid(), signal.SIGTERM)\n"
            "    finally:\n"
            "        print('cleaned up', flush=True)\n"
            "import argparse\n"
            "cli.build_parser = lambda c: (lambda p: (p.set_defaults(func=hang, command='x'), p)[1])("
            "argparse.ArgumentParser())\n"
            "sys.exit(cli.main([]))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 143 and "cleaned up" in r.stdout, (r.returncode, r.stderr)
