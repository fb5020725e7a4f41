"""``import-csv --flange-orientation``: a foreign table's flange poses (rotation vector,
roll-pitch-yaw, quaternion, 4x4 row-major) as a pose-only set's joint columns, every form
reading back the same poses; bad input (a non-unit quaternion, a non-rigid matrix, missing
columns, degrees, millimetres) exits 2 with one line naming file, line and column and
writes nothing; a pose column in degrees in a set or an images table says so."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from viscal.capture.boards import read_image_table
from viscal.capture.importcsv import import_csv
from viscal.dataset import read_set, write_set
from viscal.errors import DataError
from viscal.robots import save_model
from viscal.robots.poses import model_from_poses
from viscal.sim.poses import hom, simulate

VISCAL = str(Path(sys.executable).with_name("viscal"))
NAMES = [f"flange.{k}" for k in ("x", "y", "z", "rx", "ry", "rz")]


def run(*args):
    return subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def poses():
    cs, flange = simulate("eye-in-hand", hom(np.eye(3), [0.0, 0.0, 0.1]),
                          hom(np.eye(3), [0.6, 0.0, 0.0]), 12, seed=3)
    return cs, flange


def write(path, cols, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        w.writerows(rows)


def table(kind, cs, flange):
    """(columns, rows) of a foreign table with the flange pose as ``kind``."""
    target = [[*cs.measured[i], *cs.rotations()[i]] for i in range(len(cs))]
    rot = Rotation.from_matrix(flange[:, :3, :3])
    pos = flange[:, :3, 3]
    if kind == "rotvec":
        cols, vals = NAMES, np.column_stack([pos, rot.as_rotvec()])
    elif kind == "rpy":
        cols, vals = NAMES, np.column_stack([pos, rot.as_euler("xyz")])
    elif kind == "quaternion":
        q = rot.as_quat()
        q[::2] *= -1  # q and -q are one rotation
        cols = ["tx", "ty", "tz", "qx_", "qy_", "qz_", "qw_"]
        vals = np.column_stack([pos, q])
    else:
        cols = [f"flange.m{i}{j}" for i in range(4) for j in range(4)]
        vals = flange.reshape(len(flange), 16)
    return [*cols, "x", "y", "z", "rx", "ry", "rz"], [[*v, *t] for v, t in zip(vals, target)]


QMAP = {"flange.x": "tx", "flange.y": "ty", "flange.z": "tz", "flange.qx": "qx_",
        "flange.qy": "qy_", "flange.qz": "qz_", "flange.qw": "qw_"}


@pytest.mark.parametrize("kind", ["rotvec", "rpy", "quaternion", "matrix"])
def test_every_form_reads_the_same_flange_poses(tmp_path, poses, kind):
    cs, flange = poses
    model = model_from_poses("eye-in-hand")
    cols, rows = table(kind, cs, flange)
    write(tmp_path / "t.csv", cols, rows)
    got = import_csv(tmp_path / "t.csv", model, QMAP if kind == "quaternion" else None,
                     flange_orientation=kind if kind == "rpy" else None)
    assert got.meta["imported-flange"] == kind
    q = got.joint_matrix(NAMES)
    np.testing.assert_allclose(q[:, :3], flange[:, :3, 3], atol=1e-12)
    back = Rotation.from_rotvec(q[:, 3:]).as_matrix()
    np.testing.assert_allclose(back, flange[:, :3, :3], atol=1e-12)
    np.testing.assert_allclose(got.rotations(), cs.rotations(), atol=1e-12)


def test_rpy_read_as_a_rotation_vector_is_not_the_same_rotation(tmp_path, poses):
    cs, flange = poses
    cols, rows = table("rpy", cs, flange)
    write(tmp_path / "t.csv", cols, rows)
    got = import_csv(tmp_path / "t.csv", model_from_poses("eye-in-hand"))  # default rotvec
    assert got.meta["imported-flange"] == "rotvec"
    angle = (Rotation.from_rotvec(got.joint_matrix(NAMES)[:, 3:]).inv()
             * Rotation.from_matrix(flange[:, :3, :3])).magnitude()
    assert angle.max() > 0.1


def bad_table(tmp_path, kind, poses, edit):
    cs, flange = poses
    cols, rows = table(kind, cs, flange)
    edit(cols, rows)
    write(tmp_path / "t.csv", cols, rows)
    save_model(model_from_poses("eye-in-hand"), tmp_path / "m.yaml")
    return tmp_path / "t.csv"


def _scale_quaternion(cols, rows):
    rows[3][3:7] = [v * 1.05 for v in rows[3][3:7]]


def _shear_matrix(cols, rows):
    rows[4][1] += 0.05  # m01


def _column_major(cols, rows):
    m = np.array(rows[2][:16]).reshape(4, 4).T
    rows[2][:16] = list(m.ravel())


def _degrees(cols, rows):
    rows[6][4] = float(np.degrees(abs(rows[6][4]))) + 30.0


def _millimetres(cols, rows):
    rows[1][0] *= 1000.0


def _drop_column(cols, rows):
    k = cols.index("flange.ry")
    del cols[k]
    for r in rows:
        del r[k]


@pytest.mark.parametrize("kind, edit, extra, line, column, words", [
    ("quaternion", _scale_quaternion, ["--map", ",".join(f"{k}={v}" for k, v in QMAP.items())],
     5, "qx_", ["norm 1.05", "not a rotation"]),
    ("matrix", _shear_matrix, [], 6, "flange.m00", ["not rigid", "row-major"]),
    ("matrix", _column_major, [], 4, "flange.m30", ["last row", "not 0 0 0 1"]),
    ("rotvec", _degrees, [], 8, "flange.ry", ["looks like degrees", "rotation vector"]),
    ("rpy", _degrees, ["--flange-orientation", "rpy"], 8, "flange.ry", ["looks like degrees",
                                                                          "roll, pitch, yaw"]),
    ("rotvec", _millimetres, [], 3, "flange.x", ["looks like millimetres"]),
    ("rotvec", _drop_column, [], 1, "flange.ry", ["missing column 'flange.ry'", "rotvec"]),
])
def test_bad_flange_tables_exit_2_naming_file_line_and_column(tmp_path, poses, kind, edit, extra,
                                                              line, column, words):
    path = bad_table(tmp_path, kind, poses, edit)
    r = run("import-csv", path, "--robot", tmp_path / "m.yaml", *extra, "-o", tmp_path / "out.csv")
    assert r.returncode == 2, r.stdout + r.stderr
    msg = r.stderr.strip()
    assert "\n" not in msg and "Traceback" not in msg
    assert f"{path}, line {line}, column '{column}'" in msg, msg
    for w in words:
        assert w in msg, msg
    assert not (tmp_path / "out.csv").exists()


def test_flange_orientation_needs_a_pose_only_model(tmp_path, poses):
    from viscal.robots import load_robot
    path = bad_table(tmp_path, "rotvec", poses, lambda c, r: None)
    with pytest.raises(DataError, match="for pose-only models"):
        import_csv(path, load_robot("robonaut-a"), flange_orientation="rotvec")


def test_a_pose_column_in_degrees_says_so_in_a_set_and_an_images_table(tmp_path, poses):
    cs, _ = poses
    write_set(tmp_path / "s.csv", cs)
    lines = (tmp_path / "s.csv").read_text().splitlines()
    head = next(k for k, t in enumerate(lines) if not t.startswith("#"))
    cells = lines[head + 2].split(",")
    k = lines[head].split(",").index("flange.rz")
    cells[k] = "126.101334"
    lines[head + 2] = ",".join(cells)
    (tmp_path / "s.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match="looks like degrees") as exc:
        read_set(tmp_path / "s.csv", NAMES)
    assert exc.value.column == "flange.rz" and exc.value.line == head + 3
    (tmp_path / "j.csv").write_text("image," + ",".join(NAMES) + "\n"
                                    "a.png,0.5,0.1,0.4,126.101334,0.0,0.1\n"
                                    "b.png,450.0,0.1,0.4,0.1,0.0,0.1\n")
    with pytest.raises(DataError, match="'126.101334' looks like degrees") as exc:
        read_image_table(tmp_path / "j.csv", NAMES)
    assert (exc.value.line, exc.value.column) == (2, "flange.rx")
    (tmp_path / "j.csv").write_text("image," + ",".join(NAMES) + "\n"
                                    "b.png,450.0,0.1,0.4,0.1,0.0,0.1\n")
    with pytest.raises(DataError, match="'450.0' looks like millimetres") as exc:
        read_image_table(tmp_path / "j.csv", NAMES)
