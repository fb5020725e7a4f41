"""CLI: ``viscal model show`` and ``viscal model export``."""

from __future__ import annotations

from viscal.report.tables import dh_table, other_parameters
from viscal.robots import load_robot, save_model


def run_show(args) -> int:
    m = load_robot(args.model)
    print(f"{m.name}: {m.description}" if m.description else m.name)
    print()
    print(dh_table(m, "D-H PARAMETERS. ANGLES ARE IN DEGREES AND LENGTHS IN CM."))
    print()
    print("Fixed transforms and fixture (cm, deg):")
    print(other_parameters(m))
    print(f"  fixture radius {m.fixture.radius * 100:.2f} cm")
    print()
    print("Joints (limits in deg): " + ", ".join(
        f"{n} [{lo * 57.29577951308232:.0f}, {hi * 57.29577951308232:.0f}]"
        for n, (lo, hi) in zip(m.joint_names, m.joint_limits)))
    if m.ties:
        print("Designed ties: " + ", ".join(f"{t.follower} = {t.factor:g} * {t.leader}" for t in m.ties))
    return 0


def run_export(args) -> int:
    save_model(load_robot(args.model), args.output)
    print(f"wrote {args.output}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("model", help="show or export a robot model")
    msub = p.add_subparsers(dest="model_command", metavar="ACTION", required=True)
    s = msub.add_parser("show", help="print a model's DH table in the paper's layout")
    s.add_argument("model", help="built-in robot name or model file")
    s.set_defaults(func=run_show)
    e = msub.add_parser("export", help="write a model (e.g. a built-in one) to a YAML file")
    e.add_argument("model")
    e.add_argument("-o", "--output", required=True)
    e.set_defaults(func=run_export)
