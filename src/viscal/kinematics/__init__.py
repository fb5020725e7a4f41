"""Kinematic models: chains of DH joints and fixed transforms, batched forward kinematics and analytic Jacobians."""
