"""Joint compliance of URDF chains: the gravity data (lumped masses and centres of mass)
from a URDF's ``<inertial>`` elements, and a model's compliance parameters."""

from __future__ import annotations

import copy
import dataclasses
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from viscal.errors import ModelError
from viscal.kinematics.elements import ChainSpec, URDFJoint
from viscal.kinematics.gravity import STANDARD_GRAVITY, Body, Gravity
from viscal.kinematics.model import RobotModel
from viscal.robots.urdf_parse import URDF, _floats, _origin_matrix


def with_compliance(model: RobotModel, urdf: "URDF | str | Path") -> RobotModel:
    """A copy of ``model`` (URDF chains) whose moving joints have a compliance parameter
    (their current value, else 0) and whose gravity data come from ``urdf``."""
    urdf = urdf if isinstance(urdf, URDF) else URDF(urdf)
    specs = [model.chains[model.arm], model.chains[model.head]]
    chains = {c: ChainSpec(spec.name, [dataclasses.replace(
        e, compliance=(e.compliance or 0.0) if e.moving else None)
        if isinstance(e, URDFJoint) else e for e in spec.elements])
        for c, spec in model.chains.items()}
    new = copy.copy(model)
    new.chains = chains
    new.gravity = gravity_from_urdf(urdf, specs, model.meta.get("base_link"))
    new._compile()
    return new


def _inertial(urdf: "URDF", link: ET.Element) -> tuple[float, np.ndarray] | None:
    """(mass kg, centre of mass m in the link frame) of a link, None without <inertial>."""
    name = link.get("name")
    node = link.find("inertial")
    if node is None:
        return None
    m = node.find("mass")
    try:
        mass = float(m.get("value")) if m is not None else float("nan")
    except (TypeError, ValueError):
        mass = float("nan")
    if not (math.isfinite(mass) and mass >= 0):
        raise ModelError(f"link {name!r} inertial: mass must be a finite number >= 0 kg",
                         path=urdf.path)
    o = node.find("origin")
    com = _floats(None if o is None else o.get("xyz"), 3, f"link {name!r} inertial origin xyz",
                  urdf.path, (0, 0, 0))
    return mass, np.array(com)


def gravity_from_urdf(urdf: "URDF | str | Path", chains: list[ChainSpec],
                      base_link: str | None = None) -> Gravity:
    """The lumped bodies of the chains' elements and gravity in their base frame.

    Body of a chain element: its child link and every link below it that is not below
    the next element of the chain (side branches such as fingers, their moving joints at
    0), folded into one mass and centre of mass in the child link's frame, from the links'
    ``<inertial>`` (a link without one is massless, as in URDF). If no link below the base
    has an ``<inertial>``, a lumped model is used instead: 1 kg at the far end of each
    moving link (the origin of the next moving joint of the chain, or the chain's last
    link), so compliance values are then per kilogram of that unknown mass.

    Gravity: -9.81 m/s^2 along z of the URDF's root link (REP-103), rotated into the base
    link (``base_link``, default the chains' first parent) through the joints above it at 0."""
    urdf = urdf if isinstance(urdf, URDF) else URDF(urdf)
    links = {l.get("name"): l for l in urdf.root.findall("link")}
    children: dict[str, list[ET.Element]] = {}
    for j in urdf.joints.values():
        children.setdefault(j.find("parent").get("link"), []).append(j)

    def child(j: ET.Element) -> str:
        return j.find("child").get("link")

    def origin(j: ET.Element) -> np.ndarray:  # the joint's frame at joint value 0
        o, where = j.find("origin"), f"joint {j.get('name')!r} origin"
        return _origin_matrix(
            _floats(None if o is None else o.get("xyz"), 3, f"{where} xyz", urdf.path, (0, 0, 0)),
            _floats(None if o is None else o.get("rpy"), 3, f"{where} rpy", urdf.path, (0, 0, 0)))

    inertials = {n: _inertial(urdf, l) for n, l in links.items()}
    first = [urdf.joints[s.elements[0].name] for s in chains if s.elements]
    base = base_link or (first[0].find("parent").get("link") if first else None)
    if base is None:
        raise ModelError("joint compliance needs a chain", path=urdf.path)
    below: set[str] = set()
    stack = [base]
    while stack:
        for j in children.get(stack.pop(), []):
            below.add(child(j))
            stack.append(child(j))
    lumped = not any(inertials.get(n) is not None for n in below)
    bodies: dict[str, Body] = {}
    for spec in chains:
        els = spec.elements
        for k, el in enumerate(els):
            if el.name not in urdf.joints:
                raise ModelError(f"joint {el.name!r} of the model is not in the URDF", path=urdf.path)
            if lumped:
                if not el.moving:
                    continue
                nxt = next((i for i in range(k + 1, len(els)) if els[i].moving), len(els))
                t = np.eye(4)
                for i in range(k + 1, min(nxt + 1, len(els))):
                    t = t @ origin(urdf.joints[els[i].name])
                bodies[el.name] = Body(1.0, tuple(t[:3, 3]))
                continue
            stop = child(urdf.joints[els[k + 1].name]) if k + 1 < len(els) else None
            mass, moment = 0.0, np.zeros(3)
            todo = [(child(urdf.joints[el.name]), np.eye(4))]
            while todo:
                link, t = todo.pop()
                inert = inertials.get(link)
                if inert is not None and inert[0] > 0:
                    mass += inert[0]
                    moment += inert[0] * (t[:3, :3] @ inert[1] + t[:3, 3])
                todo += [(child(j), t @ origin(j)) for j in children.get(link, []) if child(j) != stop]
            if mass > 0:
                bodies[el.name] = Body(mass, tuple(moment / mass))
    r = np.eye(3)
    for link in urdf.lineage(base)[1:]:
        r = r @ origin(urdf.by_child[link])[:3, :3]
    g = r.T @ np.array([0.0, 0.0, -STANDARD_GRAVITY])
    return Gravity(tuple(float(v) for v in g), bodies, "lumped" if lumped else "urdf")


# ----- export ------------------------------------------------------------------------------
