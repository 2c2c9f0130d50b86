"""The one step pyproject.toml cannot say: an installed package carries the FMUs' C sources.

``twist-fmi build`` compiles the FMUs from ``fmu_src`` (their C sources and the shared FMI glue).
A source checkout has it beside the package; a wheel (``pip install .``, not editable) gets a copy
inside the package, ``twist_fmi/build/fmu_src`` (without the fuzzing drivers and corpus), where
:mod:`twist_fmi.core.paths` finds it. Everything else is in pyproject.toml.
"""
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildPy(build_py):
    def run(self):
        super().run()
        src = Path(__file__).resolve().parent / "fmu_src"
        if src.is_dir():
            shutil.copytree(src, Path(self.build_lib) / "twist_fmi" / "build" / "fmu_src", dirs_exist_ok=True,
                            ignore=shutil.ignore_patterns("fuzz", "__pycache__", "*.pyc"))


setup(cmdclass={"build_py": BuildPy})
