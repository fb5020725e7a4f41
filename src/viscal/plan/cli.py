"""CLI: ``viscal plan`` -- choose calibration configurations and write them for collection."""

from __future__ import annotations

import json
import math
import sys

from viscal.errors import CalibrationError

# the planner's criteria (viscal.plan.design.CRITERIA), named here so that the parser needs
# neither numpy nor scipy; the planner is imported inside run_plan
CRITERIA = ("D", "O3", "O5", "I")


def sigma_text(model, name: str, sigma: float) -> str:
    """A parameter's sigma for people: degrees for an angle, cm for a length (by the
    parameter's unit kind, not its name: ``*.rx``, ``drx``, offsets are angles too)."""
    from viscal.kinematics.elements import ANGLE

    if model.infos[model.index[name]].kind == ANGLE:
        return f"{name} {math.degrees(sigma):.3g} deg"
    return f"{name} {sigma * 100:.3g} cm"


def _sigma_scale(model, name: str) -> float:
    """What counts as a comparable error: 1 deg for an angle, 1 cm for a length."""
    from viscal.kinematics.elements import ANGLE

    return math.radians(1.0) if model.infos[model.index[name]].kind == ANGLE else 0.01


def run_plan(args) -> int:
    from viscal.calibrate.selection import select
    from viscal.plan.candidates import Workspace
    from viscal.plan.planner import PlanOptions, plan
    from viscal.robots import load_robot

    model = load_robot(args.robot)
    if args.candidates < 1:
        raise CalibrationError(f"--candidates must be at least 1, got {args.candidates}")
    speeds = None
    if args.speeds:
        try:
            speeds = tuple(float(v) for v in args.speeds.split(","))
        except ValueError:
            raise CalibrationError(f"--speeds {args.speeds!r}: give one speed (rad/s) per joint, "
                                   "comma-separated") from None
        if len(speeds) != len(model.joint_names) or min(speeds) <= 0:
            raise CalibrationError(f"--speeds needs {len(model.joint_names)} positive speeds "
                                   f"(rad/s) in the order {', '.join(model.joint_names)}")
    if not 0 < args.max_facing <= math.pi:  # also refuses NaN
        hint = (" (degrees? give radians, e.g. 1.5708 for 90 deg)"
                if math.pi < args.max_facing <= 180 else "")
        raise CalibrationError(f"--max-facing must be an angle in (0, pi] rad, got "
                               f"{args.max_facing:g}{hint}")
    ws = Workspace(margin=args.margin, max_facing=args.max_facing)
    targets = None
    if args.target:
        targets = tuple(sorted({int(k) for k in model.target_index(args.target)}))
    opts = PlanOptions(criterion=args.criterion, n_candidates=args.candidates, seed=args.seed,
                       noise=args.noise, max_excursion=args.excursion, order=not args.no_order,
                       speeds=speeds, workspace=ws, targets=targets)
    sel = select(model, args.mode)
    given = given_targets = None
    if args.given:
        from viscal.dataset import read_set
        from viscal.errors import DataError, ModelError
        cs = read_set(args.given)
        given = cs.joint_matrix(model.joint_names)[cs.valid]
        if cs.targets is not None:
            try:
                given_targets = model.target_index(cs.targets[cs.valid])
            except ModelError as exc:
                raise DataError(exc.detail, path=str(args.given), column="target") from None
        if not len(given):
            raise CalibrationError(f"{args.given}: no valid sample to add the plan to")
    p = plan(model, args.mode, args.n, opts, selection=sel, given=given,
             **({} if given_targets is None else {"given_targets": given_targets}))
    meta = p.meta()
    meta["robot"] = args.robot
    if given is not None:
        meta["planner"]["given"] = {"set": str(args.given), "valid_samples": int(len(given))}
    outputs = write_plan(args.output, model, p, meta)
    if args.json:
        json.dump({**meta, "output": args.output, "n": len(p.q),
                   **({} if len(model.fixtures) == 1 else {"outputs": outputs})},
                  sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    pr, rp = p.predicted, p.random_predicted
    c = p.candidates
    print(f"{len(p.q)} configurations for a {args.mode} calibration of {args.robot} "
          f"({len(p.selection)} identifiable parameters), criterion {opts.criterion} -> {args.output}"
          + (f"\n  added to the {len(given)} valid samples of {args.given}: the prediction is "
             "for both together" if given is not None else ""))
    print(f"  candidates: {len(c)} usable of {c.drawn} drawn (rejected: "
          + ", ".join(f"{k} {v}" for k, v in c.rejected.items()) + ")")
    print(f"  criterion: greedy {p.result.greedy_value:.4g} -> exchange {p.result.value:.4g} "
          f"({p.result.exchanges} exchanges); O1 {p.observability['O1']:.3g}, "
          f"O3 {p.observability['O3']:.3g}, O5 {p.observability['O5']:.3g}, "
          f"condition {p.observability['condition']:.3g}")
    print(f"  predicted at noise {opts.noise * 100:g} cm per axis: error vs truth {pr.rms_error * 100:.2f} cm "
          f"RMS, held-out mean distance {pr.heldout_mean * 100:.2f} cm "
          f"(random {len(p.q)} of the same candidates: {rp.rms_error * 100:.2f} / {rp.heldout_mean * 100:.2f} cm)")
    if len(model.fixtures) > 1:
        by = pr.rms_by_target
        for name, path in outputs.items():
            k = int(model.target_index([name])[0])
            print(f"  target {name}: {int(sum(p.targets == k))} configurations -> {path}; "
                  f"predicted error vs truth {by[k] * 100:.2f} cm RMS (random "
                  f"{rp.rms_by_target[k] * 100:.2f} cm)")
    lim = p.limits
    if lim is not None:
        eff = "" if lim.efficiency is None else (f"this plan reaches {lim.efficiency:.1%} of the "
                                                 f"best possible {opts.criterion} criterion; ")
        print(f"  limits (linear theory, these candidates): {eff}no {len(p.q)} of them give an error "
              f"vs truth below {lim.best_rms_error * 100:.2f} cm RMS; a plan can need at most "
              f"~{lim.ceiling_at_n:.2f}x fewer configurations than random ones here "
              f"({lim.ceiling:.2f}x as N grows)")
    worst = sorted(pr.sigma.items(), key=lambda kv: -kv[1] / _sigma_scale(model, kv[0]))[:3]
    print("  largest sigma: " + ", ".join(sigma_text(model, n, v) for n, v in worst))
    for n, why in p.held.items():
        print(f"  held: {n}: {why}")
    print(f"  motion: {p.motion_selected:.1f} -> {p.motion_ordered:.1f} rad of largest-joint travel "
          f"after ordering; {p.seconds['total']:.2f} s")
    return 0


def target_path(output: str, name: str) -> str:
    """The configuration file of target ``name`` for ``-o output``: ``{target}`` in it is
    replaced by the name, else the name goes before the suffix (``plan.yaml`` ->
    ``plan.left_fixture.yaml``)."""
    from pathlib import Path

    if "{target}" in output:
        return output.replace("{target}", name)
    path = Path(output)
    return str(path.with_name(f"{path.stem}.{name}{path.suffix or '.yaml'}"))


def write_plan(output: str, model, p, meta: dict) -> dict[str, str]:
    """Write the plan's configuration file(s): one file for a model with one target; with
    several, one file per target measured (:func:`target_path`), each naming its ``target``
    (what ``viscal collect`` then measures). Returns target name -> file written."""
    import numpy as np

    from viscal.capture.configs import write_configs

    if len(model.fixtures) == 1:
        write_configs(output, model.joint_names, p.q, meta)
        return {model.fixture.name: output}
    out = {}
    for k in np.unique(p.targets):
        name = model.fixtures[int(k)].name
        path = target_path(output, name)
        write_configs(path, model.joint_names, p.q[p.targets == k], {**meta, "target": name})
        out[name] = path
    return out


def register(sub) -> None:
    p = sub.add_parser("plan", help="plan calibration configurations (optimal design)",
                       description="Choose configurations that make a calibration accurate with "
                                   "few samples, and write them as a prerecorded configuration "
                                   "file (YAML, rad) for active collection.")
    p.add_argument("--robot", default="robonaut-a", help="built-in robot name or model file")
    p.add_argument("--mode", default="full", choices=("daily", "full", "complete"),
                   help="calibration mode the plan is for")
    p.add_argument("-n", type=int, default=65, help="number of configurations")
    p.add_argument("--criterion", default="D", type=str.upper,
                   choices=[*CRITERIA, "O1"], help="D (= O1, default), O3, O5 or I")
    p.add_argument("--candidates", type=int, default=5000, help="number of usable candidates")
    p.add_argument("--seed", type=int, default=0, help="candidate draw")
    p.add_argument("--noise", type=float, default=0.01,
                   help="measurement noise for the prediction, m per axis")
    p.add_argument("--margin", type=float, default=0.05, help="joint-limit margin, rad")
    p.add_argument("--max-facing", type=float, default=math.pi / 2,
                   help="largest angle between the fixture's stand-off and the eye, rad "
                        "(in (0, pi], default pi/2)")
    p.add_argument("--given", metavar="SET",
                   help="a calibration set already collected: plan configurations to add to its "
                        "valid samples (e.g. after a first calibration, with --robot the "
                        "calibrated model)")
    p.add_argument("--target", action="append", metavar="NAME",
                   help="several arms: plan for this target only (repeatable; default every "
                        "target, the n configurations split between them by the design)")
    p.add_argument("--excursion", type=int, default=3, help="largest DETMAX excursion")
    p.add_argument("--speeds", help="joint speeds for ordering, rad/s, comma-separated")
    p.add_argument("--no-order", action="store_true", help="keep the selection order")
    p.add_argument("--json", action="store_true", help="print the plan's metadata as JSON")
    p.add_argument("-o", "--output", required=True,
                   help="configuration file to write (YAML); several targets: one file per "
                        "target, OUTPUT with {target} replaced or .TARGET before the suffix")
    p.set_defaults(func=run_plan)
