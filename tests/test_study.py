"""The measurement study: trials, resumable results, process pool and Dask, report."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from viscal.errors import DataError
from viscal.study import StudySpec, Task, run_study, run_task
from viscal.study.report import n_for, write_report
from viscal.study.runner import RESULTS, ResultsFile

SMALL = dict(modes=("daily", "full"), ns=(12, 24), reps=1, n_candidates=300, n_test=30, seen="all",
             strategies=("random", "planned"))


def _by_key(results):
    return {r["key"]: r for r in results}


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    spec = StudySpec(**SMALL)
    return spec, run_study(spec, out, jobs=1), out


def test_trial_records_errors_against_truth_and_planned_beats_random_here():
    common = dict(mode="full", noise=0.01, n=24, rep=0, n_candidates=300, n_test=30, seen="all")
    r = run_task(Task(strategy="random", **common))
    p = run_task(Task(strategy="planned", **common))
    for x in (r, p):
        assert x["status"] == "ok", x.get("error")
        assert 0 < x["err_mean"] < 0.05 and x["err_rms"] >= x["err_mean"]
        assert x["heldout_mean"] > x["err_mean"] * 0.5
    assert p["predicted_rms"] < r["predicted_rms"]


def test_only_configurations_the_camera_sees_on_the_true_robot_are_measured():
    from viscal.study import trial
    common = dict(mode="full", noise=0.01, n=40, rep=0, n_candidates=300, n_test=30)
    cam = run_task(Task(strategy="random", **common))
    ideal = run_task(Task(strategy="random", seen="all", **common))
    _, truth = trial._models("robonaut-a", 0, 0, False)
    cs, perm, _ = trial._pool("robonaut-a", 0, 0, 300)
    sees = trial.camera_sees(truth, cs.q[perm[:40]])
    assert cam["status"] == "ok" and ideal["n_seen"] == 40
    # Table I is ~13 cm off the truth: some chosen configurations miss the ball, not all
    assert cam["n_seen"] == int(sees.sum()) and 20 < cam["n_seen"] < 40
    assert cam["err_rms"] != ideal["err_rms"]
    # the camera test itself: the ball pushed out of the image is not seen
    nominal = trial._nominal("robonaut-a")
    q = cs.q[:50].copy()
    assert trial.camera_sees(nominal, q).mean() > 0.8  # candidates of the nominal model
    j = nominal.joint_names.index(next(n for n in nominal.joint_names if "neck" in n))
    q[:, j] += 1.0  # turn the head by 57 deg
    assert trial.camera_sees(nominal, q).mean() < 0.2


def test_staged_trial_calibrates_first_and_plans_the_rest():
    common = dict(mode="full", noise=0.01, n=45, rep=0, n_candidates=400, n_test=30)
    st_ = run_task(Task(strategy="staged", **common))
    rnd = run_task(Task(strategy="random", **common))
    assert st_["status"] == "ok", st_.get("error")
    # the first stage visits a third, or more until enough are seen to calibrate (9 here)
    assert st_["n_first"] >= 9 and st_["n_first_visited"] >= 15
    # planned at a calibrated model, the second stage is seen far more often than random
    assert st_["n_seen"] - st_["n_first"] > 0.9 * (45 - st_["n_first_visited"])
    assert st_["n_seen"] > rnd["n_seen"]


def test_draws_average_independent_noise_and_draw_zero_is_the_single_draw():
    common = dict(mode="full", noise=0.01, n=24, rep=0, n_candidates=300, n_test=30, seen="all")
    one = run_task(Task(strategy="random", **common))
    three = run_task(Task(strategy="random", draws=3, **common))
    assert three["status"] == "ok"
    assert len(three["err_rms_draws"]) == 3 and len(set(three["err_rms_draws"])) == 3
    assert three["err_rms_draws"][0] == pytest.approx(one["err_rms"], rel=1e-12)
    assert three["err_rms"] == pytest.approx(math.sqrt(np.mean(np.square(three["err_rms_draws"]))))


def test_a_folder_of_single_draw_results_refuses_more_draws(tmp_path):
    spec = StudySpec(**{**SMALL, "modes": ("daily",), "ns": (12,)})
    run_study(spec, tmp_path, jobs=1)
    settings_file = tmp_path / "study.json"
    old = json.loads(settings_file.read_text())
    del old["draws"]  # a folder written before draws existed: it used one
    del old["seen"], old["view"]
    settings_file.write_text(json.dumps(old))
    with pytest.raises(DataError, match="draws = 1"):
        run_study(StudySpec(**{**SMALL, "modes": ("daily",), "ns": (12,), "draws": 2}), tmp_path, jobs=1)


def _synthetic(ratio, reps, spread, seed=0):
    """Results whose planned curve is the random one at ratio-times fewer configurations."""
    rng = np.random.default_rng(seed)
    out = []
    for rep in range(reps):
        for strategy, k in (("random", 1.0), ("planned", ratio)):
            for n in (10, 20, 40, 80, 160):
                e = 0.01 / math.sqrt(k * n) * (1 + spread * rng.normal())
                out.append({"key": f"full|0.01|{strategy}|{n}|{rep}", "mode": "full", "noise": 0.01,
                            "strategy": strategy, "n": n, "rep": rep, "status": "ok", "err_mean": e,
                            "heldout_mean": e, "predicted_rms": e})
    return out


def test_ratio_interval_covers_the_true_ratio_and_shrinks_with_repetitions():
    from viscal.study.report import ratio_intervals, ratios, summarise
    wide = ratio_intervals(_synthetic(1.6, 8, 0.1))
    narrow = ratio_intervals(_synthetic(1.6, 64, 0.1))
    for n in (20, 40, 80, 160):
        lo, hi = narrow[("full", 0.01, "planned", n)]
        assert lo < 1.6 < hi
        wlo, whi = wide[("full", 0.01, "planned", n)]
        assert whi - wlo > hi - lo
    exact = _synthetic(1.6, 5, 0.0)
    rows = ratios(summarise(exact), ratio_intervals(exact))
    r = next(x for x in rows if x["n_random"] == 80)
    assert r["ratio"] == pytest.approx(1.6) and r["ratio_p05"] == pytest.approx(1.6)
    assert r["ratio_p95"] == pytest.approx(1.6)


def test_infeasible_trial_is_recorded_not_raised():
    r = run_task(Task("complete", 0.01, "random", 5, 0, n_candidates=300, n_test=30))
    assert r["status"] == "failed" and "equations" in r["error"]


def test_serial_study_writes_every_result_and_a_report(serial):
    spec, results, out = serial
    assert len(results) == len(spec.tasks()) == 8
    assert all(r["status"] == "ok" for r in results)
    rep = write_report(spec, results, out)
    for name in ("summary.csv", "needed.csv", "ratio.csv", "report.md"):
        assert (out / name).stat().st_size > 0
    assert "| 12 |" in rep["text"] and "## full, noise 1 cm per axis" in rep["text"]
    rows = {(r["mode"], r["strategy"], r["n"]): r for r in rep["summary"]}
    assert rows[("full", "random", 24)]["err_median"] < rows[("full", "random", 12)]["err_median"] * 2


def test_interrupted_study_resumes_without_repeating(tmp_path, serial):
    spec, reference, _ = serial
    first = run_study(spec, tmp_path, jobs=1, limit=3)
    assert len(first) == 3
    # a kill in the middle of a write leaves a partial line: it is cut off and redone
    with open(tmp_path / RESULTS, "a") as fh:
        fh.write('{"key": "daily|0.01|random|12|0", "stat')
    done = run_study(spec, tmp_path, jobs=1)
    lines = (tmp_path / RESULTS).read_text().splitlines()
    assert len(lines) == 8 and len({json.loads(x)["key"] for x in lines}) == 8
    ref = _by_key(reference)
    for r in done:  # deterministic: the same numbers as the uninterrupted run
        assert r["err_mean"] == pytest.approx(ref[r["key"]]["err_mean"], rel=1e-9)


def test_a_folder_of_another_study_is_refused(tmp_path):
    run_study(StudySpec(**{**SMALL, "modes": ("daily",), "ns": (12,)}), tmp_path, jobs=1)
    with pytest.raises(DataError, match="seed"):
        run_study(StudySpec(**{**SMALL, "modes": ("daily",), "ns": (12,), "seed": 5}), tmp_path, jobs=1)


def test_corrupt_result_line_is_a_located_error(tmp_path):
    (tmp_path / RESULTS).write_text('{"key": "a"}\nnot json\n{"key": "b"}\n')
    with pytest.raises(DataError, match="line 2"):
        ResultsFile(tmp_path).read()


def test_process_pool_gives_the_serial_results(tmp_path, serial):
    spec, reference, _ = serial
    got = run_study(spec, tmp_path, jobs=2)
    ref = _by_key(reference)
    assert set(_by_key(got)) == set(ref)
    for r in got:
        assert r["err_mean"] == pytest.approx(ref[r["key"]]["err_mean"], rel=1e-9)


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_dask_local_cluster_gives_the_serial_results(tmp_path, serial):
    distributed = pytest.importorskip("distributed")
    spec, reference, _ = serial
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=50) as cluster:
        got = run_study(spec, tmp_path, scheduler=cluster.scheduler_address)
    ref = _by_key(reference)
    assert set(_by_key(got)) == set(ref)
    for r in got:
        assert r["err_mean"] == pytest.approx(ref[r["key"]]["err_mean"], rel=1e-9)


def test_unreachable_scheduler_is_a_one_line_error(tmp_path, capsys):
    pytest.importorskip("distributed")
    from viscal.cli import main
    code = main(["study", "--modes", "daily", "-n", "12", "--reps", "1", "--candidates", "300",
                 "--test", "30", "--scheduler", "tcp://127.0.0.1:9", "-q", "-o", str(tmp_path)])
    assert code == 2
    assert "Dask scheduler" in capsys.readouterr().err


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_cli_in_a_fresh_interpreter_with_a_process_pool(tmp_path):
    """The console entry point as __main__, two worker processes, then --report-only."""
    args = [sys.executable, "-m", "viscal.cli", "study", "--modes", "daily", "-n", "12",
            "--reps", "1", "--candidates", "300", "--test", "30", "-j", "2", "-q", "-o", str(tmp_path)]
    done = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "## daily, noise 1 cm per axis" in done.stdout
    again = subprocess.run([sys.executable, "-m", "viscal.cli", "study", "--report-only", "-o",
                            str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert again.returncode == 0 and "3 results" in again.stdout   # random, planned, staged
    bad = subprocess.run([sys.executable, "-m", "viscal.cli", "study", "--noise", "1", "-o",
                          str(tmp_path / "x")], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


@settings(max_examples=50, deadline=None)
@given(st.floats(0.01, 1.0), st.floats(0.3, 1.2), st.floats(0.0, 1.0))
def test_n_for_is_exact_on_a_power_law(c, power, where):
    ns = np.array([10, 20, 40, 80, 160], float)
    err = c * ns ** -power
    target_n = float(np.exp(np.log(10) + where * (np.log(160) - np.log(10))))
    assert n_for(ns, err, c * target_n ** -power) == pytest.approx(target_n, rel=1e-6)
    assert math.isnan(n_for(ns, err, err[-1] * 0.5))


@pytest.mark.parametrize("kw,flag", [({"jobs": -2}, "--jobs"), ({"limit": -1}, "--limit")])
def test_negative_jobs_or_limit_is_refused(tmp_path, kw, flag):
    from viscal.errors import ViscalError
    with pytest.raises(ViscalError, match=flag):
        run_study(StudySpec(**SMALL), tmp_path / "s", **kw)
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("args,flag", [(["-j", "-2"], "--jobs"), (["--limit", "-1"], "--limit")])
def test_cli_negative_jobs_or_limit_is_one_line_exit_2(tmp_path, capsys, args, flag):
    from viscal.cli import main
    out = tmp_path / "s"
    assert main(["study", "--modes", "daily", "-n", "12", "--reps", "1", "--candidates", "300",
                 "--test", "30", "-q", "-o", str(out), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and flag in err[0]
    assert not (out / RESULTS).exists()


def test_too_few_configurations_for_a_mode_are_refused_up_front(tmp_path, capsys):
    from viscal.cli import main
    from viscal.errors import CalibrationError
    from viscal.study.runner import check_feasible

    spec = StudySpec(modes=("daily", "full"), ns=(3, 12), reps=1, n_candidates=300, n_test=30)
    with pytest.raises(CalibrationError, match="full calibration of 20 parameters needs at least 7"):
        run_study(spec, tmp_path / "s", jobs=1)
    assert not (tmp_path / "s" / RESULTS).exists()
    check_feasible(StudySpec(modes=("daily", "full"), ns=(7,), n_candidates=300))
    with pytest.raises(CalibrationError, match="daily calibration of 10 parameters needs at least 4"):
        check_feasible(StudySpec(modes=("daily",), ns=(3,), n_candidates=300))
    # complete: what is identifiable only the data know; its tasks fail one by one
    check_feasible(StudySpec(modes=("complete",), ns=(3,), n_candidates=300))
    assert main(["study", "--modes", "full", "-n", "3", "-o", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "at least 7" in err[0]


def test_figure_is_written_atomically(serial, tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    import viscal.study.report as report

    spec, results, _ = serial
    writes = []
    real = report.atomic_write_bytes

    def spy(path, data, error=None):
        writes.append((str(path), data[:8]))
        real(path, data, error)
    monkeypatch.setattr(report, "atomic_write_bytes", spy)
    rep = write_report(spec, results, tmp_path)
    png = str(tmp_path / "error_vs_n.png")
    assert rep["plot"] and writes == [(png, b"\x89PNG\r\n\x1a\n")]
    assert (tmp_path / "error_vs_n.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_failed_trials_count_as_worse_than_any_not_as_missing():
    from viscal.study.report import ratios, summarise
    res = _synthetic(1.6, 5, 0.0)
    for r in res:  # the planned sets of 10 mostly fail
        if r["strategy"] == "planned" and r["n"] == 10 and r["rep"] < 3:
            r["status"] = "failed"
            del r["err_mean"]
    rows = {(r["strategy"], r["n"]): r for r in summarise(res)}
    assert rows[("planned", 10)]["err_median"] == math.inf
    # nothing is interpolated from the failed point: the planned N for random 20 is 20
    # (the next N studied), not the 12.5 the exact curves would give
    r = next(x for x in ratios(summarise(res)) if x["n_random"] == 20)
    assert r["n_strategy"] == 20 and not r["reaches_at_smallest_n"]
    assert n_for(np.array([10.0, 20.0]), np.array([math.inf, 0.001]), 0.002) == 20.0
