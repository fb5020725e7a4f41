"""Reaching for what the head sees (the paper's IV-D): inverse kinematics on a calibrated
hand-eye model (:mod:`~viscal.reach.solve`), the calibration's uncertainty at the reached
point (:mod:`~viscal.reach.uncertainty`), URDF tool links (:mod:`~viscal.reach.tool`), the
workspace correction of the paper's wrench experiment (:mod:`~viscal.reach.correction`);
``viscal reach`` (:mod:`~viscal.reach.cli`). Imports kinematics and robots only."""
