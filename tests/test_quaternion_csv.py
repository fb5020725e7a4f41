"""Quaternions in and out of foreign CSV tables: ``import-csv --orientation quaternion``
(and the detection of quaternion columns without it), ``export-csv``, their round trip, and
the refusals (zero, non-finite or non-unit quaternions, missing columns all at once)."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation

from viscal.capture.exportcsv import export_text, quaternions
from viscal.capture.importcsv import QUAT_TOL, import_csv
from viscal.dataset import read_set, write_set
from viscal.errors import DataError
from viscal.robots import load_robot

VISCAL = str(Path(sys.executable).with_name("viscal"))
ROBOT = load_robot("robonaut-a")
JOINTS = ROBOT.joint_names


def run(*args):
    return subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True)


def table(path, quats, names=("qx", "qy", "qz", "qw"), extra=None, drop=()):
    """A foreign table: joints, x, y, z and quaternion columns ``names`` (N rows)."""
    n = len(quats)
    rng = np.random.default_rng(len(quats))
    cols = {j: rng.uniform(-0.5, 0.5, n) for j in JOINTS}
    cols.update(x=rng.uniform(-0.2, 0.2, n), y=rng.uniform(-0.2, 0.2, n), z=rng.uniform(0.4, 1, n))
    cols.update({name: np.asarray(quats)[:, k] for k, name in enumerate(names)})
    cols.update(extra or {})
    for d in drop:
        cols.pop(d)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        w.writerows(zip(*([repr(float(v)) if not isinstance(v, str) else v for v in c]
                          for c in cols.values())))
    return path


unit = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda v: np.linalg.norm(v) > 0.1).map(lambda v: np.asarray(v) / np.linalg.norm(v))


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(unit, st.booleans(), st.floats(-0.9 * QUAT_TOL, 0.9 * QUAT_TOL)),
                min_size=1, max_size=12))
def test_quaternion_table_to_set_to_quaternion_table_keeps_the_rotations(tmp_path_factory, rows):
    """q, -q and q scaled within the tolerance import as the rotation of q; the set's
    export gives q back up to its sign (qw >= 0)."""
    tmp = tmp_path_factory.mktemp("q")
    q = np.array([r[0] for r in rows])
    written = np.array([(-1 if flip else 1) * (1 + s) * v for v, flip, s in rows])
    cs = import_csv(table(tmp / "f.csv", written), ROBOT)  # detected: no --orientation
    assert cs.meta["imported-orientation"] == "quaternion"
    got = Rotation.from_rotvec(cs.rotations())
    assert np.all((got.inv() * Rotation.from_quat(q)).magnitude() < 1e-9)
    write_set(tmp / "s.csv", cs)
    out = list(csv.DictReader(export_text(read_set(tmp / "s.csv")).splitlines()))
    back = np.array([[float(r[k]) for k in ("qx", "qy", "qz", "qw")] for r in out])
    assert np.allclose(np.abs(np.einsum("ij,ij->i", back, q)), 1.0, atol=1e-9)
    assert (back[:, 3] >= 0).all() and np.allclose(np.linalg.norm(back, axis=1), 1.0)
    assert np.allclose([[float(r[j]) for j in JOINTS] for r in out], cs.joints, rtol=0, atol=0)


def test_quaternions_are_canonical_and_match_the_rotation():
    rv = Rotation.random(50, random_state=1).as_rotvec()
    q = quaternions(rv)
    assert (q[:, 3] >= 0).all()
    assert np.allclose(Rotation.from_quat(q).as_rotvec(), rv)


def test_cli_import_with_mapped_quaternion_columns_and_export_back(tmp_path):
    q = Rotation.random(8, random_state=2).as_quat()
    f = table(tmp_path / "f.csv", q, names=("ox", "oy", "oz", "ow"))
    r = run("import-csv", f, "--robot", "robonaut-a", "--orientation", "quaternion",
            "--map", "qx=ox,qy=oy,qz=oz,qw=ow", "-o", tmp_path / "s.csv")
    assert r.returncode == 0, r.stderr
    assert "with target orientations (read as quaternion)" in r.stdout
    r = run("export-csv", tmp_path / "s.csv", "--map", "qw=w", "-o", tmp_path / "out.csv")
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(open(tmp_path / "out.csv")))
    assert list(rows[0])[-4:] == ["qx", "qy", "qz", "w"] and len(rows) == 8
    back = np.array([[float(x[k]) for k in ("qx", "qy", "qz", "w")] for x in rows])
    assert np.allclose(np.abs(np.einsum("ij,ij->i", back, q)), 1.0, atol=1e-12)
    # rotation vectors and roll-pitch-yaw out, and read back with the same option
    for kind in ("rotvec", "rpy"):
        assert run("export-csv", tmp_path / "s.csv", "--orientation", kind,
                   "-o", tmp_path / f"{kind}.csv").returncode == 0
        again = import_csv(tmp_path / f"{kind}.csv", ROBOT, orientation=kind)
        d = Rotation.from_rotvec(again.rotations()).inv() * Rotation.from_quat(q)
        assert d.magnitude().max() < 1e-12
    out = read_set(tmp_path / "s.csv")
    r = run("export-csv", tmp_path / "s.csv", "--orientation", "none", "-o", tmp_path / "p.csv")
    assert r.returncode == 0 and "qx" not in (tmp_path / "p.csv").read_text().splitlines()[0]
    assert len(out) == 8


def test_orientation_options_and_detection(tmp_path):
    q = Rotation.random(3, random_state=3).as_quat()
    f = table(tmp_path / "f.csv", q)
    assert import_csv(f, ROBOT, orientation="none").rotations() is None
    assert import_csv(f, ROBOT).rotations() is not None  # never silently position-only
    with pytest.raises(DataError, match="missing columns 'rx', 'ry', 'rz' \\(rotvec orientation\\)"):
        import_csv(f, ROBOT, orientation="rotvec")
    rv = {"rx": np.zeros(3), "ry": np.zeros(3), "rz": np.zeros(3)}
    both = table(tmp_path / "b.csv", q, extra=rv)
    with pytest.raises(DataError, match="both quaternion .* --orientation quaternion\\|rotvec"):
        import_csv(both, ROBOT)
    a = Rotation.from_rotvec(import_csv(both, ROBOT, orientation="quaternion").rotations())
    assert (a.inv() * Rotation.from_quat(q)).magnitude().max() < 1e-12
    assert np.allclose(import_csv(both, ROBOT, orientation="rotvec").rotations(), 0)
    with pytest.raises(DataError, match="--map qw=... does not go with --orientation rotvec"):
        import_csv(f, ROBOT, {"qw": "qw"}, orientation="rotvec")


def test_every_missing_column_in_one_message(tmp_path):
    q = Rotation.random(2, random_state=4).as_quat()
    f = table(tmp_path / "f.csv", q, drop=("qw", "z", JOINTS[2]))
    r = run("import-csv", f, "--robot", "robonaut-a", "--orientation", "quaternion",
            "--map", "session=day", "-o", tmp_path / "s.csv")
    assert r.returncode == 2 and not (tmp_path / "s.csv").exists()
    msg = r.stderr.strip()
    assert len(msg.splitlines()) == 1 and str(f) in msg
    for name in (JOINTS[2], "z", "qw", "'day' (for session)"):
        assert repr(name) in msg or name in msg, (name, msg)
    # a partial quaternion without --orientation is not dropped either
    with pytest.raises(DataError, match="missing column 'qw' \\(quaternion orientation\\)"):
        import_csv(table(tmp_path / "g.csv", q, drop=("qw",)), ROBOT)


@pytest.mark.parametrize("bad, words", [
    ([0.0, 0.0, 0.0, 0.0], "zero norm"),
    ([0.0, 0.0, 0.0, 1.02], "norm 1.02, not 1 (within 0.01)"),
    ([0.5, 0.5, 0.5, 0.6], "not 1 (within 0.01)"),
    (["nan", 0.0, 0.0, 1.0], "not finite"),
    (["inf", 0.0, 0.0, 1.0], "not finite"),
])
def test_bad_quaternions_exit_2_naming_file_line_and_field(tmp_path, bad, words):
    q = [list(v) for v in Rotation.random(4, random_state=5).as_quat()]
    q[2] = bad
    f = tmp_path / "f.csv"
    table(f, np.array([[float(v) for v in row] for row in q]))
    with pytest.raises(DataError, match=words.replace("(", "\\(").replace(")", "\\)")) as e:
        import_csv(f, ROBOT)
    assert e.value.line == 4 and e.value.column == "qx" and e.value.path == str(f)
    r = run("import-csv", f, "--robot", "robonaut-a", "-o", tmp_path / "s.csv")
    assert r.returncode == 2 and f"{f}, line 4, column 'qx'" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "s.csv").exists()


def test_export_refusals(tmp_path):
    q = Rotation.random(2, random_state=6).as_quat()
    cs = import_csv(table(tmp_path / "f.csv", q), ROBOT, orientation="none")
    write_set(tmp_path / "s.csv", cs)
    r = run("export-csv", tmp_path / "s.csv", "--orientation", "quaternion", "-o", tmp_path / "o.csv")
    assert r.returncode == 2 and "no target orientations" in r.stderr
    assert str(tmp_path / "s.csv") in r.stderr and not (tmp_path / "o.csv").exists()
    r = run("export-csv", tmp_path / "s.csv", "--map", "nope=a", "-o", tmp_path / "o.csv")
    assert r.returncode == 2 and "'nope'" in r.stderr
    r = run("export-csv", tmp_path / "s.csv", "--map", "x=y", "-o", tmp_path / "o.csv")
    assert r.returncode == 2 and "two columns the name 'y'" in r.stderr
    r = run("export-csv", tmp_path / "s.csv", "-o", tmp_path / "o.csv")
    assert r.returncode == 0 and (tmp_path / "o.csv").read_text().splitlines()[0].endswith("x,y,z")
