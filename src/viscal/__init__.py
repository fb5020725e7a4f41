"""viscal: closed-loop hand-eye self-calibration of robots.

A camera on the robot's head watches a fixture held in its hand; from joint angles and
visual measurements of the fixture, viscal estimates the kinematic parameters that make
the robot's prediction of the fixture agree with what its camera sees. All quantities
are SI (metres, radians).
"""

__version__ = "0.1.0"
