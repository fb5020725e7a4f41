"""Command-line glue of board ingestion (:mod:`viscal.capture.boards`): ``viscal ingest BAG
--board BOARD.yaml`` and ``viscal ingest-images JOINTS.csv``. Heavy imports happen when a
command runs."""

from __future__ import annotations

from viscal.errors import VisionError


def _camera(args, required: bool):
    from viscal.vision.camera import load_camera

    if args.camera:
        return load_camera(args.camera)
    if required:
        raise VisionError("give the camera: --camera CAMERA.yaml (our camera file or a ROS "
                          "camera_info YAML)")
    return None


def _model(args):
    from viscal.robots import load_model, load_robot

    return load_model(args.initial) if getattr(args, "initial", None) else load_robot(args.robot)


def _options(args) -> dict:
    return {} if getattr(args, "max_rms", None) is None else {"max_rms_px": args.max_rms}


def run_board_bag(args) -> int:
    """``viscal ingest BAG --board BOARD.yaml``: board samples from an image topic."""
    from viscal.capture.boards import board_poses_from_bag
    from viscal.vision.targets import load_board

    if args.resume:
        raise VisionError("--resume is not supported with --board yet (ingest the bag again)")
    from viscal.capture.cli import _rename

    board = load_board(args.board)
    rep, _ = board_poses_from_bag(args.bag, _model(args), board, args.output,
                                  image_topic=args.image_topic, joint_topic=args.joint_topic,
                                  info_topic=args.info_topic, camera=_camera(args, False),
                                  still_speed=args.still_speed, settle=args.settle,
                                  session=args.session,
                                  rename=_rename(getattr(args, "ros2_config", None)))
    print(f"{rep.joint_messages} joint messages, {rep.still_periods} still periods -> "
          f"{rep.samples} board samples ({rep.valid} valid) in {args.output}, session "
          f"{rep.session}")
    for s in rep.skipped:
        print(f"  skipped: {s}")
    return 0


def run_ingest_images(args) -> int:
    from viscal.capture.boards import detect_images
    from viscal.vision.targets import load_board

    from viscal.capture.boards import read_image_table

    board = load_board(args.board)
    model = _model(args)
    rows = read_image_table(args.table, model.joint_names)
    poses = detect_images(args.table, model, board, _camera(args, True), out=args.output,
                          resume=args.resume, **_options(args))
    done = len(rows) - len(poses)  # resumed: samples already in the set
    rows = rows[done:]
    valid = sum(p.valid for p in poses)
    kept = f" (resumed: {done} already there)" if args.resume else ""
    print(f"{len(poses)} images -> {len(poses)} board samples ({valid} valid) in "
          f"{args.output}{kept}")
    by = {}
    for p in poses:
        if p.valid and p.detector:
            by[p.detector] = by.get(p.detector, 0) + 1
    if len(by) > 1 or (by and board.kind == "chessboard"):
        print("  found by " + ", ".join(f"{name} {n}" for name, n in by.items()))
    for r, p in zip(rows, poses):
        if not p.valid:
            print(f"  {r['name']}: {p.reason}: {p.detail}")
    return 0


def add_board_ingest_args(b) -> None:
    """The options ``viscal ingest`` gets for boards."""
    b.add_argument("--board", metavar="BOARD.yaml",
                   help="measure this board's pose in a colour / mono image topic instead of "
                        "the sphere in depth (docs/vision.md, Board targets)")
    b.add_argument("--image-topic", help="with --board: sensor_msgs/Image topic (mono8, bgr8, "
                                         "rgb8, ...; default: the only one)")


def register_ingest_images(sub) -> None:
    p = sub.add_parser("ingest-images", help="board images and a joints table as a calibration set",
                       description="Detect the board in every image of a joints table (columns: "
                                   "image = file name relative to the table, one column per "
                                   "joint of the model in rad, optional stamp in s) and write "
                                   "a calibration set of 6-D board poses in the camera frame.")
    p.add_argument("table", metavar="JOINTS.csv")
    p.add_argument("--robot", required=True, help="built-in robot name or model file")
    p.add_argument("--board", required=True, metavar="BOARD.yaml")
    p.add_argument("--camera", required=True, metavar="CAMERA.yaml",
                   help="our camera YAML or a ROS camera_info YAML")
    p.add_argument("--max-rms", type=float, metavar="PX",
                   help="largest reprojection RMS of a valid pose (default 2 px)")
    p.add_argument("-o", "--output", required=True, help="calibration set (CSV)")
    p.add_argument("--resume", action="store_true",
                   help="continue an existing set: its samples are the table's first images, "
                        "the rest are detected and appended")
    p.set_defaults(func=run_ingest_images)
