"""Calibration engine: parameter selection, solvers, identifiability, uncertainty, evaluation."""
