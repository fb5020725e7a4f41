"""Simulation: a "true" robot that differs from its nominal model, and what it would measure.

``viscal.sim.robot`` holds the kinematic truth (as-built errors, joint offsets re-drawn at
every power cycle) and configuration sampling; the scene renderer (what the head camera
sees) lives beside it.
"""
