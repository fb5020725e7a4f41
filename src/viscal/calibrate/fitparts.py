"""Pieces of one fit that the engine and its steps (the model choice, the weighting, the
corner sets) share: the prior sigma vector, the noise a fit shows, the Jacobians at the
generic points where identifiability is judged. Below :mod:`.engine`, which runs them, so
that :mod:`.choose` and :mod:`.weighting` need not import the engine that calls them."""

from __future__ import annotations

import math

import numpy as np

from viscal.calibrate import identify
from viscal.calibrate.problem import Problem, posterior
from viscal.errors import CalibrationError
from viscal.kinematics.model import RobotModel


def prior_sigma_vector(model: RobotModel, opts) -> np.ndarray:
    """The prior standard deviation of every parameter (m, rad; inf without priors) under
    the options ``opts`` (:class:`~viscal.calibrate.results.Options`)."""
    if not opts.priors:
        return np.full(model.n_params, math.inf)
    if opts.prior_sigma is not None:
        s = np.asarray(opts.prior_sigma, dtype=float)
        if s.shape != (model.n_params,) or not (s > 0).all():
            raise CalibrationError(f"prior_sigma must be {model.n_params} positive values")
        return s
    from viscal.calibrate.priors import prior_sigmas
    return prior_sigmas(model, list(opts.prior_files))


def fit_noise(prob: Problem, x: np.ndarray) -> float:
    """Measurement noise per residual component (m) from the fit: RSS / (m - dof), with
    dof the effective number of parameters the data fit."""
    r, j = prob.data_part(x)
    _, _, dof = posterior(j, r, prob.layout.sigma, prob.noise)
    return max(math.sqrt(float(r @ r) / max(len(r) - dof, 1.0)), 1e-12)


def generic_jacobians(model, data, layout, center, seed=0) -> list[np.ndarray]:
    """Jacobians of ``layout``'s free parameters at the points where identifiability is
    judged: three perturbations of the free *mount* parameters (camera and target, by
    their default prior sigma: centimetres and degrees) around ``center``, or ``center``
    alone when no mount is free.

    Where the user's frame puts the target or the camera is arbitrary, and an unlucky choice
    (the target frame's origin on the wrist axes) must not decide what the data can
    determine. Small corrections (offsets, origin corrections) are not perturbed: they are
    near zero on the real robot, and the redundancies they have there (a joint's origin yaw
    and its offset) are real."""
    groups = [model.infos[model.index[n.split("@")[0]]].group for n in layout.names]
    mounts = np.array([k for k, g in enumerate(groups) if g in ("camera", "target")], dtype=int)
    prob = Problem(model, layout, data)
    if not len(mounts):
        return [prob.jacobian(center)]
    pts = identify.generic_points(center, layout.sigma_generic, mounts, 3, seed)
    return [prob.jacobian(p) for p in pts]
