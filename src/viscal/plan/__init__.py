"""Pose planning: choose the configurations that make a calibration accurate with few samples.

* :mod:`viscal.plan.candidates` -- usable configurations (joint limits, field of view, facing,
  occlusion, coarse capsule collision checks);
* :mod:`viscal.plan.design` -- observability criteria (D = O1, O3, O5, I) of the
  identification Jacobian, greedy start and DETMAX exchange;
* :mod:`viscal.plan.order` -- visiting order for short robot motion;
* :mod:`viscal.plan.planner` -- ``plan(model, mode, n)`` and the predicted result;
* ``viscal plan`` writes a prerecorded configuration file (:mod:`viscal.capture.configs`).

See ``docs/planning.md``. Units: m, rad.
"""

from viscal._lazy import lazy

# imported on first use (numpy, scipy): `import viscal.plan.cli` stays light
__getattr__ = lazy(__name__, {**dict.fromkeys(("CandidateSet", "Workspace", "check", "generate",
                                                "usable"), "candidates"),
                              **dict.fromkeys(("Plan", "PlanOptions", "plan"), "planner")})

__all__ = ["CandidateSet", "Plan", "PlanOptions", "Workspace", "check", "generate", "plan", "usable"]
