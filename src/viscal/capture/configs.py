"""Prerecorded configuration files: the poses an active collection drives the robot through.

YAML, schema 1, joint angles in radians by joint name::

    viscal-configurations: 1
    robot: robonaut-a
    units: rad
    configurations:
    - {arm.shoulder_roll: 0.12, arm.shoulder_pitch: -1.3, ..., neck.pitch: 0.1}
    - ...

Extra top-level keys (e.g. ``planner``, ``criterion``, ``predicted``) are kept as
metadata. Reading (through :mod:`viscal.yamlfile`) checks that every configuration names
every joint of the robot and no other name, with finite values that look like radians,
and reports the file, the line and the field.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

from viscal.errors import DataError
from viscal.fileio import atomic_write_text
from viscal.yamlfile import read_yaml

SHIPPED_CONFIGS = "robonaut-a-65.yaml"


def shipped_configs_path() -> Path:
    """The 65-configuration set for Unit A that ships with viscal (re-exported by
    :mod:`viscal.demo`, which runs it)."""
    return Path(str(resources.files("viscal") / "data" / SHIPPED_CONFIGS))

SCHEMA_KEY = "viscal-configurations"
SCHEMA = 1


def write_configs(path: str | Path, joint_names: list[str], q: np.ndarray,
                  meta: dict | None = None) -> None:
    """Write configurations ``q`` (N, J) rad, columns in ``joint_names`` order, atomically."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != len(joint_names):
        raise DataError(f"configurations must have shape (N, {len(joint_names)}), got {q.shape}",
                        path=str(path))
    if not np.isfinite(q).all():
        raise DataError("configurations must be finite", path=str(path))
    doc = {SCHEMA_KEY: SCHEMA, **(meta or {}), "units": "rad",
           "configurations": [{n: float(v) for n, v in zip(joint_names, row)} for row in q]}
    atomic_write_text(path, yaml.safe_dump(doc, sort_keys=False, default_flow_style=None,
                                           width=10_000), DataError)


def read_configs(path: str | Path, joint_names: list[str]) -> tuple[np.ndarray, dict]:
    """Configurations (N, J) rad in ``joint_names`` order, and the file's metadata."""
    path = str(path)
    doc = read_yaml(path, DataError, "configuration file")
    data = doc.data
    if not isinstance(data, dict):
        raise DataError("a configuration file is a YAML mapping", path=path, line=doc.line(()))
    version = data.get(SCHEMA_KEY)
    if isinstance(version, bool) or version != SCHEMA:
        raise doc.error((SCHEMA_KEY,), f"not a viscal configuration file (needs "
                                       f"'{SCHEMA_KEY}: {SCHEMA}', got {version!r})")
    units = data.get("units", "rad")
    if not isinstance(units, str) or units.strip().lower() not in ("rad", "m, rad"):
        raise doc.error(("units",), f"units {units!r} are not supported: configuration files "
                                    "are in rad")
    items = data.get("configurations")
    if not isinstance(items, list) or not items:
        raise doc.error(("configurations",), "'configurations' must be a non-empty list")
    wanted = set(joint_names)
    q = np.empty((len(items), len(joint_names)))
    for i, item in enumerate(items):
        w = ("configurations", i)
        if not isinstance(item, dict):
            raise doc.error(w, f"configuration {i} must map joint names to angles (rad), "
                               f"got {item!r}")
        extra = [k for k in item if k not in wanted]
        if extra:
            raise doc.error(w + (extra[0],), f"configuration {i} names {extra[0]!r}, which is "
                                             "not a joint of the robot")
        for j, name in enumerate(joint_names):
            if name not in item:
                raise DataError(f"configuration {i} has no joint {name!r}", path=path,
                                line=doc.line(w), column=name)
            v = item[name]
            line = doc.line(w + (name,))
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise DataError(f"configuration {i}: {v!r} is not a finite angle", path=path,
                                line=line, column=name)
            if abs(v) > 2 * math.pi + 0.01:
                raise DataError(f"configuration {i}: {v} looks like degrees; configuration files "
                                "are in radians", path=path, line=line, column=name)
            q[i, j] = float(v)
    meta = {k: v for k, v in data.items() if k not in (SCHEMA_KEY, "configurations", "units")}
    return q, meta
