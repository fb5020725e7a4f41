"""The model file's sections for what is not a chain: the camera's measurement strain
(``vision``), the stereo rig in the loop (``rig``) and the camera-to-joints time offset
(``time``). Each reader takes the model file's located document
(:class:`viscal.robots.modelfile._Located`) and names the file, line and field of a bad
value; SI units (m, s; scales and angles small, dimensionless / rad)."""

from __future__ import annotations

from viscal.kinematics.elements import StereoRig, Strain
from viscal.kinematics.timing import TimeOffset


def strain_section(doc) -> Strain:
    """The ``vision`` section: the camera's measurement strain (dimensionless, |s| < 0.2)."""
    w = ("vision",)
    doc.get((), "vision", dict)
    doc.only(w, set(Strain.FIELDS))
    vals = {k: doc.get(w, k, float) for k in Strain.FIELDS}
    for k, v in vals.items():
        if not abs(v) < 0.2:
            raise doc.error(w + (k,), f"strain {v} is not a small dimensionless correction "
                                      "(|s| < 0.2)")
    return Strain(**vals)


def time_section(doc) -> TimeOffset:
    """The ``time`` section: the camera-to-joints time offset (s, |offset| < 1 s)."""
    w = ("time",)
    doc.get((), "time", dict)
    doc.only(w, {"offset"})
    v = doc.get(w, "offset", float)
    if not abs(v) < 1.0:
        raise doc.error(w + ("offset",), f"time offset {v} s is not a small correction "
                                         "(|offset| < 1 s)")
    return TimeOffset(offset=v)


def rig_section(doc) -> StereoRig:
    """The ``rig`` section: the stereo head's nominal calibration (fx, fy, cx, cy px,
    baseline m) and its errors (small: |scale| < 0.2, |angle| < 0.2 rad)."""
    w = ("rig",)
    doc.get((), "rig", dict)
    doc.only(w, {"fx", "fy", "cx", "cy", "baseline", *StereoRig.FIELDS})
    nominal = {k: doc.get(w, k, float) for k in ("fx", "fy", "cx", "cy", "baseline")}
    for k in ("fx", "fy", "baseline"):
        if not nominal[k] > 0:
            raise doc.error(w + (k,), f"{k} {nominal[k]} must be positive")
    if nominal["baseline"] > 2.0:
        raise doc.error(w + ("baseline",), f"baseline {nominal['baseline']} m: metres, not mm?")
    errs = {k: doc.get(w, k, float, 0.0) for k in StereoRig.FIELDS}
    for k, v in errs.items():
        if not abs(v) < 0.2:
            raise doc.error(w + (k,), f"rig error {v} is not a small correction (|{k}| < 0.2)")
    return StereoRig(**nominal, **errs)
