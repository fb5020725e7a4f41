"""Simulation: a "true" robot that differs from its nominal model, and what it would see.

``truth`` holds the kinematic truth (as-built errors, joint offsets re-drawn at every power
cycle) and configuration sampling; ``handeye`` puts a few named errors (mounts, joint
offsets) on any hand-eye model and simulates pose measurements (eye-in-hand, eye-to-hand);
``scene`` renders depth and stereo frames of the head camera's view with ground truth.
"""
