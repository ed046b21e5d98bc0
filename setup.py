"""Build step: the wheel carries the top-level profiles/ as roboeye/default_profiles.

profiles/ stays at the top of the repository (the documented layout); roboeye.profiles looks
in roboeye/default_profiles first, so a plain `pip install` finds the shipped profiles. An
editable install or a checkout reads profiles/ directly. Everything else is in pyproject.toml.
"""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

PROFILES = Path(__file__).resolve().parent / "profiles"


class BuildWithProfiles(build_py):
    """build_py plus a copy of profiles/ into the built package (not for editable installs)."""

    def run(self) -> None:
        super().run()
        if self.editable_mode:
            return
        target = Path(self.build_lib) / "roboeye" / "default_profiles"
        for source in sorted(PROFILES.rglob("*")):
            if source.is_file() and "__pycache__" not in source.parts:
                destination = target / source.relative_to(PROFILES)
                self.mkpath(str(destination.parent))
                self.copy_file(str(source), str(destination), preserve_mode=False)


setup(cmdclass={"build_py": BuildWithProfiles})
