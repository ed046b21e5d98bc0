"""README.md's command blocks run as written, as a newcomer would type them.

Every ```sh block of README.md is taken in order; its commands (lines joined at a trailing
backslash) become one bash script, run with `set -e -o pipefail` in a scratch directory that
holds a link to each top-level entry of the repository (so `tests/data/...`, `benchmarks/`,
`firmware/`, `.venv` resolve as in a fresh clone, while the files the commands write land in
the scratch directory). One shell for the whole README, as one terminal: `. .venv/bin/activate`
in the first block holds for the rest, files made by one block are used by the next,
background jobs (`&`, `kill %1`) behave as in a terminal, and whatever is still running at
the end is killed.

Marking convention: a tag in a command's trailing comment says how it is checked.
- `# ... [hardware]`: needs a device that is absent here (/dev/ttyACM0, /dev/video0). The
  command must exit with status 2, print no traceback, at most one line on stderr, and
  say something (the clear error).
- `# ... [long]`: runs for minutes or until stopped (a fuzzer, a server). It runs under a
  bounded timeout ($ROBOEYE_README_LONG_S, default 30 s) and must not fail before it.
- `# ... [skip: REASON]`: not run here; the reason is printed (for `make test`, which is
  what runs this file, and for commands another test runs).
Every other command must exit 0. Commands that take long without a tag use their --quick
flag in the README itself.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.conftest import PROJECT_DIR

README = PROJECT_DIR / "README.md"
TAG = re.compile(r"#.*\[(hardware|long|skip:\s*([^\]]+))\]\s*$")
LONG_S = float(os.environ.get("ROBOEYE_README_LONG_S", "30"))

PRELUDE = r"""
set -eE -o pipefail
__out=$(mktemp -d)
trap 'echo "README.md:$__line: exit status $? from: $__cmd" >&2; exit 1' ERR
trap 'set +e; trap - ERR; jobs -p | xargs -r kill 2>/dev/null; wait; rm -rf "$__out"' EXIT
__hardware() {  # the command must fail cleanly: exit 2, no traceback, at most one stderr line
  local rc=0
  if ( eval "$1" ) >"$__out/o" 2>"$__out/e" </dev/null; then rc=0; else rc=$?; fi
  if [ "$rc" -ne 2 ] || grep -q Traceback "$__out/o" "$__out/e" \
     || [ "$(grep -c . "$__out/e")" -gt 1 ] || ! grep -q . "$__out/o" "$__out/e"; then
    echo "README.md:$__line: [hardware] expected exit 2 and one clear line, got exit $rc:" >&2
    cat "$__out/o" "$__out/e" >&2
    exit 1
  fi
  echo "  [hardware] exit 2: $(sed -n '/./{p;q}' "$__out/e" "$__out/o")"
}
__long() {  # may run until the timeout; must not fail before it
  local rc=0
  if timeout -k 10 "$README_LONG_S" bash -c "$1" >"$__out/o" 2>&1 </dev/null; then rc=0
  else rc=$?; fi
  if [ "$rc" -ne 0 ] && [ "$rc" -ne 124 ] && [ "$rc" -ne 137 ]; then
    echo "README.md:$__line: [long] failed with exit $rc before ${README_LONG_S}s:" >&2
    tail -20 "$__out/o" >&2
    exit 1
  fi
  echo "  [long] exit $rc (0: done, 124/137: stopped at ${README_LONG_S}s)"
}
"""


@dataclass(frozen=True)
class Command:
    line: int  # of README.md, 1-based, where the command starts
    text: str  # as written, continuation lines joined with their backslash-newlines
    tag: str  # "", "hardware", "long" or "skip"
    reason: str = ""


def readme_commands(text: str) -> list[Command]:
    """The commands of every ```sh block, in order."""
    commands: list[Command] = []
    lines = text.splitlines()
    index = 0
    while index < len(lines):
        if lines[index].strip() != "```sh":
            index += 1
            continue
        index += 1
        while index < len(lines) and lines[index].strip() != "```":
            start, parts = index, [lines[index]]
            while parts[-1].rstrip().endswith("\\") and index + 1 < len(lines):
                index += 1
                parts.append(lines[index])
            index += 1
            command = "\n".join(parts)
            if not command.strip() or command.lstrip().startswith("#"):
                continue
            match = TAG.search(parts[-1])
            tag = "" if match is None else match.group(1).split(":")[0]
            reason = match.group(2).strip() if match and match.group(2) else ""
            commands.append(Command(start + 1, command, tag, reason))
        index += 1
    return commands


def readme_script(commands: list[Command]) -> str:
    """The bash script that runs `commands` with their checks (see the module docstring)."""
    body = [PRELUDE]
    for command in commands:
        body.append(f"__line={command.line}; __cmd={shlex.quote(command.text)}")
        body.append(f"echo '+ README.md:{command.line}: '{shlex.quote(command.text[:100])}")
        if command.tag == "skip":
            body.append(f"echo '  [skip] '{shlex.quote(command.reason)}")
        elif command.tag == "hardware":
            body.append(f"__hardware {shlex.quote(command.text)}")
        elif command.tag == "long":
            body.append(f"__long {shlex.quote(command.text)}")
        else:
            body.append(command.text)
    return "\n".join(body) + "\n"


def test_extraction_joins_continuations_and_reads_tags() -> None:
    text = "\n".join([
        "intro", "```sh", "roboeye fk --profile braccio \\", "    --joints-deg 0 0 0 0 0",
        "# a comment line", "", "roboeye arm --port /dev/ttyACM0 status  # [hardware]",
        "```", "```", "not sh: ignored", "```",
        "```sh", "make fuzz   # runs forever [long]", "make test  # [skip: runs the suite]",
        "echo 'a # [long] in quotes' x", "```",
    ])
    commands = readme_commands(text)
    assert [(c.line, c.tag, c.reason) for c in commands] == [
        (3, "", ""), (7, "hardware", ""), (13, "long", ""), (14, "skip", "runs the suite"),
        (15, "", "")]
    assert commands[0].text == "roboeye fk --profile braccio \\\n    --joints-deg 0 0 0 0 0"


def test_script_checks_each_kind_of_command(tmp_path: Path) -> None:
    """The generated checks fail where they should: a plain failure names its README line,
    a "hardware" command that succeeds or prints a traceback is refused, a long one may be
    stopped by the timeout."""
    def run(*commands: Command) -> subprocess.CompletedProcess[str]:
        return subprocess.run(["bash", "-c", readme_script(list(commands))], cwd=tmp_path,
                              capture_output=True, text=True, timeout=60,
                              env={**os.environ, "README_LONG_S": "1"})

    ok = run(Command(1, "true", ""), Command(2, "sh -c 'echo no device >&2; exit 2'",
                                            "hardware"),
             Command(3, "sleep 5", "long"), Command(4, "false", "skip", "not here"),
             Command(5, "sleep 30 &", ""))
    assert ok.returncode == 0, ok.stderr
    assert "[long] exit 124" in ok.stdout and "[skip] not here" in ok.stdout
    assert run(Command(1, "true", "")).returncode == 0  # no background job left to stop
    failed = run(Command(1, "true", ""), Command(7, "ls /no/such/dir", ""))
    assert failed.returncode != 0 and "README.md:7: exit status 2 from: ls /no/such/dir" in (
        failed.stderr)
    for bad in ("true", "python3 -c 'raise SystemExit(2)'",
                "sh -c 'echo Traceback >&2; exit 2'", "sh -c 'echo a >&2; echo b >&2; exit 2'"):
        assert run(Command(9, bad, "hardware")).returncode != 0, bad
    assert run(Command(9, "exit 3", "long")).returncode != 0


def _scratch(tmp_path: Path) -> Path:
    """A directory that looks like a fresh clone (links) and takes the commands' outputs."""
    work = tmp_path / "clone"
    work.mkdir()
    for entry in PROJECT_DIR.iterdir():
        if entry.name not in (".git", ".venv", "build") and not entry.name.endswith(".egg-info"):
            (work / entry.name).symlink_to(entry)
    (work / ".venv").symlink_to(Path(sys.prefix))
    return work


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_readme_blocks_run_as_written(tmp_path: Path) -> None:
    commands = readme_commands(README.read_text(encoding="utf-8"))
    assert len(commands) > 20 and any(c.tag == "hardware" for c in commands)
    work = _scratch(tmp_path)
    log = tmp_path / "readme.log"
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV",)}
    env["README_LONG_S"] = f"{LONG_S:g}"
    with log.open("w") as output:
        run = subprocess.run(["bash", "-c", readme_script(commands)], cwd=work, env=env,
                             stdout=output, stderr=subprocess.STDOUT, timeout=3500)
    text = log.read_text(errors="replace")
    for skipped in (c for c in commands if c.tag == "skip"):
        print(f"README.md:{skipped.line}: not run here: {skipped.reason}")
    assert run.returncode == 0, f"README run failed; the end of its log:\n{text[-6000:]}"
    assert text.count("+ README.md:") == len(commands)
