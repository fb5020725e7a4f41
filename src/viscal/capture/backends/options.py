"""What the capture commands' robot options mean, shared by every command that drives or
watches a robot (``collect``, ``observe``, ``remeasure``, ``watch``): the simulator's head
and clock options, the model that seeds the BallFinder, and the BallFinder for a driver's
camera. Public here so that no command reaches into another's private helpers."""

from __future__ import annotations

from viscal.errors import RobotError


def head_options(args) -> dict:
    """``--head`` (sim: robots only): the simulated stereo head preset."""
    head = getattr(args, "head", None)
    out = {}
    for key in ("sim_time_offset", "sim_stamp_jitter"):  # observe: the camera's clock
        if getattr(args, key, None) is not None:
            if not str(args.robot).startswith("sim:"):
                raise RobotError(f"--{key.replace('_', '-')} is the simulator's; "
                                 f"{args.robot!r} is not a sim: robot")
            out[key[4:]] = float(getattr(args, key))
    if head is None:
        return out
    if not str(args.robot).startswith("sim:"):
        raise RobotError(f"--head chooses the simulator's stereo head; {args.robot!r} is not a "
                         "sim: robot")
    return {**out, "head": head}


def seed_model(args, driver):
    """The model seeding the BallFinder: ``--initial``, ``--model``, or the one the
    driver names (its joints must all be reported by the robot)."""
    from viscal.robots import load_model, load_robot

    if args.initial:
        return load_model(args.initial)
    # a live backend names its model (ros2: the YAML's robot); the simulator's spec is one
    name = args.model or getattr(driver, "model_name", None) or args.robot.partition(":")[2]
    model = load_robot(name)
    if model.joint_names != [n for n in model.joint_names if n in driver.joint_names]:
        raise RobotError(f"model {name!r} has joints the robot does not report")
    return model


def ball_finder(driver, model, args):
    """The BallFinder of ``driver``'s camera and noise for ``model``'s fixture."""
    from viscal.vision.ballfinder import BallFinder, driver_noise, driver_params

    return BallFinder(driver.camera, model.fixture.radius, seed_error=args.seed_error,
                      noise=driver_noise(driver), **driver_params(driver))
