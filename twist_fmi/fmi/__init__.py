"""The raw FMI layer: loading FMUs, their logger callbacks, instances, bound calls, and ranges.

Owns every ``ctypes`` call into an FMU and fmpy's private ``slave._functions``
(:mod:`~twist_fmi.fmi.loader`), and the parameter ranges read back from a modelDescription.xml
(:mod:`~twist_fmi.fmi.ranges`). It may import :mod:`twist_fmi.core` and fmpy, and nothing above.
"""
from twist_fmi.fmi.loader import (REAL_TYPES, STATUS_NAMES, TERMINATE, Instance, LoadedFMU, Stop,  # noqa: F401
                                  address, bind_values, double_array, fmi3_step_flags, load_fmu,
                                  movable_pointer, read_model_description, uint_array)
