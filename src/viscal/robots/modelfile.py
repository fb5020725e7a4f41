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

from viscal.errors import CalibrationError, ModelError
from viscal.fileio import atomic_write_text
from viscal.yamlfile import YamlDoc, number_hint, parse_yaml, read_yaml
from viscal.kinematics.elements import (ChainSpec, DHJoint, Fixture, FixedTransform, FlangePose,
                                        StereoRig, Strain, Tie, URDFJoint)
from viscal.kinematics.gravity import STANDARD_GRAVITY, Body, Gravity
from viscal.kinematics.model import RobotModel, Target
from viscal.robots.checks import check_patterns, check_sigma, tie_problem
from viscal.kinematics.timing import TimeOffset
from viscal.robots.modelsections import rig_section, strain_section, time_section

SCHEMA = 1


# keys of ``meta`` that are paths of other files: written relative to the model file's
# folder and read back against it (docs/model-file.md, *Paths*)
PATH_KEYS = ("urdf",)


def model_to_dict(model: RobotModel, folder: str | Path | None = None) -> dict[str, Any]:
    """The model as plain data, in file layout; with ``folder`` (where the file goes) the
    paths in ``meta`` are written relative to it."""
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
            elif isinstance(el, FlangePose):
                d = {"pose": el.name, "frame": el.frame, "base_frame": el.base_frame}
            else:
                d = {"fixed": el.name, "x": el.x, "y": el.y, "z": el.z,
                     "rx": el.rx, "ry": el.ry, "rz": el.rz}
            items.append(d)
        chains[cname] = items
    f = model.fixture

    def fixture_doc(f):
        return {"name": f.name, "x": f.x, "y": f.y, "z": f.z, "radius": f.radius,
                **({"rpy0": [float(v) for v in f.rpy0], "rx": f.rx, "ry": f.ry, "rz": f.rz}
                   if f.oriented else {}),
                **({"group": f.group} if f.group != "target" else {})}
    out: dict[str, Any] = {
        "viscal-model": SCHEMA,
        "name": model.name,
        "description": model.description,
        "units": "m, rad",
        "arm": model.arm,
        "head": model.head,
        "fixture": fixture_doc(f),
        **({"more_targets": [{"arm": t.chain, "fixture": fixture_doc(t.fixture)}
                             for t in model.more_targets]} if model.more_targets else {}),
        "base_transforms": list(model.base_names),
        "camera_transforms": list(model.camera_names),
        # ties before chains: a file cut at a line end inside the chains then loses rows
        # the read checks miss less often than a lost tail of ties (see docs/model-file.md)
        "ties": [{"follower": t.follower, "leader": t.leader, "factor": t.factor}
                 for t in model.ties],
        "chains": chains,
    }
    if model.gravity is not None:
        gr = model.gravity
        out["gravity"] = {"g": list(gr.g), "source": gr.source,
                          "bodies": {n: {"mass": b.mass, "com": list(b.com)}
                                     for n, b in gr.bodies.items()}}
    if model.camera is not None:
        out["camera"] = model.camera
    if model.strain is not None:
        out["vision"] = {k: float(getattr(model.strain, k)) for k in Strain.FIELDS}
    if model.time.offset != 0.0:  # a calibrated camera-to-joints offset (s)
        out["time"] = {"offset": float(model.time.offset)}
    if model.rig is not None:
        out["rig"] = {k: float(getattr(model.rig, k))
                      for k in ("fx", "fy", "cx", "cy", "baseline", *StereoRig.FIELDS)}
    if model.priors:
        out["priors"] = dict(model.priors)
    if model.meta:
        out["meta"] = dict(model.meta)
        if folder is not None:
            for key in PATH_KEYS:
                if isinstance(out["meta"].get(key), str):
                    out["meta"][key] = _relative(out["meta"][key], folder)
    return out


def _relative(path: str, folder: str | Path) -> str:
    """``path`` (absolute, or relative to the working directory) relative to ``folder``
    (forward slashes); absolute when it is on another drive."""
    import os
    try:
        return Path(os.path.relpath(Path(path).resolve(), Path(folder).resolve())).as_posix()
    except ValueError:
        return str(Path(path).resolve())


def _resolved(model: RobotModel, folder: Path) -> RobotModel:
    """``model`` with the relative paths in its ``meta`` resolved against ``folder`` (the
    model file's): the model means the same file from every working directory."""
    for key in PATH_KEYS:
        val = model.meta.get(key)
        if isinstance(val, str) and val and not Path(val).is_absolute():
            model.meta[key] = str((folder / val).resolve())
    return model


def save_model(model: RobotModel, path: str | Path) -> None:
    """Write ``model`` to a YAML file atomically, after reading the text back with
    :func:`load_model`'s checks: viscal never writes a model file it would refuse."""
    text = _checked_text(model, str(path), "refusing to write a model file viscal would not "
                                            "read back", folder=Path(path).parent)
    atomic_write_text(path, text, ModelError)


def load_model_text(text: str, where: str = "model") -> RobotModel:
    """A model from the text of a model file (e.g. one kept in the calibration history);
    errors name ``where``."""
    return _model_of(_Located(where, text=text))


def check_model(model: RobotModel, source: str, why: str = "the model would not read back") -> None:
    """Raise a ModelError naming ``source`` if ``model``'s file would be refused by
    :func:`load_model` (e.g. a model converted from a URDF with lengths in millimetres)."""
    _checked_text(model, source, why)


def _checked_text(model: RobotModel, where: str, why: str, folder=None) -> str:
    text = yaml.safe_dump(model_to_dict(model, folder), sort_keys=False,
                          default_flow_style=None, width=100)
    try:
        _model_of(_Located(where, text=text))
    except ModelError as exc:
        raise ModelError(f"{why}: {exc.column + ': ' if exc.column else ''}{exc.detail}",
                         path=where) from None
    return text


class _Located(YamlDoc):
    """The model file's plain data with the line of every key and item (the hardened
    reader of :mod:`viscal.yamlfile`), and typed field access."""

    def __init__(self, path: str, text: str | None = None):
        located = (read_yaml(path, ModelError, "model file") if text is None
                   else parse_yaml(text, path, ModelError))
        self.__dict__.update(located.__dict__)
        if self.data is None:
            raise ModelError("empty model file", path=path)

    def at(self, where: tuple):
        obj = self.data
        for p in where:
            obj = obj[p]
        return obj

    def only(self, where: tuple, allowed) -> None:
        """Refuse keys a mapping may not have: a typo (``dd: 0.3`` for ``d``) must not
        silently leave a parameter at its default."""
        obj = self.at(where)
        if not isinstance(obj, dict):
            raise self.error(where, f"expected a mapping, got {obj!r}")
        for key in obj:
            if key not in allowed:
                raise self.error(where + (key,), f"unknown field {key!r} (expected one of "
                                                 f"{', '.join(sorted(allowed))})")

    def get(self, where: tuple, key: str, kind: type | tuple, default=...):
        obj = self.at(where)
        if not isinstance(obj, dict):
            raise self.error(where, "expected a mapping")
        if key not in obj:
            if default is ...:
                raise self.error(where + (key,), f"missing field {key!r}")
            return default
        val = obj[key]
        if kind is float:
            if isinstance(val, bool) or not isinstance(val, (int, float)):
                raise self.error(where + (key,), f"expected a number, got {val!r}{number_hint(val)}")
            val = float(val)
            if not math.isfinite(val):
                raise self.error(where + (key,), f"value {val} is not finite")
            return val
        if kind is int and isinstance(val, bool):
            raise self.error(where + (key,), f"expected an integer, got {val!r}")
        if not isinstance(val, kind):
            names = kind if isinstance(kind, tuple) else (kind,)
            what = {"str": "text", "dict": "a mapping", "list": "a list", "int": "an integer"}
            raise self.error(where + (key,), f"expected {' or '.join(what.get(k.__name__, k.__name__) for k in names)}, "
                                             f"got {val!r}")
        return val


def _angle_check(doc: _Located, where: tuple, key: str, val: float) -> float:
    if abs(val) > 2 * math.pi + 1e-6:
        raise doc.error(where + (key,), f"angle {val} looks like degrees; model files are in radians")
    return val


def _length_check(doc: _Located, where: tuple, key: str, val: float) -> float:
    if abs(val) > 20.0:
        raise doc.error(where + (key,), f"length {val} looks like millimetres or centimetres; model files are in metres")
    return val


_CORRECTIONS = ("dx", "dy", "dz", "drx", "dry", "drz")


_TOP = {"viscal-model", "name", "description", "units", "arm", "head", "fixture", "more_targets",
        "base_transforms", "camera_transforms", "chains", "ties", "camera", "meta",
        "priors", "gravity", "vision", "rig", "time"}
_DH = {"dh", "convention", "theta", "d", "a", "alpha", "beta", "joint", "type", "limits"}
_FIXED = {"fixed", "x", "y", "z", "rx", "ry", "rz"}
_URDF = {"urdf", "type", "xyz", "rpy", "axis", "joint", "limits", "offset", "group",
         "dx", "dy", "dz", "drx", "dry", "drz", "compliance"}
_POSE = {"pose", "frame", "base_frame"}
_GRAVITY = {"g", "source", "bodies"}
_BODY = {"mass", "com"}
_FIXTURE = {"name", "x", "y", "z", "radius", "rx", "ry", "rz", "rpy0", "group"}
_TIE = {"follower", "leader", "factor"}


MAX_CHAIN_LENGTH = 8.0  # m: the lengths of one chain add up to at most this (cm/dm?)


def _limits(doc: _Located, w: tuple, item: dict, angular: bool) -> tuple[float, float]:
    if "limits" not in item:
        raise doc.error(w + ("limits",), "missing field 'limits' ([lower, upper] of the joint, "
                                         + ("rad" if angular else "m") + ")")
    limits = item["limits"]
    if (not isinstance(limits, list) or len(limits) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                       for v in limits)):
        raise doc.error(w + ("limits",), f"limits must be [lower, upper] (finite), got {limits!r}")
    lo, hi = float(limits[0]), float(limits[1])
    for v in (lo, hi):
        (_angle_check if angular else _length_check)(doc, w, "limits", v)
    return lo, hi


def _vector(doc: _Located, w: tuple, key: str) -> tuple[float, float, float]:
    item = doc.at(w)
    if key not in item:
        raise doc.error(w + (key,), f"missing field {key!r} (three numbers)")
    val = item[key]
    if (not isinstance(val, list) or len(val) != 3 or
            not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                    for v in val)):
        raise doc.error(w + (key,), f"{key} must be three finite numbers, got {val!r}")
    return tuple(float(v) for v in val)


def _joint_name(doc: _Located, w: tuple, item: dict) -> str | None:
    if "joint" not in item:
        raise doc.error(w + ("joint",), "missing field 'joint' (the joint's name in "
                                        "calibration sets, or null for a passive row)")
    joint = item["joint"]
    if joint is not None and (not isinstance(joint, str) or not joint.strip()):
        raise doc.error(w + ("joint",), f"joint must be a name or null, got {joint!r}")
    return joint


def _urdf_element(doc: _Located, w: tuple, item: dict) -> URDFJoint:
    doc.only(w, _URDF)
    name = doc.get(w, "urdf", str)
    kind = doc.get(w, "type", str)
    xyz = _vector(doc, w, "xyz")
    for v in xyz:
        _length_check(doc, w, "xyz", v)
    rpy = _vector(doc, w, "rpy")
    for v in rpy:
        _angle_check(doc, w, "rpy", v)
    corr = {k: doc.get(w, k, float) for k in _CORRECTIONS}
    for k in _CORRECTIONS:
        (_angle_check if k.startswith("dr") else _length_check)(doc, w, k, corr[k])
    moving = kind != "fixed"
    if moving:
        joint = _joint_name(doc, w, item)
        if joint is None:
            raise doc.error(w + ("joint",), f"a {kind} URDF joint needs a joint name")
        axis = _vector(doc, w, "axis")
        limits = _limits(doc, w, item, angular=kind != "prismatic")
        offset = doc.get(w, "offset", float)
        (_length_check if kind == "prismatic" else _angle_check)(doc, w, "offset", offset)
    else:
        for key in ("axis", "joint", "limits", "offset"):
            if key in item and not (key == "joint" and item[key] is None):
                raise doc.error(w + (key,), f"a fixed URDF joint has no {key!r}")
        joint, axis, limits, offset = None, (1.0, 0.0, 0.0), (-math.pi, math.pi), 0.0
    try:
        return URDFJoint(name, xyz=xyz, rpy=rpy, axis=axis, kind=kind, joint=joint,
                         limits=limits, offset=offset, group=doc.get(w, "group", str, None),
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
        bodies[str(name)] = Body(mass, _vector(doc, wb, "com"))
        for v in bodies[str(name)].com:
            _length_check(doc, wb, "com", v)
    g = _vector(doc, w, "g") if "g" in doc.data["gravity"] else (0.0, 0.0, -STANDARD_GRAVITY)
    if not 0 < math.hypot(*g) < 100:
        raise doc.error(w + ("g",), f"gravity {list(g)} is not a plausible acceleration in m/s^2")
    return Gravity(g, bodies, doc.get(w, "source", str, "urdf"))


def _dh_element(doc: _Located, w: tuple, item: dict) -> DHJoint:
    doc.only(w, _DH)
    name = doc.get(w, "dh", str)
    convention = doc.get(w, "convention", str)
    ang = {k: _angle_check(doc, w, k, doc.get(w, k, float)) for k in ("theta", "alpha")}
    lens = {k: _length_check(doc, w, k, doc.get(w, k, float)) for k in ("d", "a")}
    beta = item.get("beta")
    if beta is not None:
        beta = _angle_check(doc, w, "beta", doc.get(w, "beta", float))
    joint = _joint_name(doc, w, item)
    if joint is None:
        for key in ("type", "limits"):
            if key in item:
                raise doc.error(w + (key,), f"a passive row (joint: null) has no {key!r}: "
                                            "name its joint, or delete the field")
        kind, limits = "revolute", (-math.pi, math.pi)
    else:
        kind = doc.get(w, "type", str)
        limits = _limits(doc, w, item, angular=kind != "prismatic")
    try:
        return DHJoint(name, beta=beta, convention=convention, joint=joint, kind=kind,
                       limits=limits, **ang, **lens)
    except ModelError as exc:
        raise doc.error(w, exc.detail) from None


def _fixed_element(doc: _Located, w: tuple) -> FixedTransform:
    doc.only(w, _FIXED)
    vals = {k: doc.get(w, k, float) for k in ("x", "y", "z", "rx", "ry", "rz")}
    for k in ("x", "y", "z"):
        _length_check(doc, w, k, vals[k])
    for k in ("rx", "ry", "rz"):
        _angle_check(doc, w, k, vals[k])
    return FixedTransform(doc.get(w, "fixed", str), **vals)


def _chain_length(el) -> float:
    """The lengths an element adds to its chain (m)."""
    if isinstance(el, DHJoint):
        return abs(el.d) + abs(el.a)
    if isinstance(el, URDFJoint):
        return math.hypot(*el.xyz) + math.hypot(el.dx, el.dy, el.dz)
    if isinstance(el, FlangePose):
        return 0.0  # read from the samples
    return math.hypot(el.x, el.y, el.z)


def _names(doc: _Located, key: str) -> tuple[str, ...]:
    val = doc.get((), key, list, [])
    for i, v in enumerate(val):
        if not isinstance(v, str):
            raise doc.error((key, i), f"expected a transform name, got {v!r}")
    return tuple(val)


def load_model(path: str | Path) -> RobotModel:
    """Read a model file, validating every field (errors name the file, line and field).

    Every field that changes the kinematics is required (docs/model-file.md lists the few
    with a documented default); a length sum of a chain above :data:`MAX_CHAIN_LENGTH`
    is refused as centimetres or decimetres."""
    return _resolved(_model_of(_Located(str(path))), Path(path).parent)


def _model_of(doc: _Located) -> RobotModel:
    path = doc.path
    if not isinstance(doc.data, dict):
        raise doc.error((), "a model file is a YAML mapping")
    doc.only((), _TOP)
    version = doc.get((), "viscal-model", int)
    if version != SCHEMA:
        raise doc.error(("viscal-model",), f"unsupported model schema version {version} "
                                           f"(this viscal reads {SCHEMA})")
    name = doc.get((), "name", str)
    units = doc.get((), "units", str, "m, rad")
    if units.replace(" ", "").lower() != "m,rad":
        raise doc.error(("units",), f"units {units!r} are not supported: model files are in "
                                    "'m, rad'")
    chains_raw = doc.get((), "chains", dict)
    if not chains_raw:
        raise doc.error(("chains",), "no chains")
    chains = {}
    for cname, items in chains_raw.items():
        if not isinstance(items, list) or not items:
            raise doc.error(("chains", cname), "a chain is a non-empty list of elements")
        elements = []
        for i, item in enumerate(items):
            w = ("chains", cname, i)
            if not isinstance(item, dict):
                raise doc.error(w, "an element is a mapping with 'dh', 'fixed', 'urdf' or 'pose'")
            kinds = [k for k in ("dh", "fixed", "urdf", "pose") if k in item]
            if len(kinds) != 1:
                raise doc.error(w, "an element needs exactly one of the keys 'dh', 'fixed', "
                                   f"'urdf', 'pose' (has {kinds or 'none'})")
            if kinds[0] == "pose":
                doc.only(w, _POSE)
                if i != 0:
                    raise doc.error(w, "a flange pose ('pose') must be the first element of "
                                       "its chain (the chain starts at the sample's flange)")
                elements.append(FlangePose(doc.get(w, "pose", str),
                                           frame=doc.get(w, "frame", str, "tool0"),
                                           base_frame=doc.get(w, "base_frame", str, "base_link")))
            elif kinds[0] == "dh":
                elements.append(_dh_element(doc, w, item))
            elif kinds[0] == "fixed":
                elements.append(_fixed_element(doc, w))
            else:
                elements.append(_urdf_element(doc, w, item))
        total = sum(_chain_length(el) for el in elements)
        if total > MAX_CHAIN_LENGTH:
            raise doc.error(("chains", cname), f"the lengths of chain {cname!r} add up to "
                                               f"{total:.3g} m (more than {MAX_CHAIN_LENGTH:g} m): "
                                               "centimetres or decimetres? model files are in metres")
        chains[cname] = ChainSpec(cname, elements)
    fixture = _fixture(doc)
    ties = []
    for i, t in enumerate(doc.get((), "ties", list)):
        w = ("ties", i)
        doc.only(w, _TIE)
        ties.append(Tie(doc.get(w, "follower", str), doc.get(w, "leader", str),
                        doc.get(w, "factor", float, 1.0)))
    for i, t in enumerate(ties):
        problem = tie_problem(ties, i)
        if problem:
            raise doc.error(("ties", i), problem)
    arm, head = doc.get((), "arm", str, "arm"), doc.get((), "head", str, "neck")
    more = []
    for i, _ in enumerate(doc.get((), "more_targets", list, [])):
        w = ("more_targets", i)
        doc.only(w, {"arm", "fixture"})
        chain = doc.get(w, "arm", str)
        if chain not in chains:
            raise doc.error(w + ("arm",), f"arm chain {chain!r} is not one of the chains")
        more.append(Target(chain, _fixture(doc, w + ("fixture",))))
    for cname in chains:
        if cname not in (arm, head, *(t.chain for t in more)):
            raise doc.error(("chains", cname), f"chain {cname!r} is neither an arm ({arm!r}"
                                               f"{''.join(', ' + repr(t.chain) for t in more)}) "
                                               f"nor the head ({head!r})")
    fixed = {el.name for c in chains.values() for el in c.elements
             if isinstance(el, FixedTransform)}
    base_names, camera_names = _names(doc, "base_transforms"), _names(doc, "camera_transforms")
    for key, names in (("base_transforms", base_names), ("camera_transforms", camera_names)):
        for i, n in enumerate(names):
            if n not in fixed:
                raise doc.error((key, i), f"{n!r} is not a fixed transform of the chains "
                                          "(a file cut short?)")
    camera = doc.get((), "camera", dict, None)
    priors = _priors(doc)
    gravity = _gravity(doc) if "gravity" in doc.data else None
    strain = strain_section(doc) if "vision" in doc.data else None
    rig = rig_section(doc) if "rig" in doc.data else None
    time_offset = time_section(doc) if "time" in doc.data else TimeOffset()
    try:
        model = RobotModel(name=name, chains=chains, fixture=fixture,
                           arm=arm, head=head,
                           description=doc.get((), "description", str, ""), ties=ties,
                           base_names=base_names, camera_names=camera_names,
                           camera=camera, meta=doc.get((), "meta", dict, {}), priors=priors,
                           gravity=gravity, strain=strain, more_targets=more, rig=rig,
                           time=time_offset)
    except ModelError as exc:
        raise ModelError(exc.detail, path=path) from None
    try:
        check_patterns(model, priors)  # the sigmas themselves: _priors
    except CalibrationError as exc:
        raise doc.error(("priors", exc.column), exc.detail) from None
    return model


def _priors(doc: _Located) -> dict:
    """The ``priors`` mapping: parameter name / glob / group -> sigma (SI) or .inf."""
    raw = doc.get((), "priors", dict, {})
    out = {}
    for key, val in raw.items():
        try:
            out[str(key)] = check_sigma(val, str(key))
        except CalibrationError as exc:
            raise doc.error(("priors", key), exc.detail) from None
    return out


def _fixture(doc: _Located, fw: tuple = ("fixture",)) -> Fixture:
    doc.get(fw[:-1], fw[-1], dict)
    doc.only(fw, _FIXTURE)
    fixture = Fixture(doc.get(fw, "name", str, "fixture"),
                      *(_length_check(doc, fw, k, doc.get(fw, k, float)) for k in ("x", "y", "z")),
                      radius=doc.get(fw, "radius", float),
                      group=doc.get(fw, "group", str, "target"))
    if fixture.group not in ("target", "geometry"):
        raise doc.error(fw + ("group",), f"fixture group {fixture.group!r} is neither 'target' "
                                         "nor 'geometry'")
    if not 0 < fixture.radius <= 1.0:
        raise doc.error(fw + ("radius",), f"fixture radius {fixture.radius} m is not in (0, 1] m "
                                          "(metres, not millimetres)")
    node = doc.at(fw)
    oriented = [k for k in ("rx", "ry", "rz", "rpy0") if k in node]
    if oriented and len(oriented) != 4:
        missing = sorted({"rx", "ry", "rz", "rpy0"} - set(oriented))
        raise doc.error(fw + (missing[0],), f"a pose target needs rx, ry, rz and rpy0; "
                                            f"missing {', '.join(missing)}")
    if oriented:
        fixture.rx, fixture.ry, fixture.rz = (
            _angle_check(doc, fw, k, doc.get(fw, k, float)) for k in ("rx", "ry", "rz"))
        fixture.rpy0 = _vector(doc, fw, "rpy0")
        for v in fixture.rpy0:
            _angle_check(doc, fw, "rpy0", v)
    return fixture
