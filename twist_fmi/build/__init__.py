"""Building the FMUs from ``fmu_src`` and the compiled stepper, with the system C compiler.

Owns the variable table read from each model's ``config.h``, the generated modelDescription.xml
files (FMI 2.0 and 3.0), the FMU archives and the stepper library (:mod:`~twist_fmi.build.fmu_build`),
the list of platforms an FMU carries binaries for (:mod:`~twist_fmi.build.platforms`) and the
cross-compiled distribution for all of them (:mod:`~twist_fmi.build.dist`, ``make dist``).
It may import :mod:`twist_fmi.core` and ``analysis`` (the paper's defaults and Theorem 1's tuning,
compiled into the FMUs), and nothing above. ``build_all`` is the one call for the common case.
"""
from twist_fmi.build.fmu_build import (CFLAGS, COMMON, FMU_SRC, MODELS, ROOT, STEPPER_SRC,  # noqa: F401
                                       BuildResult, Model, Variable, build_all, clean, compile_stepper,
                                       compiler, describe, fmi_headers, fmu_path, model_description_fmi2,
                                       model_description_fmi3, paper_defaults_header, stepper_command,
                                       stepper_path, ZIP_TIME, default_fmu_dir)
