"""Rendered board images -> detections -> ``viscal calibrate`` on the Panda eye-in-hand
(issue 15): the numbers of bench/README.md, "Board targets", second table.

    PYTHONPATH=src .venv/bin/python bench/vision/board_e2e.py CASE FREE
    # e.g. camera camera   |   camera+offsets offsets,camera

40 configurations (seed 2) where the true camera sees the board at 0.35-0.9 m; a ChArUco
5 x 7 x 40 mm (30 mm DICT_4X4_50 markers) rendered by viscal.sim.board into a 640 x 480,
f = 500 px camera; detected and written as a set (with the covariance columns); calibrated
through the CLI; the exported optical frame compared with the truth's.
"""
import math, sys, subprocess, tempfile
from pathlib import Path
import numpy as np, cv2
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from handeye_sim import panda, exported_vs_truth
from viscal.robots import load_model, save_model
from viscal.sim.handeye import DEG, scenario
from viscal.sim.truth import View
from viscal.sim.board import BoardRenderer
from viscal.vision.camera import PinholeCamera
from viscal.vision.targets import board_from_dict
from viscal.capture.boards import detect_images
CAM = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5)
board = board_from_dict(dict(kind="charuco", rows=5, cols=7, square=0.04, marker=0.03, dictionary="DICT_4X4_50"))
nominal = panda("eye-in-hand")
view = View(z_min=0.35, z_max=0.9, half_fov_x=20 * DEG, half_fov_y=15 * DEG, front_min=-math.inf)
tmp = Path(tempfile.mkdtemp())
truth, errors, sim = scenario(nominal, sys.argv[1], "camera_joint", "board_joint", n=40, seed=2, view=view)
pred = truth.predict(sim.joints, orientation=True)
rng = np.random.default_rng(9)
r = BoardRenderer(board, CAM, supersample=4)
rows = ["image," + ",".join(nominal.joint_names)]
for k, q in enumerate(sim.joints):
    cv2.imwrite(str(tmp / f"f{k:02d}.png"), r.render(pred.points[k], pred.rotations[k], rng))
    rows.append(f"f{k:02d}.png," + ",".join(f"{v:.12g}" for v in q))
(tmp / "j.csv").write_text("\n".join(rows) + "\n")
save_model(nominal, tmp / "m.yaml")
class Named: joint_names = nominal.joint_names; name = str(tmp / "m.yaml")
poses = detect_images(tmp / "j.csv", Named(), board, CAM, out=tmp / "s.csv")
ok = [p for p in poses if p.valid]
from scipy.spatial.transform import Rotation
ep = [np.linalg.norm(p.position - pred.points[k]) for k, p in enumerate(poses) if p.valid]
er = [(Rotation.from_rotvec(p.rotvec)*Rotation.from_matrix(pred.rotations[k]).inv()).magnitude() for k, p in enumerate(poses) if p.valid]
print(f"{len(ok)}/{len(poses)} detected; pose error median {np.median(ep)*1e3:.2f} mm, {np.degrees(np.median(er)):.3f} deg; reported sigma_pos median {np.median([p.quality()['sigma_pos'] for p in ok])*1e3:.2f} mm")
free = sys.argv[2]
out = subprocess.run([str(Path(sys.executable).with_name("viscal")), "calibrate", str(tmp / "s.csv"), "--robot", str(tmp / "m.yaml"), "--mode", "custom", "--free", free, "-o", str(tmp / "cal.yaml")], capture_output=True, text=True)
print(out.stderr[-500:]); print("\n".join(l for l in out.stdout.splitlines() if "training" in l or "Rejected" in l))
import re
sig = [p.quality()["sigma_pos"] if p.valid else float("nan") for p in poses]
rej = [int(m.group(1)) for m in re.finditer(r"sample (\d+): (?:rotation )?residual", out.stdout)]
print("rejected", rej, "their sigma_pos mm", [round(sig[i]*1e3, 2) for i in rej], "their pose error mm", [round(np.linalg.norm(poses[i].position - pred.points[i])*1e3, 2) for i in rej])
print("all sigma_pos mm: median", round(np.nanmedian(sig)*1e3, 3), "90%", round(np.nanpercentile(sig, 90)*1e3, 3))
cal = load_model(tmp / "cal.yaml")
for name, m in (("nominal", nominal), ("calibrated", cal)):
    d, _ = exported_vs_truth(m, truth, "eye-in-hand", links=["camera_optical_frame"], workdir=str(tmp))
    print(name, f"camera_optical_frame vs truth: {d['camera_optical_frame'][0]*1e3:.3f} mm, {np.degrees(d['camera_optical_frame'][1]):.4f} deg")
