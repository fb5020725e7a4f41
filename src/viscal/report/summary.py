"""A calibration result as text (paper-style tables) and as one JSON object (SI units)."""

from __future__ import annotations

import math

import numpy as np

from viscal.calibrate.engine import CalibrationResult
from viscal.calibrate.evaluate import stats
from viscal.kinematics.elements import DISPLAY, SI_UNIT, DHJoint
from viscal.report.targets import target_lines
from viscal.report.tables import dh_table, error_line, other_parameters, rotation_line, urdf_table


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _with_rotation(st: dict, rot: dict | None) -> dict:
    return {**st, "rotation": rot} if rot is not None else st


def _clean_stats(d: dict) -> dict:
    return {m: (_clean_stats(v) if isinstance(v, dict) and m == "rotation" else _clean(v))
            for m, v in d.items()}


def error_blocks(res: CalibrationResult, test_before: dict | None = None,
                 test_after: dict | None = None) -> dict:
    """The ``errors`` block: before/after x train/train_inliers/test, each the distance
    statistics (m) and, for pose measurements, ``rotation``: the same statistics of the
    rotation angles (rad)."""
    empty = stats(np.zeros(0))
    rot = res.rotation or {}
    r_empty = empty if res.rotation else None
    t_before = test_before or (_with_rotation(empty, r_empty))
    t_after = test_after or (_with_rotation(empty, r_empty))
    errors = {
        "before": {"train": _with_rotation(res.before, rot.get("before")), "test": t_before},
        "after": {"train": _with_rotation(res.after, rot.get("after")),
                  "train_inliers": _with_rotation(res.after_inliers, rot.get("after_inliers")),
                  "test": t_after},
    }
    return {k: {s: _clean_stats(d) for s, d in v.items()} for k, v in errors.items()}


def result_dict(res: CalibrationResult, test_before: dict | None = None,
                test_after: dict | None = None, closed_form: dict | None = None,
                by_target: dict | None = None) -> dict:
    """The JSON contract of ``viscal calibrate --json``: errors in metres (rotation
    errors in rad, under ``rotation`` beside the position statistics), parameters in SI
    units, sigma null where a parameter was not estimated; ``mounts``: the calibrated
    camera and target mounts as transforms in their parent frames
    (:mod:`viscal.calibrate.mounts`); ``closed_form``: the closed-form cross-check
    (:func:`viscal.calibrate.closedform.cross_check`) or null; ``errors_by_target``: for
    a set measuring several targets, each target's errors
    (:func:`viscal.report.targets.target_errors`) or null."""
    from viscal.calibrate.mounts import mounts_dict

    errors = error_blocks(res, test_before, test_after)
    return {
        "mode": res.mode,
        "robot": res.initial.name,
        "solver": res.solver,
        "loss": res.loss,
        "errors": errors,
        "errors_by_target": None if by_target is None else {
            name: {w: {s: _clean_stats(d) for s, d in parts.items()} for w, parts in row.items()}
            for name, row in by_target.items()},
        "parameters": [{"name": p.name, "value": p.value, "prior": p.prior,
                        "sigma": _clean(p.sigma), "free": p.free, "status": p.status,
                        "tied_to": p.tied_to, "unit": SI_UNIT[p.kind],
                        "prior_sigma": _clean(p.prior_sigma), "prior_share": p.prior_share,
                        "decided_by": ("prior" if p in res.prior_decided else "data")
                        if p.status == "free" else None}
                       for p in res.parameters],
        "priors": res.priors,
        "noise": _clean(res.noise),
        "noise_model": _noise_model(res.noise_model),
        "board_scale": res.board_scale,
        "predicted": _predicted(res.predicted),
        "prior_decided": [p.name for p in res.prior_decided],
        "levels": [{k: _clean(v) for k, v in row.items()} for row in res.levels],
        "sessions": res.sessions,
        "n_free": res.n_free,
        "unidentifiable": [{"name": n, "reason": r} for n, r in res.unidentifiable],
        "rejected": [{"index": i, "reason": r} for i, r in res.rejected],
        "correlated": [{"a": a, "b": b, "rho": rho} for a, b, rho in res.correlated],
        "observability": {k: _clean(v) for k, v in res.observability.items()},
        "mounts": mounts_dict(res.model, res.initial),
        "closed_form": closed_form,
        "nfev": res.nfev,
        "seconds": res.seconds,
        "message": res.message,
    }


def _noise_model(nm: dict | None) -> dict | None:
    """The weighting used and the noise floor (SI: m, rad), every candidate's predicted
    held-out RMS (m, rad)."""
    if not nm:
        return None
    return {"weights": nm["weights"], "asked": nm["asked"], "floor": nm["floor"],
            "candidates": {k: {a: _clean(b) for a, b in v.items()}
                           for k, v in nm["candidates"].items()}}


def noise_model_lines(res: CalibrationResult) -> list[str]:
    """Text of the weighting chosen, the noise floor and the board-scale check."""
    nm, out = res.noise_model, []
    if nm and (nm["candidates"] or nm["floor"]):
        fl = nm["floor"]
        line = f"  weighting: {nm['weights']}" + (" (chosen by predicted held-out error)"
                                                  if nm["asked"] == "auto" else "")
        if fl:
            line += f"; noise floor {fl['translation_m'] * 1000:.3g} mm"
            if fl.get("rotation_rad") is not None:
                line += f", {math.degrees(fl['rotation_rad']):.3g} deg per axis"
        out.append(line)
        for k, v in nm["candidates"].items():
            rot = (f", {math.degrees(v['rotation_rms']):.3g} deg" if v.get("rotation_rms")
                   is not None else "")
            out.append(f"    {'*' if k == nm['weights'] else ' '} {k:<17} predicted held-out "
                       f"rms {v['translation_rms'] * 1000:.3g} mm{rot}  [{v['folds']} folds]")
    if res.board_scale:
        from viscal.calibrate.boardscale import lines
        out += ["  " + t for t in lines(res.board_scale, getattr(res, "board_square", None))]
    return out


def _predicted(pred: dict | None) -> dict | None:
    if not pred:
        return None
    return {k: (_predicted(v) if k == "regions" else _clean(v)) for k, v in pred.items()
            if k != "per_sample"}


def _held_out_lines(res: CalibrationResult) -> list[str]:
    """The predicted held-out error, the measurement noise and, for complete mode, the
    ladder of parameter sets it chose from."""
    out = []
    if res.predicted:
        p = res.predicted
        out.append(error_line("  predicted held-out (CV)", p) +
                   f"  [{p['folds']}-fold, {p['method']}]")
        if p.get("regions"):
            out.append(error_line("  predicted, unlike the training", p["regions"]) +
                       f"  [{p['folds']}-fold, {p['regions']['method']}]")
    if math.isfinite(res.noise):
        out.append(f"  measurement noise the fit estimates: {res.noise * 1000:.2f} mm per axis"
                   + ("" if res.priors else " (no priors)") +
                   (" (in the units of the weighting)" if res.noise_model and
                    res.noise_model["weights"] != "none" else ""))
    out += noise_model_lines(res)
    if res.levels:
        out += ["", "Complete mode: parameter sets by predicted held-out error (cm):"]
        for row in res.levels:
            out.append(f"  {'*' if row['chosen'] else ' '} {row['level']:<16} {row['n_free']:3d} "
                       f"free   training rms {row['train_rms'] * 100:6.2f}   predicted rms "
                       f"{row['predicted_rms'] * 100:6.2f}, unlike the training "
                       f"{row['predicted_regions_rms'] * 100:6.2f}")
        out.append("  (* chosen: a richer set is taken only if it predicts new configurations "
                   "better by more than one standard error, and regions unlike the training "
                   "no worse than the first set)")
    return out


def result_text(res: CalibrationResult, title: str, test_before: dict | None = None,
                test_after: dict | None = None, noise_note: str = "",
                closed_form: dict | None = None, by_target: dict | None = None) -> str:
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
        for lab, n in (test_after or {}).get("refit", {}).items():
            out.append(f"  (held-out session {lab!r}: its mount refitted on its first {n} "
                       "samples, tested on the rest)")
    out += _held_out_lines(res)
    out += target_lines(by_target, error_line)
    rot = res.rotation
    if rot:
        out += ["", "Rotation errors (angle between predicted and measured target orientation, "
                "degrees):",
                rotation_line("  before, training samples", rot["before"]),
                rotation_line("  after,  training samples", rot["after"])]
        if res.rejected:
            out.append(rotation_line("  after,  training inliers", rot["after_inliers"]))
        if test_before is not None and "rotation" in (test_after or {}):
            out += [rotation_line("  before, held-out samples", test_before.get("rotation")),
                    rotation_line("  after,  held-out samples", test_after["rotation"])]
    if res.model.meta.get("urdf"):
        from viscal.calibrate.mounts import mount_lines, mounts
        ms = mounts(res.model, res.initial)
        if ms:
            out += ["", "Calibrated mounts (transform of the frame in its parent link; m, "
                        "quaternion qx qy qz qw, rpy rad):", *mount_lines(ms)]
    if closed_form:
        from viscal.calibrate.closedform import cross_check_lines
        out += ["", *cross_check_lines(closed_form)]
    ob = res.observability
    out += ["", f"{res.n_free} parameters estimated in {res.seconds * 1000:.1f} ms "
                f"({res.nfev} evaluations); condition number (of those the data decide) "
                f"{ob.get('condition', float('nan')):.1f}, "
                + ", ".join(f"{k} {ob[k]:.3g}" for k in ("O1", "O2", "O3", "O4", "O5") if k in ob)]
    if res.unidentifiable:
        out += ["", "Not determined by these data (held at their prior values):"]
        out += [f"  {n}: {r}" for n, r in res.unidentifiable]
    if res.prior_decided:
        out += ["", "Decided by the prior, not the data (the prior's share of the posterior "
                    "variance > 50 %):"]
        out += [f"  {p.name}: {_fmt(p, p.value)} +- {_fmt(p, p.sigma)} (prior sigma "
                f"{_fmt(p, p.prior_sigma)}, prior share {p.prior_share:.0%})"
                for p in res.prior_decided]
    if res.sessions:
        out += ["", "Per-session mounts (cm, deg):"]
        for lab, vals in res.sessions.items():
            out.append(f"  {lab}: " + ", ".join(
                f"{n} {_fmt(next(q for q in res.parameters if q.name == n), v)}"
                for n, v in vals.items()))
    if res.correlated:
        out += ["", "Strongly correlated estimates (|rho| > 0.95):"]
        out += [f"  {a} ~ {b}: rho = {rho:+.3f}" for a, b, rho in res.correlated[:10]]
    if res.rejected:
        out += ["", f"Rejected samples ({len(res.rejected)}):"]
        out += [f"  sample {i}: {r}" for i, r in res.rejected]
    if res.message:
        out += ["", f"Note: {res.message}"]
    return "\n".join(out)


def _fmt(p, v: float) -> str:
    """A value for display: degrees for angles, cm for lengths, deg/(N m) for compliance."""
    if not math.isfinite(v):
        return "none"
    scale, unit = DISPLAY[p.kind]
    return f"{v * scale:.3g} {unit}"


def _is_dh(res: CalibrationResult, name: str) -> bool:
    m = res.model
    info = m.infos[m.index[name]]
    if info.chain is None:
        return False
    el = next(e for e in m.chains[info.chain].elements if e.name == info.element)
    return isinstance(el, DHJoint)
