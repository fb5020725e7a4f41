"""Summaries of a measurement study: error against N with spread, configurations needed.

* ``summary.csv`` -- per mode, noise, strategy and N: trials, failures, the median and the
  quartiles / 10-90 % range of the held-out error against the truth (``err_mean`` of each
  trial, m), the median held-out mean distance to the noisy measurements and the median
  predicted RMS error;
* ``needed.csv`` -- per mode, noise, strategy and accuracy: the smallest N whose median
  error is at or below the accuracy (log-log interpolation between the study's Ns; empty
  when no N reaches it);
* ``ratio.csv`` -- per mode, noise and strategy other than random, for each N of the random
  strategy: the N the strategy needs for the same median error, and the ratio (random N /
  its N) with its 90 %
  bootstrap interval (repetitions -- simulated robots with their candidate pools --
  resampled with replacement, the same ones for both strategies, and the ratio recomputed
  from the resampled medians);
* ``report.md`` -- these as text tables; ``error_vs_n.png`` when matplotlib is installed
  (``pip install 'viscal[report]'``), otherwise the CSV files are the plot data.

Lengths in m in the files; the text tables say cm.
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from pathlib import Path

import numpy as np

from viscal.fileio import atomic_write_bytes, atomic_write_text
from viscal.errors import DataError
from viscal.study.spec import STRATEGIES, StudySpec


_HUGE = 1e300   # stands for a failed trial's infinite error inside numpy's interpolation


def _finite(v: np.ndarray) -> np.ndarray:
    return np.where(np.isposinf(v), _HUGE, v)


def _back(x):
    return np.where(np.asarray(x) >= 1e200, math.inf, x)   # any share of a failure


def _quant(v, q):
    return float(_back(np.quantile(_finite(np.asarray(v, float)), q))) if len(v) else float("nan")


def summarise(results: list[dict]) -> list[dict]:
    groups: dict[tuple, list[dict]] = {}
    for r in results:
        groups.setdefault((r["mode"], float(r["noise"]), r["strategy"], int(r["n"])), []).append(r)
    rows = []
    for (mode, noise, strategy, n), rs in sorted(groups.items()):
        ok = [r for r in rs if r.get("status") == "ok"]
        # a calibration that failed (too few measurements) is worse than any that ran: it
        # counts as an infinite error, so the median does not keep only the survivors
        e = np.array([r["err_mean"] for r in ok] + [math.inf] * sum(
            r.get("status") == "failed" for r in rs))
        rows.append({"mode": mode, "noise": noise, "strategy": strategy, "n": n,
                     "trials": len(rs), "failed": len(rs) - len(ok),
                     "err_median": _quant(e, 0.5), "err_q25": _quant(e, 0.25),
                     "err_q75": _quant(e, 0.75), "err_p10": _quant(e, 0.1),
                     "err_p90": _quant(e, 0.9),
                     "err_mean": float(e.mean()) if len(e) else float("nan"),
                     "heldout_median": _quant(np.array([r["heldout_mean"] for r in ok]), 0.5),
                     "seen_median": _quant(np.array([r.get("n_seen", n) for r in ok]), 0.5),
                     "predicted_rms_median": _quant(np.array([r["predicted_rms"] for r in ok]), 0.5)})
    return rows


def n_for(ns: np.ndarray, err: np.ndarray, target: float) -> float:
    """Smallest N whose error reaches ``target``, log-log interpolated; NaN if none does.
    NaN errors (no trials) are skipped; an infinite one (most trials failed) is a point
    that does not reach the target, and nothing is interpolated from it."""
    ok = ~np.isnan(err)
    ns, err = ns[ok], err[ok]
    for i in range(len(ns)):
        if err[i] <= target:
            if i == 0:
                return float(ns[0])  # reached at the smallest N studied: "at most"
            if not np.isfinite(err[i - 1]):
                return float(ns[i])
            x0, x1 = math.log(ns[i - 1]), math.log(ns[i])
            y0, y1 = math.log(err[i - 1]), math.log(err[i])
            if y1 == y0:
                return float(ns[i])
            return float(math.exp(x0 + (math.log(target) - y0) * (x1 - x0) / (y1 - y0)))
    return float("nan")


def _curve(rows, mode, noise, strategy):
    sel = [r for r in rows if r["mode"] == mode and r["noise"] == noise and r["strategy"] == strategy]
    sel.sort(key=lambda r: r["n"])
    return (np.array([r["n"] for r in sel], float), np.array([r["err_median"] for r in sel], float))


def needed(rows: list[dict], accuracies) -> list[dict]:
    out = []
    keys = sorted({(r["mode"], r["noise"], r["strategy"]) for r in rows})
    for mode, noise, strategy in keys:
        ns, err = _curve(rows, mode, noise, strategy)
        for a in accuracies:
            known = err[~np.isnan(err)]
            first_reaches = bool(len(known)) and known[0] <= a
            out.append({"mode": mode, "noise": noise, "strategy": strategy, "accuracy": a,
                        "n_needed": n_for(ns, err, a), "at_most": bool(first_reaches)})
    return out


def _ratio_at(nr, er, npl, epl):
    """Random N / the strategy's N at each random N's error (NaN where it never reaches it)."""
    out = np.full(len(nr), np.nan)
    for i, (n, e) in enumerate(zip(nr, er)):
        if np.isfinite(e):
            m = n_for(npl, epl, e)
            if m == m:
                out[i] = n / m
    return out


def ratio_intervals(results: list[dict], draws: int = 1000, level: float = 0.9,
                    seed: int = 0) -> dict[tuple, tuple[float, float]]:
    """Bootstrap interval of the ratio at each (mode, noise, strategy, random N): repetitions
    resampled with replacement (paired: a repetition is one simulated robot and candidate
    pool for both strategies), medians and ratio recomputed ``draws`` times."""
    by: dict[tuple, dict] = {}
    for r in results:
        if r.get("status") not in ("ok", "failed"):
            continue
        by.setdefault((r["mode"], float(r["noise"])), {})[
            (r["strategy"], int(r["n"]), int(r["rep"]))] = (
                r["err_mean"] if r["status"] == "ok" else math.inf)   # as in summarise
    rng = np.random.default_rng(seed)
    out: dict[tuple, tuple[float, float]] = {}
    for (mode, noise), d in sorted(by.items()):
        reps = sorted({k[2] for k in d})
        grid = {}
        for strategy in sorted({k[0] for k in d}):
            ns = sorted({k[1] for k in d if k[0] == strategy})
            grid[strategy] = (np.array(ns, float), np.array(
                [[d.get((strategy, n, rep), np.nan) for n in ns] for rep in reps]))
        if len(reps) < 2 or "random" not in grid:
            continue
        nr, er = grid["random"]
        for strategy, (npl, epl) in grid.items():
            if strategy == "random":
                continue
            boot = np.empty((draws, len(nr)))
            for b in range(draws):
                pick = rng.integers(0, len(reps), len(reps))
                with np.errstate(all="ignore"), warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN column: NaN
                    boot[b] = _ratio_at(nr, _back(np.nanmedian(_finite(er[pick]), axis=0)),
                                        npl, _back(np.nanmedian(_finite(epl[pick]), axis=0)))
            a = (1 - level) / 2
            for i, n in enumerate(nr):
                v = boot[:, i]
                v = v[np.isfinite(v)]
                if len(v) >= 0.5 * draws:
                    out[(mode, noise, strategy, int(n))] = (float(np.quantile(v, a)),
                                                            float(np.quantile(v, 1 - a)))
    return out


def ratios(rows: list[dict], intervals: dict | None = None) -> list[dict]:
    """For each mode, noise, strategy other than random and random N: the N the strategy
    needs for the same median error, and the ratio random N / its N."""
    intervals = intervals or {}
    out = []
    for mode, noise in sorted({(r["mode"], r["noise"]) for r in rows}):
        nr, er = _curve(rows, mode, noise, "random")
        if not len(nr):
            continue
        others = sorted({r["strategy"] for r in rows if r["mode"] == mode and r["noise"] == noise}
                        - {"random"}, key=_strategy_order)
        for strategy in others:
            npl, epl = _curve(rows, mode, noise, strategy)
            for n, e in zip(nr, er):
                if not np.isfinite(e):
                    continue
                m = n_for(npl, epl, e)
                known = epl[~np.isnan(epl)]
                reached_first = bool(len(known)) and known[0] <= e
                lo, hi = intervals.get((mode, noise, strategy, int(n)), (float("nan"), float("nan")))
                out.append({"mode": mode, "noise": noise, "strategy": strategy, "n_random": int(n),
                            "err_random": float(e), "n_strategy": m,
                            "ratio": n / m if m == m else float("nan"),
                            "ratio_p05": lo, "ratio_p95": hi,
                            "reaches_at_smallest_n": bool(reached_first)})
    return out


def _strategy_order(s: str) -> tuple:
    return (STRATEGIES.index(s) if s in STRATEGIES else len(STRATEGIES), s)


def _csv(rows: list[dict]) -> str:
    if not rows:
        return ""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def _cm(v: float) -> str:
    if v == math.inf:
        return "failed"
    return "–" if not (v == v) else f"{v * 100:.2f}"


_DESCRIBE = {
    "random": "random = the first N of a random permutation of the candidates",
    "planned": "planned = the planner's N of the same candidates, at the model the calibration "
               "starts from",
    "staged": "staged = the first third of the random order, calibrated, and the rest planned "
              "at that calibration",
    "staged-random": "staged-random = the same two stages with the rest drawn at random from "
                     "the candidates the first calibration predicts usable",
}


def text_report(spec: StudySpec, rows, need, rat) -> str:
    strategies = sorted({r["strategy"] for r in rows}, key=_strategy_order)
    seen = getattr(spec, "seen", "all")
    lines = [f"# Measurement study: {spec.robot}, criterion {spec.criterion}, {spec.reps} repetitions"
             f" x {getattr(spec, 'draws', 1)} noise draws",
             "",
             f"Held-out error of the calibrated model against the simulated truth (mean over "
             f"{spec.n_test} held-out configurations, noise-free), median over repetitions "
             "[quartiles], cm. Candidates: "
             f"{spec.n_candidates} usable configurations per repetition ({getattr(spec, 'view', 'full')} "
             "field of view); " + "; ".join(_DESCRIBE.get(x, x) for x in strategies) + ". "
             + ("Only the configurations the simulated camera sees on the true robot are measured."
                if seen == "camera" else "Every chosen configuration is measured (an idealisation)."),
             ""]
    others = [x for x in strategies if x != "random"]
    for mode, noise in sorted({(r["mode"], r["noise"]) for r in rows}):
        head = "| N | " + " | ".join(strategies) + " | " + " | ".join(
            f"random/{x} error" for x in others) + " | measured (median) | failed |"
        lines += [f"## {mode}, noise {noise * 100:g} cm per axis", "", head,
                  "|" + "---|" * (len(strategies) + len(others) + 3)]
        by = {(r["strategy"], r["n"]): r for r in rows if r["mode"] == mode and r["noise"] == noise}

        def cell(r):
            return "–" if r is None else f"{_cm(r['err_median'])} [{_cm(r['err_q25'])}–{_cm(r['err_q75'])}]"

        for n in sorted({r["n"] for r in rows if r["mode"] == mode and r["noise"] == noise}):
            got = [by.get((x, n)) for x in strategies]
            rr = by.get(("random", n))
            qs = []
            for x in others:
                pp = by.get((x, n))
                q = (rr["err_median"] / pp["err_median"]) if rr and pp and pp["err_median"] > 0 else float("nan")
                qs.append(f"{q:.2f}")
            measured = "/".join("–" if r is None or r["seen_median"] != r["seen_median"]
                                else f"{r['seen_median']:.0f}" for r in got)
            failed = "/".join("–" if r is None else str(r["failed"]) for r in got)
            lines.append(f"| {n} | " + " | ".join(cell(r) for r in got) + " | " + " | ".join(qs)
                         + f" | {measured} | {failed} |")
        lines.append("")
        for x in others:
            rs = [r for r in rat if r["mode"] == mode and r["noise"] == noise and r["strategy"] == x]
            if not rs:
                continue
            lines += [f"Configurations for the same median error, random against {x}:", "",
                      f"| random N | its error (cm) | {x} N | ratio | 90 % interval |",
                      "|---|---|---|---|---|"]
            for r in rs:
                first = r["reaches_at_smallest_n"]
                pn = "–" if r["n_strategy"] != r["n_strategy"] else (
                    f"≤ {r['n_strategy']:.0f}" if first else f"{r['n_strategy']:.1f}")
                ratio = "–" if r["ratio"] != r["ratio"] else (
                    f"≥ {r['ratio']:.2f}" if first else f"{r['ratio']:.2f}")
                ci = ("–" if r["ratio_p05"] != r["ratio_p05"] or first
                      else f"{r['ratio_p05']:.2f}–{r['ratio_p95']:.2f}")
                lines.append(f"| {r['n_random']} | {_cm(r['err_random'])} | {pn} | {ratio} | {ci} |")
            lines.append("")
    lines += ["## Configurations needed for a given accuracy (median error against the truth)", "",
              "| mode | noise (cm) | accuracy (cm) | " + " | ".join(f"{x} N" for x in strategies) + " |",
              "|" + "---|" * (3 + len(strategies))]
    by = {(r["mode"], r["noise"], r["accuracy"], r["strategy"]): r for r in need}
    for mode, noise, acc in sorted({(r["mode"], r["noise"], r["accuracy"]) for r in need},
                                   key=lambda k: (k[0], k[1], -k[2])):
        def c(s):
            r = by.get((mode, noise, acc, s))
            if r is None:
                return "–"
            if r["n_needed"] != r["n_needed"]:
                return f"> {max(spec.ns)}"
            return f"≤ {r['n_needed']:.0f}" if r["at_most"] else f"{r['n_needed']:.0f}"
        lines.append(f"| {mode} | {noise * 100:g} | {acc * 100:g} | "
                     + " | ".join(c(x) for x in strategies) + " |")
    return "\n".join(lines) + "\n"


def plot(rows, path: Path) -> bool:
    """error_vs_n.png if matplotlib is available; False otherwise."""
    try:
        import matplotlib
        import matplotlib.ticker
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    combos = sorted({(r["mode"], r["noise"]) for r in rows})
    fig, axes = plt.subplots(1, len(combos), figsize=(4.2 * len(combos), 3.6), squeeze=False)
    for ax, (mode, noise) in zip(axes[0], combos):
        for strategy, colour in (("random", "tab:orange"), ("planned", "tab:blue"),
                                 ("staged", "tab:green"), ("staged-random", "tab:grey")):
            sel = sorted((r for r in rows if r["mode"] == mode and r["noise"] == noise
                          and r["strategy"] == strategy and math.isfinite(r["err_median"])),
                         key=lambda r: r["n"])
            if not sel:
                continue
            n = [r["n"] for r in sel]
            ax.plot(n, [r["err_median"] * 100 for r in sel], "o-", color=colour, label=strategy)
            ax.fill_between(n, [r["err_q25"] * 100 for r in sel], [r["err_q75"] * 100 for r in sel],
                            color=colour, alpha=0.25, lw=0)
            ax.plot(n, [r["err_p90"] * 100 for r in sel], ":", color=colour, lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ns = sorted({r["n"] for r in rows if r["mode"] == mode and r["noise"] == noise})
        ax.set_xticks(ns, [str(n) for n in ns])
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        ax.yaxis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        ax.set_title(f"{mode}, σ = {noise * 100:g} cm")
        ax.set_xlabel("configurations N")
        ax.set_ylabel("held-out error vs truth (cm)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.tight_layout()
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=110)
    finally:
        plt.close(fig)
    atomic_write_bytes(path, buf.getvalue(), DataError)
    return True


def write_report(spec: StudySpec, results: list[dict], folder: str | Path) -> dict:
    folder = Path(folder)
    rows = summarise(results)
    need = needed(rows, spec.accuracies)
    rat = ratios(rows, ratio_intervals(results))
    for name, data in (("summary.csv", rows), ("needed.csv", need), ("ratio.csv", rat)):
        atomic_write_text(folder / name, _csv(data), DataError)
    text = text_report(spec, rows, need, rat)
    atomic_write_text(folder / "report.md", text, DataError)
    png = plot(rows, folder / "error_vs_n.png")
    return {"summary": rows, "needed": need, "ratios": rat, "text": text, "plot": png}
