"""Capture: robot drivers, prerecorded configuration files, active and passive collection.

Capture never calls calibration: it writes calibration sets (``viscal.dataset``), which
calibration reads.
"""
