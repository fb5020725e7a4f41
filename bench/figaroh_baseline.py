"""FIGAROH 1.0.2 baseline for the TIAGo benchmark (issue 6, section 3), on tiago.py's folds.

FIGAROH is a benchmark baseline only, never a dependency of viscal: run this with a separate
venv's python (it imports figaroh and pinocchio, not viscal):

    python3 -m venv /tmp/figaroh-venv && /tmp/figaroh-venv/bin/pip install figaroh==1.0.2
    /tmp/figaroh-venv/bin/python bench/figaroh_baseline.py [--folds 4] [--seed 0] [--levels joint_offset,full_params]

Data: ../shared/datasets/tiago-eye-hand (401 samples, chessboard origin ``x1,y1,z1`` in the
head camera's ``xtion_rgb_optical_frame``; 7 arm + 2 head joint angles) and its URDF.

Folds: exactly bench/tiago.py's, computed here with numpy the same way:
``perm = np.random.default_rng(seed).permutation(401); folds = np.array_split(perm, 4)``;
fold k is held out, the other three are trained on. Errors: RMS over a part's samples of the
3-D position error norm (mm); held-out errors over *all* held-out samples. Training errors
are shown over all training samples and over the samples FIGAROH kept (its default
iterative exclusion of samples with a position error above 5 cm, up to 3 fits).

How FIGAROH is driven (no shipped example runs as is, see FIELD-NOTES):
* robot: ``pinocchio.buildModelFromUrdf`` (kinematics only: the URDF has no meshes), with
  ``robot.q0 = pinocchio.neutral(model)``; no visual/collision models are loaded;
* config: a unified-format YAML written per fold (the legacy flat format was removed in 1.0):
  ``base_frame: xtion_rgb_optical_frame`` (the measurement frame), ``tool_frame:
  hand_tool_link``, one marker with ``measurable_dof: [x, y, z]`` (3-D position only), the
  active joints taken from the kinematic chain (FIGAROH's ``get_sup_joints``: head_2, head_1,
  torso_lift, arm_1..arm_7), ``known_baseframe = known_tipframe = False`` (so FIGAROH adds the
  6 camera-frame parameters ``base_*`` and the 3 target-point parameters ``pEE*_1``), estimation
  method ``structural`` (FIGAROH's default), outlier threshold 0.05 m (its default);
* data: the training/held-out rows of ``palhey5_401.csv`` written to temporary CSVs with a
  ``torso_lift_joint`` column of zeros (the torso sits in the chain, the file does not record
  it; it was at 0);
* cost: FIGAROH's SE3 log-map residuals (``_compute_logmap_residuals``, body frame), as in its
  current TIAGo example, solved by its ``solve()`` (scipy ``least_squares`` LM).

Levels: ``joint_offset`` frees the base frame (camera pose, 6), one offset per chain joint
(reduced by FIGAROH's structural QR and its data-level elimination of frame-absorbed
parameters) and the target point (3); ``full_params`` frees FIGAROH's structural base set of
6 placement errors per chain joint (the first 6 renamed to the base frame) and the target point.
The parameter counts and names are printed.

What FIGAROH reports that the data cannot determine: at ``joint_offset`` it keeps
``offsetPZ_torso_lift_joint`` (the torso moves camera and hand together, so the camera → hand
measurement does not depend on it; its Jacobian column is zero) and reports it at its start
value 0 with σ either NaN or ~1e-16 m, i.e. as if perfectly determined. In the runs of this
driver it did not reach the ~1e4 m mentioned in FIELD-NOTES (that figure came from another
setup; here LM never moves a parameter with a zero column).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import logging
import statistics
import tempfile
import time
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pinocchio as pin
import yaml

from figaroh.calibration.base_calibration import BaseCalibration
from figaroh.calibration.calibration_tools import calc_updated_fkm

DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "tiago-eye-hand"
CAMERA = "xtion_rgb_optical_frame"
TARGET = "hand_tool_link"
LEVELS = ("joint_offset", "full_params")


class TiagoEyeHand(BaseCalibration):
    """FIGAROH calibration of the camera → hand chain, 3-D point residuals."""

    def cost_function(self, var):
        pee = calc_updated_fkm(self.model, self.data, var, self.q_measured, self.calib_config)
        return self._compute_logmap_residuals(self.PEE_measured, pee)


def load_robot(urdf: Path):
    model = pin.buildModelFromUrdf(str(urdf))
    return SimpleNamespace(model=model, data=model.createData(), q0=pin.neutral(model))


def write_config(path: Path, level: str, data_file: Path, n: int):
    cfg = {
        "_metadata": {"schema_version": "2.0", "config_type": "robot_configuration"},
        "robot": {"name": "tiago"},
        "tasks": {
            "calibration": {
                "enabled": True,
                "parameters": {
                    "calibration_level": level,
                    "include_non_geometric": False,
                    "outlier_threshold": 0.05,
                },
                "kinematics": {"base_frame": CAMERA, "tool_frame": TARGET},
                "measurements": {
                    "markers": [{
                        "name": "chessboard",
                        "reference_joint": "arm_7_joint",
                        "measurable_dof": [True, True, True, False, False, False],
                    }],
                },
                "data": {"source_file": str(data_file), "number_of_samples": n},
            }
        },
    }
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))


def rms_mm(err):
    return float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))) * 1000


def predict(calib, var, frame: pd.DataFrame):
    """Predicted target points (n, 3) for the rows of ``frame``."""
    cfg = calib.calib_config
    joints = [calib.model.names[i] for i in cfg["actJoint_idx"]]
    q = np.tile(np.asarray(cfg["q0"], float), (len(frame), 1))
    q[:, cfg["config_idx"]] = frame[joints].to_numpy(float)
    pee = calc_updated_fkm(calib.model, calib.data, var, q, dict(cfg, NbSample=len(frame)))
    return pee.reshape(3, -1).T


def implausible(names, values, stds, jac):
    """Reported parameters the data cannot determine, or with a value no TIAGo can have.

    Flags a parameter whose column of the solver's Jacobian is zero (the data do not
    depend on it: its value is whatever the solver started from), whose σ is not finite
    or above 1 (m or rad), or whose value exceeds 0.5 m / π rad.
    """
    out = []
    col = np.linalg.norm(np.asarray(jac), axis=0)
    for n, v, s, c in zip(names, values, stds, col):
        limit = 0.5 if n.startswith(("base_p", "pEE", "d_p", "offsetP")) else np.pi
        why = []
        if c < 1e-6 * col.max():
            why.append("zero Jacobian column")
        if not np.isfinite(s) or s > 1.0:
            why.append("σ not finite" if not np.isfinite(s) else "σ > 1")
        if abs(v) > limit:
            why.append("value out of range")
        if why:
            out.append((n, v, s, "; ".join(why)))
    return out


def run_fold(level, robot_urdf, train, test, tmp: Path, k: int):
    robot = load_robot(robot_urdf)
    train_csv = tmp / f"train_{k}.csv"
    train.to_csv(train_csv, index=False)
    cfg = tmp / f"{level}_{k}.yaml"
    write_config(cfg, level, train_csv, len(train))
    calib = TiagoEyeHand(robot, str(cfg))
    calib.calib_config["known_baseframe"] = False
    calib.calib_config["known_tipframe"] = False
    t0 = time.perf_counter()
    calib.initialize()
    t1 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calib.solve(enable_logging=False, plotting=False)
    t2 = time.perf_counter()
    x = result.x
    tr_err = predict(calib, x, train) - train[["x1", "y1", "z1"]].to_numpy(float)
    te_err = predict(calib, x, test) - test[["x1", "y1", "z1"]].to_numpy(float)
    kept = np.setdiff1d(np.arange(len(train)), calib.outlier_indices)
    names = list(calib.calib_config["param_name"])
    return {
        "train_all": rms_mm(tr_err),
        "train_kept": rms_mm(tr_err[kept]),
        "figaroh_rmse": calib.evaluation_metrics["rmse"] * 1000,
        "test": rms_mm(te_err),
        "t_init": t1 - t0,
        "t_solve": t2 - t1,
        "n_free": len(x),
        "n_excluded": len(calib.outlier_indices),
        "success": bool(result.success),
        "names": names,
        "x": np.asarray(x),
        "std": np.asarray(calib.std_dev, float),
        "implausible": implausible(names, x, calib.std_dev, result.jac),
        "absorbed": list(calib.calib_config.get("absorbed_param_name", [])),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--folds", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--levels", default=",".join(LEVELS))
    ap.add_argument("-v", "--verbose", action="store_true", help="print every parameter")
    args = ap.parse_args()
    logging.disable(logging.WARNING)

    df = pd.read_csv(DATA / "palhey5_401.csv")
    df = df.loc[:, ~df.columns.str.startswith("Unnamed")]  # the trailing commas
    df["torso_lift_joint"] = 0.0
    perm = np.random.default_rng(args.seed).permutation(len(df))
    folds = np.array_split(perm, args.folds)
    urdf = DATA / "tiago_hey5.urdf"
    print(f"FIGAROH baseline, TIAGo, {len(df)} samples, {args.folds}-fold CV (seed {args.seed}); "
          f"camera {CAMERA}, target {TARGET}, 3-D points\n")
    rows, notes, frees = [], [], []
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        for level in args.levels.split(","):
            res = []
            for k in range(args.folds):
                test_idx = np.sort(folds[k])
                train_idx = np.sort(np.concatenate([f for j, f in enumerate(folds) if j != k]))
                r = run_fold(level, urdf, df.iloc[train_idx].reset_index(drop=True),
                             df.iloc[test_idx].reset_index(drop=True), tmp, k)
                res.append(r)
                print(f"  {level} fold {k}: {r['n_free']} free, train {r['train_all']:.1f} "
                      f"(kept {r['train_kept']:.1f}, {r['n_excluded']} excluded), held-out "
                      f"{r['test']:.1f} mm, init {r['t_init']:.2f} s, solve {r['t_solve']:.2f} s"
                      f"{'' if r['success'] else ', NOT converged'}", flush=True)
                if args.verbose:
                    for n, v, s in zip(r["names"], r["x"], r["std"]):
                        print(f"      {n:28s} {v: .6g} ± {s:.3g}")
            rows.append((level, res))
            frees.append(f"{level} ({res[0]['n_free']}): " + ", ".join(res[0]["names"]))
            bad = {}
            for k, r in enumerate(res):
                for n, v, s, why in r["implausible"]:
                    bad.setdefault(n, []).append((k, v, s, why))
            for n, hits in bad.items():
                notes.append(f"{level}: {n} = " + ", ".join(
                    f"{v:.4g} ± {s:.3g} (fold {k}: {why})" for k, v, s, why in hits))
            if res[0]["absorbed"]:
                notes.append(f"{level}: FIGAROH dropped as absorbed by the frames (fold 0): "
                             + ", ".join(res[0]["absorbed"]))
    print("\n| level | free | train RMS (all / kept) mm | held-out RMS mm | excluded (train) "
          "| s per solve (+ init) |")
    print("|---|---|---|---|---|---|")
    for level, res in rows:
        test = [r["test"] for r in res]
        print(f"| {level} | {statistics.median(r['n_free'] for r in res):.0f} | "
              f"{np.mean([r['train_all'] for r in res]):.1f} / "
              f"{np.mean([r['train_kept'] for r in res]):.1f} | {np.mean(test):.1f} "
              f"(folds {', '.join(f'{v:.1f}' for v in test)}) | "
              f"{np.mean([r['n_excluded'] for r in res]):.0f} | "
              f"{statistics.median(r['t_solve'] for r in res):.2f} "
              f"(+ {statistics.median(r['t_init'] for r in res):.2f}) |")
    print("\nFree parameters (fold 0):")
    for f in frees:
        print("  " + f)
    print("\nParameters FIGAROH reports that the data cannot determine or no TIAGo can have\n"
          "(zero Jacobian column, σ not finite or > 1, |translation| > 0.5 m, |angle| > π):")
    for n in notes or ["none"]:
        print("  " + n)


if __name__ == "__main__":
    main()
