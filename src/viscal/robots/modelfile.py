"""Robot model files: YAML, SI units (m, rad), versioned schema (``viscal-model: 1``).

A model file holds the chains element by element, the fixture, the parameter groups and
the designed ties; see ``docs/model-file.md``. Reading reports the file, the line and the
field of anything wrong; writing is atomic and round-trips exactly (floats are written
with their shortest exact representation).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml

from viscal.errors import ModelError
from viscal.fileio import atomic_write_text, compose_yaml
from viscal.kinematics.elements import ChainSpec, DHJoint, Fixture, FixedTransform, Tie, URDFJoint
from viscal.kinematics.gravity import STANDARD_GRAVITY, Body, Gravity
from viscal.kinematics.model import RobotModel

SCHEMA = 1


def model_to_dict(model: RobotModel) -> dict[str, Any]:
    """The model as plain data, in file layout."""
    chains = {}
    for cname, spec in model.chains.items():
        items = []
        for el in spec.elements:
            if isinstance(el, DHJoint):
                d = {"dh": el.name, "convention": el.convention, "theta": el.theta, "d": el.d,
                     "a": el.a, "alpha": el.alpha}
                if el.beta is not None:
                    d["beta"] = el.beta
                d["joint"] = el.joint
                if el.joint is not None:
                    d["type"] = el.kind
                    d["limits"] = [float(el.limits[0]), float(el.limits[1])]
            elif isinstance(el, URDFJoint):
                d = {"urdf": el.name, "type": el.kind, "xyz": [float(v) for v in el.xyz],
                     "rpy": [float(v) for v in el.rpy]}
                if el.moving:
                    d.update({"axis": [float(v) for v in el.axis], "joint": el.joint,
                              "limits": [float(el.limits[0]), float(el.limits[1])],
                              "offset": el.offset})
                d.update({f: getattr(el, f) for f in _CORRECTIONS})
                if el.compliance is not None:
                    d["compliance"] = el.compliance
                if el.group:
                    d["group"] = el.group
            else:
                d = {"fixed": el.name, "x": el.x, "y": el.y, "z": el.z,
                     "rx": el.rx, "ry": el.ry, "rz": el.rz}
            items.append(d)
        chains[cname] = items
    f = model.fixture
    out: dict[str, Any] = {
        "viscal-model": SCHEMA,
        "name": model.name,
        "description": model.description,
        "units": "m, rad",
        "arm": model.arm,
        "head": model.head,
        "fixture": {"name": f.name, "x": f.x, "y": f.y, "z": f.z, "radius": f.radius,
                    **({"rpy0": [float(v) for v in f.rpy0], "rx": f.rx, "ry": f.ry, "rz": f.rz}
                       if f.oriented else {})},
        "base_transforms": list(model.base_names),
        "camera_transforms": list(model.camera_names),
        "chains": chains,
        "ties": [{"follower": t.follower, "leader": t.leader, "factor": t.factor}
                 for t in model.ties],
    }
    if model.gravity is not None:
        gr = model.gravity
        out["gravity"] = {"g": list(gr.g), "source": gr.source,
                          "bodies": {n: {"mass": b.mass, "com": list(b.com)}
                                     for n, b in gr.bodies.items()}}
    if model.camera is not None:
        out["camera"] = model.camera
    if model.priors:
        out["priors"] = dict(model.priors)
    if model.meta:
        out["meta"] = dict(model.meta)
    return out


def save_model(model: RobotModel, path: str | Path) -> None:
    """Write ``model`` to a YAML file atomically."""
    text = yaml.safe_dump(model_to_dict(model), sort_keys=False, default_flow_style=None, width=100)
    atomic_write_text(path, text, ModelError)


class _Located:
    """Plain data from a YAML document with the line of every mapping key and sequence item."""

    def __init__(self, text: str, path: str):
        self.path = path
        self.lines: dict[tuple, int] = {}
        node = compose_yaml(text, path, ModelError)
        if node is None:
            raise ModelError("empty model file", path=path)
        self.data = self._build(node, ())

    def _build(self, node, where: tuple):
        self.lines[where] = node.start_mark.line + 1
        if isinstance(node, yaml.MappingNode):
            out = {}
            for k, v in node.value:
                key = k.value
                self.lines[where + (key,)] = k.start_mark.line + 1
                out[key] = self._build(v, where + (key,))
            return out
        if isinstance(node, yaml.SequenceNode):
            return [self._build(v, where + (i,)) for i, v in enumerate(node.value)]
        return yaml.SafeLoader("").construct_object(node, deep=True)

    def error(self, where: tuple, message: str) -> ModelError:
        line = None
        w = where
        while line is None and w is not None:
            line = self.lines.get(w)
            w = w[:-1] if w else None
        field = ".".join(f"[{p}]" if isinstance(p, int) else str(p) for p in where).replace(".[", "[")
        return ModelError(message, path=self.path, line=line, column=field or None)

    def only(self, where: tuple, allowed) -> None:
        """Refuse keys a mapping may not have: a typo (``dd: 0.3`` for ``d``) must not
        silently leave a parameter at its default."""
        obj = self.data
        for p in where:
            obj = obj[p]
        for key in obj:
            if key not in allowed:
                raise self.error(where + (key,), f"unknown field {key!r} (expected one of "
                                                 f"{', '.join(sorted(allowed))})")

    def get(self, where: tuple, key: str, kind: type | tuple, default=...):
        obj = self.data
        for p in where:
            obj = obj[p]
        if not isinstance(obj, dict):
            raise self.error(where, "expected a mapping")
        if key not in obj:
            if default is ...:
                raise self.error(where + (key,), f"missing field {key!r}")
            return default
        val = obj[key]
        if kind is float:
            if isinstance(val, bool) or not isinstance(val, (int, float)):
                raise self.error(where + (key,), f"expected a number, got {val!r}")
            val = float(val)
            if not math.isfinite(val):
                raise self.error(where + (key,), f"value {val} is not finite")
            return val
        if not isinstance(val, kind):
            raise self.error(where + (key,), f"expected {getattr(kind, '__name__', kind)}, got {val!r}")
        return val


def _angle_check(doc: _Located, where: tuple, key: str, val: float) -> float:
    if abs(val) > 2 * math.pi + 1e-6:
        raise doc.error(where + (key,), f"angle {val} looks like degrees; model files are in radians")
    return val


def _length_check(doc: _Located, where: tuple, key: str, val: float) -> float:
    if abs(val) > 20.0:
        raise doc.error(where + (key,), f"length {val} looks like millimetres; model files are in metres")
    return val


_CORRECTIONS = ("dx", "dy", "dz", "drx", "dry", "drz")


_TOP = {"viscal-model", "name", "description", "units", "arm", "head", "fixture",
        "base_transforms", "camera_transforms", "chains", "ties", "camera", "meta",
        "priors", "gravity"}
_DH = {"dh", "convention", "theta", "d", "a", "alpha", "beta", "joint", "type", "limits"}
_FIXED = {"fixed", "x", "y", "z", "rx", "ry", "rz"}
_URDF = {"urdf", "type", "xyz", "rpy", "axis", "joint", "limits", "offset", "group",
         "dx", "dy", "dz", "drx", "dry", "drz", "compliance"}
_GRAVITY = {"g", "source", "bodies"}
_BODY = {"mass", "com"}
_FIXTURE = {"name", "x", "y", "z", "radius", "rx", "ry", "rz", "rpy0"}
_TIE = {"follower", "leader", "factor"}


def _limits(doc: _Located, w: tuple, item: dict, angular: bool) -> tuple[float, float]:
    limits = item.get("limits", [-math.pi, math.pi])
    if (not isinstance(limits, list) or len(limits) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                       for v in limits)):
        raise doc.error(w + ("limits",), f"limits must be [lower, upper] (finite), got {limits!r}")
    lo, hi = float(limits[0]), float(limits[1])
    for v in (lo, hi):
        (_angle_check if angular else _length_check)(doc, w, "limits", v)
    return lo, hi


def _vector(doc: _Located, w: tuple, key: str, default) -> tuple[float, float, float]:
    val = doc.data
    for p in w:
        val = val[p]
    val = val.get(key, default)
    if (not isinstance(val, list) or len(val) != 3 or
            not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                    for v in val)):
        raise doc.error(w + (key,), f"{key} must be three finite numbers, got {val!r}")
    return tuple(float(v) for v in val)


def _urdf_element(doc: _Located, w: tuple, item: dict) -> URDFJoint:
    xyz = _vector(doc, w, "xyz", [0, 0, 0])
    for k, v in zip("xyz", xyz):
        _length_check(doc, w, "xyz", v)
    rpy = _vector(doc, w, "rpy", [0, 0, 0])
    for v in rpy:
        _angle_check(doc, w, "rpy", v)
    doc.only(w, _URDF)
    corr = {k: doc.get(w, k, float, 0.0) for k in _CORRECTIONS}
    kind = doc.get(w, "type", str, "fixed")
    limits = _limits(doc, w, item, angular=kind != "prismatic")
    joint = item.get("joint")
    if joint is not None and not isinstance(joint, str):
        raise doc.error(w + ("joint",), f"joint must be a name or null, got {joint!r}")
    try:
        return URDFJoint(doc.get(w, "urdf", str), xyz=xyz, rpy=rpy,
                         axis=_vector(doc, w, "axis", [1, 0, 0]),
                         kind=kind, joint=joint, limits=limits,
                         offset=doc.get(w, "offset", float, 0.0),
                         group=doc.get(w, "group", str, None),
                         compliance=doc.get(w, "compliance", float, None), **corr)
    except ModelError as exc:
        raise doc.error(w, exc.detail) from None


def _gravity(doc: _Located) -> Gravity:
    """The ``gravity`` section: g (m/s^2, base frame), source, bodies by element name."""
    w = ("gravity",)
    doc.get((), "gravity", dict)
    doc.only(w, _GRAVITY)
    bodies = {}
    for name in doc.get(w, "bodies", dict, {}):
        wb = w + ("bodies", name)
        doc.get(w + ("bodies",), name, dict)
        doc.only(wb, _BODY)
        mass = doc.get(wb, "mass", float)
        if mass < 0:
            raise doc.error(wb + ("mass",), f"mass {mass} kg is negative")
        bodies[str(name)] = Body(mass, _vector(doc, wb, "com", [0, 0, 0]))
        for v in bodies[str(name)].com:
            _length_check(doc, wb, "com", v)
    g = _vector(doc, w, "g", [0.0, 0.0, -STANDARD_GRAVITY])
    if not 0 < math.hypot(*g) < 100:
        raise doc.error(w + ("g",), f"gravity {list(g)} is not a plausible acceleration in m/s^2")
    return Gravity(g, bodies, doc.get(w, "source", str, "urdf"))


def load_model(path: str | Path) -> RobotModel:
    """Read a model file, validating every field (errors name the file, line and field)."""
    path = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ModelError(f"cannot read model file: {exc.strerror or exc}", path=path) from None
    doc = _Located(text, path)
    if not isinstance(doc.data, dict):
        raise doc.error((), "a model file is a YAML mapping")
    doc.only((), _TOP)
    version = doc.get((), "viscal-model", int)
    if version != SCHEMA:
        raise doc.error(("viscal-model",), f"unsupported model schema version {version} "
                                           f"(this viscal reads {SCHEMA})")
    name = doc.get((), "name", str)
    chains_raw = doc.get((), "chains", dict)
    chains = {}
    for cname, items in chains_raw.items():
        if not isinstance(items, list):
            raise doc.error(("chains", cname), "a chain is a list of elements")
        elements = []
        for i, item in enumerate(items):
            w = ("chains", cname, i)
            if not isinstance(item, dict):
                raise doc.error(w, "an element is a mapping with 'dh' or 'fixed'")
            if "dh" in item:
                doc.only(w, _DH)
                ang = {k: _angle_check(doc, w, k, doc.get(w, k, float, 0.0)) for k in ("theta", "alpha")}
                lens = {k: _length_check(doc, w, k, doc.get(w, k, float, 0.0)) for k in ("d", "a")}
                beta = item.get("beta")
                if beta is not None:
                    beta = _angle_check(doc, w, "beta", doc.get(w, "beta", float))
                joint = item.get("joint")
                if joint is not None and not isinstance(joint, str):
                    raise doc.error(w + ("joint",), f"joint must be a name or null, got {joint!r}")
                limits = _limits(doc, w, item, angular=item.get("type", "revolute") != "prismatic")
                try:
                    elements.append(DHJoint(doc.get(w, "dh", str), beta=beta,
                                            convention=doc.get(w, "convention", str, "standard"),
                                            joint=joint, kind=doc.get(w, "type", str, "revolute"),
                                            limits=limits, **ang, **lens))
                except ModelError as exc:
                    raise doc.error(w, exc.detail) from None
            elif "fixed" in item:
                doc.only(w, _FIXED)
                vals = {k: doc.get(w, k, float, 0.0) for k in ("x", "y", "z", "rx", "ry", "rz")}
                for k in ("x", "y", "z"):
                    _length_check(doc, w, k, vals[k])
                for k in ("rx", "ry", "rz"):
                    _angle_check(doc, w, k, vals[k])
                elements.append(FixedTransform(doc.get(w, "fixed", str), **vals))
            elif "urdf" in item:
                elements.append(_urdf_element(doc, w, item))
            else:
                raise doc.error(w, "an element needs a 'dh', 'fixed' or 'urdf' key")
        chains[cname] = ChainSpec(cname, elements)
    fw = ("fixture",)
    doc.get((), "fixture", dict)
    doc.only(fw, _FIXTURE)
    fixture = Fixture(doc.get(fw, "name", str, "fixture"),
                      *(_length_check(doc, fw, k, doc.get(fw, k, float, 0.0)) for k in ("x", "y", "z")),
                      radius=doc.get(fw, "radius", float, 0.035))
    if not 0 < fixture.radius <= 1.0:
        raise doc.error(fw + ("radius",), f"fixture radius {fixture.radius} m is not in (0, 1] m "
                                          "(metres, not millimetres)")
    if "rx" in doc.data["fixture"]:
        fixture.rx, fixture.ry, fixture.rz = (
            _angle_check(doc, fw, k, doc.get(fw, k, float)) for k in ("rx", "ry", "rz"))
        fixture.rpy0 = _vector(doc, fw, "rpy0", [0, 0, 0])
        for v in fixture.rpy0:
            _angle_check(doc, fw, "rpy0", v)
    ties = []
    for i, t in enumerate(doc.get((), "ties", list, [])):
        w = ("ties", i)
        doc.only(w, _TIE)
        ties.append(Tie(doc.get(w, "follower", str), doc.get(w, "leader", str),
                        doc.get(w, "factor", float, 1.0)))
    priors = _priors(doc)
    gravity = _gravity(doc) if "gravity" in doc.data else None
    try:
        model = RobotModel(name=name, chains=chains, fixture=fixture,
                          arm=doc.get((), "arm", str, "arm"), head=doc.get((), "head", str, "neck"),
                          description=doc.get((), "description", str, ""), ties=ties,
                          base_names=tuple(doc.get((), "base_transforms", list, [])),
                          camera_names=tuple(doc.get((), "camera_transforms", list, [])),
                          camera=doc.get((), "camera", dict, None),
                          meta=doc.get((), "meta", dict, {}), priors=priors, gravity=gravity)
    except ModelError as exc:
        raise ModelError(exc.detail, path=path) from None
    from viscal.calibrate.priors import apply_overrides, default_sigmas
    from viscal.errors import CalibrationError
    try:
        apply_overrides(model, default_sigmas(model), priors)
    except CalibrationError as exc:
        raise doc.error(("priors", exc.column), exc.detail) from None
    return model


def _priors(doc: _Located) -> dict:
    """The ``priors`` mapping: parameter name / glob / group -> sigma (SI) or .inf."""
    from viscal.calibrate.priors import check_sigma
    from viscal.errors import CalibrationError
    raw = doc.get((), "priors", dict, {})
    out = {}
    for key, val in raw.items():
        try:
            out[str(key)] = check_sigma(val, str(key))
        except CalibrationError as exc:
            raise doc.error(("priors", key), exc.detail) from None
    return out
