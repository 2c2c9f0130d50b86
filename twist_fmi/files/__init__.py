"""Experiment files: a co-simulation system and its runs as data, in TOML or as an SSP 1.0 archive.

Owns the experiment-file schema and its strict checks (:mod:`~twist_fmi.files.experiment`) and SSP
export and import (:mod:`~twist_fmi.files.ssp`). :func:`load` is the one call for either. It may
import :mod:`twist_fmi.observer` (the log's field names), :mod:`twist_fmi.system`,
:mod:`twist_fmi.fmi` and :mod:`twist_fmi.core`, and nothing above.
"""


def load(path, fmu_dir=None, overrides=None, *, allow_external: bool = False):
    """Load and check an experiment file (TOML) or an SSP archive (``.ssp``), by its suffix.

    Parameters
    ----------
    path : path-like
        ``examples/paper.toml`` or ``X.ssp``.
    fmu_dir : path-like, optional
        Where the FMUs named by model lie (``fmi2/``, ``fmi3/``); default: the build's.
    overrides : dict, optional
        Command-line values of ``h``, ``T``, ``ordering``, ``fmi``, applied before the file's checks.
    allow_external : bool
        Let an SSP archive name FMUs outside itself (:func:`twist_fmi.files.ssp.load`).

    Raises
    ------
    TwistFmiError
        One line naming the file, the key and what was expected.
    """
    from pathlib import Path
    from twist_fmi.files import experiment
    if Path(path).suffix.lower() == ".ssp":
        from twist_fmi.files import ssp
        return ssp.load(path, fmu_dir=fmu_dir, overrides=overrides, allow_external=allow_external)
    return experiment.load(path, fmu_dir=fmu_dir, overrides=overrides)
