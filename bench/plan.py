"""Benchmark of pose planning against issue 7's speed target (run on demand).

    .venv/bin/python bench/plan.py [--repeat 3]

* planning 65 configurations from 5,000 candidates for the full mode of Robonaut Unit A
  (target: under 10 s), broken down into candidate generation, Jacobian blocks and
  identifiability, greedy start, DETMAX exchange and ordering; the same for the other modes
  and criteria;
* the baseline in the same run: one greedy step evaluated with a full determinant per
  candidate (numpy slogdet of every M + J_c^T J_c) against the batched rank-3 determinant
  lemma;
* the plan's predicted error against a random 65 of the same candidates (linear prediction),
  and the limits of any plan from those candidates (efficiency against the certified optimal
  approximate design, smallest possible error, ceiling of the gain over random);
* the approximate design with and without pruning the candidates of negligible weight
  (the baseline: the plain multiplicative algorithm over all candidates).

The measurement study (planned against random, measured by simulation) is ``viscal study``;
its results are in bench/README.md.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from viscal.plan import design
from viscal.plan.candidates import generate
from viscal.plan.planner import PlanOptions, plan
from viscal.robots import load_robot


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    model = load_robot("robonaut-a")
    runs = []
    for k in range(args.repeat):
        p = plan(model, "full", 65, PlanOptions(seed=k))
        runs.append(p.seconds)
    keys = list(runs[0])
    print("full mode, 65 of 5000 candidates, criterion D, median of", args.repeat, "runs (s):")
    for key in keys:
        print(f"  {key:10s} {statistics.median(r[key] for r in runs):.3f}  "
              f"(max {max(r[key] for r in runs):.3f})")
    print(f"  predicted error vs truth at 1 cm: planned {p.predicted.rms_error * 100:.2f} cm, "
          f"random 65 of the same candidates {p.random_predicted.rms_error * 100:.2f} cm")
    print(f"  motion: {p.motion_selected:.1f} rad as selected -> {p.motion_ordered:.1f} rad ordered")

    cands = p.candidates
    for mode in ("daily", "full", "complete"):
        for crit in ("D", "O3", "O5", "I"):
            q = plan(model, mode, 65, PlanOptions(criterion=crit), candidates=cands)
            s = q.seconds
            lim = q.limits
            eff = "" if lim.efficiency is None else f", efficiency {lim.efficiency:.1%}"
            print(f"  {mode:8s} {crit:2s}: selection {s['greedy'] + s['exchange']:.2f} s "
                  f"(jacobian {s['jacobian']:.2f} s, limits {s['bound']:.2f} s), "
                  f"{q.result.exchanges} exchanges, predicted {q.predicted.rms_error * 100:.2f} cm "
                  f"vs random {q.random_predicted.rms_error * 100:.2f} cm, best possible "
                  f"{lim.best_rms_error * 100:.2f} cm{eff}, ceiling {lim.ceiling_at_n:.2f}x at 65 "
                  f"({lim.ceiling:.2f}x as N grows)")

    # baseline: one greedy step by full determinants vs the rank-3 lemma
    from viscal.plan.planner import identifiable_blocks
    from viscal.calibrate.selection import select
    bl = identifiable_blocks(model, select(model, "full"), cands.q)
    blocks = bl.blocks / bl.scale
    m = design.information(blocks[p.candidate_index[:30]]) + 1e-9 * np.eye(blocks.shape[-1])
    t = time.perf_counter()
    direct = np.linalg.slogdet(m[None] + np.einsum("cif,cig->cfg", blocks, blocks))[1]
    t_direct = time.perf_counter() - t
    t = time.perf_counter()
    lemma = design.add_gains_d(np.linalg.inv(m), blocks) + np.linalg.slogdet(m)[1]
    t_lemma = time.perf_counter() - t
    for crit in ("D", "I"):
        t = time.perf_counter()
        plain = design.approximate(blocks, crit, prune=0.0)
        t_plain = time.perf_counter() - t
        t = time.perf_counter()
        pruned = design.approximate(blocks, crit)
        t_pruned = time.perf_counter() - t
        print(f"approximate {crit} design, full, {len(blocks)} candidates: all candidates "
              f"{t_plain:.2f} s ({plain.iterations} iterations, bound {plain.bound:.5g}), pruned "
              f"{t_pruned:.2f} s ({pruned.iterations}, bound {pruned.bound:.5g}; "
              f"{t_plain / t_pruned:.1f}x)")
    print(f"one greedy step over {len(blocks)} candidates, F = {blocks.shape[-1]}: full determinants "
          f"{t_direct * 1e3:.1f} ms, rank-3 lemma {t_lemma * 1e3:.1f} ms ({t_direct / t_lemma:.0f}x); "
          f"max difference {np.max(np.abs(direct - lemma)):.1e}")


if __name__ == "__main__":
    main()
