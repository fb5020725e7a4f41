"""Model selection for ``complete`` mode: free what predicts held-out data best.

Freeing every identifiable parameter fits the training samples best, but on a small or
clustered set the extra origin corrections fit the poses that were measured and mislead
everywhere else (a real TIAGo, 70 samples: 8.5 mm on training, 32 mm held-out against
21 mm with joint offsets only). So ``complete`` calibrates a ladder of nested parameter
sets --

1. ``offsets+mounts``: joint offsets, camera and target mounting (FIGAROH's joint-offset
   level, the paper's daily calibration plus the mounts);
2. ``+vision``: and the camera's measurement strain (where the model has one);
3. ``complete``: every parameter (base transforms, origin corrections / DH geometry,
   compliance, ...)

(A rung with the base transforms alone never predicted better on the TIAGo data or the
simulated Robonaut: a base correction is mostly a mount correction.)

-- each warm-started from the one before, predicts each one's held-out error by
cross-validation (:mod:`viscal.calibrate.crossval`: random folds, and workspace regions
unlike the training, the harder test), and moves up a rung only as :func:`_climbs`
allows: better than the noise of that prediction (one standard error of the paired
per-sample difference of squared errors) on new configurations, and, on regions it has not
seen, not measurably worse than the joint-offset level. A richer result that cannot be told apart from a simpler one
is not taken.
"""

from __future__ import annotations

import math

import numpy as np

from viscal.calibrate.selection import Selection
from viscal.errors import CalibrationError

# the time offset (group time) is a nuisance like the mounts: in every rung
LADDER = (("offsets+mounts", {"offsets", "camera", "target", "time"}),
          ("+vision", {"offsets", "camera", "target", "vision", "time"}),
          ("complete", None))


def _better(rich: np.ndarray, simple: np.ndarray) -> tuple[bool, float, float]:
    """Whether per-sample held-out distances ``rich`` beat ``simple`` by more than one
    standard error of the paired difference of squares; (verdict, gain m^2, se m^2)."""
    ok = np.isfinite(rich) & np.isfinite(simple)
    if ok.sum() < 3:
        return False, math.nan, math.nan
    d = simple[ok] ** 2 - rich[ok] ** 2
    gain, se = float(d.mean()), float(d.std(ddof=1) / math.sqrt(ok.sum()))
    return gain > se, gain, se


def _regions(res) -> dict | None:
    return (res.predicted or {}).get("regions")


def _climbs(rich, simple, base, rule: str, row: dict) -> bool:
    """Whether the richer result is taken over the simpler one (the current choice) under
    ``rule``, ``base`` being the first rung (the joint-offset level); the gains and their
    standard errors go to ``row``:

    * ``both`` (default): it predicts new configurations like the training ones (random
      folds) better than the current choice by > 1 SE, *and* workspace regions unlike the
      training not worse than the joint-offset level by > 1 SE -- better where the robot
      will work, never measurably worse than the simplest calibration where it has not been;
    * ``regions``: it predicts the regions better than the current choice by > 1 SE."""
    if not (rich.predicted and simple.predicted and _regions(rich) and _regions(simple)
            and _regions(base)):
        return False
    up, gain, se = _better(rich.predicted["per_sample"], simple.predicted["per_sample"])
    if rule == "regions":
        up_r, gain_r, se_r = _better(_regions(rich)["per_sample"], _regions(simple)["per_sample"])
        row.update(gain_m2=gain, se_m2=se, regions_gain_m2=gain_r, regions_se_m2=se_r)
        return up_r
    _, gain_r, se_r = _better(_regions(rich)["per_sample"], _regions(base)["per_sample"])
    row.update(gain_m2=gain, se_m2=se, regions_gain_m2=gain_r, regions_se_m2=se_r)
    return up and not gain_r < -se_r


def complete(model, data, sel: Selection, opts, plan, fit, start=None):
    """The complete-mode result: the rung of :data:`LADDER` chosen by predicted held-out
    error, with the table of every rung in ``levels``."""
    groups = {i.name: i.group for i in model.infos}
    rungs, seen = [], set()
    for name, wanted in LADDER:
        keep = [n for n in sel.free if wanted is None or groups[n] in wanted]
        if keep and tuple(keep) not in seen:
            seen.add(tuple(keep))
            rungs.append((name, sel.restrict(keep)))
    # identifiability at the prior is judged at the same points for every rung: the
    # Jacobians of the widest one, computed once
    from viscal.calibrate.fitparts import generic_jacobians, prior_sigma_vector as _sigmas
    widest = plan.layout(model, sel, model.values, _sigmas(model, opts))
    generic = (widest.names, generic_jacobians(model, data, widest, widest.prior, opts.seed))
    results, noise = [], None  # the first rung starts from ``start`` (None: the prior)
    for k, (name, s) in enumerate(rungs):
        try:
            res = fit(model, data, s, opts, plan, "complete", start=start, generic=generic,
                      noise=noise)
        except CalibrationError:
            if k == 0:
                raise
            break  # too few samples for the richer sets: the ladder stops here
        results.append((name, res))
        start, noise = res.model.values, res.noise
    chosen = 0
    table = []
    for k, (name, res) in enumerate(results):
        row = {"level": name, "n_free": res.n_free, "train_rms": res.after_inliers["rms"],
               "predicted_rms": (res.predicted or {}).get("rms", math.nan),
               "predicted_regions_rms": (_regions(res) or {}).get("rms", math.nan),
               "gain_m2": math.nan, "se_m2": math.nan,
               "regions_gain_m2": math.nan, "regions_se_m2": math.nan}
        if k > 0 and _climbs(res, results[chosen][1], results[0][1], opts.choose_by, row):
            chosen = k
        table.append(row)
    for k, row in enumerate(table):
        row["chosen"] = k == chosen
    best = results[chosen][1]
    best.levels = table
    best.nfev = sum(r.nfev for _, r in results)
    return best
