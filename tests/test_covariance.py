"""Measurement covariances: their set-file columns, and a calibration that weights every
sample by its own covariance (stereo depth error growing with z^2 along the viewing ray)."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from viscal.calibrate.engine import Options, calibrate
from viscal.calibrate.problem import Data, Problem, whitening
from viscal.calibrate.sessions import plan
from viscal.calibrate.selection import select
from viscal.covariance import columns, from_quality, to_quality
from viscal.dataset import CalibrationSet, read_set, write_set
from viscal.errors import CalibrationError, DataError
from viscal.robots import load_robot
from viscal.sim.truth import as_built, sample_configurations

VISCAL = str(Path(sys.executable).with_name("viscal"))


@pytest.fixture(scope="module")
def robot():
    return load_robot("robonaut-a")


def ray_covariances(points: np.ndarray, lateral: float, depth_at_1m: float) -> np.ndarray:
    """Stereo-like covariances (N, 3, 3): ``lateral`` m across the viewing ray and
    ``depth_at_1m`` * z^2 along it (z in m)."""
    u = points / np.linalg.norm(points, axis=1, keepdims=True)
    z = points[:, 2]
    along = (depth_at_1m * z ** 2) ** 2
    eye = np.eye(3)[None]
    return lateral ** 2 * (eye - u[:, :, None] * u[:, None, :]) + along[:, None, None] * (
        u[:, :, None] * u[:, None, :])


def noisy(truth, n, seed, lateral=0.001, depth=0.02):
    rng = np.random.default_rng(seed)
    q = sample_configurations(truth, n, rng)
    p = truth.predict(q).points
    cov = ray_covariances(p, lateral, depth)
    e = np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.normal(size=(n, 3)))
    return q, p + e, cov


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([3, 6]))
def test_covariance_columns_round_trip(tmp_path_factory, seed, width):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(4, width, width))
    cov = a @ np.swapaxes(a, 1, 2) + 1e-3 * np.eye(width)
    quality = to_quality(cov)
    assert list(quality) == columns(width)
    back = from_quality(quality, width, np.ones(4, dtype=bool))
    np.testing.assert_array_equal(back, cov)
    cs = CalibrationSet.from_arrays(["j"], np.zeros((4, 1)), rng.normal(size=(4, 3)),
                                    quality=quality, meta={"robot": "r"})
    path = tmp_path_factory.mktemp("cov") / "s.csv"
    write_set(path, cs)
    np.testing.assert_array_equal(read_set(path).covariances(width), cov)
    np.testing.assert_array_equal(read_set(path).covariances(3), cov[:, :3, :3])


def test_bad_covariance_in_a_file_names_line_and_column(tmp_path):
    cov = np.tile(np.eye(3) * 1e-6, (3, 1, 1))
    cov[1, 2, 2] = -1e-6
    cs = CalibrationSet.from_arrays(["j"], np.zeros((3, 1)), np.ones((3, 3)),
                                    quality={"n": np.ones(3)}, meta={"robot": "r"})
    path = tmp_path / "s.csv"
    write_set(path, cs)
    text = path.read_text().splitlines()
    good = to_quality(cov)
    cols = list(good)
    text = [ln for ln in text]
    head = next(i for i, ln in enumerate(text) if not ln.startswith("#"))
    text[head - 1] = text[head - 1].replace("# quality: n", "# quality: n, " + ", ".join(cols))
    text[head] += "," + ",".join(cols)
    for k in range(3):
        text[head + 1 + k] += "," + ",".join(repr(float(good[c][k])) for c in cols)
    path.write_text("\n".join(text) + "\n")
    with pytest.raises(DataError) as exc:
        read_set(path)
    msg = str(exc.value)
    assert f"line {head + 3}" in msg and "cov_x_x" in msg and "positive definite" in msg
    # a pose set with only the position block cannot weigh its rotations
    good_set = CalibrationSet.from_arrays(["j"], np.zeros((3, 1)), np.ones((3, 3)),
                                          quality=to_quality(np.tile(np.eye(3), (3, 1, 1))))
    with pytest.raises(DataError, match="full 6 x 6"):
        good_set.covariances(6)


def test_whitened_jacobian_matches_finite_differences(robot):
    truth = as_built(robot, 3)
    q, meas, cov = noisy(truth, 20, 1)
    data = Data(q, meas)
    data.white, data.s0 = whitening(cov)
    sel = select(robot, "full")
    lay = plan(robot, sel, None, (), len(q)).layout(robot, sel, robot.values.copy(),
                                                    np.full(robot.n_params, np.inf))
    prob = Problem(robot, lay, data, np.ones(len(q), dtype=bool), None)
    x = lay.prior + np.random.default_rng(0).normal(0, 1e-3, len(lay.prior))
    j = prob.jacobian(x)
    h = 1e-7
    fd = np.column_stack([(prob.residuals(x + h * e) - prob.residuals(x - h * e)) / (2 * h)
                          for e in np.eye(len(x))])
    np.testing.assert_allclose(j, fd, atol=1e-5 * np.abs(j).max())


def test_weighting_by_covariance_beats_one_isotropic_weight(robot):
    """Depth noise 2 cm at 1 m (x z^2) and 1 mm across the ray: weighting each sample by
    its own covariance puts the calibrated arm closer to the truth than one weight for
    all, on held-out configurations, in most of several draws. (A truth without
    unmodelled errors, so that the stated covariances are the whole error.)"""
    truth = as_built(robot, 5, 0.0, 0.0)
    wins, ratios = 0, []
    for seed in range(4):
        q, meas, cov = noisy(truth, 80, seed)
        opts = Options(folds=0)
        plain = calibrate(robot, q, meas, "full", options=opts)
        weighted = calibrate(robot, q, meas, "full", options=opts, covariances=cov)
        qt = sample_configurations(truth, 300, np.random.default_rng(100 + seed))
        pt = truth.predict(qt).points
        e_plain = np.linalg.norm(plain.model.predict(qt).points - pt, axis=1).mean()
        e_weighted = np.linalg.norm(weighted.model.predict(qt).points - pt, axis=1).mean()
        ratios.append(e_weighted / e_plain)
        wins += e_weighted < e_plain
        # the stated covariances are right: the fitted noise is their scale s0
        s0 = float(np.median(np.sqrt(np.trace(cov, axis1=1, axis2=2) / 3)))
        assert weighted.noise == pytest.approx(s0, rel=0.25)
    assert wins >= 3 and float(np.median(ratios)) < 0.9, ratios


def test_a_far_noisy_sample_its_covariance_predicts_is_kept(robot):
    truth = as_built(robot, 2)
    q, meas, cov = noisy(truth, 60, 7, lateral=0.0005, depth=0.002)
    cov[0] *= 400.0  # one sample 20x noisier, and it says so
    meas[0] = truth.predict(q[:1]).points[0] + np.array([0.0, 0.0, 0.03])
    res_w = calibrate(robot, q, meas, "full", options=Options(folds=0), covariances=cov)
    assert 0 not in [i for i, _ in res_w.rejected]
    res = calibrate(robot, q, meas, "full", options=Options(folds=0))
    assert 0 in [i for i, _ in res.rejected]


def test_invalid_covariances_are_refused(robot):
    truth = as_built(robot, 2)
    q, meas, cov = noisy(truth, 30, 1)
    with pytest.raises(CalibrationError, match="shape"):
        calibrate(robot, q, meas, "daily", covariances=cov[:, :2, :2])
    cov[4, 0, 0] = math.nan
    with pytest.raises(CalibrationError, match="sample 4"):
        calibrate(robot, q, meas, "daily", covariances=cov)


def test_cli_calibrates_a_set_with_covariance_columns(robot, tmp_path):
    truth = as_built(robot, 4)
    q, meas, cov = noisy(truth, 70, 3)
    cs = CalibrationSet.from_arrays(robot.joint_names, q, meas, quality=to_quality(cov),
                                    meta={"robot": "robonaut-a"})
    path = tmp_path / "s.csv"
    write_set(path, cs)
    out = subprocess.run([VISCAL, "calibrate", str(path), "--robot", "robonaut-a", "--mode",
                          "full", "--json"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert '"noise"' in out.stdout
