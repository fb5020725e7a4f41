"""The corner sidecar (viscal.corners), the corner residual's analytic Jacobians, and the
corner fit on simulated Panda board sets: rendered images through the CLI, and projected
corners with per-view joint errors (where the nuisance poses must matter)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from viscal.calibrate.residuals.corners import CornerResidual, so3_exp
from viscal.corners import CornerWriter, read_corners, set_corners, write_corners
from viscal.errors import DataError
from viscal.vision.camera import PinholeCamera

VISCAL = str(Path(sys.executable).with_name("viscal"))
CAM = PinholeCamera(640, 480, 500.0, 505.0, 319.5, 239.5, (-0.1, 0.05, 0.001, -0.002, 0.01))


# ---------------------------------------------------------------- the sidecar
def _write(path, camera=CAM):
    with CornerWriter(path, camera) as w:
        w.append(0, [1, 2, 3, 4], np.arange(8.0).reshape(4, 2) + 100,
                 [[0, 0, 0], [0.04, 0, 0], [0, 0.04, 0], [0.04, 0.04, 0]])
        w.append(2, [5, 6, 7, 8], np.arange(8.0).reshape(4, 2) + 200,
                 [[0, 0, 0], [0.04, 0, 0], [0, 0.04, 0], [0.04, 0.04, 0]])


def test_sidecar_round_trip_and_resume(tmp_path):
    p = tmp_path / "s.corners.csv"
    _write(p)
    c = read_corners(p)
    assert c.camera == CAM and c.distorted and list(c.sample) == [0] * 4 + [2] * 4
    assert np.allclose(c.uv[5], [202, 203]) and c.board[7, 1] == 0.04
    with open(p, "a") as fh:  # a killed writer's partial line
        fh.write("3,1,4.5")
    with pytest.raises(DataError, match="truncated"):
        read_corners(p)
    with CornerWriter(p, CAM, resume=True) as w:
        assert len(w) == 3
        w.append(3, [1, 2, 3, 4], np.ones((4, 2)), np.zeros((4, 3)))
    assert read_corners(p).sample.max() == 3
    view, sub = read_corners(p).select(np.array([2, 0]))
    assert list(view) == [0] * 4 + [1] * 4 and list(sub.sample) == [2] * 4 + [0] * 4


def test_sidecar_errors_name_file_line_field(tmp_path):
    p = tmp_path / "s.corners.csv"
    _write(p)
    lines = p.read_text().splitlines()
    bad = lines[:-1] + ["2,8,nan,1,0,0,0"]
    p.write_text("\n".join(bad) + "\n")
    with pytest.raises(DataError) as e:
        read_corners(p)
    assert e.value.line == len(bad) and e.value.column == "u"
    p.write_text("\n".join(lines[:-1] + ["2,8,1,1,0,0"]) + "\n")
    with pytest.raises(DataError) as e:
        read_corners(p)
    assert e.value.line == len(lines) and "truncated" in str(e.value)
    p.write_text("\n".join(lines[:-1] + ["2,8,1,1,34,0,0"]) + "\n")
    with pytest.raises(DataError, match="millimetres") as e:
        read_corners(p)
    assert e.value.column == "bx"
    p.write_text("\n".join(x for x in lines if not x.startswith("# fx")) + "\n")
    with pytest.raises(DataError, match="'fx'"):
        read_corners(p)
    with pytest.raises(DataError, match="missing"):
        read_corners(tmp_path / "none.csv")
    write_corners(p, CAM, [])
    c = read_corners(p)
    with pytest.raises(DataError, match="no distortion") as e:
        c.check_camera(PinholeCamera(640, 480, 500, 500, 320, 240), "cam.yaml")
    assert e.value.path == "cam.yaml" and e.value.column == "distortion"


def test_set_corners_refuses_a_truncated_or_missing_sidecar(tmp_path):
    from viscal.dataset import read_set, write_set, CalibrationSet

    cs = CalibrationSet.from_arrays(["j"], np.zeros((3, 1)), np.tile([0, 0, 0.5], (3, 1)),
                                    valid=[True, False, True],
                                    reason=["", "no board", ""],
                                    meta={"robot": "r", "corners": "s.corners.csv"})
    write_set(tmp_path / "s.csv", cs)
    cs = read_set(tmp_path / "s.csv", ["j"])
    with pytest.raises(DataError, match="missing") as e:
        set_corners(cs)
    assert e.value.column == "corners" and e.value.line is not None
    with CornerWriter(tmp_path / "s.corners.csv", CAM) as w:
        w.append(0, [1, 2, 3, 4], np.ones((4, 2)), np.zeros((4, 3)))
    with pytest.raises(DataError, match="sample 2 is valid .* truncated") as e:
        set_corners(cs)
    assert e.value.path.endswith("s.corners.csv") and e.value.column == "sample"


# ---------------------------------------------------------------- the Jacobians
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1), big=st.booleans())
def test_corner_jacobians_match_central_differences(seed, big):
    rng = np.random.default_rng(seed)
    n, m, f = 3, 15, 2
    view = rng.integers(0, n, m)
    board = np.c_[rng.uniform(-0.1, 0.1, (m, 2)), np.zeros(m)]
    rot = so3_exp(rng.normal(0, 0.3, (n, 3)))
    pos = np.c_[rng.normal(0, 0.05, (n, 2)), rng.uniform(0.5, 0.9, n)]
    nu = rng.normal(0, 0.3 if big else 0.01, (n, 6)) * [0.1, 0.1, 0.1, 1, 1, 1]
    intr = np.array([600, 610, 320, 240, -0.1, 0.05, 0.001, -0.002, 0.01])
    drot, dpos = rng.normal(size=(n, 3, f)), rng.normal(size=(n, 3, f)) * 0.01
    res = CornerResidual(view, board, np.zeros((m, 2)))

    def r(x, nu, intr):
        R = so3_exp(np.einsum("nif,f->ni", drot, x)) @ rot
        return res.evaluate(R, pos + np.einsum("nif,f->ni", dpos, x), intr, nu)[0]

    _, jac = res.evaluate(rot, pos, intr, nu, drot, dpos, jacobian=True)
    h = 1e-6
    for k in range(f):
        e = np.zeros(f)
        e[k] = h
        num = (r(e, nu, intr) - r(-e, nu, intr)) / (2 * h)
        assert np.allclose(num, jac["model"][:, :, k], atol=1e-5 * (1 + abs(num).max()))
    for k in range(6):
        d = np.zeros((n, 6))
        d[:, k] = h
        num = (r(np.zeros(f), nu + d, intr) - r(np.zeros(f), nu - d, intr)) / (2 * h)
        assert np.allclose(num, jac["nuisance"][:, :, k], atol=1e-5 * (1 + abs(num).max()))
    for k in range(9):
        d = np.zeros(9)
        d[k] = h * max(1.0, abs(intr[k]))
        num = (r(np.zeros(f), nu, intr + d) - r(np.zeros(f), nu, intr - d)) / (2 * d[k])
        assert np.allclose(num, jac["intrinsics"][:, :, k], atol=1e-5 * (1 + abs(num).max()))
    # the residual is the camera model's own projection
    cam = PinholeCamera(640, 480, *intr[:4], tuple(intr[4:]))
    pts = np.einsum("mij,mj->mi", so3_exp(nu[:, 3:])[view] @ rot[view], board) + \
        (pos + nu[:, :3])[view]
    assert np.allclose(res.evaluate(rot, pos, intr, nu)[0], cam.project(pts))


# ---------------------------------------------------------------- the fit on simulated sets
def _panda(setup="eye-in-hand"):
    from viscal.demo_board import SETUPS, panda_urdf
    from viscal.robots.urdf import model_from_urdf

    return model_from_urdf(panda_urdf(SETUPS[setup][0]), "camera_optical_frame", "board_link",
                           target_pose=True, setup=setup, camera_joint="camera_joint",
                           target_joint="board_joint", name=f"panda-{setup}")


def _mount_error(a, b, q):
    """Largest difference (m, rad) between the board poses models ``a`` and ``b`` predict
    in the camera at configurations ``q``: what the calibrated mounts are for."""
    from scipy.spatial.transform import Rotation

    pa, pb = a.predict(q, orientation=True), b.predict(q, orientation=True)
    dr = Rotation.from_matrix(pa.rotations @ np.swapaxes(pb.rotations, 1, 2)).magnitude()
    return float(np.linalg.norm(pa.points - pb.points, axis=1).max()), float(dr.max())


def test_rendered_board_set_calibrates_on_corners_through_the_cli(tmp_path):
    """Rendered ChArUco views of a Panda eye-in-hand scene: ingest-images writes the set
    and its sidecar; calibrate --residual corners recovers the camera mount."""
    import cv2

    from viscal.demo_board import BOARD
    from viscal.robots import load_model, save_model
    from viscal.sim.board import BoardRenderer
    from viscal.sim.handeye import DEG, scenario
    from viscal.sim.truth import View
    from viscal.vision.camera import save_camera
    from viscal.vision.targets import board_from_dict
    import yaml

    nominal = _panda()
    view = View(z_min=0.35, z_max=0.9, half_fov_x=20 * DEG, half_fov_y=15 * DEG,
                front_min=-math.inf)
    truth, _, sim = scenario(nominal, "camera+offsets", "camera_joint", "board_joint", n=16,
                             seed=3, view=view)
    pred = truth.predict(sim.joints, orientation=True)
    cam = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5, (-0.05, 0.02, 0.0, 0.0, 0.0))
    board = board_from_dict(BOARD)
    renderer = BoardRenderer(board, cam, supersample=2)
    rng = np.random.default_rng(5)
    rows = ["image," + ",".join(nominal.joint_names)]
    for k, q in enumerate(sim.joints):
        cv2.imwrite(str(tmp_path / f"v{k}.png"), renderer.render(pred.points[k], pred.rotations[k], rng))
        rows.append(f"v{k}.png," + ",".join(f"{v:.12g}" for v in q))
    (tmp_path / "joints.csv").write_text("\n".join(rows) + "\n")
    save_model(nominal, tmp_path / "model.yaml")
    save_camera(tmp_path / "cam.yaml", cam)
    (tmp_path / "board.yaml").write_text(yaml.safe_dump(BOARD))
    run = lambda *a: subprocess.run([VISCAL, *map(str, a)], capture_output=True, text=True)  # noqa: E731
    r = run("ingest-images", tmp_path / "joints.csv", "--robot", tmp_path / "model.yaml",
            "--board", tmp_path / "board.yaml", "--camera", tmp_path / "cam.yaml",
            "-o", tmp_path / "views.csv")
    assert r.returncode == 0, r.stderr
    side = read_corners(tmp_path / "views.corners.csv")
    assert side.distorted and side.camera == cam and len(side) > 16 * 10
    base = ["calibrate", tmp_path / "views.csv", "--robot", tmp_path / "model.yaml",
            "--mode", "custom", "--free", "offsets,camera", "--no-record", "--json"]
    r = run(*base, "--residual", "corners", "-o", tmp_path / "cal.yaml")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["residual"]["used"] == "corners"
    assert out["residual"]["noise"]["corner_px"] < 0.5
    dt, dr = _mount_error(load_model(tmp_path / "cal.yaml"), truth, sim.joints)
    assert dt < 0.002 and dr < math.radians(0.1), (dt, math.degrees(dr))
    # the default, auto: both fits cross-validated on the same folds, the choice printed
    r = run(*base[:-1])
    assert r.returncode == 0, r.stderr
    assert "Residual: " in r.stdout and "auto: the corner fit's held-out pose errors" in r.stdout
    full = json.loads(run(*base).stdout)
    auto = full["residual"]
    from viscal.dataset import read_set
    n_views = int(sum(np.asarray(read_set(tmp_path / "views.csv").valid)))
    # a small set (<= 20 views): leave-one-out over its inlier views
    assert auto["used"] in ("pose", "corners")
    assert auto["folds"] == n_views - len(full["rejected"])
    assert set(auto["heldout"]) == {"pose", "corners"}
    # --free intrinsics: their priors from the camera file's sigma mapping, the verdict printed
    text = (tmp_path / "cam.yaml").read_text() + "sigma: {fx: 0.2, fy: 0.2}\n"
    (tmp_path / "cam_sigma.yaml").write_text(text)
    r = run(*base[:-1], "--free", "offsets,camera,intrinsics", "--camera",
            tmp_path / "cam_sigma.yaml", "--json")
    assert r.returncode == 0, r.stderr
    intr = json.loads(r.stdout)["residual"]["intrinsics"]
    assert intr["names"] == ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]
    assert intr["sigmas"][0] < 0.2 and intr["sigmas"][2] > 0.2  # fx's prior given, cx's default
    assert isinstance(intr["freeing_helps"], bool)
    (tmp_path / "cam_bad.yaml").write_text(text.replace("fx: 0.2", "fz: 0.2"))
    r = run(*base, "--free", "offsets,camera,intrinsics", "--camera", tmp_path / "cam_bad.yaml")
    assert r.returncode == 2 and "cam_bad.yaml" in r.stderr and "'sigma'" in r.stderr
    # a camera without distortion for raw pixels of a distorted lens: exit 2, one line
    save_camera(tmp_path / "flat.yaml", PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5))
    r = run(*base, "--residual", "corners", "--camera", tmp_path / "flat.yaml")
    assert r.returncode == 2 and "flat.yaml" in r.stderr and "distortion" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    # the sidecar cut short: exit 2 naming it, its line and field
    text = (tmp_path / "views.corners.csv").read_text().splitlines()
    (tmp_path / "views.corners.csv").write_text("\n".join(text[:len(text) // 2]) + "\n")
    r = run(*base, "--residual", "corners")
    assert r.returncode == 2 and "views.corners.csv" in r.stderr and "'sample'" in r.stderr
    (tmp_path / "views.corners.csv").unlink()
    r = run(*base)
    assert r.returncode == 2 and "views.csv" in r.stderr and "'corners'" in r.stderr


def _projected_set(seed, joint_sigma, n=24, px=0.3, offsets=0.0):
    """A Panda eye-in-hand set whose corners are the true board corners projected through
    a distorted camera (px noise ``px``), measured at joints that differ from the reported
    ones by ``joint_sigma`` rad per joint and view (the robot's per-view error); the 6-D
    poses are the PnP solutions of those corners."""
    from viscal.demo_board import BOARD
    from viscal.sim.handeye import DEG, scenario
    from viscal.sim.truth import View
    from viscal.vision.targets import board_from_dict
    from viscal.vision.targets.pnp import solve_pose

    nominal = _panda()
    view = View(z_min=0.35, z_max=0.9, half_fov_x=20 * DEG, half_fov_y=15 * DEG,
                front_min=-math.inf)
    truth, _, sim = scenario(nominal, "camera+offsets+target", "camera_joint", "board_joint",
                             n=n, seed=seed, view=view, offsets=offsets)
    rng = np.random.default_rng([seed, 77])
    q_rep = sim.joints
    q_true = q_rep + rng.normal(0, joint_sigma, q_rep.shape)
    pred = truth.predict(q_true, orientation=True)
    board = board_from_dict(BOARD)
    from viscal.vision.targets.charuco import opencv_board
    obj = np.asarray(opencv_board(board).getChessboardCorners(), float)
    cam = CAM
    views, uvs, objs, poses = [], [], [], []
    for k in range(n):
        pts = pred.rotations[k] @ obj.T + pred.points[k][:, None]
        uv = cam.project(pts.T) + rng.normal(0, px, (len(obj), 2))
        sol = solve_pose(obj, uv, cam, px)
        views.append(np.full(len(obj), k))
        uvs.append(uv)
        objs.append(obj)
        poses.append(np.r_[sol["position"], sol["rotvec"]])
    return (nominal, truth, q_rep, np.array(poses), CornerResidual(np.concatenate(views),
            np.concatenate(objs), np.concatenate(uvs)))


def _fits(seed, joint_sigma):
    from scipy.spatial.transform import Rotation

    from viscal.calibrate.cornerfit import fit_corners
    from viscal.calibrate.cornerset import _layout, pose_floor
    from viscal.calibrate.engine import Options, calibrate
    from viscal.calibrate.selection import select

    nominal, truth, q, poses, res = _projected_set(seed, joint_sigma)
    sel = select(nominal, "custom", ["camera", "target"])
    opts = Options(folds=0)
    pr = calibrate(nominal, q, poses[:, :3], "custom", sel, opts, rotations=poses[:, 3:])
    model, lay, x = _layout(pr, sel, opts)
    rot = Rotation.from_rotvec(poses[:, 3:]).as_matrix()
    floor = pose_floor(model, pr.model.values, q, rot, poses[:, :3])  # as corner_stage does
    with_nuis = fit_corners(model, lay, x, q, res, CAM, sigma_n=floor)
    exact = fit_corners(model, lay, x, q, res, CAM, sigma_n=(1e-7, 1e-8))
    errs = {}
    for name, f in (("nuisance", with_nuis), ("exact", exact)):
        errs[name] = _mount_error(model.with_values(lay.params(f.x, 0)), truth, q)
    errs["pose"] = _mount_error(pr.model, truth, q)
    return errs, with_nuis, exact


def test_corner_fit_recovers_the_mounts_without_robot_error():
    errs, fit, exact = _fits(seed=1, joint_sigma=0.0)
    # measured: nuisance 0.38 mm / 0.085 deg, exact 0.19 mm / 0.061 deg, pose fit 0.75 / 0.17
    assert errs["nuisance"][0] < 6e-4 and errs["nuisance"][1] < math.radians(0.12), errs
    assert errs["exact"][0] < 3e-4 and errs["exact"][1] < math.radians(0.1), errs
    assert errs["nuisance"][0] < errs["pose"][0]
    for f in (fit, exact):
        assert 0.25 < f.sigma_px < 0.35  # the corner noise it was given: 0.3 px


def test_nuisance_poses_matter_with_robot_joint_errors():
    """Joint errors of 0.3 deg per joint and view: taken as exact, the robot's error that
    every corner of a view shares is read as pixel noise (the corner sigma several px, the
    posterior overconfident by that much); with the nuisance poses the fit finds the true
    0.3 px and a robot error of millimetres, and its mounts are as good as the pose fit's."""
    for seed in (1, 2):
        errs, fit, exact = _fits(seed=seed, joint_sigma=math.radians(0.3))
        assert 0.25 < fit.sigma_px < 0.35 and exact.sigma_px > 3.0, (fit.sigma_px, exact.sigma_px)
        assert 1e-3 < fit.sigma_t < 2e-2
        assert errs["nuisance"][0] < 1.2 * errs["pose"][0], errs
        assert errs["nuisance"][1] < 1.2 * errs["pose"][1], errs


def test_schur_elimination_agrees_with_the_dense_solve():
    """The nuisance poses eliminated per view (Schur) give the dense LM's solution and its
    posterior: the same covariance as inverting the whole J^T J."""
    from scipy.spatial.transform import Rotation

    from viscal.calibrate.cornerfit import CornerProblem, fit_corners, intrinsic_sigmas, \
        intrinsics_vector
    from viscal.calibrate.cornerset import _layout, pose_floor
    from viscal.calibrate.engine import Options, calibrate
    from viscal.calibrate.selection import select

    nominal, truth, q, poses, res = _projected_set(5, math.radians(0.1), n=10)
    sel = select(nominal, "custom", ["camera", "target"])
    opts = Options(folds=0)
    pr = calibrate(nominal, q, poses[:, :3], "custom", sel, opts, rotations=poses[:, 3:])
    model, lay, x = _layout(pr, sel, opts)
    floor = pose_floor(model, pr.model.values, q, Rotation.from_rotvec(poses[:, 3:]).as_matrix(),
                       poses[:, :3])
    fits = {s: fit_corners(model, lay, x, q, res, CAM, sigma_n=floor, solver=s, free_intr=True)
            for s in ("schur", "dense")}
    a, b = fits["schur"], fits["dense"]
    assert np.allclose(a.x, b.x, atol=1e-7) and np.allclose(a.nuisance, b.nuisance, atol=1e-8)
    assert abs(a.sigma_px / b.sigma_px - 1) < 1e-6
    prob = CornerProblem(model, lay, q, res, intrinsics_vector(CAM), intrinsic_sigmas(CAM),
                         a.intr_free, a.sigma_px, np.repeat([a.sigma_t, a.sigma_r], 3))
    z = prob.start(a.x, a.nuisance, a.intr)
    j = prob.evaluate(z)[1].toarray()
    full = np.linalg.inv(j.T @ j)
    cov, var, _ = prob.posterior(z)
    g = prob.nf + prob.ni
    assert np.allclose(cov, full[:g, :g], rtol=1e-6, atol=1e-14)
    assert np.allclose(var, np.diag(full)[g:].reshape(-1, 6), rtol=1e-6, atol=1e-16)


def test_joint_offsets_matter_on_corners_with_systematic_joint_errors():
    """Every joint offset wrong by up to 0.5 deg and 0.1 deg of noise per joint and view:
    the corner fit with the offsets free predicts the board at new configurations several
    times better than with the mounts alone."""
    from scipy.spatial.transform import Rotation

    from viscal.calibrate.cornerfit import fit_corners
    from viscal.calibrate.cornerset import _layout, pose_floor
    from viscal.calibrate.engine import Options, calibrate
    from viscal.calibrate.selection import select

    nominal, truth, q, poses, res = _projected_set(6, math.radians(0.1), n=30,
                                                   offsets=math.radians(0.5))
    q_new = _projected_set(7, 0.0, n=20, offsets=math.radians(0.5))[2]  # other configurations
    errs = {}
    for free in (["camera", "target"], ["offsets", "camera", "target"]):
        sel = select(nominal, "custom", free)
        opts = Options(folds=0)
        pr = calibrate(nominal, q, poses[:, :3], "custom", sel, opts, rotations=poses[:, 3:])
        model, lay, x = _layout(pr, sel, opts)
        floor = pose_floor(model, pr.model.values, q, Rotation.from_rotvec(poses[:, 3:]).as_matrix(),
                           poses[:, :3])
        f = fit_corners(model, lay, x, q, res, CAM, sigma_n=floor)
        errs[len(free)] = _mount_error(model.with_values(lay.params(f.x, 0)), truth, q_new)
    # measured: 2.1 mm / 0.20 deg with the offsets, 11.5 mm / 1.06 deg without
    assert errs[3][0] < 0.5 * errs[2][0] and errs[3][1] < 0.5 * errs[2][1], errs
