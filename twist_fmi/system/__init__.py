"""A co-simulation system as data, the algorithms that order its calls, and the controller's hooks.

Owns :class:`System` (components, connections and their checks against each FMU's
modelDescription: :mod:`~twist_fmi.system.system`), the Gauss-Seidel and Jacobi algorithms compiled
into a plan and its Python executor (:mod:`~twist_fmi.system.algorithms`), and the paper's hooks for
any system with a TwistingController (:mod:`~twist_fmi.system.twisting`). It may import
:mod:`twist_fmi.fmi`, :mod:`twist_fmi.core` and ``analysis``, and nothing above.
"""
from twist_fmi.system.system import (Component, Connection, System, check_model, check_parameters,  # noqa: F401
                                     check_start_value, check_type, model_outputs, register_model_check,
                                     register_model_outputs)
