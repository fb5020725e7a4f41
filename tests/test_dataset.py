"""Tests of the calibration set file: round trips, validation errors with their line and
column, tolerance of foreign CSV habits, durable incremental writing and resume."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from viscal import dataset
from viscal.dataset import (FIXED_COLUMNS, MAX_ANGLE, CalibrationSet, read_set,
                            train_test_split, write_set)
from viscal.errors import DataError, ViscalError
from viscal.setwriter import SetWriter

HEAD = "# viscal-calibration-set: 1\n# robot: test-bot\n# units: m, rad\n# quality: rms\n\n"
COLUMNS = "arm.j1,neck.yaw,x,y,z,valid,reason,stamp,source,rms\n"
ROWS = ("0.1,0.2,0.3,0.4,0.5,1,,1.5,f1,0.01\n"       # line 7
        "0.1,0.2,nan,nan,nan,0,no ball,1.6,f2,nan\n"  # line 8
        "0.3,-0.2,0.1,0.2,1.0,1,,1.7,f3,0.02\n")      # line 9
GOOD = HEAD + COLUMNS + ROWS


def put(tmp_path, text: str, name: str = "set.csv") -> str:
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8"))
    return str(path)


def same(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal as floats, NaN equal to NaN (of either sign), and the same sign of zero."""
    return (a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
            and np.array_equal(np.signbit(a) & ~np.isnan(a), np.signbit(b) & ~np.isnan(b)))


def assert_same_set(a: CalibrationSet, b: CalibrationSet) -> None:
    assert a.joint_names == b.joint_names
    assert same(a.joints, b.joints)
    assert same(a.measured, b.measured)
    assert a.valid.dtype == bool and np.array_equal(a.valid, b.valid)
    assert a.reason == b.reason
    assert same(a.stamp, b.stamp)
    assert a.source == b.source
    assert list(a.quality) == list(b.quality)
    for k in a.quality:
        assert same(a.quality[k], b.quality[k])
    assert a.meta == b.meta
    assert (a.sessions is None) == (b.sessions is None)
    if a.sessions is not None:
        assert a.sessions.dtype == object and a.sessions.tolist() == b.sessions.tolist()


def small_set(n: int = 6, **kw) -> CalibrationSet:
    k = np.arange(n, dtype=float)
    args = dict(joint_names=["arm.j1", "neck.yaw"],
                joints=np.column_stack([0.1 * k, -0.05 * k]),
                measured=np.column_stack([0.01 * k, 0.2 + 0 * k, 1.0 + 0.1 * k]),
                valid=k % 3 != 2, reason=["" if i % 3 != 2 else "blurred" for i in range(n)],
                stamp=10.0 + k, source=[f"cap,{i}" for i in range(n)],
                quality={"rms": 0.001 * k}, meta={"robot": "test-bot", "day": "1"})
    args.update(kw)
    return CalibrationSet.from_arrays(**args)


# --- round trips -------------------------------------------------------------------

name_st = st.from_regex(r"[a-z][a-z0-9_]{0,5}(\.[a-z_][a-z0-9_]{0,5})?", fullmatch=True
                        ).filter(lambda s: s not in (*FIXED_COLUMNS, "session"))
text_st = st.text(st.characters(exclude_characters="\r\n\0", exclude_categories=("Cs",)),
                  max_size=10)
session_st = st.from_regex(r"[A-Za-z0-9_.:\-]{1,64}", fullmatch=True)
meta_key_st = st.from_regex(r"[A-Za-z_][\w.\-]{0,8}", fullmatch=True).filter(
    lambda k: k not in ("robot", "viscal-calibration-set", "units", "quality"))


@st.composite
def calibration_sets(draw):
    n = draw(st.integers(0, 12))
    names = draw(st.lists(name_st, min_size=1, max_size=7, unique=True))
    n_joints = draw(st.integers(1, len(names)))
    joint_names, quality_names = names[:n_joints], names[n_joints:]
    valid = draw(st.lists(st.booleans(), min_size=n, max_size=n))

    def values(limit, ok):
        finite = st.floats(-limit, limit)
        return finite if ok else finite | st.just(math.nan)

    joints = [[draw(values(MAX_ANGLE, v)) for _ in joint_names] for v in valid]
    measured = [[draw(values(20.0, v)) for _ in range(3)] for v in valid]
    column = st.lists(st.floats(), min_size=n, max_size=n)
    texts = st.lists(text_st, min_size=n, max_size=n)
    meta = draw(st.dictionaries(meta_key_st, text_st.map(str.strip), max_size=3))
    pool = draw(st.lists(session_st, min_size=1, max_size=3))
    sessions = draw(st.none() | st.lists(st.sampled_from(pool), min_size=n, max_size=n))
    return CalibrationSet.from_arrays(
        joint_names, np.reshape(joints, (n, len(joint_names))), np.reshape(measured, (n, 3)),
        valid=valid, reason=draw(texts), stamp=draw(column), source=draw(texts),
        quality={q: draw(column) for q in quality_names},
        meta={"robot": draw(text_st.map(str.strip)), **meta}, sessions=sessions)


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cs=calibration_sets())
def test_write_read_round_trip_is_exact(tmp_path, cs):
    path = str(tmp_path / "rt.csv")
    write_set(path, cs)
    back = read_set(path)
    assert_same_set(back, cs)
    assert back.path == path
    # the model's joint names select and order the joint columns
    again = read_set(path, joint_names=cs.joint_names[::-1])
    assert again.joint_names == cs.joint_names[::-1]
    assert same(again.joints, cs.joints[:, ::-1])


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cs=calibration_sets())
def test_set_writer_round_trip_is_exact(tmp_path, cs):
    path = tmp_path / "w.csv"
    if path.exists():
        path.unlink()
    label = None if cs.sessions is None or not len(cs) else cs.sessions[0]
    if label is not None:  # a writer writes one session: the label of its run
        cs.sessions[:] = label
    else:
        cs.sessions = None
    with SetWriter(path, cs.joint_names, cs.meta, quality_names=list(cs.quality),
                   session=label) as w:
        for i in range(len(cs)):
            w.append({n: cs.joints[i, k] for k, n in enumerate(cs.joint_names)},
                     cs.measured[i], valid=bool(cs.valid[i]), reason=cs.reason[i],
                     stamp=cs.stamp[i], source=cs.source[i],
                     quality={q: v[i] for q, v in cs.quality.items()})
        assert len(w) == len(cs)
    assert_same_set(read_set(path), cs)


def test_file_layout_is_as_documented(tmp_path):
    cs = small_set(3)
    path = str(tmp_path / "s.csv")
    write_set(path, cs)
    lines = open(path, encoding="utf-8").read().split("\n")
    assert lines[:6] == ["# viscal-calibration-set: 1", "# robot: test-bot", "# units: m, rad",
                         "# quality: rms", "# day: 1",
                         "arm.j1,neck.yaw,x,y,z,valid,reason,stamp,source,rms"]
    assert lines[6] == "0.0,-0.0,0.0,0.2,1.0,1,,10.0,\"cap,0\",0.0"
    assert lines[8].split(",")[5:7] == ["0", "blurred"]
    assert lines[-1] == "" and len(lines) == 10


def test_example_in_the_docs_reads(tmp_path):
    doc = open(os.path.join(os.path.dirname(__file__), "..", "docs", "calibration-set.md"),
               encoding="utf-8").read()
    example = doc.split("## Example\n\n```\n", 1)[1].split("```", 1)[0]
    cs = read_set(put(tmp_path, example))
    assert cs.joint_names == ["arm.shoulder_roll", "arm.elbow_pitch", "neck.yaw", "neck.pitch"]
    assert list(cs.quality) == ["n_points", "rms"]
    assert cs.meta == {"robot": "robonaut-a", "day": "2024-05-14",
                       "created": "2024-05-14T09:12:03Z"}
    assert cs.valid.tolist() == [True, False, True]
    assert cs.source[0] == "cap1,frame 0" and cs.reason[1] == "fixture not found"


def test_read_good_file(tmp_path):
    cs = read_set(put(tmp_path, GOOD))
    assert cs.joint_names == ["arm.j1", "neck.yaw"]
    assert list(cs.quality) == ["rms"]
    assert cs.meta == {"robot": "test-bot"}
    assert len(cs) == 3
    assert cs.valid.tolist() == [True, False, True]
    assert cs.reason == ["", "no ball", ""]
    assert cs.source == ["f1", "f2", "f3"]
    np.testing.assert_array_equal(cs.joints, [[0.1, 0.2], [0.1, 0.2], [0.3, -0.2]])
    np.testing.assert_array_equal(cs.measured[0], [0.3, 0.4, 0.5])
    assert np.isnan(cs.measured[1]).all()
    np.testing.assert_array_equal(cs.stamp, [1.5, 1.6, 1.7])


def test_undeclared_extra_columns_are_joints_the_model_must_use_or_ignore(tmp_path):
    text = HEAD.replace("# quality: rms\n", "") + COLUMNS + ROWS
    path = put(tmp_path, text)
    assert read_set(path).joint_names == ["arm.j1", "neck.yaw", "rms"]
    # an undeclared column the model does not use is a joint it would silently drop
    with pytest.raises(DataError, match="'rms' is not a joint of the model") as e:
        read_set(path, joint_names=["neck.yaw", "arm.j1"])
    assert e.value.column == "rms" and e.value.line == text.count("\n", 0, text.index(COLUMNS)) + 1
    cs = read_set(path, joint_names=["neck.yaw", "arm.j1"], ignore=["rms"])
    assert cs.joint_names == ["neck.yaw", "arm.j1"]
    assert list(cs.quality) == []
    np.testing.assert_array_equal(cs.joints[2], [-0.2, 0.3])
    # declared quality columns are quality
    cs = read_set(put(tmp_path, HEAD + COLUMNS + ROWS), joint_names=["neck.yaw", "arm.j1"])
    assert list(cs.quality) == ["rms"]


def test_minimal_foreign_csv(tmp_path):
    cs = read_set(put(tmp_path, "j1,x,y,z\n0.5,0.1,0.2,0.3\n"))
    assert cs.joint_names == ["j1"] and cs.valid.tolist() == [True]
    assert cs.reason == [""] and cs.source == [""] and np.isnan(cs.stamp).all()
    assert cs.quality == {} and cs.meta == {}


def test_header_only_file_is_an_empty_set(tmp_path):
    cs = read_set(put(tmp_path, HEAD + COLUMNS))
    assert len(cs) == 0 and cs.joints.shape == (0, 2) and cs.measured.shape == (0, 3)


# --- tolerance ---------------------------------------------------------------------

def test_trailing_comma_crlf_blank_lines_bom_and_spacing(tmp_path):
    lines = GOOD.split("\n")
    messy = "\ufeff" + "\r\n".join(line + "," if line and not line.startswith("#") else line
                                   for line in lines)
    messy = messy.replace("\r\n0.3", "\r\n\r\n   \r\n0.3")  # blank lines between rows
    messy = messy.replace("arm.j1,neck.yaw", "arm.j1 , neck.yaw")  # spaces around names
    messy = messy.replace(",1,,1.7,", ",TRUE,, 1.7 ,")  # boolean word, padded number
    cs = read_set(put(tmp_path, messy))
    assert_same_set(cs, read_set(put(tmp_path, GOOD, "good.csv")))


def test_empty_numeric_cells_are_nan(tmp_path):
    text = GOOD.replace("0.1,0.2,nan,nan,nan,0,no ball,1.6", "0.1,0.2,,,,0,no ball,")
    cs = read_set(put(tmp_path, text))
    assert np.isnan(cs.measured[1]).all() and np.isnan(cs.stamp[1])


def test_invalid_sample_may_have_nan_and_inf(tmp_path):
    text = GOOD.replace("0.1,0.2,nan,nan,nan,0", "nan,inf,inf,nan,-inf,0")
    cs = read_set(put(tmp_path, text))
    assert np.isnan(cs.joints[1, 0]) and np.isinf(cs.joints[1, 1])


def test_free_comments_are_ignored_and_extra_keys_kept(tmp_path):
    text = ("# viscal-calibration-set: 1\n# Captured at 12:30 by Bob\n# robot: r.yaml\n"
            "# noise: 0.001\n#\n" + COLUMNS + ROWS)
    cs = read_set(put(tmp_path, text))
    assert cs.meta == {"robot": "r.yaml", "noise": "0.001"}
    assert cs.joint_names == ["arm.j1", "neck.yaw", "rms"]


# --- read errors -------------------------------------------------------------------

def replace_row(row: int, new: str) -> str:
    """GOOD with data row 0..2 (file lines 7..9) replaced."""
    rows = ROWS.split("\n")
    rows[row] = new
    return HEAD + COLUMNS + "\n".join(rows)


ERRORS = [
    # (file text, line, column, message fragment)
    (HEAD, None, None, "no header row"),
    ("\n \n", None, None, "file is empty"),
    (HEAD + COLUMNS.replace("neck.yaw", "arm.j1") + ROWS, 6, "arm.j1", "duplicate column"),
    (HEAD + COLUMNS.replace("neck.yaw,", ",") + ROWS, 6, None, "column 2 has no name"),
    (replace_row(1, "0.1,0.2,nan,nan,nan,0,no ball,1.6,f2"), 8, None,
     "9 fields, the header has 10"),
    (replace_row(2, "0.3,-0.2,0.1,0.2,1.0,1,,1.7,f3,0.02,"), 9, None,
     "11 fields, the header has 10"),
    (replace_row(2, "0.3,-0.2,0.1,0.2,1.O,1,,1.7,f3,0.02"), 9, "z", "'1.O' is not a number"),
    (replace_row(0, "0.1,0.2,0.3,0.4,0.5,1,,1.5s,f1,0.01"), 7, "stamp", "'1.5s' is not a number"),
    (replace_row(0, "0.1,0.2,0.3,0.4,0.5,1,,1.5,f1,bad"), 7, "rms", "'bad' is not a number"),
    (replace_row(2, "nan,-0.2,0.1,0.2,1.0,1,,1.7,f3,0.02"), 9, "arm.j1",
     "nan in a valid sample"),
    (replace_row(2, "0.3,-0.2,0.1,inf,1.0,1,,1.7,f3,0.02"), 9, "y", "inf in a valid sample"),
    (replace_row(2, "0.3,,0.1,0.2,1.0,1,,1.7,f3,0.02"), 9, "neck.yaw", "nan in a valid sample"),
    (replace_row(2, "0.3,-45,0.1,0.2,1.0,1,,1.7,f3,0.02"), 9, "neck.yaw",
     "angle -45.0 looks like degrees; viscal files are in radians"),
    (replace_row(1, "6.3,0.2,nan,nan,nan,0,no ball,1.6,f2,nan"), 8, "arm.j1", "looks like degrees"),
    (replace_row(0, "0.1,0.2,300,400,500,1,,1.5,f1,0.01"), 7, "x",
     "300.0 looks like millimetres; viscal files are in metres"),
    (replace_row(0, "0.1,0.2,0.3,0.4,0.5,yes,,1.5,f1,0.01"), 7, "valid",
     "valid must be 0, 1, true or false, not 'yes'"),
    (replace_row(0, "0.1,0.2,0.3,0.4,0.5,,,1.5,f1,0.01"), 7, "valid", "not ''"),
    (replace_row(1, '0.1,0.2,nan,nan,nan,0,"no ball,1.6,f2,nan'), 8, None, "malformed CSV"),
    (replace_row(1, '0.1,0.2,nan,nan,nan,0,"no ball"x,1.6,f2,nan'), 8, None, "malformed CSV"),
    (replace_row(1, '0.1,0.2,nan,nan,nan,0,"no\nball",1.6,f2,nan'), 8, None,
     "quoted field runs past the end of the line"),
    (HEAD.replace(": 1", ": 2") + COLUMNS + ROWS, 1, None, "unknown schema version '2'"),
    (HEAD.replace("m, rad", "mm, deg") + COLUMNS + ROWS, 3, None, "units 'mm, deg'"),
    (HEAD.replace("rms", "rms, n_points") + COLUMNS + ROWS, 4, "n_points",
     "declared in the metadata is not in the header"),
    (HEAD + "# robot: other\n" + COLUMNS + ROWS, 6, None, "metadata key 'robot' given twice"),
    (HEAD + COLUMNS.replace(",y,", ",q,") + ROWS, 6, "y", "missing column 'y'"),
    (HEAD + "a.j1,neck.yaw,x,y,z,\n0.1,0.2,0.3,0.4,0.5,\n0.1,0.2,0.3,0.4,0.5,7\n", 8, None,
     "value '7' in the unnamed last column"),
    (HEAD + COLUMNS + ROWS + "0.3,-0.2,0.1,0.2,1.0,1,,1.7,f3,0.", 10, None,
     "line has no line end: the file was cut off"),
]


@pytest.mark.parametrize("text, line, column, fragment", ERRORS)
def test_read_errors_name_line_and_column(tmp_path, text, line, column, fragment):
    path = put(tmp_path, text)
    with pytest.raises(DataError) as info:
        read_set(path)
    err = info.value
    assert fragment in err.detail
    assert (err.path, err.line, err.column) == (path, line, column)
    assert str(err).startswith(path) and str(err).endswith(f": {err.detail}")


def test_missing_joint_column(tmp_path):
    path = put(tmp_path, GOOD)
    with pytest.raises(DataError) as info:
        read_set(path, joint_names=["arm.j1", "arm.elbow_pitch"])
    assert info.value.detail == "missing joint column 'arm.elbow_pitch'"
    assert (info.value.line, info.value.column) == (6, "arm.elbow_pitch")


def test_unreadable_files(tmp_path):
    for path in (str(tmp_path / "nope.csv"), str(tmp_path)):
        with pytest.raises(DataError, match="cannot read") as info:
            read_set(path)
        assert info.value.path == path


def test_not_utf8_names_the_line(tmp_path):
    path = tmp_path / "latin.csv"
    row = "0.1,0.2,0.3,0.4,0.5,1,caf\xe9,1,,0\n".encode("latin-1")
    path.write_bytes((HEAD + COLUMNS).encode() + row)
    with pytest.raises(DataError, match="not UTF-8") as info:
        read_set(path)
    assert info.value.line == 7


def test_error_in_the_earliest_line_wins(tmp_path):
    text = replace_row(2, "0.3,-0.2,0.1,0.2,1.0,1,,x,f3,0.02")
    text = text.replace("1,,1.5,f1,0.01", "1,,1.5,f1,y")
    with pytest.raises(DataError) as info:
        read_set(put(tmp_path, text))
    assert (info.value.line, info.value.column) == (7, "rms")


# --- building, validation ----------------------------------------------------------

@pytest.mark.parametrize("change, fragment", [
    (dict(joints=np.zeros((6, 3))), "joints has shape (6, 3), expected (6, 2)"),
    (dict(measured=np.zeros((6, 2))), "measured has shape"),
    (dict(valid=[2] * 6), "valid must be True/False or 1/0"),
    (dict(stamp=np.zeros(5)), "stamp has shape (5,)"),
    (dict(reason=["a\nb"] * 6), "reason must be text without line breaks"),
    (dict(source=["x"] * 5), "source has 5 entries, expected 6"),
    (dict(joint_names=["arm.j1", "x"]), "fixed column"),
    (dict(joint_names=["arm.j1", "arm.j1"]), "used twice"),
    (dict(joint_names=["arm,j1", "b"]), "bad column name"),
    (dict(joint_names=["#j1", "b"]), "bad column name"),
    (dict(joints=[["a", "b"]] * 6), "joints must be numbers"),
    (dict(measured=np.full((6, 3), 2000.0)), "looks like millimetres"),
])
def test_from_arrays_validates(change, fragment):
    with pytest.raises(DataError) as info:
        small_set(**change)
    assert fragment in info.value.detail


def test_from_arrays_names_the_sample():
    joints = np.zeros((4, 2))
    joints[2, 1] = 90.0
    with pytest.raises(DataError) as info:
        CalibrationSet.from_arrays(["a", "b"], joints, np.zeros((4, 3)))
    assert info.value.detail.startswith("sample 2: angle 90.0 looks like degrees")
    assert info.value.column == "b"
    measured = np.zeros((4, 3))
    measured[3, 0] = np.nan
    with pytest.raises(DataError, match="sample 3: value nan in a valid sample"):
        CalibrationSet.from_arrays(["a", "b"], np.zeros((4, 2)), measured)
    cs = CalibrationSet.from_arrays(["a", "b"], np.zeros((4, 2)), measured,
                                    valid=[1, 1, 1, 0])
    assert cs.valid.tolist() == [True, True, True, False]


@pytest.mark.parametrize("meta, fragment", [
    ({}, "meta has no 'robot'"),
    ({"robot": "r", "units": "m, rad"}, "written by viscal itself"),
    ({"robot": "r", "bad key": "v"}, "bad metadata key"),
    ({"robot": "r", "day": "1\n2"}, "must be one line"),
    ({"robot": " r"}, "without surrounding spaces"),
])
def test_write_set_checks_meta(tmp_path, meta, fragment):
    with pytest.raises(DataError, match=fragment):
        write_set(tmp_path / "m.csv", small_set(meta=meta))
    assert not os.listdir(tmp_path)


def test_write_set_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "s.csv"
    write_set(path, small_set(3))
    before = path.read_bytes()

    def broken_fsync(fd):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(dataset.os, "fsync", broken_fsync)
    with pytest.raises(DataError, match="cannot write: Input/output error"):
        write_set(path, small_set(6))
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["s.csv"]  # no temporary file left behind
    monkeypatch.undo()
    write_set(path, small_set(6))
    assert len(read_set(path)) == 6 and os.listdir(tmp_path) == ["s.csv"]


def test_write_into_missing_directory(tmp_path):
    with pytest.raises(DataError, match="cannot write"):
        write_set(tmp_path / "no" / "s.csv", small_set())


# --- subset, concat, split, joint_matrix -------------------------------------------

def test_subset_by_mask_and_index():
    cs = small_set(6)
    by_mask = cs.subset(cs.valid)
    assert len(by_mask) == 4 and by_mask.valid.all()
    assert by_mask.source == ["cap,0", "cap,1", "cap,3", "cap,4"]
    np.testing.assert_array_equal(by_mask.quality["rms"], [0, 0.001, 0.003, 0.004])
    by_index = cs.subset([5, 0])
    assert by_index.reason == ["blurred", ""]
    np.testing.assert_array_equal(by_index.joints[:, 0], [0.5, 0.0])
    assert len(cs.subset([])) == 0 and cs.subset([]).joints.shape == (0, 2)
    with pytest.raises(IndexError):
        cs.subset(np.ones(5, dtype=bool))


def test_joint_matrix_orders_and_names_missing_column(tmp_path):
    cs = read_set(put(tmp_path, GOOD))
    np.testing.assert_array_equal(cs.joint_matrix(["neck.yaw", "arm.j1"])[2], [-0.2, 0.3])
    with pytest.raises(DataError) as info:
        cs.joint_matrix(["arm.j1", "arm.elbow_pitch"])
    assert info.value.path == cs.path and info.value.column == "arm.elbow_pitch"
    assert "missing joint column 'arm.elbow_pitch'" in str(info.value)


def test_concat_reorders_joints_unites_quality_and_common_meta():
    a = small_set(3)
    b = small_set(2, joint_names=["neck.yaw", "arm.j1"], joints=[[1.0, 2.0], [3.0, 4.0]],
                  measured=np.zeros((2, 3)), valid=None, reason=None, stamp=None,
                  source=None, quality={"n_points": [7, 8]},
                  meta={"robot": "test-bot", "day": "2"})
    cs = CalibrationSet.concat([a, b])
    assert cs.joint_names == ["arm.j1", "neck.yaw"]
    np.testing.assert_array_equal(cs.joints[3:], [[2.0, 1.0], [4.0, 3.0]])
    assert cs.valid.tolist() == [True, True, False, True, True]
    assert cs.reason == ["", "", "blurred", "", ""]
    assert same(cs.quality["rms"], np.array([0, 0.001, 0.002, np.nan, np.nan]))
    assert same(cs.quality["n_points"], np.array([np.nan] * 3 + [7, 8]))
    assert cs.meta == {"robot": "test-bot"}
    assert len(CalibrationSet.concat([a])) == 3


def test_concat_rejects_different_joints():
    other = small_set(2, joint_names=["arm.j1", "arm.j2"], joints=np.zeros((2, 2)),
                      measured=np.zeros((2, 3)), valid=None, reason=None, stamp=None,
                      source=None, quality=None, path="day2.csv")
    with pytest.raises(DataError, match="differ") as info:
        CalibrationSet.concat([small_set(), other])
    assert info.value.path == "day2.csv"
    with pytest.raises(ViscalError):
        CalibrationSet.concat([])


def test_train_test_split_is_reproducible_stratified_and_disjoint():
    n = 50
    cs = small_set(n, joints=np.zeros((n, 2)), measured=np.zeros((n, 3)),
                   valid=np.arange(n) % 5 != 0, reason=None, stamp=np.arange(n, dtype=float),
                   source=None, quality=None)
    train, test = train_test_split(cs, 0.2, seed=3)
    assert (len(train), len(test)) == (40, 10)
    assert (test.valid.sum(), (~test.valid).sum()) == (8, 2)
    both = np.concatenate([train.stamp, test.stamp])
    assert sorted(both.tolist()) == list(range(n))  # disjoint and complete
    assert np.all(np.diff(train.stamp) > 0) and np.all(np.diff(test.stamp) > 0)  # file order
    again = train_test_split(cs, 0.2, seed=3)[1]
    np.testing.assert_array_equal(again.stamp, test.stamp)
    other = train_test_split(cs, 0.2, seed=4)[1]
    assert not np.array_equal(other.stamp, test.stamp)
    for bad in (0, 1, -0.1, 1.5):
        with pytest.raises(ViscalError, match="between 0 and 1"):
            train_test_split(cs, bad)


# --- SetWriter ---------------------------------------------------------------------

JOINTS = ["arm.j1", "neck.yaw"]
META = {"robot": "test-bot", "day": "1"}


def test_set_writer_puts_each_sample_on_disk_before_returning(tmp_path):
    path = tmp_path / "cap.csv"
    with SetWriter(path, JOINTS, META, quality_names=["rms", "n_points"]) as w:
        assert len(read_set(path)) == 0 and len(w) == 0
        w.append({"neck.yaw": 0.2, "arm.j1": 0.1}, (0.3, 0.4, 0.5), stamp=1.0, source="f1",
                 quality={"rms": 0.01})
        assert read_set(path).joints.tolist() == [[0.1, 0.2]]  # while still open
        w.append([0.3, -0.2], None, valid=False, reason="no ball", source="f2")
        assert len(w) == 2
    cs = read_set(path)
    assert cs.valid.tolist() == [True, False] and cs.reason == ["", "no ball"]
    assert np.isnan(cs.measured[1]).all()
    assert cs.quality["rms"][0] == 0.01 and np.isnan(cs.quality["n_points"]).all()
    assert cs.meta == META


@pytest.mark.parametrize("args, fragment", [
    (({"arm.j1": 0.1}, (0, 0, 1)), "missing ['neck.yaw']"),
    (({"arm.j1": 0.1, "neck.yaw": 0, "arm.j9": 1}, (0, 0, 1)), "unknown ['arm.j9']"),
    (([0.1, 0.2, 0.3], (0, 0, 1)), "joints has shape (1, 3)"),
    (([0.1, 90.0], (0, 0, 1)), "sample 1: angle 90.0 looks like degrees"),
    (([0.1, 0.2], (0, 0, 1000.0)), "sample 1: 1000.0 looks like millimetres"),
    (([0.1, 0.2], (0, math.nan, 1)), "sample 1: value nan in a valid sample"),
])
def test_set_writer_rejects_bad_samples_and_writes_nothing(tmp_path, args, fragment):
    path = tmp_path / "cap.csv"
    with SetWriter(path, JOINTS, META) as w:
        w.append([0.0, 0.0], (0, 0, 1))
        with pytest.raises(DataError) as info:
            w.append(*args)
        assert fragment in info.value.detail and info.value.path == str(path)
        with pytest.raises(DataError, match="unknown quality fields"):
            w.append([0.0, 0.0], (0, 0, 1), quality={"rms": 1})
        assert len(w) == 1
    assert len(read_set(path)) == 1


def test_set_writer_refuses_to_clobber_and_resumes(tmp_path):
    path = tmp_path / "cap.csv"
    with SetWriter(path, JOINTS, META) as w:
        w.append([0.1, 0.2], (0, 0, 1))
    with pytest.raises(DataError, match="file exists; pass resume=True"):
        SetWriter(path, JOINTS, META)
    with SetWriter(path, JOINTS, {"robot": "test-bot", "day": "2"}, resume=True) as w:
        assert len(w) == 1
        w.append([0.3, 0.4], (0, 0, 2))
        assert len(w) == 2
    cs = read_set(path)
    np.testing.assert_array_equal(cs.joints, [[0.1, 0.2], [0.3, 0.4]])
    assert cs.meta["day"] == "1"  # the file's own metadata is kept
    with SetWriter(tmp_path / "new.csv", JOINTS, META, resume=True) as w:  # nothing to resume
        assert len(w) == 0
    assert len(read_set(tmp_path / "new.csv")) == 0


def test_resume_validates_the_header(tmp_path):
    path = tmp_path / "cap.csv"
    SetWriter(path, JOINTS, META, quality_names=["rms"]).close()
    with pytest.raises(DataError, match="does not match") as info:
        SetWriter(path, JOINTS, META, resume=True)
    assert info.value.line == 6
    with pytest.raises(DataError, match="does not match"):
        SetWriter(path, JOINTS[::-1], META, quality_names=["rms"], resume=True)
    with pytest.raises(DataError, match="robot 'test-bot'"):
        SetWriter(path, JOINTS, {"robot": "other"}, quality_names=["rms"], resume=True)
    with pytest.raises(DataError, match="missing joint column 'arm.j2'"):
        SetWriter(path, ["arm.j1", "arm.j2"], META, quality_names=["rms"], resume=True)


def test_resume_after_truncation_mid_line(tmp_path):
    path = tmp_path / "cap.csv"
    with SetWriter(path, JOINTS, META, quality_names=["rms"]) as w:
        for i in range(5):
            w.append([0.01 * i, 0.02 * i], (0.1, 0.2, 1.0 + i), source=f"frame {i}",
                     quality={"rms": i})
    data = path.read_bytes()
    cut = data.rfind(b"frame 4")  # kill the writer in the middle of the last sample
    path.write_bytes(data[:cut])
    with pytest.raises(DataError, match="line has no line end") as info:
        read_set(path)
    assert info.value.line == 11  # 5 metadata lines, header, samples on lines 7..11
    with SetWriter(path, JOINTS, META, quality_names=["rms"], resume=True) as w:
        assert len(w) == 4
        assert path.read_bytes() == data[:data.rfind(b"\n", 0, cut) + 1]  # partial line gone
        w.append([0.5, 0.6], (0.1, 0.2, 9.0), source="frame 4 again")
    cs = read_set(path)
    assert cs.source == ["frame 0", "frame 1", "frame 2", "frame 3", "frame 4 again"]
    np.testing.assert_array_equal(cs.measured[:, 2], [1, 2, 3, 4, 9])


def test_resume_does_not_touch_a_file_it_rejects(tmp_path):
    path = tmp_path / "model.yaml"
    path.write_bytes(b"name: robonaut\njoints: [a, b]")
    with pytest.raises(DataError):
        SetWriter(path, JOINTS, META, resume=True)
    assert path.read_bytes() == b"name: robonaut\njoints: [a, b]"


CAPTURE = textwrap.dedent("""
    import sys
    from viscal.setwriter import SetWriter
    with SetWriter(sys.argv[1], ["arm.j1", "neck.yaw"], {"robot": "test-bot"},
                   quality_names=["rms"], resume=True) as w:
        i = len(w)
        while True:
            w.append([i * 1e-4, -i * 1e-4], (i * 1e-3, 0.5, 1.0), stamp=i * 0.01,
                     source=f"frame {i}, run", quality={"rms": i})
            print(i, flush=True)  # reported only once the sample is durable
            i += 1
""")


def test_sigkill_while_appending_loses_no_reported_sample(tmp_path):
    path = tmp_path / "cap.csv"
    reported = -1
    for run in range(2):  # the second run resumes the file the first left behind
        proc = subprocess.Popen([sys.executable, "-c", CAPTURE, str(path)],
                                stdout=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        target = reported + 150
        while reported < target and time.monotonic() < deadline:
            reported = int(proc.stdout.readline())
        os.kill(proc.pid, signal.SIGKILL)
        reported = max([reported, *map(int, proc.stdout.read().split())])
        proc.wait()
        proc.stdout.close()
        assert proc.returncode == -signal.SIGKILL
        assert reported >= target
        with SetWriter(path, JOINTS, {"robot": "test-bot"}, quality_names=["rms"],
                       resume=True) as w:
            assert len(w) in (reported + 1, reported + 2)  # the last one may be unreported
        cs = read_set(path)
        k = np.arange(len(cs))
        np.testing.assert_array_equal(cs.joints, np.column_stack([k * 1e-4, -k * 1e-4]))
        np.testing.assert_array_equal(cs.measured[:, 0], k * 1e-3)
        np.testing.assert_array_equal(cs.quality["rms"], k)
        assert cs.source == [f"frame {i}, run" for i in k]
        reported = len(cs) - 1


def test_10k_rows_round_trip(tmp_path):
    """A large file reads back exactly (its speed is measured in bench/dataset.py, not here)."""
    rng = np.random.default_rng(0)
    n = 10_000
    names = [f"arm.j{i}" for i in range(7)] + ["neck.yaw", "neck.pitch"]
    cs = CalibrationSet.from_arrays(
        names, rng.uniform(-3, 3, (n, 9)), rng.uniform(-1, 1, (n, 3)),
        valid=rng.random(n) > 0.1, stamp=np.arange(n) * 0.1,
        source=[f"cap,frame {i}" for i in range(n)],
        quality={"n_points": rng.integers(0, 900, n), "rms": rng.random(n)},
        meta={"robot": "test-bot"})
    path = tmp_path / "big.csv"
    write_set(path, cs)
    back = read_set(path, names)
    assert_same_set(back, cs)
