"""viscal as a new user runs it on a :class:`common.RealSet`: files written and commands run
as the documentation says, then the calibration itself through the API the CLI calls.

Files (in a work folder outside the repository): ``camera.yaml`` (``save_camera``),
``board.yaml``, a URDF, ``model.yaml``, ``joints.csv`` and the set ``set.csv``.

* The model. A set with joints: the robot's URDF with a ``camera_joint`` (fixed, on the
  flange link) and a ``board_joint`` (fixed, on the base) appended, then ``viscal model
  from-urdf URDF --camera-link camera_optical_frame --target-link board_link --setup S
  --camera-joint camera_joint --target-joint board_joint --target-pose`` (eye-to-hand: the
  camera on the base and the board on the flange). A pose-only set: ``viscal model
  from-poses`` when this viscal has it, else (said in the table's notes) a URDF of six
  virtual joints -- prismatic x, y, z, then revolute z, y, x -- whose values are the
  flange's position and ZYX Euler angles, so the chain's end is the flange pose exactly.
* The mount guesses a user writes into those joints: the mount that moves with the flange
  at the flange (identity); the fixed one where the first view puts it, given that guess,
  rounded to 0.1 m and to multiples of 90 degrees per roll-pitch-yaw angle.
* The set: ``viscal ingest-images joints.csv --robot model.yaml --board board.yaml
  --camera camera.yaml -o set.csv`` (viscal's detector and PnP, with covariances); with
  the dataset's own PnP poses (``--pnp dataset``), ``viscal import-csv`` of them.
* The calibration: ``viscal.calibrate.gates.calibrate_checked`` -- what ``viscal
  calibrate set.csv --robot model.yaml --mode custom --free GROUPS`` runs -- with the CLI's
  default options, on the training rows; no ``--force``: a refusal is a result.
Units: m, rad.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from common import RealSet, inv, rounded_pose

VIRTUAL = ["flange_x", "flange_y", "flange_z", "flange_yaw", "flange_pitch", "flange_roll"]
FROM_POSES = ["flange.x", "flange.y", "flange.z", "flange.rx", "flange.ry", "flange.rz"]


def viscal(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """Run the ``viscal`` console command (the one beside this Python)."""
    exe = Path(sys.executable).with_name("viscal")
    cmd = [str(exe) if exe.exists() else "viscal", *args]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if check and out.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[:3])} ... failed ({out.returncode}): "
                           f"{out.stderr.strip().splitlines()[-1] if out.stderr.strip() else ''}")
    return out


def has_from_poses() -> bool:
    return viscal("model", "from-poses", "--help", check=False).returncode == 0


def _joint_xml(name, parent, child, xyz, rpy, kind="fixed", axis=None, limit=None) -> str:
    s = (f'  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/>\n'
         f'    <child link="{child}"/>\n    <origin xyz="{xyz[0]:.6g} {xyz[1]:.6g} {xyz[2]:.6g}" '
         f'rpy="{rpy[0]:.6g} {rpy[1]:.6g} {rpy[2]:.6g}"/>\n')
    if axis is not None:
        s += f'    <axis xyz="{axis}"/>\n'
    if limit is not None:
        s += f'    <limit lower="{-limit}" upper="{limit}" effort="100" velocity="1"/>\n'
    return s + "  </joint>\n"


def virtual_urdf() -> str:
    """The six-virtual-joint robot (module doc): links ``base`` ... ``flange``."""
    links = ["base", "vx", "vy", "vz", "vyaw", "vpitch", "flange"]
    axes = ["1 0 0", "0 1 0", "0 0 1", "0 0 1", "0 1 0", "1 0 0"]
    body = "".join(f'  <link name="{n}"/>\n' for n in links)
    for k, (name, ax) in enumerate(zip(VIRTUAL, axes)):
        kind, lim = ("prismatic", 5.0) if k < 3 else ("revolute", 3.2)
        body += _joint_xml(name, links[k], links[k + 1], (0, 0, 0), (0, 0, 0), kind, ax, lim)
    return body


def virtual_joints(flanges: np.ndarray) -> np.ndarray:
    """(N, 6): x, y, z (m) and the ZYX Euler angles yaw, pitch, roll (rad) of the flanges."""
    e = Rotation.from_matrix(flanges[:, :3, :3]).as_euler("ZYX")
    return np.column_stack([flanges[:, :3, 3], e])


class Runner:
    """Builds the files for ``rs`` with ``detections`` (for the mount guess) in ``work``."""

    def __init__(self, rs: RealSet, detections, work: Path, pnp: str = "viscal"):
        self.rs, self.work, self.pnp = rs, Path(work), pnp
        self.work.mkdir(parents=True, exist_ok=True)
        self.notes: list[str] = []
        self._files(detections)

    # -- files ---------------------------------------------------------------------------
    def _guess(self, det) -> tuple[tuple, tuple]:
        """The fixed mount's guess (module doc) from the first valid view."""
        k = int(np.flatnonzero(det.valid)[0])
        parent = self.rs.views[k].flange @ inv(self.rs.flange_offset)  # the flange link's pose
        y = det.poses[k]
        fixed = parent @ y if self.rs.setup == "eye-in-hand" else parent @ inv(y)
        return rounded_pose(fixed)

    def _files(self, det) -> None:
        import yaml

        from viscal.vision.camera import save_camera

        rs, w = self.rs, self.work
        save_camera(w / "camera.yaml", rs.camera)
        (w / "board.yaml").write_text(yaml.safe_dump(dict(rs.board), sort_keys=False))
        xyz, rpy = self._guess(det)
        if rs.joint_names is not None:
            text = Path(rs.urdf).read_text()
            flange, base = rs.flange_link, _root_link(text)
            self.joint_names = list(rs.joint_names)
            q = np.stack([v.joints for v in rs.views])
            self.model_kind = "from-urdf"
        elif has_from_poses():
            text, flange, base, self.joint_names = None, None, None, FROM_POSES
            h = rs.flanges
            q = np.column_stack([h[:, :3, 3], Rotation.from_matrix(h[:, :3, :3]).as_rotvec()])
            self.model_kind = "from-poses"
        else:
            text = '<?xml version="1.0"?>\n<robot name="virtual">\n' + virtual_urdf() + "</robot>\n"
            flange, base, self.joint_names = "flange", "base", VIRTUAL
            q = virtual_joints(rs.flanges)
            self.model_kind = "virtual-urdf"
        self.q = q
        if text is not None:
            cam_parent, board_parent = (flange, base) if rs.setup == "eye-in-hand" else (base, flange)
            cam_xyz, cam_rpy = ((0, 0, 0), (0, 0, 0)) if rs.setup == "eye-in-hand" else (xyz, rpy)
            brd_xyz, brd_rpy = (xyz, rpy) if rs.setup == "eye-in-hand" else ((0, 0, 0), (0, 0, 0))
            extra = ('  <link name="camera_optical_frame"/>\n  <link name="board_link"/>\n'
                     + _joint_xml("camera_joint", cam_parent, "camera_optical_frame", cam_xyz, cam_rpy)
                     + _joint_xml("board_joint", board_parent, "board_link", brd_xyz, brd_rpy))
            urdf = w / "robot.urdf"
            urdf.write_text(text.replace("</robot>", extra + "</robot>"))
            viscal("model", "from-urdf", str(urdf), "--camera-link", "camera_optical_frame",
                   "--target-link", "board_link", "--setup", rs.setup, "--camera-joint",
                   "camera_joint", "--target-joint", "board_joint", "--target-pose",
                   "--name", rs.name, "-o", str(w / "model.yaml"))
        else:
            viscal("model", "from-poses", "--setup", rs.setup, "-o", str(w / "model.yaml"))
        self.notes.append(f"model: {self.model_kind}; guess of the fixed mount: xyz "
                          f"{tuple(round(v, 3) for v in xyz)} m, "
                          f"rpy {tuple(round(math.degrees(a)) for a in rpy)} deg")
        self.set_path = w / f"set-{self.pnp}.csv"
        if not self.set_path.exists():
            self._write_set()

    def _write_set(self) -> None:
        rs, w, names = self.rs, self.work, self.joint_names
        if self.pnp == "viscal":
            lines = ["image," + ",".join(names)]
            for v, q in zip(rs.views, self.q):
                lines.append(f"{v.image}," + ",".join(f"{x:.12g}" for x in q))
            (w / "joints.csv").write_text("\n".join(lines) + "\n")
            viscal("ingest-images", str(w / "joints.csv"), "--robot", str(w / "model.yaml"),
                   "--board", str(w / "board.yaml"), "--camera", str(w / "camera.yaml"),
                   "-o", str(self.set_path))
        else:
            lines = [",".join(names) + ",x,y,z,rx,ry,rz"]
            for v, q in zip(rs.views, self.q):
                p = v.dataset_pose
                if p is None:
                    continue
                r = Rotation.from_matrix(p[:3, :3]).as_rotvec()
                lines.append(",".join(f"{x:.12g}" for x in (*q, *p[:3, 3], *r)))
            (w / "dataset-poses.csv").write_text("\n".join(lines) + "\n")
            viscal("import-csv", str(w / "dataset-poses.csv"), "--robot", str(w / "model.yaml"),
                   "--orientation", "rotvec", "-o", str(self.set_path))

    # -- calibration ---------------------------------------------------------------------
    def load(self):
        """(model, the whole set) as ``viscal calibrate`` reads them."""
        from viscal.dataset import read_set
        from viscal.robots import load_robot

        self.model = load_robot(str(self.work / "model.yaml"))
        self.cs = read_set(str(self.set_path), self.model.joint_names)
        return self.model, self.cs

    def calibrate(self, train: np.ndarray, free: list[str]):
        """Calibrate on set rows ``train``: (result or None, seconds, refusal text or '')."""
        from viscal.calibrate.engine import Options
        from viscal.calibrate.selection import select
        from viscal.errors import ViscalError

        sub = self.cs.subset(np.asarray(train, int))
        sel = select(self.model, "custom", free=list(free))
        opts = Options(solver="lm", loss="linear", reject=True, reject_k=8.0, seed=0,
                       priors=True, prior_files=(), folds=3)  # the CLI's defaults
        t0 = time.perf_counter()
        try:
            from viscal.calibrate.gates import calibrate_checked
            res, _ = calibrate_checked(self.model, sub, "custom", sel, opts)
        except ViscalError as exc:
            return None, time.perf_counter() - t0, str(exc).splitlines()[0][:120]
        return res, time.perf_counter() - t0, ""

    def cli_agrees(self, free: list[str]) -> float:
        """``viscal calibrate`` on the whole set against :meth:`calibrate` on all its rows:
        the largest difference (m) of the target positions they predict at the valid views
        (so the API path the folds use is shown to be the CLI's); NaN if either refuses."""
        from viscal.robots import load_robot

        rows = np.flatnonzero(self.cs.valid)
        res, _, _ = self.calibrate(np.arange(len(self.cs)), free)
        out = self.work / "cli-calibrated.yaml"
        run = viscal("calibrate", str(self.set_path), "--robot", str(self.work / "model.yaml"),
                     "--mode", "custom", "--free", ",".join(free), "--no-record", "-o", str(out),
                     check=False)
        if res is None or run.returncode != 0:
            return float("nan")
        q = self.cs.joint_matrix(self.model.joint_names)[rows]
        cli = load_robot(str(out)).predict(q).points
        return float(np.abs(cli - res.model.predict(q).points).max())

    def predict(self, res, rows: np.ndarray) -> np.ndarray:
        """(N, 4, 4) target in camera predicted by a calibrated model at set rows."""
        q = self.cs.joint_matrix(self.model.joint_names)[np.asarray(rows, int)]
        p = res.model.predict(q, orientation=True)
        out = np.repeat(np.eye(4)[None], len(q), axis=0)
        out[:, :3, :3], out[:, :3, 3] = p.rotations, p.points
        return out


def _root_link(urdf_text: str) -> str:
    import xml.etree.ElementTree as ET

    root = ET.fromstring(urdf_text)
    links = {e.get("name") for e in root.findall("link")}
    children = {j.find("child").get("link") for j in root.findall("joint")}
    (base,) = sorted(links - children)[:1]
    return base
