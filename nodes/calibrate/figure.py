"""The calibration figure: each measured channel against the model before and after the fit.

Design: one row per channel the log measured (x, y, z in mm, yaw and pitch in degrees); on the left
the measured values (dots), the model at the initial values (dashed, grey) and at the fitted ones
(solid) against time (or row); on the right the residuals measured - model, before (grey) and after
(coloured), each panel titled with both RMS values.  Drawn on a figure of its own
(:func:`flowgraph_nodes.plot.output.new_figure`: no pyplot, any thread); matplotlib is imported
only when a figure is made.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..plot.output import new_figure
from .fit import LogFit

if TYPE_CHECKING:  # typing only: importing matplotlib costs a few hundred ms
    from matplotlib.figure import Figure

__all__ = ["calibration_figure"]

_UNITS = {"x": "mm", "y": "mm", "z": "mm", "yaw": "deg", "pitch": "deg"}


def calibration_figure(fit: LogFit, title: str | None = None) -> "Figure":
    """Measured vs model (before, after) and the residuals, one row per measured channel."""
    channels = fit.channels
    t = fit.log.time if fit.log.time is not None else np.arange(fit.log.rows, dtype=float)
    xlabel = "time (s)" if fit.log.time is not None else "row"
    fig = new_figure(10.0, 1.9 * len(channels) + 0.8)
    fig.set_layout_engine(None)             # a fixed layout: the constrained one costs a second on 10 panels
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.3 / fig.get_figheight(), top=1 - 0.55 / fig.get_figheight(),
                        hspace=0.4, wspace=0.28)
    axes = fig.subplots(len(channels), 2, sharex=True, squeeze=False)
    for i, ch in enumerate(channels):
        unit = _UNITS[ch]
        m, b, a = fit.measured[:, i], fit.before[:, i], fit.after[:, i]
        left, right = axes[i]
        left.plot(t, m, "o", ms=3, color="black", label="measured")
        left.plot(t, b, "--", lw=1, color="0.6", label="model before")
        left.plot(t, a, "-", lw=1.2, color="tab:blue", label="model after")
        left.set_ylabel(f"{ch} ({unit})")
        rb, ra = m - b, m - a
        right.plot(t, rb, ".-", lw=0.6, ms=3, color="0.6", label="before")
        right.plot(t, ra, ".-", lw=0.8, ms=3, color="tab:red", label="after")
        right.axhline(0.0, color="black", lw=0.5)
        right.set_title(f"{ch} residual: RMS {np.sqrt(np.mean(rb ** 2)):.3g} -> {np.sqrt(np.mean(ra ** 2)):.3g} "
                        f"{unit}", fontsize=9)
        right.set_ylabel(f"measured - model ({unit})")
        if i == 0:
            left.legend(fontsize=8, loc="best")
            right.legend(fontsize=8, loc="best")
    axes[-1][0].set_xlabel(xlabel)
    axes[-1][1].set_xlabel(xlabel)
    n = len(fit.result.names)
    fig.suptitle(title or f"calibration: {n} parameter{'s' * (n != 1)} fitted to {fit.log.rows} rows")
    return fig
