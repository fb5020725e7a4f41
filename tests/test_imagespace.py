"""Image-space measurements in a calibration set (u, v, d px and their covariance): read,
checked, turned into points and covariances through the nominal rig, and used by the real
``viscal calibrate`` -- with the proof that weighting the 3-D residual by the covariance
the pixels imply is the pixel-space weighted residual."""

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from viscal.calibrate import imagespace
from viscal.calibrate.engine import Options, calibrate, calibrate_set
from viscal.calibrate.inputs import whitened_covariances
from viscal.calibrate.problem import Data, Layout, Problem
from viscal.dataset import CalibrationSet, read_set, write_set
from viscal.errors import CalibrationError
from viscal.kinematics import stereo
from viscal.kinematics.elements import StereoRig
from viscal.robots import load_robot, save_model
from viscal.sim.truth import as_built, sample_configurations

VISCAL = shutil.which("viscal", path=str(Path(sys.executable).parent)) or "viscal"
NOMINAL = (525.0, 525.0, 319.5, 239.5, 0.07)
RIG_ERROR = np.array([0.003, -0.002, 0.002, -0.002, 0.003, 0.0006, 0.0005, -0.0004, 0.0008])
SIGMA_PX = np.array([0.3, 0.3, 0.17])


def run(*args):
    return subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True, timeout=300)


def rig_model():
    return dataclasses.replace(load_robot("robonaut-a"), rig=StereoRig(*NOMINAL))


def truth_of(model, seed=4):
    t = as_built(model, seed)
    return t.with_values(np.concatenate([t.values[:-9], RIG_ERROR]))


def kinematic_points(model, q, values=None):
    """The true eye-frame positions (N, 3) m of ``model`` (at ``values``): its rig zeroed."""
    v = model.values if values is None else values
    v = np.where([n.startswith("rig.") for n in model.names], 0.0, v)
    return model.with_values(v).predict(q).points


def pixel_set(truth, n, seed, cov_px=None, robot="robonaut-a"):
    """A set of ``n`` samples seen by the true rig with Gaussian pixel noise: u, v, d (and
    x, y, z, the head's reported point), optionally with pixel covariance columns."""
    rng = np.random.default_rng(seed)
    q = sample_configurations(truth, n, rng)
    uvd = stereo.image(kinematic_points(truth, q), NOMINAL, truth.values[-9:])
    uvd = uvd + rng.normal(0.0, SIGMA_PX, (n, 3))
    quality = {"u": uvd[:, 0], "v": uvd[:, 1], "d": uvd[:, 2]}
    if cov_px is not None:
        quality.update({name: cov_px[:, CENTRE_INDEX[a], CENTRE_INDEX[b]]
                        for name, (a, b) in zip(imagespace.COVARIANCE, _pairs())})
    return CalibrationSet.from_arrays(truth.joint_names, q, stereo.from_image(uvd, NOMINAL),
                                      quality=quality, meta={"robot": robot})


CENTRE_INDEX = {"u": 0, "v": 1, "d": 2}


def _pairs():
    return [tuple(name.split("_")[1:]) for name in imagespace.COVARIANCE]


# --- maths ---------------------------------------------------------------------------

points = st.tuples(st.floats(-0.4, 0.4), st.floats(-0.3, 0.3), st.floats(0.35, 1.5))


@settings(max_examples=50, deadline=None)
@given(st.lists(points, min_size=1, max_size=6))
def test_image_round_trip_and_jacobian(pts):
    p = np.array(pts)
    uvd = stereo.to_image(p, NOMINAL)
    np.testing.assert_allclose(stereo.from_image(uvd, NOMINAL), p, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(stereo.to_image(stereo.from_image(uvd, NOMINAL), NOMINAL), uvd,
                               rtol=1e-12, atol=1e-9)
    jac = imagespace.jacobian(uvd, NOMINAL)
    h = 1e-5
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        fd = (stereo.from_image(uvd + e, NOMINAL) - stereo.from_image(uvd - e, NOMINAL)) / (2 * h)
        np.testing.assert_allclose(jac[:, :, k], fd, rtol=1e-6, atol=1e-12)


@pytest.fixture(scope="module")
def model():
    return rig_model()


@pytest.fixture(scope="module")
def truth(model):
    return truth_of(model)


def _random_spd(rng, n):
    a = rng.normal(size=(n, 3, 3)) * np.array([0.3, 0.3, 0.17])[None, :, None]
    return a @ np.swapaxes(a, 1, 2) + 0.01 * np.eye(3)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), length=st.floats(0.0, 0.003),
       angle=st.floats(0.0, 0.002), rig=st.floats(0.0, 1.0))
# the counterexample to the former fixed bound (|m_engine / m_direct - 1| < 0.06): 0.082 here
# (hypothesis found 0.069 elsewhere) -- 3 mm on each of 32 lengths moves a target at 0.36 m
# by ~2 cm, 8 % of its depth and so of its disparity
@example(seed=232, length=0.003, angle=0.002, rig=0.0)
def test_whitened_3d_residual_is_the_pixel_space_residual(model, truth, seed, length, angle, rig):
    """The engine's whitened residual (the LM objective's rows, covariance ``J C_px J^T``)
    against a direct pixel-space one, ``L_px^-1 (image(predicted) - uvd_meas)``, at a
    parameter vector near the truth: the Mahalanobis distance of every sample is exactly the
    pixel-space one times d_meas / d_pred. So they differ, sample by sample, by the relative
    disparity residual |d_pred - d_meas| / d_pred (a few % near the truth, but as large as
    the depth error over the depth: no fixed bound holds for every draw), and the objectives
    by a weighted mean of (d_meas / d_pred)^2."""
    rng = np.random.default_rng(seed)
    n = 30
    cov_px = _random_spd(rng, n)
    cs = pixel_set(truth, n, seed, cov_px)
    q = cs.joint_matrix(model.joint_names)
    # a parameter vector off the truth: millimetres, tenths of a degree, a rig error
    kinds = np.array([i.kind for i in model.infos])
    values = truth.values + rng.normal(size=model.n_params) * np.where(
        kinds == "angle", angle, length)
    values[-9:] = truth.values[-9:] * (1 - rig)  # rig = 1: at nominal
    # the engine: points and covariances from the pixels, whitened as calibrate() does
    pts, cov = imagespace.measurements(model, cs)
    data = Data(q, pts)
    data.white, data.s0 = whitened_covariances(cov, n, 3)
    p = model.n_params
    layout = Layout([], [np.zeros((p, 0))], values, np.zeros(0), np.zeros(0), np.zeros(0),
                    np.ones(p))
    engine = Problem(model, layout, data).residuals(np.zeros(0)).reshape(n, 3) / data.s0
    # pixel space: what the as-built rig of ``values`` would put in the images
    uvd_pred = stereo.image(kinematic_points(model, q, values), NOMINAL, values[-9:])
    uvd_meas = np.column_stack([cs.quality[c] for c in imagespace.CENTRE])
    low = np.linalg.cholesky(cov_px)
    direct = np.linalg.solve(low, (uvd_pred - uvd_meas)[:, :, None])[:, :, 0]
    m_engine, m_direct = np.linalg.norm(engine, axis=1), np.linalg.norm(direct, axis=1)
    # exactly: from_image(pred) - from_image(meas) = (d_meas / d_pred) J (uvd_pred - uvd_meas),
    # J at the measurement, so the two differ by the factor d_meas / d_pred = 1 - dd / d_pred
    d_meas, d_pred = uvd_meas[:, 2], uvd_pred[:, 2]
    ratio = d_meas / d_pred
    np.testing.assert_allclose(m_engine, m_direct * ratio, rtol=1e-8)
    # the objectives: sum(direct_i^2 ratio_i^2) / sum(direct_i^2), a weighted mean of ratio^2
    objective = np.sum(engine ** 2) / np.sum(direct ** 2)
    assert (ratio ** 2).min() * (1 - 1e-9) <= objective <= (ratio ** 2).max() * (1 + 1e-9)


# --- checks --------------------------------------------------------------------------

def test_lines_are_read_and_carried(tmp_path, truth):
    cs = pixel_set(truth, 6, 1)
    assert cs.lines is None  # from_arrays: unknown
    path = tmp_path / "s.csv"
    write_set(path, cs)
    back = read_set(path, truth.joint_names)
    header = next(k for k, ln in enumerate(path.read_text().splitlines(), 1)
                  if not ln.startswith("#"))
    np.testing.assert_array_equal(back.lines, header + 1 + np.arange(6))
    np.testing.assert_array_equal(back.subset([4, 1]).lines, back.lines[[4, 1]])
    assert CalibrationSet.concat([back, back]).lines is None


def test_partial_columns_name_the_missing_one(model, truth):
    cs = pixel_set(truth, 5, 2)
    del cs.quality["d"]
    with pytest.raises(CalibrationError, match="without d") as exc:
        imagespace.measurements(model, cs)
    assert exc.value.column == "d"
    cs = pixel_set(truth, 5, 2)
    cs.quality.update({"ul": cs.quality["u"], "vl": cs.quality["v"]})
    with pytest.raises(CalibrationError) as exc:
        imagespace.measurements(model, cs)
    assert exc.value.column == "ur"


def test_two_image_pairs_equal_centre_and_disparity(model, truth):
    cs = pixel_set(truth, 8, 3)
    u, v, d = (cs.quality.pop(c) for c in "uvd")
    pair = dataclasses.replace(cs, quality={"ul": u, "vl": v, "ur": u - d, "vr": v + 0.1})
    a = imagespace.measurements(model, pixel_set(truth, 8, 3))
    b = imagespace.measurements(model, pair)
    np.testing.assert_allclose(b[0], a[0], rtol=1e-12)
    np.testing.assert_allclose(b[1], a[1], rtol=1e-12)


def test_bad_pixel_values_and_covariances_name_sample_and_column(model, truth):
    cs = pixel_set(truth, 5, 4)
    cs.quality["v"][3] = np.nan
    with pytest.raises(CalibrationError, match="sample 3") as exc:
        imagespace.measurements(model, cs)
    assert exc.value.column == "v"
    cs.valid[3] = False  # an invalid sample may hold anything
    assert np.isnan(imagespace.measurements(model, cs)[0][3]).all()
    cov = np.tile(np.eye(3), (5, 1, 1))
    cov[2, 0, 1] = cov[2, 1, 0] = 2.0  # not positive definite
    cs = pixel_set(truth, 5, 4, cov)
    with pytest.raises(CalibrationError, match="sample 2.*not positive definite") as exc:
        imagespace.measurements(model, cs)
    assert exc.value.column == "cov_u_u"
    cs = pixel_set(truth, 5, 4, np.tile(np.eye(3), (5, 1, 1)))
    del cs.quality["cov_v_d"]
    with pytest.raises(CalibrationError, match="missing cov_v_d"):
        imagespace.measurements(model, cs)


def test_only_relative_pixel_weights_matter_and_unstated_ones_get_the_median(model, truth):
    """1 px^2 isotropic by default; a covariance scaled by 4 gives the same whitening; a
    sample stating none counts as the median of the others."""
    default = imagespace.measurements(model, pixel_set(truth, 6, 5))[1]
    scaled = imagespace.measurements(model, pixel_set(truth, 6, 5, np.tile(4 * np.eye(3), (6, 1, 1))))[1]
    np.testing.assert_allclose(scaled, 4 * default, rtol=1e-12)
    w1, s1 = whitened_covariances(default, 6, 3)
    w4, s4 = whitened_covariances(scaled, 6, 3)
    np.testing.assert_allclose(w4 / s4, w1 / s1 / 2, rtol=1e-10)  # L^-1 halves
    np.testing.assert_allclose(w4, w1, rtol=1e-10)  # the engine's s0 L^-1: the same weights
    cov = np.tile(np.diag([1.0, 2.0, 3.0]), (6, 1, 1))
    cov[0] = np.nan
    got = imagespace.pixel_covariances(pixel_set(truth, 6, 5, cov))
    np.testing.assert_allclose(got[0], np.diag([1.0, 2.0, 3.0]))


def test_image_columns_win_over_cov_columns(model, truth):
    """With both: the pixels' points and covariances are used, the cov_* ones ignored."""
    from viscal.covariance import to_quality
    cs = pixel_set(truth, 40, 6)
    opts = Options(folds=0)
    plain = calibrate_set(model, cs, "daily", options=opts)
    pts, cov = imagespace.measurements(model, cs)
    direct = calibrate(model, cs.joint_matrix(model.joint_names), pts, "daily", options=opts,
                       covariances=cov)
    np.testing.assert_allclose(plain.model.values, direct.model.values, rtol=1e-9, atol=1e-12)
    cs.quality.update(to_quality(np.tile(np.diag([1e-6, 4e-6, 9e-4]), (40, 1, 1))))
    both = calibrate_set(model, cs, "daily", options=opts)
    np.testing.assert_allclose(both.model.values, plain.model.values, rtol=1e-9, atol=1e-12)


# --- the command line ----------------------------------------------------------------

@pytest.fixture(scope="module")
def files(tmp_path_factory, model, truth):
    d = tmp_path_factory.mktemp("img")
    save_model(model, d / "rig.yaml")
    cs = pixel_set(truth, 120, 7)
    # the head's reported x, y, z a few mm off its pixels: calibration must use the pixels
    cs.measured += np.random.default_rng(70).normal(0.0, 0.002, cs.measured.shape)
    write_set(d / "train.csv", cs)
    return d


def _one_line_error(r):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    return lines[0]


def _first_data_line(path):
    return next(k for k, ln in enumerate(Path(path).read_text().splitlines(), 1)
                if ln and not ln.startswith("#")) + 1


def test_cli_image_columns_without_rig_name_file_line_and_field(files):
    path = files / "train.csv"
    msg = _one_line_error(run("calibrate", path, "--robot", "robonaut-a"))
    assert str(path) in msg and f"line {_first_data_line(path)}" in msg, msg
    assert "column 'u'" in msg and "rig:" in msg, msg


def test_cli_nonpositive_disparity_names_line_and_d(files, tmp_path, truth):
    cs = pixel_set(truth, 60, 8)
    cs.quality["d"][17] = -2.0
    path = tmp_path / "bad.csv"
    write_set(path, cs)
    msg = _one_line_error(run("calibrate", path, "--robot", files / "rig.yaml"))
    assert str(path) in msg and f"line {_first_data_line(path) + 17}" in msg, msg
    assert "column 'd'" in msg and "disparity" in msg, msg


def test_cli_calibrates_an_image_space_set(files, model, truth):
    """The CLI on an image-space set equals the API on the points and covariances its
    pixels give, and the rig freed with the kinematics lands near what the true head sees."""
    path = files / "train.csv"
    r = run("calibrate", path, "--robot", files / "rig.yaml", "--mode", "custom",
            "--free", "offsets,geometry,vision", "-o", files / "out.yaml", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    cs = read_set(path, model.joint_names)
    pts, cov = imagespace.measurements(model, cs)
    assert np.abs(pts - cs.measured).max() > 1e-3  # the file's x, y, z are not what was used
    from viscal.calibrate.selection import select
    sel = select(model, "custom", free=["offsets", "geometry", "vision"])
    api = calibrate(model, cs.joint_matrix(model.joint_names), pts, "custom", sel,
                    covariances=cov)
    got = {p["name"]: p["value"] for p in out["parameters"]}
    np.testing.assert_allclose([got[n] for n in model.names], api.model.values, atol=1e-9)
    qt = sample_configurations(truth, 200, np.random.default_rng(9))
    seen = np.linalg.norm(api.model.predict(qt).points - truth.predict(qt).points, axis=1).mean()
    before = np.linalg.norm(model.predict(qt).points - truth.predict(qt).points, axis=1).mean()
    assert seen < 0.2 * before, (seen, before)
