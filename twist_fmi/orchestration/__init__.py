"""Running an experiment: one co-simulation run, every run of a file, and what a run writes.

Owns :func:`~twist_fmi.orchestration.cosim.run` (instantiate, initialize, execute the plan block by
block, tell the observers), the recording buffer in bounded memory
(:mod:`~twist_fmi.orchestration.buffer`), and a run's summary, table and figures
(:mod:`~twist_fmi.orchestration.run_summary`). It may import :mod:`twist_fmi.files`,
:mod:`twist_fmi.observer`, :mod:`twist_fmi.stepper`, :mod:`twist_fmi.system`, :mod:`twist_fmi.fmi`,
:mod:`twist_fmi.core` and ``analysis``, and nothing above.
"""
