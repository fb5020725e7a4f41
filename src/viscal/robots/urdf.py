"""URDF robots: import two link paths into a hand-eye model, export a calibrated URDF.

Import (:func:`model_from_urdf`): the chains run from the deepest common ancestor of the
camera link and the target link (joints above it move both chains alike and cancel out
of the eye-frame prediction) down to each link, one :class:`URDFJoint` per joint, with
its ``<origin>``, ``<axis>``, type and ``<limit>``. Parameter groups: the joints' offsets
are ``offsets``; the origin corrections of the fixed joints after the camera chain's last
moving joint are ``camera``, of the fixed joints after the arm chain's last moving joint
``target`` (with the target offset) -- every joint of a chain without a moving joint (a
camera fixed in the world: eye-to-hand) is a mount; of the first joint of a chain that
moves ``base``; all others ``geometry``. With a setup (``eye-in-hand``, ``eye-to-hand``)
or a named mount joint, only the mount joint's corrections are ``camera`` (``target``). Parsing uses the standard library's ElementTree; meshes are not read.

Export (:func:`export_urdf`, in :mod:`viscal.robots.urdf_export`): edits the original
file's text in place -- only the ``xyz`` and ``rpy`` attributes of the ``<origin>`` of the
joints whose calibration changed (and, if asked, a ``<calibration>`` element for the
offsets) -- so every other byte, comment and attribute survives.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from viscal.errors import ModelError
from viscal.kinematics.elements import ChainSpec, Fixture, Strain, URDFJoint
from viscal.kinematics.model import RobotModel, Target
from viscal.robots.urdf_parse import URDF, _origin_matrix  # noqa: F401  (URDF is public here)


SETUPS = ("head", "eye-in-hand", "eye-to-hand")


def model_from_urdf(path: str | Path, camera_link: str, target_link: str | list[str],
                    base_link: str | None = None, name: str | None = None,
                    target_pose: bool = False, arm: str = "arm", head: str = "head",
                    compliance: bool = False, vision: bool = True, force: bool = False,
                    warnings: list[str] | None = None, setup: str = "head",
                    camera_joint: str | None = None,
                    target_joint: str | None = None) -> RobotModel:
    """A hand-eye model of the URDF's camera and target chains (see the module doc).

    ``setup``: ``head`` (a camera on a moving head watching a target in the hand, the
    Robonaut case; nothing is checked, every fixed joint after a chain's last moving joint
    is its mount), ``eye-in-hand`` (the camera chain moves, the target chain has no moving
    joint) or ``eye-to-hand`` (the reverse); a named setup is checked against the URDF
    and has one mount joint per chain (:func:`mount_joints`). ``camera_joint`` /
    ``target_joint``: the fixed joint whose origin is the camera's (target's) mount, in
    any setup -- its corrections alone are group ``camera`` (``target``), the other
    fixed joints of the chain ``geometry``, and with a target mount joint the fixture
    offset is ``geometry`` too (the same correction twice).

    ``target_pose``: the target's full pose is measured (a chessboard), so the target gets
    an orientation (``fixture.rx/ry/rz``) besides its position. ``compliance``: every
    moving joint of the chains gets a ``compliance`` parameter (0 nominally) and the model
    the gravity data of :func:`gravity_from_urdf`. ``vision``: the model has the camera's
    measurement strain (group ``vision``, 0 nominally; see
    :class:`~viscal.kinematics.elements.Strain`). ``force`` and ``warnings``: see
    :class:`URDF` (the warnings are appended to the list; so is a mount joint that
    something else hangs from)."""
    if setup not in SETUPS:
        raise ModelError(f"unknown setup {setup!r} ({', '.join(SETUPS)})")
    links = [target_link] if isinstance(target_link, str) else list(target_link)
    if not links or len(set(links)) < len(links):
        raise ModelError("give one or more distinct target links")
    if len(links) > 1:
        return _several_targets(path, camera_link, links, base_link, name, target_pose, arm,
                                head, compliance, vision, force, warnings, setup, camera_joint,
                                target_joint)
    urdf = URDF(path, force=force)
    cam, tgt = urdf.lineage(camera_link), urdf.lineage(target_link)
    common = 0
    while common < min(len(cam), len(tgt)) and cam[common] == tgt[common]:
        common += 1
    if common == 0:
        raise ModelError(f"links {camera_link!r} and {target_link!r} are not in one tree",
                         path=urdf.path)
    ancestor = cam[common - 1]
    if base_link is not None and base_link not in cam[:common]:
        raise ModelError(f"base link {base_link!r} is not above both {camera_link!r} and "
                         f"{target_link!r}", path=urdf.path)

    def elements(links: list[str], role: str) -> list[URDFJoint]:
        els = [urdf.element(urdf.by_child[l]) for l in links[common:]]
        if not els:
            raise ModelError(f"the {role} link is the common ancestor itself: no chain",
                             path=urdf.path)
        return els

    cam_els, tgt_els = elements(cam, "camera"), elements(tgt, "target")
    notes: list[str] = []
    mounts = mount_joints(urdf, setup, ancestor, {"camera": (camera_link, cam_els, camera_joint),
                                                  "target": (target_link, tgt_els, target_joint)},
                          notes)
    for role, els in (("camera", cam_els), ("target", tgt_els)):
        last_moving = max((k for k, e in enumerate(els) if e.moving), default=-1)
        for k, e in enumerate(els):
            if k > last_moving:
                # after the last moving joint (or every joint of a chain that has none: a
                # camera fixed in the world, a board on the base) -- the mount, or only the
                # named mount joint when there is one (the others are then geometry)
                if mounts[role] is None or e.name == mounts[role]:
                    e.group = role
            elif k == 0:
                e.group = "base"

    fixture = Fixture("fixture", radius=0.035,
                      group="target" if mounts["target"] is None else "geometry")
    if target_pose:
        fixture.rx = fixture.ry = fixture.rz = 0.0
    meta = {"urdf": str(Path(path).resolve()), "base_link": ancestor, "camera_link": camera_link,
            "target_link": target_link, "setup": setup}
    meta.update({f"{role}_joint": j for role, j in mounts.items() if j is not None})
    model = RobotModel(
        name=name or f"{urdf.name}:{camera_link}:{target_link}",
        chains={arm: ChainSpec(arm, tgt_els), head: ChainSpec(head, cam_els)},
        fixture=fixture, arm=arm, head=head,
        description=f"{urdf.name} from {Path(path).name}: {ancestor} -> {camera_link} (eye), "
                    f"{ancestor} -> {target_link} (target), setup {setup}",
        meta=meta, strain=Strain() if vision else None)
    if compliance:
        model = with_compliance(model, urdf)
    if warnings is not None:
        warnings.extend(urdf.warnings + notes)
    return model


def _several_targets(path, camera_link, links, base_link, name, target_pose, arm, head,
                     compliance, vision, force, warnings, setup, camera_joint, target_joint):
    """:func:`model_from_urdf` with several target links (several arms, one head): one
    single-target model per link, its arm chain and fixture taken into one model whose
    chains all start at the links' deepest common ancestor. Arms that share moving joints
    below it (a torso) cannot be separate chains and are refused."""
    urdf = URDF(path, force=force)
    if compliance:
        raise ModelError("joint compliance with several target links is not supported: "
                         "calibrate it arm by arm", path=urdf.path)
    lineages = [urdf.lineage(camera_link), *(urdf.lineage(t) for t in links)]
    common = 0
    while all(common < len(x) for x in lineages) and len({x[common] for x in lineages}) == 1:
        common += 1
    if common == 0:
        raise ModelError(f"links {camera_link!r}, {', '.join(map(repr, links))} are not in one "
                         "tree", path=urdf.path)
    ancestor = lineages[0][common - 1]
    base = base_link or ancestor
    parts = [model_from_urdf(path, camera_link, t, base, name, target_pose,
                             arm if k == 0 else f"{arm}{k + 1}", head, compliance, vision, force,
                             warnings if k == 0 else None, setup, camera_joint,
                             target_joint if k == 0 else None) for k, t in enumerate(links)]
    if len({p.meta["base_link"] for p in parts}) > 1:
        raise ModelError(f"the target links {', '.join(links)} do not branch from the camera "
                         f"chain at one link (arms sharing joints below {ancestor!r}, such as "
                         "a torso, are not separate chains)", path=urdf.path)
    first = parts[0]
    seen = {e.name for e in first.chains[first.arm].elements}
    more = []
    for k, p in enumerate(parts[1:], start=2):
        els = p.chains[p.arm].elements
        shared = seen & {e.name for e in els}
        if shared:
            raise ModelError(f"target links {links[0]!r} and {links[k - 1]!r} share joints "
                             f"{', '.join(sorted(shared))}: their arms are not separate chains",
                             path=urdf.path)
        seen |= {e.name for e in els}
        first.chains[p.arm] = p.chains[p.arm]
        more.append(Target(p.arm, dataclasses.replace(p.fixture, name=f"fixture{k}")))
    model = dataclasses.replace(
        first, more_targets=more, name=name or f"{urdf.name}:{camera_link}:{'+'.join(links)}",
        meta={**first.meta, "target_link": links[0], "target_links": list(links),
              "fixtures": {f"fixture{k}" if k > 1 else "fixture": t
                           for k, t in enumerate(links, start=1)}})
    return model


def _chain_text(ancestor: str, link: str, els: list[URDFJoint]) -> str:
    return f"{ancestor} -> {link}: {', '.join(e.name for e in els)}"


def mount_joints(urdf: URDF, setup: str, ancestor: str,
                 chains: dict[str, tuple[str, list[URDFJoint], str | None]],
                 notes: list[str] | None = None) -> dict[str, str | None]:
    """The mount joint of each chain (``camera``, ``target``; None = every fixed joint
    after the chain's last moving joint), checked against the URDF.

    ``chains``: role -> (end link, the chain's elements from ``ancestor``, the joint the
    user named or None). A named setup must match the URDF: ``eye-in-hand`` has moving
    joints on the camera chain and none on the target chain, ``eye-to-hand`` the reverse.
    A named joint must be a fixed joint of its chain after the chain's last moving joint;
    a note (``notes``) says when something else also hangs below it (a gripper below a
    flange joint: a correction of the mount moves it too). In a named setup an unnamed
    mount is the first fixed joint after the last link of the chain that carries
    something else (the flange that also carries the hand, the base that also carries the
    arm): the joint nearest the camera (target) from which nothing else hangs, so a
    correction of it moves nothing but the camera (target). ``head``: unnamed mounts stay
    None."""
    children: dict[str, list[str]] = {}
    for j in urdf.joints.values():
        children.setdefault(j.find("parent").get("link"), []).append(j.get("name"))

    def parent(e: URDFJoint) -> str:
        return urdf.joints[e.name].find("parent").get("link")

    moving = {role: [e.name for e in els if e.moving] for role, (_, els, _) in chains.items()}
    if setup != "head":
        should, should_not = ("camera", "target") if setup == "eye-in-hand" else ("target", "camera")
        if not moving[should]:
            link, els, _ = chains[should]
            raise ModelError(f"--setup {setup}: the {should} chain ({_chain_text(ancestor, link, els)}) "
                             f"has no moving joint; in {setup} the {should} moves with the robot "
                             f"(--setup {'eye-to-hand' if setup == 'eye-in-hand' else 'eye-in-hand'}?)",
                             path=urdf.path)
        if moving[should_not]:
            link, els, _ = chains[should_not]
            raise ModelError(f"--setup {setup}: the {should_not} chain ({ancestor} -> {link}) has "
                             f"moving joint{'s' if len(moving[should_not]) > 1 else ''} "
                             f"{', '.join(repr(n) for n in moving[should_not])}; in {setup} the "
                             f"{should_not} is fixed (--setup head for a moving camera and "
                             "target)", path=urdf.path)
    out: dict[str, str | None] = {}
    for role, (link, els, named) in chains.items():
        last = max((k for k, e in enumerate(els) if e.moving), default=-1)
        option = f"--{role}-joint"
        if named is not None:
            if named not in urdf.joints:
                raise ModelError(f"{option} {named!r}: no joint {named!r} in the URDF", path=urdf.path)
            k = next((k for k, e in enumerate(els) if e.name == named), None)
            if k is None:
                raise ModelError(f"{option} {named!r} is not on the {role} chain "
                                 f"({_chain_text(ancestor, link, els)})", path=urdf.path)
            if els[k].moving:
                raise ModelError(f"{option} {named!r} is a {els[k].kind} joint; a mount is a "
                                 "fixed joint", path=urdf.path)
            if k < last:
                raise ModelError(f"{option} {named!r} comes before the {role} chain's last "
                                 f"moving joint {els[last].name!r}; a mount is a fixed joint "
                                 "after it", path=urdf.path)
            others = [(parent(e), c) for e in els[k + 1:] for c in children.get(parent(e), [])
                      if c != e.name]
            if others and notes is not None:
                notes.append(f"{option} {named!r}: " + ", ".join(
                    f"{c!r} also hangs from {p!r}" for p, c in others)
                    + f" below it, so a correction of the {role} mount moves "
                    + ("it" if len(others) == 1 else "them") + " too")
            out[role] = named
        elif setup == "head":
            out[role] = None
        else:
            if last == len(els) - 1:
                raise ModelError(f"--setup {setup}: the {role} link {link!r} is the child of "
                                 f"the moving joint {els[-1].name!r}: no fixed joint carries the "
                                 f"{role} (add its mount joint to the URDF)", path=urdf.path)
            k = last + 1
            for i in range(last + 1, len(els)):
                if len(children.get(parent(els[i]), [])) > 1:
                    k = i
            out[role] = els[k].name
    return out


def with_compliance(model: RobotModel, urdf) -> RobotModel:
    """See :func:`viscal.robots.urdf_gravity.with_compliance`."""
    from viscal.robots.urdf_gravity import with_compliance as add
    return add(model, urdf)


def gravity_from_urdf(urdf, chains: list[ChainSpec], *args, **kwargs):
    """See :func:`viscal.robots.urdf_gravity.gravity_from_urdf`."""
    from viscal.robots.urdf_gravity import gravity_from_urdf as read
    return read(urdf, chains, *args, **kwargs)


def link_poses(source: str | Path | URDF, joints: dict[str, np.ndarray],
               links: list[str] | None = None, root: str | None = None) -> dict[str, np.ndarray]:
    """Poses (N, 4, 4) of URDF links in the frame of ``root`` (default: the tree's root),
    for N configurations: ``joints`` maps joint names to (N,) values (rad, or m for
    prismatic joints); a moving joint it does not name is at 0, a ``<mimic>`` joint follows
    its leader (``multiplier * q + offset``). ``links``: which to return (default: all
    below ``root``). Every joint of the tree is read (any link, not only the two chains
    of a hand-eye model), so a calibrated URDF can be compared link by link with the
    original -- e.g. that the tool centre point the data never saw has not moved.
    Vectorised over the configurations; ``<calibration>`` elements are ignored."""
    urdf = source if isinstance(source, URDF) else URDF(source)
    sizes = {np.asarray(v, dtype=float).reshape(-1).size for v in joints.values()}
    if len(sizes) > 1:
        raise ModelError(f"joint values of different lengths {sorted(sizes)}", path=urdf.path)
    n = sizes.pop() if sizes else 1
    unknown = sorted(set(joints) - set(urdf.joints))
    if unknown:
        raise ModelError(f"no joint {unknown[0]!r} in the URDF", path=urdf.path)
    wanted = sorted(urdf.links) if links is None else list(links)
    top = root if root is not None else urdf.lineage(wanted[0])[0] if wanted else None
    cache: dict[str, np.ndarray] = {}

    def value(name: str, seen: tuple = ()) -> np.ndarray:
        if name in joints:
            return np.broadcast_to(np.asarray(joints[name], dtype=float).reshape(-1), (n,))
        mimic = urdf.joints[name].find("mimic")
        if mimic is None or name in seen or mimic.get("joint") not in urdf.joints:
            return np.zeros(n)
        return (float(mimic.get("multiplier", 1.0)) * value(mimic.get("joint"), seen + (name,))
                + float(mimic.get("offset", 0.0)))

    def pose(link: str) -> np.ndarray:
        if link in cache:
            return cache[link]
        if link == top:
            out = np.broadcast_to(np.eye(4), (n, 4, 4))
        elif link not in urdf.by_child:
            raise ModelError(f"link {link!r} is not below {top!r}", path=urdf.path)
        else:
            j = urdf.by_child[link]
            el = urdf.element(j)
            motion = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
            if el.moving:
                v = value(j.get("name"))
                axis = np.asarray(el.axis, dtype=float)
                axis = axis / np.linalg.norm(axis)
                if el.kind == "prismatic":
                    motion[:, :3, 3] = v[:, None] * axis
                else:
                    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]],
                                  [-axis[1], axis[0], 0]])
                    motion[:, :3, :3] = (np.eye(3) + np.sin(v)[:, None, None] * k
                                         + (1 - np.cos(v))[:, None, None] * (k @ k))
            parent = pose(j.find("parent").get("link"))
            out = parent @ _origin_matrix(el.xyz, el.rpy) @ motion
        cache[link] = out
        return out

    return {link: pose(link) for link in wanted}


# the export half lives in its own module; these names stay importable from here
from viscal.robots.urdf_export import calibrated_origin, corrections, export_urdf  # noqa: E402,F401
