"""Where twist-fmi's files are, whatever the working directory: the sources, and the built FMUs.

A run from a source checkout builds and finds the FMUs in the checkout's ``build/fmus``; an
installed package (``pip install .``, not editable) carries the FMUs' C sources inside it and builds
them into the user's data folder. ``TWIST_FMI_FMU_DIR`` overrides both. So ``twist-fmi cosim`` from
any folder finds what ``twist-fmi build`` built.
"""
from __future__ import annotations

import os
from pathlib import Path

#: The folder above the package: a source checkout's root, or site-packages for an installed package.
ROOT = Path(__file__).resolve().parents[2]
#: Whether twist_fmi runs from a source checkout (its fmu_src and pyproject.toml beside the package).
CHECKOUT = (ROOT / "fmu_src").is_dir() and (ROOT / "pyproject.toml").is_file()
#: The FMUs' C sources: the checkout's, or the copy an installed package carries (setup.py puts it there).
FMU_SRC = ROOT / "fmu_src" if CHECKOUT else Path(__file__).resolve().parents[1] / "build" / "fmu_src"
#: The environment variable that names the FMU folder, for both ``twist-fmi build`` and the runs.
FMU_DIR_ENV = "TWIST_FMI_FMU_DIR"


def default_fmu_dir() -> Path:
    """The folder of the built FMUs (``fmi2/``, ``fmi3/``, ``stepper/``), absolute.

    ``$TWIST_FMI_FMU_DIR`` if set; else the checkout's ``build/fmus``; else, for an installed package,
    ``$XDG_DATA_HOME/twist-fmi/fmus`` (``~/.local/share/twist-fmi/fmus``).
    """
    env = os.environ.get(FMU_DIR_ENV)
    if env:
        return Path(env).expanduser().resolve()
    if CHECKOUT:
        return ROOT / "build" / "fmus"
    data = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(data).expanduser().resolve() / "twist-fmi" / "fmus"
