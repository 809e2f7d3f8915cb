"""The README's opening commands and its Python examples stay true: every ```python block runs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)


def test_readme_opens_with_the_two_commands():
    head = "\n".join(README.read_text(encoding="utf-8").splitlines()[:12])
    assert "make demo" in head and "make test" in head


def test_readme_has_examples():
    assert BLOCKS, "README.md lost its Python examples"


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_readme_example_runs(code, capsys):
    exec(compile(code, str(README), "exec"), {"__name__": "readme_example"})
    assert capsys.readouterr().out.strip(), "each README example prints what it shows"


def _fly_synopsis() -> str:
    text = README.read_text(encoding="utf-8")
    start = text.index("\noffboard fly --connect URL")
    return text[start:text.index("\noffboard config show", start)]


def test_readme_fly_synopsis_lists_every_flag_of_fly_help():
    """The README's ``offboard fly`` synopsis and ``offboard fly --help`` name the same flags."""
    from offboard.cli.fly import parser

    shown = {s for a in parser()._actions for s in a.option_strings if s.startswith("--") and s != "--help"}
    synopsis = set(re.findall(r"--[a-z0-9][a-z0-9-]*", _fly_synopsis()))
    assert shown - synopsis == set(), f"in offboard fly --help but not in the README: {sorted(shown - synopsis)}"
    assert synopsis - shown == set(), f"in the README but not in offboard fly --help: {sorted(synopsis - shown)}"


def test_readme_quick_start_pairs_the_emulator_and_the_app():
    """Near the top: the emulator sending to a port (udpout) and the app listening on it (udpin)."""
    head = "\n".join(README.read_text(encoding="utf-8").splitlines()[:40])
    sim = re.search(r"python -m sim --api udpout://([0-9.]+):(\d+)", head)
    app = re.search(r"offboard fly --connect udpin://([0-9.]+):(\d+)", head)
    assert sim and app, "the two-terminal quick start is not near the top of the README"
    assert sim.groups() == app.groups()
