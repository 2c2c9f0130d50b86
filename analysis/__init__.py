"""Analysis of the twisting algorithm: Theorem 1 tuning, describing function,
exact sampled-loop analysis and chattering metrics.

This package has no FMI imports; ``twist_fmi`` builds on it, never the reverse.
"""
