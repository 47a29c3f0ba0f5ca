"""Build hook: the wheel carries the repository's robots/, tasks/ and policies/ inside the package.

They stay at the top level of the repository (the project's layout); `build_py` copies them to
`locoman/shipped/` in the build, where `locoman.paths.shipped_dir` finds them once installed. An
editable install reads the top-level folders instead. Everything else is in pyproject.toml.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
SHIPPED = ("robots", "tasks", "policies")
IGNORED = shutil.ignore_patterns("__pycache__", "*.pyc", ".*")


class BuildWithShippedFiles(build_py):
    def run(self) -> None:
        super().run()
        if self.editable_mode:  # the editable package reads the top-level folders
            return
        for kind in SHIPPED:
            source = ROOT / kind
            if not source.is_dir():
                raise SystemExit(f"setup.py: {source} is missing; build from a full checkout or its sdist")
            target = Path(self.build_lib) / "locoman" / "shipped" / kind
            shutil.rmtree(target, ignore_errors=True)
            shutil.copytree(source, target, ignore=IGNORED)


if __name__ == "__main__":  # how setuptools runs it; an editable install puts this folder on sys.path
    setup(cmdclass={"build_py": BuildWithShippedFiles})
