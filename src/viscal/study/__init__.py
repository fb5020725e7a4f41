"""The measurement study: how many configurations does a calibration need?

The paper's open question (V): "systematically study the number of measurements required
to calibrate the system, both in the reduced and full cases". ``viscal study`` answers it by
Monte-Carlo simulation over the number of configurations, the mode, the noise level and
random against planned configurations (:mod:`viscal.study.trial`), in parallel on the local
cores or on a Dask cluster, resumable (:mod:`viscal.study.runner`), with tables and plots
(:mod:`viscal.study.report`). See ``docs/planning.md``.
"""

from viscal._lazy import lazy

# imported on first use (numpy, scipy): `import viscal.study.cli` stays light
__getattr__ = lazy(__name__, {"run_study": "runner", "StudySpec": "spec", "Task": "spec",
                              "run_task": "trial"})

__all__ = ["StudySpec", "Task", "run_study", "run_task"]
