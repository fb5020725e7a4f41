"""CLI: ``viscal model show`` and ``viscal model export``."""

from __future__ import annotations

import sys

# the models, their tables and numpy are imported inside the run functions: `viscal --help`
# and every other command start without them.


def run_show(args) -> int:
    from viscal.kinematics.elements import DHJoint
    from viscal.report.tables import dh_table, group_summary, parameter_table
    from viscal.robots import load_robot

    m = load_robot(args.model)
    print(f"{m.name}: {m.description}" if m.description else m.name)
    if m.meta.get("setup"):
        print("setup " + m.meta["setup"] + "".join(
            f", {role} mount {m.meta[role + '_joint']}" for role in ("camera", "target")
            if m.meta.get(role + "_joint")))
    print()
    if any(isinstance(e, DHJoint) for c in m.chains.values() for e in c.elements):
        print(dh_table(m, "D-H PARAMETERS. ANGLES ARE IN DEGREES AND LENGTHS IN CM."))
        print()
    print("Parameters (cm, deg, %; group = what --free GROUP frees; prior σ: the model's "
          "priors, none = flat):")
    print(parameter_table(m))
    print()
    print("Groups:")
    print(group_summary(m))
    print(f"  fixture radius {m.fixture.radius * 100:.2f} cm")
    print()
    if m.pose_only:
        print("Joint columns (the flange pose each sample reports): " + ", ".join(
            f"{n} ({'m' if n.rsplit('.', 1)[-1] in ('x', 'y', 'z') else 'rad, rotation vector'})"
            for n in m.joint_names))
    else:
        print("Joints (limits in deg): " + ", ".join(
            f"{n} [{lo * 57.29577951308232:.0f}, {hi * 57.29577951308232:.0f}]"
            for n, (lo, hi) in zip(m.joint_names, m.joint_limits)))
    if m.ties:
        print("Designed ties: " + ", ".join(f"{t.follower} = {t.factor:g} * {t.leader}" for t in m.ties))
    return 0


def run_export(args) -> int:
    from viscal.robots import load_robot, save_model

    save_model(load_robot(args.model), args.output)
    print(f"wrote {args.output}")
    return 0


def run_from_urdf(args) -> int:
    from viscal.robots import save_model
    from viscal.robots.urdf import model_from_urdf
    warnings: list[str] = []
    m = model_from_urdf(args.urdf, args.camera_link, args.target_link if len(args.target_link) > 1
                        else args.target_link[0], args.base_link,
                        name=args.name, target_pose=args.target_pose,
                        compliance=args.compliance, vision=not args.no_vision, force=args.force,
                        warnings=warnings, setup=args.setup, camera_joint=args.camera_joint,
                        target_joint=args.target_joint)
    for w in warnings:
        print(f"viscal model from-urdf: warning: {args.urdf}: {w}", file=sys.stderr)
    from viscal.robots.modelfile import check_model
    check_model(m, args.urdf, "the URDF gives a model viscal would refuse")
    save_model(m, args.output)
    print(f"{m.name}: {len(m.joint_names)} joints ({', '.join(m.joint_names)}), "
          f"{m.n_params} parameters, chains from {m.meta['base_link']} -> {args.output}")
    print(f"setup {m.meta['setup']}: " + "; ".join(
        f"{role} mount {_mount_text(m, role)}" for role in ("camera", "target")))
    return 0


def run_from_poses(args) -> int:
    from viscal.robots import save_model
    from viscal.robots.poses import model_from_poses
    m = model_from_poses(args.setup, flange_frame=args.flange_frame, base_frame=args.base_frame,
                         camera_frame=args.camera_frame, target_frame=args.target_frame,
                         name=args.name, target_pose=not args.point_target,
                         vision=not args.no_vision)
    save_model(m, args.output)
    print(f"{m.name}: joint columns {', '.join(m.joint_names)} (the flange pose "
          f"{args.base_frame} -> {args.flange_frame}: m, rotation vector rad), "
          f"{m.n_params} parameters -> {args.output}")
    print(f"setup {m.meta['setup']}: " + "; ".join(
        f"{role} mount {_mount_text(m, role)}" for role in ("camera", "target")))
    return 0


def _mount_text(model, role: str) -> str:
    """The elements whose parameters are group ``role`` (a mount), for a one-line summary."""
    els = list(dict.fromkeys(i.element for i in model.infos if i.group == role))
    return ", ".join(els) if els else "(none)"


def run_to_urdf(args) -> int:
    import yaml

    from viscal.fileio import atomic_write_text
    from viscal.robots import load_robot
    from viscal.robots.urdf import corrections, export_urdf
    m = load_robot(args.model)
    source = args.urdf or m.meta.get("urdf")
    if not source:
        from viscal.errors import ModelError
        if m.pose_only:
            raise ModelError("a pose-only model has no URDF to write into: its mounts go to ROS "
                             "as static transforms (viscal calibrate --tf-yaml FILE)",
                             path=args.model)
        raise ModelError("the model does not name its URDF: give --urdf", path=args.model)
    edited = export_urdf(m, source, args.output, offsets=args.offsets)
    print(f"{len(edited)} joints calibrated ({', '.join(edited) or 'none'}) -> {args.output}")
    compliant = [e.name for s in m.chains.values() for e in s.elements
                 if getattr(e, "compliance", None)]
    if compliant:
        print(f"joint compliance of {', '.join(compliant)} has no URDF element: the URDF carries "
              "the geometry only; " + ("the compliance is in the corrections file" if args.corrections
                                       else "write it with --corrections FILE"))
    if args.corrections:
        atomic_write_text(args.corrections, yaml.safe_dump(
            {"viscal-corrections": 1, "model": m.name, "urdf": str(source),
             "units": "m, rad; compliance rad/(N m), m/N if prismatic",
             "joints": corrections(m)}, sort_keys=False))
        print(f"corrections -> {args.corrections}")
    if args.tf_yaml:
        from viscal.calibrate.mounts import write_tf
        ms = write_tf(args.tf_yaml, m)
        print(f"static transforms of the {' and '.join(ms)} mount{'s' if len(ms) > 1 else ''} "
              f"-> {args.tf_yaml}")
    return 0


def run_convert(args) -> int:
    from viscal.fileio import atomic_write_text
    from viscal.report.tables import dh_table
    from viscal.robots import load_robot, save_model
    from viscal.robots.convert import dh_from_urdf, urdf_from_dh
    m = load_robot(args.model)
    if args.to == "dh":
        out = dh_from_urdf(m)
        save_model(out, args.output)
        print(dh_table(out, f"D-H PARAMETERS OF {m.name} (standard DH). ANGLES ARE IN DEGREES AND "
                            "LENGTHS IN CM."))
        print(f"\nthe same kinematics as {m.name} (checked) -> {args.output}")
    else:
        atomic_write_text(args.output, urdf_from_dh(m))
        print(f"URDF of {m.name} -> {args.output}; back with: viscal model from-urdf {args.output} "
              f"--camera-link {m.head}_camera --target-link {m.arm}_target")
    return 0


def register(sub) -> None:
    p = sub.add_parser("model", help="show or export a robot model")
    msub = p.add_subparsers(dest="model_command", metavar="ACTION", required=True)
    s = msub.add_parser("show", help="print a model's parameters with their groups and priors "
                                      "(and a DH table in the paper's layout)")
    s.add_argument("model", help="built-in robot name or model file")
    s.set_defaults(func=run_show)
    e = msub.add_parser("export", help="write a model (e.g. a built-in one) to a YAML file")
    e.add_argument("model", help="built-in robot name or model file")
    e.add_argument("-o", "--output", required=True, help="model file to write (YAML)")
    e.set_defaults(func=run_export)
    u = msub.add_parser("from-urdf", help="a hand-eye model from a URDF's camera and target links")
    u.add_argument("urdf")
    u.add_argument("--camera-link", required=True, help="link of the camera (optical) frame")
    u.add_argument("--target-link", required=True, action="append",
                   help="link that carries the target; repeat it for several arms sharing the "
                        "camera (their targets: fixture, fixture2, ...)")
    u.add_argument("--base-link", help="a link above both (the chains start at their deepest "
                                        "common ancestor either way)")
    u.add_argument("--setup", choices=("head", "eye-in-hand", "eye-to-hand"), default="head",
                   help="head (default): a camera on a moving head and a target in the hand, every "
                        "fixed joint after a chain's last moving joint its mount; eye-in-hand: the "
                        "camera moves with the arm, the target is fixed; eye-to-hand: the reverse "
                        "(checked against the URDF; one mount joint per chain)")
    u.add_argument("--camera-joint", help="the fixed joint whose origin is the camera's mount "
                                          "(its corrections alone are group camera)")
    u.add_argument("--target-joint", help="the fixed joint whose origin is the target's mount "
                                          "(its corrections alone are group target)")
    u.add_argument("--target-pose", action="store_true",
                   help="the target's full pose is measured (e.g. a chessboard), not only its centre")
    u.add_argument("--no-vision", action="store_true",
                   help="no measurement strain of the camera (group vision: 6 dimensionless "
                        "scales and shears, the first-order effect of its intrinsics being off)")
    u.add_argument("--compliance", action="store_true",
                   help="give every moving joint a gravity-compliance parameter (group "
                        "compliance; torques from the URDF's <inertial> elements)")
    u.add_argument("--name", help="model name")
    u.add_argument("--force", action="store_true",
                   help="write a faithful substitute, with a warning, for doubtful URDF values "
                        "(angles beyond +-2 pi, infinite or empty limits) instead of refusing")
    u.add_argument("-o", "--output", required=True, help="model file (YAML)")
    u.set_defaults(func=run_from_urdf)
    f = msub.add_parser("from-poses", help="a hand-eye model of a pose-only robot: the flange "
                                           "pose each sample reports (no joint angles)")
    f.add_argument("--setup", choices=("eye-in-hand", "eye-to-hand"), required=True,
                   help="eye-in-hand: the camera on the flange, the target fixed; eye-to-hand: "
                        "the camera fixed, the target on the flange")
    f.add_argument("--flange-frame", default="tool0",
                   help="the flange (tool) frame the poses give (default tool0)")
    f.add_argument("--base-frame", default="base_link",
                   help="the robot base frame the poses are in (default base_link)")
    f.add_argument("--camera-frame", default="camera_optical_frame",
                   help="the camera's optical frame (default camera_optical_frame)")
    f.add_argument("--target-frame", default="target",
                   help="the target's (board's) frame (default target)")
    f.add_argument("--point-target", action="store_true",
                   help="the target is a point (a ball's centre), not a measured pose")
    f.add_argument("--no-vision", action="store_true",
                   help="no measurement strain of the camera (group vision)")
    f.add_argument("--name", help="model name")
    f.add_argument("-o", "--output", required=True, help="model file (YAML)")
    f.set_defaults(func=run_from_poses)
    c = msub.add_parser("convert", help="a URDF-joint model as standard DH, or a DH model as URDF")
    c.add_argument("model", help="built-in robot name or model file")
    c.add_argument("--to", choices=("dh", "urdf"), required=True)
    c.add_argument("-o", "--output", required=True, help="model file (--to dh) or URDF (--to urdf)")
    c.set_defaults(func=run_convert)
    t = msub.add_parser("to-urdf", help="write a calibrated URDF model back into its URDF file")
    t.add_argument("model", help="calibrated model file (from viscal calibrate -o)")
    t.add_argument("--urdf", help="the original URDF (default: the one the model came from)")
    t.add_argument("--offsets", choices=("origin", "calibration"), default="origin",
                   help="fold joint offsets into <origin> (default) or write <calibration rising=...>")
    t.add_argument("--corrections", help="also write the corrections (YAML) here")
    t.add_argument("--tf-yaml", metavar="FILE",
                   help="also write the camera and target mounts as static transforms "
                        "(static_transform_publisher arguments, a ROS 2 launch snippet) here")
    t.add_argument("-o", "--output", required=True, help="calibrated URDF")
    t.set_defaults(func=run_to_urdf)
