"""Every command's ``--help`` reads as text for a user (issue 37): no reST markup from the
docstrings it is made from, no doubled ``%``, every argument explained (an internal one hidden
on purpose), ``--log-level`` the same everywhere."""

from __future__ import annotations

import argparse
import re

import pytest

from radio_emulator.command import COMMANDS, RECORDING, Command, main
from rfloc_agent.argtypes import LOG_LEVELS, description

NAMES = [n for n, c in COMMANDS.items() if isinstance(c, Command)] + [
    f"recording {n}" for n in RECORDING
]


class _ParserCaughtError(Exception):
    """Raised instead of parsing: the parser is what the test wants."""


def parser_of(name: str, monkeypatch) -> argparse.ArgumentParser:
    """The parser ``rfloc <name>`` builds, caught when it first parses."""
    caught: list[argparse.ArgumentParser] = []

    def catch(self, args=None, namespace=None):
        caught.append(self)
        raise _ParserCaughtError

    monkeypatch.setattr(argparse.ArgumentParser, "parse_known_args", catch)
    with pytest.raises(_ParserCaughtError):
        main(name.split())
    return caught[0]


@pytest.mark.parametrize("name", NAMES)
def test_help_is_plain_text_and_explains_every_argument(name, monkeypatch):
    parser = parser_of(name, monkeypatch)
    text = parser.format_help()
    assert text.startswith(f"usage: rfloc {name}")
    assert "%%" not in text
    assert not re.search(r"``|:(?:mod|func|class|data|attr|meth):`", text), text
    unexplained = [
        "/".join(a.option_strings or [a.dest])
        for a in parser._actions
        if not isinstance(a, argparse._HelpAction) and not a.help
    ]
    assert not unexplained, unexplained
    levels = [a for a in parser._actions if "--log-level" in a.option_strings]
    assert all(tuple(a.choices) == LOG_LEVELS and a.help for a in levels)


def test_a_docstrings_first_paragraph_loses_its_markup():
    doc = """``rfloc-x``: does :mod:`rfloc_agent.estimator.jit` things
    (``docs/design.md`` §9, :func:`~a.b`).

    Second paragraph."""
    assert (
        description(doc)
        == "rfloc-x: does rfloc_agent.estimator.jit things (docs/design.md §9, a.b)."
    )
