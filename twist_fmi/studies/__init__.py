"""Studies over many runs: the sampling-rate robustness report, its sweep and its workers.

Owns the report file's schema (:mod:`~twist_fmi.studies.report_file`), the one sweep engine (the
points of a report, one point's co-simulation and verdict, the prediction parts shared between
points: :mod:`~twist_fmi.studies.sweep`), the worker processes and the per-point cache
(:mod:`~twist_fmi.studies.workers`), and the HTML page with its figures, points.csv and
summary.json (:mod:`~twist_fmi.studies.report_page`). It may import every layer below it
(:mod:`twist_fmi.orchestration` and down) and ``analysis``; only the CLI imports it.
"""
