"""RoboEye's original firmware (claudioverardo/roboeye, `src/robot_control/arduino_robot_fsm/`)
built with avr-gcc and run in simavr, for the roboeye-legacy driver's checks against the real
thing. Test helper only.

The firmware is never part of this repository: point ROBOEYE_ORIGINAL_FIRMWARE at a checkout
of claudioverardo/roboeye (or at its `arduino_robot_fsm` folder) and ROBOEYE_ARDUINO_SERVO at
one of arduino-libraries/Servo (Debian ships no Servo library); without them the tests skip
and say so. The build joins the three .ino files as the Arduino IDE does (the folder's own
file first, then the others by name; Arduino.h and a prototype of every function before the
first definition) and compiles them with the firmware Makefile's flags (`make original`,
which has the IDE's -fpermissive the source needs)."""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

PROJECT_DIR = Path(__file__).resolve().parents[2]
SKETCH_DIR = Path("src/robot_control/arduino_robot_fsm")
SOURCE_ENV = "ROBOEYE_ORIGINAL_FIRMWARE"
SERVO_ENV = "ROBOEYE_ARDUINO_SERVO"
#: A function definition at the start of a line: return type, name, parameters, `{`.
DEFINITION = re.compile(r"^(?!(?:if|else|for|while|switch|return)\b)([A-Za-z_][\w \t*&]*?)"
                        r"\b([A-Za-z_]\w*)[ \t]*\(([^;{}()]*)\)[ \t]*\{", re.MULTILINE)


def sources() -> tuple[Path, Path]:
    """The sketch folder and the Servo checkout, or a skip that says how to provide them."""
    given = {env: os.environ.get(env, "") for env in (SOURCE_ENV, SERVO_ENV)}
    if not all(given.values()):
        pytest.skip(f"the original RoboEye firmware is not part of this repository: set "
                    f"{SOURCE_ENV} to a checkout of claudioverardo/roboeye and {SERVO_ENV} to "
                    f"one of arduino-libraries/Servo to run it in simavr")
    sketch = Path(given[SOURCE_ENV])
    sketch = sketch / SKETCH_DIR if (sketch / SKETCH_DIR).is_dir() else sketch
    servo = Path(given[SERVO_ENV])
    missing = [str(p) for p in (sketch / f"{sketch.name}.ino", servo / "src/avr/Servo.cpp")
               if not p.is_file()]
    if missing:
        pytest.fail(f"{SOURCE_ENV} / {SERVO_ENV}: {', '.join(missing)} not found", pytrace=False)
    return sketch, servo


def join_sketch(sketch: Path) -> str:
    """The .ino files as the Arduino IDE hands them to the compiler."""
    main = sketch / f"{sketch.name}.ino"
    others = sorted(p for p in sketch.glob("*.ino") if p != main)
    text = "\n".join(p.read_text() for p in [main, *others])
    prototypes = "".join(f"{m[1].strip()} {m[2]}({m[3]});\n" for m in DEFINITION.finditer(text))
    first = DEFINITION.search(text)
    assert first is not None, f"no function definition in {sketch}"
    return (f"#include <Arduino.h>\n{text[: first.start()]}{prototypes}"
            f"{text[first.start():]}")


def build(out_dir: Path) -> Path:
    """The original firmware's ELF, built into `out_dir` (never into the repository)."""
    sketch, servo = sources()
    joined = out_dir / "arduino_robot_fsm.cpp"
    joined.write_text(join_sketch(sketch))
    elf = out_dir / "roboeye-original.elf"
    done = subprocess.run(
        ["make", "-s", "-C", str(PROJECT_DIR / "firmware"), "original", f"SKETCH={joined}",
         f"SERVO={servo.resolve()}", f"ORIGINAL_ELF={elf}"],
        capture_output=True, text=True, timeout=600)
    if done.returncode != 0 or not elf.exists():
        pytest.fail(f"building the original firmware failed:\n{done.stderr[-3000:]}",
                    pytrace=False)
    return elf
