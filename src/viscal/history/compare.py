"""The change between two calibrations: is it real or noise, and what does it do at the hand?

* **Joint test** -- over the parameters free in both, the change ``d = b - a`` against the
  covariance of the change ``S = S_a + S_b`` (independent data; with a shared prior this
  over-states the variance, so the test errs towards "noise"): ``chi2 = d^T S^+ d`` on the
  rank ``r`` of ``S`` (eigenvalues below 1e-10 of the largest dropped), p-value from the
  chi-squared distribution with ``r`` degrees of freedom; significant when ``p < alpha``.
* **Per-parameter tests** -- ``z = d_k / sqrt(S_kk)``, significant when ``|z|`` exceeds the
  two-sided Bonferroni bound ``z_crit = Phi^-1(1 - alpha / (2 F))`` over the F common
  parameters, so that the chance of naming any parameter of an unchanged robot is at most
  ``alpha``.
* **Effect at the hand** -- both calibrated models predict the target (eye frame) at
  ``n`` configurations where the camera sees the hand (within joint limits, seeded); the
  distances between their predictions (m): mean, RMS, max; per parameter, the same
  mean with only that parameter changed from ``a`` to ``b``; and ``hand_changed``, with
  only the parameters the per-parameter tests name changed (the real part of the change:
  the whole ``hand`` includes the noise of every estimate, ~1 mm for a daily calibration
  on 80 samples at 2 mm).
"""

from __future__ import annotations

import math

import numpy as np

from viscal.history.query import Calibration

ALPHA = 0.01
N_CONFIGS = 500
MAX_CONFIGS = 20_000  # workspace sample bound: measured 270 MB peak and 9 s (100,000: 750 MB)


def check_alpha(alpha: float) -> float:
    """The significance level, in (0, 1) (DataError otherwise)."""
    from viscal.errors import DataError
    if not (isinstance(alpha, (int, float)) and 0 < alpha < 1):
        raise DataError(f"the significance level alpha (--alpha) must be in (0, 1), got {alpha!r}")
    return float(alpha)


def check_configs(n: int) -> int:
    """The workspace sample size, 1 to :data:`MAX_CONFIGS` (DataError otherwise)."""
    from viscal.errors import DataError
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_CONFIGS:
        raise DataError(f"the workspace sample (--configs) must be 1 to {MAX_CONFIGS} "
                        f"configurations, got {n!r}")
    return int(n)


def check_threshold(threshold: float) -> float:
    """The drift alarm threshold (m), positive and finite (DataError otherwise)."""
    from viscal.errors import DataError
    if not (isinstance(threshold, (int, float)) and math.isfinite(threshold) and threshold > 0):
        mm = threshold * 1e3 if isinstance(threshold, (int, float)) else threshold
        raise DataError(f"the drift alarm threshold (--drift-mm) must be a positive number of "
                        f"mm, got {mm!r}")
    return float(threshold)


def workspace(model, n: int = N_CONFIGS, seed: int = 0) -> np.ndarray:
    """(n, J) rad: configurations within the joint limits where ``model``'s camera sees the
    fixture (uniform within the limits if none can be found)."""
    from viscal.errors import CalibrationError
    from viscal.sim.truth import sample_configurations

    rng = np.random.default_rng([seed, 0x4A2D])
    try:
        return sample_configurations(model, n, rng, max_draws=200_000)
    except CalibrationError:
        lo, hi = model.joint_limits[:, 0], model.joint_limits[:, 1]
        return rng.uniform(lo, hi, size=(n, len(lo)))


def _common(a: Calibration, b: Calibration) -> list[str]:
    ia, ib = set(a.cov_names), set(b.cov_names)
    return [n for n in a.cov_names if n in ib and n in ia and "@" not in n
            and a.params.get(n, {}).get("status") == "free"
            and b.params.get(n, {}).get("status") == "free"]


def _sub(cal: Calibration, names: list[str]) -> np.ndarray:
    idx = [cal.cov_names.index(n) for n in names]
    return cal.cov[np.ix_(idx, idx)]


def diff(a: Calibration, b: Calibration, alpha: float = ALPHA, n_configs: int = N_CONFIGS,
         seed: int = 0, configs: np.ndarray | None = None,
         cross: tuple[list[str], np.ndarray] | None = None) -> dict:
    """The comparison of calibration ``b`` with ``a`` (see the module's docstring), as a
    JSON-ready dict: ``significant``, ``chi2``, ``dof``, ``p``, ``parameters`` (each with
    ``change``, ``sigma``, ``z``, ``p``, ``significant``, ``hand_mean``), ``hand`` (m).
    ``configs``: a workspace sample to use instead of drawing one (repeated comparisons).
    ``cross``: (names, X), the covariance ``Cov(a, b)`` of the two estimates over ``names``
    when they share data (``viscal watch``'s overlapping windows); the change's covariance
    is then ``S_a + S_b - X - X^T`` (default: independent, X = 0)."""
    from scipy.stats import chi2 as chi2_dist, norm

    alpha = check_alpha(alpha)
    if configs is None:
        n_configs = check_configs(n_configs)
    names = _common(a, b)
    out: dict = {"a": a.id, "b": b.id, "robot_a": a.robot, "robot_b": b.robot,
                 "alpha": alpha, "common": names}
    d = np.array([b.params[n]["value"] - a.params[n]["value"] for n in names])
    ma, mb = a.model(), b.model()
    q = workspace(ma, n_configs, seed) if configs is None else configs
    pa = ma.predict(q).points
    disp = np.linalg.norm(mb.predict(q).points - pa, axis=1)
    out["hand"] = {"n": int(len(q)), "mean": float(disp.mean()),
                   "rms": float(np.sqrt(np.mean(disp ** 2))), "max": float(disp.max())}
    rows = []
    if names:
        s = _sub(a, names) + _sub(b, names)
        if cross is not None:
            ix = [list(cross[0]).index(n) for n in names]
            x = np.asarray(cross[1], dtype=float)[np.ix_(ix, ix)]
            s = s - x - x.T
        ok = np.isfinite(s).all()
        w, v = np.linalg.eigh(s) if ok else (np.zeros(len(names)), np.eye(len(names)))
        keep = w > max(w.max(initial=0.0), 0.0) * 1e-10
        r = int(keep.sum())
        c2 = float(np.sum((v[:, keep].T @ d) ** 2 / w[keep])) if r else math.nan
        p = float(chi2_dist.sf(c2, r)) if r else math.nan
        sd = np.sqrt(np.clip(np.diag(s), 0, None))
        z_crit = float(norm.isf(alpha / (2 * len(names))))
        base = ma.values.copy()
        for k, n in enumerate(names):
            z = float(d[k] / sd[k]) if sd[k] > 0 else math.nan
            one = base.copy()
            one[ma.index[n]] = b.params[n]["value"]
            hm = float(np.linalg.norm(ma.predict(q, params=one).points - pa, axis=1).mean())
            rows.append({"name": n, "joint": n.rsplit(".", 1)[0], "kind": a.params[n]["kind"],
                         "a": a.params[n]["value"], "b": b.params[n]["value"],
                         "change": float(d[k]), "sigma": float(sd[k]), "z": z,
                         "p": float(2 * norm.sf(abs(z))) if math.isfinite(z) else None,
                         "significant": bool(math.isfinite(z) and abs(z) > z_crit),
                         "hand_mean": hm})
        out.update({"chi2": c2, "dof": r, "p": p, "z_crit": z_crit,
                    "significant": bool(r and p < alpha)})
    else:
        out.update({"chi2": None, "dof": 0, "p": None, "z_crit": None, "significant": False,
                    "note": "no parameter is free in both calibrations"})
    out["parameters"] = rows
    out["changed"] = [r["name"] for r in rows if r["significant"]]
    if out["changed"]:
        part = ma.values.copy()
        for n in out["changed"]:
            part[ma.index[n]] = b.params[n]["value"]
        ds = np.linalg.norm(ma.predict(q, params=part).points - pa, axis=1)
        out["hand_changed"] = {"mean": float(ds.mean()), "max": float(ds.max())}
    else:
        out["hand_changed"] = {"mean": 0.0, "max": 0.0}
    return out


def drift(a: Calibration, b: Calibration, threshold: float, alpha: float = ALPHA,
          n_configs: int = N_CONFIGS, seed: int = 0, configs: np.ndarray | None = None,
          cross: tuple[list[str], np.ndarray] | None = None,
          per_parameter: bool = False) -> dict:
    """The drift alarm on ``b`` against the previous calibration ``a``: ``alarm`` when the
    change is significant *and* its real part moves the predicted target by more than
    ``threshold`` m on average over the workspace sample -- the real part being the
    parameters the per-parameter tests name (``hand_changed``; the whole change, noise
    included, when the joint test alone is significant); ``joints`` names those
    parameters' joints (elements), largest effect first.

    ``per_parameter``: a parameter the per-parameter (Bonferroni) tests name makes the
    change significant too, not only the joint test (each at ``alpha``, so at most
    ``2 alpha`` together). A step of one parameter is diluted in the joint test's F
    degrees of freedom (``viscal watch``: a 0.5 deg elbow step at z = 3.6 with the joint
    p still 0.03 on 10 offsets); the effect gate then decides on that parameter alone.
    ``cross``: see :func:`diff`."""
    threshold = check_threshold(threshold)
    out = diff(a, b, alpha, n_configs, seed, configs, cross)
    out["threshold"] = threshold
    effect = out["hand_changed"]["mean"] if out["changed"] else out["hand"]["mean"]
    out["effect"] = effect
    sig = out["significant"] or (per_parameter and bool(out["changed"]))
    out["alarm"] = bool(sig and effect > threshold)
    sig = sorted((r for r in out["parameters"] if r["significant"]), key=lambda r: -r["hand_mean"])
    joints = []
    for r in sig:
        if r["joint"] not in joints:
            joints.append(r["joint"])
    out["joints"] = joints
    return out
