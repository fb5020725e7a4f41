"""URDF robots on the real TIAGo data: import, Jacobians with pose targets, identifiability,
calibration, in-place export and its round trip, import-csv."""

import os

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from pathlib import Path

from viscal.calibrate.engine import calibrate_set
from viscal.calibrate.selection import select
from viscal.capture.importcsv import import_csv, parse_mapping
from viscal.errors import DataError, ModelError
from viscal.robots import load_model, save_model
from viscal.robots.urdf import URDF, export_urdf, model_from_urdf

# the project's shared/ folder lies beside the repository (in CI too)
DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "tiago-eye-hand"
URDF_FILE = DATA / "tiago_hey5.urdf"
CSV_FILE = DATA / "palhey5_401.csv"
MAP = parse_mapping("x=x1,y=y1,z=z1,rx=phix1,ry=phiy1,rz=phiz1")
pytestmark = pytest.mark.skipif(not URDF_FILE.exists() and not os.environ.get("CI"),
                                reason="shared/ (the TIAGo data) is not beside this checkout")


@pytest.fixture(scope="module")
def tiago():
    return model_from_urdf(URDF_FILE, "xtion_rgb_optical_frame", "hand_tool_link", target_pose=True)


@pytest.fixture(scope="module")
def data(tiago):
    return import_csv(CSV_FILE, tiago, MAP, orientation="rpy")


def test_import_builds_both_chains_from_the_common_ancestor(tiago):
    assert tiago.meta["base_link"] == "torso_lift_link"
    assert tiago.joint_names == [f"arm_{i}_joint" for i in range(1, 8)] + ["head_1_joint", "head_2_joint"]
    groups = {i.name: i.group for i in tiago.infos}
    assert groups["arm_3_joint.offset"] == "offsets"
    assert groups["xtion_rgb_optical_joint.drx"] == "camera"
    assert groups["arm_1_joint.dx"] == "base" and groups["head_1_joint.dz"] == "base"
    assert groups["hand_tool_joint.dy"] == "target" and groups["fixture.rz"] == "target"
    assert groups["arm_4_joint.dry"] == "geometry"


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**31))
def test_position_and_rotation_jacobians_match_finite_differences(tiago, seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1.5, 1.5, (3, len(tiago.joint_names)))
    p0 = tiago.values + rng.normal(0, 0.02, tiago.n_params)
    pred = tiago.predict(q, p0, jacobian=True, orientation=True)
    h = 1e-6
    for k in rng.choice(tiago.n_params, 25, replace=False):
        e = np.zeros(tiago.n_params)
        e[k] = h
        hi, lo = tiago.predict(q, p0 + e, orientation=True), tiago.predict(q, p0 - e, orientation=True)
        np.testing.assert_allclose(pred.d_params[:, :, k], (hi.points - lo.points) / (2 * h), atol=1e-7)
        d_r = (hi.rotations - lo.rotations) / (2 * h) @ np.swapaxes(pred.rotations, 1, 2)
        omega = np.stack([d_r[:, 2, 1], d_r[:, 0, 2], d_r[:, 1, 0]], axis=1)
        np.testing.assert_allclose(pred.d_rot_params[:, :, k], omega, atol=1e-7)


def test_level_a_calibration_of_real_data(tiago, data):
    assert len(data) == 401 and data.rotations() is not None
    sel = select(tiago, "custom", free=["offsets", "camera", "target"])
    res = calibrate_set(tiago, data, "custom", sel)
    assert res.before["rms"] > 0.1                       # the chessboard offset is unknown
    assert res.after["rms"] < 0.014                      # FIGAROH's level a: 13.0-13.3 mm (train)
    free = {p.name for p in res.parameters if p.status == "free"}
    assert "head_1_joint.offset" in free and "fixture.x" in free and "fixture.rx" in free
    held = dict(res.unidentifiable)
    # absorbed exactly by the chessboard's and the camera's mounting (FIELD-NOTES)
    assert "not identifiable" in held["arm_7_joint.offset"]
    assert "not identifiable" in held["head_2_joint.offset"]
    assert np.degrees(res.rotation["after_inliers"]["rms"]) < 3


def test_complete_mode_holds_what_the_data_cannot_determine(tiago, data):
    res = calibrate_set(tiago, data, "complete")
    # 42 geometric parameters (pose measurements) and 5 of the camera's 6 strains (its
    # isotropic scale is every length's)
    assert 35 <= res.n_free <= 50
    for p in res.parameters:
        if p.status == "free":
            assert p.sigma < 0.2                                   # no 1e4 m garbage
            if p.group != "target":                                # the board's pose is unknown
                assert abs(p.value - p.prior) < 0.3
        elif p.status == "held":
            assert p.value == p.prior


def test_export_edits_only_origins_and_round_trips(tiago, data, tmp_path):
    res = calibrate_set(tiago, data, "custom", select(tiago, "custom",
                                                         free=["offsets", "camera", "target"]))
    out = tmp_path / "cal.urdf"
    edited = export_urdf(res.model, URDF_FILE, out, offsets="origin")
    assert "head_1_joint" in edited
    old, new = URDF_FILE.read_text().splitlines(), out.read_text().splitlines()
    assert len(old) == len(new)
    changed = [(a, b) for a, b in zip(old, new) if a != b]
    assert len(changed) == len(edited)
    assert all("<origin" in a and "<origin" in b for a, b in changed)
    back = model_from_urdf(out, "xtion_rgb_optical_frame", "hand_tool_link", target_pose=True)
    fix = back.with_target_orientation(res.model.target_rotation())   # the board's pose
    fix = fix.with_values(np.where([n in ("fixture.x", "fixture.y", "fixture.z") for n in fix.names],
                                   res.model.values, fix.values))
    q = data.joints[:50]
    a, b = res.model.predict(q, orientation=True), fix.predict(q, orientation=True)
    np.testing.assert_allclose(b.points, a.points, atol=1e-9)
    np.testing.assert_allclose(b.rotations, a.rotations, atol=1e-9)
    cal = tmp_path / "cal2.urdf"
    export_urdf(res.model, URDF_FILE, cal, offsets="calibration")
    assert "<calibration rising=" in cal.read_text()
    URDF(cal)  # still valid XML


def test_model_file_round_trip_of_urdf_models(tiago, tmp_path):
    save_model(tiago, tmp_path / "t.yaml")
    back = load_model(tmp_path / "t.yaml")
    assert back.names == tiago.names and np.array_equal(back.values, tiago.values)
    assert back.meta == tiago.meta and back.fixture.oriented
    q = np.random.default_rng(0).uniform(-1, 1, (5, 9))
    np.testing.assert_array_equal(back.predict(q).points, tiago.predict(q).points)


def test_bad_urdf_and_csv_inputs(tmp_path, tiago):
    with pytest.raises(ModelError, match="no link 'nope'"):
        model_from_urdf(URDF_FILE, "nope", "hand_tool_link")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><joint name='j'></robot>")
    with pytest.raises(ModelError, match="not valid XML") as e:
        URDF(bad)
    assert e.value.line == 1
    csv = tmp_path / "f.csv"
    csv.write_text("x1,y1,z1,arm_1_joint,\n0.1,0.2,oops,0.3,\n")
    with pytest.raises(DataError, match="missing columns 'arm_2_joint'") as e:
        import_csv(csv, tiago, MAP)
    assert "'arm_7_joint'" in str(e.value) and "'phix1' (for rx)" in str(e.value)
    names = ",".join(tiago.joint_names)
    csv.write_text(f"x1,y1,z1,{names},\n0.1,0.2,oops,{','.join(['0'] * 9)},\n")
    with pytest.raises(DataError, match="'oops' is not a number") as e:
        import_csv(csv, tiago, {"x": "x1", "y": "y1", "z": "z1"})
    assert e.value.line == 2 and e.value.column == "z1"


def test_convert_urdf_to_dh_and_dh_to_urdf(tiago, tmp_path):
    from viscal.robots import load_robot
    from viscal.robots.convert import dh_from_urdf, urdf_from_dh
    q = np.random.default_rng(3).uniform(-1.5, 1.5, (30, 9))
    dh = dh_from_urdf(tiago)                     # checks itself; check again independently
    a, b = tiago.predict(q, orientation=True), dh.predict(q, orientation=True)
    np.testing.assert_allclose(b.points, a.points, atol=1e-9)
    np.testing.assert_allclose(b.rotations, a.rotations, atol=1e-9)
    rows = [e for e in dh.chains[dh.arm].elements if e.__class__.__name__ == "DHJoint"]
    assert len(rows) == 7 and all(abs(abs(r.alpha) - np.pi / 2) < 1e-9 or r.alpha == 0 for r in rows)
    ra = load_robot("robonaut-a")
    (tmp_path / "ra.urdf").write_text(urdf_from_dh(ra))
    back = model_from_urdf(tmp_path / "ra.urdf", "neck_camera", "arm_target")
    np.testing.assert_allclose(back.predict(q).points, ra.predict(q).points, atol=1e-12)


def test_cli_model_convert(tmp_path):
    import subprocess
    import sys
    viscal = str(Path(sys.executable).with_name("viscal"))
    r = subprocess.run([viscal, "model", "convert", "robonaut-b", "--to", "urdf", "-o",
                        tmp_path / "b.urdf"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "from-urdf" in r.stdout
    r = subprocess.run([viscal, "model", "from-urdf", tmp_path / "b.urdf", "--camera-link",
                        "neck_camera", "--target-link", "arm_target", "-o", tmp_path / "b.yaml"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([viscal, "model", "convert", tmp_path / "b.yaml", "--to", "dh", "-o",
                        tmp_path / "b-dh.yaml"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "θ_j (deg)" in r.stdout and "(checked)" in r.stdout


def test_target_orientation_reparameterisation_keeps_predictions(tiago):
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(5)
    m = tiago.with_values(tiago.values + np.where(
        [n.startswith("fixture.r") for n in tiago.names], rng.normal(0, 1.0, tiago.n_params), 0.0))
    rot = Rotation.from_rotvec(rng.normal(0, 1.5, 3)).as_matrix()
    m2 = m.with_target_orientation(rot)
    np.testing.assert_allclose(m2.target_rotation(), rot, atol=1e-12)
    assert (m2.fixture.rx, m2.fixture.ry, m2.fixture.rz) == (0.0, 0.0, 0.0)


def test_pose_calibration_determines_the_board_orientation(tiago, data):
    res = calibrate_set(tiago, data, "custom", select(tiago, "custom",
                                                      free=["offsets", "camera", "target"]))
    sig = {p.name: p.sigma for p in res.parameters}
    # started from the data's mean board orientation: no gimbal lock, each angle to < 0.5 deg
    assert max(sig["fixture.rx"], sig["fixture.ry"], sig["fixture.rz"]) < np.radians(0.5)
    assert np.degrees(res.rotation["after"]["rms"]) < 3


def test_cli_documented_tiago_workflow_passes_the_gates(tmp_path):
    """docs/urdf.md's commands, point and pose, levels a and complete: exit 0 (the
    condition-number gate judges what the data decide, not what the priors hold)."""
    import subprocess
    import sys
    viscal = str(Path(sys.executable).with_name("viscal"))

    def run(*a):
        return subprocess.run([viscal, *map(str, a)], capture_output=True, text=True, timeout=300)

    for pose in (False, True):
        model = tmp_path / f"t{pose}.yaml"
        r = run("model", "from-urdf", URDF_FILE, "--camera-link", "xtion_rgb_optical_frame",
                "--target-link", "hand_tool_link", *(["--target-pose"] if pose else []), "-o", model)
        assert r.returncode == 0, r.stderr
        cs = tmp_path / "t.csv"
        r = run("import-csv", CSV_FILE, "--robot", model, "--map",
                "x=x1,y=y1,z=z1,rx=phix1,ry=phiy1,rz=phiz1", "--orientation", "rpy", "-o", cs)
        assert r.returncode == 0, r.stderr
        for mode in (["--mode", "custom", "--free", "offsets,camera,target"], ["--mode", "complete"]):
            r = run("calibrate", cs, "--robot", model, *mode, "--holdout", "0.25")
            assert r.returncode == 0, r.stderr
            assert "predicted held-out" in r.stdout
