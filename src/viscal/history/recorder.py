"""What ``viscal calibrate`` does with the history: its options, the recording after the
result is written, and the drift alarm against the robot's previous calibration of the
same mode (a warning on stderr; exit code :data:`DRIFT_EXIT` only with ``--fail-on-drift``)."""

from __future__ import annotations

import argparse
import sys

DRIFT_MM = 2.0   # default alarm threshold: mean predicted target displacement, mm
DRIFT_EXIT = 3   # exit code of a drift alarm with --fail-on-drift


def add_db_option(p) -> None:
    p.add_argument("--db", metavar="PATH|URL",
                   help="history store: an SQLite file or postgresql://user@host/db (default: "
                        "$VISCAL_HISTORY_DB, else $XDG_DATA_HOME/viscal/history.sqlite)")


ROBOT_ID_HELP = "the robot's id in the history"


class _OldRobotIdSpelling(argparse.Action):
    """``--robot ID`` where the history's robot id is meant (``history list``, ``history
    plot`` before they took ``--robot-id``): still accepted for one release, with a one-line
    notice on stderr, because everywhere else ``--robot`` is a model, a built-in robot or a
    backend."""

    def __call__(self, parser, namespace, values, option_string=None):
        shown = values if len(values) <= 40 and values.isprintable() else "ID"
        print(f"{parser.prog}: notice: --robot {shown} means the robot id here; write "
              f"--robot-id {shown} (--robot is a model or backend elsewhere; this spelling "
              "goes in the next release)", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_robot_id_option(p, detail: str, old_spelling: bool = False) -> None:
    """``--robot-id ID``: the history's robot id, in every command that records or reads one
    (``calibrate``, ``watch``, ``history list | plot | check``). ``old_spelling`` also accepts
    the deprecated ``--robot ID`` of ``history list`` and ``plot`` (hidden from --help)."""
    p.add_argument("--robot-id", metavar="ID", help=f"{ROBOT_ID_HELP} ({detail})")
    if old_spelling:
        p.add_argument("--robot", dest="robot_id", metavar="ID", action=_OldRobotIdSpelling,
                       help=argparse.SUPPRESS)


def add_drift_options(p) -> None:
    p.add_argument("--drift-mm", type=float, default=DRIFT_MM,
                   help="drift alarm threshold: mean change of the predicted target over the "
                        f"workspace, mm (default {DRIFT_MM:g}); the change must also be "
                        "statistically significant")
    p.add_argument("--fail-on-drift", action="store_true",
                   help=f"exit with code {DRIFT_EXIT} on a drift alarm (default: a warning, exit 0)")


def add_options(p) -> None:
    """``calibrate``'s history options."""
    g = p.add_argument_group("history (docs/history.md)")
    add_db_option(g)
    g.add_argument("--no-record", action="store_true", help="do not record this calibration")
    add_robot_id_option(g, "default: the model's name")
    add_drift_options(g)


def check_options(args) -> None:
    """``calibrate``'s history options checked before the calibration runs (a bad
    ``--db``, ``--robot-id`` or ``--drift-mm`` fails before anything is computed or
    written); nothing is created."""
    if getattr(args, "no_record", False):
        return
    from viscal.history.compare import check_threshold
    from viscal.history.schema import check_robot_id
    from viscal.history.store import probe
    check_threshold(args.drift_mm * 1e-3)
    if args.robot_id is not None:
        check_robot_id(args.robot_id)
    probe(args.db)


def drift_lines(rep: dict, robot: str) -> list[str]:
    """The warning of a drift alarm, one line per changed parameter after the summary."""
    from viscal.kinematics.elements import DISPLAY
    h = rep["effect"] * 1e3
    lines = [f"drift on {robot} since calibration {rep['a']}: {h:.2g} mm at the hand "
             f"(threshold {rep['threshold'] * 1e3:g} mm), significant (chi2 {rep['chi2']:.1f} "
             f"on {rep['dof']}, p = {rep['p']:.1e}); joints: {', '.join(rep['joints']) or '-'}"]
    for r in sorted((r for r in rep["parameters"] if r["significant"]), key=lambda r: -r["hand_mean"]):
        scale, unit = DISPLAY[r["kind"]]
        lines.append(f"  {r['name']}: {r['change'] * scale:+.3g} {unit} (z = {r['z']:.1f}), "
                     f"{r['hand_mean'] * 1e3:.2g} mm at the hand alone")
    return lines


def check(store, cal, threshold: float) -> dict | None:
    """The drift report of calibration ``cal`` against the robot's previous one of the same
    mode, None when it is the first."""
    from viscal.history.compare import check_threshold, drift
    from viscal.history.query import last_before
    check_threshold(threshold)
    prev = last_before(store, cal, mode=cal.mode)
    return None if prev is None else drift(prev, cal, threshold)


def after_calibrate(args, res, files, test_files=(), test_after=None) -> tuple[dict | None, int]:
    """Record ``res`` (unless ``--no-record``) with its training ``files`` and test
    ``test_files`` ((path, CalibrationSet) pairs), then the drift check. Returns (what to
    add to the JSON output or None, exit code)."""
    if getattr(args, "no_record", False):
        return None, 0
    from viscal.history.query import get
    from viscal.history.record import SetInfo, record
    from viscal.history.store import open_store

    robot = args.robot_id or res.initial.name
    sets = [SetInfo.of_file(p, cs) for p, cs in files]
    sets += [SetInfo.of_file(p, cs, role="test") for p, cs in test_files]
    from viscal.errors import ViscalError
    from viscal.history.store import StoreError
    try:
        with open_store(args.db) as st:
            cid = record(st, res, robot_id=robot, sets=sets, test_after=test_after)
            where = st.where
            try:
                rep = check(st, get(st, cid), args.drift_mm * 1e-3)
            except ViscalError as exc:  # recorded: a comparison that cannot be made is a note
                print(f"viscal calibrate: note: no drift check against the previous "
                      f"calibration: {exc}", file=sys.stderr)
                rep = None
    except StoreError as exc:
        raise StoreError(f"{exc.detail} (the calibration was not recorded: fix the store or "
                         "calibrate with --no-record)", path=exc.path) from None
    print(f"viscal calibrate: recorded as calibration {cid} of {robot} in {where}", file=sys.stderr)
    info = {"id": cid, "robot": robot, "db": where, "drift": None}
    code = 0
    if rep is not None:
        info["drift"] = {k: rep[k] for k in ("a", "significant", "alarm", "joints", "p", "hand",
                                             "effect", "threshold")}
        if rep["alarm"]:
            for line in drift_lines(rep, robot):
                print(f"viscal calibrate: warning: {line}", file=sys.stderr)
            code = DRIFT_EXIT if args.fail_on_drift else 0
    from viscal.history.cli import _finite
    return _finite(info), code
