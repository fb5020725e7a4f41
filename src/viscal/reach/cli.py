"""CLI: ``viscal reach`` -- the joint angles that put the hand (a target, or a URDF tool
link) where the camera sees a point or a pose (docs/reach.md). Exit 0 with the solution,
2 with one line when the goal cannot be reached ("out of reach by 4.2 cm", "at a joint
limit: arm.elbow_pitch") or the input is bad."""

from __future__ import annotations

import json
import math
import sys

# numpy and the models are imported inside run(): `viscal --help` stays light.


def _floats(text: str, n: int | None, what: str) -> list[float]:
    from viscal.errors import ModelError
    try:
        vals = [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    except ValueError:
        raise ModelError(f"{what}: {text!r} is not a comma-separated list of numbers") from None
    if n is not None and len(vals) != n:
        raise ModelError(f"{what}: expected {n} comma-separated numbers, got {len(vals)}")
    if not all(math.isfinite(v) for v in vals):
        raise ModelError(f"{what}: {text!r} has a non-finite value")
    return vals


def near_of(model, text: str | None):
    """``--near``: every joint's value (comma-separated, the model's joint order) or
    ``NAME=VALUE`` items for some (the others at the middle of their limits); rad."""
    import numpy as np

    from viscal.errors import ModelError
    q = model.joint_limits.mean(axis=1)
    if not text:
        return q
    if "=" not in text:
        return np.array(_floats(text, len(model.joint_names),
                                f"--near ({', '.join(model.joint_names)})"))
    for item in text.split(","):
        name, _, val = item.partition("=")
        name = name.strip()
        if name not in model.joint_names:
            raise ModelError(f"--near: model {model.name!r} has no joint {name!r} (its joints: "
                             f"{', '.join(model.joint_names)})")
        q[model.joint_names.index(name)] = _floats(val, 1, f"--near {name}")[0]
    return q


def read_covariance(path: str):
    """(names, matrix) from a JSON or YAML file holding ``covariance: {names, matrix}``
    (``viscal history show ID --json``) or ``{names, matrix}`` itself."""
    import numpy as np
    import yaml

    from viscal.errors import ModelError
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise ModelError(f"cannot read the covariance: {exc.strerror}", path=path) from None
    try:
        doc = json.loads(text)
    except ValueError:
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ModelError(f"neither JSON nor YAML: {str(exc).splitlines()[0]}",
                             path=path) from None
    if isinstance(doc, dict) and isinstance(doc.get("covariance"), dict):
        doc = doc["covariance"]
    if not isinstance(doc, dict) or "names" not in doc or "matrix" not in doc:
        raise ModelError("no covariance here (expected covariance: {names, matrix}, as "
                         "`viscal history show ID --json` prints)", path=path,
                         column="covariance")
    names = doc["names"]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ModelError("covariance names must be a list of parameter names", path=path,
                         column="names")
    try:
        m = np.array([[np.nan if v is None else float(v) for v in row] for row in doc["matrix"]],
                     dtype=float)
    except (TypeError, ValueError):
        raise ModelError("the covariance matrix must be a list of rows of numbers", path=path,
                         column="matrix") from None
    if m.shape != (len(names), len(names)):
        raise ModelError(f"the covariance matrix must be {len(names)} x {len(names)}, got "
                         f"{m.shape}", path=path, column="matrix")
    return names, m


def _from_history(args):
    from viscal.history.query import get
    from viscal.history.store import open_store
    with open_store(args.db, create=False) as st:
        cal = get(st, args.history)
    return cal.model(), (cal.cov_names, cal.cov) if cal.cov is not None else None


def run_reach(args) -> int:
    import numpy as np

    from viscal.errors import ModelError
    from viscal.reach.solve import Options, reach
    from viscal.reach.uncertainty import point_covariance, sigmas
    from viscal.robots import load_robot

    if (args.robot is None) == (args.history is None):
        raise ModelError("give the model: --robot MODEL or --history ID (a recorded calibration)")
    cov = None
    if args.history is not None:
        model, cov = _from_history(args)
    else:
        model = load_robot(args.robot)
    if args.covariance:
        cov = read_covariance(args.covariance)
    target = 0
    if args.target:
        target = int(model.target_index([args.target])[0])
    skip: tuple[str, ...] = ()
    if args.tool_link:
        from viscal.reach.tool import FIXTURE_PREFIX, tool_model
        if target:
            raise ModelError("--tool-link replaces the primary target; --target is not for it")
        model = tool_model(model, args.tool_link, args.urdf,
                           _floats(args.tool_offset, 3, "--tool-offset"), args.robot)
        skip = (FIXTURE_PREFIX,)
    point = np.array(_floats(args.point, 3, "--point (x,y,z m, eye frame)"))
    rotation = None
    if args.rotation:
        from scipy.spatial.transform import Rotation
        rotation = Rotation.from_rotvec(_floats(args.rotation, 3, "--rotation (rx,ry,rz rad)")
                                        ).as_matrix()
    near = near_of(model, args.near)
    opts = Options(restarts=args.restarts, seed=args.seed, tol=args.tol)
    r = reach(model, point, near=near, rotation=rotation, target=target, options=opts)
    left: list[str] = []
    if cov is not None:
        c, left = point_covariance(model, r.q, cov[0], cov[1], target, skip)
        r.sigma, r.sigma_axes = sigmas(c)
    if args.json:
        out = {"joints": dict(zip(model.joint_names, map(float, r.q))),
               "point": r.point.tolist(), "error_m": r.error,
               "rotation_error_rad": None if math.isnan(r.rot_error) else r.rot_error,
               "at_limits": r.at_limits, "iterations": r.iterations,
               "restarts": r.restarts, "solved_restarts": r.solved_restarts,
               "distance_from_near_rad": r.distance,
               "sigma_m": None if math.isnan(r.sigma) else r.sigma,
               "sigma_axes_m": None if math.isnan(r.sigma) else r.sigma_axes.tolist(),
               "covariance_left_out": left, "model": model.name,
               "target": model.fixtures[target].name}
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"reached {tuple(round(float(v), 6) for v in point)} m (eye frame) with "
          f"{model.fixtures[target].name if not args.tool_link else args.tool_link} of "
          f"{model.name}: error {r.error * 1e3:.2g} mm"
          + ("" if math.isnan(r.rot_error) else f", {math.degrees(r.rot_error):.2g} deg")
          + f" ({r.solved_restarts} of {r.restarts} starts got there; the nearest to --near, "
          f"{r.distance:.3f} rad away)")
    for name, v in zip(model.joint_names, r.q):
        print(f"  {name:<28} {v: .6f} rad  ({math.degrees(v): .2f} deg)"
              + ("  at its limit" if name in r.at_limits else ""))
    if not math.isnan(r.sigma):
        ax = ", ".join(f"{1e3 * s:.2f}" for s in r.sigma_axes)
        print(f"predicted uncertainty of the reached point (the calibration's posterior): "
              f"{1e3 * r.sigma:.2f} mm RMS (x, y, z: {ax} mm)"
              + (f"; left out: {', '.join(left)}" if left else ""))
    return 0


def register(sub) -> None:
    from viscal.history.recorder import add_db_option

    p = sub.add_parser("reach", help="the joint angles that put the hand where the camera sees "
                                     "a point",
                       description="Inverse kinematics on a (calibrated) hand-eye model: the "
                                   "joint angles that put the target (or a URDF tool link) at "
                                   "a point -- or a pose -- seen in the camera frame (SI units).")
    p.add_argument("--robot", help="the model: a built-in name (robonaut-a, robonaut-a+both) or "
                                   "a model file (e.g. a calibration's -o)")
    p.add_argument("--history", type=int, metavar="ID",
                   help="the model and its posterior covariance from calibration ID of the "
                        "history (instead of --robot)")
    add_db_option(p)
    p.add_argument("--point", required=True, metavar="X,Y,Z",
                   help="the goal in the eye (camera) frame, m")
    p.add_argument("--rotation", metavar="RX,RY,RZ",
                   help="a pose goal: the target frame's orientation in the eye frame as a "
                        "rotation vector, rad")
    p.add_argument("--near", metavar="Q1,...|NAME=V,...",
                   help="the configuration to stay near, rad (every joint, or NAME=VALUE for "
                        "some; the head's joints are held there; default: mid-limits)")
    p.add_argument("--target", metavar="NAME",
                   help="which target (arm) reaches, by fixture name (several arms)")
    p.add_argument("--tool-link", metavar="LINK",
                   help="URDF model: reach with this link's origin (the point the gripper "
                        "closes on) instead of the calibration target")
    p.add_argument("--tool-offset", default="0,0,0", metavar="X,Y,Z",
                   help="--tool-link: the tool point in the link's frame, m (default 0,0,0)")
    p.add_argument("--urdf", help="--tool-link: the URDF (default: the model's meta.urdf)")
    p.add_argument("--covariance", metavar="FILE",
                   help="posterior covariance (JSON/YAML with covariance: {names, matrix}, as "
                        "`viscal history show ID --json` prints): the reached point's "
                        "predicted uncertainty")
    p.add_argument("--restarts", type=int, default=8, help="starts (the --near one and random)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    p.add_argument("--tol", type=float, default=1e-7, help="position tolerance, m")
    p.add_argument("--json", action="store_true", help="the result as JSON")
    p.set_defaults(func=run_reach)
