"""Joint compliance under gravity: torques from URDF inertials (a hand-computed planar arm),
the lumped fallback, exact Jacobians, model files, export, and recovering a known
compliance from simulated measurements."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings, strategies as st

from viscal.calibrate.engine import calibrate
from viscal.calibrate.selection import select
from viscal.errors import ModelError
from viscal.robots import load_model, save_model
from viscal.robots.modelfile import model_to_dict
from viscal.robots.urdf import corrections, model_from_urdf

G = 9.81
L1, L2, M1, M2, M3, F = 0.4, 0.3, 2.0, 1.5, 0.25, 0.05


def planar_urdf(inertials: bool = True, root_rpy: str = "0 0 0") -> str:
    """Two links in the x-z plane, both joints about +y (x turns towards -z), a finger
    (its own revolute joint, not in any chain) at the tip of link 2, and a camera fixed
    on the base."""
    def inertial(m, x):
        return (f'<inertial><origin xyz="{x} 0 0" rpy="0.3 0 0"/><mass value="{m}"/>'
                '<inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>'
                if inertials else "")
    return f"""<?xml version="1.0"?>
<robot name="planar">
  <link name="world"/>
  <link name="base"/>
  <joint name="world_joint" type="fixed"><parent link="world"/><child link="base"/>
    <origin xyz="0 0 0.5" rpy="{root_rpy}"/></joint>
  <link name="link1">{inertial(M1, L1 / 2)}</link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="link1"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="link2">{inertial(M2, L2 / 2)}</link>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="{L1} 0 0"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="finger">{inertial(M3, F)}</link>
  <joint name="finger_joint" type="revolute"><parent link="link2"/><child link="finger"/>
    <origin xyz="{L2} 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="tool"/>
  <joint name="tool_joint" type="fixed"><parent link="link2"/><child link="tool"/>
    <origin xyz="{L2} 0 0"/></joint>
  <link name="camera"/>
  <joint name="camera_joint" type="fixed"><parent link="base"/><child link="camera"/>
    <origin xyz="0.2 -1.0 0.3" rpy="-1.5707963267948966 0 0"/></joint>
</robot>
"""


def planar(tmp_path, **kw):
    path = tmp_path / "planar.urdf"
    path.write_text(planar_urdf(**kw))
    return model_from_urdf(path, "camera", "tool", compliance=True)


def test_gravity_torques_of_a_planar_arm_by_hand(tmp_path):
    m = planar(tmp_path)
    assert m.gravity.source == "urdf"
    np.testing.assert_allclose(m.gravity.g, (0, 0, -G), atol=1e-15)
    q = np.random.default_rng(0).uniform(-3, 3, (50, 2))
    q1, q12 = q[:, 0], q[:, 0] + q[:, 1]
    tip = M2 * L2 / 2 + M3 * (L2 + F)                   # the finger hangs at the tip, at 0
    tau2 = G * tip * np.cos(q12)
    tau1 = G * (M1 * L1 / 2 * np.cos(q1) + (M2 + M3) * L1 * np.cos(q1) + tip * np.cos(q12))
    np.testing.assert_allclose(m.joint_torques(q), np.column_stack([tau1, tau2]), atol=1e-12)
    assert [n for n in m.names if n.endswith(".compliance")] == ["j1.compliance", "j2.compliance"]
    assert {i.group for i in m.infos if i.name.endswith(".compliance")} == {"compliance"}


def test_gravity_is_rotated_into_the_base_frame(tmp_path):
    m = planar(tmp_path, root_rpy="1.5707963267948966 0 0")     # base y is world up
    np.testing.assert_allclose(m.gravity.g, (0, -G, 0), atol=1e-12)
    q = np.random.default_rng(1).uniform(-3, 3, (10, 2))
    np.testing.assert_allclose(m.joint_torques(q), 0.0, atol=1e-12)   # axes along gravity


def test_lumped_model_without_inertials(tmp_path):
    m = planar(tmp_path, inertials=False)
    assert m.gravity.source == "lumped"
    q = np.random.default_rng(2).uniform(-3, 3, (20, 2))
    q1, q12 = q[:, 0], q[:, 0] + q[:, 1]
    # 1 kg at the far end of each moving link: link 1 at j2, link 2 at the tool
    want = np.column_stack([G * (2 * L1 * np.cos(q1) + L2 * np.cos(q12)), G * L2 * np.cos(q12)])
    np.testing.assert_allclose(m.joint_torques(q), want, atol=1e-12)


def test_deflection_is_compliance_times_torque(tmp_path):
    m = planar(tmp_path)
    c = np.array([2e-3, 5e-3])
    values = m.values.copy()
    values[[m.index["j1.compliance"], m.index["j2.compliance"]]] = c
    mc = m.with_values(values)
    q = np.random.default_rng(3).uniform(-2, 2, (15, 2))
    np.testing.assert_allclose(mc.predict(q).points,
                               m.predict(q + c * m.joint_torques(q)).points, atol=1e-14)
    plain = model_from_urdf(tmp_path / "planar.urdf", "camera", "tool")
    np.testing.assert_array_equal(plain.predict(q).points, m.predict(q).points)  # c = 0
    np.testing.assert_array_equal(plain.predict(q, jacobian=True).d_joints,
                                  m.predict(q, jacobian=True).d_joints)


DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "tiago-eye-hand"
URDF_FILE = DATA / "tiago_hey5.urdf"
needs_tiago = pytest.mark.skipif(not URDF_FILE.exists() and not os.environ.get("CI"),
                                 reason="shared/ (the TIAGo data) is not beside this checkout")


@pytest.fixture(scope="module")
def tiago():
    return model_from_urdf(URDF_FILE, "xtion_rgb_optical_frame", "hand_tool_link",
                           target_pose=True, compliance=True)


@needs_tiago
@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**31))
def test_compliance_jacobian_matches_finite_differences(tiago, seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1.5, 1.5, (4, len(tiago.joint_names)))
    comp = np.array([i.group == "compliance" for i in tiago.infos])
    p0 = tiago.values + np.where(comp, rng.uniform(0, 5e-3, tiago.n_params),
                                 rng.normal(0, 0.02, tiago.n_params))
    full = tiago.predict(q, p0, jacobian=True, orientation=True)
    wrt = np.concatenate([np.flatnonzero(comp), rng.choice(np.flatnonzero(~comp), 5, replace=False)])
    part = tiago.predict(q, p0, jacobian=True, orientation=True, wrt=wrt)
    np.testing.assert_array_equal(part.d_params, full.d_params[:, :, wrt])
    h = 1e-6
    for k in wrt:
        e = np.zeros(tiago.n_params)
        e[k] = h
        hi, lo = tiago.predict(q, p0 + e, orientation=True), tiago.predict(q, p0 - e, orientation=True)
        np.testing.assert_allclose(full.d_params[:, :, k], (hi.points - lo.points) / (2 * h), atol=1e-7)
        d_r = (hi.rotations - lo.rotations) / (2 * h) @ np.swapaxes(full.rotations, 1, 2)
        omega = np.stack([d_r[:, 2, 1], d_r[:, 0, 2], d_r[:, 1, 0]], axis=1)
        np.testing.assert_allclose(full.d_rot_params[:, :, k], omega, atol=1e-7)


@needs_tiago
def test_tiago_bodies_include_the_hand(tiago):
    b = tiago.gravity.bodies
    # the hand (fingers on their own joints) hangs from wrist_ft_tool_link
    assert b["wrist_tool_joint"].mass > 0.5
    arm = sum(v.mass for k, v in b.items() if not k.startswith(("head", "xtion")))
    assert 5.0 < arm < 20.0                                          # kg, a 7-DOF arm and hand
    assert tiago.joint_torques(np.zeros((1, 9)))[0, 0] == pytest.approx(0.0, abs=1e-9)  # vertical axis


@needs_tiago
def test_model_file_round_trip_with_compliance(tiago, tmp_path):
    m = tiago.with_values(tiago.values + np.where(
        [i.group == "compliance" for i in tiago.infos], 1.234567e-3, 0.0))
    save_model(m, tmp_path / "c.yaml")
    back = load_model(tmp_path / "c.yaml")
    assert model_to_dict(back) == model_to_dict(m)
    assert back.names == m.names and np.array_equal(back.values, m.values)
    assert back.gravity == m.gravity
    q = np.random.default_rng(0).uniform(-1, 1, (5, 9))
    np.testing.assert_array_equal(back.predict(q).points, m.predict(q).points)
    assert corrections(m)["arm_2_joint"]["compliance"] == 1.234567e-3


def test_bad_gravity_in_model_files(tmp_path):
    m = planar(tmp_path)
    save_model(m, tmp_path / "p.yaml")
    doc = yaml.safe_load((tmp_path / "p.yaml").read_text())
    doc["gravity"]["bodies"]["j1"]["mass"] = -1.0
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(ModelError, match="negative") as e:
        load_model(tmp_path / "bad.yaml")
    assert e.value.line is not None and "gravity.bodies.j1.mass" in str(e.value)
    doc["gravity"]["bodies"] = {"nope": {"mass": 1.0, "com": [0, 0, 0]}}
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(ModelError, match="nope"):
        load_model(tmp_path / "bad.yaml")
    del doc["gravity"]
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(ModelError, match="needs gravity data"):
        load_model(tmp_path / "bad.yaml")


@needs_tiago
def test_calibration_recovers_a_known_compliance():
    """Truth: the nominal TIAGo with compliant shoulder, elbow and neck joints; 1 mm noise
    per axis on 300 real configurations; estimated with offsets, camera and target."""
    from viscal.capture.importcsv import import_csv, parse_mapping
    nominal = model_from_urdf(URDF_FILE, "xtion_rgb_optical_frame", "hand_tool_link",
                              compliance=True)
    cs = import_csv(DATA / "palhey5_401.csv", nominal, parse_mapping("x=x1,y=y1,z=z1"))
    q = cs.joint_matrix(nominal.joint_names)[:300]
    true_c = {"arm_2_joint.compliance": 2e-3, "arm_4_joint.compliance": 4e-3,
              "head_2_joint.compliance": 1e-2}
    values = nominal.values.copy()
    for n, v in true_c.items():
        values[nominal.index[n]] = v
    for n in ("fixture.x", "fixture.z", "arm_3_joint.offset"):
        values[nominal.index[n]] = 0.05 if n.startswith("fixture") else 0.01
    truth = nominal.with_values(values)
    rng = np.random.default_rng(7)
    measured = truth.predict(q).points + rng.normal(0, 1e-3, (len(q), 3))
    sel = select(nominal, "custom", free=["offsets", "camera", "target", "compliance"])
    res = calibrate(nominal, q, measured, "custom", sel)
    est = {p.name: p for p in res.parameters}
    assert res.after["rms"] < 2.5e-3                                    # ~ sqrt(3) mm: the noise
    for n, v in true_c.items():
        p = est[n]
        assert p.status == "free" and abs(p.value - v) < 3 * p.sigma, (n, p.value, p.sigma)
        assert p.sigma < v / 3                                          # and it is determined
    assert est["arm_1_joint.compliance"].status == "held"              # vertical axis: no torque


def test_cli_from_urdf_compliance_and_to_urdf_corrections(tmp_path):
    viscal = str(Path(sys.executable).with_name("viscal"))
    (tmp_path / "p.urdf").write_text(planar_urdf())
    r = subprocess.run([viscal, "model", "from-urdf", tmp_path / "p.urdf", "--camera-link", "camera",
                        "--target-link", "tool", "--compliance", "-o", tmp_path / "p.yaml"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    m = load_model(tmp_path / "p.yaml")
    values = m.values.copy()
    values[m.index["j2.compliance"]] = 3e-3
    save_model(m.with_values(values), tmp_path / "cal.yaml")
    r = subprocess.run([viscal, "model", "to-urdf", tmp_path / "cal.yaml", "--corrections",
                        tmp_path / "corr.yaml", "-o", tmp_path / "cal.urdf"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "geometry only" in r.stdout
    corr = yaml.safe_load((tmp_path / "corr.yaml").read_text())
    assert corr["joints"]["j2"]["compliance"] == 3e-3
    assert (tmp_path / "cal.urdf").read_text() == planar_urdf()        # nothing to write in it


@needs_tiago
def test_cli_calibrate_frees_the_compliance_group(tmp_path):
    import json
    viscal = str(Path(sys.executable).with_name("viscal"))

    def run(*a):
        r = subprocess.run([viscal, *map(str, a)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        return r.stdout
    run("model", "from-urdf", URDF_FILE, "--camera-link", "xtion_rgb_optical_frame",
        "--target-link", "hand_tool_link", "--compliance", "-o", tmp_path / "t.yaml")
    run("import-csv", DATA / "palhey5_401.csv", "--robot", tmp_path / "t.yaml",
        "--map", "x=x1,y=y1,z=z1", "-o", tmp_path / "t.csv")
    out = json.loads(run("calibrate", tmp_path / "t.csv", "--robot", tmp_path / "t.yaml",
                         "--mode", "custom", "--free", "offsets,camera,target,compliance",
                         "--json", "-o", tmp_path / "cal.yaml"))
    p = {q["name"]: q for q in out["parameters"]}
    assert p["head_2_joint.compliance"]["status"] == "free"
    assert p["head_2_joint.compliance"]["unit"] == "rad/(N m)"
    assert p["arm_1_joint.compliance"]["status"] == "held"
    cal = load_model(tmp_path / "cal.yaml")
    assert cal.value("head_2_joint.compliance") == p["head_2_joint.compliance"]["value"]
    text = run("calibrate", tmp_path / "t.csv", "--robot", tmp_path / "t.yaml",
               "--mode", "custom", "--free", "compliance,target")
    assert "deg/(N m)" in text


def test_dh_conversion_refuses_a_compliant_model(tmp_path):
    from viscal.robots.convert import dh_from_urdf
    m = planar(tmp_path)
    values = m.values.copy()
    values[m.index["j1.compliance"]] = 1e-3
    with pytest.raises(ModelError, match="cannot carry joint compliance"):
        dh_from_urdf(m.with_values(values))
