"""``offboard COMMAND --help`` for every subcommand, as a new user reads it: plain text (no Sphinx markup), every
option with a help line that names its default, the command's own name; a bad value is one line, not the usage."""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from offboard.cli import main as cli_main
from offboard.cli.args import plain
from offboard.cli.replay import IGNORED

ROOT = Path(__file__).resolve().parents[2]
PARSERS = {  # each subcommand's parser: (module, function)
    "fly": ("offboard.cli.fly", "parser"), "check": ("offboard.cli.check", "parser"),
    "replay": ("offboard.cli.replay", "parser"), "plot": ("offboard.records.plot", "parser"),
    "identify": ("offboard.identification.identify", "_parser"), "verify": ("offboard.cli.verify", "_parser"),
    "sweep": ("offboard.cli.sweep", "_parser"), "scenario": ("sim.scenarios", "_parser"),
    "emulate": ("sim.emulator.cli", "build_parser"), "demo": ("offboard.cli.demo", "parser"),
}
COMMANDS = sorted(cli_main._COMMANDS)


def _help(command: str, capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        cli_main.main([command, "--help"])
    assert exc.value.code == 0
    return capsys.readouterr().out


def test_every_command_has_a_parser_here():
    assert set(COMMANDS) - {"config"} == set(PARSERS)


@pytest.mark.parametrize("command", COMMANDS)
def test_help_is_plain_text_and_names_the_command(command, capsys):
    text = _help(command, capsys)
    assert text.startswith(f"usage: offboard {command} "), text[:200]
    for markup in (":mod:", ":func:", ":class:", ":meth:", "``"):
        assert markup not in text, f"offboard {command} --help shows {markup!r}"
    assert "python -m sim [" not in text  # offboard emulate names itself


def _parser(command: str) -> argparse.ArgumentParser:
    if command == "config":  # offboard config builds its parser inside main: the same options as fly, and action
        command = "fly"
    module, function = PARSERS[command]
    return getattr(importlib.import_module(module), function)()


@pytest.mark.parametrize("command", sorted(PARSERS))
def test_every_option_has_a_help_line_with_its_default(command):
    p = _parser(command)
    fmt = p._get_formatter()
    for action in p._actions:
        if not action.option_strings or isinstance(action, argparse._HelpAction) or action.help == argparse.SUPPRESS:
            continue
        name = action.option_strings[-1]
        text = fmt._expand_help(action) if action.help else ""
        assert text.strip(), f"offboard {command} {name} has no help line"
        if action.nargs != 0:  # an option that takes a value says what it is without one
            assert "default" in text, f"offboard {command} {name}: the help does not name the default: {text!r}"


def test_desired_inertia_says_1_3_or_9_numbers():
    for command in ("fly", "scenario"):
        (action,) = [a for a in _parser(command)._actions if "--desired-inertia" in a.option_strings]
        h = action.help
        assert ("1 number" in h or "1, 3" in h) and ("3 numbers" in h or "1, 3" in h) and "9 numbers" in h, h


def test_replay_help_leaves_out_what_a_replay_ignores(capsys):
    text = _help("replay", capsys)
    for flag in IGNORED:
        assert f"  {flag} " not in text and f"  {flag}\n" not in text and f"[{flag}" not in text, flag
    assert "--desired-inertia" in text and "--task" in text  # what a replay does use


def test_replay_refuses_an_ignored_flag(tmp_path, capsys):
    from offboard.cli import replay

    assert replay.main([str(tmp_path / "x.tlog"), "--connect", "udpin://0.0.0.0:14540", "--arm"]) == 2
    err = capsys.readouterr().err
    assert "--connect, --arm: not used by a replay" in err


def test_plain_strips_sphinx_markup():
    assert plain("see :mod:`offboard.cli.fly` and ``--arm``::") == "see offboard.cli.fly and --arm:"
    assert plain(":meth:`~a.b.Run.step`") == "step"


@pytest.mark.parametrize(("argv", "line"), [
    (["fly", "--rate", "x"], "offboard fly: argument --rate: invalid float value: 'x' (see offboard fly --help)"),
    (["emulate", "--seed", "x"],
     "offboard emulate: argument --seed: invalid int value: 'x' (see offboard emulate --help)"),
    (["fly", "--no-such-flag"], "offboard fly: unrecognized arguments: --no-such-flag (see offboard fly --help)"),
    (["sweep", "fig3", "--random", "x"],
     "offboard sweep: error: argument --random: invalid int value: 'x' (see offboard sweep --help)"),
    (["scenario", "fig3", "--duration", "x"],
     "offboard scenario: error: argument --duration: invalid float value: 'x' (see offboard scenario --help)"),
])
def test_a_bad_value_is_one_line_with_a_pointer_to_help(argv, line):
    """The real command in its own process: one line on stderr, exit code 2, no usage first."""
    r = subprocess.run([sys.executable, "-m", "offboard.cli", *argv], cwd=ROOT, capture_output=True, text=True,
                       timeout=60, check=False)
    assert r.returncode == 2
    assert r.stderr == line + "\n"


@pytest.mark.parametrize("command", sorted(PARSERS))
def test_no_parser_takes_an_abbreviated_option(command):
    """argparse's default takes any unique prefix: ``offboard identify --out DIR`` was ``--output DIR`` (found as a
    user would, against a real PX4: 'invalid choice'), and ``--max 5`` would silently be ``--max-tilt 5``. Flight
    options are spelled out."""
    assert _parser(command).allow_abbrev is False


@pytest.mark.parametrize(("argv", "line"), [
    (["identify", "--out", "x"], "offboard identify: unrecognized arguments: --out x (see offboard identify --help)"),
    (["fly", "--dur", "5"], "offboard fly: unrecognized arguments: --dur 5 (see offboard fly --help)"),
])
def test_an_abbreviation_is_refused_in_one_line(argv, line):
    r = subprocess.run([sys.executable, "-m", "offboard.cli", *argv], cwd=ROOT, capture_output=True, text=True,
                       timeout=60, check=False)
    assert (r.returncode, r.stderr) == (2, line + "\n")
