"""Start-up time of the command line against the interpreter's own start-up.

    .venv/bin/python bench/startup.py [--runs 15] [--compare OTHER/src]

Issue 12's targets: `viscal --help` and `viscal --version` <= 0.3 s, any `viscal CMD --help`
<= 0.5 s on these 2 cores. Every command is timed as a user runs it (the `viscal` console
script beside this interpreter, a fresh process each time), interleaved with
`python -c pass` (the baseline, same run) and `python -c "import numpy"` (what a command
that needs numpy pays at least). Reports the median and the fastest of ``--runs`` runs and
the median's ratio to the baseline's. ``--compare SRC`` times another source tree (e.g. the
main branch's ``src``) the same way, through PYTHONPATH, for a before/after in one run.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from viscal.cli import COMMANDS  # noqa: E402  (light: no numpy)


def _viscal() -> list[str]:
    exe = shutil.which("viscal", path=str(Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "viscal.cli"]


def _time(argv: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} exited with {r.returncode}")
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--compare", metavar="SRC", help="another source tree to time the same way")
    args = ap.parse_args()
    trees = {"this": str(ROOT / "src")}
    if args.compare:
        trees["compare"] = str(Path(args.compare).resolve())
    viscal = _viscal()
    cases = [("python -c pass", [sys.executable, "-c", "pass"]),
             ("python -c 'import numpy'", [sys.executable, "-c", "import numpy"]),
             ("viscal --version", viscal + ["--version"]),
             ("viscal --help", viscal + ["--help"])]
    cases += [(f"viscal {c} --help", viscal + [c, "--help"]) for c in COMMANDS]
    times: dict[tuple[str, str], list[float]] = {}
    for _ in range(args.runs):
        for tree, src in trees.items():
            env = {**os.environ, "PYTHONPATH": src}
            for label, argv in cases:
                if tree != "this" and label.startswith("python"):
                    continue
                times.setdefault((tree, label), []).append(_time(argv, env))
    base = statistics.median(times[("this", "python -c pass")])
    print(f"{args.runs} runs each, interleaved; baseline python -c pass: median "
          f"{base * 1e3:.0f} ms\n")
    head = "| command | median (s) | fastest (s) | median / baseline |"
    if args.compare:
        head += " before: median (s) | before / baseline |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for label, _ in cases:
        t = times[("this", label)]
        row = (f"| `{label}` | {statistics.median(t):.3f} | {min(t):.3f} | "
               f"{statistics.median(t) / base:.1f} |")
        if args.compare:
            c = times.get(("compare", label))
            row += (f" {statistics.median(c):.3f} | {statistics.median(c) / base:.1f} |" if c
                    else " | |")
        print(row)
    worst = max(statistics.median(times[("this", f"viscal {c} --help")]) for c in COMMANDS)
    print(f"\nslowest `viscal CMD --help`: {worst:.3f} s (target 0.5 s); `viscal --version` "
          f"{statistics.median(times[('this', 'viscal --version')]):.3f} s, `viscal --help` "
          f"{statistics.median(times[('this', 'viscal --help')]):.3f} s (target 0.3 s)")


if __name__ == "__main__":
    main()
