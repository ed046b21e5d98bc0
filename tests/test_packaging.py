"""A plain (non-editable) install works: the wheel carries the shipped profiles and the
package finds them there; every third-party module roboeye imports is a declared dependency.

The wheel is built offline (`pip wheel --no-deps --no-build-isolation`, setuptools and wheel
come with the test extra) from a copy of the sources, installed without its dependencies into
a fresh venv whose dependencies are this interpreter's site-packages (a .pth line, which does
not run that directory's own .pth files, so the editable install of the checkout stays out).
"""

from __future__ import annotations

import ast
import importlib.metadata
import json
import os
import re
import shutil
import site
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest

from roboeye import __version__
from roboeye.cli import main
from tests.conftest import PROJECT_DIR

SOURCES = ("roboeye", "profiles", "pyproject.toml", "setup.py", "MANIFEST.in", "README.md",
           "LICENSE")
#: Declared for the daemon's logs and the console, which import them as they land.
DECLARED_AHEAD = {"structlog", "textual"}


def _run(command: list[str], **kwargs) -> subprocess.CompletedProcess[str]:
    run = subprocess.run(command, capture_output=True, text=True, timeout=300, **kwargs)
    assert run.returncode == 0, f"{command}: exit {run.returncode}\n{run.stdout}\n{run.stderr}"
    return run


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The bin/ directory of a fresh venv with the wheel of this checkout installed."""
    root = tmp_path_factory.mktemp("wheel")
    source = root / "src"
    source.mkdir()
    for name in SOURCES:
        path = PROJECT_DIR / name
        if path.is_dir():
            shutil.copytree(path, source / name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy(path, source / name)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
          "--no-index", "-q", "-w", str(root / "dist"), str(source)])
    (wheel,) = (root / "dist").glob("roboeye-*.whl")
    venv = root / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)])
    # Without PYTHONPATH: a checkout on it would count as roboeye already installed.
    _run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install",
          "-q", "--no-deps", "--no-index", str(wheel)], env=_clean_env())
    # After the install: pip would take the editable install seen through it as satisfying.
    purelib = Path(sysconfig.get_path("purelib", vars={"base": str(venv)}))
    (purelib / "test-deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    return venv / "bin"


def _clean_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "ROBOEYE_PROFILES_DIR", "VIRTUAL_ENV")}
    env["PATH"] = "/usr/bin:/bin"
    return env


@pytest.mark.slow
def test_roboeye_fk_from_a_wheel_in_a_clean_venv(installed: Path, tmp_path: Path,
                                                 capsys) -> None:
    env = _clean_env()
    where = _run([str(installed / "python"), "-c",
                  "import roboeye, roboeye.profiles as p; print(roboeye.__file__); "
                  "print(p.profiles_dir())"], cwd=tmp_path, env=env).stdout.split()
    assert Path(where[0]).is_relative_to(installed.parent)  # the wheel, not the checkout
    packaged = Path(where[1])
    assert packaged.is_relative_to(installed.parent) and packaged.name == "default_profiles"
    shipped = sorted(p.relative_to(PROJECT_DIR / "profiles").as_posix()
                     for p in (PROJECT_DIR / "profiles").rglob("*") if p.is_file())
    assert sorted(p.relative_to(packaged).as_posix()
                  for p in packaged.rglob("*") if p.is_file()) == shipped
    # Package data other than the profiles (styles, templates) is in the wheel too.
    package = Path(where[0]).parent
    data = sorted(p.relative_to(PROJECT_DIR / "roboeye").as_posix()
                  for p in (PROJECT_DIR / "roboeye").rglob("*")
                  if p.is_file() and p.suffix not in (".py", ".pyc"))
    assert [name for name in data if not (package / name).is_file()] == []
    version = _run([str(installed / "roboeye"), "--version"], cwd=tmp_path, env=env)
    assert version.stdout.strip() == f"roboeye {__version__}"
    for profile, joints in (("braccio", ["10", "-20", "30", "5", "0"]),
                            ("visarm", ["-15", "20", "-10", "30", "5"])):
        command = ["fk", "--profile", profile, "--joints-deg", *joints, "--json"]
        wheel = _run([str(installed / "roboeye"), *command], cwd=tmp_path, env=env)
        assert main(command) == 0
        assert json.loads(wheel.stdout) == json.loads(capsys.readouterr().out)


def _imported_top_modules() -> set[str]:
    names: set[str] = set()
    for path in (PROJECT_DIR / "roboeye").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names) - {"roboeye", "__future__"}


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def test_every_imported_module_is_declared_and_every_dependency_is_imported() -> None:
    project = tomllib.loads((PROJECT_DIR / "pyproject.toml").read_text())["project"]
    # Runtime dependencies and the optional feature extras (imported lazily by their feature).
    extras = [dep for name, deps in project.get("optional-dependencies", {}).items()
              if name != "test" for dep in deps]
    declared = {_normalise(re.split(r"[<>=!~;\[ ]", dep, maxsplit=1)[0])
                for dep in [*project["dependencies"], *extras]}
    distributions = importlib.metadata.packages_distributions()
    imported = _imported_top_modules()
    assert {"cv2", "numpy", "PIL", "matplotlib"} <= imported  # the walk saw lazy imports too
    providers = {module: {_normalise(d) for d in distributions.get(module, [])}
                 for module in imported}
    undeclared = {module: sorted(dists) for module, dists in providers.items()
                  if not dists & declared}
    assert not undeclared, f"imported but not declared in pyproject.toml: {undeclared}"
    used = set().union(*providers.values())
    assert declared - used <= DECLARED_AHEAD, f"declared, never imported: {declared - used}"
