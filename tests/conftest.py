"""Shared fixtures. Several test modules use these: add fixtures, don't replace the file."""
from __future__ import annotations

import pytest

from twist_fmi import build


@pytest.fixture(scope="session")
def fmus():
    """Build (incrementally) and return {(name, fmi_version): path} for the four FMUs."""
    result = build.build_all()
    return {(p.stem, int(p.parent.name[-1])): p for p in result.fmus}


@pytest.fixture(scope="session")
def fmu_dir(fmus):
    """The directory holding fmi2/ and fmi3/."""
    return next(iter(fmus.values())).parent.parent


@pytest.fixture(scope="session", autouse=True)
def _band_cache(tmp_path_factory):
    """Certified-band results (analysis/band.py) go to a fresh cache, not the user's ~/.cache."""
    import os
    old = os.environ.get("TWIST_FMI_CACHE")
    os.environ["TWIST_FMI_CACHE"] = str(tmp_path_factory.mktemp("twist-fmi-cache"))
    yield
    if old is None:
        os.environ.pop("TWIST_FMI_CACHE", None)
    else:
        os.environ["TWIST_FMI_CACHE"] = old
