"""CLI: ``viscal study`` -- how many measurements does a calibration need?"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from viscal.errors import CalibrationError, DataError

# the study's modules (numpy, scipy) are imported inside run_study_cmd


def _list(text: str, kind, what: str) -> tuple:
    try:
        return tuple(kind(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise CalibrationError(f"{what} {text!r}: give comma-separated values") from None


def run_study_cmd(args) -> int:
    from viscal.study.report import write_report
    from viscal.study.runner import SETTINGS, ResultsFile, run_study
    from viscal.study.spec import StudySpec

    out = Path(args.output)
    if args.report_only:
        path = out / SETTINGS
        if not path.exists():
            raise DataError("no study here (study.json is missing)", path=str(out))
        spec = StudySpec.from_dict(json.loads(path.read_text(encoding="utf-8")))
        keys = {t.key for t in spec.tasks()}
        results = list({r["key"]: r for r in ResultsFile(out).read() if r["key"] in keys}.values())
    else:
        spec = StudySpec(robot=args.robot, modes=_list(args.modes, str, "--modes"),
                         ns=_list(args.n, int, "-n"), noises=_list(args.noise, float, "--noise"),
                         strategies=_list(args.strategies, str, "--strategies"), reps=args.reps,
                         seed=args.seed, n_candidates=args.candidates, n_test=args.test,
                         criterion=args.criterion, draws=args.draws, seen=args.seen,
                         view=args.view,
                         accuracies=_list(args.accuracy, float, "--accuracy"))
        t0 = time.perf_counter()
        last = [0.0]

        def progress(rec, k, total):
            now = time.perf_counter()
            if args.quiet or (now - last[0] < 5 and k != total):
                return
            last[0] = now
            print(f"  {k}/{total} tasks ({now - t0:.0f} s); last: {rec['key']} {rec['status']}",
                  file=sys.stderr, flush=True)

        results = run_study(spec, out, jobs=args.jobs, scheduler=args.scheduler,
                            limit=args.limit, progress=progress)
    rep = write_report(spec, results, out)
    print(rep["text"])
    bad = [r for r in results if r.get("status") == "error"]
    for r in bad[:3]:
        print(f"viscal study: task {r['key']} raised {r['error']}", file=sys.stderr)
    files = "report.md, summary.csv, needed.csv, ratio.csv" + (", error_vs_n.png" if rep["plot"] else
                                                               " (no matplotlib: no PNG)")
    print(f"{len(results)} results in {out / 'results.jsonl'}; {files}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("study", allow_abbrev=False,
                       help="Monte-Carlo study: error against the number of configurations",
                       description="Simulate, calibrate and evaluate on held-out configurations "
                                   "over the number of configurations, the mode, the noise and "
                                   "random against planned configurations. Results are appended "
                                   "as tasks finish; running again resumes.")
    p.add_argument("--robot", default="robonaut-a", help="built-in robot name or model file")
    p.add_argument("--modes", default="daily,full,complete", help="comma-separated modes")
    p.add_argument("-n", default="10,15,20,30,45,65,100,150,200",
                   help="comma-separated numbers of configurations")
    p.add_argument("--noise", default="0.01", help="comma-separated noise levels, m per axis")
    p.add_argument("--strategies", default="random,planned,staged",
                   help="comma-separated: random, planned, staged, staged-random")
    p.add_argument("--reps", type=int, default=10, help="repetitions (simulated robots)")
    p.add_argument("--seed", type=int, default=0, help="study seed")
    p.add_argument("--candidates", type=int, default=5000, help="candidate pool per repetition")
    p.add_argument("--test", type=int, default=200, help="held-out configurations")
    p.add_argument("--criterion", default="D", type=str.upper, help="planner criterion: D, O3, O5, I")
    p.add_argument("--seen", default="camera", choices=("camera", "all"),
                   help="measure only where the simulated camera sees the ball on the true robot "
                        "(default), or every configuration (an idealisation)")
    p.add_argument("--view", default="full", choices=("full", "central"),
                   help="candidates' field of view: the planner's default, or the capture "
                        "generator's central view (room for the model's error)")
    p.add_argument("--draws", type=int, default=1,
                   help="measurement-noise draws per trial (errors averaged; the plan is made once)")
    p.add_argument("--accuracy", default="0.03,0.02,0.01,0.007,0.005",
                   help="accuracies for the 'configurations needed' table, m")
    p.add_argument("-j", "--jobs", type=int,
                   help="local worker processes (default or 0: all cores; 1: in this process)")
    p.add_argument("--scheduler", help="address of a Dask distributed scheduler (HOST:PORT)")
    p.add_argument("--limit", type=int, help="run at most this many new tasks (>= 0)")
    p.add_argument("--report-only", action="store_true", help="only rewrite the report")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    p.add_argument("-o", "--output", required=True, help="study folder (results, report)")
    p.set_defaults(func=run_study_cmd)
