"""A calibration result as text (paper-style tables) and as one JSON object (SI units)."""

from __future__ import annotations

import math

import numpy as np

from viscal.calibrate.engine import CalibrationResult
from viscal.calibrate.evaluate import stats
from viscal.kinematics.elements import SI_UNIT, DHJoint
from viscal.report.tables import dh_table, error_line, other_parameters, urdf_table


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def result_dict(res: CalibrationResult, test_before: dict | None = None,
                test_after: dict | None = None) -> dict:
    """The JSON contract of ``viscal calibrate --json``: errors in metres, parameters in
    SI units, sigma null where a parameter was not estimated."""
    empty = stats(np.zeros(0))
    errors = {
        "before": {"train": res.before, "test": test_before or empty},
        "after": {"train": res.after, "train_inliers": res.after_inliers,
                  "test": test_after or empty},
    }
    errors = {k: {s: {m: _clean(v) for m, v in d.items()} for s, d in v.items()}
              for k, v in errors.items()}
    return {
        "mode": res.mode,
        "robot": res.initial.name,
        "solver": res.solver,
        "loss": res.loss,
        "errors": errors,
        "parameters": [{"name": p.name, "value": p.value, "prior": p.prior,
                        "sigma": _clean(p.sigma), "free": p.free, "status": p.status,
                        "tied_to": p.tied_to, "unit": SI_UNIT[p.kind]}
                       for p in res.parameters],
        "n_free": res.n_free,
        "unidentifiable": [{"name": n, "reason": r} for n, r in res.unidentifiable],
        "rejected": [{"index": i, "reason": r} for i, r in res.rejected],
        "correlated": [{"a": a, "b": b, "rho": rho} for a, b, rho in res.correlated],
        "observability": {k: _clean(v) for k, v in res.observability.items()},
        "nfev": res.nfev,
        "seconds": res.seconds,
        "message": res.message,
    }


def result_text(res: CalibrationResult, title: str, test_before: dict | None = None,
                test_after: dict | None = None, noise_note: str = "") -> str:
    """Human-readable report: errors before/after, the DH table with σ, other estimated
    parameters, what could not be identified, rejected samples."""
    sig = {p.name: p.sigma for p in res.parameters if p.free}
    estimated = {p.name for p in res.parameters if p.free}
    out = [t for t in (dh_table(res.model, f"{title}. ANGLES ARE IN DEGREES AND LENGTHS IN CM.",
                                sig, only=("theta",) if res.mode == "daily" else None),
                       urdf_table(res.model, f"{title}: URDF JOINTS (CM, DEG).", sig)) if t]
    others = [n for n in estimated if not _is_dh(res, n)]
    if others:
        listed = other_parameters(res.model, others, sig, skip_urdf=True)
        if listed:
            out += ["", "Other estimated parameters (cm, deg):", listed]
    out += ["", f"Errors ({res.mode} calibration, {res.solver}, loss {res.loss}"
                f"{', ' + noise_note if noise_note else ''}):",
            error_line("  before, training samples", res.before),
            error_line("  after,  training samples", res.after)]
    if res.rejected:
        out.append(error_line("  after,  training inliers", res.after_inliers))
    if test_before is not None:
        out += [error_line("  before, held-out samples", test_before),
                error_line("  after,  held-out samples", test_after)]
    ob = res.observability
    out += ["", f"{res.n_free} parameters estimated in {res.seconds * 1000:.1f} ms "
                f"({res.nfev} evaluations); condition number {ob.get('condition', float('nan')):.1f}, "
                + ", ".join(f"{k} {ob[k]:.3g}" for k in ("O1", "O2", "O3", "O4", "O5") if k in ob)]
    if res.unidentifiable:
        out += ["", "Not determined by these data (held at their prior values):"]
        out += [f"  {n}: {r}" for n, r in res.unidentifiable]
    if res.correlated:
        out += ["", "Strongly correlated estimates (|rho| > 0.95):"]
        out += [f"  {a} ~ {b}: rho = {rho:+.3f}" for a, b, rho in res.correlated[:10]]
    if res.rejected:
        out += ["", f"Rejected samples ({len(res.rejected)}):"]
        out += [f"  sample {i}: {r}" for i, r in res.rejected]
    if res.message:
        out += ["", f"Note: {res.message}"]
    return "\n".join(out)


def _is_dh(res: CalibrationResult, name: str) -> bool:
    m = res.model
    info = m.infos[m.index[name]]
    if info.chain is None:
        return False
    el = next(e for e in m.chains[info.chain].elements if e.name == info.element)
    return isinstance(el, DHJoint)
