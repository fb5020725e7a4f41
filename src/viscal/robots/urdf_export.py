"""Export a calibrated URDF: edit the original file's text in place -- only the ``xyz`` and
``rpy`` attributes of the ``<origin>`` of the joints whose calibration changed (and, if
asked, a ``<calibration>`` element for the offsets) -- so every other byte, comment and
attribute survives; and the calibration as plain data (:func:`corrections`)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from viscal.errors import ModelError
from viscal.fileio import atomic_write_text
from viscal.kinematics.elements import FixedTransform, URDFJoint
from viscal.kinematics.model import RobotModel


def calibrated_origin(el: URDFJoint, fold_offset: bool) -> tuple[tuple, tuple]:
    """(xyz, rpy) of the joint's origin with its correction (and, with ``fold_offset``,
    its offset: a rotation about / translation along the axis) folded in."""
    from viscal.robots.urdf_parse import _origin_matrix

    corr = _origin_matrix((el.dx, el.dy, el.dz), (el.drx, el.dry, el.drz))
    t = _origin_matrix(el.xyz, el.rpy) @ corr
    if fold_offset and el.moving and el.offset != 0.0:
        motion = np.eye(4)
        axis = np.asarray(el.axis)
        if el.kind == "prismatic":
            motion[:3, 3] = axis * el.offset
        else:
            k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
            motion[:3, :3] = np.eye(3) + math.sin(el.offset) * k + (1 - math.cos(el.offset)) * k @ k
        t = t @ motion
    f = FixedTransform.from_matrix("o", t)
    return (f.x, f.y, f.z), (f.rx, f.ry, f.rz)


def _fmt(v: tuple) -> str:
    """Exact floats, with round-off below 1e-12 (m or rad) written as 0."""
    return " ".join(repr(0.0 if abs(x) < 1e-12 else float(x)) for x in v)


def export_urdf(model: RobotModel, source: str | Path, out: str | Path,
                offsets: str = "origin") -> list[str]:
    """Write ``source`` with ``model``'s calibrated joints to ``out``; returns the joints
    edited. ``offsets``: 'origin' folds joint offsets into the origins, 'calibration'
    writes them as ``<calibration rising="offset"/>`` (offset to add to the reading)."""
    from viscal.robots.urdf_parse import URDF

    if offsets not in ("origin", "calibration"):
        raise ModelError(f"offsets must be 'origin' or 'calibration', not {offsets!r}")
    text = URDF(source, force=True).text  # validates the XML; limits do not matter here
    edited = []
    for spec in model.chains.values():
        for el in spec.elements:
            if not isinstance(el, URDFJoint):
                continue
            changed = any(getattr(el, f) != 0.0 for f in ("dx", "dy", "dz", "drx", "dry", "drz"))
            off = el.moving and el.offset != 0.0
            if not changed and not off:
                continue
            m = re.search(r"<joint\b[^>]*\bname\s*=\s*([\"'])" + re.escape(el.name) + r"\1[^>]*>"
                          r".*?</joint\s*>", text, flags=re.S)
            if m is None:
                raise ModelError(f"joint {el.name!r} of the model is not in the URDF", path=str(source))
            block = m.group(0)
            xyz, rpy = calibrated_origin(el, fold_offset=offsets == "origin")
            if changed or offsets == "origin":
                block = _set_origin(block, xyz, rpy)
            if off and offsets == "calibration":
                block = _set_calibration(block, el.offset)
            text = text[:m.start()] + block + text[m.end():]
            edited.append(el.name)
    atomic_write_text(out, text, ModelError)
    return edited


def _set_attr(tag: str, attr: str, value: str) -> str:
    pat = re.compile(r"(\b" + attr + r"\s*=\s*)([\"'])(.*?)\2", flags=re.S)
    if pat.search(tag):
        return pat.sub(lambda m: m.group(1) + m.group(2) + value + m.group(2), tag, count=1)
    end = tag.rstrip().endswith("/>")
    cut = tag.rfind("/>") if end else tag.rfind(">")
    return tag[:cut].rstrip() + f' {attr}="{value}"' + (" " if end else "") + tag[cut:]


def _set_origin(block: str, xyz, rpy) -> str:
    m = re.search(r"<origin\b[^>]*?/?>", block, flags=re.S)
    if m is None:
        head = re.match(r"<joint\b[^>]*>", block, flags=re.S)
        return (block[:head.end()] + f'\n    <origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'
                + block[head.end():])
    tag = _set_attr(_set_attr(m.group(0), "xyz", _fmt(xyz)), "rpy", _fmt(rpy))
    return block[:m.start()] + tag + block[m.end():]


def _set_calibration(block: str, offset: float) -> str:
    m = re.search(r"<calibration\b[^>]*?/?>", block, flags=re.S)
    if m is None:
        cut = block.rfind("</joint")
        return block[:cut] + f'  <calibration rising="{offset!r}"/>\n  ' + block[cut:]
    return block[:m.start()] + _set_attr(m.group(0), "rising", repr(offset)) + block[m.end():]


def corrections(model: RobotModel) -> dict:
    """The calibration as plain data (SI): per joint, its offset and origin correction
    (and its compliance, rad per N m, which a URDF cannot carry)."""
    out = {}
    for spec in model.chains.values():
        for el in spec.elements:
            if isinstance(el, URDFJoint):
                out[el.name] = {"offset": el.offset if el.moving else None,
                                **{f: getattr(el, f) for f in ("dx", "dy", "dz", "drx", "dry", "drz")}}
                if el.compliance is not None:
                    out[el.name]["compliance"] = el.compliance  # rad/(N m); not in the URDF
    f = model.fixture
    out[f.name] = {"x": f.x, "y": f.y, "z": f.z, "rx": f.rx, "ry": f.ry, "rz": f.rz}
    if model.strain is not None:  # the camera's measurement strain: not in the URDF either
        out[model.strain.name] = {k: getattr(model.strain, k) for k in model.strain.FIELDS}
    return out
