"""Both arms of Robonaut calibrated together vs each arm alone, on the same samples (issue
13; on demand):

    .venv/bin/python bench/multiarm.py [--seeds 6] [--n 30,60] [--noise 0.003] [--modes full,complete]

Model ``robonaut-a+both`` (the left arm assumed the mirror of Table I; its as-built truth
the mirror of Table II's errors). Truth: :func:`viscal.sim.truth.as_built` of the seed --
``realistic``: Table II plus the simulator's unmodelled 1 mm / 0.1 deg errors on every
other parameter (the α's, the mounts), which a full calibration cannot represent;
``representable``: Table II only. Data: ``n`` configurations per arm with that hand's
fixture in view (the kinematic simulator, Gaussian noise ``noise`` m per axis). Each seed:
one calibration of both arms on all 2n samples, and one per arm on its own n; the same
mode and priors.

Reported (medians over seeds):

* the posterior sigma of the shared neck and eye-mount parameters, joint / alone (the
  median over the shared parameters free in both);
* the held-out error against the truth of each arm (mean distance over 300 fresh
  configurations per arm, mm), joint and alone.
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from viscal.calibrate.engine import Options, calibrate
from viscal.robots import load_robot
from viscal.sim.truth import as_built, sample_configurations

SHARED = ("neck.", "neck_base.", "eye_mount.")


def samples(truth, n, rng, noise):
    qs, ys, ts = [], [], []
    for t in range(len(truth.fixtures)):
        q = sample_configurations(truth, n, rng, target=t)
        qs.append(q)
        ys.append(truth.predict(q, target=t).points + rng.normal(0, noise, (n, 3)))
        ts.append(np.full(n, t))
    return np.concatenate(qs), np.concatenate(ys), np.concatenate(ts)


def error(model, truth, q, t):
    return float(np.linalg.norm(model.predict(q, target=t).points
                                - truth.predict(q, target=t).points, axis=1).mean())


def one(model, seed, n, noise, mode, representable):
    truth = as_built(model, seed, *((0.0, 0.0) if representable else ()))
    rng = np.random.default_rng([seed, n, 13])
    q, y, t = samples(truth, n, rng, noise)
    qt = np.concatenate([sample_configurations(truth, 300, rng, target=k) for k in (0, 1)])
    tt = np.repeat([0, 1], 300)
    opts = Options(folds=3 if mode == "complete" else 0)
    joint = calibrate(model, q, y, mode, options=opts, targets=t)
    sj = {p.name: p.sigma for p in joint.parameters if p.free}
    out = {}
    for k, arm in enumerate(("right", "left")):
        alone = calibrate(model, q[t == k], y[t == k], mode, options=opts, targets=t[t == k])
        sa = {p.name: p.sigma for p in alone.parameters if p.free}
        shared = [nm for nm in sa if nm.startswith(SHARED) and nm in sj]
        out[arm] = {"sigma_ratio": float(np.median([sj[nm] / sa[nm] for nm in shared]))
                    if shared else float("nan"),
                    "joint": error(joint.model, truth, qt[tt == k], k) * 1000,
                    "alone": error(alone.model, truth, qt[tt == k], k) * 1000}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--n", default="30,60")
    ap.add_argument("--noise", type=float, default=0.003)
    ap.add_argument("--modes", default="full")
    args = ap.parse_args()
    model = load_robot("robonaut-a+both")
    print(f"robonaut-a+both, noise {args.noise * 1000:g} mm per axis, {args.seeds} seeds; "
          "errors vs truth on 300 held-out configurations per arm (mm, medians)")
    print("| truth | mode | n per arm | arm | σ shared, joint / alone | joint mm | alone mm | "
          "joint ≤ alone (seeds) |")
    print("|---|---|---|---|---|---|---|---|")
    for representable in (False, True):
        for mode in args.modes.split(","):
            for n in (int(v) for v in args.n.split(",")):
                runs = [one(model, s, n, args.noise, mode, representable) for s in range(args.seeds)]
                for arm in ("right", "left"):
                    r = [x[arm] for x in runs]
                    wins = sum(x["joint"] <= x["alone"] for x in r)
                    print(f"| {'representable' if representable else 'realistic'} | {mode} | {n} "
                          f"| {arm} | {statistics.median(x['sigma_ratio'] for x in r):.2f} | "
                          f"{statistics.median(x['joint'] for x in r):.2f} | "
                          f"{statistics.median(x['alone'] for x in r):.2f} | {wins}/{len(r)} |",
                          flush=True)


if __name__ == "__main__":
    main()
