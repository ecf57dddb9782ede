"""Build hook: the wheel carries the repository's data folders as package data.

The aircraft definitions, the model database and the example scenarios stay at the top
of the repository (where users and the docs find them); at build time they are copied to
``flightsim/_data/`` inside the wheel, where :mod:`flightsim.resources` looks for them.
An editable install reads them from the checkout instead.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
DATA_FOLDERS = ("aircraft", "identification", "scenarios")


class BuildPyWithData(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        for name in DATA_FOLDERS:
            src = ROOT / name
            if src.is_dir():  # an sdist carries them too (MANIFEST.in)
                shutil.copytree(src, Path(self.build_lib) / "flightsim" / "_data" / name, dirs_exist_ok=True,
                                ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


setup(cmdclass={"build_py": BuildPyWithData})
