"""Simulated pose-only hand-eye sets: flange poses, a known camera and target mount, and
noisy target poses in the camera frame (``viscal model from-poses`` models).

The views are chosen as a user would take them: eye-in-hand, the camera on the flange
looks at a board fixed on the table from 0.35-0.7 m, tilted up to ~35 deg from straight
above, turned about its axis at random; eye-to-hand, the board on the flange is held in
front of a fixed camera 0.5-0.9 m away, facing it within ~35 deg. The flange pose
follows from the view and the true mount; the measurement is the true target pose in the
camera frame with Gaussian noise (``sigma_position`` m per axis, ``sigma_rotation`` rad
per axis of a rotation vector applied in the camera frame). Units: m, rad.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from viscal.dataset import CalibrationSet

DEG = math.pi / 180


def hom(rot, pos) -> np.ndarray:
    """(…, 4, 4) rigid transforms from rotations (…, 3, 3) and positions (…, 3)."""
    rot, pos = np.asarray(rot, float), np.asarray(pos, float)
    out = np.zeros(rot.shape[:-2] + (4, 4))
    out[..., :3, :3], out[..., :3, 3], out[..., 3, 3] = rot, pos, 1.0
    return out


def inv(t: np.ndarray) -> np.ndarray:
    r = np.swapaxes(t[..., :3, :3], -1, -2)
    return hom(r, -np.einsum("...ij,...j->...i", r, t[..., :3, 3]))


def _look(eye: np.ndarray, at: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(N, 3, 3) optical-frame rotations (z forward) at ``eye`` looking at ``at``, turned
    by ``roll`` rad about the viewing axis."""
    z = at - eye
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    ref = np.where(np.abs(z[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    base = np.stack([x, y, z], axis=2)
    return base @ Rotation.from_rotvec(np.outer(roll, [0.0, 0.0, 1.0])).as_matrix()


def simulate(setup: str, camera_mount: np.ndarray, target_mount: np.ndarray, n: int,
             sigma_position: float = 0.001, sigma_rotation: float = 0.002, seed: int = 0,
             robot: str = "pose-only") -> tuple[CalibrationSet, np.ndarray]:
    """A pose-only set of ``n`` samples (joint columns ``flange.x`` .. ``flange.rz``) and
    the true flange poses (N, 4, 4). ``camera_mount``: flange -> camera (eye-in-hand) or
    base -> camera (eye-to-hand); ``target_mount``: base -> target (eye-in-hand) or
    flange -> target (eye-to-hand), 4x4. The views aim at the target frame's origin from
    its +z side (a board of :mod:`viscal.vision.targets.geometry` faces +z)."""
    rng = np.random.default_rng(seed)
    if setup == "eye-in-hand":
        board = target_mount[:3, 3]
        tilt = rng.uniform(0, 35 * DEG, n)
        az = rng.uniform(-math.pi, math.pi, n)
        dist = rng.uniform(0.35, 0.7, n)
        normal = target_mount[:3, :3] @ [0.0, 0.0, 1.0]
        rz = _look(np.zeros((1, 3)), normal[None], np.zeros(1))[0]  # normal as z
        local = np.column_stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
        eye = board + dist[:, None] * (local @ rz.T)
        aim = board + rng.normal(0, 0.03, (n, 3))
        cam = hom(_look(eye, aim, rng.uniform(-math.pi, math.pi, n)), eye)
        flange = cam @ inv(camera_mount)
        truth = inv(cam) @ target_mount
    elif setup == "eye-to-hand":
        eye = camera_mount[:3, 3]
        view = camera_mount[:3, :3]
        tilt = rng.uniform(0, 20 * DEG, n)
        az = rng.uniform(-math.pi, math.pi, n)
        dist = rng.uniform(0.5, 0.9, n)
        ray = np.column_stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
        # the board faces the camera: its z towards the camera within ~35 deg
        mid = eye + dist[:, None] * (ray @ view.T)
        back = _look(mid, np.repeat(eye[None], n, axis=0), rng.uniform(-math.pi, math.pi, n))
        wobble = Rotation.from_rotvec(rng.normal(0, 15 * DEG, (n, 3)) * [1, 1, 0]).as_matrix()
        face = back @ wobble
        board = hom(face, mid)
        flange = board @ inv(target_mount)
        truth = inv(camera_mount)[None] @ board
    else:
        raise ValueError(f"unknown setup {setup!r}")
    rv_flange = Rotation.from_matrix(flange[:, :3, :3]).as_rotvec()
    q = np.column_stack([flange[:, :3, 3], rv_flange])
    y = truth[:, :3, 3] + rng.normal(0, sigma_position, (n, 3))
    rot = Rotation.from_rotvec(rng.normal(0, sigma_rotation, (n, 3))).as_matrix() @ truth[:, :3, :3]
    rv = Rotation.from_matrix(rot).as_rotvec()
    names = [f"flange.{k}" for k in ("x", "y", "z", "rx", "ry", "rz")]
    cs = CalibrationSet.from_arrays(names, q, y, quality={"rx": rv[:, 0], "ry": rv[:, 1],
                                                          "rz": rv[:, 2]},
                                    meta={"robot": robot, "simulated": f"pose-only {setup}"})
    return cs, flange


def views(model, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` flange poses (n, 6) of a pose-only ``model`` (``viscal model from-poses``) from
    which its camera sees its target, drawn as :func:`simulate` draws them at the model's
    own mounts: the configurations a pose-only robot calibrates in (for the history's
    effect at the hand and the planners' random draws, where uniform flange poses within
    +-5 m almost never see the target)."""
    q0 = np.zeros((1, len(model.joint_names)))
    head = model.frames(model.head, q0)
    mc = hom(head.rot[0], head.pos[0])  # at the identity flange: the camera in its parent
    pred = model.predict(q0, orientation=True)
    mt = mc @ hom(pred.rotations[0], pred.points[0])
    setup = model.meta.get("setup", "eye-in-hand")
    cs, _ = simulate(setup, mc, mt, n, 0.0, 0.0, seed=int(rng.integers(2 ** 31)))
    return cs.joint_matrix(model.joint_names)
