"""The `viscal` command line: a thin layer that parses arguments and wires stages together.

Each stage package that has commands exposes ``register(subparsers)``, which adds its
sub-commands, each with ``set_defaults(func=callable(args) -> int)``. Any
:class:`~viscal.errors.ViscalError` becomes a one-line message on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading

from viscal import __version__
from viscal.errors import ViscalError

# Every command: (module whose ``register(subparsers)`` adds it, its one-line help), in help
# order. Only the module of the command being run is imported, so that start-up and
# ``--help`` do not pay for numpy, scipy and OpenCV (tests/test_startup.py checks that this
# table agrees with what the modules register).
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("viscal.demo_cli", "the paper's workflow on a simulated Robonaut"),
    "simulate": ("viscal.sim.cli", "simulate a calibration set (kinematic simulator)"),
    "sim": ("viscal.sim.cli", "the simulated robot as a live robot (ROS 2)"),
    "collect": ("viscal.capture.cli", "drive the robot through prerecorded configurations"),
    "observe": ("viscal.capture.cli", "log samples while something else moves the robot"),
    "remeasure": ("viscal.capture.cli",
                  "drive to one sample's configuration and measure it again"),
    "import-csv": ("viscal.capture.cli", "a foreign CSV table as a calibration set"),
    "export-csv": ("viscal.capture.cli", "a calibration set as a plain CSV table for other tools"),
    "ingest": ("viscal.capture.cli", "a ROS 1 / ROS 2 bag as a calibration set"),
    "ingest-images": ("viscal.capture.cli", "board images and a joints table as a calibration set"),
    "configs": ("viscal.capture.cli", "prerecorded configuration sets"),
    "calibrate": ("viscal.calibrate.cli",
                  "estimate kinematic parameters from a calibration set"),
    "evaluate": ("viscal.calibrate.cli", "distance errors of a model on a calibration set"),
    "model": ("viscal.robots.cli", "show or export a robot model"),
    "reach": ("viscal.reach.cli", "the joint angles that put the hand where the camera sees a point"),
    "plan": ("viscal.plan.cli", "plan calibration configurations (optimal design)"),
    "study": ("viscal.study.cli",
              "Monte-Carlo study: error against the number of configurations"),
    "find-ball": ("viscal.vision.cli",
                  "locate the spherical fixture in a depth image (BallFinder)"),
    "find-board": ("viscal.vision.cli",
                   "the pose of a calibration board in an image (chessboard, ChArUco, "
                   "ArUco/AprilTag grid)"),
    "serve": ("viscal.ui.cli", "the live, summary and review pages (local web server)"),
    "report": ("viscal.report.cli", "calibrate a set and write an HTML report with figures"),
    "history": ("viscal.history.cli", "the calibration history: list, show, diff, plot, check"),
    "watch": ("viscal.history.cli",
              "continuous calibration: observe, rolling estimate, drift alarms"),
}


def _command_in(argv: list[str]) -> str | None:
    """The command named in ``argv``: its first word that is not an option."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(command: str | None = "*") -> argparse.ArgumentParser:
    """The parser with the full sub-parser of ``command``'s module (every module's with
    ``"*"``) and, for every other command, a placeholder carrying only its help line."""
    parser = argparse.ArgumentParser(
        prog="viscal",
        description="Closed-loop hand-eye self-calibration of robots (SI units: m, rad).")
    parser.add_argument("--version", action="version", version=f"viscal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = COMMANDS.get(command, (None,))[0]
    done: set[str] = set()
    for name, (module, help_line) in COMMANDS.items():
        if command == "*" or module == wanted:
            if module not in done:
                importlib.import_module(module).register(sub)
                done.add(module)
        else:
            sub.add_parser(name, help=help_line)
    return parser


def _terminated(signum, frame):
    """SIGTERM unwinds like an exception (exit 143), so that temporary files are removed
    and open sets closed instead of the process vanishing mid-write."""
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_in(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        return _run(args)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _run(args) -> int:
    try:
        return int(args.func(args) or 0)
    except ViscalError as exc:
        print(f"viscal {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"viscal {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
