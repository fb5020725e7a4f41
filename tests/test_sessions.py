"""Session labels in calibration sets: the optional ``session`` column read, validated and
written; kept through subset, split and concatenation; continued by resumed captures;
set by ``import-csv --session`` and by ``collect`` on the simulator."""

from __future__ import annotations

import calendar
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from viscal.dataset import (DEFAULT_SESSION, SESSION_MAX, CalibrationSet, concat_sets, file_session_label, read_set, session_labels,
                            train_test_split, utc_session_label, write_set)
from viscal.errors import DataError
from viscal.setwriter import SetWriter

VISCAL = str(Path(sys.executable).with_name("viscal"))
HEAD = "# viscal-calibration-set: 1\n# robot: test-bot\n# units: m, rad\n\n"
COLUMNS = "arm.j1,x,y,z,valid,reason,stamp,source,session\n"
ROWS = ("0.1,0.3,0.4,0.5,1,,1.5,f1,day1\n"          # line 6
        "0.2,nan,nan,nan,0,no ball,1.6,f2,day1\n"   # line 7
        "0.3,0.1,0.2,1.0,1,,1.7,f3,day2:regrasp\n")  # line 8
JOINTS = ["arm.j1", "neck.yaw"]
META = {"robot": "test-bot"}


def put(tmp_path, text: str, name: str = "set.csv") -> str:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


def make(n: int, sessions=None, path=None) -> CalibrationSet:
    k = np.arange(n, dtype=float)
    return CalibrationSet.from_arrays(JOINTS, np.column_stack([0.1 * k, -0.1 * k]),
                                      np.column_stack([0 * k, 0 * k, 1 + 0.1 * k]),
                                      meta=META, path=path, sessions=sessions)


# --- reading and writing -----------------------------------------------------------

def test_read_session_column_anywhere_and_write_it_after_source(tmp_path):
    text = HEAD + "session," + COLUMNS.replace(",session", "") + "".join(
        r.rsplit(",", 1)[1].strip() + "," + r.rsplit(",", 1)[0] + "\n" for r in ROWS.splitlines())
    cs = read_set(put(tmp_path, text))
    assert cs.joint_names == ["arm.j1"]                 # not taken for a joint
    assert cs.sessions.dtype == object
    assert cs.sessions.tolist() == ["day1", "day1", "day2:regrasp"]
    out = tmp_path / "out.csv"
    write_set(out, cs)
    header = [line for line in out.read_text().splitlines() if not line.startswith("#")][0]
    assert header == COLUMNS.strip()
    assert read_set(out).sessions.tolist() == cs.sessions.tolist()


def test_a_set_without_the_column_has_none_and_writes_none(tmp_path):
    cs = make(3)
    assert cs.sessions is None
    write_set(tmp_path / "a.csv", cs)
    assert "session" not in (tmp_path / "a.csv").read_text()
    assert read_set(tmp_path / "a.csv").sessions is None


def test_labels_with_spaces_around_are_trimmed(tmp_path):
    cs = read_set(put(tmp_path, HEAD + COLUMNS + ROWS.replace(",day1\n", ", day1 \n")))
    assert cs.sessions.tolist() == ["day1", "day1", "day2:regrasp"]


@pytest.mark.parametrize("label, line", [
    ("", 7), ("  ", 7), ("day 1", 7), ("day/1", 7), ('"a,b"', 7), ("é", 7),
    ("x" * (SESSION_MAX + 1), 7)])
def test_bad_label_names_file_line_and_column(tmp_path, label, line):
    rows = ROWS.splitlines(keepends=True)
    rows[1] = rows[1].replace(",day1", f",{label}")
    path = put(tmp_path, HEAD + COLUMNS + "".join(rows))
    with pytest.raises(DataError) as info:
        read_set(path)
    err = info.value
    assert (err.path, err.line, err.column) == (path, line, "session")
    assert "must be 1 to 64 characters of A-Za-z0-9_.:-" in err.detail


def test_the_earliest_bad_line_wins_between_labels_and_values(tmp_path):
    rows = ROWS.splitlines(keepends=True)
    rows[2] = rows[2].replace("0.3,0.1", "0.3,nan")          # line 8: NaN in a valid sample
    bad_label = [rows[0].replace(",day1", ",bad label"), rows[1], rows[2]]
    with pytest.raises(DataError) as info:
        read_set(put(tmp_path, HEAD + COLUMNS + "".join(bad_label)))
    assert (info.value.line, info.value.column) == (6, "session")
    late_label = [rows[0], rows[1], rows[2].replace("day2:regrasp", "bad label")]
    rows.insert(0, "0.0,nan,0,1,1,,1,f0,day0\n")              # line 6: NaN first
    with pytest.raises(DataError) as info:
        read_set(put(tmp_path, HEAD + COLUMNS + rows[0] + "".join(late_label)))
    assert (info.value.line, info.value.column) == (6, "x")


@pytest.mark.parametrize("sessions, fragment", [
    (["a", "b"], "sessions has shape (2,), expected (3,)"),
    (["a", "", "c"], "sample 1: session label ''"),
    (["a", "b", 7], "sample 2: session label 7"),
    ("with space", "sample 0: session label 'with space'"),
])
def test_from_arrays_and_write_set_refuse_bad_labels(sessions, fragment):
    with pytest.raises(DataError) as info:
        make(3, sessions=sessions)
    assert fragment in info.value.detail and info.value.column == "session"


def test_write_set_refuses_labels_changed_to_bad_ones(tmp_path):
    cs = make(3, sessions="a")
    cs.sessions[1] = "no good"
    with pytest.raises(DataError, match="sample 1: session label 'no good'"):
        write_set(tmp_path / "x.csv", cs)
    assert not (tmp_path / "x.csv").exists()


def test_session_is_a_reserved_column_name():
    with pytest.raises(DataError, match="fixed column"):
        CalibrationSet.from_arrays(["arm.j1"], [[0.0]], [[0, 0, 1]], meta=META,
                                   quality={"session": [1.0]})


# --- subset, split, concat, labels -------------------------------------------------

def test_subset_and_split_keep_each_rows_label():
    labels = [f"s{i % 3}" for i in range(30)]
    cs = make(30, sessions=labels)
    sub = cs.subset([29, 0, 4])
    assert sub.sessions.tolist() == ["s2", "s0", "s1"]
    assert cs.subset(np.zeros(30, dtype=bool)).sessions.tolist() == []
    train, test = train_test_split(cs, 0.3, seed=1)
    by_row = dict(zip(cs.measured[:, 2].tolist(), labels))
    for part in (train, test):
        assert part.sessions.tolist() == [by_row[z] for z in part.measured[:, 2].tolist()]
    assert train.subset([]).sessions is not None and make(2).subset([0]).sessions is None


def test_session_labels_in_order_of_first_appearance():
    cs = make(6, sessions=["b", "a", "b", "c", "a", "c"])
    labels, index = session_labels(cs)
    assert labels == ["b", "a", "c"]
    assert index.tolist() == [0, 1, 0, 2, 1, 2] and index.dtype == np.int64
    assert [labels[i] for i in index] == cs.sessions.tolist()
    labels, index = session_labels(make(4))
    assert labels == [DEFAULT_SESSION] and index.tolist() == [0, 0, 0, 0]
    labels, index = session_labels(make(0, sessions=[]))
    assert labels == [] and index.shape == (0,)


def test_concat_labels_sets_without_a_column_by_their_file():
    a = make(2, sessions=["morning", "noon"], path="/d/day1.csv")
    b = make(3, path="/d/day 2.csv")                     # no column: from its file name
    c = make(1, path="/other/day 2.csv")                 # same stem: made unique
    d = make(1, sessions="day_2", path="e.csv")          # an existing label is never reused
    cs = concat_sets([a, b, c, d])
    assert cs.sessions.tolist() == ["morning", "noon", "day_2-2", "day_2-2", "day_2-2",
                                    "day_2-3", "day_2"]
    assert CalibrationSet.concat([a, b]).sessions.tolist() == ["morning", "noon"] + ["day_2"] * 3
    assert concat_sets([b, c]).sessions is None          # nobody has labels: none invented
    assert concat_sets([b, c], file_sessions=True).sessions.tolist() == (
        ["day_2"] * 3 + ["day_2-2"])
    assert concat_sets([b], file_sessions=True).sessions.tolist() == ["day_2"] * 3
    assert concat_sets([make(1)], file_sessions=True).sessions.tolist() == ["set"]


def test_file_session_label_and_utc_label():
    assert file_session_label("/x/TIAGo run #3.csv") == "TIAGo_run__3"
    assert file_session_label("a" * 80 + ".csv") == "a" * SESSION_MAX
    assert file_session_label(None) == "set"
    assert utc_session_label(0.0) == "19700101T000000Z"
    assert utc_session_label(1715677923.9) == "20240514T091203Z"
    assert re.fullmatch(r"\d{8}T\d{6}Z", utc_session_label())


def test_concat_of_read_files_with_and_without_sessions(tmp_path):
    write_set(tmp_path / "old.csv", make(2))
    write_set(tmp_path / "new.csv", make(2, sessions="20240514T091203Z"))
    cs = concat_sets([read_set(tmp_path / "new.csv"), read_set(tmp_path / "old.csv")])
    assert session_labels(cs)[0] == ["20240514T091203Z", "old"]


# --- SetWriter ---------------------------------------------------------------------

def test_writer_labels_rows_and_resume_continues_the_last_label(tmp_path):
    path = tmp_path / "cap.csv"
    with SetWriter(path, JOINTS, META, default_session="run1") as w:
        assert w.session == "run1"
        w.append([0.1, 0.2], (0, 0, 1))
    with SetWriter(path, JOINTS, META, resume=True, default_session="run2") as w:
        assert w.session == "run1"                       # continues: same run
        w.append([0.2, 0.2], (0, 0, 1))
    with SetWriter(path, JOINTS, META, resume=True, session="run3",
                   default_session="ignored") as w:
        w.append([0.3, 0.2], (0, 0, 1))
    assert read_set(path).sessions.tolist() == ["run1", "run1", "run3"]
    with SetWriter(path, JOINTS, META, resume=True) as w:
        assert w.session == "run3"


def test_writer_without_labels_and_old_files(tmp_path):
    path = tmp_path / "old.csv"
    with SetWriter(path, JOINTS, META) as w:             # as before: no column
        assert w.session is None
        w.append([0.1, 0.2], (0, 0, 1))
    with SetWriter(path, JOINTS, META, resume=True, default_session="run2") as w:
        assert w.session is None                         # an old file stays unlabelled
        w.append([0.2, 0.2], (0, 0, 1))
    assert read_set(path).sessions is None and len(read_set(path)) == 2
    before = path.read_bytes()
    with pytest.raises(DataError, match="no 'session' column") as info:
        SetWriter(path, JOINTS, META, resume=True, session="run3")
    assert info.value.line == 4 and path.read_bytes() == before
    empty = tmp_path / "empty.csv"
    SetWriter(empty, JOINTS, META, session="s").close()
    with pytest.raises(DataError, match="no rows to continue the label of"):
        SetWriter(empty, JOINTS, META, resume=True)
    with SetWriter(empty, JOINTS, META, resume=True, default_session="t") as w:
        assert w.session == "t"


def test_writer_refuses_a_bad_label_before_touching_the_file(tmp_path):
    with pytest.raises(DataError, match="session 'a b' must be"):
        SetWriter(tmp_path / "n.csv", JOINTS, META, session="a b")
    with pytest.raises(DataError, match="default session ''"):
        SetWriter(tmp_path / "n.csv", JOINTS, META, default_session="")
    assert not (tmp_path / "n.csv").exists()


# --- capture: import-csv, collect, observe -----------------------------------------

def _viscal(*args):
    return subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True,
                          timeout=300)


def _foreign(tmp_path) -> Path:
    from viscal.robots import load_robot
    names = load_robot("robonaut-a").joint_names
    rows = [",".join(["0.1"] * len(names) + ["0.05", "-0.02", "0.7", f"run{i // 2}"])
            for i in range(4)]
    path = tmp_path / "foreign.csv"
    path.write_text(",".join([*names, "x", "y", "z", "run"]) + "\n" + "\n".join(rows) + "\n")
    return path


def test_cli_import_csv_session_end_to_end(tmp_path):
    foreign = _foreign(tmp_path)
    out = tmp_path / "imported.csv"
    r = _viscal("import-csv", foreign, "--robot", "robonaut-a", "--session", "lab:2024-05-14",
                "-o", out)
    assert r.returncode == 0, r.stderr
    assert "4 samples, 1 session (lab:2024-05-14)" in r.stdout
    assert read_set(out).sessions.tolist() == ["lab:2024-05-14"] * 4
    r = _viscal("import-csv", foreign, "--robot", "robonaut-a", "--map", "session=run",
                "-o", tmp_path / "mapped.csv")
    assert r.returncode == 0, r.stderr
    assert read_set(tmp_path / "mapped.csv").sessions.tolist() == ["run0", "run0", "run1", "run1"]
    r = _viscal("import-csv", foreign, "--robot", "robonaut-a", "-o", tmp_path / "plain.csv")
    assert r.returncode == 0 and read_set(tmp_path / "plain.csv").sessions is None
    r = _viscal("import-csv", foreign, "--robot", "robonaut-a", "--session", "day 1",
                "-o", tmp_path / "bad.csv")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "--session 'day 1' must be 1 to 64 characters" in r.stderr and "foreign.csv" in r.stderr
    assert not (tmp_path / "bad.csv").exists()
    foreign.write_text(foreign.read_text().replace("run1\n", "run 1\n", 1))
    r = _viscal("import-csv", foreign, "--robot", "robonaut-a", "--map", "session=run",
                "-o", tmp_path / "bad.csv")
    assert r.returncode == 2 and "line 4" in r.stderr and "column 'run'" in r.stderr
    r = _viscal("import-csv", foreign, "--robot", "robonaut-a", "--map", "session=run",
                "--session", "a", "-o", tmp_path / "bad.csv")
    assert r.returncode == 2 and "not both" in r.stderr


def test_collect_tags_its_run_and_resume_keeps_the_label(tmp_path):
    from viscal.capture.active import collect
    from viscal.plan.generate import generate_configs
    from viscal.errors import RobotError
    from viscal.robots import load_robot
    from viscal.sim.robot import SimRobot
    from viscal.vision.ballfinder import BallFinder

    model = load_robot("robonaut-a")
    configs = generate_configs(model, 4, np.random.default_rng(5))
    path = tmp_path / "c.csv"
    finder = BallFinder(SimRobot().camera, model.fixture.radius, seed_error=0.25,
                        noise=SimRobot().depth_noise)
    t0 = time.time()
    with pytest.raises(RobotError, match="stopped answering"):
        collect(SimRobot(fail_after_frames=2), model, configs, str(path), finder)
    label = read_set(path).sessions.tolist()
    assert len(label) == 2 and label[0] == label[1]
    started = calendar.timegm(time.strptime(label[0], "%Y%m%dT%H%M%SZ"))
    assert t0 - 1 <= started <= time.time()                  # the run's start, in UTC
    with pytest.raises(RobotError):
        collect(SimRobot(fail_after_frames=1), model, configs, str(path), finder, resume=True)
    prog = collect(SimRobot(), model, configs, str(path), finder, resume=True,
                   session="regrasped")
    assert prog.session == "regrasped" and prog.done == 4
    cs = read_set(path, model.joint_names)
    assert cs.sessions.tolist() == [label[0]] * 3 + ["regrasped"]
    assert session_labels(cs)[0] == [label[0], "regrasped"]


def test_cli_collect_session_and_bad_label(tmp_path):
    from viscal.capture.configs import write_configs
    from viscal.plan.generate import generate_configs
    from viscal.robots import load_robot

    model = load_robot("robonaut-a")
    cfg = tmp_path / "c.yaml"
    write_configs(cfg, model.joint_names, generate_configs(model, 2, np.random.default_rng(3)),
                  {"robot": model.name})
    out = tmp_path / "d.csv"
    r = _viscal("collect", "--robot", "sim:robonaut-a", "--configs", cfg, "-o", out,
                "--session", "bad label", "--quiet")
    assert r.returncode == 2 and "session 'bad label' must be" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()
    r = _viscal("collect", "--robot", "sim:robonaut-a", "--configs", cfg, "-o", out,
                "--session", "board-taped", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "session board-taped" in r.stdout
    assert read_set(out).sessions.tolist() == ["board-taped"] * 2


def test_observe_tags_its_run(tmp_path):
    from viscal.capture.passive import observe
    from viscal.plan.generate import generate_configs
    from viscal.robots import load_robot
    from viscal.sim.robot import SimRobot
    from viscal.vision.ballfinder import BallFinder

    model = load_robot("robonaut-a")
    r = SimRobot()
    duration = r.start_teleop(generate_configs(model, 1, np.random.default_rng(5)),
                              speed=0.5, dwell=3.0)
    st = observe(r, model, str(tmp_path / "p.csv"),
                 BallFinder(r.camera, model.fixture.radius, seed_error=0.25,
                            noise=r.depth_noise), duration + 1.0,
                 session="teleop:1")
    cs = read_set(tmp_path / "p.csv")
    assert st.session == "teleop:1" and len(cs) == 1 and cs.sessions.tolist() == ["teleop:1"]


def test_the_parsers_copy_of_the_label_rules_is_the_rule():
    import viscal.capture.cli as capture_cli
    from viscal import sessions
    assert (capture_cli.SESSION_MAX, capture_cli.SESSION_CHARS) == (sessions.SESSION_MAX,
                                                                     sessions.SESSION_CHARS)
