"""The calibration's named choices, importable without numpy or scipy (for the CLI's
parsers; ``tests/test_startup.py`` checks they equal the engine's and selection's)."""

MODES = ("daily", "full", "complete", "custom")
LOSSES = ("linear", "huber", "soft_l1", "cauchy")
SOLVERS = ("lm", "trf", "nelder-mead")
