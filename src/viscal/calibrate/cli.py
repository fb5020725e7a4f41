"""CLI: ``viscal calibrate`` and ``viscal evaluate``."""

from __future__ import annotations

import json
import re
import sys

from viscal.calibrate.choices import LOSSES, MODES, SOLVERS
from viscal.errors import CalibrationError

# numpy, scipy and the engine are imported inside the run functions: `viscal --help`
# and every other command start without them.


def _csv_list(text: str | None) -> list[str]:
    return [t for t in (text or "").split(",") if t.strip()]


def _model(args):
    from viscal.robots import load_robot_and_initial

    return load_robot_and_initial(args.robot, getattr(args, "initial", None))


def _test_stats(model, res, cs):
    """Held-out errors before and after (positions m; with measured orientations also
    their rotation angles, rad, under ``rotation``); with per-session mounts each test row
    uses its session's mount, and a session never seen in training refits its mount first
    (its rows then have no rotation statistics). 'Before' is the model the calibration
    started from (``res.initial``: with an oriented target, its orientation taken from the
    training measurements' mean)."""
    import numpy as np

    from viscal.calibrate.evaluate import distances, rotation_angles, set_targets, stats
    from viscal.calibrate.sessions import test_distances

    idx = np.flatnonzero(cs.valid)
    q = cs.joint_matrix(model.joint_names)[idx]
    y = cs.measured[idx]
    labels = getattr(cs, "sessions", None)
    labels = None if labels is None else np.asarray(labels)[idx]
    t = set_targets(model, cs, idx)
    d_after, tested, refits = test_distances(res, q, y, labels, target=t)
    before = stats(distances(model, q[tested], y[tested],
                             target=None if t is None else t[tested]))
    after = stats(d_after[tested])
    rv = cs.rotations() if res.initial.fixture.oriented else None
    if rv is not None:
        rv = rv[idx]
        before["rotation"] = stats(rotation_angles(res.initial, q[tested], rv[tested]))
        ang = np.full(len(q), np.nan)
        sessions = res.sessions or {}
        if not sessions or labels is None:
            ang[:] = rotation_angles(res.model, q, rv)
        else:
            for lab, vals in sessions.items():
                rows = np.flatnonzero(labels == lab)
                p = res.model.values.copy()
                for n, v in vals.items():
                    p[res.model.index[n]] = v
                ang[rows] = rotation_angles(res.model, q[rows], rv[rows], p)
        after["rotation"] = stats(ang[tested & np.isfinite(ang)])
    if refits:
        after["refit"] = refits
    return before, after


def selection_from_args(model, args):
    """The parameter selection of ``--mode``, ``--free``, ``--fixed``, ``--tie`` and
    ``--params`` (shared by ``calibrate`` and ``report``)."""
    from viscal.calibrate.selection import read_selection_file, select

    from viscal.calibrate.cornercli import split_free
    free = split_free(_csv_list(args.free))[0]  # the camera's intrinsics: the corner stage's
    fixed = _csv_list(getattr(args, "fixed", None))
    ties = list(getattr(args, "tie", None) or [])
    if getattr(args, "params", None):
        spec = read_selection_file(args.params)
        free, fixed, ties = free + spec["free"], fixed + spec["fixed"], ties + spec["ties"]
    return select(model, args.mode, free=free, fixed=fixed, ties=ties)


def split_from_args(model, data, args, ignore=()):
    """(training set, test set or None) from ``--holdout`` or ``--test`` (shared by
    ``calibrate`` and ``report``)."""
    from viscal.dataset import read_set, train_test_split

    holdout = getattr(args, "holdout", None)
    if args.test and holdout:
        raise CalibrationError("give either --holdout or --test, not both")
    if holdout:
        if not 0 < holdout < 1:
            raise CalibrationError(f"--holdout must be a fraction in (0, 1), got {holdout}")
        return train_test_split(data, holdout, seed=args.seed)
    if args.test:
        from viscal.calibrate.inputs import check_set_targets
        test = read_set(args.test, model.joint_names, list(ignore))
        check_set_targets(model, test, test.valid.nonzero()[0])  # file, line and field
        return data, test
    return data, None


def closed_form_check(res, data):
    """The closed-form cross-check (:func:`viscal.calibrate.closedform.cross_check`) of
    calibration ``res`` on its training inliers, or None (no pose measurements, or a setup
    without a closed form)."""
    import numpy as np

    from viscal.calibrate import closedform

    rv = data.rotations() if res.initial.fixture.oriented else None
    if rv is None or res.sessions:
        return None  # per-session mounts: no one mount to compare
    cf = getattr(res, "closed_form", None)  # computed once, before the calibration
    if cf is None:
        ids = np.asarray(res.sample_ids, dtype=int)[np.asarray(res.inliers, bool)]
        q = data.joint_matrix(res.initial.joint_names)[ids]
        cf = closedform.estimate(res.initial, q, data.measured[ids], rv[ids])
    if cf is None:
        return None
    check = closedform.cross_check(cf, res.model)
    if res.rotation:  # the calibration's own training residual, beside the methods'
        d = np.asarray(res.distances_after)[np.asarray(res.inliers, bool)]
        ang = np.asarray(res.rotation["angles_after"])[np.asarray(res.inliers, bool)]
        check["calibrated"] = {"rms_position": float(np.sqrt(np.mean(d ** 2))),
                               "rms_rotation": float(np.sqrt(np.mean(ang ** 2)))}
    return check


def _declared_square(paths, sets) -> float | None:
    """The square (or marker) size (m) the board file named by the first set's ``# board:``
    declares -- resolved against that set's folder -- for the board-scale check's text;
    None when there is none or it cannot be read (the check then prints the scale alone)."""
    import os

    from viscal.errors import ViscalError
    name = sets[0].meta.get("board") if sets and getattr(sets[0], "meta", None) else None
    if not name or not paths:
        return None
    path = name if os.path.isabs(name) else os.path.join(os.path.dirname(paths[0]), name)
    try:
        from viscal.vision.targets import load_board
        b = load_board(path)
    except (ViscalError, OSError):
        return None
    return float(b.square or b.marker) or None


def _row_line(path: str, row: int) -> int | None:
    """The file line of data row ``row`` (from 0) of a calibration-set file: one row per
    line after the ``#`` metadata and the header."""
    try:
        with open(path, encoding="utf-8-sig") as fh:
            for k, line in enumerate(fh, start=1):
                if line.strip() and not line.lstrip().startswith("#"):
                    return k + 1 + row
    except OSError:
        return None
    return None


def _gated(model, data, args, sel, opts, per_session, sets):
    """The calibration with its sanity gates (viscal.calibrate.gates); notes and, with
    --force, the failed gates go to stderr as one line each. A session too small for its
    own mount is pointed at the file and line of its first sample."""
    from viscal.calibrate.gates import calibrate_checked

    def say(kind, text):
        print(f"viscal calibrate: {kind}: {text}", file=sys.stderr)

    try:
        res, warnings = calibrate_checked(model, data, args.mode, sel, opts, force=args.force,
                                          note=lambda text: say("note", text),
                                          per_session=per_session)
    except CalibrationError as exc:
        m = re.search(r"first at sample (\d+)", exc.detail)
        if exc.column != "session" or not m:
            raise
        row = int(m.group(1))
        for cs, path in zip(sets, args.data):
            if row < len(cs):
                raise CalibrationError(exc.detail, path=path, line=_row_line(path, row),
                                       column="session") from None
            row -= len(cs)
        raise
    for w in warnings:
        say("warning", f"{w.message} (--force: calibrated anyway)")
    return res


def run_calibrate(args) -> int:
    from viscal.calibrate.engine import Options
    from viscal.dataset import concat_sets, read_set
    from viscal.report.html import write_report
    from viscal.report.summary import result_dict, result_text
    from viscal.robots import save_model

    from viscal.history.recorder import check_options
    check_options(args)  # a bad --db, --robot-id or --drift-mm fails before the work
    model = _model(args)
    per_session = tuple(_csv_list(args.per_session))
    ignore = _csv_list(args.ignore_column)
    sets = [read_set(path, model.joint_names, ignore) for path in args.data]
    from viscal.calibrate.orientations import use_orientations
    model = use_orientations(model, sets, args.data,
                             lambda text: print(f"viscal calibrate: note: {text}", file=sys.stderr),
                             args.position_only)
    from viscal.calibrate.inputs import check_set_targets
    for cs in sets:  # before they are joined: a bad target name's own file and line
        check_set_targets(model, cs, cs.valid.nonzero()[0])
    files = list(zip(args.data, sets))  # for the history (viscal.history.recorder)
    data = concat_sets(sets, file_sessions=bool(per_session))
    data_path = " + ".join(args.data)
    data, test = split_from_args(model, data, args, ignore)
    if args.holdout:
        sets = []  # rows no longer map to the files' lines
    sel = selection_from_args(model, args)
    if args.no_priors and args.priors:
        raise CalibrationError("give either --priors or --no-priors, not both")
    opts = Options(solver=args.solver, loss=args.loss, reject=not args.no_reject,
                   weights=args.weights,
                   reject_k=args.reject_k, seed=args.seed, priors=not args.no_priors,
                   prior_files=tuple(args.priors or ()), folds=args.folds)
    res = _gated(model, data, args, sel, opts, per_session, sets)
    from viscal.calibrate import cornercli
    res, corner_report = cornercli.run(args, res, data, sel, opts, len(args.data))
    res.board_square = _declared_square(args.data, sets or [data])
    tb = ta = None
    if test is not None:
        tb, ta = _test_stats(model, res, test)
    check = closed_form_check(res, data)
    from viscal.report.targets import target_errors
    by_target = target_errors(res, data, test)  # several arms: each target's errors
    if args.tf_yaml:  # first: it refuses a model whose frames it cannot name, before -o
        from viscal.calibrate.mounts import write_tf
        write_tf(args.tf_yaml, res.model, res.initial)
    if args.output:
        save_model(res.model, args.output)
    if args.report:
        write_report(res, data, args.report, data_path=data_path,
                     test=None if test is None else (tb, ta), test_set=test, closed_form=check)
    from viscal.history.recorder import after_calibrate
    recorded, code = after_calibrate(args, res, files, [(args.test, test)] if args.test else [], ta)
    if args.json:
        out = result_dict(res, tb, ta, closed_form=check, by_target=by_target)
        out["output"] = args.output
        out["tf_yaml"] = args.tf_yaml
        out["history"] = recorded
        if corner_report is not None:
            out["residual"] = corner_report.as_dict()
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        title = {"daily": "D-H PARAMETERS AFTER DAILY CALIBRATION",
                 "full": "D-H PARAMETERS AFTER FULL CALIBRATION"}.get(
            args.mode, f"PARAMETERS AFTER {args.mode.upper()} CALIBRATION")
        print(result_text(res, title, tb, ta, closed_form=check, by_target=by_target))
        if corner_report is not None:
            print("\n" + "\n".join(corner_report.lines()))
        if args.output:
            print(f"\nCalibrated model written to {args.output}")
        if args.tf_yaml:
            print(f"Static transforms of the mounts written to {args.tf_yaml}")
    return code


def run_evaluate(args) -> int:
    import numpy as np

    from viscal.calibrate.evaluate import distances, rotation_angles, set_targets, stats
    from viscal.dataset import read_set
    from viscal.report.tables import error_line, rotation_line

    model = _model(args)
    cs = read_set(args.data, model.joint_names)
    idx = np.flatnonzero(cs.valid)
    q = cs.joint_matrix(model.joint_names)[idx]
    d = distances(model, q, cs.measured[idx], target=set_targets(model, cs, idx))
    st = stats(d)
    rv = cs.rotations() if model.fixture.oriented else None
    ang = None
    if rv is not None:
        ang = rotation_angles(model, q, rv[idx])
        st["rotation"] = stats(ang)
    if args.json:
        per = [{"index": int(i), "error": float(e)} for i, e in zip(idx, d)]
        if ang is not None:
            for row, a in zip(per, ang):
                row["rotation_error"] = float(a)
        json.dump({"robot": model.name, "data": args.data, "errors": st,
                   "n_invalid": int((~cs.valid).sum()), "per_sample": per},
                  sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(error_line(f"{model.name} on {args.data}", st))
        if "rotation" in st:
            print(rotation_line("  rotation error", st["rotation"]))
        elif cs.rotations() is not None:
            print(f"(the set's target orientations are not evaluated: the target of "
                  f"{model.name!r} is a point)")
        if (~cs.valid).any():
            print(f"({int((~cs.valid).sum())} invalid samples not evaluated)")
    return 0


def add_selection_options(p) -> None:
    """``--free``, ``--fixed``, ``--tie``, ``--params`` (shared by calibrate and report)."""
    p.add_argument("--free", help="custom mode: groups and glob patterns to free, comma-separated")
    p.add_argument("--fixed", help="groups or patterns to hold fixed, comma-separated")
    p.add_argument("--tie", action="append", help="custom tie 'follower = [factor*]leader' (repeatable)")
    p.add_argument("--params", help="YAML file with 'free', 'fixed' and 'ties' lists (as the flags)")


def register(sub) -> None:
    p = sub.add_parser("calibrate", help="estimate kinematic parameters from a calibration set",
                       description="Calibrate a robot model on a calibration set (SI units).")
    p.add_argument("data", nargs="+",
                   help="calibration set(s) (CSV); several are calibrated on together (e.g. a "
                        "first collection and the one planned after it)")
    p.add_argument("--robot", required=True, help="built-in robot name or model file")
    p.add_argument("--mode", choices=MODES, default="full")
    p.add_argument("--initial", help="model file to start from (e.g. a previous full calibration)")
    add_selection_options(p)
    p.add_argument("--holdout", type=float, help="fraction of samples held out for testing")
    p.add_argument("--test", help="separate test set (CSV)")
    p.add_argument("--ignore-column", metavar="NAMES",
                   help="columns of the set(s) the model leaves out, comma-separated (e.g. a "
                        "joint it does not have); any other column it does not use is refused")
    p.add_argument("--solver", choices=SOLVERS, default="lm")
    p.add_argument("--loss", choices=LOSSES, default="linear")
    p.add_argument("--weights", choices=("auto", "covariance", "covariance+floor", "floor", "none"),
                   default="auto",
                   help="how samples are weighted: each by its own covariance, its covariance "
                        "plus a noise floor estimated from the data, the floor alone, or none; "
                        "auto (default) takes the one predicting held-out samples best")
    p.add_argument("--no-reject", action="store_true", help="keep gross outliers")
    p.add_argument("--reject-k", type=float, default=8.0,
                   help="outlier threshold: residual distance in robust per-axis standard "
                        "deviations (default 8)")
    p.add_argument("--priors", action="append", metavar="FILE",
                   help="YAML of prior standard deviations (name, glob or group -> sigma, SI "
                        "units, or .inf for none) over the defaults and the model's (repeatable)")
    p.add_argument("--no-priors", action="store_true",
                   help="plain least squares: no priors (parameters the data barely determine "
                        "are then held at their initial values)")
    p.add_argument("--per-session", metavar="GROUPS",
                   help="give each session label of the set(s) its own mount: 'target', "
                        "'camera' or 'target,camera'; robot parameters stay shared")
    p.add_argument("--folds", type=int, default=3,
                   help="k of the cross-validation that predicts the held-out error and "
                        "chooses complete mode's parameters (0: none; default 3)")
    p.add_argument("--seed", type=int, default=0, help="seed of the holdout split and restarts")
    p.add_argument("-o", "--output", help="write the calibrated model (YAML) here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--tf-yaml", metavar="FILE",
                   help="write the calibrated camera and target mounts as static transforms "
                        "(static_transform_publisher arguments, a ROS 2 launch snippet) here")
    p.add_argument("--position-only", action="store_true",
                   help="a set's target orientations (rx, ry, rz) are not used with a model "
                        "whose target is a point (by default the target gets an orientation "
                        "and they are used; either way a line says so)")
    p.add_argument("--force", action="store_true",
                   help="calibrate even when a sanity gate refuses the data or the result "
                        "(units, swapped columns, repeated configurations, condition number, "
                        "residual, nothing estimable); the failures become warnings")
    p.add_argument("--report", metavar="DIR",  # as viscal.report.html.add_report_option
                   help="write an HTML report (report.html + PNG figures) into this folder")
    from viscal.history.recorder import add_options as add_history_options
    add_history_options(p)
    from viscal.calibrate.cornercli import add_options as add_corner_options
    add_corner_options(p)
    p.set_defaults(func=run_calibrate)

    e = sub.add_parser("evaluate", help="distance errors of a model on a calibration set")
    e.add_argument("data")
    e.add_argument("--robot", required=True, help="built-in robot name or model file")
    e.add_argument("--json", action="store_true")
    e.set_defaults(func=run_evaluate)

