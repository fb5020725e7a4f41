"""Small and clustered real data: does ``complete`` (with its model selection) ever lose to
the joint-offset level, and do priors ever lose to none? (on demand)

    .venv/bin/python bench/small_data.py [--draws 10] [--sizes 50,70,100,150] [--jobs 2]

Data: the real TIAGo set (../shared/datasets/tiago-eye-hand, 401 samples, point
measurements of the chessboard origin; see bench/tiago.py). Two kinds of draw:

* ``random N``: N training rows drawn at random from the 401, tested on the other 401 - N;
* ``clusters``: the 401 configurations cut into 10 k-means clusters (joint space, each
  joint scaled by its spread; fixed seed), training on 3 clusters drawn at random and
  testing on the other 7 -- training poses few and clustered, test poses outside them.

In every draw six calibrations: the joint-offset level ``a`` (custom offsets, camera,
target), ``complete`` (the ladder chosen by cross-validation) and ``all`` (complete mode
without the choice: every identifiable parameter), each with the default priors and with
``--no-priors``. Errors: RMS over all test rows of the 3-D position error (mm), no outlier
removal. Reported per kind of draw: the median and the worst of ``complete - a`` (the
issue's target: never worse than +0.5 mm, better in the median) and of ``priors - none``
on the same parameter set (``a``; ``all``: never worse), plus the median errors.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from scipy.cluster.vq import kmeans2

sys.path.insert(0, str(Path(__file__).resolve().parent))

from tiago import DATA, MAP, _strip_pose, rms_error  # noqa: E402

from viscal.calibrate.engine import Options, calibrate_set  # noqa: E402
from viscal.calibrate.selection import select  # noqa: E402
from viscal.capture.importcsv import import_csv, parse_mapping  # noqa: E402
from viscal.errors import CalibrationError  # noqa: E402
from viscal.robots.urdf import model_from_urdf  # noqa: E402

_CACHE = {}
RULE = "both"  # complete mode's choice rule (--rule)


def _load():
    if "data" not in _CACHE:
        model = model_from_urdf(DATA / "tiago_hey5.urdf", "xtion_rgb_optical_frame",
                                "hand_tool_link", target_pose=True)
        data = import_csv(DATA / "palhey5_401.csv", model, parse_mapping(MAP), orientation="rpy")
        _CACHE["data"] = (model, _strip_pose(data))
    return _CACHE["data"]


def draws(kind: str, n_draws: int, seed: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(label, train rows, test rows) of each draw."""
    model, data = _load()
    n = len(data)
    rng = np.random.default_rng(seed)
    out = []
    if kind == "clusters":
        q = data.joint_matrix(model.joint_names)
        z = q / q.std(axis=0)
        _, lab = kmeans2(z, 10, seed=seed, minit="++")
        from itertools import combinations
        combos = list(combinations(range(10), 3))
        for c in rng.choice(len(combos), n_draws, replace=False):
            pick = np.array(combos[c])
            tr = np.flatnonzero(np.isin(lab, pick))
            out.append((f"clusters {sorted(pick.tolist())}", tr, np.setdiff1d(np.arange(n), tr)))
        return out
    size = int(kind)
    for d in range(n_draws):
        tr = np.sort(rng.choice(n, size, replace=False))
        out.append((f"random {size} #{d}", tr, np.setdiff1d(np.arange(n), tr)))
    return out


def run_draw(args) -> dict:
    label, tr_idx, te_idx = args
    model, data = _load()
    tr, te = data.subset(tr_idx), data.subset(te_idx)
    row = {"draw": label, "n_train": len(tr_idx)}
    for level in ("a", "complete", "all"):
        for priors in (True, False):
            key = f"{level}{'' if priors else '-nopriors'}"
            mode = "custom" if level == "a" else "complete"
            sel = select(model, mode, free=["offsets", "camera", "target"] if level == "a" else None)
            try:
                res = calibrate_set(model, tr, mode, sel, Options(priors=priors, choose_by=RULE,
                                                                  choose=level != "all"))
                row[key] = rms_error(res.model, te)
                row[key + ":free"] = res.n_free
                if level == "complete":
                    row[key + ":chosen"] = next((r["level"] for r in res.levels if r["chosen"]), "")
            except CalibrationError as exc:
                row[key] = float("inf")
                row[key + ":error"] = str(exc)
    return row


def summarise(kind: str, rows: list[dict]) -> str:
    mm = lambda v: f"{v * 1000:.1f}"  # noqa: E731
    def diffs(a, b):
        return [r[a] - r[b] for r in rows]
    lines = []
    c_a = diffs("complete", "a")
    p_a = diffs("a", "a-nopriors")
    p_c = diffs("all", "all-nopriors")
    chosen = [r.get("complete:chosen", "") for r in rows]
    lines.append(
        f"| {kind} | {len(rows)} | {mm(statistics.median(r['a'] for r in rows))} | "
        f"{mm(statistics.median(r['complete'] for r in rows))} | "
        f"{mm(statistics.median(c_a))} / **{mm(max(c_a))}** | "
        f"{mm(statistics.median(p_a))} / {mm(max(p_a))} | {mm(statistics.median(p_c))} / {mm(max(p_c))} | "
        f"{mm(statistics.median(r['a-nopriors'] for r in rows))} | "
        f"{mm(statistics.median(r['complete-nopriors'] for r in rows))} | "
        + ", ".join(f"{c} {chosen.count(c)}" for c in sorted(set(chosen))) + " |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--draws", type=int, default=10)
    ap.add_argument("--sizes", default="50,70,100,150")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--kinds", default=None, help="comma list of sizes and 'clusters'")
    ap.add_argument("--rule", default="both", choices=("both", "regions"),
                    help="complete mode's choice rule (Options.choose_by)")
    args = ap.parse_args()
    global RULE
    RULE = args.rule
    kinds = (args.kinds or f"{args.sizes},clusters").split(",")
    print("| draw | n | a (median mm) | complete | complete - a: median / worst | priors - none, a: "
          "median / worst | priors - none, all identifiable | a, no priors | complete, no priors | "
          "complete chose |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    all_rows = {}
    with ProcessPoolExecutor(args.jobs) as pool:
        for kind in kinds:
            rows = list(pool.map(run_draw, draws(kind, args.draws, args.seed)))
            all_rows[kind] = rows
            print(summarise(kind, rows), flush=True)
    print("\nEvery draw (held-out RMS mm: a, complete, a no priors, complete no priors, all, all "
          "no priors; chosen):")
    for kind, rows in all_rows.items():
        for r in rows:
            print(f"  {r['draw']:<24} n={r['n_train']:3d}  " + "  ".join(
                f"{r[k] * 1000:6.1f}" for k in ("a", "complete", "a-nopriors", "complete-nopriors",
                                                "all", "all-nopriors"))
                + f"   {r.get('complete:chosen', '')}")


if __name__ == "__main__":
    main()
