"""Prior standard deviations of every parameter: what is known before calibrating.

A calibration is the maximum a posteriori estimate: each free parameter ``p`` carries a
Gaussian prior ``N(p0, sigma^2)`` around its initial value ``p0`` (the model it starts
from), added to the least-squares problem as the residual ``s (p - p0) / sigma`` with ``s``
the measurement noise the fit estimates. A parameter the data determine well is decided
by the data; one they barely see stays near its prior instead of wandering off to a value
nobody would believe (a 45 deg joint offset traded against a camera yaw).

Defaults by kind (SI units; angles in rad, lengths in m), chosen as a robotics engineer
would state them before looking at the data:

============================  =============  ==========  =================================
kind                          angles         lengths     what it covers
============================  =============  ==========  =================================
``offset``                    5 deg          5 mm        joint offsets (encoder zeros)
``origin``                    0.5 deg        5 mm        URDF origin corrections (CAD)
``design``                    10 deg         5 cm        DH rows and fixed transforms of
                                                         a design table (Robonaut)
``mount``                     10 deg         10 cm       camera and target mounting
``compliance``                0.02 rad/(N m) (any joint: a soft servo deflects ~1 deg
                                                         under 1 N m; a harmonic drive far less)
``vision``                    0.02 (2 %, dimensionless: the camera's measurement strain --
                                                         focal lengths, principal point, board
                                                         scale a fraction of a percent off)
``time``                      50 ms          (the camera-to-joints time offset, group ``time``)
``vision`` (stereo rig)       per error,     a factory stereo calibration's uncertainty
                              ``StereoRig.   with margin: scales 0.5 %, principal point
                              prior_sigmas`` 2 px, disparity offset 0.5 px, right-camera
                                             rotation 0.1 deg
============================  =============  ==========  =================================

Overrides, later ones winning: the model file's ``priors:`` mapping, then a ``--priors``
YAML file. Both map a parameter name, a glob over names (``arm_*_joint.offset``) or a
group name (``offsets``, ``camera``, ...) to a standard deviation in SI units, or to
``.inf`` / ``null`` for no prior at all (a flat prior: the data alone decide).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from viscal.errors import CalibrationError
from viscal.kinematics.elements import ANGLE, COMPLIANCE, LENGTH, RATIO, TIME, URDFJoint
from viscal.kinematics.model import RobotModel
from viscal.robots.checks import check_patterns, check_sigma, match  # noqa: F401  (the priors' data checks)

DEG = math.pi / 180.0
DEFAULTS: dict[str, dict[str, float]] = {
    "offset": {ANGLE: 5.0 * DEG, LENGTH: 0.005},
    "origin": {ANGLE: 0.5 * DEG, LENGTH: 0.005},
    "design": {ANGLE: 10.0 * DEG, LENGTH: 0.05},
    "mount": {ANGLE: 10.0 * DEG, LENGTH: 0.10},
    "compliance": {COMPLIANCE: 0.02},
    "vision": {RATIO: 0.02, ANGLE: 0.005},
    "time": {TIME: 0.05},  # camera-to-joints offset: 50 ms (pipelines differ by 10-100 ms)
}


def prior_kind(model: RobotModel, name: str) -> str:
    """Which row of the defaults table parameter ``name`` takes."""
    info = model.infos[model.index[name]]
    if info.group == "offsets":
        return "offset"
    if info.group in ("camera", "target"):
        return "mount"
    if info.group in ("compliance", "vision", "time"):
        return info.group
    if info.chain is not None:
        el = next(e for e in model.chains[info.chain].elements if e.name == info.element)
        if isinstance(el, URDFJoint):
            return "origin"
    return "design"


def default_sigmas(model: RobotModel) -> np.ndarray:
    """The default prior standard deviation of every parameter (P,), SI units."""
    out = np.empty(model.n_params)
    rig = model.rig.prior_sigmas() if model.rig is not None else {}
    for i, info in enumerate(model.infos):
        if rig and info.group == "vision" and info.element == model.rig.name:
            out[i] = rig[info.field]
            continue
        table = DEFAULTS[prior_kind(model, info.name)]
        out[i] = table.get(info.kind, next(iter(table.values())))
    return out


def apply_overrides(model: RobotModel, sigmas: np.ndarray, overrides: dict[str, float],
                    path: str | None = None, lines: dict[str, int] | None = None) -> np.ndarray:
    """``sigmas`` with ``overrides`` (pattern -> sigma, in order) applied; a pattern that
    names no parameter is an error (a typo must not silently leave the default)."""
    check_patterns(model, overrides, path, lines)
    out = sigmas.copy()
    for pattern, value in overrides.items():
        out[match(model, pattern)] = check_sigma(value, pattern, path, (lines or {}).get(pattern))
    return out


def read_priors(path: str | Path) -> tuple[dict[str, float], dict[str, int]]:
    """A priors file: a YAML mapping of name / glob / group -> sigma (SI) or .inf.
    Returns the mapping (file order) and the line of each key. The file goes through the
    project's hardened YAML reader (encoding, tags, aliases, duplicate keys)."""
    from viscal.yamlfile import read_yaml
    path = str(path)
    doc = read_yaml(path, CalibrationError, "priors file")
    if not isinstance(doc.data, dict) or not doc.data:
        raise CalibrationError("a priors file is a mapping of parameter name, glob or group "
                               "to a standard deviation (SI units)", path=path)
    out: dict[str, float] = {}
    lines: dict[str, int] = {}
    for key, value in doc.data.items():
        line = doc.line((key,))
        if not isinstance(key, str):
            raise CalibrationError(f"{key!r} is not a parameter name, glob or group",
                                   path=path, line=line)
        out[key] = check_sigma(value, key, path, line)
        lines[key] = line
    return out, lines


def prior_sigmas(model: RobotModel, files: list[str] | None = None) -> np.ndarray:
    """Prior standard deviation of every parameter (P,): defaults, then the model file's
    ``priors``, then each priors file in order. ``inf`` means no prior."""
    sig = default_sigmas(model)
    sig = apply_overrides(model, sig, dict(model.priors))
    for f in files or []:
        mapping, lines = read_priors(f)
        sig = apply_overrides(model, sig, mapping, path=str(f), lines=lines)
    return sig
