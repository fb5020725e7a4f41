"""``viscal demo --target board``: hand-eye calibration of an arm from a catalogue with a
ChArUco board, eye-in-hand and eye-to-hand, from rendered images to a calibrated URDF.

The robot is Franka's Panda (its URDF from pybullet's data, Apache-2.0, with a camera and a
board added: ``viscal/data/panda/README.md``). For each setup the simulated truth has the
camera mount wrong by 8 mm / 1.5 deg and every joint offset uniform in +-0.5 deg; at 40
configurations where the true camera sees the board, the board is rendered as the true
camera sees it (:mod:`viscal.sim.board`: blur, lighting, noise), detected
(:mod:`viscal.vision.targets`), its pose found by PnP with its covariance, written as a set
of 6-D samples, and calibrated with ``--free offsets,camera`` -- the same words in both
setups. Printed: the detections, the calibrated camera mount against the truth beside
OpenCV's best closed-form AX = XB answer, the mount as a transform to paste into a launch
file, and which URDF joints the calibrated URDF changes (the links the data never saw
must not move).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from viscal.sim.panda import BOARD, SETUPS, panda_urdf  # noqa: F401  (the scenario; public here too)


def _frame_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Largest position (m) and rotation (rad) difference of poses (N, 4, 4)."""
    dpos = np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1)
    rel = np.swapaxes(a[:, :3, :3], 1, 2) @ b[:, :3, :3]
    ang = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    return float(dpos.max()), float(ang.max())


def one(setup: str, seed: int, out: Path, n: int = 40) -> dict:
    import cv2

    from viscal.calibrate.closedform import cross_check, estimate
    from viscal.calibrate.mounts import difference, segment
    from viscal.calibrate.engine import calibrate_set
    from viscal.calibrate.mounts import mount_lines, mounts
    from viscal.calibrate.selection import select
    from viscal.capture.boards import detect_images
    from viscal.dataset import read_set
    from viscal.robots import save_model
    from viscal.robots.urdf import export_urdf, link_poses, model_from_urdf
    from viscal.sim.board import BoardRenderer
    from viscal.sim.handeye import DEG, scenario
    from viscal.sim.truth import View
    from viscal.vision.camera import PinholeCamera
    from viscal.vision.targets import board_from_dict

    urdf_name, (w, h, f), (near, far) = SETUPS[setup]
    urdf = panda_urdf(urdf_name)
    camera = PinholeCamera(w, h, f, f, (w - 1) / 2, (h - 1) / 2)
    nominal = model_from_urdf(urdf, "camera_optical_frame", "board_link", target_pose=True,
                              setup=setup, camera_joint="camera_joint",
                              target_joint="board_joint", name=f"panda-{setup}")
    view = View(z_min=near, z_max=far, half_fov_x=20 * DEG, half_fov_y=15 * DEG,
                front_min=-math.inf)
    truth, _, sim = scenario(nominal, "camera+offsets", "camera_joint", "board_joint", n=n,
                             seed=seed, view=view)
    pred = truth.predict(sim.joints, orientation=True)
    board = board_from_dict(BOARD)
    renderer = BoardRenderer(board, camera, supersample=2)
    rng = np.random.default_rng([seed, 9])
    folder = out / setup
    folder.mkdir(parents=True, exist_ok=True)
    rows = ["image," + ",".join(nominal.joint_names)]
    for k, q in enumerate(sim.joints):
        cv2.imwrite(str(folder / f"view{k:02d}.png"), renderer.render(pred.points[k], pred.rotations[k], rng))
        rows.append(f"view{k:02d}.png," + ",".join(f"{v:.12g}" for v in q))
    (folder / "joints.csv").write_text("\n".join(rows) + "\n")
    save_model(nominal, folder / "model.yaml")
    set_path = folder / "views.csv"
    if set_path.exists():
        set_path.unlink()
    poses = detect_images(folder / "joints.csv", nominal, board, camera, out=str(set_path))
    cs = read_set(set_path, nominal.joint_names)
    sel = select(nominal, "custom", ["offsets", "camera"])
    res = calibrate_set(nominal, cs, "custom", sel)
    save_model(res.model, folder / "calibrated.yaml")
    v = np.flatnonzero(cs.valid)
    cf = estimate(nominal, cs.joint_matrix(nominal.joint_names)[v], cs.measured[v],
                  cs.rotations()[v])
    # the calibrated and the true URDF, compared link by link at random configurations
    with tempfile.TemporaryDirectory() as tmp:
        cal_urdf, true_urdf = folder / "calibrated.urdf", Path(tmp) / "truth.urdf"
        edited = export_urdf(res.model, urdf, cal_urdf)
        export_urdf(truth, urdf, true_urdf)
        lim = nominal.joint_limits
        qs = np.random.default_rng([seed, 0x7C9]).uniform(lim[:, 0], lim[:, 1], (20, len(lim)))
        joints = dict(zip(nominal.joint_names, qs.T))
        # what reaching for what the camera sees needs: the tool centre point (which no view
        # sees) in the camera's frame; and the camera in the base frame, which in eye-to-hand
        # also holds the first joint's offset (the data cannot tell them apart)
        links = ["panda_grasptarget", "camera_optical_frame"]
        pc, pt = link_poses(cal_urdf, joints, links), link_poses(true_urdf, joints, links)
        rel = lambda p: np.linalg.inv(p["camera_optical_frame"]) @ p["panda_grasptarget"]  # noqa: E731
        errs = {("panda_grasptarget", "camera_optical_frame"): _frame_error(rel(pc), rel(pt)),
                ("camera_optical_frame", "base"): _frame_error(pc["camera_optical_frame"],
                                                               pt["camera_optical_frame"])}
    mount = mounts(res.model, nominal).get("camera")
    lines = [f"--- {setup}: {len(v)} of {len(poses)} views detected; calibrated --free "
             f"offsets,camera ({res.n_free} parameters, {len(res.rejected)} views rejected) ---"]
    for (link, root), (dp, da) in errs.items():
        lines.append(f"  {link + ' in ' + root:<42} vs truth: {dp * 1000:.2f} mm, "
                     f"{math.degrees(da):.3f} deg (max over 20 random configurations)")
    if setup == "eye-to-hand":
        lines.append("  (the camera in the base frame holds the first joint's offset, which no "
                     "eye-to-hand data separate from the mount)")
    if cf is not None:
        start = cf.starts[0]
        cal_t, cal_r = difference(segment(res.model, "camera", start), segment(truth, "camera", start))
        cf_t, cf_r = difference(cf.best.camera, segment(truth, "camera", start))
        far = cross_check(cf, res.model)["from_calibrated"]["camera"]
        lines.append(f"  camera mount vs truth: viscal {cal_t * 1000:.2f} mm, {math.degrees(cal_r):.3f} "
                     f"deg; OpenCV's best closed form ({cf.best.method}) {cf_t * 1000:.2f} mm, "
                     f"{math.degrees(cf_r):.3f} deg (viscal is {far['translation'] * 1000:.2f} mm, "
                     f"{math.degrees(far['rotation']):.3f} deg from it)")
    if mount is not None:
        lines += ["  " + ln for ln in mount_lines({"camera": mount})]
    lines.append(f"  calibrated URDF: {len(edited)} joints edited ({', '.join(edited)}); "
                 "the tool centre point, which no view sees, is where the truth has it "
                 f"-> {cal_urdf}")
    print("\n".join(lines))
    return {"setup": setup, "detected": int(len(v)), "views": len(poses),
            "tcp_in_camera_m_rad": errs[("panda_grasptarget", "camera_optical_frame")],
            "camera_in_base_m_rad": errs[("camera_optical_frame", "base")], "edited": edited}


def run(out: Path, seed: int = 0) -> list[dict]:
    print("viscal demo --target board: Franka Panda, a 5 x 7 ChArUco board (40 mm squares), "
          "rendered views\n(camera mount 8 mm / 1.5 deg off, joint offsets +-0.5 deg)\n")
    return [one(s, seed, out) for s in SETUPS]
