"""CLI glue of the corner residual for ``viscal calibrate``: ``--residual corners|pose|auto``,
``--camera CAMERA.yaml`` and the ``intrinsics`` group of ``--free``
(:mod:`viscal.calibrate.cornerset`)."""

from __future__ import annotations

from viscal.errors import CalibrationError

GROUP = "intrinsics"


def add_options(p) -> None:
    p.add_argument("--residual", choices=("auto", "corners", "pose"), default="auto",
                   help="board sets with a corner sidecar: fit the detected corners' pixels "
                        "(with a per-view robot error) or the 6-D board poses; auto (the "
                        "default) takes the corners only where cross-validation says they "
                        "predict held-out board poses better (needs --folds >= 2)")
    p.add_argument("--camera", metavar="CAMERA.yaml",
                   help="the camera for the corner residual instead of the one the sidecar "
                        "records (its optional 'sigma' mapping gives the intrinsics' priors)")


def split_free(free: list[str]) -> tuple[list[str], bool]:
    """``--free`` without the ``intrinsics`` group, and whether it was there."""
    return [f for f in free if f.strip() != GROUP], any(f.strip() == GROUP for f in free)


def _camera(path):
    if not path:
        return None, None
    import yaml

    from viscal.vision.camera import load_camera

    cam = load_camera(path)
    with open(path, encoding="utf-8") as fh:
        data = yaml.safe_load(fh)
    sigma = data.get("sigma") if isinstance(data, dict) else None
    if sigma is not None and not isinstance(sigma, dict):
        raise CalibrationError("field 'sigma' must map intrinsics (fx, fy, cx, cy, k1, k2, p1, "
                               "p2, k3) to prior standard deviations", path=path, column="sigma")
    return cam, sigma


def run(args, res, data, sel, opts, n_files: int):
    """The corner stage of a calibration (None report where it does not apply)."""
    from viscal.calibrate.cornerset import corner_stage

    free_intr = split_free([t for t in (args.free or "").split(",") if t.strip()])[1]
    residual = args.residual
    if n_files != 1 or args.holdout:
        if residual == "corners" or free_intr:
            raise CalibrationError("corner residuals take one calibration set and no --holdout "
                                   "(use --test)")
        return res, None
    if residual == "auto" and not opts.folds and not free_intr:
        return res, None
    cam, sigma = _camera(args.camera)
    try:
        return corner_stage(res, data, sel, opts, residual, camera=cam, camera_path=args.camera,
                            free_intrinsics=free_intr, intrinsic_sigma=sigma)
    except CalibrationError as exc:
        if exc.column == "sigma" and exc.path is None:
            raise CalibrationError(exc.detail, path=args.camera, column="sigma") from None
        raise
