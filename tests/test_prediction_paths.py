"""The fast paths of a calibration's predictions give the numbers of the plain ones: the
analytic rig Jacobians equal the complex-step ones, several targets' samples predicted
together equal each target's alone, a remembered prediction equals a fresh one and is
never shared, and the solver's eager Jacobians change neither residuals nor counts."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from viscal.calibrate.engine import Options, calibrate
from viscal.calibrate.problem import Data, Problem, solve
from viscal.calibrate.selection import Selection, select
from viscal.kinematics import stereo
from viscal.kinematics.elements import StereoRig
from viscal.robots import load_robot
from viscal.sim.truth import as_built, sample_configurations

NOMINAL = (525.0, 525.0, 319.5, 239.5, 0.07)
points = st.tuples(st.floats(-0.4, 0.4), st.floats(-0.3, 0.3), st.floats(0.3, 2.0))
thetas = st.lists(st.floats(-0.01, 0.01), min_size=9, max_size=9)


@settings(max_examples=60, deadline=None)
@given(st.lists(points, min_size=1, max_size=6), thetas)
def test_analytic_rig_jacobians_equal_complex_step(pts, theta):
    p, th = np.array(pts), np.array(theta)
    y, dp, dt = stereo.measure_jacobians(p, NOMINAL, th)
    y_c, dp_c, dt_c = stereo.measure_jacobians_complex(p, NOMINAL, th)
    np.testing.assert_array_equal(y, y_c)
    np.testing.assert_allclose(dp, dp_c, rtol=1e-11, atol=1e-13 * np.abs(dp_c).max())
    np.testing.assert_allclose(dt, dt_c, rtol=1e-11, atol=1e-13 * np.abs(dt_c).max())


@pytest.fixture(scope="module")
def both_rig():
    model = dataclasses.replace(load_robot("robonaut-a+both"), rig=StereoRig(*NOMINAL, sb=0.002))
    truth = as_built(model, 2)
    rng = np.random.default_rng(3)
    q = np.concatenate([sample_configurations(truth, 9, rng, target=k) for k in (0, 1)])
    t = np.repeat([0, 1], 9)
    mix = rng.permutation(len(q))  # each target's rows scattered
    return model, truth.values, q[mix], t[mix]


def test_targets_predicted_together_equal_each_alone(both_rig):
    model, p, q, t = both_rig
    wrt = np.array([model.index[n] for n in (*select(model, "full").free, "rig.sb", "rig.dcx")])
    for kw in ({}, {"jacobian": True}, {"jacobian": True, "wrt": wrt}):
        together = model.predict(q, p, target=t, **kw)
        for k in (0, 1):
            alone = model.with_values(p).predict(q[t == k], p, target=k, **kw)
            for f in ("points", "d_params", "d_joints"):
                a, b = getattr(together, f), getattr(alone, f)
                if b is None:
                    assert a is None
                    continue
                np.testing.assert_allclose(a[t == k], b, rtol=1e-12, atol=1e-15)


def test_a_remembered_prediction_is_the_fresh_one_and_not_shared(both_rig):
    model, p, q, t = both_rig
    first = model.predict(q, p, jacobian=True, target=t)
    first.points[:] = 0.0  # a caller's own copy
    first.d_params[:] = 0.0
    again = model.predict(q, p, jacobian=True, target=t)
    plain = model.predict(q, p, target=t)  # served from the Jacobian prediction
    fresh = model.with_values(model.values)  # no memory
    np.testing.assert_array_equal(again.points, fresh.predict(q, p, target=t).points)
    np.testing.assert_array_equal(plain.points, again.points)
    np.testing.assert_array_equal(again.d_params,
                                  fresh.predict(q, p, jacobian=True, target=t).d_params)
    assert plain.d_params is None
    p2 = p.copy()
    p2[model.index["rig.sb"]] += 1e-3
    assert not np.array_equal(model.predict(q, p2, target=t).points, plain.points)


def test_eager_jacobians_change_neither_residuals_nor_counts(both_rig):
    model, p, q, t = both_rig
    truth = model.with_values(p)
    y = truth.predict(q, target=t).points + np.random.default_rng(4).normal(0, 0.002, (len(q), 3))
    sel = select(model, "daily")
    from viscal.calibrate.fitparts import prior_sigma_vector as _sigmas
    from viscal.calibrate.sessions import plan as session_plan

    plan = session_plan(model, sel, None, (), len(q))
    layout = plan.layout(model, sel, model.values, _sigmas(model, Options()))
    data = Data(q, y, target=t)
    x0 = layout.prior.copy()
    runs = []
    for eager in (False, True):
        prob = Problem(model.with_values(model.values), layout, data, noise=0.002)
        prob.eager = eager
        r0, j0 = prob.residuals(x0).copy(), prob.jacobian(x0).copy()
        x1 = x0 + 1e-3
        r1 = prob.residuals(x1).copy()
        runs.append((r0, j0, r1, prob.jacobian(x1).copy(), prob.nfev))
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)
    # and a whole solve: the same answer and evaluation count as before the eager path
    prob = Problem(model.with_values(model.values), layout, data, noise=0.002)
    x = solve(prob, x0, "lm", "linear", None)
    lazy = Problem(model.with_values(model.values), layout, data, noise=0.002)
    from scipy.optimize import least_squares
    ref = least_squares(lazy.residuals, x0, jac=lazy.jacobian, method="lm", x_scale="jac",
                        xtol=1e-12, ftol=1e-12, gtol=1e-12)
    np.testing.assert_array_equal(x, ref.x)
    assert prob.nfev == lazy.nfev


def test_both_arms_with_the_rig_free_calibrate_with_targets(both_rig):
    """The whole path the speed bench times (bench/speed.py), small: both arms, the rig's
    parameters free, per-sample targets -- it runs and lowers the error."""
    model, p, q, t = both_rig
    truth = model.with_values(p)
    rng = np.random.default_rng(5)
    q = np.concatenate([sample_configurations(truth, 40, rng, target=k) for k in (0, 1)])
    t = np.repeat([0, 1], 40)
    y = truth.predict(q, target=t).points + rng.normal(0, 0.002, (len(q), 3))
    full = select(model, "full")
    sel = Selection(model, [*full.free, *[n for n in model.names if n.startswith("rig.")]],
                    list(full.ties))
    res = calibrate(model, q, y, "custom", sel, Options(folds=0), targets=t)
    assert res.after["mean"] < 0.5 * res.before["mean"]
