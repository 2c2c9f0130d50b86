"""The foundation every layer stands on: errors, strict JSON, safe output files, signals.

Owns :class:`~twist_fmi.core.errors.TwistFmiError` (the one-line user error the CLI prints),
:mod:`~twist_fmi.core.jsonout` (RFC 8259 JSON: null and a reason for every non-finite number),
:mod:`~twist_fmi.core.output` (files replaced atomically, one run per output folder) and
:mod:`~twist_fmi.core.signals` (SIGINT and SIGTERM stop a run between two FMI calls).
It imports nothing else from twist_fmi, and nothing from ``analysis``.
"""
