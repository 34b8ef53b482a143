"""Reports: the ``tusk demo`` pipeline, its markdown report, tables, claims and figures.

- :func:`run_demo` / :class:`DemoPlan`: the whole pipeline into one folder (docs/demo.md);
- :mod:`tusk.report.claims`: the paper's claims checked against the numbers;
- :mod:`tusk.report.tables`: markdown tables (Tables I-IV, B ratios, calibration);
- :mod:`tusk.report.figures`: figure helpers and the tracking/estimation figures.

Importing this package imports neither torch nor matplotlib.
"""

from .demo import DemoPlan, run_demo

__all__ = ["DemoPlan", "run_demo"]
