"""CLI: ``viscal simulate`` -- a calibration set from the simulated robot's kinematics."""

from __future__ import annotations

import argparse
import math
import sys

from viscal.errors import CalibrationError

# numpy, the simulator and the models are imported inside the functions: `viscal --help`
# and every other command start without them.


def simulate_set(robot: str, n: int, noise: float, seed: int, day: int, sample_seed: int,
                 outliers: float = 0.0, targets: list[str] | None = None):
    """(nominal model, true model for that day, CalibrationSet) of ``n`` samples.

    ``seed`` fixes the as-built errors, ``day`` the joint offsets (a power cycle),
    ``sample_seed`` the configurations and noise. A fraction ``outliers`` of the samples
    get a gross error of 10-40 cm in a random direction (a wrong detection).

    A model with several arms: ``n`` samples of each of ``targets`` (fixture names;
    default every target), the other arms parked as in a collection
    (:func:`viscal.plan.generate.park`), and the set's ``target`` column says which
    fixture each sample measures."""
    import numpy as np

    from viscal.dataset import CalibrationSet
    from viscal.robots import load_robot
    from viscal.sim.truth import as_built, drift_offsets, measure, sample_configurations

    if n < 1:
        raise CalibrationError(f"-n must be at least 1, got {n}")
    if noise < 0 or not math.isfinite(noise):
        raise CalibrationError(f"--noise must be a non-negative length in m, got {noise}")
    if not 0 <= outliers < 1:
        raise CalibrationError(f"--outliers must be a fraction in [0, 1), got {outliers}")
    nominal = load_robot(robot)
    several = len(nominal.fixtures) > 1
    if targets and not several:
        raise CalibrationError(f"--target: {robot} has one target ({nominal.fixture.name}); "
                               "--target is for a model with several arms")
    names = list(dict.fromkeys(targets or [f.name for f in nominal.fixtures]))
    t_index = nominal.target_index(names)  # an unknown name is a ModelError naming the targets
    truth = drift_offsets(as_built(nominal, seed), seed, day)
    rng = np.random.default_rng([sample_seed, 0xC0F])
    if several:
        from viscal.plan.generate import park

        q = np.concatenate([park(truth, sample_configurations(truth, n, rng, target=int(k)), int(k))
                            for k in t_index])
        t = np.repeat(t_index, n)
        y = truth.predict(q, target=t).points + rng.normal(0.0, noise, size=(len(q), 3))
        n = len(q)
    else:
        q = sample_configurations(truth, n, rng)
        y = measure(truth, q, noise, rng)
    k = int(round(outliers * n))
    if k:
        bad = rng.choice(n, k, replace=False)
        direction = rng.normal(size=(k, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        y[bad] += direction * rng.uniform(0.10, 0.40, size=(k, 1))
    meta = {"robot": robot, "generator": "viscal simulate (kinematic)", "seed": str(seed),
            "day": str(day), "sample-seed": str(sample_seed), "noise": f"{noise:g} m per axis",
            "outliers": f"{outliers:g}"}
    cs = CalibrationSet.from_arrays(nominal.joint_names, q, y, meta=meta,
                                    source=[f"sim:{seed}:{day}:{sample_seed}:{i}" for i in range(n)],
                                    targets=np.array(names, dtype=object)[np.repeat(
                                        np.arange(len(names)), len(q) // len(names))]
                                    if several else None)
    return nominal, truth, cs


def run_simulate(args) -> int:
    from viscal.calibrate.evaluate import distances, stats
    from viscal.dataset import write_set
    from viscal.report.tables import error_line
    from viscal.robots import save_model

    import numpy as np

    nominal, truth, cs = simulate_set(args.robot, args.n, args.noise, args.seed, args.day,
                                      args.sample_seed, args.outliers, args.target)
    write_set(args.output, cs)
    if args.truth:
        save_model(truth, args.truth)
    q = cs.joints
    print(f"{len(cs)} samples of simulated {args.robot} (seed {args.seed}, day {args.day}, "
          f"sample seed {args.sample_seed}, noise {args.noise * 100:g} cm per axis) -> {args.output}")
    if cs.targets is None:
        print(error_line("  nominal model error", stats(distances(nominal, q, cs.measured))))
        return 0
    t = nominal.target_index(cs.targets)
    for k in dict.fromkeys(t.tolist()):
        rows = t == k
        pred = nominal.predict(q[rows], target=k).points
        d = np.linalg.norm(pred - cs.measured[rows], axis=1)
        print(error_line(f"  nominal model error, {nominal.fixtures[k].name}", stats(d)))
    return 0


def register(sub) -> None:
    p = sub.add_parser("simulate", help="simulate a calibration set (kinematic simulator)",
                       description="Simulate a robot whose kinematics differ from nominal and "
                                   "write what its eyes would measure.")
    p.add_argument("--robot", default="robonaut-a", help="built-in robot name or model file")
    p.add_argument("-n", type=int, default=67, help="number of configurations")
    p.add_argument("--noise", type=float, default=0.01, help="measurement noise, m per axis")
    p.add_argument("--seed", type=int, default=0, help="the simulated robot's as-built errors")
    p.add_argument("--day", type=int, default=0, help="power cycle: re-draws the joint offsets")
    p.add_argument("--sample-seed", type=int, default=0, help="configurations and noise")
    p.add_argument("--outliers", type=float, default=0.0, help="fraction of gross outliers")
    p.add_argument("--target", action="append", metavar="NAME",
                   help="several arms: simulate this target's fixture (repeatable; default "
                        "every target, -n samples each, the other arms parked)")
    p.add_argument("-o", "--output", required=True, help="calibration set to write (CSV)")
    p.add_argument("--truth", help="also write the true model (YAML)")
    p.set_defaults(func=run_simulate)
    register_sim(sub)


def run_sim_ros2(args) -> int:
    import os

    import numpy as np

    from viscal.capture.backends.ros2 import require_cyclonedds
    from viscal.capture.backends.ros2.config import write_robot_config
    from viscal.sim.robot import SimRobot
    from viscal.sim.truth import sample_configurations

    require_cyclonedds()
    from viscal.capture.backends.ros2.simnode import SimNode, sim_config

    if not args.max_speed > 0 or not math.isfinite(args.max_speed):
        raise CalibrationError(f"--max-speed must be a positive speed in rad/s, got {args.max_speed}")
    robot = SimRobot(args.robot, seed=args.seed, day=args.day, max_speed=args.max_speed,
                     head=args.head, time_offset=args.time_offset,
                     stamp_jitter=args.stamp_jitter)
    spec = os.path.abspath(args.robot) if os.path.exists(args.robot) else args.robot
    cfg = sim_config(robot, spec, args.config_out)
    write_robot_config(args.config_out, cfg)
    print(f"viscal sim ros2: wrote {args.config_out} (use --robot ros2:{args.config_out})",
          file=sys.stderr, flush=True)
    if args.teleop:
        rng = np.random.default_rng(args.seed + 1000)
        script = robot.start_teleop(sample_configurations(robot.nominal, 200, rng), speed=0.4,
                                    dwell=3.0)
        print(f"viscal sim ros2: teleoperation script of {script:.0f} s", file=sys.stderr)
    node = SimNode(robot, cfg, joint_rate=args.joint_rate, fps=args.fps,
                   freeze_joints_after=args.freeze_joints_after,
                   freeze_camera_after=args.freeze_camera_after, in_motion=args.in_motion)
    try:
        st = node.run(args.duration)
    except KeyboardInterrupt:
        st = node.stats
    print(f"viscal sim ros2: {st.joint_states} joint states, {st.frames} frames, "
          f"{st.commands} commands ({st.refused} refused, {st.holds} holds)", file=sys.stderr)
    return 0


def register_sim(sub) -> None:
    g = sub.add_parser("sim", help="the simulated robot as a live robot (ROS 2)")
    gs = g.add_subparsers(dest="sim_command", metavar="ACTION", required=True)
    r = gs.add_parser("ros2", help="run the simulated robot as a ROS 2 robot over DDS",
                      description="Write the ROBOT.yaml that `--robot ros2:ROBOT.yaml` reads, "
                                  "then run the simulated robot as a DDS participant speaking "
                                  "ROS 2 (domain from ROS_DOMAIN_ID; DDS on loopback only "
                                  "unless CYCLONEDDS_URI is set, and the ROBOT.yaml says "
                                  "local: true so that the other side does the same) until "
                                  "interrupted.")
    r.add_argument("--robot", default="robonaut-a", help="built-in robot name or model file")
    r.add_argument("--config-out", required=True, help="ROBOT.yaml to write")
    r.add_argument("--seed", type=int, default=0, help="the simulated robot's as-built errors")
    r.add_argument("--day", type=int, default=0, help="power cycle: re-draws the joint offsets")
    r.add_argument("--teleop", action="store_true",
                   help="move along the teleoperation script (for viscal observe)")
    r.add_argument("--max-speed", type=float, default=0.6, help="speed limit, rad/s")
    r.add_argument("--fps", type=float, default=10.0, help="most depth frames per second")
    r.add_argument("--joint-rate", type=float, default=50.0, help="joint states per second")
    r.add_argument("--head", choices=("factory", "era", "ideal"), default="factory",
                   help="the simulated stereo head (era: 320x240, fast enough to render in motion)")
    r.add_argument("--in-motion", action="store_true",
                   help="render and publish frames while the arm moves too")
    r.add_argument("--time-offset", type=float, default=0.0,
                   help="frames are exposed this many seconds after their header stamp")
    r.add_argument("--stamp-jitter", type=float, default=0.0,
                   help="standard deviation of the frame stamps' jitter, s")
    r.add_argument("--duration", type=float, help="stop after this many seconds (default: never)")
    r.add_argument("--freeze-joints-after", type=int, help=argparse.SUPPRESS)
    r.add_argument("--freeze-camera-after", type=int, help=argparse.SUPPRESS)  # frames
    r.set_defaults(func=run_sim_ros2)
