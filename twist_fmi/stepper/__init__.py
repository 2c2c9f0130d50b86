"""The compiled step loop: a plan of FMI calls executed in C, a block of steps per call.

Owns the C sources (``c/stepper.c``, built by :mod:`twist_fmi.build`) and their ctypes binding
(:mod:`~twist_fmi.stepper.stepper`), which registers the ``"c"`` engine of
:data:`twist_fmi.system.algorithms.ENGINES`. It may import :mod:`twist_fmi.system`,
:mod:`twist_fmi.build` (where the library lies) and :mod:`twist_fmi.core`, and nothing above.
"""
