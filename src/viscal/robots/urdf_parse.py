"""The URDF reader: the file's joints and links as plain data (:class:`URDF`), and the
small numeric helpers the reader, the exporter (:mod:`.urdf_export`) and the gravity reader
(:mod:`.urdf_gravity`) share. SI units: m, rad. :mod:`.urdf` builds models from it."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from viscal.errors import ModelError
from viscal.kinematics.chain import rotation_matrix
from viscal.kinematics.elements import URDFJoint

MAX_ANGLE = 2 * math.pi + 1e-6  # rad: what the model reader accepts (beyond: degrees)
MAX_LENGTH = 20.0               # m: what the model reader accepts (beyond: millimetres)


def _floats(text: str | None, n: int, what: str, path: str, default) -> tuple[float, ...]:
    if text is None:
        return tuple(default)
    try:
        vals = tuple(float(v) for v in text.split())
    except ValueError:
        raise ModelError(f"{what}: {text!r} is not {n} numbers", path=path) from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ModelError(f"{what}: {text!r} is not {n} finite numbers", path=path)
    return vals


def _wrap(angle: float) -> float:
    """The same rotation angle in (-pi, pi]."""
    w = math.remainder(angle, 2 * math.pi)
    return math.pi if w == -math.pi else w


class URDF:
    """The kinematic tree of a URDF file: joints by name and by child link.

    Parsing checks what the model reader would refuse (docs/urdf.md): numbers that are
    not numbers or not finite (``lower="nan"``), limits beyond +-2 pi rad (degrees?) or
    infinite, origins beyond 20 m (millimetres?), empty limits, duplicate joints. With
    ``force``, the ones that have a faithful substitute become warnings (``warnings``):
    an rpy angle beyond +-2 pi is wrapped to the same rotation in (-pi, pi]; limits that
    are infinite, empty or beyond +-2 pi become (-2 pi, 2 pi) (limits do not change the
    kinematics); the rest are refused either way."""

    def __init__(self, path: str | Path, force: bool = False):
        self.path = str(path)
        self.force = force
        self.warnings: list[str] = []
        try:
            raw = Path(path).read_bytes()
        except OSError as exc:
            raise ModelError(f"cannot read URDF: {exc.strerror or exc}", path=self.path) from None
        try:
            self.text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ModelError(f"URDF is not UTF-8 text (byte 0x{raw[exc.start]:02x})",
                             path=self.path, line=raw[:exc.start].count(b"\n") + 1) from None
        try:
            root = ET.fromstring(self.text.lstrip("\ufeff"))
        except ET.ParseError as exc:
            raise ModelError(f"not valid XML: {exc}", path=self.path,
                             line=exc.position[0] if exc.position else None) from None
        except (ValueError, RecursionError) as exc:  # e.g. an encoding declaration expat refuses
            raise ModelError(f"not valid XML: {exc}", path=self.path) from None
        if root.tag != "robot":
            raise ModelError(f"the root element is <{root.tag}>, not <robot>", path=self.path)
        self.root = root
        self.name = root.get("name", Path(path).stem)
        self.links = {l.get("name") for l in root.findall("link")}
        if None in self.links:
            raise ModelError("a <link> has no name", path=self.path)
        self.joints: dict[str, ET.Element] = {}
        self.by_child: dict[str, ET.Element] = {}
        for j in root.findall("joint"):
            name = j.get("name")
            parent, child = j.find("parent"), j.find("child")
            if (not name or parent is None or child is None or not parent.get("link")
                    or not child.get("link")):
                raise ModelError(f"joint {name!r} needs a name, a <parent link=...> and a "
                                 "<child link=...>", path=self.path)
            if name in self.joints:
                raise ModelError(f"joint {name!r} is defined twice", path=self.path)
            link = child.get("link")
            if link in self.by_child:
                raise ModelError(f"link {link!r} is the child of two joints "
                                 f"({self.by_child[link].get('name')!r} and {name!r})",
                                 path=self.path)
            self.joints[name] = j
            self.by_child[link] = j

    def lineage(self, link: str) -> list[str]:
        """Links from the root down to ``link``."""
        if link not in self.links:
            raise ModelError(f"no link {link!r} in the URDF (it has {len(self.links)} links)",
                             path=self.path)
        out = [link]
        while out[-1] in self.by_child:
            out.append(self.by_child[out[-1]].find("parent").get("link"))
            if len(out) > len(self.links) + 1:
                raise ModelError("the joint tree has a cycle", path=self.path)
        return out[::-1]

    def _doubt(self, message: str) -> None:
        """A problem ``force`` may turn into a warning (with the substitute it names)."""
        if not self.force:
            raise ModelError(message + " (--force writes the substitute with a warning)",
                             path=self.path)
        self.warnings.append(message)

    def _limit(self, lim: ET.Element, key: str, where: str, prismatic: bool) -> float:
        text = lim.get(key)
        if text is None:
            return 0.0  # the URDF specification's default
        try:
            v = float(text)
        except ValueError:
            raise ModelError(f"{where} limit {key}: {text!r} is not a number",
                             path=self.path) from None
        if math.isnan(v):
            raise ModelError(f"{where} limit {key} is {text!r}, not a number", path=self.path)
        return v

    def element(self, joint: ET.Element) -> URDFJoint:
        """The model element of ``joint``; errors name the line of its ``<joint>`` tag."""
        try:
            return self._element(joint)
        except ModelError as exc:
            if exc.line is not None:
                raise
            m = re.search(r"<joint\b[^>]*\bname\s*=\s*([\"'])" + re.escape(joint.get("name"))
                          + r"\1", self.text)
            raise ModelError(exc.detail, path=self.path,
                             line=self.text.count("\n", 0, m.start()) + 1 if m else None) from None

    def _element(self, joint: ET.Element) -> URDFJoint:
        name = joint.get("name")
        kind = joint.get("type", "")
        where = f"joint {name!r}"
        if kind in ("floating", "planar"):
            raise ModelError(f"{where}: {kind} joints are not supported in a calibration chain",
                             path=self.path)
        o = joint.find("origin")
        xyz = _floats(None if o is None else o.get("xyz"), 3, f"{where} origin xyz", self.path, (0, 0, 0))
        rpy = _floats(None if o is None else o.get("rpy"), 3, f"{where} origin rpy", self.path, (0, 0, 0))
        if any(abs(v) > MAX_LENGTH for v in xyz):
            raise ModelError(f"{where} origin xyz {o.get('xyz')!r} is beyond {MAX_LENGTH:g} m: "
                             "millimetres? URDF lengths are in metres", path=self.path)
        if any(abs(v) > MAX_ANGLE for v in rpy):
            self._doubt(f"{where} origin rpy {o.get('rpy')!r} is beyond +-2 pi: degrees? URDF "
                        "angles are in radians; substitute: the same rotation in (-pi, pi]")
            rpy = tuple(_wrap(v) for v in rpy)
        a = joint.find("axis")
        axis = _floats(None if a is None else a.get("xyz"), 3, f"{where} axis", self.path, (1, 0, 0))
        lim = joint.find("limit")
        prismatic = kind == "prismatic"
        wide = (-MAX_LENGTH, MAX_LENGTH) if prismatic else (-2 * math.pi, 2 * math.pi)
        if kind == "continuous":
            limits = (-2 * math.pi, 2 * math.pi)
        elif kind == "fixed":
            limits = (-math.pi, math.pi)
        elif lim is None:
            self._doubt(f"{where}: a {kind} joint without <limit>; substitute: "
                        f"({wide[0]:g}, {wide[1]:g})")
            limits = wide
        else:
            limits = (self._limit(lim, "lower", where, prismatic),
                      self._limit(lim, "upper", where, prismatic))
            unit = "m" if prismatic else "rad"
            if not all(math.isfinite(v) for v in limits):
                self._doubt(f"{where} limits {limits} are not finite; substitute: "
                            f"({wide[0]:g}, {wide[1]:g}) {unit}")
                limits = wide
            elif any(abs(v) > wide[1] + 1e-6 for v in limits):
                self._doubt(f"{where} limits {limits} are beyond +-{wide[1]:g} {unit}: "
                            + ("millimetres? " if prismatic else "degrees? ")
                            + f"substitute: ({wide[0]:g}, {wide[1]:g}) {unit}")
                limits = wide
            elif not limits[0] < limits[1]:
                self._doubt(f"{where} limits {limits} are empty (lower >= upper); "
                            f"substitute: ({wide[0]:g}, {wide[1]:g}) {unit}")
                limits = wide
        try:
            return URDFJoint(name, xyz=xyz, rpy=rpy, axis=axis, kind=kind,
                             joint=name if kind != "fixed" else None, limits=limits)
        except ModelError as exc:
            raise ModelError(f"{where}: {exc.detail}", path=self.path) from None


def _origin_matrix(xyz, rpy) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = xyz
    t[:3, :3] = rotation_matrix(2, rpy[2]) @ rotation_matrix(1, rpy[1]) @ rotation_matrix(0, rpy[0])
    return t


# ----- forward kinematics of the whole tree -------------------------------------------------
