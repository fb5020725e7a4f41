"""Running a study: tasks in parallel, results appended as they arrive, resumable.

Results go to ``OUT/results.jsonl``, one JSON object per finished task, appended, flushed
and fsynced as each task finishes; the settings to ``OUT/study.json``. Running the same
study again (or after an interruption) skips every task whose key is already in the file,
so an interrupted study resumes where it stopped; a half-written last line (a kill during a
write) is cut off and its task run again. The lists of a study (modes, ns, noises,
strategies, reps) may grow between runs; the settings a result depends on (``FIXED``)
may not.

Executors:

* ``jobs=1``: in this process;
* default: the standard library's ``ProcessPoolExecutor`` on the local cores;
* ``scheduler="HOST:PORT"``: an existing Dask distributed scheduler (``pip install
  'viscal[distributed]'``); its workers need viscal installed. Tasks are plain dicts and
  the trial function lives in an importable module (:mod:`viscal.study.trial`), so
  neither executor pickles anything from ``__main__``; a *script* that calls
  :func:`run_study` must still put that call under ``if __name__ == "__main__":`` because
  process pools that spawn (macOS, Windows, Python >= 3.14, Dask's local clusters)
  re-import the main module in every worker.
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Callable, Iterable

from viscal.errors import CalibrationError, DataError, ViscalError
from viscal.fileio import atomic_write_text
from viscal.study.spec import FIXED, LEGACY, StudySpec, Task
from viscal.study.trial import run_task

RESULTS = "results.jsonl"
SETTINGS = "study.json"


class ResultsFile:
    """The append-only results file of a study folder."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.path = self.folder / RESULTS

    def read(self, repair: bool = False) -> list[dict]:
        if not self.path.exists():
            return []
        data = self.path.read_bytes()
        out = []
        pos = 0
        lines = data.split(b"\n")
        for i, raw in enumerate(lines, start=1):
            last = i == len(lines)
            if not raw.strip():
                pos += len(raw) + 1
                continue
            try:
                rec = json.loads(raw)
                if not isinstance(rec, dict) or "key" not in rec:
                    raise ValueError("not a result record")
            except ValueError:
                if last or (i == len(lines) - 1 and not lines[-1]):
                    if repair:  # an interrupted write: drop the partial line
                        with open(self.path, "r+b") as fh:
                            fh.truncate(pos)
                    break
                raise DataError("not a result record (JSON object with a 'key')", path=str(self.path),
                                line=i) from None
            out.append(rec)
            pos += len(raw) + 1
        return out

    def append(self, fh, rec: dict) -> None:
        fh.write(json.dumps(rec, separators=(",", ":"), allow_nan=True) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def _check_settings(folder: Path, spec: StudySpec) -> None:
    path = folder / SETTINGS
    if path.exists():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise DataError(f"cannot read the study settings: {exc}", path=str(path)) from None
        new = spec.to_dict()
        defaults = {**StudySpec().to_dict(), **LEGACY}  # settings added later
        for k in FIXED:
            if old.get(k, defaults[k]) != new[k]:
                raise DataError(f"this folder holds a study with {k} = {old.get(k, defaults[k])!r}, not {new[k]!r}: "
                                "use another output folder", path=str(path), column=k)
    atomic_write_text(path, json.dumps(spec.to_dict(), indent=2) + "\n", DataError)


def check_feasible(spec: StudySpec) -> None:
    """Refuse up front a study with an N too small for a mode, as ``viscal plan`` does:
    ``daily`` and ``full`` need 3N >= their parameter count (each configuration gives 3
    equations). ``complete`` estimates only what the data identify, which only the data
    know, so it is left to fail per task (recorded as ``failed``)."""
    from viscal.calibrate.selection import select
    from viscal.robots import load_robot

    small = min(spec.ns)
    model = None
    short = []
    for mode in spec.modes:
        if mode == "complete":
            continue
        if model is None:
            model = load_robot(spec.robot)
        f = len(select(model, mode))
        need = -(-f // 3)
        if small < need:
            short.append(f"a {mode} calibration of {f} parameters needs at least {need}")
    if short:
        raise CalibrationError(f"-n {small}: {'; '.join(short)} configurations "
                               "(3 equations each)")


def pending_tasks(spec: StudySpec, done: Iterable[str]) -> list[Task]:
    seen = set(done)
    return [t for t in spec.tasks() if t.key not in seen]


def run_study(spec: StudySpec, out: str | Path, jobs: int | None = None,
              scheduler: str | None = None, limit: int | None = None,
              progress: Callable[[dict, int, int], None] | None = None) -> list[dict]:
    """Run every task of ``spec`` not yet in ``out``; return all results of the spec's tasks.
    ``limit`` stops after that many new tasks (for tests and trial runs); ``jobs`` 0 or
    None uses every core."""
    if jobs is not None and jobs < 0:
        raise ViscalError(f"-j/--jobs must be >= 0 (0 = all cores), got {jobs}")
    if limit is not None and limit < 0:
        raise ViscalError(f"--limit must be >= 0, got {limit}")
    check_feasible(spec)
    folder = Path(out)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DataError(f"cannot create the study folder: {exc.strerror or exc}", path=str(folder)) from None
    _check_settings(folder, spec)
    rf = ResultsFile(folder)
    done = rf.read(repair=True)
    todo = pending_tasks(spec, (r["key"] for r in done if r.get("status") in ("ok", "failed")))
    if limit is not None:
        todo = todo[:limit]
    total = len(todo)
    with open(rf.path, "a", encoding="utf-8") as fh:
        def record(rec: dict, k: int) -> None:
            rf.append(fh, rec)
            if progress:
                progress(rec, k, total)

        payload = [t.to_dict() for t in todo]
        if scheduler and payload:
            _run_dask(scheduler, payload, record)
        elif jobs == 1:
            for k, p in enumerate(payload, start=1):
                record(run_task(p), k)
        elif payload:
            workers = jobs or os.cpu_count() or 1
            with ProcessPoolExecutor(max_workers=workers) as pool:
                futures = [pool.submit(run_task, p) for p in payload]
                try:
                    for k, f in enumerate(as_completed(futures), start=1):
                        record(f.result(), k)
                except BaseException:
                    for f in futures:
                        f.cancel()
                    raise
    keys = {t.key for t in spec.tasks()}
    latest = {}
    for r in rf.read():
        if r["key"] in keys:
            latest[r["key"]] = r
    return list(latest.values())


def _run_dask(address: str, payload: list[dict], record) -> None:
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError:
        raise ViscalError("--scheduler needs Dask distributed: pip install 'viscal[distributed]'") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise ViscalError(f"cannot reach the Dask scheduler at {address!r}: {exc}") from None
    try:
        futures = client.map(run_task, payload, pure=False)
        for k, f in enumerate(dask_completed(futures), start=1):
            record(f.result(), k)
    finally:
        client.close()
