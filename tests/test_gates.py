"""Sanity gates of the calibration: each refuses what the fault campaign found passing."""

import dataclasses
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from viscal.calibrate import gates
from viscal.calibrate.engine import Options, calibrate
from viscal.calibrate.evaluate import distances
from viscal.calibrate.selection import select
from viscal.dataset import CalibrationSet, write_set
from viscal.robots import load_robot
from viscal.sim.truth import as_built, measure, sample_configurations

VISCAL = shutil.which("viscal", path=str(Path(sys.executable).parent)) or "viscal"


@pytest.fixture(scope="module")
def robot():
    return load_robot("robonaut-a")


@pytest.fixture(scope="module")
def truth(robot):
    return as_built(robot, 0)


@pytest.fixture(scope="module")
def clean(truth):
    rng = np.random.default_rng(11)
    q = sample_configurations(truth, 67, rng)
    return q, measure(truth, q, 0.01, rng)


def _set(robot, q, y):
    return CalibrationSet.from_arrays(robot.joint_names, q, y, meta={"robot": robot.name})


def _swap_rows(y, fraction, seed):
    """A ``fraction`` of the measurements moved to other rows (a mixed-up log)."""
    rng = np.random.default_rng(seed)
    k = rng.choice(len(y), int(fraction * len(y)), replace=False)
    out = y.copy()
    out[k] = y[rng.permutation(k)]
    return out


def test_clean_data_pass_every_gate(robot, clean):
    q, y = clean
    assert gates.check_data(robot, q, y, len(select(robot, "full"))) == []
    res, warnings = gates.calibrate_checked(robot, _set(robot, q, y), "full",
                                            select(robot, "full"), Options())
    assert warnings == [] and res.loss == "linear" and res.message == ""
    assert gates.check_result(res, q) == []


@given(st.integers(1, 6), st.integers(1, 5), st.floats(0, 0.4e-3))
@settings(max_examples=30, deadline=None)
def test_distinct_configurations_counts_repeats_once(n, reps, jitter):
    base = np.random.default_rng(n).uniform(-2, 2, (n, 7)) * 1.000123  # off the 1 mrad grid
    q = np.repeat(base, reps, axis=0)
    q = q + np.random.default_rng(reps).uniform(-jitter, jitter, q.shape)
    # a jitter below half the tolerance may straddle a rounding edge: at most doubles
    assert n <= gates.distinct_configurations(q) <= n * min(reps, 2 ** 7)
    assert gates.distinct_configurations(base) == n
    assert gates.distinct_configurations(np.repeat(base[:1], 67, axis=0)) == 1


@pytest.mark.parametrize("scale, unit", [(10, "decimetres"), (100, "centimetres"),
                                         (1000, "millimetres"), (1 / 0.3048, "feet")])
def test_units_gate_names_the_likely_unit(robot, clean, scale, unit):
    q, y = clean
    f = gates.check_units(robot.predict(q).points, y * scale)
    assert f.gate == "units" and unit in f.message and "metres" in f.message
    assert gates.check_units(robot.predict(q).points, y) is None


def test_decimetres_estimate_nothing_and_are_refused(robot, clean):
    q, y = clean
    # what happened before the gates: without priors nothing is estimated; with them the
    # priors decide every parameter -- either way nothing is the data's
    res = calibrate(robot, q, y * 10, "full", options=Options(priors=False))
    assert res.n_free == 0 and res.after["rms"] > 5
    assert [f.gate for f in gates.check_result(res, q)] == ["estimable"]
    res = calibrate(robot, q, y * 10, "full")
    assert res.after["rms"] > 5 and len(res.prior_decided) == res.n_free
    assert [f.gate for f in gates.check_result(res, q)] == ["estimable"]
    with pytest.raises(gates.GateError, match="decimetres") as exc:
        gates.calibrate_checked(robot, _set(robot, q, y * 10), "full", select(robot, "full"),
                                Options())
    assert exc.value.gate == "units"


def test_swapped_columns_are_refused(robot, clean):
    q, y = clean
    f = gates.check_columns(robot.predict(q).points, y[:, [2, 1, 0]])
    assert f.gate == "columns" and "z,y,x" in f.message and "behind the camera" in f.message
    assert gates.check_columns(robot.predict(q).points, y) is None
    res, warnings = gates.calibrate_checked(robot, _set(robot, q, y[:, [2, 1, 0]]), "full",
                                            select(robot, "full"), Options(), force=True)
    assert {"columns", "residual"} <= {w.gate for w in warnings}
    assert res.after_inliers["rms"] > gates.RESIDUAL_LIMIT


def test_one_configuration_repeated_is_refused(robot, clean):
    q, y = clean
    q1 = np.repeat(q[:1], 67, axis=0)   # a stuck joint-state stream: 67 measurements, 1 pose
    y1 = y
    with pytest.raises(gates.GateError, match="only 1 distinct configuration") as exc:
        gates.calibrate_checked(robot, _set(robot, q1, y1), "full", select(robot, "full"),
                                Options())
    assert exc.value.gate == "configurations"
    # after solving: the engine's identifiability keeps no more than one pose shows (its 3
    # equations), with priors or without, and says why the rest is held
    for opts in (Options(), Options(priors=False)):
        res = calibrate(robot, q1, y1, "full", options=opts)
        assert res.n_free <= 3 and len(res.unidentifiable) >= 17
    # the complete mode, which the pre-check cannot count, is caught after solving
    with pytest.raises(gates.GateError):
        gates.calibrate_checked(robot, _set(robot, q1, y1), "complete", None, Options())


def test_rejection_breakdown_switches_to_a_robust_loss(robot, truth, clean):
    q, y = clean
    rng = np.random.default_rng(12)
    qt = sample_configurations(truth, 75, rng)
    yt = measure(truth, qt, 0.01, rng)
    bad = _swap_rows(y, 0.3, 0)
    # with the default priors the linear fit stays sane and the rejection takes the 20
    # swapped rows (measured: all 5 seeds 1.65-1.71 cm held-out)
    mapped = calibrate(robot, q, bad, "full")
    assert not gates.breakdown(mapped) and len(mapped.rejected) >= 18
    assert distances(mapped.model, qt, yt).mean() < 0.03
    # plain least squares is dragged (3 of those 5 seeds), and the gate switches the loss
    opts = Options(priors=False)
    plain = calibrate(robot, q, bad, "full", options=opts)
    assert gates.breakdown(plain)                       # the linear loss was dragged
    notes = []
    res, warnings = gates.calibrate_checked(robot, _set(robot, q, bad), "full",
                                            select(robot, "full"), opts, note=notes.append)
    assert warnings == [] and res.loss == gates.ROBUST_LOSS
    assert len(notes) == 1 and "soft_l1" in notes[0] and "soft_l1" in res.message
    held_out = distances(res.model, qt, yt).mean()
    assert held_out < 0.03 < distances(plain.model, qt, yt).mean()
    # the engine's own breakdown message with a robust loss the user chose is refused
    stopped = dataclasses.replace(res, message="outlier rejection stopped: more than 30% of "
                                               "the samples would be rejected")
    assert "rejection" in {f.gate for f in gates.check_result(stopped)}


def _cli(*args):
    return subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True, timeout=120)


def test_cli_exit_2_per_gate_and_force(robot, clean, tmp_path):
    q, y = clean
    cases = {"dm": (q, y * 10, "decimetres"),
             "swap": (q, y[:, [2, 1, 0]], "look swapped"),
             "repeat": (np.repeat(q[:1], 67, axis=0), np.repeat(y[:1], 67, axis=0),
                        "distinct configuration")}
    for name, (qq, yy, needle) in cases.items():
        path = tmp_path / f"{name}.csv"
        write_set(path, _set(robot, qq, yy))
        out = tmp_path / f"{name}.yaml"
        r = _cli("calibrate", path, "--robot", "robonaut-a", "-o", out)
        err = r.stderr.strip()
        assert r.returncode == 2 and len(err.splitlines()) == 1 and needle in err, err
        assert "--force" in err and not out.exists()
        r = _cli("calibrate", path, "--robot", "robonaut-a", "--force", "--json")
        assert r.returncode == 0 and "warning:" in r.stderr and needle in r.stderr
    path = tmp_path / "mixed.csv"
    write_set(path, _set(robot, q, _swap_rows(y, 0.3, 0)))
    r = _cli("calibrate", path, "--robot", "robonaut-a")  # the priors keep the rejection sane
    assert r.returncode == 0, r.stderr
    assert "note:" not in r.stderr and "Rejected samples (2" in r.stdout
    r = _cli("calibrate", path, "--robot", "robonaut-a", "--no-priors")
    assert r.returncode == 0, r.stderr
    assert "note:" in r.stderr and "soft_l1" in r.stderr
