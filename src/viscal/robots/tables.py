"""Plain-text tables of a model in the paper's layout (DH parameters in degrees and cm,
labelled), its other parameters and its groups. Displays only: every API and file stays SI.
Here, beside the model files, so that ``viscal robot`` shows a model without the report
stage; :mod:`viscal.report.tables` re-exports them with the error lines."""

from __future__ import annotations

import numpy as np

from viscal.kinematics.elements import ANGLE, DISPLAY, DHJoint
from viscal.kinematics.model import RobotModel

DH_ROWS = (("theta", "θ_j", "deg"), ("d", "d_j", "cm"), ("alpha", "α_j", "deg"),
           ("a", "a_j", "cm"), ("beta", "β_j", "deg"))


def _title(name: str) -> str:
    return name.replace("_", " ").title()


def _display(kind: str, v: float) -> float:
    return v * DISPLAY[kind][0]


def dh_columns(model: RobotModel) -> list[tuple[str, str, DHJoint]]:
    """(chain, column title, row) for every DH row, arm first then head (Table I order)."""
    cols = []
    for cname in (model.arm, model.head):
        for el in model.chains[cname].elements:
            if isinstance(el, DHJoint):
                title = _title(el.name)
                if cname == model.head and not title.lower().startswith(cname.lower()):
                    title = f"{_title(cname)} {title}"
                cols.append((cname, title, el))
    return cols


def dh_table(model: RobotModel, title: str, sigmas: dict[str, float] | None = None,
             only: tuple[str, ...] | None = None, width: int = 9) -> str:
    """The model's DH parameters like the paper's Tables I-IV. ``sigmas`` (SI, by
    parameter name) adds a ± row under each parameter row; ``only`` limits the rows
    (e.g. ``("theta",)`` for a daily calibration, as in Tables III and IV)."""
    cols = dh_columns(model)
    if not cols:
        return ""
    head_w = 12
    lines = [title, ""]
    names = [c[1] for c in cols]
    wrapped = [n.split(" ", 1) if len(n) > width and " " in n else [n, ""] for n in names]
    lines.append(" " * head_w + "".join(f"{w[0]:>{width + 1}}" for w in wrapped))
    if any(w[1] for w in wrapped):
        lines.append(" " * head_w + "".join(f"{w[1]:>{width + 1}}" for w in wrapped))
    for field, label, unit in DH_ROWS:
        if only is not None and field not in only:
            continue
        if field == "beta" and all(el.beta is None for _, _, el in cols):
            continue
        cells, scells = [], []
        for cname, _, el in cols:
            v = getattr(el, field)
            pname = f"{cname}.{el.name}.{field}"
            kind = ANGLE if field in ("theta", "alpha", "beta") else "length"
            if v is None:
                cells.append("-")
                scells.append("")
                continue
            cells.append(f"{_display(kind, v):.3f}")
            s = (sigmas or {}).get(pname, float("nan"))
            scells.append(f"±{_display(kind, s):.3f}" if np.isfinite(s) else "")
        lines.append(f"{label + ' (' + unit + ')':<{head_w}}" + "".join(f"{c:>{width + 1}}" for c in cells))
        if sigmas is not None and any(scells):
            lines.append(f"{'  σ':<{head_w}}" + "".join(f"{c:>{width + 1}}" for c in scells))
    return "\n".join(lines)


def other_parameters(model: RobotModel, names: list[str] | None = None,
                     sigmas: dict[str, float] | None = None, skip_urdf: bool = False) -> str:
    """Non-DH parameters (base transforms, camera mounting, fixture, and unless
    ``skip_urdf`` URDF joint parameters) in cm and degrees."""
    from viscal.kinematics.elements import URDFJoint
    rows = []
    for info, v in zip(model.infos, model.values):
        el = _element(model, info.chain, info.element) if info.chain is not None else None
        if isinstance(el, DHJoint) or (skip_urdf and isinstance(el, URDFJoint)):
            continue
        if names is not None and info.name not in names:
            continue
        unit = DISPLAY[info.kind][1]
        s = (sigmas or {}).get(info.name, float("nan"))
        sig = f" ± {_display(info.kind, s):.3f}" if np.isfinite(s) else ""
        rows.append(f"  {info.name:<22} {_display(info.kind, v):>10.3f}{sig} {unit}")
    return "\n".join(rows)


def _element(model: RobotModel, chain: str, name: str):
    return next(e for e in model.chains[chain].elements if e.name == name)


def urdf_table(model: RobotModel, title: str, sigmas: dict[str, float] | None = None) -> str:
    """URDF joints, one row each: offset (deg, or cm for prismatic joints), origin
    correction (cm, deg) and, if modelled, compliance (deg per N m), with ± sigma where
    estimated; given ``sigmas``, only the joints with an estimated parameter. Empty for
    models without (such) URDF joints."""
    from viscal.kinematics.elements import URDFJoint
    rows = []
    fields = ("offset", "dx", "dy", "dz", "drx", "dry", "drz")
    compliance = any(i.field == "compliance" for i in model.infos)
    if compliance:
        fields += ("compliance",)
    for cname in (model.arm, model.head):
        for el in model.chains[cname].elements:
            if not isinstance(el, URDFJoint):
                continue
            names = [f"{el.name}.{f}" for f in fields]
            if sigmas is not None and not any(np.isfinite(sigmas.get(n, np.nan)) for n in names):
                continue
            cells = []
            for f in fields:
                name = f"{el.name}.{f}"
                if name not in model.index:
                    cells.append(f"{'-':>16}")
                    continue
                kind = model.infos[model.index[name]].kind
                v = _display(kind, model.value(name))
                s = (sigmas or {}).get(name, float("nan"))
                cell = f"{v:.3f}" + (f"±{_display(kind, s):.3f}" if np.isfinite(s) else "")
                cells.append(f"{cell:>16}")
            rows.append(f"  {el.name:<26}" + "".join(cells))
    if not rows:
        return ""
    head = f"  {'joint':<26}" + "".join(f"{h:>16}" for h in (
        "offset (deg)", "dx (cm)", "dy (cm)", "dz (cm)", "drx (deg)", "dry (deg)", "drz (deg)",
        *(("c (deg/(N m))",) if compliance else ())))
    return "\n".join([title, "", head, *rows])


def parameter_table(model: RobotModel, priors: np.ndarray) -> str:
    """Every parameter of ``model``, one row each: its element (URDF joint, DH row, fixed
    transform, fixture, vision), parameter, value and prior standard deviation (cm, deg,
    %; labelled) and its group -- what ``--free GROUP`` frees. ``priors``: (P,) SI prior
    sigmas (e.g. :func:`viscal.calibrate.priors.prior_sigmas`, which the caller passes:
    the defaults are the engine's; inf = no prior)."""
    rows = []
    for info, v, s in zip(model.infos, model.values, priors):
        unit = DISPLAY[info.kind][1]
        element = info.element if info.chain is None or not isinstance(
            _element(model, info.chain, info.element), DHJoint) else f"{info.chain}.{info.element}"
        sig = f"{_display(info.kind, s):.3f}" if np.isfinite(s) else "none"
        rows.append((element, info.field, f"{_display(info.kind, v):.3f}", unit, info.group, sig))
    head = ("element", "parameter", "value", "unit", "group", "prior σ")
    widths = [max(len(str(r[k])) for r in [head, *rows]) for k in range(len(head))]
    align = ("<", "<", ">", "<", "<", ">")

    def line(r):
        return "  " + "  ".join(f"{str(c):{a}{w}}" for c, a, w in zip(r, align, widths)).rstrip()

    return "\n".join([line(head), *(line(r) for r in rows)])


def group_summary(model: RobotModel) -> str:
    """One line per parameter group: how many parameters and on which elements."""
    groups: dict[str, list[str]] = {}
    count: dict[str, int] = {}
    for info in model.infos:
        els = groups.setdefault(info.group, [])
        label = info.element if info.chain is None or not isinstance(
            _element(model, info.chain, info.element), DHJoint) else f"{info.chain}.{info.element}"
        if label not in els:
            els.append(label)
        count[info.group] = count.get(info.group, 0) + 1
    return "\n".join(f"  {g:<11} {count[g]:>3} parameters: {', '.join(els)}"
                     for g, els in groups.items())
