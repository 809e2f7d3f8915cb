"""How every ``offboard`` subcommand talks about its options: help with defaults, plain text, one-line errors.

* :class:`HelpFormatter`: each option's help line ends with its default when the help does not name one already
  (``(default: 1.15)``); an option whose default is None must say in its own words what happens without it.
* :func:`plain`: a module docstring as a terminal shows it, without Sphinx roles (``:mod:`x```) or double
  backticks.
* :func:`one_line_error`: a bad value or unknown option is one line, ``offboard fly: argument --rate: invalid
  float value: 'x' (see offboard fly --help)``, not argparse's whole usage first; exit code 2.
  :func:`install_one_line_errors` makes it the error of every parser in the process (the ``offboard`` command
  does it before dispatching, so the subcommands of the simulator package get it too).
"""

from __future__ import annotations

import argparse
import re
import sys
from typing import NoReturn

__all__ = ["ExitError", "HelpFormatter", "RawHelpFormatter", "install_one_line_errors", "one_line_error", "plain"]

_ROLE = re.compile(r":(?:mod|func|class|meth|data|attr|obj|ref|doc):`~?([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")


class ExitError(Exception):
    """Leave a subcommand's ``main`` with exit code ``code`` (the reason has been printed)."""

    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code


def plain(text: str | None) -> str:
    """``text`` without Sphinx markup: ``:mod:`a.b``` → ``a.b``, ````x```` → ``x``, a trailing ``::`` → ``:``."""
    if not text:
        return ""
    out = _ROLE.sub(lambda m: m.group(1).split(".")[-1] if "`~" in m.group(0) else m.group(1), text)
    out = _LITERAL.sub(r"\1", out)
    return re.sub(r"::$", ":", out, flags=re.M)


def _with_default(action: argparse.Action, help_text: str) -> str:
    if (not action.option_strings or action.nargs == 0 or action.required or "default" in help_text
            or action.default is None or action.default is argparse.SUPPRESS or action.default in ([], "")):
        return help_text
    return f"{help_text} (default: %(default)s)"


class HelpFormatter(argparse.HelpFormatter):
    """argparse's formatter; each option's help names its default (see the module docstring)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        return _with_default(action, action.help or "")


class RawHelpFormatter(argparse.RawDescriptionHelpFormatter):
    """:class:`HelpFormatter` for a description laid out by hand (kept as written)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        return _with_default(action, action.help or "")


def one_line_error(parser: argparse.ArgumentParser, message: str) -> NoReturn:
    """Print ``PROG: MESSAGE (see PROG --help)`` on stderr and exit with code 2 (argparse's code for bad usage)."""
    print(f"{parser.prog}: {message} (see {parser.prog} --help)", file=sys.stderr)
    sys.exit(2)


def install_one_line_errors() -> None:
    """Make :func:`one_line_error` the error of every :class:`argparse.ArgumentParser` of this process (a parser
    class that defines its own ``error`` keeps it)."""
    argparse.ArgumentParser.error = one_line_error  # type: ignore[assignment]
