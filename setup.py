"""The build's one step beyond pyproject.toml: the wheel carries the repository's top-level
``mjcf/`` (the robots' models and descriptions, the twins' profiles) and ``models/`` (the
shipped predictors) as package data under ``jaxcal/_shipped/``, where ``jaxcal.paths`` finds
them with ``importlib.resources``. The folders stay at the top level because they are the
source the repository's users edit and read; a checkout (an editable install) reads them in
place. The sdist carries them too (MANIFEST.in)."""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
SHIPPED = ("mjcf", "models")


class BuildPyWithShipped(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return  # an editable install reads the checkout's folders
        for name in SHIPPED:
            dest = Path(self.build_lib) / "jaxcal" / "_shipped" / name
            shutil.copytree(ROOT / name, dest, dirs_exist_ok=True)


setup(cmdclass={"build_py": BuildPyWithShipped})
