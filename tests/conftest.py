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
