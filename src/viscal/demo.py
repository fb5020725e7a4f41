"""``viscal demo``: the paper's whole workflow on a simulated Robonaut Unit A.

1. Power up the simulated robot (its true kinematics: the paper's Table II plus small
   errors in what the paper did not calibrate) and show Table I, the as-designed model.
2. IV-A: drive it through the shipped 65-configuration set (active collection: command,
   settle, read joints, render the head camera's depth, BallFinder seeded by the model),
   full calibration (Table II's counterpart); errors on those samples and on 75 held-out
   configurations measured the same day.
3. IV-B: a new day (power cycle: new joint offsets), 150 configurations, error with the
   full calibration, then a daily calibration started from it (Table III's counterpart).
4. IV-C: as in the paper, IV-B's 150 configurations in halves: a daily calibration on the
   first half (Table IV's counterpart), errors on both halves.
5. IV-D, the paper's wrench-grasping experiment (:mod:`viscal.demo_grasp`): objects seen
   by the head, the hand sent there by inverse kinematics (:mod:`viscal.reach`) with the
   nominal model, the paper's workspace correction (nine taught locations), the daily and
   the full calibration; the simulated truth says where the hand went.
6. Beyond the paper, its future work (:mod:`viscal.demo_both`): both arms and the stereo
   head's rig calibrated together, against each arm alone with the rig at its factory
   calibration.

The simulated head is, by default, Unit A's head as of the paper (``--head era``: 320x240
from analogue video, an area-correlation matcher, the era's calibration errors;
``docs/vision.md``); ``--head factory`` is a modern as-built head, ``--head ideal`` (or
``--ideal-head``) an exact one.

With ``--kinematic`` the measurements come from the kinematic simulator instead (true
fixture centre plus Gaussian noise of ``--noise`` m per axis): seconds instead of a
minute, and the paper's noise level. Every number says whether it is a training or a
held-out error; the error against the simulated truth (known only in simulation) is
printed beside them. Sets, models and a summary go to ``-o DIR``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from viscal.calibrate.engine import calibrate_set
from viscal.calibrate.evaluate import distances, stats
from viscal.capture.configs import SHIPPED_CONFIGS, shipped_configs_path  # noqa: F401  (public here too)
from viscal.dataset import read_set, write_set
from viscal.fileio import atomic_write_text
from viscal.report.summary import result_dict, result_text
from viscal.report.tables import dh_table, error_line
from viscal.robots import load_robot, save_model

PAPER = {"IV-A before": 13.75, "IV-A after": 1.85, "IV-B before": 7.94, "IV-B after": 2.02,
         "IV-C before": 7.87, "IV-C train": 2.04, "IV-C test": 2.35}


class _Kinematic:
    """Sets from the kinematic simulator."""

    def __init__(self, seed: int, noise: float):
        from viscal.sim.cli import simulate_set
        self.seed, self.noise, self._simulate = seed, noise, simulate_set
        self.truths: dict[int, object] = {}
        self.note = f"kinematic simulator, σ = {noise * 100:g} cm per axis"
        self.floor = math.sqrt(8 / math.pi) * noise

    def set(self, day: int, n: int, sample_seed: int, path: Path, model, label: str):
        _, truth, cs = self._simulate("robonaut-a", n, self.noise, self.seed, day, sample_seed)
        self.truths[day] = truth
        write_set(path, cs)
        return cs

    def truth(self, day: int):
        return self.truths[day]

    def breakdown(self) -> str:
        return ""


class _Visual:
    """Sets from active collection on the simulated robot (rendered depth + BallFinder)."""

    def __init__(self, seed: int, quiet: bool, head: str = "era"):
        from viscal.sim.robot import SimRobot
        from viscal.vision.ballfinder import BallFinder
        self.robot = SimRobot("robonaut-a", seed=seed, day=0, head=head)
        self.finder = BallFinder(self.robot.camera, self.robot.nominal.fixture.radius,
                                 seed_error=0.25, noise=self.robot.depth_noise,
                                 **self.robot.finder_params)
        self.seed, self.quiet = seed, quiet
        self.seconds: dict[str, float] = {}
        self.note = {"ideal": "rendered depth + BallFinder; ideal stereo head (exact rig, "
                              "0.1 px white disparity noise)",
                     "factory": "rendered depth + BallFinder; factory head (as built: 640x480, "
                                "rig errors of a factory calibration, SGBM-like matcher)",
                     "era": "rendered depth + BallFinder; era head (Unit A as of 2003: "
                            "320x240, the era's rig errors, area-correlation matcher)",
                     }[self.robot.head_name]
        self.floor = None

    def set(self, day: int, n: int | None, sample_seed: int, path: Path, model, label: str):
        from viscal.capture.active import collect, terminal_progress
        from viscal.capture.configs import read_configs
        from viscal.plan.generate import generate_configs
        if self.robot.day != day:
            self.robot.power_cycle(day)
        if n is None:
            q, _ = read_configs(shipped_configs_path(), self.robot.joint_names)
        else:
            q = generate_configs(model, n, np.random.default_rng([self.seed, sample_seed]))
        if path.exists():
            path.unlink()
        if not self.quiet:
            sys.stderr.write(f"{label}: collecting {len(q)} configurations\n")
        prog = collect(self.robot, model, q, str(path), self.finder,
                       meta={"demo": label, "day": str(day)},
                       on_sample=None if self.quiet else terminal_progress)
        for k, v in prog.seconds.items():
            self.seconds[k] = self.seconds.get(k, 0.0) + v
        return read_set(path, model.joint_names)

    def truth(self, day: int):
        from viscal.sim.truth import drift_offsets
        return drift_offsets(self.robot.as_built, self.seed, day)

    def breakdown(self) -> str:
        return "; ".join(f"{k} {v:.1f} s" for k, v in self.seconds.items())

    def head_note(self) -> str:
        """What the simulated head adds to every measurement (docs/vision.md)."""
        r = self.robot
        if r.ideal_head:
            return ("  The head is ideal (--head ideal): its rig is exactly the nominal one and "
                    "its\n"
                    "  disparity noise 0.1 px, white: the visual errors are sub-millimetre.")
        e = r.head.error
        rot = math.degrees(float(np.linalg.norm(e.right_rotation)))
        c, n = r.camera, r.noise
        fb = c.fx * r.rig.baseline
        sd = math.hypot(n.disparity_sigma, n.pixel_lock_px / math.sqrt(2))  # px per pixel
        sz = lambda z: 1000 * z * z * sd / fb  # noqa: E731  mm per pixel
        what = ("Unit A's head as of the paper (--head era)" if r.head_name == "era"
                else "a modern factory head (--head factory)")
        return (f"  The stereo head is {what}: {c.width}x{c.height}, f = {c.fx:g} px, "
                f"B = {100 * r.rig.baseline:g} cm.\n"
                "  Its true rig differs from the nominal calibration viscal uses (focal "
                f"{100 * e.focal:+.2f} %, principal point\n"
                f"  ({e.principal[0]:+.1f}, {e.principal[1]:+.1f}) px, baseline "
                f"{100 * e.baseline:+.2f} %, right camera "
                f"({e.right_principal[0]:+.2f}, {e.right_principal[1]:+.2f}) px and rotated "
                f"{rot:.3f} deg),\n"
                "  so every point carries a systematic error, mostly in depth and growing as "
                "z^2;\n"
                f"  its matcher adds {sd:.2f} px of correlated disparity noise per pixel "
                f"({n.window_px} px window, {n.pixel_lock_px:g} px pixel-locking):\n"
                f"  sigma_z = z^2 sigma_d / (f B) = {sz(0.5):.1f} mm per pixel at 0.5 m, "
                f"{sz(0.9):.1f} mm at 0.9 m.\n"
                "  The first sets the error against the truth after calibration, the second "
                "the residuals;\n  --head ideal removes both. What else may make the paper's "
                "1.85 cm (grasp, compliance,\n  timing) is not simulated: docs/vision.md.")


def demo_head(args) -> str:
    """The head preset a demo run uses: ``--head`` (default ``era``: Unit A as of the paper);
    ``--ideal-head`` is ``--head ideal``."""
    from viscal.errors import RobotError
    head = getattr(args, "head", None)
    if getattr(args, "ideal_head", False):
        if head not in (None, "ideal"):
            raise RobotError(f"--ideal-head is --head ideal, not --head {head}")
        head = "ideal"
    return head or "era"


def _head_json(name: str, seed: int, kinematic: bool) -> dict:
    """The simulated head of a run, for results.json (with ``--kinematic`` it only sets the
    true rig of the both-arms section's simulated robot)."""
    from viscal.sim.head import head_preset
    from viscal.vision.camera import StereoRig
    h = head_preset(name)
    noise = h.noise()
    return {"name": h.name, "ideal": h.name == "ideal", "description": h.description,
            "camera": {"width": h.camera.width, "height": h.camera.height, "fx": h.camera.fx},
            "baseline_m": StereoRig(h.camera, h.baseline).baseline,
            "disparity_sigma_px": noise.disparity_sigma, "pixel_lock_px": noise.pixel_lock_px,
            "window_px": noise.window_px, "rig_error": h.rig_error(seed).as_dict(),
            "used_for": "the both-arms section's true rig only (kinematic measurements)"
            if kinematic
            else "every measurement"}


def _err(model, cs) -> dict:
    v = cs.valid
    return stats(distances(model, cs.joint_matrix(model.joint_names)[v], cs.measured[v]))


def _truth_err(model, truth, cs) -> dict:
    q = cs.joint_matrix(model.joint_names)[cs.valid]
    return stats(np.linalg.norm(model.predict(q).points - truth.predict(q).points, axis=1))


def _valid_note(cs) -> str:
    n_bad = int((~cs.valid).sum())
    return f"{len(cs)} samples, {len(cs) - n_bad} valid" + (
        f" ({n_bad} detections rejected by the BallFinder)" if n_bad else "")


def _reports(out: Path, items) -> None:
    """HTML reports of the three calibrations, when the report extra (matplotlib) is there."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print("(HTML reports skipped: pip install 'viscal[report]' for them)")
        return
    from viscal.report.html import write_report
    for name, res, cs, test in items:
        write_report(res, cs, out / name, test=test)
    print(f"HTML reports: {', '.join(str(out / name / 'report.html') for name, *_ in items)}")


def _grasping(src, nominal, full, daily, seed: int) -> dict:
    """IV-D (:mod:`viscal.demo_grasp`): prints its table, returns its results."""
    from viscal.demo_grasp import TOLERANCE, experiment, table
    head = getattr(getattr(src, "robot", None), "head", None)  # the rendered mode's head
    t0 = time.perf_counter()
    res = experiment(nominal, {
        1: (src.truth(1), {"(a) nominal (Table I)": nominal,
                           "(b) workspace correction": "correction",
                           "(c) daily (IV-B)": daily,
                           "(d) full (IV-A), a day old": full}),
        0: (src.truth(0), {"(d) full (IV-A), its own day": full})}, seed, head=head)
    print("\n=== IV-D: grasping what the head sees (day 1, the IV-B day; the full "
          "calibration also on day 0) ===\n")
    print("  Objects at the 9 taught locations and at 50 random ones across the workspace, "
          "seen as\n  their true grasp point" + (" through the head's rig error" if head is not None
                                                else "") + " plus 2 mm per axis; the hand sent "
          "there by `reach`;\n  the simulated truth says where it went (miss distance of the "
          f"grasp point; ok within {100 * TOLERANCE:g} cm).")
    print("\n".join(table(res)))
    print("  (b): the nominal model with the mismatch recorded at 9 taught locations (a 3 x 3 "
          "grid over\n  the middle of the workspace), interpolated bilinearly; (d) a day old: "
          "day 0's full\n  calibration on day 1, without the daily (the joint offsets moved "
          "1-4 deg at the power cycle).")
    print(f"  paper: the workspace correction was not enough to grasp the wrench; with Table II "
          f"in the\n  inverse kinematics the robot grasped it at several positions. "
          f"({time.perf_counter() - t0:.1f} s)")
    return res


def run_demo(args) -> int:
    t0 = time.perf_counter()
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    head = demo_head(args)
    src = (_Kinematic(args.seed, args.noise) if args.kinematic
           else _Visual(args.seed, args.quiet, head))
    nominal = load_robot("robonaut-a")
    print(f"viscal demo: simulated Robonaut Unit A (as-built seed {args.seed}); measurements: "
          f"{src.note}." + (f" Noise floor of the mean distance √(8/π)·σ = {src.floor * 100:.2f} cm."
                            if src.floor else "") + f"\nOutputs in {out}/\n")
    print(dh_table(nominal, "TABLE I. AS-DESIGNED D-H PARAMETERS FOR ROBONAUT, UNIT A. "
                            "ANGLES ARE IN DEGREES AND LENGTHS IN CM."))
    results = {}

    print("\n=== IV-A: full calibration (day 0) ===\n")
    train = src.set(0, 67 if args.kinematic else None, 1, out / "day0-train.csv", nominal, "IV-A")
    test0 = src.set(0, 75, 2, out / "day0-test.csv", nominal, "IV-A held-out")
    print(f"training: {_valid_note(train)}; held-out: {_valid_note(test0)}\n")
    full = calibrate_set(nominal, train, "full")
    save_model(full.model, out / "full.yaml")
    print(result_text(full, "TABLE II. D-H PARAMETERS AFTER FULL CALIBRATION",
                      _err(nominal, test0), _err(full.model, test0), src.note))
    print(error_line("  after, vs simulated truth (held-out)", _truth_err(full.model, src.truth(0), test0)))
    print(f"  paper: {PAPER['IV-A before']} cm before, {PAPER['IV-A after']} cm after (training set)")
    results["IV-A"] = result_dict(full, _err(nominal, test0), _err(full.model, test0))

    print("\n=== IV-B: a new day, daily calibration from the full one, 150 configurations ===\n")
    day1 = src.set(1, 150, 3, out / "day1.csv", full.model, "IV-B")
    print(f"{_valid_note(day1)}\n")
    daily = calibrate_set(full.model, day1, "daily")
    save_model(daily.model, out / "daily-day1.yaml")
    print(result_text(daily, "TABLE III. D-H PARAMETERS AFTER DAILY CALIBRATION", noise_note=src.note))
    print(error_line("  after, vs simulated truth (training)", _truth_err(daily.model, src.truth(1), day1)))
    print(f"  paper: {PAPER['IV-B before']} cm before, {PAPER['IV-B after']} cm after (training set)")
    results["IV-B"] = result_dict(daily)

    print("\n=== IV-C: the same day's 150 configurations in halves: daily on the first 75, "
          "tested on the other 75 ===\n")
    first, second = day1.subset(np.arange(75)), day1.subset(np.arange(75, len(day1)))
    print(f"first half: {_valid_note(first)}; second half: {_valid_note(second)}\n")
    split = calibrate_set(full.model, first, "daily")
    save_model(split.model, out / "daily-day1-first-half.yaml")
    print(result_text(split, "TABLE IV. D-H PARAMETERS AFTER DAILY CALIBRATION",
                      _err(full.model, second), _err(split.model, second), src.note))
    print(error_line("  after, vs simulated truth (held-out)", _truth_err(split.model, src.truth(1), second)))
    print(f"  paper: {PAPER['IV-C before']} cm before, {PAPER['IV-C train']} cm training, "
          f"{PAPER['IV-C test']} cm held-out")
    results["IV-C"] = result_dict(split, _err(full.model, second), _err(split.model, second))

    print()
    _reports(out, [("report-IV-A-full", full, train, (_err(nominal, test0), _err(full.model, test0))),
                   ("report-IV-B-daily", daily, day1, None),
                   ("report-IV-C-daily", split, first, (_err(full.model, second),
                                                          _err(split.model, second)))])
    iv_d_grasp = _grasping(src, nominal, full.model, daily.model, args.seed)
    results["IV-D"] = iv_d_grasp
    from viscal import demo_both
    both_rows, both = demo_both.run(out, args.seed, args.kinematic, args.noise, args.quiet,
                                    head=head)
    results.update(both)
    from viscal.demo_grasp import demo_rows
    complete = calibrate_set(nominal, train, "complete")
    rows = [("IV-A nominal, training", full.before["mean"], PAPER["IV-A before"]),
            ("IV-A full, training", full.after["mean"], PAPER["IV-A after"]),
            ("IV-A full, held-out", _err(full.model, test0)["mean"], None),
            ("IV-A complete, held-out", _err(complete.model, test0)["mean"], None),
            ("IV-A true model, held-out (floor)", _err(src.truth(0), test0)["mean"], None),
            ("IV-A full vs truth, held-out",
             _truth_err(full.model, src.truth(0), test0)["mean"], None),
            ("IV-B before daily, training", daily.before["mean"], PAPER["IV-B before"]),
            ("IV-B daily, training", daily.after["mean"], PAPER["IV-B after"]),
            ("IV-C daily, training", split.after["mean"], PAPER["IV-C train"]),
            ("IV-C daily, held-out", _err(split.model, second)["mean"], PAPER["IV-C test"]),
            ("IV-C true model, held-out (floor)", _err(src.truth(1), second)["mean"], None),
            *demo_rows(iv_d_grasp), *both_rows]
    lines = [f"=== Summary (mean distance error, cm; {src.note}"
             + (f"; the both-arms section's true rig from the {head} head" if args.kinematic
                else "") + ") ===",
             f"  {'experiment':<48}{'viscal':>8}{'paper':>8}"]
    lines += [f"  {label:<48}{v * 100:8.2f}{'' if p is None else f'{p:8.2f}'}" for label, v, p in rows]
    ratio = lambda m, ref, cs: _err(m, cs)["mean"] / _err(ref, cs)["mean"]  # noqa: E731
    lines.append(
        "  floor: the simulated truth's own error on the same measurements (the measurement\n"
        "  error; with the as-built head it holds the rig's systematic error, which a\n"
        "  calibration partly absorbs: then the calibrated model agrees with the eyes better\n"
        "  than the true robot does, and is off the truth by the 'vs truth' row).\n"
        "  The simulated robot also has as-built errors (1 mm, 0.1 deg in the DH alphas,\n"
        "  base transforms and camera mounting) that a full or daily calibration, as the paper\n"
        "  defines them, cannot absorb; a complete calibration can, at the price of more\n"
        "  parameters (39 for 67 samples: with noisy samples it pays in variance instead).\n"
        f"  held-out / floor: full {ratio(full.model, src.truth(0), test0):.3f}, complete "
        f"{ratio(complete.model, src.truth(0), test0):.3f}, daily (IV-C) "
        f"{ratio(split.model, src.truth(1), second):.3f}")
    if hasattr(src, "head_note"):
        lines.append(src.head_note())
    seconds = time.perf_counter() - t0
    if src.breakdown():
        lines.append(f"\nCollection time: {src.breakdown()}")
    lines.append(f"Done in {seconds:.1f} s (wall clock).")
    print("\n" + "\n".join(lines))
    atomic_write_text(out / "summary.txt", "\n".join(lines) + "\n")
    atomic_write_text(out / "results.json", json.dumps(
        {"measurements": src.note, "seed": args.seed, "experiments": results,
         "head": _head_json(head, args.seed, args.kinematic),
         "summary": [{"experiment": l, "viscal_m": v, "paper_cm": p} for l, v, p in rows],
         "seconds": seconds}, indent=2))
    return 0
