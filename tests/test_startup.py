"""Start-up: the CLI imports only the command it runs, and its tables agree with the stages."""

import argparse
import json
import subprocess
import sys

import pytest

from viscal.cli import COMMANDS, build_parser, main

HEAVY = ("numpy", "scipy", "cv2", "yaml", "matplotlib", "viscal.calibrate.engine")


def _imported_after(code: str) -> list[str]:
    """Heavy modules in sys.modules after running ``code`` in a fresh interpreter."""
    probe = (f"import sys, io, contextlib\n{code}\n"
             f"print(__import__('json').dumps([m for m in {HEAVY!r} if m in sys.modules]))")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_import_cli_pulls_in_no_numpy_or_scipy():
    assert _imported_after("import viscal.cli") == []


@pytest.mark.parametrize("command", [None, *COMMANDS])
def test_help_of_every_command_imports_nothing_heavy(command):
    argv = [command, "--help"] if command else ["--help"]
    code = ("from viscal.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            f"    try: main({argv!r})\n"
            "    except SystemExit: pass")
    assert _imported_after(code) == []


def _subparsers(parser):
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))


def test_the_command_table_matches_what_the_modules_register():
    sub = _subparsers(build_parser("*"))       # every module's real register()
    helps = {a.dest: a.help for a in sub._choices_actions}
    assert list(sub.choices) == list(COMMANDS)
    assert helps == {name: h for name, (_, h) in COMMANDS.items()}
    # one command's parser is the real one, the others placeholders with the same help
    sub = _subparsers(build_parser("calibrate"))
    assert list(sub.choices) == list(COMMANDS)
    assert "--robot" in sub.choices["calibrate"].format_help()
    assert {a.dest: a.help for a in sub._choices_actions} == helps


def test_light_copies_of_the_choices_equal_the_engines():
    from viscal.calibrate import choices, engine, selection
    from viscal.plan import cli as plan_cli
    from viscal.plan import design
    assert choices.LOSSES == engine.LOSSES and choices.SOLVERS == engine.SOLVERS
    assert choices.MODES == selection.MODES
    assert plan_cli.CRITERIA == design.CRITERIA


def test_lazy_package_exports_still_resolve():
    import viscal.plan
    import viscal.robots
    import viscal.study
    import viscal.vision
    assert callable(viscal.vision.BallFinder) and callable(viscal.plan.plan)
    assert callable(viscal.study.run_study) and callable(viscal.robots.load_model)
    with pytest.raises(AttributeError):
        viscal.vision.no_such_name  # noqa: B018


def test_unknown_and_missing_commands():
    with pytest.raises(SystemExit) as exc:
        main(["no-such-command"])
    assert exc.value.code == 2
    assert main([]) == 2


def test_find_ball_takes_a_negative_seed_without_equals_sign(tmp_path):
    sub = _subparsers(build_parser("find-ball"))
    args = sub.choices["find-ball"].parse_args(
        ["d.png", "--camera", "c.yaml", "--seed", "-0.1,0.2,1", "--radius", "0.04"])
    assert args.seed == "-0.1,0.2,1"
    args = sub.choices["find-ball"].parse_args(
        ["d.png", "--camera", "c.yaml", "--seed", "-1e-1,-.2,1.5", "--radius", "0.04"])
    assert args.seed == "-1e-1,-.2,1.5"
    # a real option after --seed is still an option
    with pytest.raises(SystemExit):
        sub.choices["find-ball"].parse_args(["d.png", "--camera", "c.yaml", "--seed",
                                             "--radius", "0.04"])
