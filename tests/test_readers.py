"""The smallest reproducing inputs of issue 12's file faults, each refused with a typed,
one-line error naming the file (and line and field where there is one)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from viscal.calibrate.selection import select
from viscal.capture.configs import read_configs
from viscal.capture.importcsv import import_csv
from viscal.dataset import read_set, write_set, CalibrationSet
from viscal.errors import CalibrationError, DataError, ModelError, VisionError
from viscal.robots import load_model, load_robot, save_model
from viscal.robots.convert import urdf_from_dh
from viscal.robots.urdf import model_from_urdf
from viscal.vision.camera import load_camera

BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{q}: &{q} [{', '.join([f'*{p}'] * 9)}]\n" for p, q in zip("abcde", "bcdef"))


@pytest.fixture(scope="module")
def robot():
    return load_robot("robonaut-a")


@pytest.fixture
def model_text(tmp_path, robot):
    save_model(robot, tmp_path / "base.yaml")
    return (tmp_path / "base.yaml").read_text()


def _write(tmp_path, text, name="m.yaml"):
    p = tmp_path / name
    p.write_bytes(text.encode() if isinstance(text, str) else text)
    return p


@pytest.mark.parametrize("text, message", [
    (b"\xff", "not UTF-8"),
    ("viscal-model: " + "1" * 310 + "\n", "out of range"),
    ("viscal-model: !!python/object/apply:os.system ['true']\n", "tag !!python/object"),
    ("viscal-model: !foo 1\n", "tag !foo is not allowed"),
    ("viscal-model: !!float abc\n", "'abc' is not a number"),
    ("? [a]\n: 1\n", "mapping key must be a plain name"),
    ("x: " + "[" * 500 + "]" * 500 + "\n", "nested deeper than 64"),
    (BOMB, "alias bomb"),
    ("viscal-model: 1\nname: a\nname: b\n", "duplicate key 'name' (first at line 2)"),
    ("a: &a [*a]\n", "recursive"),
    ("b: &b {x: 1}\nc: {<<: *b}\n", "merge keys"),
])
def test_hostile_yaml_is_refused_with_file_and_line(tmp_path, text, message):
    p = _write(tmp_path, text)
    with pytest.raises(ModelError, match=re.escape(message)) as e:
        load_model(p)
    assert str(e.value).startswith(str(p)) and "\n" not in str(e.value)
    assert e.value.line is not None


def test_same_reader_for_configs_camera(tmp_path):
    with pytest.raises(DataError, match="out of range") as e:
        read_configs(_write(tmp_path, "viscal-configurations: " + "9" * 400), ["a"])
    assert e.value.line == 1
    with pytest.raises(VisionError, match="out of range"):
        load_camera(_write(tmp_path, "viscal_camera: 1\nwidth: " + "9" * 400))
    with pytest.raises(VisionError, match="unknown field 'distorsion'"):
        load_camera(_write(tmp_path, "viscal_camera: 1\nwidth: 64\nheight: 48\nfx: 50\nfy: 50\n"
                                     "cx: 32\ncy: 24\ndistorsion: [0.1, 0, 0, 0, 0]\n"))


def test_wrong_types_are_typed_errors_with_field(tmp_path, model_text):
    p = _write(tmp_path, re.sub(r"ties:\n(- .*\n)+", "ties: [1]\n", model_text))
    with pytest.raises(ModelError, match="expected a mapping") as e:
        load_model(p)
    assert e.value.column == "ties[0]"


@pytest.mark.parametrize("field", ["d", "a", "alpha", "theta", "convention", "joint"])
def test_a_deleted_kinematic_field_is_refused(tmp_path, model_text, field):
    text = re.sub(rf"(?m)^    {field}: .*\n", "", model_text, count=1)
    assert text != model_text
    with pytest.raises(ModelError, match=f"missing field '{field}'"):
        load_model(_write(tmp_path, text))


def test_joint_null_on_a_moving_row_is_refused(tmp_path, model_text):
    text = model_text.replace("joint: arm.elbow_roll", "joint: null", 1)
    with pytest.raises(ModelError, match="passive row") as e:
        load_model(_write(tmp_path, text))
    assert e.value.column.endswith(".type")


@pytest.mark.parametrize("factor", [10.0, 100.0])
def test_lengths_in_dm_or_cm_are_refused(tmp_path, model_text, factor):
    text = re.sub(r"(?m)^(    [da]: )(-?[0-9.e-]+)$",
                  lambda m: m.group(1) + repr(float(m.group(2)) * factor), model_text)
    with pytest.raises(ModelError, match="centimetres"):
        load_model(_write(tmp_path, text))


def test_a_model_cut_short_is_refused(tmp_path, model_text):
    lines = model_text.splitlines(keepends=True)
    refused = 0
    for k in range(1, len(lines)):
        try:
            load_model(_write(tmp_path, "".join(lines[:k])))
        except ModelError:
            refused += 1
    assert refused == len(lines) - 1     # every cut at a line end


def test_self_ties_and_tie_cycles_are_calibration_errors(robot):
    with pytest.raises(CalibrationError, match="to itself"):
        select(robot, "custom", ["arm.*.a"], ties=["arm.shoulder_roll.a = arm.shoulder_roll.a"])
    with pytest.raises(CalibrationError, match="cycle"):
        select(robot, "custom", ["arm.*.a"], ties=["arm.shoulder_roll.a = arm.shoulder_pitch.a",
                                                   "arm.shoulder_pitch.a = arm.shoulder_roll.a"])
    with pytest.raises(CalibrationError, match="chain"):
        select(robot, "custom", ["arm.*.a"], ties=["arm.shoulder_roll.a = arm.shoulder_pitch.a",
                                                   "arm.shoulder_pitch.a = arm.elbow_roll.a"])
    with pytest.raises(CalibrationError, match="finite"):
        select(robot, "custom", ["arm.*.a"], ties=["arm.shoulder_roll.a = 1e999*arm.elbow_roll.a"])


@pytest.fixture
def urdf_text(robot):
    return urdf_from_dh(robot)


def _joint_limit_sub(text, new):
    return re.sub(r'lower="[^"]*"', f'lower="{new}"', text, count=1)


@pytest.mark.parametrize("lower, message", [("abc", "is not a number"), ("nan", "'nan', not a number")])
def test_urdf_limits_that_are_not_numbers(tmp_path, urdf_text, lower, message):
    p = _write(tmp_path, _joint_limit_sub(urdf_text, lower), "r.urdf")
    with pytest.raises(ModelError, match=message) as e:
        model_from_urdf(p, "neck_camera", "arm_target", force=True)
    assert e.value.line is not None and "joint" in str(e.value)


def test_urdf_infinite_limits_refused_or_substituted_with_force(tmp_path, urdf_text):
    p = _write(tmp_path, re.sub(r'upper="[^"]*"', 'upper="inf"', urdf_text, count=1), "r.urdf")
    with pytest.raises(ModelError, match="not finite.*--force"):
        model_from_urdf(p, "neck_camera", "arm_target")
    warnings: list[str] = []
    m = model_from_urdf(p, "neck_camera", "arm_target", force=True, warnings=warnings)
    assert len(warnings) == 1 and "substitute" in warnings[0]
    assert np.isfinite(m.joint_limits).all()
    save_model(m, tmp_path / "m.yaml")
    load_model(tmp_path / "m.yaml")


def test_urdf_not_utf8_and_mm_origins(tmp_path, urdf_text):
    with pytest.raises(ModelError, match="not UTF-8"):
        model_from_urdf(_write(tmp_path, b"<robot>\xff</robot>", "r.urdf"), "a", "b")
    mm = re.sub(r'xyz="([^"]*)"', lambda m: 'xyz="' + " ".join(
        repr(float(v) * 1000) for v in m.group(1).split()) + '"', urdf_text)
    with pytest.raises(ModelError, match="millimetres"):
        model_from_urdf(_write(tmp_path, mm, "r.urdf"), "neck_camera", "arm_target", force=True)


def _set(tmp_path, robot, extra=None):
    q = np.zeros((3, len(robot.joint_names))) + 0.1
    cs = CalibrationSet.from_arrays(robot.joint_names, q, robot.predict(q).points,
                                    meta={"robot": "robonaut-a"})
    write_set(tmp_path / "s.csv", cs)
    return tmp_path / "s.csv"


def test_an_unmatched_joint_column_is_not_quality(tmp_path, robot):
    p = _set(tmp_path, robot)
    with pytest.raises(DataError, match="'arm.wrist_yaw' is not a joint of the model") as e:
        read_set(p, [n for n in robot.joint_names if n != "arm.wrist_yaw"])
    assert e.value.column == "arm.wrist_yaw"
    cs = read_set(p, [n for n in robot.joint_names if n != "arm.wrist_yaw"],
                  ignore=["arm.wrist_yaw"])
    assert "arm.wrist_yaw" not in cs.quality


def _foreign(tmp_path, robot, header_extra="", rows=2, rot="0.1,0.2,0.3"):
    names = robot.joint_names
    head = ",".join(names) + ",x,y,z,rx,ry,rz" + header_extra
    row = ",".join(["0.1"] * len(names)) + ",0.1,0.2,0.9," + rot
    return _write(tmp_path, head + "\n" + "\n".join([row] * rows) + "\n", "f.csv")


def test_import_csv_refusals(tmp_path, robot):
    assert len(import_csv(_foreign(tmp_path, robot), robot)) == 2
    with pytest.raises(DataError, match="duplicate column") as e:
        import_csv(_write(tmp_path, "x,x,y,z\n1,2,3,4\n", "f.csv"), robot)
    assert e.value.column == "x"
    with pytest.raises(DataError, match="no data rows"):
        import_csv(_foreign(tmp_path, robot, rows=0), robot)
    with pytest.raises(DataError, match="looks like degrees"):
        import_csv(_foreign(tmp_path, robot, rot="10.0,20.0,30.0"), robot)
    with pytest.raises(DataError, match="'phi' \\(for rx\\)"):
        import_csv(_foreign(tmp_path, robot), robot, {"rx": "phi"})
    text = (tmp_path / "f.csv").read_text().replace(",rz\n", ",ww\n", 1)
    with pytest.raises(DataError, match="missing column 'rz'"):
        import_csv(_write(tmp_path, text, "f.csv"), robot)
    with pytest.raises(DataError, match="missing columns 'arm.shoulder_roll', 'arm.shoulder_pitch'"):
        import_csv(_write(tmp_path, "x,y,z\n1,2,3\n", "f.csv"), robot)


def test_corrupt_png_gives_one_line_and_no_library_chatter(tmp_path, capfd):
    import cv2
    from viscal.vision.depth import read_depth
    ok, buf = cv2.imencode(".png", (np.arange(64 * 48).reshape(48, 64) % 2000).astype(np.uint16))
    data = bytearray(buf.tobytes())
    data[60] ^= 0xFF
    p = _write(tmp_path, bytes(data), "d.png")
    with pytest.raises(VisionError, match="cannot decode depth image"):
        read_depth(p)
    out, err = capfd.readouterr()
    assert "libpng" not in err and "libpng" not in out
