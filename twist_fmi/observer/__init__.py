"""Observers of a run and its MCAP log: what is recorded, described and written while a run goes.

Owns the observer protocol and the recording's views (:mod:`~twist_fmi.observer.observers`), the
MCAP file format of a run, written in chunks and read back (:mod:`~twist_fmi.observer.mcap_log`),
and the run's metadata, built in one place (:mod:`~twist_fmi.observer.metadata`: the experiment
record, the units, what each time stamp means, the versions). It may import
:mod:`twist_fmi.system` and :mod:`twist_fmi.core`, and nothing above.
"""
