"""Issue 23: the noise comes from the data (a floor per residual kind, by maximum likelihood),
the weighting is chosen by predicted held-out error, the board's scale is checked, and the
gates judge pose data after the closed-form start."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from handeye_sim import SETUPS, panda  # noqa: E402
from viscal.calibrate import noisemodel  # noqa: E402
from viscal.calibrate.engine import Options, calibrate_set  # noqa: E402
from viscal.calibrate.gates import calibrate_checked  # noqa: E402
from viscal.calibrate.selection import select  # noqa: E402
from viscal.covariance import to_quality  # noqa: E402
from viscal.dataset import write_set  # noqa: E402
from viscal.robots import save_model  # noqa: E402
from viscal.sim.handeye import DEG, scenario  # noqa: E402

VISCAL = str(Path(sys.executable).with_name("viscal"))


@settings(max_examples=10, deadline=None, derandomize=True)
@given(st.integers(0, 2 ** 16), st.floats(0.3e-3, 5e-3), st.floats(0.02 * DEG, 1.0 * DEG))
def test_floor_estimate_recovers_the_true_floor(seed, sig_t, sig_r):
    """Residuals drawn from N(0, C_i + F) with per-view covariances C_i of very different
    sizes: the maximum-likelihood floor is within 15 % of F (800 samples: the estimator's
    own spread is ~2.5 % per kind) -- and the floor-only estimate is the RMS per kind."""
    rng = np.random.default_rng(seed)
    n = 800
    scale = rng.uniform(0.1, 3.0, n)
    c = np.zeros((n, 6, 6))
    c[:, :3, :3] = np.eye(3) * (scale * sig_t)[:, None, None] ** 2
    c[:, 3:, 3:] = np.eye(3) * (0.5 * scale * sig_r)[:, None, None] ** 2
    f = np.diag([sig_t ** 2] * 3 + [sig_r ** 2] * 3)
    r = np.einsum("nij,nj->ni", np.linalg.cholesky(c + f), rng.standard_normal((n, 6)))
    fl = noisemodel.estimate(r, c, n_params=0)
    assert abs(fl.translation / sig_t - 1) < 0.15
    assert abs(fl.rotation / sig_r - 1) < 0.15
    only = noisemodel.estimate(r, None, n_params=0)
    np.testing.assert_allclose(only.translation, np.sqrt(np.mean(r[:, :3] ** 2)))
    np.testing.assert_allclose(only.rotation, np.sqrt(np.mean(r[:, 3:] ** 2)))


def test_floor_degrees_of_freedom_correction():
    """m residuals of a fit with p parameters are scaled by sqrt(m / (m - p))."""
    r = np.ones((10, 3))
    assert noisemodel.estimate(r, None, n_params=0).translation == pytest.approx(1.0)
    assert noisemodel.estimate(r, None, n_params=15).translation == pytest.approx(np.sqrt(2.0))


def _pnp_like(cs, rng, frac=0.03):
    """Covariance columns as PnP gives them: 30x smaller than the real noise (1 mm,
    0.2 deg) and varying by 10x between views."""
    n = len(cs)
    s = rng.uniform(0.3, 3.0, n) * frac
    cov = np.zeros((n, 6, 6))
    cov[:, :3, :3] = np.eye(3) * (s * 1e-3)[:, None, None] ** 2
    cov[:, 3:, 3:] = np.eye(3) * (s * 0.2 * DEG)[:, None, None] ** 2
    q = dict(cs.quality)
    q.update(to_quality(cov))
    from viscal.dataset import CalibrationSet
    return CalibrationSet.from_arrays(cs.joint_names, cs.joints, cs.measured, quality=q,
                                      meta=dict(cs.meta))


@pytest.fixture(scope="module")
def eye_in_hand():
    setup = "eye-in-hand"
    s = SETUPS[setup]
    nominal = panda(setup)
    truth, _, cs = scenario(nominal, "camera+offsets+target", s["camera_joint"],
                            s["target_joint"], n=40, seed=3, noise=(0.001, 0.2 * DEG))
    cs = _pnp_like(cs, np.random.default_rng(1))
    free = [n for n in nominal.names
            if nominal.infos[nominal.index[n]].group in ("offsets", "camera", "target")]
    return nominal, truth, cs, select(nominal, "custom", free)


def _held_out_rot(model, truth, q):
    from scipy.spatial.transform import Rotation
    a = model.predict(q, orientation=True).rotations
    b = truth.predict(q, orientation=True).rotations
    return float(np.sqrt(np.mean(Rotation.from_matrix(a @ np.swapaxes(b, 1, 2)).magnitude() ** 2)))


def test_auto_weighting_does_not_trust_pnp_covariances(eye_in_hand):
    """With covariances 30x below the real noise and uneven, ``auto`` does not choose the
    covariance alone; its floor is near the simulated 1 mm / 0.2 deg; the mounts it gives
    are no worse against the truth than the covariance-weighted ones."""
    nominal, truth, cs, sel = eye_in_hand
    auto = calibrate_set(nominal, cs, "custom", sel, Options())
    cov = calibrate_set(nominal, cs, "custom", sel, Options(weights="covariance"))
    nm = auto.noise_model
    assert nm["weights"] in ("covariance+floor", "floor"), nm
    assert set(nm["candidates"]) == {"covariance", "covariance+floor", "floor"}
    chosen = nm["candidates"][nm["weights"]]
    from viscal.calibrate.weighting import MARGIN
    # the first (covariance+floor) stays unless another predicts 5 % better
    assert all(chosen["score"] <= v["score"] / MARGIN for v in nm["candidates"].values())
    fl = nm["floor"]
    assert 0.5e-3 < fl["translation_m"] < 2e-3
    assert 0.1 * DEG < fl["rotation_rad"] < 0.4 * DEG
    q = np.random.default_rng(7).uniform(-0.3, 0.3, (50, 7)) + cs.joints.mean(axis=0)
    assert _held_out_rot(auto.model, truth, q) <= 1.05 * _held_out_rot(cov.model, truth, q)


def test_explicit_weights_and_their_errors(eye_in_hand):
    nominal, _, cs, sel = eye_in_hand
    for w in ("floor", "covariance+floor", "none", "covariance"):
        res = calibrate_set(nominal, cs, "custom", sel, Options(weights=w))
        assert res.noise_model["weights"] == w
        assert (res.noise_model["floor"] is not None) == ("floor" in w)
    from viscal.errors import CalibrationError
    with pytest.raises(CalibrationError, match="unknown weighting"):
        Options(weights="cov")


def test_board_scale_check(eye_in_hand):
    """Positions measured 1.5x (a board declared 1.5x its size): the check finds 1.5 within
    3 sigma and warns; at the declared size it finds 1 and stays quiet."""
    nominal, _, cs, sel = eye_in_hand
    right = calibrate_set(nominal, cs, "custom", sel)
    assert not right.board_scale["warning"]
    assert abs(right.board_scale["scale"] - 1) < 3 * right.board_scale["sigma"] + 1e-3
    big = cs.subset(np.arange(len(cs)))
    big.measured[:] *= 1.5
    off = calibrate_set(nominal, big, "custom", sel)
    b = off.board_scale
    assert b["warning"] and abs(b["scale"] - 1.5) < 3 * b["sigma"], b


def test_a_far_camera_guess_is_not_blamed_on_the_columns(eye_in_hand, tmp_path):
    """The camera mount guessed half a turn off about its optical axis: judged against the
    nominal model the points look swapped; judged after the closed-form start they are
    explained, and the calibration runs without --force. Truly swapped columns are still
    named."""
    nominal, truth, cs, sel = eye_in_hand
    from viscal.calibrate.gates import check_data
    from viscal.kinematics.elements import URDFJoint
    bad = nominal.with_values(nominal.values.copy())
    k = bad.index["camera_optical_joint.drz"] if "camera_optical_joint.drz" in bad.index else None
    if k is None:
        pytest.skip("no rotation correction on the optical joint")
    values = bad.values.copy()
    values[k] = np.pi
    bad = bad.with_values(values)
    assert URDFJoint  # the model is a URDF one
    q = cs.joints
    before = [f.gate for f in check_data(bad, q, cs.measured, None, 6)]
    assert "columns" in before  # judged at the rough guess, the points look swapped
    res, warnings = calibrate_checked(bad, cs, "custom", sel)
    assert not warnings and res.after_inliers["rms"] < 0.01
    swapped = cs.subset(np.arange(len(cs)))
    swapped.measured[:] = cs.measured[:, [2, 1, 0]]
    from viscal.calibrate.gates import GateError
    with pytest.raises(GateError):
        calibrate_checked(nominal, swapped, "custom", sel)


def test_cli_prints_weighting_floor_and_scale(eye_in_hand, tmp_path):
    nominal, _, cs, _ = eye_in_hand
    save_model(nominal, tmp_path / "m.yaml")
    write_set(tmp_path / "s.csv", cs)
    args = [VISCAL, "calibrate", tmp_path / "s.csv", "--robot", tmp_path / "m.yaml", "--mode",
            "custom", "--free", "camera,target", "--no-record"]
    out = subprocess.run([*map(str, args)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "weighting: " in out.stdout and "noise floor" in out.stdout
    assert "Board scale: the measured positions are" in out.stdout
    js = subprocess.run([*map(str, args), "--json", "--weights", "floor"], capture_output=True,
                        text=True)
    d = json.loads(js.stdout)
    assert d["noise_model"]["weights"] == "floor" and d["noise_model"]["floor"]["translation_m"] > 0
    assert d["board_scale"]["scale"] == pytest.approx(1.0, abs=0.05)


def test_wrong_board_size_is_not_blamed_on_units(eye_in_hand):
    """Positions 1.8x too large (a board file declaring 1.8x the squares) used to be refused
    with "lengths must be in metres (are they in feet?)" (judged at the nominal mounts); now
    the closed-form start explains the data, the calibration runs, and the board-scale check
    names the real cause."""
    nominal, _, cs, sel = eye_in_hand
    big = cs.subset(np.arange(len(cs)))
    big.measured[:] *= 1.8
    from viscal.calibrate.gates import GateError
    try:
        res, warnings = calibrate_checked(nominal, big, "custom", sel)
    except GateError as exc:  # refused: then for the cause the data show
        assert exc.gate == "scale" and "not the size its file declares" in str(exc)
        assert "feet" not in str(exc) and "units" not in str(exc)
        res, warnings = calibrate_checked(nominal, big, "custom", sel, force=True)
        assert [w.gate for w in warnings] == ["scale"]
    assert not [w for w in warnings if w.gate in ("units", "columns")]
    b = res.board_scale
    assert b["warning"] and abs(b["scale"] - 1.8) < 3 * b["sigma"] + 0.01, b


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_pairs_consensus_survives_flipped_views(setup):
    """15 of 120 views with the target's orientation turned half a turn (a flipped
    single-marker PnP): the PAIRS consensus drops their pairs and stays within 1 mm / 0.1
    deg of the truth's camera mount, where OpenCV's all-pairs methods are pulled off."""
    from scipy.spatial.transform import Rotation

    from viscal.calibrate import closedform
    from viscal.calibrate.mounts import difference, segment
    s = SETUPS[setup]
    nominal = panda(setup)
    truth, _, cs = scenario(nominal, "camera", s["camera_joint"], s["target_joint"], n=120,
                            seed=5, noise=(0.0005, 0.05 * DEG))
    rot = Rotation.from_rotvec(cs.rotations())
    bad = np.random.default_rng(2).choice(len(cs), 15, replace=False)
    flip = Rotation.from_rotvec([np.pi, 0, 0])
    rv = rot.as_rotvec()
    rv[bad] = (rot[bad] * flip).as_rotvec()
    cf = closedform.estimate(nominal, cs.joints, cs.measured, rv)
    est = {e.method: e for e in cf.estimates}
    want = segment(truth, "camera", cf.starts[0])
    t, r = difference(est["PAIRS"].camera, want)
    assert t < 1e-3 and r < np.radians(0.1), (t, np.degrees(r))
    worst = min(difference(est[m].camera, want)[1] for m in closedform.HAND_EYE if m in est)
    assert worst > 5 * r


def test_report_shows_weighting_and_floor(eye_in_hand, tmp_path):
    from viscal.report.html import write_report
    nominal, _, cs, sel = eye_in_hand
    res = calibrate_set(nominal, cs, "custom", sel)
    page = write_report(res, cs, tmp_path / "rep")
    text = Path(page).read_text() if Path(page).is_file() else (tmp_path / "rep" / "index.html").read_text()
    assert "Weighting and noise floor" in text and "noise floor" in text and "Board scale" in text
