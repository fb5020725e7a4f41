"""Panda eye-in-hand and eye-to-hand: simulated calibration sets and link-by-link checks of
an exported URDF (importable by the tests; run on its own it writes the sets).

    .venv/bin/python bench/handeye_sim.py -o OUTDIR [--n 60] [--seed 0]

The robot is pybullet's Franka Panda URDF (``tests/data/panda/``, Apache-2.0) with an added
camera and board (see ``tests/data/panda/README.md``):

* ``eye-in-hand``: the camera on the flange (``camera_joint`` from ``panda_link8``), the
  board fixed in front of the robot (``board_joint`` from ``panda_link0``);
* ``eye-to-hand``: the camera fixed about 1 m in front of the robot (``camera_joint`` from
  ``panda_link0``), the board on the hand (``board_joint`` from ``panda_hand``).

Truth = nominal + known errors (:func:`viscal.sim.handeye.scenario`): the camera mount
8 mm / 1.5 deg; + joint offsets in ±0.5 deg; + the board mount 8 mm / 1.5 deg. Noise 1 mm
and 0.2 deg per axis. The check that matters (issue 11): export the calibrated model with
:func:`viscal.robots.urdf.export_urdf`, export the truth the same way, and compare every
link's pose in the base frame (:func:`viscal.robots.urdf.link_poses`) at random
configurations -- the tool centre point ``panda_grasptarget``, which no measurement sees,
must be where the truth has it.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from viscal.dataset import write_set
from viscal.kinematics.model import RobotModel
from viscal.robots.urdf import URDF, export_urdf, link_poses, model_from_urdf
from viscal.sim.handeye import CASES, DEG, measure, scenario, with_errors

PANDA = Path(__file__).resolve().parents[1] / "tests" / "data" / "panda"
SETUPS = {
    "eye-in-hand": {"urdf": PANDA / "panda_eye_in_hand.urdf", "camera_link": "camera_optical_frame",
                    "target_link": "board_link", "camera_joint": "camera_joint",
                    "target_joint": "board_joint"},
    "eye-to-hand": {"urdf": PANDA / "panda_eye_to_hand.urdf", "camera_link": "camera_optical_frame",
                    "target_link": "board_link", "camera_joint": "camera_joint",
                    "target_joint": "board_joint"},
    # the same robot with the eye frame named by the camera's own link (x forward), as a
    # user whose URDF has no optical frame would: the camera chain is then one fixed joint
    "eye-to-hand-link": {"urdf": PANDA / "panda_eye_to_hand.urdf", "camera_link": "camera_link",
                         "view_link": "camera_optical_frame", "target_link": "board_link",
                         "camera_joint": "camera_joint", "target_joint": "board_joint"},
}
TCP = "panda_grasptarget"


def panda(setup: str, pose: bool = True, camera_link: str | None = None) -> RobotModel:
    """The nominal hand-eye model of ``setup`` (oriented board with ``pose``)."""
    s = SETUPS[setup]
    return model_from_urdf(s["urdf"], camera_link or s["camera_link"], s["target_link"],
                           target_pose=pose, name=f"panda-{setup}")


def strip_pose(cs):
    """The set without its orientation columns (point measurements of the board origin)."""
    out = cs.subset(np.arange(len(cs)))
    for k in ("rx", "ry", "rz"):
        out.quality.pop(k, None)
    return out


def simulate(setup: str, case: str, n: int = 60, seed: int = 0, noise=(0.001, 0.2 * DEG)):
    """(nominal pose model, truth, errors, calibration set with orientations). A setup
    whose eye is not its optical frame (``view_link``) draws the configurations with the
    optical frame's view and measures in the eye frame."""
    s = SETUPS[setup]
    nominal = panda(setup, pose=True)
    if "view_link" not in s:
        truth, errors, cs = scenario(nominal, case, s["camera_joint"], s["target_joint"], n=n,
                                     seed=seed, noise=noise)
        return nominal, truth, errors, cs
    optical = panda(setup, pose=True, camera_link=s["view_link"])
    _, errors, seen = scenario(optical, case, s["camera_joint"], s["target_joint"], n=n,
                               seed=seed, noise=noise)
    truth = with_errors(nominal, errors, name=f"{nominal.name} (truth: {case}, seed {seed})")
    cs = measure(truth, seen.joints, *noise, np.random.default_rng([seed, 0x11F]),
                 meta={"robot": nominal.name, "case": case, "seed": str(seed)})
    return nominal, truth, errors, cs


def unseen_links(setup: str) -> list[str]:
    """Links on neither the camera's nor the target's path from the root, nor rigidly part
    of the camera or the target (below their links): what the measurements never see (the
    hand's fingers, the tool centre point, ...)."""
    s = SETUPS[setup]
    u = URDF(s["urdf"])
    ends = (s["camera_link"], s["target_link"])
    seen = set(u.lineage(ends[0])) | set(u.lineage(ends[1]))
    seen |= {l for l in u.links if set(ends) & set(u.lineage(l))}
    return sorted(u.links - seen)


def link_differences(urdf_a, urdf_b, joint_names: list[str], q: np.ndarray,
                     links: list[str], root: str | None = None) -> dict[str, tuple[float, float]]:
    """Per link: the largest position difference (m) and rotation difference (rad) between
    the two URDFs' poses in the frame of ``root`` (default: the tree's root, the base) over
    configurations ``q`` (N, J)."""
    joints = dict(zip(joint_names, q.T))
    pa, pb = link_poses(urdf_a, joints, links, root), link_poses(urdf_b, joints, links, root)
    out = {}
    for link in links:
        a, b = pa[link], pb[link]
        dpos = np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1)
        rel = np.swapaxes(a[:, :3, :3], 1, 2) @ b[:, :3, :3]
        cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
        out[link] = (float(dpos.max()), float(np.arccos(cos).max()))
    return out


def exported_vs_truth(calibrated: RobotModel, truth: RobotModel, setup: str, n: int = 20,
                      seed: int = 1, links: list[str] | None = None, root: str | None = None,
                      workdir: str | None = None):
    """Export ``calibrated`` and ``truth`` into the setup's URDF and compare ``links``
    (default: :func:`unseen_links`) at ``n`` random configurations within joint limits;
    also the calibrated URDF against the original; poses in the frame of ``root`` (default
    the base). Returns (vs truth, vs original), each
    {link: (max position m, max rotation rad)}."""
    s = SETUPS[setup]
    links = links or unseen_links(setup)
    rng = np.random.default_rng([seed, 0x7C9])
    lim = calibrated.joint_limits
    q = rng.uniform(lim[:, 0], lim[:, 1], size=(n, len(lim)))
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        cal, tru = Path(tmp) / "calibrated.urdf", Path(tmp) / "truth.urdf"
        export_urdf(calibrated, s["urdf"], cal)
        export_urdf(truth, s["urdf"], tru)
        return (link_differences(cal, tru, calibrated.joint_names, q, links, root),
                link_differences(cal, s["urdf"], calibrated.joint_names, q, links, root))


def corrected_mounts(result) -> list[str]:
    """Joints whose origin correction in a mount group (``base``, ``camera``, ``target``)
    the calibration changed: where the camera's and the target's corrections landed."""
    return sorted({p.name.rsplit(".", 1)[0] for p in result.parameters
                   if p.free and p.group in ("base", "camera", "target")
                   and not p.name.startswith("fixture.") and p.value != p.prior})


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-o", "--output", required=True, help="folder for the sets (CSV)")
    ap.add_argument("--n", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    for setup in SETUPS:
        for case in CASES:
            _, _, errors, cs = simulate(setup, case, args.n, args.seed)
            path = out / f"panda-{setup}-{case.replace('+', '-')}.csv"
            write_set(path, cs)
            print(f"{path}: {len(cs)} samples, errors on {len(errors)} parameters")


if __name__ == "__main__":
    main()
