"""Every `roboeye ... --help` says what the command does and what each option is for."""

from __future__ import annotations

import argparse
import subprocess
import sys

from roboeye import __version__
from roboeye.cli import build_parser


def _parsers(parser: argparse.ArgumentParser, path: tuple[str, ...] = ("roboeye",)):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, (*path, name))


def test_every_command_has_a_whole_sentence_description_and_every_option_a_help() -> None:
    missing, cut = [], []
    parsers = list(_parsers(build_parser()))
    assert len(parsers) > 15  # the walk reached the nested commands (calibrate X, blocks X)
    for path, parser in parsers:
        description = (parser.description or "").strip()
        if not description.endswith((".", ")")) or "thin dispatcher" in description:
            cut.append((" ".join(path), description[-50:]))
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction | argparse._SubParsersAction):
                continue
            if not (action.help or "").strip():
                missing.append((" ".join(path), action.option_strings or action.dest))
    assert not cut, f"descriptions missing or cut off: {cut}"
    assert not missing, f"options without help: {missing}"


def test_version_and_top_help_from_the_installed_command() -> None:
    run = subprocess.run([sys.executable, "-m", "roboeye.cli", "--version"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and run.stdout.strip() == f"roboeye {__version__}"
    top = subprocess.run([sys.executable, "-m", "roboeye.cli", "--help"],
                         capture_output=True, text=True, timeout=60).stdout
    assert "Hand-eye coordination" in top and "roboeye demo" in top
