"""Kinematics: conventions against explicit 4x4 products, analytic Jacobians against
finite differences, and the Robonaut model's geometry."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from viscal.kinematics.chain import forward, rotation_matrix
from viscal.kinematics.elements import ChainSpec, DHJoint, FixedTransform, Fixture
from viscal.kinematics.model import RobotModel
from viscal.robots import load_robot


def rot4(axis, angle):
    t = np.eye(4)
    t[:3, :3] = rotation_matrix(axis, angle)
    return t


def trans4(axis, v):
    t = np.eye(4)
    t[axis, 3] = v
    return t


def dh_standard(theta, d, a, alpha, beta=None):
    t = rot4(2, theta) @ trans4(2, d) @ trans4(0, a) @ rot4(0, alpha)
    return t if beta is None else t @ rot4(1, beta)


def dh_modified(theta, d, a, alpha, beta=None):
    t = rot4(0, alpha)
    if beta is not None:
        t = t @ rot4(1, beta)
    return t @ trans4(0, a) @ rot4(2, theta) @ trans4(2, d)


def fixed(x, y, z, rx, ry, rz):
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t @ rot4(2, rz) @ rot4(1, ry) @ rot4(0, rx)


angles = st.floats(-math.pi, math.pi)
lengths = st.floats(-0.5, 0.5)
row = st.tuples(angles, lengths, lengths, angles, st.one_of(st.none(), st.floats(-0.2, 0.2)),
                st.sampled_from(["standard", "modified"]), st.booleans())


def random_model(rows_arm, rows_neck, base_a, base_n, mount, fix):
    def make(rows, chain):
        out = []
        for k, (th, d, a, al, beta, conv, passive) in enumerate(rows):
            out.append(DHJoint(f"j{k}", th, d, a, al, beta=beta, convention=conv,
                               joint=None if passive else f"{chain}.j{k}"))
        return out
    chains = {"arm": ChainSpec("arm", [FixedTransform("ab", *base_a), *make(rows_arm, "arm")]),
              "neck": ChainSpec("neck", [FixedTransform("nb", *base_n), *make(rows_neck, "neck"),
                                         FixedTransform("em", *mount)])}
    return RobotModel("random", chains, Fixture(x=fix[0], y=fix[1], z=fix[2]),
                      base_names=("ab", "nb"), camera_names=("em",))


six = st.tuples(lengths, lengths, lengths, angles, angles, angles)
three = st.tuples(lengths, lengths, lengths)


@settings(max_examples=40, deadline=None)
@given(st.lists(row, min_size=1, max_size=5), st.lists(row, min_size=1, max_size=3), six, six, six,
       three, st.integers(0, 2**31))
def test_forward_matches_explicit_products(rows_arm, rows_neck, base_a, base_n, mount, fix, seed):
    m = random_model(rows_arm, rows_neck, base_a, base_n, mount, fix)
    rng = np.random.default_rng(seed)
    q = rng.uniform(-3, 3, size=(4, len(m.joint_names)))
    y = m.predict(q).points
    for i in range(len(q)):
        def chain_t(base, rows, chain):
            t = fixed(*base)
            for k, (th, d, a, al, beta, conv, passive) in enumerate(rows):
                qi = 0.0 if passive else q[i, m.joint_names.index(f"{chain}.j{k}")]
                f = dh_standard if conv == "standard" else dh_modified
                t = t @ f(th + qi, d, a, al, beta)
            return t
        t_ch = chain_t(base_a, rows_arm, "arm")
        t_ce = chain_t(base_n, rows_neck, "neck") @ fixed(*mount)
        expect = (np.linalg.inv(t_ce) @ t_ch @ np.array([*fix, 1.0]))[:3]
        np.testing.assert_allclose(y[i], expect, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.lists(row, min_size=1, max_size=5), st.lists(row, min_size=1, max_size=3), six, six, six,
       three, st.integers(0, 2**31))
def test_jacobians_match_finite_differences(rows_arm, rows_neck, base_a, base_n, mount, fix, seed):
    m = random_model(rows_arm, rows_neck, base_a, base_n, mount, fix)
    rng = np.random.default_rng(seed)
    q = rng.uniform(-3, 3, size=(3, len(m.joint_names)))
    pred = m.predict(q, jacobian=True)
    h = 1e-6
    eye_p = np.eye(m.n_params)
    num_p = np.stack([(m.predict(q, m.values + h * eye_p[k]).points
                       - m.predict(q, m.values - h * eye_p[k]).points) / (2 * h)
                      for k in range(m.n_params)], axis=-1)
    np.testing.assert_allclose(pred.d_params, num_p, atol=1e-7)
    if m.joint_names:
        eye_q = np.eye(len(m.joint_names))
        num_q = np.stack([(m.predict(q + h * eye_q[k]).points - m.predict(q - h * eye_q[k]).points)
                          / (2 * h) for k in range(len(m.joint_names))], axis=-1)
        np.testing.assert_allclose(pred.d_joints, num_q, atol=1e-7)
    # a Jacobian restricted to some parameters gives exactly those columns
    wrt = rng.choice(m.n_params, size=min(5, m.n_params), replace=False)
    part = m.predict(q, jacobian=True, wrt=wrt)
    np.testing.assert_allclose(part.d_params, pred.d_params[:, :, wrt], atol=1e-13)
    np.testing.assert_array_equal(part.points, pred.points)


@settings(max_examples=50, deadline=None)
@given(six)
def test_fixed_transform_from_matrix_round_trip(v):
    t = fixed(*v)
    f = FixedTransform.from_matrix("t", t)
    np.testing.assert_allclose(fixed(f.x, f.y, f.z, f.rx, f.ry, f.rz), t, atol=1e-9)


def test_forward_is_vectorised_not_per_sample():
    m = load_robot("robonaut-a")
    q = np.random.default_rng(0).uniform(-1, 1, size=(1000, len(m.joint_names)))
    batch = m.predict(q).points
    single = np.concatenate([m.predict(q[i:i + 1]).points for i in range(0, 1000, 97)])
    np.testing.assert_allclose(batch[::97], single, atol=1e-14)


def test_robonaut_geometry_is_a_plausible_humanoid():
    m = load_robot("robonaut-a")
    q = np.zeros((1, len(m.joint_names)))
    arm, head = m.chain_frames(q)
    # consecutive arm joint axes are perpendicular (standard-DH reading of Table I)
    ops = m.ops("arm")
    axes = [arm.axis[0, k] for k, op in enumerate(ops) if op.joint is not None]
    for a, b in zip(axes, axes[1:]):
        assert abs(a @ b) < 1e-12
    # the neck's last frame is an optical frame looking forward and 30 degrees down
    view = head.rot[0][:, 2]
    np.testing.assert_allclose(view, [math.cos(math.radians(30)), 0, -math.sin(math.radians(30))],
                               atol=1e-12)
    np.testing.assert_allclose(head.rot[0][:, 0], [0, -1, 0], atol=1e-12)  # image x = robot's right
    # the shoulder-roll and neck-yaw axes are distinct (own base transforms)
    neck_yaw = head.axis[0, 6]
    assert abs(axes[0] @ neck_yaw) < 1e-12
    # eyes above the chest, in front of the neck axis
    assert head.pos[0, 2] > 0.3 and head.pos[0, 0] > 0.05


def test_unit_b_has_active_neck_roll_and_variants():
    a, b = load_robot("robonaut-a"), load_robot("robonaut-b")
    assert "neck.roll" not in a.joint_names and "neck.roll" in b.joint_names
    v = load_robot("robonaut-a+shoulder32.94+neck27.31")
    assert v.value("arm.shoulder_roll.d") == pytest.approx(0.3294)
    assert v.value("neck.yaw.d") == pytest.approx(0.2731)
    assert a.value("arm.shoulder_roll.d") == pytest.approx(0.3048)


def test_table_i_read_as_printed_formula_is_degenerate():
    """Evidence for docs/kinematics.md: the paper's printed A_j = Trans(x,a) Rot(x,alpha)
    Trans(z,d) Rot(z,theta) (modified DH with each row's own alpha and a) makes the wrist
    pitch and yaw axes parallel and the neck pitch and roll axes collinear."""
    import dataclasses
    std = load_robot("robonaut-a")
    chains = {}
    for cname, spec in std.chains.items():
        chains[cname] = ChainSpec(cname, [dataclasses.replace(e, convention="modified")
                                          if isinstance(e, DHJoint) else e for e in spec.elements])
    printed = RobotModel("printed", chains, std.fixture)
    q = np.random.default_rng(1).uniform(-1, 1, (1, len(printed.joint_names)))
    arm, head = printed.chain_frames(q)
    rz = [k for k, op in enumerate(printed.ops("arm")) if op.kind == "r" and op.axis == 2]
    wrist_pitch, wrist_yaw = arm.axis[0, rz[-2]], arm.axis[0, rz[-1]]
    assert abs(abs(wrist_pitch @ wrist_yaw) - 1) < 1e-12                  # parallel
    nz = [k for k, op in enumerate(printed.ops("neck")) if op.kind == "r" and op.axis == 2][-3:]
    pitch_axis, roll_axis = head.axis[0, nz[1]], head.axis[0, nz[2]]
    assert abs(abs(pitch_axis @ roll_axis) - 1) < 1e-12
    offset = head.origin[0, nz[2]] - head.origin[0, nz[1]]
    assert np.linalg.norm(np.cross(offset, pitch_axis)) < 1e-12            # and collinear
