"""Every subcommand driven in-process with generated bad arguments and files (hypothesis).

The rule (issue 11): exit 0 or 2, no traceback or warning on stderr, nothing written outside
the output paths, no output left after a failure, and an answer within the time bound.
`ROBOEYE_FUZZ_EXAMPLES` sets the examples per subcommand (default 12; docs/ROBUSTNESS.md has
the long run).
"""

from __future__ import annotations

import argparse
import os

import pytest
from hypothesis import HealthCheck, given, settings

from roboeye.cli import build_parser

from .harness import run_case
from .strategies import COMMANDS

EXAMPLES = int(os.environ.get("ROBOEYE_FUZZ_EXAMPLES", "12"))


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_bad_input_gets_a_clear_error(command: str) -> None:
    @settings(max_examples=EXAMPLES, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(COMMANDS[command])
    def check(case) -> None:
        outcome = run_case(case)
        assert not outcome.problems, (
            f"{outcome.problems}\nstatus {outcome.status}\nstderr: {outcome.err[-3000:]}"
        )

    check()


def _leaf_commands(parser: argparse.ArgumentParser, prefix: str = "") -> list[str]:
    actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not actions:
        return [prefix.strip()]
    return [name for action in actions for key, sub in action.choices.items()
            for name in _leaf_commands(sub, f"{prefix} {key}")]


def test_every_subcommand_is_fuzzed() -> None:
    """A new subcommand fails here until the suite has a strategy for it."""
    assert sorted(_leaf_commands(build_parser())) == sorted(COMMANDS)
