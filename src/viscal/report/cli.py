"""CLI: ``viscal report`` — calibrate a set and write the HTML report (+ PNG figures).

The parameter selection (``--mode``, ``--free``, ``--fixed``, ``--tie``, ``--params``) and
the held-out samples (``--test``, ``--holdout``) are read by the same code as
``viscal calibrate``'s (:mod:`viscal.calibrate.cli`), and the calibration goes through the
same sanity gates (:func:`viscal.calibrate.gates.calibrate_checked`; ``--force``)."""

from __future__ import annotations


def run_report(args) -> int:
    from viscal.calibrate.cli import (_test_stats, closed_form_check, selection_from_args,
                                      split_from_args)
    import sys

    from viscal.calibrate.engine import Options
    from viscal.calibrate.gates import calibrate_checked
    from viscal.dataset import read_set
    from viscal.report.html import write_report
    from viscal.robots import load_robot_and_initial

    model = load_robot_and_initial(args.robot, args.initial)
    cs = read_set(args.data, model.joint_names)
    from viscal.calibrate.orientations import use_orientations
    model = use_orientations(model, [cs], [args.data],
                             lambda text: print(f"viscal report: note: {text}", file=sys.stderr),
                             args.position_only)
    cs, test = split_from_args(model, cs, args)
    sel = selection_from_args(model, args)

    def say(kind, text):
        print(f"viscal report: {kind}: {text}", file=sys.stderr)

    # the same sanity gates as viscal calibrate (exit 2, nothing written; --force goes on)
    res, warnings = calibrate_checked(model, cs, args.mode, sel,
                                      Options(loss=args.loss, seed=args.seed), force=args.force,
                                      note=lambda text: say("note", text))
    for w in warnings:
        say("warning", f"{w.message} (--force: calibrated anyway)")
    tb = ta = None
    if test is not None:
        tb, ta = _test_stats(model, res, test)
    path = write_report(res, cs, args.output, data_path=args.data,
                        test=None if test is None else (tb, ta), test_set=test,
                        closed_form=closed_form_check(res, cs))
    line = (f"report: {path} (figures as PNG beside it); mean error "
            f"{res.before['mean'] * 100:.2f} -> {res.after['mean'] * 100:.2f} cm")
    if ta is not None:
        line += f", held-out {tb['mean'] * 100:.2f} -> {ta['mean'] * 100:.2f} cm"
    print(line)
    return 0


def register(sub) -> None:
    from viscal.calibrate.choices import LOSSES, MODES
    from viscal.calibrate.cli import add_selection_options

    p = sub.add_parser("report", help="calibrate a set and write an HTML report with figures",
                       description="Calibrate a set (as viscal calibrate) and write report.html "
                                   "and PNG figures into a folder.")
    p.add_argument("data", help="calibration set (CSV)")
    p.add_argument("--robot", required=True, help="built-in robot name or model file")
    p.add_argument("--initial", help="model file to start from (the previous calibration)")
    p.add_argument("--mode", choices=MODES, default="full")
    add_selection_options(p)
    p.add_argument("--test", help="separate test set (CSV): held-out errors and figures")
    p.add_argument("--holdout", type=float, help="fraction of samples held out for testing")
    p.add_argument("--seed", type=int, default=0, help="seed of the holdout split")
    p.add_argument("--loss", choices=LOSSES, default="linear")
    p.add_argument("--position-only", action="store_true",
                   help="as viscal calibrate --position-only")
    p.add_argument("--force", action="store_true",
                   help="report even when a sanity gate refuses the data or the result (as "
                        "viscal calibrate --force); the failures become warnings")
    p.add_argument("-o", "--output", required=True, help="report folder (created if missing)")
    p.set_defaults(func=run_report)
