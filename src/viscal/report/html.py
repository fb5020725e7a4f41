"""The calibration report: one self-contained HTML file (figures embedded as base64 PNG)
and the same figures as PNG files beside it.

Contents: the errors before and after; the DH tables before and after in the paper's
layout (degrees and cm, σ under each estimate); the other estimated parameters; the
identifiability table (what was held and why, condition number, O1–O5, strongly
correlated pairs); the rejected samples and the samples the set marks invalid; figures:
error per sample before/after, error histogram, measured vs predicted points in 3-D,
residuals against each joint. Every number in the API is SI; the report's tables are in
cm and degrees and say so.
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

FIGURES = ("errors", "histogram", "points3d", "residuals")
CAPTIONS = {
    "errors": "Distance error of every sample before (blue, previous calibration) and after "
              "(green, updated calibration) the calibration.",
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


def build_report(res: CalibrationResult, cs, *, title: str | None = None,
                 data_path: str | None = None, test: tuple[dict, dict] | None = None) -> Report:
    """The report of calibration ``res`` on set ``cs`` (the set it was computed on)."""
    t0 = time.perf_counter()
    ids, q, measured = _samples(res, cs)
    before = res.initial.predict(q).points
    after = res.model.predict(q).points
    inl = np.asarray(res.inliers, bool)
    figs = {
        "errors": figures.error_per_sample(ids, res.distances_before, res.distances_after, inl),
        "histogram": figures.error_histogram(res.distances_before, res.distances_after),
        "points3d": figures.points_3d(measured, before, after),
        "residuals": figures.residuals_vs_joints(q, after - measured, res.initial.joint_names, inl),
    }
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
    parts += ["<h2>DH parameters</h2>",
              dh_html(res.initial, "Before (previous calibration). Angles in degrees, lengths in cm."),
              dh_html(res.model, "After, with σ under each estimated parameter. Angles in "
                                 "degrees, lengths in cm.", sig)]
    if others:
        rows = "".join(
            f"<tr><th>{_e(p.name)}</th><td>{_fmt(_disp(p.kind, p.prior))}</td>"
            f"<td>{_fmt(_disp(p.kind, p.value))}</td><td>±{_fmt(_disp(p.kind, p.sigma))}</td>"
            f"<td>{DISPLAY[p.kind][1]}</td></tr>" for p in others)
        parts.append("<h3>Other estimated parameters</h3><table class='num'><tr><th>parameter</th>"
                     f"<th>before</th><th>after</th><th>σ</th><th>unit</th></tr>{rows}</table>")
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
    for name in FIGURES:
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
caption{text-align:left;font-weight:600;padding:.3em 0}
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
                 test: tuple[dict, dict] | None = None) -> Path:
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
    rep = build_report(res, cs, title=title, data_path=data_path, test=test)
    for name, png in rep.figures.items():
        atomic_write_bytes(str(out / f"{name}.png"), png, ViscalError)
    path = out / "report.html"
    atomic_write_bytes(str(path), rep.html.encode("utf-8"), ViscalError)
    return path


def add_report_option(parser) -> None:
    """``--report DIR`` for ``viscal calibrate``."""
    parser.add_argument("--report", metavar="DIR",
                        help="write an HTML report (report.html + PNG figures) into this folder")
