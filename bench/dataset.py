"""Speed of reading and writing calibration sets (run on demand).

    .venv/bin/python bench/dataset.py [--rows 10000]

Reports the median of 5 runs of write_set and read_set on a synthetic set with 9 joints,
x, y, z, the fixed columns and 2 quality columns, against the baseline of the standard
library's csv module merely splitting the same file into cells (no conversion, no checks).
"""

import argparse
import csv
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from viscal.dataset import CalibrationSet, read_set, write_set


def median_time(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=10_000)
    n = ap.parse_args().rows
    rng = np.random.default_rng(0)
    names = [f"arm.j{i}" for i in range(7)] + ["neck.yaw", "neck.pitch"]
    cs = CalibrationSet.from_arrays(
        names, rng.uniform(-3, 3, (n, 9)), rng.uniform(-1, 1, (n, 3)),
        valid=rng.random(n) > 0.1, stamp=np.arange(n) * 0.1,
        source=[f"cap,frame {i}" for i in range(n)],
        quality={"n_points": rng.integers(0, 900, n), "rms": rng.random(n)},
        meta={"robot": "bench"})
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "set.csv"
        t_write = median_time(lambda: write_set(path, cs))
        t_read = median_time(lambda: read_set(path, names))
        t_split = median_time(lambda: list(csv.reader(path.open(newline=""))))
    print(f"{n} rows: write_set {t_write * 1000:.0f} ms, read_set {t_read * 1000:.0f} ms, "
          f"csv.reader split only {t_split * 1000:.0f} ms (read_set / split = {t_read / t_split:.1f}x)")


if __name__ == "__main__":
    main()
