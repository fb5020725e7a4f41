"""CLI: ``viscal history list | show ID | diff A B | plot | check`` -- the calibration
history -- and ``viscal watch``, continuous calibration (docs/history.md). Exit codes: 0, 2 on bad input or an unusable store, and
:data:`~viscal.history.recorder.DRIFT_EXIT` from ``check --fail-on-drift`` on an alarm."""

from __future__ import annotations

import json
import sys

from viscal.history.recorder import (DRIFT_EXIT, add_db_option, add_drift_options,
                                     add_robot_id_option, drift_lines)
from viscal.history.recorder import finite as _finite


def _dump(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, allow_nan=False, default=_json_default)
    sys.stdout.write("\n")


def _json_default(v):
    import numpy as np
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(type(v).__name__)


def _mm(v) -> str:
    return "-" if v is None else f"{v * 1e3:.2f}"


def _store(args):
    from viscal.history.store import open_store
    return open_store(args.db, create=False)


def run_list(args) -> int:
    from viscal.history.query import list_calibrations
    with _store(args) as st:
        rows = list_calibrations(st, args.robot_id, args.limit, args.mode)
    if args.json:
        _dump(_finite([r.summary() for r in rows]))
        return 0
    print(f"{'id':>6}  {'recorded (UTC)':<19}  {'robot':<16} {'mode':<8} {'free':>4} "
          f"{'train':>7} {'test':>7} {'pred.':>7}   (mean errors, mm)")
    for r in rows:
        s = r.summary()
        print(f"{r.id:>6}  {r.created[:19].replace('T', ' '):<19}  {r.robot:<16} {r.mode:<8} "
              f"{s['n_free']:>4} {_mm(s['train_mean']):>7} {_mm(s['test_mean']):>7} "
              f"{_mm(s['predicted_mean']):>7}")
    return 0


def run_show(args) -> int:
    from viscal.history.query import get
    from viscal.kinematics.elements import DISPLAY
    with _store(args) as st:
        cal = get(st, args.id)
    if args.json:
        _dump(_finite(cal.as_dict()))
        return 0
    s = cal.summary()
    print(f"calibration {cal.id} of {cal.robot}: {cal.mode}, {cal.created} (viscal "
          f"{cal.tool_version}, model {cal.model_name})")
    print(f"  errors (mean, mm): training {_mm(s['train_mean'])}, held-out "
          f"{_mm(s['test_mean'])}, predicted held-out {_mm(s['predicted_mean'])}; "
          f"{cal.n_train} training samples")
    for d in cal.sets:
        print(f"  {d['role']} set {d['sha256'][:12]} ({d['provenance']}, {d['n_samples']} "
              f"samples, first seen as {d['path']})")
    print("  free parameters (display units):")
    for n, p in cal.params.items():
        if p["status"] != "free":
            continue
        scale, unit = DISPLAY[p["kind"]]
        sig = "-" if p["sigma"] is None else f"{p['sigma'] * scale:.3g}"
        print(f"    {n:<32} {p['value'] * scale:>12.5g} +- {sig:<9} {unit}")
    return 0


def _print_diff(rep: dict) -> None:
    from viscal.kinematics.elements import DISPLAY
    h = rep["hand"]
    verdict = "SIGNIFICANT" if rep["significant"] else "not significant"
    chi = "-" if rep["chi2"] is None else f"{rep['chi2']:.2f} on {rep['dof']} dof, p = {rep['p']:.2e}"
    print(f"calibration {rep['b']} against {rep['a']}: {verdict} at alpha {rep['alpha']:g} "
          f"(chi2 {chi})")
    print(f"  effect at the hand over {h['n']} configurations: mean {h['mean'] * 1e3:.3g} mm, "
          f"RMS {h['rms'] * 1e3:.3g} mm, max {h['max'] * 1e3:.3g} mm; of the parameters "
          f"named below: mean {rep['hand_changed']['mean'] * 1e3:.3g} mm")
    if rep["parameters"]:
        print(f"  {'parameter':<32} {'change':>10} {'sigma':>9}  unit   {'z':>6}  hand mm")
    for r in rep["parameters"]:
        scale, unit = DISPLAY[r["kind"]]
        mark = " *" if r["significant"] else ""
        print(f"  {r['name']:<32} {r['change'] * scale:>+10.3g} {r['sigma'] * scale:>9.3g}  "
              f"{unit:<5} {r['z']:>6.1f}  {r['hand_mean'] * 1e3:>7.3g}{mark}")
    if rep["parameters"]:
        print(f"  (* |z| > {rep['z_crit']:.2f}: the Bonferroni bound at alpha {rep['alpha']:g})")


def run_diff(args) -> int:
    from viscal.history.compare import diff
    from viscal.history.query import get
    with _store(args) as st:
        a, b = get(st, args.a), get(st, args.b)
    rep = diff(a, b, args.alpha, args.configs, args.seed)
    if args.json:
        _dump(_finite(rep))
    else:
        _print_diff(rep)
    return 0


def _only_robot(st, robot):
    from viscal.history.query import robot_names
    if robot:
        return robot
    with st.read() as conn:
        names = robot_names(conn)
    if len(names) != 1:
        raise st.error(f"the history has {len(names)} robots ({', '.join(names) or 'none'}): "
                       "name one with --robot-id")
    return names[0]


def run_plot(args) -> int:
    from fnmatch import fnmatch

    from viscal.history.query import series
    with _store(args) as st:
        robot = _only_robot(st, args.robot_id)
        data = series(st, robot)
    if args.params:
        pats = [p.strip() for p in args.params.split(",") if p.strip()]
        data = {n: d for n, d in data.items() if any(fnmatch(n, p) for p in pats)}
        if not data:
            from viscal.history.store import StoreError
            raise StoreError(f"no free parameter of {robot} matches {args.params!r}",
                             path=args.db)
    if args.json or not args.output:
        _dump(_finite({"robot": robot, "units": "SI (m, rad)", "series": data}))
        return 0
    from viscal.history.plot import plot_series
    plot_series(robot, data, args.output)
    print(f"{len(data)} parameters of {robot} over {max(len(d['id']) for d in data.values())} "
          f"calibrations -> {args.output}")
    return 0


def run_check(args) -> int:
    from viscal.history.query import get, list_calibrations
    from viscal.history.recorder import check
    with _store(args) as st:
        robot = _only_robot(st, args.robot_id)
        rows = list_calibrations(st, robot, None, args.mode)
        if not rows:
            raise st.error(f"no {args.mode + ' ' if args.mode else ''}calibration of {robot}")
        cal = get(st, args.id) if args.id else get(st, rows[-1].id)
        rep = check(st, cal, args.drift_mm * 1e-3)
    if rep is None:
        out = {"robot": robot, "b": cal.id, "a": None, "alarm": False, "significant": False,
               "note": "no earlier calibration of the same mode"}
        _dump(out) if args.json else print(f"{robot}: calibration {cal.id} is the first of its "
                                           "mode: nothing to compare")
        return 0
    if args.json:
        _dump(_finite(rep))
    elif rep["alarm"]:
        for line in drift_lines(rep, robot):
            print(f"warning: {line}")
    else:
        why = "not significant" if not rep["significant"] else \
            f"below {args.drift_mm:g} mm at the hand"
        print(f"{robot}: calibration {cal.id} against {rep['a']}: no drift alarm ({why}; "
              f"{rep['effect'] * 1e3:.2g} mm mean at the hand, p = {rep['p']:.2g})")
    return DRIFT_EXIT if rep["alarm"] and args.fail_on_drift else 0


def _pairs(items, what: str, with_time: bool):
    """NAME=VALUE (or NAME=VALUE@T) arguments of the simulator's drift options."""
    from viscal.errors import RobotError
    out = []
    for it in items or []:
        name, eq, rest = it.partition("=")
        try:
            if with_time:
                v, at, t = rest.partition("@")
                if not at:
                    raise ValueError
                out.append((name.strip(), float(v), float(t)))
            else:
                out.append((name.strip(), float(rest)))
        except ValueError:
            form = "NAME=STEP@SECONDS" if with_time else "NAME=RATE"
            raise RobotError(f"{what} must be {form} (SI units), got {it!r}") from None
        if not eq or not name.strip():
            raise RobotError(f"{what} needs a parameter name, got {it!r}")
    return out


def run_watch(args) -> int:
    from viscal.capture.backends import open_robot
    from viscal.capture.backends.options import (ball_finder as _finder,
                                                 head_options as _head_options,
                                                 seed_model as _seed_model)
    from viscal.errors import RobotError
    from viscal.history.watch import sim_changes, watch

    drifts = _pairs(args.sim_drift, "--sim-drift", False)
    jumps = _pairs(args.sim_jump, "--sim-jump", True)
    if args.window < 5:
        raise RobotError(f"--window must be at least 5 samples, got {args.window}")
    driver = open_robot(args.robot, args.sim_seed, args.day, ideal_head=args.ideal_head,
                        **_head_options(args))
    model = _seed_model(args, driver)
    before = None
    if drifts or jumps:
        if not hasattr(driver, "as_built"):
            raise RobotError("--sim-drift and --sim-jump need a simulated robot (sim:...)")
        before = sim_changes(driver, dict(drifts), jumps)
    robot = args.robot_id or model.name
    store = None
    if not args.no_record:
        from viscal.history.store import open_store
        store = open_store(args.db)
    try:
        rep = watch(driver, model, args.output, _finder(driver, model, args), args.duration,
                    window=args.window, record_every=args.record_every, store=store,
                    robot_id=robot, threshold=args.drift_mm * 1e-3, before_poll=before)
    finally:
        if store is not None:
            store.close()
        driver.close()  # a live robot: leave the network
    if args.json:
        _dump(_finite(rep.as_dict()))
    else:
        print(f"{rep.samples} samples ({rep.used} valid) in {args.output}; "
              f"{len(rep.estimates)} window estimates, {len(rep.alarms)} drift alarm(s), "
              f"{len(rep.recorded)} recorded")
        for a in rep.alarms:
            print(f"  alarm at t = {a['t']:.0f} s, sample {a['sample']}: "
                  f"{a['effect'] * 1e3:.2g} mm; joints {', '.join(a['joints']) or '-'}")
    return DRIFT_EXIT if rep.alarms and args.fail_on_drift else 0


def register(sub) -> None:
    p = sub.add_parser("history", help="the calibration history: list, show, diff, plot, check",
                       description="Recorded calibrations (every `viscal calibrate` records "
                                   "unless --no-record): list, show one, test the change "
                                   "between two, plot parameters over time, drift check.")
    hs = p.add_subparsers(dest="history_command", metavar="SUBCOMMAND", required=True)

    ls = hs.add_parser("list", help="calibrations, oldest first")
    add_robot_id_option(ls, "only this robot's calibrations", old_spelling=True)
    ls.add_argument("--mode", help="only this mode (daily, full, ...)")
    ls.add_argument("--limit", type=int, help="only the last N")
    sh = hs.add_parser("show", help="one calibration whole")
    sh.add_argument("id", type=int)
    df = hs.add_parser("diff", help="the change from calibration A to B: significance and "
                                    "effect at the hand")
    df.add_argument("a", type=int)
    df.add_argument("b", type=int)
    pl = hs.add_parser("plot", help="parameters over time with 1-sigma bands (PNG, or JSON data)")
    add_robot_id_option(pl, "needed when the history has several robots", old_spelling=True)
    pl.add_argument("--params", metavar="PATTERNS",
                    help="glob patterns of parameter names, comma-separated (default: all free)")
    pl.add_argument("-o", "--output", help="PNG to write (without: the data as JSON)")
    ck = hs.add_parser("check", help=f"drift alarm: the last calibration against the one "
                                     f"before (exit {DRIFT_EXIT} with --fail-on-drift)")
    add_robot_id_option(ck, "needed when the history has several robots")
    ck.add_argument("--id", type=int, help="check this calibration instead of the last")
    ck.add_argument("--mode", help="compare calibrations of this mode (default: the last's)")
    add_drift_options(ck)
    for q in (df,):
        q.add_argument("--alpha", type=float, default=0.01,
                       help="significance level of the tests (default 0.01)")
        q.add_argument("--configs", type=int, default=500,
                       help="configurations of the workspace sample (default 500)")
        q.add_argument("--seed", type=int, default=0, help="seed of the workspace sample")
    funcs = {ls: run_list, sh: run_show, df: run_diff, pl: run_plot, ck: run_check}
    for q, f in funcs.items():
        add_db_option(q)
        q.add_argument("--json", action="store_true", help="print JSON")
        q.set_defaults(func=f)

    w = sub.add_parser("watch", help="continuous calibration: observe, rolling estimate, drift "
                                     "alarms",
                       description="Observe the robot passively, keep a sliding-window daily "
                                   "calibration with sigma, record it at an interval and "
                                   "alarm on drift (docs/history.md).")
    w.add_argument("--robot", required=True,
                   help="robot backend: sim:<robot> (the simulator) or ros2:ROBOT.yaml (docs/ros2.md)")
    w.add_argument("--initial", help="model file to start from (e.g. the full calibration)")
    w.add_argument("--model", help="model (default: the backend's robot)")
    w.add_argument("--duration", type=float, required=True, help="seconds of robot time")
    w.add_argument("-o", "--output", required=True, help="the observed calibration set (CSV)")
    w.add_argument("--window", type=int, default=40,
                   help="samples in the sliding window (default 40)")
    w.add_argument("--record-every", type=float, default=600.0,
                   help="record the rolling estimate every this many s (default 600)")
    w.add_argument("--no-record", action="store_true", help="record nothing")
    add_robot_id_option(w, "default: the model's name")
    add_db_option(w)
    add_drift_options(w)
    w.add_argument("--seed-error", type=float, default=0.25,
                   help="BallFinder seed error, m (as observe)")
    w.add_argument("--sim-seed", type=int, default=0, help="simulator: as-built seed")
    w.add_argument("--day", type=int, default=0, help="simulator: power cycle")
    w.add_argument("--ideal-head", action="store_true",
                   help="simulator: the ideal stereo head instead of the as-built one; the same "
                        "as --head ideal")
    w.add_argument("--head", choices=("factory", "era", "ideal"),
                   help="simulator: the stereo head preset (default factory; see collect --help)")
    w.add_argument("--sim-drift", action="append", metavar="NAME=RATE",
                   help="simulator: drift a parameter by RATE SI units per s (repeatable)")
    w.add_argument("--sim-jump", action="append", metavar="NAME=STEP@T",
                   help="simulator: step a parameter by STEP (SI) at robot time T s (repeatable)")
    w.add_argument("--json", action="store_true", help="print the watch report as JSON")
    w.set_defaults(func=run_watch)
