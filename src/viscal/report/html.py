"""The calibration report: one self-contained HTML file (figures embedded as base64 PNG)
and the same figures as PNG files beside it.

Contents: the errors before and after (distances and, for pose measurements, rotation
angles; training and held-out samples); the DH tables before and after in the paper's
layout (degrees and cm, σ under each estimate) for DH models; the estimated parameters
grouped (joints, mounts, origins, strain, compliance) with σ and the prior's share; the
calibrated mounts as transforms in their parent links and the closed-form cross-check;
the identifiability table (what was held and why, condition number, O1–O5, strongly
correlated pairs); the rejected samples and the samples the set marks invalid; figures:
error per sample before/after (held-out samples after the training ones), rotation error
per sample, error histogram, measured vs predicted points in 3-D, residuals against each
joint, the correlation matrix of the estimates. A set measuring several targets (a model
with several arms) adds each target's errors: rows in the errors table and a figure. Every number in the API is SI; the
report's tables are in cm and degrees and say so.
"""

from __future__ import annotations

import base64
import html
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from viscal import __version__
from viscal.calibrate.engine import CalibrationResult
from viscal.errors import ViscalError
from viscal.fileio import atomic_write_bytes
from viscal.kinematics.elements import ANGLE, DISPLAY
from viscal.report import figures
from viscal.report.tables import DH_ROWS, dh_columns

FIGURES = ("errors", "histogram", "points3d", "residuals")  # in every report
# the figures of some reports: rotation errors (pose measurements), the correlation matrix
# (more than one estimated parameter); ORDER is how the report shows them all
OPTIONAL_FIGURES = ("rotation", "correlation", "targets")
ORDER = ("errors", "targets", "rotation", "histogram", "points3d", "residuals", "correlation")
CAPTIONS = {
    "targets": "Mean distance error of each target (arm) before (blue) and after (green), "
               "training samples filled, held-out hatched; the black tick is the rms.",
    "rotation": "Rotation error (angle between the predicted and the measured target "
                "orientation, degrees) of every sample before (blue) and after (green).",
    "correlation": "Posterior correlation of the estimated parameters (−1 blue, +1 red): "
                   "pairs near ±1 are what these data barely tell apart.",
    "errors": "Distance error of every sample before (blue, previous calibration) and after "
              "(green, updated calibration) the calibration; held-out samples (triangles) "
              "after the training ones.",
    "histogram": "Histogram of the distance errors before and after.",
    "points3d": "Measured fixture centres (red) and the predictions before (blue) and after "
                "(green), in the eye frame.",
    "residuals": "Residuals after calibration (prediction − measurement, per axis) against each "
                 "joint angle: a trend or a periodic pattern is an effect the model lacks.",
}


@dataclass
class Report:
    html: str
    figures: dict[str, bytes] = field(default_factory=dict)
    seconds: float = 0.0


def _e(s) -> str:
    return html.escape(str(s))


def _disp(kind: str, v: float) -> float:
    return v * DISPLAY[kind][0]


def _fmt(v: float, digits: int = 3) -> str:
    return f"{v:.{digits}f}" if np.isfinite(v) else "–"


def dh_html(model, caption: str, sigmas: dict[str, float] | None = None) -> str:
    """The model's DH parameters like the paper's tables (deg, cm), σ under each estimate."""
    cols = dh_columns(model)
    head = "".join(f"<th>{_e(t)}</th>" for _, t, _ in cols)
    rows = []
    for fld, label, unit in DH_ROWS:
        if fld == "beta" and all(el.beta is None for _, _, el in cols):
            continue
        kind = ANGLE if fld in ("theta", "alpha", "beta") else "length"
        cells, scells = [], []
        for cname, _, el in cols:
            v = getattr(el, fld)
            if v is None:
                cells.append("<td>–</td>")
                scells.append("<td></td>")
                continue
            cells.append(f"<td>{_fmt(_disp(kind, v))}</td>")
            s = (sigmas or {}).get(f"{cname}.{el.name}.{fld}", float("nan"))
            scells.append(f"<td class='sigma'>±{_fmt(_disp(kind, s))}</td>" if np.isfinite(s)
                          else "<td></td>")
        rows.append(f"<tr><th>{_e(label)} ({unit})</th>{''.join(cells)}</tr>")
        if sigmas is not None and any("±" in c for c in scells):
            rows.append(f"<tr class='sigma'><th>σ</th>{''.join(scells)}</tr>")
    return (f"<table class='dh'><caption>{_e(caption)}</caption>"
            f"<tr><th></th>{head}</tr>{''.join(rows)}</table>")


GROUPS = (("Joints: offsets", ("offsets",)), ("Mounts: camera and target", ("camera", "target")),
          ("Origins: joint origins and base", ("geometry", "base")),
          ("Camera measurement strain", ("vision",)), ("Joint compliance", ("compliance",)))


def parameter_tables(params, skip: set[str] = frozenset()) -> str:
    """The estimated parameters by group (joints, mounts, origins, ...): before, after,
    σ and unit in display units (deg, cm), a row each."""
    out = []
    for title, groups in GROUPS:
        rows = [p for p in params if p.free and p.group in groups and p.name not in skip]
        if not rows:
            continue
        body = "".join(
            f"<tr><th>{_e(p.name)}</th><td>{_fmt(_disp(p.kind, p.prior))}</td>"
            f"<td>{_fmt(_disp(p.kind, p.value))}</td><td>±{_fmt(_disp(p.kind, p.sigma))}</td>"
            f"<td>{DISPLAY[p.kind][1]}</td>"
            f"<td>{'tied to ' + _e(p.tied_to) if p.tied_to else f'{p.prior_share:.0%}'}</td></tr>"
            for p in rows)
        out.append(f"<h3>{_e(title)} ({len(rows)})</h3><table class='num params'><tr>"
                   "<th>parameter</th><th>before</th><th>after</th><th>σ</th><th>unit</th>"
                   f"<th>prior share</th></tr>{body}</table>")
    return "".join(out)


def _rot_row(label: str, st: dict | None) -> str:
    if not st or not st.get("n"):
        return f"<tr><th>{_e(label)}</th><td colspan=5>no samples</td></tr>"
    return (f"<tr><th>{_e(label)}</th>" + "".join(
        f"<td>{np.degrees(st[k]):.3f}</td>" for k in ("mean", "median", "rms", "max")) +
        f"<td>{st['n']}</td></tr>")


def mounts_html(res: CalibrationResult, closed_form: dict | None) -> str:
    """The calibrated mounts as transforms in their parent links, and the closed-form
    cross-check."""
    from viscal.calibrate.mounts import mounts
    ms = mounts(res.model, res.initial)
    rows = []
    for role, m in ms.items():
        ch = m.change()
        rows.append(f"<tr><th>{_e(role)}</th><td class='text'>{_e(m.child)} in {_e(m.parent)}</td>"
                    + "".join(f"<td>{v:+.5f}</td>" for v in (*m.xyz, *m.quaternion, *m.rpy))
                    + (f"<td>{ch[0] * 1000:.2f}</td><td>{np.degrees(ch[1]):.3f}</td>" if ch else
                       "<td></td><td></td>") + "</tr>")
    out = ("<h2>Calibrated mounts</h2><table class='num' id='mounts'><tr><th>mount</th>"
           "<th>frame</th><th>x (m)</th><th>y</th><th>z</th><th>qx</th><th>qy</th><th>qz</th>"
           "<th>qw</th><th>roll (rad)</th><th>pitch</th><th>yaw</th><th>moved (mm)</th>"
           f"<th>turned (deg)</th></tr>{''.join(rows)}</table>")
    if closed_form:
        far = "".join(f"<tr><th>{_e(r)} mount</th><td>{d['translation'] * 1000:.2f}</td>"
                      f"<td>{np.degrees(d['rotation']):.3f}</td></tr>"
                      for r, d in closed_form["from_calibrated"].items())
        meth = "".join(f"<tr><th>{_e(k)}</th><td>{v['rms_position'] * 1000:.2f}</td>"
                       f"<td>{np.degrees(v['rms_rotation']):.3f}</td></tr>"
                       for k, v in closed_form["methods"].items())
        out += (f"<p>Closed-form cross-check ({_e(closed_form['setup'])}; OpenCV "
                f"{_e(closed_form['method'])}, the lowest residual at the initial kinematics):</p>"
                "<table class='num' id='closed-form'><tr><th>calibrated vs closed form</th>"
                f"<th>mm</th><th>deg</th></tr>{far}</table>"
                "<table class='num'><tr><th>method (residual at the initial kinematics)</th>"
                f"<th>rms mm</th><th>rms deg</th></tr>{meth}</table>")
    return out


def _stats_row(label: str, st: dict) -> str:
    if not st or not st.get("n"):
        return f"<tr><th>{_e(label)}</th><td colspan=5>no samples</td></tr>"
    return (f"<tr><th>{_e(label)}</th>" + "".join(
        f"<td>{st[k] * 100:.2f}</td>" for k in ("mean", "median", "rms", "max")) +
        f"<td>{st['n']}</td></tr>")


def _samples(res: CalibrationResult, cs):
    ids = np.asarray(res.sample_ids, dtype=int)
    if len(ids) != len(res.distances_before):
        raise ViscalError("the calibration result does not match the set (sample ids)")
    q = cs.joint_matrix(res.initial.joint_names)[ids]
    measured = cs.measured[ids]
    return ids, q, measured


def _test_errors(res: CalibrationResult, test_set):
    """Held-out (distances before, after; rotation angles before, after or None) of
    ``test_set``'s valid samples."""
    from viscal.calibrate.evaluate import distances, rotation_angles, set_targets
    idx = np.flatnonzero(test_set.valid)
    q = test_set.joint_matrix(res.initial.joint_names)[idx]
    y = test_set.measured[idx]
    t = set_targets(res.initial, test_set, idx)
    d = (distances(res.initial, q, y, target=t), distances(res.model, q, y, target=t))
    rv = test_set.rotations() if res.initial.fixture.oriented else None
    a = None if rv is None else (rotation_angles(res.initial, q, rv[idx]),
                                 rotation_angles(res.model, q, rv[idx]))
    return d, a


def build_report(res: CalibrationResult, cs, *, title: str | None = None,
                 data_path: str | None = None, test: tuple[dict, dict] | None = None,
                 test_set=None, closed_form: dict | None = None) -> Report:
    """The report of calibration ``res`` on set ``cs`` (the set it was computed on);
    ``test``: the held-out statistics (before, after), ``test_set``: the held-out set
    itself (its samples join the figures); ``closed_form``: the closed-form cross-check."""
    t0 = time.perf_counter()
    from viscal.report.targets import target_errors, training_targets
    ids, q, measured = _samples(res, cs)
    t_train = training_targets(res, cs)
    before = res.initial.predict(q, target=t_train).points
    after = res.model.predict(q, target=t_train).points
    by_target = target_errors(res, cs, test_set)
    inl = np.asarray(res.inliers, bool)
    t_dist, t_ang = _test_errors(res, test_set) if test_set is not None and not res.sessions \
        else (None, None)
    figs = {
        "errors": figures.error_per_sample(ids, res.distances_before, res.distances_after, inl,
                                           test=t_dist),
        "histogram": figures.error_histogram(res.distances_before, res.distances_after,
                                             None if t_dist is None else t_dist[1]),
        "points3d": figures.points_3d(measured, before, after),
        "residuals": figures.residuals_vs_joints(q, after - measured, res.initial.joint_names, inl),
    }
    if res.rotation:
        figs["rotation"] = figures.error_per_sample(
            ids, res.rotation["angles_before"], res.rotation["angles_after"], inl, test=t_ang,
            scale=180.0 / np.pi, unit="rotation error (deg)", title="Rotation error per sample")
    if by_target:
        figs["targets"] = figures.errors_by_target(by_target)
    if res.correlation is not None and len(res.correlation[0]) > 1:
        figs["correlation"] = figures.correlation_matrix(*res.correlation)
    title = title or f"viscal {res.mode} calibration of {res.initial.name}"
    sig = {p.name: p.sigma for p in res.parameters if p.free}
    est = [p for p in res.parameters if p.free]
    dh_names = {f"{c}.{el.name}.{f}" for c, _, el in dh_columns(res.model) for f, _, _ in DH_ROWS}
    others = [p for p in est if p.name not in dh_names]
    ob = res.observability
    parts = [f"<h1>{_e(title)}</h1>",
             f"<p class='meta'>set {_e(data_path or cs.path or '(in memory)')}, {len(cs)} samples "
             f"({int(np.sum(cs.valid))} valid, {len(ids)} calibrated on); robot {_e(res.initial.name)}; "
             f"mode {_e(res.mode)}, solver {_e(res.solver)}, loss {_e(res.loss)}; "
             f"{res.n_free} parameters estimated in {res.seconds * 1000:.1f} ms; "
             f"viscal {__version__}, {time.strftime('%Y-%m-%d %H:%M:%S')}</p>",
             "<div class='legend'><span class='measured'>visual measurement</span>"
             "<span class='previous'>previous calibration (before)</span>"
             "<span class='updated'>updated calibration (after)</span></div>",
             "<h2>Errors</h2><table class='num' id='errors'><tr><th>distance error (cm)</th>"
             "<th>mean</th><th>median</th><th>rms</th><th>max</th><th>n</th></tr>",
             _stats_row("before, calibration samples", res.before),
             _stats_row("after, calibration samples", res.after)]
    if res.rejected:
        parts.append(_stats_row("after, inliers", res.after_inliers))
    if test is not None:
        parts += [_stats_row("before, held-out samples", test[0]),
                  _stats_row("after, held-out samples", test[1])]
    parts.append("</table>")
    if by_target:
        parts.append("<table class='num' id='errors-by-target'><caption>Errors by target "
                     "(each arm's fixture)</caption><tr><th>distance error (cm)</th><th>mean"
                     "</th><th>median</th><th>rms</th><th>max</th><th>n</th></tr>")
        for name, row in by_target.items():
            for when in ("before", "after"):
                for part, label in (("train", "calibration samples"), ("test", "held-out samples")):
                    if part in row[when]:
                        parts.append(_stats_row(f"{name}: {when}, {label}", row[when][part]))
        parts.append("</table>")
    if res.rotation:
        rot = res.rotation
        parts += ["<table class='num' id='rotation-errors'><tr><th>rotation error (deg)</th>"
                  "<th>mean</th><th>median</th><th>rms</th><th>max</th><th>n</th></tr>",
                  _rot_row("before, calibration samples", rot["before"]),
                  _rot_row("after, calibration samples", rot["after"])]
        if res.rejected:
            parts.append(_rot_row("after, inliers", rot["after_inliers"]))
        if test is not None and "rotation" in test[1]:
            parts += [_rot_row("before, held-out samples", test[0].get("rotation")),
                      _rot_row("after, held-out samples", test[1]["rotation"])]
        parts.append("</table>")
    if dh_columns(res.model):
        parts += ["<h2>DH parameters</h2>",
                  dh_html(res.initial, "Before (previous calibration). Angles in degrees, lengths in cm."),
                  dh_html(res.model, "After, with σ under each estimated parameter. Angles in "
                                     "degrees, lengths in cm.", sig)]
    if others:
        parts += ["<h2>Estimated parameters</h2>" if not dh_columns(res.model) else
                  "<h3>Other estimated parameters</h3>",
                  "<p class='meta'>Angles in degrees, lengths in cm; σ the posterior standard "
                  "deviation; prior share: how much of its variance the prior decided.</p>",
                  parameter_tables(others)]
    if res.model.meta.get("urdf") or closed_form:
        parts.append(mounts_html(res, closed_form))
    from viscal.report.summary import noise_model_lines
    noise = noise_model_lines(res)
    if noise:
        parts += ["<h2>Weighting and noise floor</h2>",
                  "<p class='meta'>How the samples were weighted, the noise floor estimated "
                  "from the data (per axis), each weighting's predicted held-out RMS, and the "
                  "board-scale check.</p>",
                  "<pre>" + _e("\n".join(t.strip() for t in noise)) + "</pre>"]
    # identifiability
    obs = "".join(f"<tr><th>{k}</th><td>{ob[k]:.4g}</td></tr>" for k in
                  ("condition", "O1", "O2", "O3", "O4", "O5") if k in ob and np.isfinite(ob[k]))
    held = "".join(f"<tr><th>{_e(n)}</th><td class='text'>{_e(r)}</td></tr>"
                   for n, r in res.unidentifiable) or \
        "<tr><td colspan=2 class='text'>none: every selected parameter was estimated</td></tr>"
    corr = "".join(f"<tr><th>{_e(a)} ~ {_e(b)}</th><td>{rho:+.3f}</td></tr>"
                   for a, b, rho in res.correlated[:20])
    parts += ["<h2>Identifiability</h2>",
              f"<table class='num' id='observability'><caption>Observability of the estimated "
              f"parameters (condition number of the scaled Jacobian; O1–O5 indices)</caption>{obs}</table>",
              f"<table id='held'><caption>Held at their prior values, with the reason "
              f"({len(res.unidentifiable)})</caption>{held}</table>"]
    if corr:
        parts.append(f"<table class='num'><caption>Strongly correlated estimates (|ρ| &gt; 0.95)"
                     f"</caption>{corr}</table>")
    # rejected and invalid samples
    rej = "".join(f"<tr><th>{i}</th><td class='text'>{_e(r)}</td></tr>" for i, r in res.rejected) \
        or "<tr><td colspan=2 class='text'>none</td></tr>"
    parts.append(f"<h2>Rejected samples ({len(res.rejected)})</h2>"
                 f"<table id='rejected'><tr><th>row</th><th>reason</th></tr>{rej}</table>")
    bad = np.flatnonzero(~np.asarray(cs.valid, bool))
    if bad.size:
        rows = "".join(f"<tr><th>{i}</th><td class='text'>{_e(cs.reason[i])}</td></tr>" for i in bad)
        parts.append(f"<h3>Samples the set marks invalid ({bad.size}, not used)</h3>"
                     f"<table id='invalid'><tr><th>row</th><th>reason</th></tr>{rows}</table>")
    if res.message:
        parts.append(f"<p class='note'>Note: {_e(res.message)}</p>")
    parts.append("<h2>Figures</h2>")
    for name in (n for n in ORDER if n in figs):
        b64 = base64.b64encode(figs[name]).decode("ascii")
        parts.append(f"<figure id='fig-{name}'><img alt='{name}' src='data:image/png;base64,{b64}'>"
                     f"<figcaption>{_e(CAPTIONS[name])} ({name}.png)</figcaption></figure>")
    doc = ("<!doctype html><html lang='en'><head><meta charset='utf-8'>"
           f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>"
           + "\n".join(parts) + "</body></html>")
    return Report(doc, figs, time.perf_counter() - t0)


_CSS = """
body{font:14px/1.45 system-ui,sans-serif;margin:2em;color:#222;max-width:1200px}
h1{font-size:22px}h2{font-size:18px;margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.6em 0 1em;font-variant-numeric:tabular-nums}
caption{text-align:left;font-weight:600;padding:.3em 0;white-space:nowrap}
td,th{padding:2px 8px;border-bottom:1px solid #e3e3e3;text-align:right}
th{text-align:left;font-weight:normal;color:#555}td.text{text-align:left}
tr.sigma td,td.sigma{color:#777;font-size:12px}
.meta{color:#666}.note{color:#a60}
.legend span{margin-right:1.2em}.legend span::before{content:"";display:inline-block;width:.9em;
height:.9em;border-radius:50%;margin-right:.35em;vertical-align:-1px}
.legend .measured::before{background:#e62828}.legend .previous::before{background:#1e6eff}
.legend .updated::before{background:#28a83c}
figure{margin:1em 0}figure img{max-width:100%}figcaption{color:#555;font-size:13px}
"""


def write_report(res: CalibrationResult, cs, out_dir: str | os.PathLike, *,
                 title: str | None = None, data_path: str | None = None,
                 test: tuple[dict, dict] | None = None, test_set=None,
                 closed_form: dict | None = None) -> Path:
    """Write ``report.html`` and the figures as PNG files into ``out_dir`` (created if
    missing; its parent must exist). Returns the HTML file's path."""
    out = Path(out_dir)
    if out.suffix.lower() in (".html", ".htm"):
        raise ViscalError("the report is a folder (report.html and PNG files go into it), "
                          "not an .html file", path=str(out_dir))
    if out.exists() and not out.is_dir():
        raise ViscalError("exists and is not a folder", path=str(out_dir))
    if not out.parent.exists():
        raise ViscalError("the report folder's parent does not exist", path=str(out_dir))
    out.mkdir(exist_ok=True)
    rep = build_report(res, cs, title=title, data_path=data_path, test=test, test_set=test_set,
                       closed_form=closed_form)
    for name, png in rep.figures.items():
        atomic_write_bytes(str(out / f"{name}.png"), png, ViscalError)
    path = out / "report.html"
    atomic_write_bytes(str(path), rep.html.encode("utf-8"), ViscalError)
    return path


def add_report_option(parser) -> None:
    """``--report DIR`` for ``viscal calibrate``."""
    parser.add_argument("--report", metavar="DIR",
                        help="write an HTML report (report.html + PNG figures) into this folder")
