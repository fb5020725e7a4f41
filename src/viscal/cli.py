"""The `viscal` command line: a thin layer that parses arguments and wires stages together.

Each stage package that has commands exposes ``register(subparsers)``, which adds its
sub-commands, each with ``set_defaults(func=callable(args) -> int)``. Any
:class:`~viscal.errors.ViscalError` becomes a one-line message on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from viscal import __version__
from viscal.errors import ViscalError

# Modules whose ``register(subparsers)`` adds sub-commands, in help order.
_COMMAND_MODULES = [
    "viscal.demo",
    "viscal.sim.cli",
    "viscal.capture.cli",
    "viscal.calibrate.cli",
    "viscal.robots.cli",
    "viscal.plan.cli",
    "viscal.study.cli",
    "viscal.vision.cli",
    "viscal.ui.cli",
    "viscal.report.cli",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="viscal",
        description="Closed-loop hand-eye self-calibration of robots (SI units: m, rad).")
    parser.add_argument("--version", action="version", version=f"viscal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser




def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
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
