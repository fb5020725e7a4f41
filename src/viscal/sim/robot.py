"""The simulated robot: a :class:`~viscal.capture.driver.RobotDriver` that behaves like the
real Robonaut Unit A (or B, or any model file).

* Its true kinematics differ from nominal (``as_built``, fixed by ``seed``) and its joint
  offsets are re-drawn at every power cycle (``power_cycle(day)``), so a daily
  calibration has real work.
* It moves at a commanded speed: a move takes ``max |dq| / speed`` plus a settling time,
  on a virtual clock (nothing sleeps unless ``time_scale`` > 0), and reports that time.
* Its encoders read the actual joint angles plus Gaussian noise.
* Its head camera's frames are rendered (:mod:`viscal.sim.scene`) from the *true*
  kinematics: the fixture sphere on its handle, the hand and arm links, a floor, a table
  with clutter and distractor spheres of other sizes; depth with realistic stereo noise,
  or a textured stereo pair.
* Its stereo head is one of the presets of :data:`viscal.sim.head.HEADS` (``head=``). The
  default, ``factory``, is *as built*: the true rig differs from the nominal one viscal is
  given (``camera``, ``rig``: 640x480) by a factory calibration's errors drawn from ``seed``,
  and depth comes from an SGBM-like matcher (:meth:`StereoNoise.sgbm_like`). ``era`` is
  Robonaut Unit A's head as of the paper (320x240 from analogue video, an area-correlation
  matcher, :meth:`StereoNoise.area_correlation`, and the era's calibration errors).
  ``ideal`` (or ``ideal_head=True``) gives the first simulator's head: the nominal rig exact
  and 0.1 px of white disparity noise.
* It can be put under external control (a scripted "teleoperation" trajectory) for
  passive collection, and can be told to stop answering after some frames (tests).
* Its camera's clock is not its encoders': a frame exposed at time ``t`` (the scene is
  rendered there, while the arm moves) is stamped ``t - time_offset + jitter`` (s;
  ``jitter`` Gaussian with standard deviation ``stamp_jitter``), so the calibration's
  ``time.offset`` has a ground truth: ``time_offset`` (:mod:`viscal.kinematics.timing`).

Everything is seeded and reproducible.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from viscal.capture.driver import Frame, JointReading, RobotDriver
from viscal.errors import RobotError
from viscal.kinematics.chain import forward
from viscal.kinematics.elements import DHJoint
from viscal.kinematics.model import RobotModel
from viscal.robots import load_robot
from viscal.errors import VisionError
from viscal.sim.head import FACTORY_BASELINE, FACTORY_CAMERA, AsBuiltHead, HeadPreset, RigError, \
    head_preset
from viscal.sim.scene import Box, Capsule, Plane, Scene, Sphere, StereoNoise, render_depth, \
    render_stereo_pair
from viscal.sim.truth import as_built, drift_offsets
from viscal.vision.ballfinder import DepthNoiseModel
from viscal.vision.camera import PinholeCamera, StereoRig

DEFAULT_CAMERA = FACTORY_CAMERA       # the factory head's nominal camera (640x480)
DEFAULT_BASELINE = FACTORY_BASELINE   # m


@dataclass
class Motion:
    """A straight joint-space move from ``q0`` at ``t0`` to ``q1`` at ``t1`` (s)."""

    q0: np.ndarray
    q1: np.ndarray
    t0: float
    t1: float

    def at(self, t: float) -> np.ndarray:
        if t >= self.t1 or self.t1 <= self.t0:
            return self.q1.copy()
        if t <= self.t0:
            return self.q0.copy()
        s = (t - self.t0) / (self.t1 - self.t0)
        s = s * s * (3 - 2 * s)  # smooth start and stop
        return self.q0 + s * (self.q1 - self.q0)


def _element_ends(model: RobotModel, chain: str) -> dict[str, int]:
    """Index of the last elementary operation of each element of ``chain``."""
    ends, k = {}, -1
    for el in model.chains[chain].elements:
        k += len(el.op_specs())
        ends[el.name] = k
    return ends


def static_scene(rng: np.random.Generator, fixture_radius: float) -> list[tuple[str, object]]:
    """The robot's surroundings in the chest frame (x forward, y left, z up): a floor, a
    table in front with boxes on it, and distractor spheres of other sizes."""
    items: list[tuple[str, object]] = [("floor", Plane(np.array([0.0, 0.0, 1.0]), -1.1))]
    top = -0.55
    items.append(("clutter", Box(np.array([0.85, -0.1, top - 0.02]), np.array([0.35, 0.6, 0.02]))))
    for _ in range(4):
        half = rng.uniform(0.03, 0.09, 3)
        c = np.array([rng.uniform(0.6, 1.1), rng.uniform(-0.6, 0.4), top + half[2]])
        items.append(("clutter", Box(c, half)))
    for factor in (rng.uniform(0.45, 0.7), rng.uniform(1.5, 2.5)):
        r = fixture_radius * factor
        c = np.array([rng.uniform(0.6, 1.0), rng.uniform(-0.6, 0.3), top + r])
        items.append(("distractor", Sphere(c, r)))
    return items


def _arm_solids(model: RobotModel, q: np.ndarray, target: int):
    """(fixture centre, links incl. the fixture's handle, hand box) of one arm, base frame."""
    chain, fx = model.arms[target], model.fixtures[target]
    qd, _ = model._deflected(model.check_joints(q), model.values)  # compliance, if modelled
    arm = forward(model.ops(chain), model.values, qd, keep=True)
    ends = _element_ends(model, chain)
    joints = [arm.origin[0, ends[e.name]] for e in model.chains[chain].elements
              if isinstance(e, DHJoint)]
    hand_o, hand_r = arm.pos[0], arm.rot[0]
    fixture = hand_o + hand_r @ np.array([fx.x, fx.y, fx.z])
    links = []
    radii = np.linspace(0.065, 0.045, max(len(joints) - 1, 1))
    for k, (a, b) in enumerate(zip(joints[:-1], joints[1:])):
        if np.linalg.norm(b - a) > 0.02:
            links.append(Capsule(a, b, float(radii[k])))
    direction = fixture - hand_o
    dist = float(np.linalg.norm(direction))
    if dist > fx.radius:
        links.append(Capsule(hand_o, fixture - direction / dist * (0.8 * fx.radius), 0.012))
    hand = Box(hand_o - hand_r @ np.array([0.0, 0.0, 0.02]), np.array([0.045, 0.04, 0.03]), hand_r)
    return fixture, links, hand


def robot_scene(model: RobotModel, q: np.ndarray, surroundings=(), target: int = 0) -> Scene:
    """What the head camera of ``model`` sees at joint angles ``q`` (J,) rad, in the eye
    frame: the fixture sphere and its handle, the hand (a box at the hand frame) and the
    arm links (capsules between consecutive DH frame origins, 6.5 to 4.5 cm radius), plus
    ``surroundings`` ((kind, solid) in the base frame: floor, clutter, distractor).

    With several arms, ``target`` is the one measured (the scene's fixture); every other
    arm is there too, its links and hand as occluders and its fixture -- a sphere of the
    same size -- as a distractor."""
    q = np.asarray(q, dtype=float)[None, :]
    _, head = model.chain_frames(q)
    r_ce, p_ce = head.rot[0], head.pos[0]
    to_eye = np.eye(4)
    to_eye[:3, :3] = r_ce.T
    to_eye[:3, 3] = -r_ce.T @ p_ce
    fixture, links, hand = _arm_solids(model, q, target)
    others, spheres = [], []
    for k in range(len(model.fixtures)):
        if k != target:
            c, ls, h = _arm_solids(model, q, k)
            others += [*ls, h]
            spheres.append(Sphere(c, model.fixtures[k].radius))
    floor = next((s for k, s in surroundings if k == "floor"), None)
    scene = Scene(fixture, model.fixtures[target].radius, tuple(links), hand, floor,
                  tuple(s for k, s in surroundings if k == "clutter"),
                  (*spheres, *(s for k, s in surroundings if k == "distractor")), tuple(others))
    return scene.transformed(to_eye)


class SimRobot(RobotDriver):
    """A simulated hand-eye robot (default: Robonaut Unit A with the paper's Table II as
    its as-built kinematics)."""

    def __init__(self, robot: str | RobotModel = "robonaut-a", seed: int = 0, day: int = 0, *,
                 encoder_noise: float = 2e-4, max_speed: float = 0.6, settle_time: float = 0.5,
                 camera: PinholeCamera | None = None, baseline: float | None = None,
                 noise: StereoNoise | None = None, stereo: bool = False,
                 surroundings: bool = True, time_scale: float = 0.0,
                 fail_after_frames: int | None = None, ideal_head: bool = False,
                 rig_error: RigError | None = None, head: str | HeadPreset = "factory",
                 time_offset: float = 0.0, stamp_jitter: float = 0.0):
        """``head``: the stereo head preset (``factory``, ``era``, ``ideal``;
        ``ideal_head=True`` is ``head="ideal"``); ``camera`` (nominal left camera),
        ``baseline`` (m), ``noise`` (matcher) and ``rig_error`` override its parts.
        ``time_offset`` (s): a frame's exposure time minus its stamp; ``stamp_jitter`` (s):
        the standard deviation of the stamps' jitter."""
        self.nominal = load_robot(robot) if isinstance(robot, str) else robot
        self.seed = seed
        self.as_built = as_built(self.nominal, seed)
        self.truth = drift_offsets(self.as_built, seed, day)
        self.day = day
        self.joint_names = list(self.nominal.joint_names)
        self.limits = self.nominal.joint_limits.copy()
        self.max_speed = float(max_speed)
        self.settle_time = float(settle_time)
        self.encoder_noise = float(encoder_noise)
        if ideal_head:
            if getattr(head, "name", head) not in ("factory", "ideal"):
                raise RobotError(f"ideal_head=True is head='ideal', not head={head!r}")
            head = "ideal"
        try:
            preset = head_preset(head)
        except VisionError as exc:
            raise RobotError(str(exc)) from None
        self.head_preset = preset
        self.head_name = preset.name
        camera = preset.camera if camera is None else camera
        baseline = preset.baseline if baseline is None else float(baseline)
        self.camera = camera                  # the nominal camera: what viscal is given
        self.rig = StereoRig(camera, baseline)
        self.ideal_head = preset.name == "ideal"
        if rig_error is None:
            rig_error = preset.rig_error(seed)
        self.head = AsBuiltHead(self.rig, rig_error)
        if noise is None:
            noise = preset.noise(baseline)
        self.noise = noise
        self.stereo = stereo
        self.time_scale = float(time_scale)
        self.fail_after_frames = fail_after_frames
        self.frames = 0
        self.motion_time = 0.0   # s of (virtual) motion and settling so far
        self.render_time = 0.0   # s of wall time spent rendering
        self._t = 0.0
        self._rng = np.random.default_rng([seed, day, 0x5C0])
        self._surroundings = static_scene(np.random.default_rng([seed, 0x7AB]),
                                          self.nominal.fixture.radius) if surroundings else []
        q_home = self.limits.mean(axis=1)
        self._motion = Motion(q_home, q_home, 0.0, 0.0)
        self._teleop: list[Motion] | None = None
        self.target = 0  # which arm's fixture a frame's truth is (several arms)
        self.time_offset = float(time_offset)
        self.stamp_jitter = float(stamp_jitter)
        self._jitter_rng = np.random.default_rng([seed, day, 0x71E])

    @property
    def depth_noise(self) -> DepthNoiseModel:
        """The BallFinder's noise model for this head's depth (the matcher's per-pixel
        disparity noise, its correlation, and the common-mode term; see docs/vision.md)."""
        return DepthNoiseModel.from_stereo_noise(self.camera.fx, self.noise,
                                                 self.head_preset.typical_misalignment)

    @property
    def finder_params(self) -> dict:
        """BallFinder parameters this head's depth needs besides its noise model (the era
        head's wider foreground fattening moves the continuation ring out; docs/vision.md)."""
        return self.head_preset.finder_params

    # ----- power and clock -------------------------------------------------------------
    def power_cycle(self, day: int) -> None:
        """Switch off and on: the joint offsets are re-drawn for ``day``."""
        self.day = day
        self.truth = drift_offsets(self.as_built, self.seed, day)
        self._rng = np.random.default_rng([self.seed, day, 0x5C0])

    def now(self) -> float:
        return self._t

    def sleep(self, seconds: float) -> None:
        self._advance(max(float(seconds), 0.0))

    def _advance(self, dt: float) -> None:
        self._t += dt
        self.motion_time += dt
        if self.time_scale > 0:
            time.sleep(dt * self.time_scale)

    # ----- motion -------------------------------------------------------------------------
    def actual(self) -> np.ndarray:
        """The true joint angles now (rad)."""
        if self._teleop is not None:
            for m in self._teleop:
                if self._t <= m.t1:
                    return m.at(self._t)
            return self._teleop[-1].q1.copy()
        return self._motion.at(self._t)

    def _move(self, q: np.ndarray, speed: float) -> None:
        if self._teleop is not None and self._t < self._teleop[-1].t1:
            raise RobotError("the robot is under external control (teleoperation)")
        self._teleop = None
        q0 = self.actual()
        duration = float(np.max(np.abs(q - q0))) / speed
        self._motion = Motion(q0, q.copy(), self._t, self._t + duration)

    def wait_settled(self, timeout: float = 60.0) -> None:
        end = self._motion.t1 if self._teleop is None else self._t
        wait = max(end - self._t, 0.0) + self.settle_time
        if wait > timeout:
            raise RobotError(f"the robot did not settle within {timeout:g} s")
        self._advance(wait)

    def stop(self) -> None:
        """Stop where the robot is now and hold that position (a controller's hold; ends a
        teleoperation script)."""
        q = self.actual()
        self._teleop = None
        self._motion = Motion(q, q, self._t, self._t)

    def moving(self, dt: float = 0.05) -> bool:
        """Whether the true joints change over the next ``dt`` s."""
        t = self._t
        try:
            self._t = t + dt
            later = self.actual()
        finally:
            self._t = t
        return bool(np.max(np.abs(later - self.actual())) > 1e-9)

    def start_teleop(self, waypoints: np.ndarray, speed: float = 0.4, dwell: float = 2.0) -> float:
        """Put the robot under external control: it moves through ``waypoints`` (K, J) rad
        at ``speed`` rad/s, pausing ``dwell`` s at each. Returns the script's duration (s)."""
        q = self.actual()
        t = self._t
        script = []
        for w in np.asarray(waypoints, dtype=float):
            w = np.clip(w, self.limits[:, 0], self.limits[:, 1])
            t1 = t + float(np.max(np.abs(w - q))) / speed
            script.append(Motion(q, w, t, t1))
            script.append(Motion(w, w, t1, t1 + dwell))
            q, t = w, t1 + dwell
        self._teleop = script
        return t - self._t

    # ----- sensing ------------------------------------------------------------------------
    def read_joints(self) -> JointReading:
        self._check_alive()
        q = self.actual() + self._rng.normal(0.0, self.encoder_noise, len(self.joint_names))
        return JointReading(stamp=self._t, positions=q)

    def scene(self, q: np.ndarray | None = None) -> Scene:
        """The true scene in the eye frame at joint angles ``q`` (default: now)."""
        q = self.actual() if q is None else np.asarray(q, dtype=float)
        return robot_scene(self.truth, q, self._surroundings, self.target)

    def grab_frame(self) -> Frame:
        self._check_alive()
        self.frames += 1
        t0 = time.perf_counter()
        scene = self.scene()
        if self.stereo:
            left, right, truth = render_stereo_pair(scene, self.rig, self._rng, head=self.head)
            frame = Frame(self._t, None, left, right, source=f"sim frame {self.frames}")
        else:
            depth, truth = render_depth(scene, self.camera, self._rng, self.noise,
                                        head=self.head)
            frame = Frame(self._t, depth, source=f"sim frame {self.frames}")
        frame.stamp = self._t - self.time_offset + (
            self._jitter_rng.normal(0.0, self.stamp_jitter) if self.stamp_jitter > 0 else 0.0)
        frame.truth = {"fixture_center": scene.fixture_center.copy(),
                       "fixture_pixels": truth.fixture_pixels, "exposure": self._t,
                       "joints": self.actual()}
        self.render_time += time.perf_counter() - t0
        return frame

    def _check_alive(self) -> None:
        if self.fail_after_frames is not None and self.frames >= self.fail_after_frames:
            raise RobotError(f"simulated robot stopped answering after {self.frames} frames")
