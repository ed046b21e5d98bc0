"""The docs say what the code does: numbers and lists that drift when the code moves on."""

from __future__ import annotations

import re

from tests.conftest import PROJECT_DIR


def test_readme_lists_every_debian_package_the_makefile_installs() -> None:
    makefile = (PROJECT_DIR / "Makefile").read_text()
    packages = re.search(r"^APT_PACKAGES\s*:=\s*(.+)$", makefile, re.MULTILINE)
    assert packages is not None
    readme = (PROJECT_DIR / "README.md").read_text()
    listed = set(re.findall(r"[a-z0-9][a-z0-9.+-]+", readme))
    missing = [name for name in packages.group(1).split() if name not in listed]
    assert not missing, f"README.md does not name Debian packages {missing} of Makefile"


def test_firmware_readme_counts_the_native_unit_tests() -> None:
    tests = re.findall(r"^TEST\(", (PROJECT_DIR / "firmware/tests/test_core.cpp").read_text(),
                       re.MULTILINE)
    said = re.search(r"(\d+) native unit tests", (PROJECT_DIR / "firmware/README.md").read_text())
    assert said is not None and int(said.group(1)) == len(tests) > 0


def test_architecture_names_every_package_of_roboeye() -> None:
    architecture = (PROJECT_DIR / "docs/ARCHITECTURE.md").read_text()
    packages = sorted(p.parent.name for p in (PROJECT_DIR / "roboeye").glob("*/__init__.py"))
    assert len(packages) >= 6
    missing = [name for name in packages if f"{name}/" not in architecture]
    assert not missing, f"docs/ARCHITECTURE.md's package list lacks {missing}"
