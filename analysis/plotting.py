"""One kind of result for every analysis plot: python-control's :class:`control.ControlPlot`.

python-control's plotting functions (``describing_function_plot``, ``bode_plot``, ...) return a
``ControlPlot`` holding the figure, a 2-D array of its axes and, per axes, the lines drawn. Every
result of :mod:`analysis` whose ``.plot()`` draws returns the same, through :func:`control_plot`;
the low-level ``draw(ax)`` methods beneath them return the matplotlib axes, for callers that
should not import python-control (about a second).
"""
from __future__ import annotations

import numpy as np


def new_axes(ax=None, ncols: int = 1, **subplots):
    """``ax`` if given, else the axes of a new figure (a list of ``ncols`` axes when ncols > 1)."""
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, ncols, **subplots)
    return list(axes) if ncols > 1 else axes


def control_plot(axes, legend=None):
    """A :class:`control.ControlPlot` of matplotlib axes that are already drawn.

    Parameters
    ----------
    axes : Axes or array_like of Axes
        One axes, a row of them, or a 2-D array; all on one figure.
    legend : matplotlib Legend, optional
        A figure-level legend, if one was drawn.

    Returns
    -------
    control.ControlPlot
        ``.figure``, ``.axes`` (2-D array of Axes) and ``.lines`` (per axes, the list of its
        Line2D objects, in the order they were drawn).
    """
    import control as ct
    arr = np.empty(np.shape(axes) or (1,), dtype=object)
    arr.ravel()[:] = list(np.ravel(np.asarray(axes, dtype=object)))
    arr = np.atleast_2d(arr)
    lines = np.empty(arr.shape, dtype=object)
    for idx in np.ndindex(arr.shape):
        lines[idx] = list(arr[idx].get_lines())
    return ct.ControlPlot(lines, arr, arr.flat[0].figure, legend=legend)
