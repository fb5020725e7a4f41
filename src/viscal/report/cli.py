"""CLI: ``viscal report`` — calibrate a set and write the HTML report (+ PNG figures)."""

from __future__ import annotations


def run_report(args) -> int:
    from viscal.calibrate.engine import Options, calibrate_set
    from viscal.dataset import read_set
    from viscal.report.html import write_report
    from viscal.robots import load_robot_and_initial

    model = load_robot_and_initial(args.robot, args.initial)
    cs = read_set(args.data, model.joint_names)
    res = calibrate_set(model, cs, args.mode, options=Options(loss=args.loss))
    path = write_report(res, cs, args.output, data_path=args.data)
    print(f"report: {path} (figures as PNG beside it); mean error "
          f"{res.before['mean'] * 100:.2f} -> {res.after['mean'] * 100:.2f} cm")
    return 0


def register(sub) -> None:
    from viscal.calibrate.choices import LOSSES, MODES

    p = sub.add_parser("report", help="calibrate a set and write an HTML report with figures",
                       description="Calibrate a set (as viscal calibrate) and write report.html "
                                   "and PNG figures into a folder.")
    p.add_argument("data", help="calibration set (CSV)")
    p.add_argument("--robot", required=True, help="built-in robot name or model file")
    p.add_argument("--initial", help="model file to start from (the previous calibration)")
    p.add_argument("--mode", choices=[m for m in MODES if m != "custom"], default="full")
    p.add_argument("--loss", choices=LOSSES, default="linear")
    p.add_argument("-o", "--output", required=True, help="report folder (created if missing)")
    p.set_defaults(func=run_report)
