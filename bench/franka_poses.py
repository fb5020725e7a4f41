"""Issue 24's Franka acceptance: the pose-only path and the joint path give one camera mount.

    PYTHONPATH=src python bench/franka_poses.py DATA_DIR [--work DIR]

``DATA_DIR`` is the public franka-handeye data set (not in this repository):
``data/captured-data/pose_*/data.json`` each with ``joint_pose`` (7 joint angles, rad),
``O_T_EE`` (16 numbers: the end-effector pose in the base; stored *row-major* by its
capture script -- the last four numbers are 0 0 0 1 -- although libfranka's own array is
column-major), ``T_cam_target_rvec/tvec`` (the board's PnP pose in the camera, OpenCV).
The measurements are those PnP poses; the script runs the documented CLI twice:

* pose-only: ``model from-poses --setup eye-in-hand --flange-frame panda_EE
  --base-frame panda_link0``, ``import-csv`` of a table with ``flange.m00 .. m33`` (the
  4x4 row-major, read as ``matrix``), ``calibrate --mode custom --free camera,target``;
* joints: ``src/viscal/data/panda/panda.urdf`` with a camera link added on
  ``panda_hand`` (``camera_joint``, nominal origin 0.1034 m along z, the EE frame, so
  both models' priors -- 10 cm / 10 deg around the nominal mount -- are centred on the
  same transform; at the identity the two MAP estimates differ by the priors' pull,
  0.07 mm / 0.011 deg on these 12 views) and a board link on
  ``panda_link0`` (``board_joint``), ``model from-urdf --setup eye-in-hand
  --target-pose``, ``import-csv`` of the joint angles, the same calibration (mounts only).

Franka's EE frame is ``panda_hand`` moved 0.1034 m along its z, so the joint path's
camera mount (in ``panda_hand``) must equal ``Tz(0.1034)`` times the pose-only one (in
the EE frame), and both board mounts (in ``panda_link0``) must agree; the same holds for
the held-out errors of a ``--holdout 0.25`` split with the same seed. It prints the
differences (mm, deg) and the FK check of ``O_T_EE`` against the URDF.
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
PANDA = ROOT / "src" / "viscal" / "data" / "panda" / "panda.urdf"
EE_OFFSET = 0.1034  # m along panda_hand's z (Franka Hand's F_T_EE, without its -45 deg)
ADDED = """  <!-- added by bench/franka_poses.py: a camera on the hand, a board on the base -->
  <link name="camera_optical_frame"/>
  <joint name="camera_joint" type="fixed">
    <parent link="panda_hand"/>
    <child link="camera_optical_frame"/>
    <origin xyz="0 0 0.1034" rpy="0 0 0"/>
  </joint>
  <link name="board_link"/>
  <joint name="board_joint" type="fixed">
    <parent link="panda_link0"/>
    <child link="board_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
"""


def viscal(*args) -> str:
    exe = Path(sys.executable).with_name("viscal")
    r = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    if r.returncode != 0:
        raise SystemExit(f"viscal {' '.join(map(str, args))} failed:\n{r.stderr}")
    return r.stdout


def read(data_dir: Path) -> list[dict]:
    out = []
    for f in sorted(glob.glob(str(data_dir / "data" / "captured-data" / "pose_*" / "data.json"))):
        d = json.loads(Path(f).read_text())
        if not d.get("charuco_detected", True):
            continue
        out.append(d)
    if not out:
        raise SystemExit(f"no pose_*/data.json under {data_dir / 'data' / 'captured-data'}")
    return out


def mount_matrix(m: dict) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Rotation.from_quat(m["quaternion"]).as_matrix()
    t[:3, 3] = m["xyz"]
    return t


def diff(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    return (float(np.linalg.norm(a[:3, 3] - b[:3, 3]) * 1000),
            math.degrees(Rotation.from_matrix(a[:3, :3].T @ b[:3, :3]).magnitude()))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("--work", type=Path, help="folder for the files (default: a temporary one)")
    args = ap.parse_args()
    rows = read(args.data)
    work = args.work or Path(tempfile.mkdtemp(prefix="franka-poses-"))
    work.mkdir(parents=True, exist_ok=True)
    o_t_ee = np.array([r["O_T_EE"] for r in rows], dtype=float)
    last = np.abs(o_t_ee[:, 12:] - [0, 0, 0, 1]).max()
    print(f"{len(rows)} views; O_T_EE's last four numbers differ from 0 0 0 1 by {last:.1e}: "
          "stored row-major")
    meas = [[*np.ravel(r["T_cam_target_tvec"]), *np.ravel(r["T_cam_target_rvec"])] for r in rows]
    joints = [f"panda_joint{k}" for k in range(1, 8)]
    flange = [f"flange.m{i}{j}" for i in range(4) for j in range(4)]
    with open(work / "poses.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*flange, "x", "y", "z", "rx", "ry", "rz"])
        w.writerows([[*m16, *y] for m16, y in zip(o_t_ee.tolist(), meas)])
    with open(work / "joints.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*joints, "x", "y", "z", "rx", "ry", "rz"])
        w.writerows([[*r["joint_pose"], *y] for r, y in zip(rows, meas)])
    urdf = PANDA.read_text()
    (work / "panda_camera.urdf").write_text(urdf[:urdf.rindex("</robot>")] + ADDED)

    # the FK check: O_T_EE against the URDF's panda_hand moved along its z
    sys.path.insert(0, str(ROOT / "src"))
    from viscal.robots.urdf import link_poses
    q = np.array([r["joint_pose"] for r in rows])
    hand = link_poses(PANDA, {j: q[:, k] for k, j in enumerate(joints)}, ["panda_hand"],
                      "panda_link0")["panda_hand"]
    ee = hand.copy()
    ee[:, :3, 3] += EE_OFFSET * hand[:, :3, 2]
    fk = max(diff(a, b) for a, b in zip(ee, o_t_ee.reshape(-1, 4, 4)))
    print(f"URDF panda_hand + {EE_OFFSET} m z vs O_T_EE, worst view: {fk[0]:.4f} mm, "
          f"{fk[1]:.5f} deg")

    viscal("model", "from-poses", "--setup", "eye-in-hand", "--flange-frame", "panda_EE",
           "--base-frame", "panda_link0", "--camera-frame", "camera_optical_frame",
           "--target-frame", "board_link", "-o", work / "poses.yaml")
    print(viscal("import-csv", work / "poses.csv", "--robot", work / "poses.yaml",
                 "-o", work / "poses-set.csv").strip())
    viscal("model", "from-urdf", work / "panda_camera.urdf", "--camera-link",
           "camera_optical_frame", "--target-link", "board_link", "--setup", "eye-in-hand",
           "--target-pose", "-o", work / "joints.yaml")
    print(viscal("import-csv", work / "joints.csv", "--robot", work / "joints.yaml",
                 "-o", work / "joints-set.csv").strip())
    out = {}
    for path in ("poses", "joints"):
        common = [work / f"{path}-set.csv", "--robot", work / f"{path}.yaml", "--mode", "custom",
                  "--free", "camera,target", "--no-record", "--json"]
        out[path] = json.loads(viscal("calibrate", *common, "--tf-yaml", work / f"{path}-tf.yaml",
                                      "-o", work / f"{path}-cal.yaml"))
        out[path + "-holdout"] = json.loads(viscal("calibrate", *common, "--holdout", "0.25"))
        out[path + "-flat"] = json.loads(viscal("calibrate", *common, "--no-priors"))
    shift = np.eye(4)
    shift[2, 3] = EE_OFFSET
    cam_p = shift @ mount_matrix(out["poses"]["mounts"]["camera"])
    cam_j = mount_matrix(out["joints"]["mounts"]["camera"])
    tgt_p = mount_matrix(out["poses"]["mounts"]["target"])
    tgt_j = mount_matrix(out["joints"]["mounts"]["target"])
    for role in ("camera", "target"):
        m = out["poses"]["mounts"][role]
        n = out["joints"]["mounts"][role]
        print(f"{role}: pose-only {m['child']} in {m['parent']}; joints {n['child']} in {n['parent']}")
    dc, dt = diff(cam_p, cam_j), diff(tgt_p, tgt_j)
    print(f"camera mount in panda_hand, pose-only vs joints: {dc[0]:.2e} mm, {dc[1]:.2e} deg")
    print(f"board mount in panda_link0, pose-only vs joints: {dt[0]:.2e} mm, {dt[1]:.2e} deg")
    fc = diff(shift @ mount_matrix(out["poses-flat"]["mounts"]["camera"]),
              mount_matrix(out["joints-flat"]["mounts"]["camera"]))
    print(f"the same without priors (--no-priors), camera: {fc[0]:.2e} mm, {fc[1]:.2e} deg")
    theirs = args.data / "data" / "hand-eye-calibration-output" / "calibration_result.json"
    if theirs.exists():  # the data set's own answer (OpenCV calibrateHandEye), for reference
        t = np.array(json.loads(theirs.read_text())["T_cam_gripper"], dtype=float)
        ours = mount_matrix(out["poses"]["mounts"]["camera"])
        d = min(diff(t, ours), diff(np.linalg.inv(t), ours))
        print(f"the data set's own OpenCV answer vs the pose-only camera mount: {d[0]:.2f} mm, "
              f"{d[1]:.3f} deg")
    print("camera mount in panda_hand (joints): xyz " + " ".join(f"{v:+.6f}" for v in cam_j[:3, 3])
          + " m, quaternion " + " ".join(f"{v:+.6f}" for v in Rotation.from_matrix(cam_j[:3, :3]).as_quat()))
    for path in ("poses", "joints"):
        e = out[path]["errors"]["after"]["train"]
        h = out[path + "-holdout"]["errors"]["after"]["test"]
        print(f"{path:6s}: training rms {e['rms'] * 1000:.4f} mm / {math.degrees(e['rotation']['rms']):.4f} deg; "
              f"held-out (25 %, seed 0) rms {h['rms'] * 1000:.4f} mm / "
              f"{math.degrees(h['rotation']['rms']):.4f} deg (n = {h['n']})")
    ok = dc[0] < 0.1 and dc[1] < 0.01 and dt[0] < 0.1 and dt[1] < 0.01
    print("same camera and board mount to 0.1 mm / 0.01 deg:", "yes" if ok else "NO")
    print(f"files in {work}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
