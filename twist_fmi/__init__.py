"""twist-fmi: the twisting sliding-mode controller as FMI Co-Simulation FMUs.

The FMUs are native C (``fmu_src/``), built by :mod:`twist_fmi.build`; the
co-simulation master, MCAP logging, sweeps, reports and the CLI live here.
The analysis they are checked against is in the ``analysis`` package.
"""
__version__ = "0.1.0"
