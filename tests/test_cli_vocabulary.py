"""One vocabulary across the command line: every sub-command's parser (as
``viscal.cli.build_parser`` builds them all) is walked, and each option shared between
commands must have the same name for the same thing -- ``--robot`` is a model, a built-in
robot or a backend, never the history's robot id, which is ``--robot-id`` everywhere; ``-o``
is always ``--output``, a path written; ``--db`` is the history store with one help text."""

from __future__ import annotations

import argparse
import re

import pytest

from viscal.cli import COMMANDS, build_parser
from viscal.history.recorder import ROBOT_ID_HELP, _OldRobotIdSpelling


def _walk(parser, path=()):
    """(command path, parser) for every parser under ``parser``, sub-sub-commands included."""
    yield path, parser
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sub in a.choices.items():
                yield from _walk(sub, (*path, name))


PARSERS = [(" ".join(path), p) for path, p in _walk(build_parser("*")) if path]


def _options(flag):
    """(command, action) of every option spelled ``flag``."""
    return [(cmd, a) for cmd, p in PARSERS for a in p._actions if flag in a.option_strings]


def test_the_walk_sees_every_command():
    top = {cmd.split()[0] for cmd, _ in PARSERS}
    assert top == set(COMMANDS)
    assert {"history list", "history plot", "model to-urdf", "configs generate"} <= {c for c, _ in PARSERS}


def test_robot_is_always_a_model_a_builtin_robot_or_a_backend():
    seen = _options("--robot")
    assert len(seen) > 15
    for cmd, a in seen:
        if a.help == argparse.SUPPRESS:  # the old spelling of --robot-id, kept one release
            assert isinstance(a, _OldRobotIdSpelling) and a.dest == "robot_id", cmd
            continue
        assert a.dest == "robot", cmd
        text = a.help.lower()
        assert not re.search(r"\bids?\b", text), f"{cmd}: --robot help says id: {a.help!r}"
        assert re.search(r"model|built-in robot|backend", text), f"{cmd}: {a.help!r}"


def test_robot_id_is_always_the_historys_id():
    seen = _options("--robot-id")
    assert {cmd for cmd, _ in seen} >= {"calibrate", "watch", "history list", "history plot",
                                       "history check"}
    for cmd, a in seen:
        assert a.dest == "robot_id" and a.metavar == "ID", cmd
        assert a.help.startswith(ROBOT_ID_HELP), f"{cmd}: {a.help!r}"
    # and nothing else takes a robot id under another name
    for cmd, p in PARSERS:
        for a in p._actions:
            if a.dest == "robot_id":
                assert "--robot-id" in a.option_strings or isinstance(a, _OldRobotIdSpelling), cmd
            elif a.help and a.help != argparse.SUPPRESS:
                assert "robot id" not in a.help.lower(), f"{cmd} {a.option_strings}: {a.help!r}"


def test_old_spelling_only_where_it_was():
    old = {cmd for cmd, a in _options("--robot") if isinstance(a, _OldRobotIdSpelling)}
    assert old == {"history list", "history plot"}


def test_o_is_always_an_output_path():
    seen = _options("-o")
    assert len(seen) > 15
    for cmd, a in seen:
        assert a.option_strings == ["-o", "--output"] and a.dest == "output", cmd
        assert a.help, f"{cmd}: -o has no help"
        assert re.search(r"file|folder|csv|yaml|png|urdf|table|set", a.help.lower()), \
            f"{cmd}: -o help does not say what is written: {a.help!r}"
    assert all("-o" in a.option_strings for _, a in _options("--output"))


def test_db_is_always_the_history_store():
    seen = _options("--db")
    assert {cmd for cmd, _ in seen} >= {"calibrate", "serve", "watch", "history list"}
    assert len({a.help for _, a in seen}) == 1 and all(a.dest == "db" for _, a in seen)


@pytest.mark.parametrize("flag", ["--json", "--resume", "--no-record", "--fail-on-drift"])
def test_switches_are_switches(flag):
    for cmd, a in _options(flag):
        assert isinstance(a, argparse._StoreTrueAction), f"{cmd} {flag}"


def test_initial_and_model_are_model_files():
    for flag in ("--initial", "--model"):
        for cmd, a in _options(flag):
            assert a.dest == flag[2:] and "model" in (a.help or "").lower(), f"{cmd} {flag}"


def test_seed_is_a_random_seed():
    """``--seed`` is an integer seed of a random draw, except ``find-ball``'s, which is the
    BallFinder's seed (the predicted centre, m) as its ``--seed-error`` elsewhere."""
    for cmd, a in _options("--seed"):
        if cmd == "find-ball":
            assert "centre" in a.help
            continue
        assert a.type is int, cmd
