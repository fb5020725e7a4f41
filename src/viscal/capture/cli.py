"""CLI: ``viscal collect``, ``viscal observe``, ``viscal remeasure``, ``viscal configs generate``."""

from __future__ import annotations

import argparse
import sys

# viscal.sessions' label rules (SESSION_MAX, SESSION_CHARS), written out so the parser
# needs no numpy; tests/test_sessions.py keeps them equal
SESSION_MAX, SESSION_CHARS = 64, "A-Za-z0-9_.:-"
from viscal.errors import RobotError

# numpy, the capture stages, the robots and the BallFinder are imported inside the run
# functions: `viscal --help` and every other command start without them.

BACKENDS = ("sim:<robot> (the simulator, e.g. sim:robonaut-a), "
            "ros2:<ROBOT.yaml> (a robot over ROS 2; viscal sim ros2 writes one)")
SESSION_HELP = (f"1 to {SESSION_MAX} characters of {SESSION_CHARS}, e.g. the mount or the day; "
                "samples of one session share one target and camera mount")


def open_robot(spec: str, seed: int = 0, day: int = 0, **kw):
    """A robot driver (:class:`~viscal.capture.driver.RobotDriver`) from a backend spec:
    ``sim:<built-in name or model file>`` or ``ros2:<ROBOT.yaml>``
    (:func:`viscal.capture.backends.open_robot`)."""
    from viscal.capture.backends import open_robot as _open

    return _open(spec, seed=seed, day=day, **kw)


def _live_options(args) -> dict:
    """Backend options of collect / observe: ``--record-bag`` (ros2: robots only)."""
    bag = getattr(args, "record_bag", None)
    if bag is None:
        return {}
    if not str(args.robot).startswith("ros2:"):
        raise RobotError("--record-bag records the topics of a ros2: robot; "
                         f"{args.robot!r} has none")
    return {"record_bag": bag}


def _head_options(args) -> dict:
    from viscal.capture.backends.options import head_options
    return head_options(args)


def _seed_model(args, driver):
    from viscal.capture.backends.options import seed_model
    return seed_model(args, driver)


def _finder(driver, model, args):
    from viscal.capture.backends.options import ball_finder
    return ball_finder(driver, model, args)


def _interrupted(path: str, n: int, why: str) -> int:
    print(f"\n{why}; the {n} samples measured so far are in {path}: continue with --resume",
          file=sys.stderr)
    return 2


def configs_target(path: str, meta: dict, given: str | None) -> str | None:
    """The target a configuration file is for: its ``target`` key (written by ``viscal plan``
    and ``configs generate --target`` for a model with several arms), which ``--target``
    may repeat but not contradict."""
    from viscal.errors import DataError

    named = meta.get("target")
    if named is not None and not isinstance(named, str):
        raise DataError(f"'target' must be a fixture name, got {named!r}", path=path,
                        column="target")
    if given is not None and named is not None and given != named:
        raise DataError(f"the configurations are for target {named!r}, not --target {given!r}",
                        path=path, column="target")
    return given if given is not None else named


def run_collect(args) -> int:
    from viscal.capture.active import collect, terminal_progress
    from viscal.capture.configs import read_configs

    driver = open_robot(args.robot, args.sim_seed, args.day, fail_after_frames=args.sim_fail_after,
                        ideal_head=args.ideal_head, **_head_options(args), **_live_options(args))
    try:
        return _collect(args, driver, collect, terminal_progress, read_configs)
    finally:
        driver.close()  # a live robot: hold if moving, leave the network


def _collect(args, driver, collect, terminal_progress, read_configs) -> int:
    model = _seed_model(args, driver)
    q_model, meta = read_configs(args.configs, driver.joint_names)
    target = configs_target(args.configs, meta, args.target)
    done = {"n": 0}

    def show(p):
        done["n"] = p.done
        if not args.quiet:
            terminal_progress(p)
    try:
        prog = collect(driver, model, q_model, args.output, _finder(driver, model, args),
                       resume=args.resume, meta={"configs": args.configs, "backend": args.robot},
                       on_sample=show, session=args.session, target=target)
    except KeyboardInterrupt:
        return _interrupted(args.output, done["n"], "interrupted")
    except RobotError as exc:
        return _interrupted(args.output, done["n"], f"viscal collect: error: {exc}")
    print(f"{prog.done} samples ({prog.valid} valid) in {args.output}, session "
          f"{prog.session}; mean error with the model used for seeding: "
          f"{prog.mean_error * 100:.2f} cm")
    if prog.repeated:
        print("note: configurations with more than one row in the file (all kept): "
              + ", ".join(f"{i} ({n} rows)" for i, n in sorted(prog.repeated.items())))
    print("time: " + ", ".join(f"{k} {v:.1f} s" for k, v in prog.seconds.items()))
    return 0


def run_observe(args) -> int:
    import numpy as np

    from viscal.capture.passive import observe

    driver = open_robot(args.robot, args.sim_seed, args.day, fail_after_frames=args.sim_fail_after,
                        ideal_head=args.ideal_head, **_head_options(args), **_live_options(args))
    try:
        return _observe(args, driver, np, observe)
    finally:
        driver.close()


def _observe(args, driver, np, observe) -> int:
    model = _seed_model(args, driver)
    if hasattr(driver, "start_teleop"):
        # the simulator's stand-in for a teleoperator: random visible poses with pauses
        rng = np.random.default_rng(args.sim_seed + 1000)
        from viscal.sim.truth import sample_configurations
        driver.start_teleop(sample_configurations(model, 200, rng), speed=0.4, dwell=3.0)
    done = {"n": 0, "shown": -1, "t": -1e9}
    terminal = sys.stderr.isatty()

    def show(st):
        done["n"] = st.done
        if args.quiet:
            return
        err = f"{st.mean_error * 100:.2f} cm" if st.errors else "n/a"
        text = (f"t = {driver.now():7.1f} s  {'moving' if st.moving else 'still '}  "
                f"logged {st.done} (valid {st.valid}, skipped as near {st.skipped_near})"
                f"  mean error {err}")
        if terminal:
            sys.stderr.write(f"\r{text}   ")
        elif st.done != done["shown"] or driver.now() - done["t"] >= 10.0:
            # into a log: a plain line per logged sample and every 10 s of robot time
            done["shown"], done["t"] = st.done, driver.now()
            sys.stderr.write(text + "\n")
            sys.stderr.flush()
    try:
        if args.in_motion:
            return _observe_moving(args, driver, model, terminal)
        st = observe(driver, model, args.output, _finder(driver, model, args), args.duration,
                     resume=args.resume, meta={"backend": args.robot}, on_poll=show,
                     session=args.session, target=args.target)
    except KeyboardInterrupt:
        return _interrupted(args.output, done["n"], "interrupted")
    except RobotError as exc:
        return _interrupted(args.output, done["n"], f"viscal observe: error: {exc}")
    if terminal and not args.quiet:
        sys.stderr.write("\n")  # end the status line
    print(f"{st.done} samples ({st.valid} valid) in {args.output}, session {st.session}")
    return 0


def _observe_moving(args, driver, model, terminal) -> int:
    """``observe --in-motion``: frames taken while the robot moves, paired by stamp."""
    from viscal.capture.motion import observe_moving

    st = observe_moving(driver, model, args.output, _finder(driver, model, args),
                        args.duration, period=args.period, max_speed=args.max_speed,
                        max_gap=args.max_gap, resume=args.resume,
                        meta={"backend": args.robot}, session=args.session, target=args.target)
    refused = ", ".join(f"{k} {v}" for k, v in sorted(st.refused.items())) or "none"
    print(f"{st.done} samples ({st.valid} valid) in {args.output}, session {st.session}; "
          f"{st.frames} frames, refused: {refused}; skipped as near: {st.skipped_near}")
    return 0


def _motion_args(p) -> None:
    """``--in-motion`` and its options (observe, ingest)."""
    p.add_argument("--in-motion", action="store_true",
                   help="take samples while the robot moves: each frame paired with the joint "
                        "states interpolated at its stamp, with the joint velocities (dq_*)")
    p.add_argument("--period", type=float, default=0.25,
                   help="--in-motion: seconds between frames (default 0.25)")
    p.add_argument("--max-speed", type=float,
                   help="--in-motion: refuse frames whose fixture moves faster than this in "
                        "the camera frame, m/s (motion blur)")
    p.add_argument("--max-gap", type=float, default=0.1,
                   help="--in-motion: refuse frames in a gap of the joint stream longer than "
                        "this, s (default 0.1)")


def run_remeasure(args) -> int:
    from viscal.capture.active import remeasure

    driver = open_robot(args.robot, args.sim_seed, args.day, ideal_head=args.ideal_head,
                        **_head_options(args))
    try:
        model = _seed_model(args, driver)
        res = remeasure(driver, model, args.data, args.index, _finder(driver, model, args))
    finally:
        driver.close()
    state = "valid" if res.valid else f"invalid ({res.reason})"
    print(f"sample {args.index} re-measured: {state}")
    return 0


def run_generate(args) -> int:
    import numpy as np

    from viscal.capture.configs import write_configs
    from viscal.plan.generate import generate_configs
    from viscal.robots import load_robot

    model = load_robot(args.robot.partition(":")[2] if args.robot.startswith("sim:") else args.robot)
    target = 0 if args.target is None else int(model.target_index([args.target])[0])
    q = generate_configs(model, args.n, np.random.default_rng(args.seed), target=target)
    write_configs(args.output, model.joint_names, q,
                  {"robot": model.name, "generator": f"viscal configs generate -n {args.n} "
                                                     f"--seed {args.seed}",
                   **({} if args.target is None else {"target": args.target})})
    print(f"{len(q)} configurations for {model.name} -> {args.output}")
    return 0


def _sessions_text(sessions) -> str:
    names = list(dict.fromkeys(sessions))
    shown = ", ".join(names[:5]) + (", ..." if len(names) > 5 else "")
    return f"{len(names)} session{'s' if len(names) != 1 else ''} ({shown})"


def run_import_csv(args) -> int:
    from viscal.capture.importcsv import import_csv, parse_mapping
    from viscal.dataset import write_set
    from viscal.robots import load_robot
    model = load_robot(args.robot)
    cs = import_csv(args.foreign, model, parse_mapping(args.map), robot=args.robot,
                    orientation=args.orientation, session=args.session,
                    flange_orientation=args.flange_orientation)
    write_set(args.output, cs)
    pose = (f" with target orientations (read as {cs.meta['imported-orientation']})"
            if cs.rotations() is not None else "")
    if "imported-flange" in cs.meta:
        pose += f", flange poses read as {cs.meta['imported-flange']}"
    labels = "" if cs.sessions is None else f", {_sessions_text(cs.sessions)}"
    print(f"{len(cs)} samples{pose}{labels} -> {args.output}")
    return 0


def run_export_csv(args) -> int:
    from viscal.capture.exportcsv import export_csv
    from viscal.capture.importcsv import parse_mapping
    from viscal.dataset import read_set
    cs = read_set(args.data)
    n = export_csv(cs, args.output, args.orientation, parse_mapping(args.map), args.all)
    print(f"{n} samples of {args.data} -> {args.output}")
    return 0


def run_ingest(args) -> int:
    if args.board:
        from viscal.capture.boardcli import run_board_bag
        return run_board_bag(args)
    from viscal.capture.ingest import ingest_bag
    from viscal.robots import load_model, load_robot
    from viscal.vision.camera import load_camera
    model = load_model(args.initial) if args.initial else load_robot(args.robot)
    stereo = tuple(args.stereo_topics.split(",")) if args.stereo_topics else None
    if stereo is not None and len(stereo) != 2:
        raise RobotError("--stereo-topics takes LEFT,RIGHT")
    rep = ingest_bag(args.bag, model, args.output, joint_topic=args.joint_topic,
                     depth_topic=args.depth_topic, cloud_topic=args.cloud_topic,
                     stereo_topics=stereo, info_topic=args.info_topic,
                     camera=load_camera(args.camera) if args.camera else None,
                     baseline=args.baseline, still_speed=args.still_speed, settle=args.settle,
                     seed_error=args.seed_error, resume=args.resume, session=args.session,
                     rename=_rename(args.ros2_config), noise=_depth_noise(args.ros2_config),
                     in_motion=args.in_motion, period=args.period, max_speed=args.max_speed,
                     max_gap=args.max_gap)
    if args.in_motion:
        refused = ", ".join(f"{k} {v}" for k, v in sorted(rep.refused.items())) or "none"
        print(f"{rep.joint_messages} joint messages -> {rep.samples} samples ({rep.valid} "
              f"valid) in motion in {args.output}, session {rep.session}; refused frames: "
              f"{refused}")
        return 0
    print(f"{rep.joint_messages} joint messages, {rep.still_periods} still periods -> "
          f"{rep.samples} samples ({rep.valid} valid) in {args.output}, session {rep.session}")
    for s in rep.skipped:
        print(f"  skipped: {s}")
    return 0


def _rename(path):
    from viscal.capture.backends.ros2.config import joint_renames  # ingest --ros2-config
    return joint_renames(path)


def _depth_noise(path):
    """The depth camera's noise model a ROBOT.yaml declares (``camera.depth_noise``), or None."""
    if path is None:
        return None
    from viscal.capture.backends.ros2.config import read_robot_config

    cfg = read_robot_config(path)
    if not cfg.depth_noise:
        return None
    from viscal.vision.ballfinder import DepthNoiseModel
    return DepthNoiseModel(**cfg.depth_noise)


def _robot_args(p):
    p.add_argument("--robot", required=True, help=f"robot backend: {BACKENDS}")
    p.add_argument("--model", help="model that seeds the BallFinder (default: the robot's nominal)")
    p.add_argument("--initial", help="model file that seeds the BallFinder (e.g. a calibration)")
    p.add_argument("--sim-seed", type=int, default=0, help="simulator: the as-built robot")
    p.add_argument("--day", type=int, default=0, help="simulator: the power cycle")
    p.add_argument("--ideal-head", action="store_true",
                   help="simulator: the ideal stereo head (its rig exactly the nominal one, "
                        "0.1 px white disparity noise) instead of the as-built one; the same as "
                        "--head ideal")
    p.add_argument("--head", choices=("factory", "era", "ideal"),
                   help="simulator: the stereo head (default factory: a modern as-built "
                        "640x480 head; era: Robonaut Unit A's as of 2003, 320x240 analogue "
                        "video, area-correlation matcher; ideal: exact rig, white noise)")
    p.add_argument("--seed-error", type=float, default=0.25,
                   help="largest expected error of the model's prediction, m (BallFinder search)")
    _target_arg(p)


def _target_arg(p) -> None:
    p.add_argument("--target", help="the fixture measured, for a model with several arms (e.g. "
                                    "left_fixture of robonaut-a+both; default: the primary)")


def _record_arg(p) -> None:
    p.add_argument("--record-bag", metavar="DIR",
                   help="ros2: robots: also write each sample's raw topics (joint states, "
                        "depth frame, CameraInfo) into a new ROS 2 bag folder DIR (MCAP), "
                        "for `viscal ingest` later")


def _session_arg(p) -> None:
    p.add_argument("--session", help=f"session label of this run's samples ({SESSION_HELP}; "
                                     "default: the start time in UTC, YYYYmmddTHHMMSSZ, or "
                                     "with --resume the label of the file's last sample)")


def register(sub) -> None:
    c = sub.add_parser("collect", help="drive the robot through prerecorded configurations")
    _robot_args(c)
    c.add_argument("--configs", required=True, help="configuration file (YAML)")
    c.add_argument("-o", "--output", required=True, help="calibration set (CSV), appended per sample")
    c.add_argument("--resume", action="store_true", help="continue an interrupted collection")
    _session_arg(c)
    c.add_argument("--quiet", action="store_true")
    c.add_argument("--sim-fail-after", type=int, help=argparse.SUPPRESS)
    _record_arg(c)
    c.set_defaults(func=run_collect)

    o = sub.add_parser("observe", help="log samples while something else moves the robot")
    _robot_args(o)
    o.add_argument("--duration", type=float, required=True, help="seconds of robot time")
    o.add_argument("-o", "--output", required=True,
                   help="calibration set (CSV), appended per sample")
    o.add_argument("--resume", action="store_true")
    _session_arg(o)
    o.add_argument("--quiet", action="store_true")
    o.add_argument("--sim-fail-after", type=int, help=argparse.SUPPRESS)
    _motion_args(o)
    o.add_argument("--sim-time-offset", type=float,
                   help="simulator: frames are exposed this many seconds after their stamp")
    o.add_argument("--sim-stamp-jitter", type=float,
                   help="simulator: standard deviation of the frame stamps' jitter, s")
    _record_arg(o)
    o.set_defaults(func=run_observe)

    r = sub.add_parser("remeasure", help="drive to one sample's configuration and measure it again")
    r.add_argument("data")
    r.add_argument("--index", type=int, required=True, help="sample row in the set (from 0)")
    _robot_args(r)
    r.set_defaults(func=run_remeasure)

    i = sub.add_parser("import-csv", help="a foreign CSV table as a calibration set")
    i.add_argument("foreign", help="foreign CSV (a header row; trailing commas are fine)")
    i.add_argument("--robot", required=True, help="built-in robot name or model file")
    i.add_argument("--map", help="set column=foreign column, comma-separated (e.g. x=x1,y=y1,z=z1, "
                                 "qw=w; "
                                 "session=COLUMN takes each row's session label from COLUMN)")
    i.add_argument("--session", help=f"session label for every row ({SESSION_HELP})")
    i.add_argument("--orientation", choices=("rotvec", "rpy", "quaternion", "none"),
                   help="what the foreign orientation holds: rx, ry, rz as a rotation vector or "
                        "roll-pitch-yaw (rad), qx, qy, qz, qw (a quaternion), or none (position "
                        "only); default: from the columns (qx..qw: quaternion, rx..rz: rotation "
                        "vector, neither: none; both: refused)")
    i.add_argument("--flange-orientation", choices=("rotvec", "rpy", "quaternion", "matrix"),
                   help="a pose-only model's flange pose (base -> flange): flange.x, .y, .z (m) "
                        "with flange.rx, .ry, .rz as a rotation vector or roll-pitch-yaw "
                        "(R = Rz(yaw) Ry(pitch) Rx(roll), rad), or flange.qx .. .qw (scalar "
                        "last), or flange.m00 .. flange.m23 (the 4x4 row-major); default: from "
                        "the columns (rx..rz: rotation vector)")
    i.add_argument("-o", "--output", required=True, help="calibration set (CSV)")
    i.set_defaults(func=run_import_csv)

    x = sub.add_parser("export-csv", help="a calibration set as a plain CSV table for other tools")
    x.add_argument("data", help="calibration set (CSV)")
    x.add_argument("--orientation", choices=("quaternion", "rotvec", "rpy", "none"),
                   help="target orientation columns: qx, qy, qz, qw (unit, qw >= 0), rx, ry, rz "
                        "as a rotation vector or roll-pitch-yaw (rad), or none; default: "
                        "quaternion if the set has orientations, else none")
    x.add_argument("--map", help="set column=output column, comma-separated (e.g. qw=w,x=tx)")
    x.add_argument("--all", action="store_true",
                   help="every sample, with valid and reason columns (default: valid ones only)")
    x.add_argument("-o", "--output", required=True, help="CSV table")
    x.set_defaults(func=run_export_csv)

    b = sub.add_parser("ingest", help="a ROS 1 / ROS 2 bag as a calibration set")
    b.add_argument("bag", help="ROS 1 .bag file or ROS 2 bag folder")
    b.add_argument("--robot", required=True, help="built-in robot name or model file")
    b.add_argument("--initial", help="model file that seeds the BallFinder (e.g. a calibration)")
    b.add_argument("--camera", help="camera file (default: the bag's CameraInfo topic)")
    b.add_argument("--joint-topic", help="sensor_msgs/JointState topic (default: any)")
    b.add_argument("--depth-topic", help="depth sensor_msgs/Image topic (32FC1 or 16UC1)")
    b.add_argument("--cloud-topic", help="organised sensor_msgs/PointCloud2 topic")
    b.add_argument("--stereo-topics", help="LEFT,RIGHT rectified mono8 image topics")
    b.add_argument("--info-topic", help="sensor_msgs/CameraInfo topic")
    b.add_argument("--baseline", type=float, help="stereo baseline, m")
    b.add_argument("--still-speed", type=float, default=0.01, help="rad/s below which joints are still")
    b.add_argument("--settle", type=float, default=0.5, help="s a still period must last")
    b.add_argument("--seed-error", type=float, default=0.25, help="BallFinder search radius, m")
    b.add_argument("--ros2-config", metavar="ROBOT.yaml",
                   help="map the robot's joint names to the model's with this ROBOT.yaml's "
                        "joints (e.g. for a bag written by collect --record-bag)")
    b.add_argument("--resume", action="store_true")
    _motion_args(b)
    _session_arg(b)
    b.add_argument("-o", "--output", required=True, help="calibration set (CSV)")
    from viscal.capture.boardcli import add_board_ingest_args, register_ingest_images
    add_board_ingest_args(b)
    b.set_defaults(func=run_ingest)
    register_ingest_images(sub)

    g = sub.add_parser("configs", help="prerecorded configuration sets")
    gs = g.add_subparsers(dest="configs_command", metavar="ACTION", required=True)
    gen = gs.add_parser("generate", help="configurations with the fixture in view, unoccluded")
    gen.add_argument("--robot", required=True, help="built-in robot name or model file")
    gen.add_argument("-n", type=int, default=65, help="number of configurations (default 65)")
    gen.add_argument("--seed", type=int, default=0, help="seed of the random draw")
    _target_arg(gen)
    gen.add_argument("-o", "--output", required=True, help="configuration file to write (YAML)")
    gen.set_defaults(func=run_generate)

